"""Self-propelled flock of 10 copters in a 200 m square arena (the default scenario).

The flock should move together at ``v_flock`` without collisions and stay inside
the walls: the paper's SPP flocking in a bounded area (Fig. 4, daylight).
"""

NAME = "flocking"

DEFAULTS = dict(
    n_agents=10,
    max_seconds=60.0,
    arena_shape="square",
    arena_size=200.0,
    r0=10.0,
    v_flock=2.0,
    init_spacing=10.0,
    init_speed=1.0,
    w_speed=0.5,
)
