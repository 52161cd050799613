"""Paper Fig. 5: 9 copters follow a leader twice around a 60 m x 40 m rectangle in a grid.

The leader takes off from the centre of the rectangle and flies its waypoints at
1.6 m/s (the paper gives no speed: two 200 m laps and the 36 m climb-out then take
the ~260 s of the published flight).  Followers track the leader's radio messages
with r0 = 10 m and v0 = 2 m/s; the leader flies above them.
"""

from flockenv.scenarios.paths import IMPERFECTIONS
from flockenv.scenarios.paths import RECTANGLE_60x40 as _CORNERS

NAME = "fig5"

DEFAULTS = dict(
    n_agents=9,
    max_seconds=270.0,
    arena_shape="none",
    target_kind="leader",
    target_waypoints=((0.0, 0.0),) + _CORNERS * 2 + (_CORNERS[0],),
    target_loop=False,
    target_speed=1.6,
    formation="grid",
    r0=10.0,
    v_flock=0.0,
    v0=2.0,
    init_center=(0.0, 0.0),
    init_spacing=10.0,
    init_speed=0.0,
    w_target=1.0,
    **IMPERFECTIONS,
)
