"""The built-in reward terms (:class:`~flockenv.task.spec.RewardTerm`), computed together
from the true states by one fused loop in :mod:`flockenv.rewards` (the formation term, which
reads the whole flock's shape, after it)."""

from __future__ import annotations

from flockenv.task.spec import RewardTerm

__all__ = ["TERMS"]

TERMS = (
    RewardTerm("phi", "w_phi", "`w_phi` × Φᵢ, the mean cosine between the agent's velocity and "
               "those within `phi_radius` (default `comm_range`); 0 if none"),
    RewardTerm("collision", "w_collision", "−`w_collision` × copters it came within "
               "`r_collision` of during the step"),
    RewardTerm("wall", "w_wall", "−`w_wall` × distance outside the flight area (outside the "
               "arena or inside an obstacle) / `obs_pos_scale`"),
    RewardTerm("speed", "w_speed", "−`w_speed` × \\|\\|v\\| − `v_flock`\\| / `v_max`; 0 where "
               "`v_flock` is 0 (no commanded speed)"),
    RewardTerm("target", "w_target", "−`w_target` × distance beyond `target_radius` from the "
               "target / `obs_pos_scale` (its default: the commanded shape's reach at the "
               "current r0, a line's half length, a ring's radius, else the flock's packing "
               "radius); 0 without a target"),
    RewardTerm("spacing", "w_spacing", "−`w_spacing` × \\|d − r0\\| / r0, d the true distance "
               "to the closest other flying copter, r0 the current preferred distance "
               "(drawn or scheduled); 0 for a copter flying alone"),
    RewardTerm("formation", "w_formation", "−`w_formation` × the distance from the commanded "
               "ring (\\|x − c\\| − R, c the flying copters' centre, R = r0 / (2 sin(π / N)) "
               "at the current r0) or line (from the flying copters' best-fit line) / "
               "`obs_pos_scale`; 0 in a grid and without a formation"),
)
