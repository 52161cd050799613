"""The built-in observation fields, in layout order (:class:`~flockenv.task.spec.ObsField`).

Their groups are filled by fused loops in :mod:`flockenv.observation`: ``own`` (the agent's
velocity, its target and the arena wall, from its own GPS fix), ``obstacles``, ``r0`` and
``neighbors`` (the delayed messages in neighbour slots, nearest first).  A scenario's own
fields come after these.
"""

from __future__ import annotations

from flockenv.task.spec import ObsField

__all__ = ["FIELDS", "NEIGHBOR_FIELDS"]


def _leader(cfg) -> bool:
    return cfg.target.target_kind == "leader"


def _arena(cfg) -> bool:
    return cfg.arena.arena_shape != "none"


def _obstacles(cfg) -> bool:
    return bool(cfg.arena.obstacle_circles or cfg.arena.obstacle_polygons)


def _r0(cfg) -> bool:
    return bool(cfg.task.r0_schedule)


FIELDS = (
    ObsField("own_velocity", "D", "own measured velocity / `v_max`", group="own"),
    ObsField("target", "D", "target (arena centre if none) minus own measured position / "
             "`obs_pos_scale`", group="own"),
    ObsField("target_velocity", "D", "target velocity / `v_max` (0 for a static target)",
             group="own"),
    ObsField("target_mask", "1", "1 once a leader message has arrived", enabled=_leader,
             group="own", when="leader targets"),
    ObsField("wall", "D", "vector to the nearest wall / `obs_pos_scale`", enabled=_arena,
             group="own", when="walled arenas"),
    ObsField("wall_distance", "1", "signed distance to it (positive inside) / `obs_pos_scale`",
             enabled=_arena, group="own", when="walled arenas"),
    ObsField("obstacle", "D", "vector to the nearest obstacle surface / `obs_pos_scale`",
             enabled=_obstacles, group="obstacles", when="obstacles"),
    ObsField("obstacle_distance", "1", "signed distance to it (positive outside it) / "
             "`obs_pos_scale`", enabled=_obstacles, group="obstacles", when="obstacles"),
    ObsField("r0", "1", "the current preferred distance / `obs_pos_scale`", enabled=_r0,
             group="r0", when="an `r0_schedule`"),
    ObsField("neighbor_rel_pos", "K*D", "per slot, nearest first: message position minus own "
             "measured position / `obs_pos_scale`", group="neighbors"),
    ObsField("neighbor_rel_vel", "K*D", "per slot: message velocity minus own measured "
             "velocity / `v_max`", group="neighbors"),
    ObsField("neighbor_age", "K", "per slot: age of the message (now − its fix time) / "
             "`obs_age_scale`", group="neighbors"),
    ObsField("neighbor_mask", "K", "per slot: 1 if it holds a neighbour (else the slot is all 0)",
             group="neighbors"),
)

#: The per-slot fields (K entries of their width each, field-major).
NEIGHBOR_FIELDS = tuple(f.name for f in FIELDS if f.group == "neighbors")
