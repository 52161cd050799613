"""Paper Fig. 8: 100 copters in a 300 m square, random start, 1 s delay, 10 minutes.

Velocity noise sigma = 0.1, radio delay 1 s, r0 = 8 m, v_flock = 2 m/s; the
paper's law runs with C_frict = 30 m^2/s, D = 1 s^-2, dt = tau = 1 s.  The local
order Phi(r = 5 r0) (``phi_radius`` = 40 m, reported as ``phi_local``) is measured
against the communication range ``comm_range``, which the reproduction sweeps.

Fig. 8 is a simulation made with the group's own simulator, whose velocity controller is
the first-order relaxation (tau_ctrl = 1 s) with no reaction time of a base unit; its lag
is the 1 s radio delay.  So this preset flies with ``ctrl_latency = 0``.
"""

NAME = "fig8"

DEFAULTS = dict(
    n_agents=100,
    max_seconds=600.0,
    arena_shape="square",
    arena_size=300.0,
    noise_sigma=0.1,
    comm_delay=1.0,
    comm_jitter=0.0,
    ctrl_latency=0.0,
    comm_range=40.0,
    r0=8.0,
    v_flock=2.0,
    phi_radius=40.0,
    init_spacing=30.0,
    init_jitter=0.45,
    init_speed=1.0,
    w_speed=0.5,
)
