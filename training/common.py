"""What every training backend shares: the arguments of a run, its command line, and
the run folder's bookkeeping: one run a folder (refused when one is there, unless
``--resume`` continues it or ``--force`` starts afresh), one algorithm a folder, the
resumed run's recorded arguments, and the training curve."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path

from flockenv.training.recipe import RECIPES, load_recipe
from flockenv.training.limits import LAYER_WIDTH, MAX_DEPTH, NEAREST, Range
from flockenv.training.runfolder import RUN_JSON, clear_run_folder, holds_a_run, read_json

#: ``--arch`` choices (see :mod:`flockenv.training.extractors`).
ARCHS = ("mlp", "deepsets", "attention")

__all__ = ["ALGOS", "TrainArgs", "command_line", "prepare_run_folder", "resumed_args", "recipe_args",
           "plot_curve", "whole_rollouts"]

#: ``ppo``: stable-baselines3 (the ``train`` extra); ``rllib-ppo``: RLlib (the ``rllib`` extra).
ALGOS = ("ppo", "rllib-ppo")


@dataclass
class TrainArgs:
    """Arguments of a training run; the defaults are the ones the shipped policy used."""

    scenario: str = "flocking"
    algo: str = "ppo"
    timesteps: int = 2_000_000     # agent-steps (one per copter per decision)
    seed: int = 0
    out: str = "runs/ppo-flocking"
    overrides: dict = field(default_factory=dict)  # flat flock config overrides (--set)
    resume: bool = False           # continue the run in out from its latest snapshot
    force: bool = False            # out holds a run: remove its files and start afresh
    trust: bool = False            # rllib-ppo --resume: its checkpoint is pickles (see policy.py)
    # 16 flocks x 10 copters = 160 parallel slots: enough diverse experience per update,
    # and the batched core steps them all at once.
    num_envs: int = 16
    # 128 decisions (25.6 s of flight) per slot and update: 20,480 samples, long enough to
    # see the consequences of a turn or a near miss, short enough for frequent updates.
    n_steps: int = 128
    batch_size: int = 4096         # 5 minibatches per epoch
    n_epochs: int = 5              # samples are correlated across a flock: few passes
    learning_rate: float = 3e-4
    gamma: float = 0.99            # ~100-step (20 s) horizon: an approach and its recovery
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    log_std_init: float = -0.5     # initial action noise std 0.6 of the [-1, 1] action range
    net_arch: tuple = (64, 64)     # small: the shipped model stays a few hundred kB
    normalize: bool = True         # observations and rewards, running statistics
    checkpoint_every: int = 500_000
    threads: int = 1               # torch on 2 cores: one thread is faster
    progress: bool = True
    # rllib-ppo only.  Ray actors that sample, each with its share of the num_envs flocks
    # (0: the driver samples itself).  None means 1: sampling in an actor, as on a cluster, and
    # it runs on any machine; on a 2-core one 0, 1, 2 gave 7.6k, 6.7k, 10.3k agent-steps/s.
    num_env_runners: int | None = None
    address: str | None = None     # join the Ray cluster there (None: a local instance)
    # The network (ppo only): "mlp", SB3's MlpPolicy on the flat observation (it flies
    # another flock size by remapping onto its K slots, and normalises each input by
    # running statistics); "deepsets" or "attention", a features extractor over the
    # neighbour slots as a set (training/extractors.py), one network for any K, on the
    # observation's own scales (rewards are still normalised).
    arch: str = "mlp"
    hidden: int = 64               # set architectures: width of every encoding
    heads: int = 4                 # attention: heads (they divide hidden)
    # set architectures: read at most the nearest this many heard neighbours (None: every
    # one); the work of a copter follows the neighbours it reads
    nearest: int | None = None
    # Domain randomisation (ppo only): flocks of several configs trained together, each
    # member {"flocks": n, "set": {overrides on top of overrides}}; () is num_envs flocks of
    # one config.  With a mixture, num_envs is its flocks in all.  See training/domains.py.
    mixture: tuple = ()
    # The frame the network sees and acts in: "observed" (the env's) or "heading" (turned
    # to the copter's own velocity, training/heading.py): rotation-equivariant, so it has
    # no direction of its own that a flock sharing a frame could agree on.
    policy_frame: str = "observed"
    recipe: str | None = None      # the recipe these arguments came from (run.json records it)

    def __post_init__(self):
        _check_fields(self)
        if self.algo not in ALGOS:
            raise ValueError(f"algo must be one of {list(ALGOS)} (got {self.algo!r})")
        from flockenv.training.domains import check_mixture

        self.mixture = check_mixture(self.mixture)
        if self.mixture:
            flocks = sum(m["flocks"] for m in self.mixture)
            if self.num_envs not in (flocks, TrainArgs.num_envs):
                raise ValueError(f"num_envs must be the mixture's flocks in all, {flocks} "
                                 f"(got {self.num_envs}); a member's flocks say how many")
            self.num_envs = flocks
        if self.policy_frame not in ("observed", "heading"):
            raise ValueError(f"policy_frame must be one of ['observed', 'heading'] "
                             f"(got {self.policy_frame!r})")
        if self.arch not in ARCHS:
            raise ValueError(f"arch must be one of {list(ARCHS)} (got {self.arch!r})")
        if self.algo != "ppo" and (self.arch != "mlp" or self.mixture
                                   or self.policy_frame != "observed"):
            raise ValueError(f"arch, mixture and policy_frame apply to algo='ppo' only (got "
                             f"algo={self.algo!r})")
        if self.algo != "rllib-ppo":
            given = [n for n in ("num_env_runners", "address") if getattr(self, n) is not None]
            if given:
                raise ValueError(f"{' and '.join(given)} only apply to algo='rllib-ppo' "
                                 f"(got algo={self.algo!r})")
        if self.nearest is not None and self.arch == "mlp":
            raise ValueError(f"nearest applies to the set architectures {list(ARCHS[1:])} only "
                             f"(got arch='mlp')")
        if self.hidden % self.heads:
            raise ValueError(f"heads must divide hidden={self.hidden} (got {self.heads})")
        if self.address is not None and (not isinstance(self.address, str) or not self.address):
            raise ValueError(f"address must be a non-empty string such as 'auto' or "
                             f"'HOST:6379' (got {self.address!r})")


#: The values every numeric argument may take (None as well, for those of :data:`OPTIONAL`).
RANGES = {
    "timesteps": Range(1, integer=True), "seed": Range(0, 2**32 - 1, integer=True),
    "num_envs": Range(1, integer=True), "n_steps": Range(1, integer=True),
    "batch_size": Range(2, integer=True), "n_epochs": Range(1, integer=True),
    "learning_rate": Range(0, low_open=True), "gamma": Range(0, 1, low_open=True),
    "gae_lambda": Range(0, 1), "clip_range": Range(0, low_open=True), "ent_coef": Range(0),
    "log_std_init": Range(-20, 20), "checkpoint_every": Range(1, integer=True),
    "threads": Range(1, integer=True), "hidden": LAYER_WIDTH, "heads": LAYER_WIDTH,
    "num_env_runners": Range(0, integer=True), "nearest": NEAREST,
}
#: Arguments that may be None (not given).
OPTIONAL = ("num_env_runners", "address", "recipe", "nearest")
#: The arguments of each other kind (``net_arch`` and ``mixture`` are checked on their own).
KINDS = {bool: ("resume", "force", "trust", "progress", "normalize"),
         str: ("scenario", "algo", "out", "arch", "policy_frame", "address", "recipe"),
         dict: ("overrides",)}
_KIND_NAMES = {bool: "true or false", str: "a string", dict: "an object {name: value}"}


def _check_fields(args: TrainArgs) -> None:
    """Every argument of the kind and in the range it must be: a ValueError names it."""
    for name, allowed in RANGES.items():
        value = getattr(args, name)
        if value is not None or name not in OPTIONAL:
            allowed.check(name, value)
    for kind, names in KINDS.items():
        for name in names:
            value = getattr(args, name)
            if not isinstance(value, kind) and not (value is None and name in OPTIONAL):
                raise ValueError(f"{name} must be {_KIND_NAMES[kind]} (got {value!r})")
    net = args.net_arch
    if not (isinstance(net, (list, tuple)) and 1 <= len(net) <= MAX_DEPTH
            and all(LAYER_WIDTH.contains(n) for n in net)):
        raise ValueError(f"net_arch must be a list of 1 to {MAX_DEPTH} layer sizes, each "
                         f"{LAYER_WIDTH} (got {net!r})")
    args.net_arch = tuple(net)
    if not all(isinstance(k, str) for k in args.overrides):
        raise ValueError(f"overrides must be an object of config parameters (got {args.overrides!r})")
    from flockenv.config import make_config

    make_config(args.scenario, **args.overrides)   # a ValueError names a wrong one


def prepare_run_folder(args: TrainArgs) -> dict | None:
    """Make ``args.out`` ready for a run and return its record when resuming.

    A folder that holds a run is refused unless ``resume`` (continue it: its record is
    returned) or ``force`` (its run files are removed first); a run of the other
    algorithm is never continued; nothing to resume is an error, not a fresh start.
    """
    out = Path(args.out)
    if args.resume and args.force:
        raise ValueError("--resume continues the run in --out and --force starts it afresh: "
                         "give one of them")
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a run folder")
    found = holds_a_run(out) if out.is_dir() else []
    record = _read_record(out) if (out / RUN_JSON).exists() else None
    algo = (record or {}).get("args", {}).get("algo", "ppo") if record else None
    if algo is not None and algo != args.algo and not args.force:
        raise ValueError(f"{out} holds a run of algo {algo!r}; choose another out folder "
                         f"for algo {args.algo!r}")
    if args.resume:
        if record is None:
            raise ValueError(f"nothing to resume in {out}: it holds no {RUN_JSON} of flock "
                             f"train (leave out --resume to start a run there)")
        return record
    if found:
        if not args.force:
            shown = ", ".join(found[:4]) + (", ..." if len(found) > 4 else "")
            raise ValueError(f"{out} already holds a run ({shown}): --resume continues it, "
                             f"--force removes its files and starts afresh")
        clear_run_folder(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ValueError(f"cannot create the run folder {out}: {e.strerror}") from None
    return None


def _read_record(out: Path) -> dict:
    path = out / RUN_JSON
    record = read_json(path, "run record of flockenv train")
    if not isinstance(record, dict) or not isinstance(record.get("args"), dict):
        raise ValueError(f"{path} is not a run record of flockenv train: it has no 'args' object")
    return record


#: Arguments a resumed run takes from the call, not from the record.
_PER_CALL = ("timesteps", "out", "resume", "force", "trust", "progress", "threads", "address")


def resumed_args(args: TrainArgs, record: dict) -> TrainArgs:
    """The recorded run's arguments, with this call's ``timesteps`` (and the other
    per-call settings).  A setting given here that differs from both its default and
    the record is an error: ``--resume`` continues the run that was recorded."""
    recorded = record["args"]
    defaults = TrainArgs(algo=args.algo)
    merged, clashes = {}, []
    for f in dataclasses.fields(TrainArgs):
        mine = getattr(args, f.name)
        if f.name in _PER_CALL or f.name not in recorded:
            merged[f.name] = mine
            continue
        theirs = recorded[f.name]
        if _plain(mine) == _plain(theirs):
            merged[f.name] = mine
        elif _plain(mine) == _plain(getattr(defaults, f.name)):
            merged[f.name] = _tuples(theirs)
        else:
            clashes.append(f"{f.name} {theirs!r} (got {mine!r})")
    if clashes:
        raise ValueError(f"--resume continues the run recorded in {Path(args.out) / RUN_JSON}, "
                         f"which has {'; '.join(clashes)}: leave these out or start another run")
    return TrainArgs(**merged)


def command_line(args: TrainArgs) -> str:
    """The ``flockenv train`` command of ``args`` (a recipe's run: the recipe and what the
    call changed of it)."""
    if args.recipe is not None:
        try:
            theirs = _tuples(load_recipe(args.recipe)["args"].get("overrides", {}))
        except ValueError:
            theirs = {}
        sets = "".join(f" --set {k}={v}" for k, v in args.overrides.items()
                       if k not in theirs or theirs[k] != v)
        return (f"flockenv train --recipe {args.recipe} --timesteps {args.timesteps} "
                f"--seed {args.seed} --out {args.out}{sets}")
    sets = " ".join(f"--set {k}={v}" for k, v in args.overrides.items())
    extra = "".join([
        f" --arch {args.arch}" if args.arch != TrainArgs.arch else "",
        f" --num-envs {args.num_envs}" if args.num_envs != TrainArgs.num_envs and not args.mixture
        else "",
        f" --num-env-runners {args.num_env_runners}" if args.num_env_runners is not None else "",
        f" --address {args.address}" if args.address is not None else ""])
    return (f"flockenv train --scenario {args.scenario} --algo {args.algo} --timesteps {args.timesteps} "
            f"--seed {args.seed} --out {args.out}{extra} {sets}").strip()


def whole_rollouts(steps: int, rollout: int) -> int:
    """The agent-steps PPO trains when asked for ``steps`` more: it learns from whole
    rollouts of ``rollout`` agent-steps (every slot of every flock, ``n_steps`` each), so
    ``steps`` rounded up to a multiple of ``rollout`` (0 for none)."""
    return -(-max(steps, 0) // rollout) * rollout


def _plain(v):
    return json.loads(json.dumps(v))


def _tuples(v):
    """JSON's lists back into the tuples of the arguments and config values."""
    if isinstance(v, dict):
        return {k: _tuples(x) for k, x in v.items()}
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def plot_curve(run_dir) -> Path | None:
    """``curve.png`` from ``progress.csv``: episode return and flock Φ / collisions; None
    (and nothing written) when no episode has finished yet."""
    import csv

    path = Path(run_dir) / "progress.csv"
    if not path.exists():
        return None
    with open(path) as f:
        rows = [r for r in csv.DictReader(f) if r.get("rollout/ep_rew_mean")]
    if not rows:
        return None

    from flockenv import plots

    def col(name):
        return [float(r[name]) if r.get(name) not in (None, "") else float("nan") for r in rows]

    plots.training_curve(col("time/total_timesteps"), {
        "episode return per agent": col("rollout/ep_rew_mean"),
        "Φ (episode mean)": col("flock/phi_mean"),
        "collision events per episode": col("flock/collision_events"),
    }, path_out=Path(run_dir) / "curve.png")
    return Path(run_dir) / "curve.png"


def recipe_args(spec: str, overrides: dict | None = None, **given) -> TrainArgs:
    """:class:`TrainArgs` of recipe ``spec`` (see :mod:`flockenv.training.recipe`), with
    ``given`` (those not None) in place of its values and ``overrides`` on top of its
    overrides."""
    recipe = load_recipe(spec, known=[f.name for f in dataclasses.fields(TrainArgs)])
    args = {k: _tuples(v) for k, v in recipe["args"].items()}
    try:
        TrainArgs(**args)   # the recipe's own values, each in its range
    except ValueError as e:
        raise ValueError(f"recipe {recipe['path']}: {e}") from None
    args["overrides"] = {**args.get("overrides", {}), **(overrides or {})}
    args.update({k: v for k, v in given.items() if v is not None})
    args.setdefault("out", f"runs/{recipe['name']}")
    bundled = Path(recipe["path"]).resolve().parent == RECIPES
    return TrainArgs(**args, recipe=recipe["name"] if bundled else recipe["path"])
