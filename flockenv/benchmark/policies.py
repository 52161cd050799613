"""The policies a benchmark flies: built-in names, run folders, and policies of your own.

A contender is given as

- a built-in name (:func:`flockenv.baselines.built_in_names`: ``vasarhelyi``,
  ``vasarhelyi2018``, ``random``, ``zero``, ``pretrained``, the shipped tuned sets), the folder
  of a tuned parameter set of ``flockenv tune``, or the path of a run folder of ``flockenv
  train`` (stable-baselines3 or RLlib), loaded by
  :func:`flockenv.training.policy.load_policy`; a trained model that never saw some fields of
  the contract's observation (a model trained before it has no masks, r0 or v_flock) flies
  without them (``unseen="drop"``), and the scorecard says which it was not given;
- ``package.module:factory``, a policy written outside the project: ``factory(config,
  layout)`` gets the condition's :class:`~flockenv.config.FlockConfig` and the observation
  layout (``{field name: slice}`` of the flat observation, :func:`flockenv.observation.obs_layout`)
  and returns an object with ``act_batch(obs (M, obs_dim)) -> (M, dim)`` actions in
  [-1, 1] (desired velocity / ``v_max``, in the agent's own frame) and, optionally,
  ``reset(seeds)``, called before each batch of episodes (rows are then flock-major:
  flock ``b``'s agents are rows ``b N .. b N + N - 1``);
- from Python, a ``(label, factory)`` pair with a factory of that form.

A new policy is built for every condition (its layout and flock size differ).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from pathlib import Path

from flockenv.baselines import built_in_folder, built_in_names
from flockenv.config import FlockConfig

__all__ = ["LAW", "Contender", "contender", "contenders", "build"]

#: The reference every policy is scored against.
LAW = "vasarhelyi"


@dataclass(frozen=True)
class Contender:
    """A policy of the benchmark: its label on the scorecard, and how it is made: ``spec``
    (a name, a run folder or ``module:factory``) or a Python ``factory``."""

    label: str
    spec: str | None = None
    factory: object = None

    @property
    def source(self) -> str:
        if self.spec is not None:
            return self.spec
        f = self.factory
        return f"{getattr(f, '__module__', '?')}:{getattr(f, '__qualname__', type(f).__name__)}"

    @property
    def digest(self) -> str | None:
        """The sha256 of the files of the policy's folder (a run folder, a tuned set, the
        shipped ``pretrained``), so that ``--reuse`` never takes the cells of another model
        under the same name; None for a policy that is code (a scripted law, a factory)."""
        folder = self.folder
        return None if folder is None else folder_digest(folder)

    @property
    def folder(self) -> Path | None:
        """The folder the policy is loaded from (None: it is code)."""
        if self.spec is None or _is_outside(self.spec):
            return None
        if self.spec in built_in_names():   # a scripted law (None) or a shipped folder
            return built_in_folder(self.spec)
        return Path(self.spec) if Path(self.spec).is_dir() else None

    @property
    def trained(self) -> dict | None:
        """``{"recipe", "seed", "setup"}`` of the training run the policy comes from (its
        ``run.json``, read as data; ``setup`` a digest of its arguments but the seed), so
        that a scorecard can set the seeds of one setup side by side; None for a policy
        that is no training run, or one trained without a recipe."""
        from flockenv.training.recipe import PER_CALL
        from flockenv.training.runfolder import read_json

        path = None if self.folder is None else self.folder / "run.json"
        if path is None or not path.is_file():
            return None
        args = read_json(path, "run record").get("args", {})
        recipe, seed = args.get("recipe"), args.get("seed")
        if not isinstance(recipe, str) or isinstance(seed, bool) or not isinstance(seed, int):
            return None
        # the run's arguments but its seed and where it ran: equal for seeds of one setup
        setup = {k: v for k, v in args.items() if k not in ("seed", *PER_CALL)}
        text = json.dumps(setup, sort_keys=True, default=str)
        return {"recipe": recipe, "seed": seed,
                "setup": hashlib.sha256(text.encode()).hexdigest()[:16]}


def folder_digest(folder: Path) -> str:
    """sha256 over the names and bytes of the regular files directly in ``folder`` (its
    subfolders, checkpoints, are not read)."""
    h = hashlib.sha256()
    for f in sorted(p for p in Path(folder).iterdir() if p.is_file()):
        h.update(f.name.encode() + b"\0")
        h.update(hashlib.sha256(f.read_bytes()).digest())
    return h.hexdigest()


def _is_outside(spec: str) -> bool:
    from flockenv.training.policy import is_outside

    return is_outside(spec)


def contender(item) -> Contender:
    """A :class:`Contender` of a spec string or a ``(label, factory)`` pair."""
    if isinstance(item, Contender):
        return item
    if isinstance(item, tuple) and len(item) == 2 and isinstance(item[0], str) and callable(item[1]):
        return Contender(label=item[0], factory=item[1])
    if not isinstance(item, str) or not item:
        raise ValueError(f"a policy must be a name, a run folder, module:factory or a "
                         f"(label, factory) pair (got {item!r})")
    if _is_outside(item):
        return Contender(label=item, spec=item)
    from flockenv.training.policy import policy_label

    return Contender(label=policy_label(item), spec=item)


def contenders(items, references=(LAW,)) -> list[Contender]:
    """The ``references`` first (the paper's law by default), then each of ``items`` once
    (repeats dropped); labels must differ."""
    out: list[Contender] = []
    for c in [*map(contender, references), *map(contender, items)]:
        if any(o.label == c.label and o.source == c.source for o in out):
            continue
        if any(o.label == c.label for o in out):
            raise ValueError(f"two policies share the label {c.label!r} ({c.source}); "
                             "give run folders distinct names")
        out.append(c)
    return out


def build(c: Contender, config: FlockConfig, trust: bool = False):
    """``(policy, notes)``: contender ``c`` made for flocks of ``config``, and what the
    scorecard should say about how it flew (fields a trained model was not given)."""
    from flockenv.training.policy import TrainedPolicy, from_factory, load_policy

    if c.factory is not None:
        return from_factory(c.factory, config, c.source), []
    if _is_outside(c.spec):
        return load_policy(c.spec, config), []

    if c.spec not in built_in_names() and not Path(c.spec).exists():
        raise ValueError(f"policy {c.spec!r} is neither one of {', '.join(built_in_names())}, "
                         "an existing run folder, nor package.module:factory")
    policy = load_policy(c.spec, config, trust=trust, unseen="drop")
    notes = []
    if isinstance(policy, TrainedPolicy):
        if policy.unseen_fields:
            notes.append(f"trained without {', '.join(policy.unseen_fields)}: not given to it")
    return policy, notes
