"""Paper Fig. 6: formations behind a leader while r0 is stepped 7 -> 17 -> 7 m.

``fig6-ring``: a ring rotating at v_rot = 2 m/s; ``fig6-line``: a line.  9 copters
follow a leader flying above them around a 60 m x 40 m rectangle at 1 m/s; r0 is
7 m, 17 m from t = 120 s and 7 m again from t = 240 s, as the paper's pilots
changed it by remote control (the copters observe the current r0).
"""

from flockenv.scenarios.paths import IMPERFECTIONS, RECTANGLE_60x40

_COMMON = dict(
    n_agents=9,
    max_seconds=360.0,
    arena_shape="none",
    target_kind="leader",
    target_waypoints=RECTANGLE_60x40,
    target_speed=1.0,
    r0=7.0,
    r0_schedule=((120.0, 17.0), (240.0, 7.0)),
    v_flock=0.0,
    v0=2.0,
    init_center=RECTANGLE_60x40[0],
    init_spacing=7.0,
    init_speed=0.0,
    w_target=1.0,
    **IMPERFECTIONS,
)

VARIANTS = (
    ("fig6-ring", dict(_COMMON, formation="ring", v_rot=2.0),
     "Paper Fig. 6, left: 9 copters in a ring rotating at 2 m/s behind a leader on the "
     "60 m x 40 m rectangle, r0 stepped 7 -> 17 -> 7 m."),
    ("fig6-line", dict(_COMMON, formation="line"),
     "Paper Fig. 6, bottom right: 9 copters in a line behind a leader on the 60 m x 40 m "
     "rectangle, r0 stepped 7 -> 17 -> 7 m."),
)
