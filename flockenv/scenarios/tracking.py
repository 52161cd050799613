"""A flock of 10 copters follows a target moving around a 60 m x 40 m rectangle in a grid.

The target's path is pre-loaded on every copter (as the paper's waypoints were);
the flock should keep its centre on the target at ``r0`` spacing without
collisions.  No walls.  One lap takes 100 s at the target's 2 m/s.
"""

from flockenv.scenarios.paths import RECTANGLE_60x40

NAME = "tracking"

DEFAULTS = dict(
    n_agents=10,
    max_seconds=100.0,
    arena_shape="none",
    target_kind="path",
    target_waypoints=RECTANGLE_60x40,
    target_speed=2.0,
    formation="grid",
    r0=10.0,
    v_flock=0.0,
    v0=3.0,
    init_spacing=10.0,
    init_speed=0.0,
    w_target=1.0,
)
