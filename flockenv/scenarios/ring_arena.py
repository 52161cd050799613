"""Self-propelled flock of 10 copters in a ring-shaped area (r_in = 15 m, r_out = 45 m).

The walls leave no straight way out: the flock has to turn together, which it
does by swirling around the ring (the setting of the paper's Fig. 7).
"""

NAME = "ring-arena"

DEFAULTS = dict(
    n_agents=10,
    max_seconds=120.0,
    arena_shape="ring",
    arena_size=45.0,
    arena_inner_radius=15.0,
    r0=10.0,
    v_flock=2.0,
    init_center=(30.0, 0.0),
    init_spacing=7.0,
    init_speed=1.0,
    w_speed=0.5,
)
