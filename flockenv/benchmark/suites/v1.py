"""Suite v1: order and collisions.

32 conditions of the flocking task and its imperfections (delay, GPS error, noise, radio loss
and outages, flock size, arena, start, commanded r0 and speed, flight length, the formation
presets, faults) and the two controls, each flown 16 seeds; scored by Φ and collisions
(:data:`flockenv.evaluation.fly.SCORES`) against the paper's law.  Published: pinned in
``pins/v1.json``.
"""

from __future__ import annotations

from flockenv.benchmark.suite import CONTROL_RADIO, CONTROL_ROUTE, Suite, condition

_OBSTACLE = dict(arena_size=120.0, init_center=(-35.0, 0.0),
                 obstacle_circles=(((15.0, 0.0), 15.0),))

#: Its order is its seed blocks: append, never reorder (a change is a new version).
SUITE = Suite(
    name="flockenv-suite", version="v1", seeds=16, seconds=120.0, quick_seeds=4,
    quick_seconds=60.0,
    conditions=(
        condition("nominal", "nominal", quick=True,
                  note="the flocking scenario: 10 copters, 200 m square, 0.4 s delay, "
                       "1 m GPS error"),
        condition("delay-0", "delay", comm_delay=0.0, comm_jitter=0.0, note="radio delay 0 s"),
        condition("delay-0.5", "delay", comm_delay=0.5, note="radio delay 0.5 s (± 0.2 s)"),
        condition("delay-1", "delay", comm_delay=1.0, note="radio delay 1 s (± 0.2 s)"),
        condition("delay-1.5", "delay", comm_delay=1.5, note="radio delay 1.5 s (± 0.2 s)"),
        condition("delay-2", "delay", comm_delay=2.0, quick=True,
                  note="radio delay 2 s (± 0.2 s)"),
        condition("gps-0", "gps", gps_sigma=0.0, note="no GPS position error"),
        condition("gps-2", "gps", gps_sigma=2.0, note="GPS position error σ 2 m"),
        condition("gps-4", "gps", gps_sigma=4.0, quick=True, note="GPS position error σ 4 m"),
        condition("noise-0.8", "noise", noise_sigma=0.8, note="velocity noise σ 0.8 m²/s³ (4x)"),
        condition("loss-25", "radio", packet_loss=0.25, note="25 % of messages lost"),
        condition("loss-50", "radio", packet_loss=0.5, note="50 % of messages lost"),
        condition("outages", "radio", outage_rate=0.05, outage_duration=2.0,
                  note="radios go silent at 0.05 /s per copter for 2 s on average"),
        condition("size-5", "size", n_agents=5, note="5 copters"),
        condition("size-30", "size", n_agents=30,
                  note="30 copters (nominal is the 10-copter point)"),
        condition("size-100", "size", n_agents=100, note="100 copters"),
        condition("open-space", "arena", arena_shape="none", quick=True,
                  note="no walls, no target: nothing but the neighbours to fly by"),
        condition("square-80", "arena", arena_size=80.0, note="80 m square"),
        condition("circle-40", "arena", arena_shape="circle", arena_size=40.0,
                  note="circle of radius 40 m"),
        condition("ring", "arena", scenario="ring-arena",
                  note="ring-shaped area r_in 15 m, r_out 45 m (the paper's Fig. 7 arena)"),
        condition("obstacle", "arena", **_OBSTACLE,
                  note="120 m square with a 15 m radius pillar in the flock's way"),
        condition("dense-start", "start", init_spacing=3.0, quick=True,
                  note="take-off on a 3 m lattice (the collision distance)"),
        condition("sparse-start", "start", init_spacing=25.0, note="take-off on a 25 m lattice"),
        condition("r0-drawn", "commands", r0_range=(6.0, 16.0), quick=True,
                  note="r0 drawn per episode in [6, 16] m, observed"),
        condition("speed-drawn", "commands", v_flock_range=(1.0, 4.0),
                  note="v_flock drawn per episode in [1, 4] m/s, observed"),
        condition("long-flight", "long", seconds=600.0, note="600 s flights"),
        condition("tracking", "formation", scenario="tracking",
                  note="grid formation around a target moving on a 60 m x 40 m rectangle"),
        condition("fig5-grid", "formation", scenario="fig5", seconds=270.0,
                  note="the paper's Fig. 5: a grid behind a leader, two laps (270 s)"),
        condition("fig6-ring", "formation", scenario="fig6-ring", seconds=360.0,
                  note="the paper's Fig. 6: a rotating ring behind a leader, r0 stepped 7-17-7 m"),
        condition("lost-30", "faults", fault_lost_fraction=0.3, fault_lost_at=60.0,
                  note="30 % of the flock lost at 60 s"),
        condition("radio-faults", "faults", fault_rate_radio=0.01, fault_duration=10.0,
                  note="members' radios off (0.01 /s per copter, 10 s on average)"),
        condition("gps-jumps", "faults", gps_jump_size=10.0,
                  faults=((0, "gps_jump", 20.0, 30.0), (3, "gps_jump", 50.0, 60.0),
                          (6, "gps_jump", 80.0, 90.0), (9, "gps_jump", 100.0, 110.0)),
                  note="four members' GPS fixes jump 10 m for 10 s each"),
        condition("radio-off", "controls", control=CONTROL_RADIO, quick=True, comm_range=0.001,
                  note="control: no neighbour is heard, so a flocking policy's order must "
                       "collapse"),
        condition("shared-route", "controls", control=CONTROL_ROUTE, quick=True, seeds=16,
                  arena_shape="none",
                  note="control: open space, random initial headings; self-organised order picks "
                       "a new heading in every episode"),
    ),
)
