"""The built-in observation fields, in layout order (:class:`~flockenv.task.spec.ObsField`).

Their groups are filled by fused loops in :mod:`flockenv.observation`: ``own`` (the agent's
velocity, its target and the arena wall, from its own GPS fix), ``obstacles``, ``commands``
(what the operator set: r0, v_flock, the formation) and ``neighbors`` (the delayed messages in neighbour
slots, nearest first).  A scenario's own fields come after these.  With
``obs_contract=True`` every one of them is present whatever the config (absent things are
0 with their mask 0), so one policy can fly every config.
"""

from __future__ import annotations

from flockenv.task.spec import ObsField

__all__ = ["FIELDS", "NEIGHBOR_FIELDS", "OBSTACLE_FIELDS"]


def _contract(cfg) -> bool:
    return cfg.obs.obs_contract


def _target_mask(cfg) -> bool:
    return cfg.target.target_kind == "leader" or _contract(cfg)


def _arena(cfg) -> bool:
    return cfg.arena.arena_shape != "none" or _contract(cfg)


def _obstacles(cfg) -> bool:
    return bool(cfg.arena.obstacle_circles or cfg.arena.obstacle_polygons) or _contract(cfg)


def _r0(cfg) -> bool:
    return bool(cfg.task.r0_schedule) or cfg.task.r0_range is not None or _contract(cfg)


def _v_flock(cfg) -> bool:
    return cfg.task.v_flock_range is not None or _contract(cfg)


FIELDS = (
    ObsField("own_velocity", "D", "own measured velocity / `v_max`", group="own", vector=True),
    ObsField("target", "D", "target (arena centre if none; 0 under `obs_contract` without a "
             "target) minus own measured position / `obs_pos_scale`", group="own", vector=True),
    ObsField("target_velocity", "D", "target velocity / `v_max` (0 for a static target)",
             group="own", vector=True),
    ObsField("target_mask", "1", "1 while there is a target to track (for a leader: once a "
             "leader message has arrived)", enabled=_target_mask, group="own",
             when="leader targets, `obs_contract`"),
    ObsField("wall", "D", "vector to the nearest wall / `obs_pos_scale`", enabled=_arena,
             group="own", when="walled arenas, `obs_contract`", vector=True),
    ObsField("wall_distance", "1", "signed distance to it (positive inside) / `obs_pos_scale`",
             enabled=_arena, group="own", when="walled arenas, `obs_contract`"),
    ObsField("wall_mask", "1", "1 when the arena has walls", enabled=_contract, group="own",
             when="`obs_contract`"),
    ObsField("obstacle", "D", "vector to the nearest obstacle surface / `obs_pos_scale`",
             enabled=_obstacles, group="obstacles", when="obstacles, `obs_contract`",
             vector=True),
    ObsField("obstacle_distance", "1", "signed distance to it (positive outside it) / "
             "`obs_pos_scale`", enabled=_obstacles, group="obstacles",
             when="obstacles, `obs_contract`"),
    ObsField("obstacle_mask", "1", "1 when there are obstacles", enabled=_contract,
             group="obstacles", when="`obs_contract`"),
    ObsField("r0", "1", "the current preferred distance / `obs_pos_scale`", enabled=_r0,
             group="commands", when="`r0_schedule`, `r0_range`, `obs_contract`"),
    ObsField("v_flock", "1", "the commanded flocking speed / `v_max`", enabled=_v_flock,
             group="commands", when="`v_flock_range`, `obs_contract`"),
    ObsField("formation", "3", "the commanded formation, one-hot over (grid, ring, line) "
             "(`flockenv.config.FORMATIONS`); all 0 without one", enabled=_contract,
             group="commands", when="`obs_contract`"),
    ObsField("v_rot", "1", "the commanded ring rotation speed / `v_max` (0 but in a ring)",
             enabled=_contract, group="commands", when="`obs_contract`"),
    ObsField("neighbor_rel_pos", "K*D", "per slot, nearest first: message position minus own "
             "measured position / `obs_pos_scale`", group="neighbors", vector=True),
    ObsField("neighbor_rel_vel", "K*D", "per slot: message velocity minus own measured "
             "velocity / `v_max`", group="neighbors", vector=True),
    ObsField("neighbor_age", "K", "per slot: age of the message (now − its fix time) / "
             "`obs_age_scale`", group="neighbors"),
    ObsField("neighbor_mask", "K", "per slot: 1 if it holds a neighbour (else the slot is all 0)",
             group="neighbors"),
)

#: The per-slot fields (K entries of their width each, field-major).
NEIGHBOR_FIELDS = tuple(f.name for f in FIELDS if f.group == "neighbors")

#: The fields an obstacle enables, a fixed one of the arena or a task's own
#: (:attr:`flockenv.task.spec.Task.owns_obstacles`).
OBSTACLE_FIELDS = ("obstacle", "obstacle_distance")
