"""What a run trains on: one config's flocks, or a mixture of configs (domain randomisation).

A config holds one value of each parameter for a whole batch of flocks, so randomising
over what the benchmark varies (radio delay, GPS error, wind, packet loss, flock size,
start spacing, arena) is a mixture: :class:`flockenv.vector.MixtureVecEnv` steps the
flocks of several configs side by side, each member ``{"flocks": n, "set": {...}}`` being
``n`` flocks of ``make_config(scenario, **overrides, **set)`` (the member's own
``scenario`` if it names one: the run's overrides apply to it too).  What varies within a
config is drawn per episode by the config itself (``r0_range``, ``v_flock_range``, the
start headings).

Root seeds: a run's flocks are seeded ``seed, seed + 1, ...`` (one each), and the
segment of a resumed run that follows ``s`` earlier segments starts at ``seed + s *
flocks``, so that it flies new episodes; all of them stay below the benchmark's first
evaluation seed (:data:`flockenv.benchmark.suite.EVAL_SEED_BASE`), or the run is refused.
"""

from __future__ import annotations

__all__ = ["check_mixture", "member_configs", "training_env", "root_seed", "EVAL_SEED_BASE"]

#: Training and tuning seeds are below this (the benchmark's evaluation seeds start here).
EVAL_SEED_BASE = 10_000
_MEMBER_KEYS = {"flocks", "set", "name", "scenario"}


def check_mixture(mixture) -> tuple:
    """``mixture`` as a tuple of members ``{"flocks": int >= 1, "set": {key: value}}`` (and
    optionally a ``name`` and a ``scenario`` of its own instead of the run's); a ValueError
    names what is wrong."""
    if mixture is None:
        return ()
    if isinstance(mixture, (str, bytes, dict)) or not isinstance(mixture, (tuple, list)):
        raise ValueError(f"mixture must be a list of members {{'flocks': n, 'set': {{...}}}} "
                         f"(got {mixture!r})"[:300])
    out = []
    for i, m in enumerate(mixture):
        if not isinstance(m, dict) or "flocks" not in m or set(m) - _MEMBER_KEYS:
            raise ValueError(f"mixture[{i}] must be {{'flocks': n, 'set': {{...}}}} with an "
                             f"optional 'name' and 'scenario' (got {m!r})"[:300])
        n = m["flocks"]
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"mixture[{i}] flocks must be an integer >= 1 (got {n!r})")
        sets = m.get("set", {})
        if not isinstance(sets, dict) or not all(isinstance(k, str) for k in sets):
            raise ValueError(f"mixture[{i}] set must be an object of config overrides "
                             f"(got {sets!r})"[:300])
        if "scenario" in m and not isinstance(m["scenario"], str):
            raise ValueError(f"mixture[{i}] scenario must be a scenario name (got {m['scenario']!r})")
        out.append({"flocks": n, "set": dict(sets),
                    **{k: str(m[k]) for k in ("name", "scenario") if k in m}})
    return tuple(out)


def member_configs(args) -> list:
    """``[(flocks, FlockConfig), ...]``: the members of ``args`` (TrainArgs), or one member
    of ``num_envs`` flocks of the run's config."""
    from flockenv.config import make_config

    if not args.mixture:
        return [(args.num_envs, make_config(args.scenario, **args.overrides))]
    out = []
    for i, m in enumerate(args.mixture):
        try:
            out.append((m["flocks"], make_config(m.get("scenario", args.scenario),
                                                 **{**args.overrides, **m["set"]})))
        except ValueError as e:
            raise ValueError(f"mixture[{i}]{' (' + m['name'] + ')' if 'name' in m else ''}: "
                             f"{e}") from None
    return out


def root_seed(seed: int, flocks: int, segment: int) -> int:
    """The first root seed of segment ``segment`` (0 for a fresh run) of a run of
    ``flocks`` flocks seeded ``seed``; refused when its seeds reach the evaluation ones."""
    first = seed + segment * flocks
    if first + flocks > EVAL_SEED_BASE:
        raise ValueError(f"this run's flocks would fly root seeds {first} .. {first + flocks - 1} "
                         f"(seed {seed}, {flocks} flocks, segment {segment}); training seeds "
                         f"must stay below {EVAL_SEED_BASE}, where the benchmark's evaluation "
                         f"seeds start: choose a smaller --seed")
    return first


def training_env(args):
    """The VecEnv of ``args``: a :class:`~flockenv.vector.FlockVecEnv`, or a
    :class:`~flockenv.vector.MixtureVecEnv` of its members."""
    from flockenv.vector import FlockVecEnv, MixtureVecEnv

    members = member_configs(args)
    if not args.mixture:
        flocks, config = members[0]
        return FlockVecEnv(config, flocks)
    try:
        return MixtureVecEnv([FlockVecEnv(c, n) for n, c in members])
    except ValueError as e:
        raise ValueError(f"mixture: {e}") from None
