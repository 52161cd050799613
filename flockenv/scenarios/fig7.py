"""Paper Fig. 7: a self-propelled flock of 9 in a ring-shaped area (r_in = 15 m, r_out = 45 m).

r0 = 10 m, v_flock = 2 m/s; 300 s, of which the paper shows three 90 s periods
after take-off.  The flock should organise itself into coherent swirling.
"""

NAME = "fig7"

DEFAULTS = dict(
    n_agents=9,
    max_seconds=300.0,
    arena_shape="ring",
    arena_size=45.0,
    arena_inner_radius=15.0,
    r0=10.0,
    v_flock=2.0,
    init_center=(30.0, 0.0),
    init_spacing=7.0,
    init_speed=0.0,
    w_speed=0.5,
)
