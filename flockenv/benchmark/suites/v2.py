"""Suite v2: the whole task.

v1's conditions (the same configs and seed blocks) and six of its own (Fig. 6's line, a faster
target, an obstacle field, a predator, 1,000 copters, 3D flight), scored by every score of
:mod:`flockenv.scoring` a condition has, under win rule v2, against the analytic references.
Published: pinned in ``pins/v2.json``.
"""

from __future__ import annotations

from flockenv.benchmark.suite import Suite, condition, with_quick
from flockenv.benchmark.suites import v1

#: v2's quick subset among v1's conditions (v1's quick flags are v1's)
_V2_QUICK = ("nominal", "delay-2", "open-space", "r0-drawn", "speed-drawn", "tracking",
             "fig5-grid", "radio-off", "shared-route")
_FIELD = dict(obstacle_circles=(((45.0, 0.0), 8.0), ((-40.0, 45.0), 8.0), ((5.0, 60.0), 8.0),
                                ((-10.0, -55.0), 8.0), ((-60.0, -30.0), 8.0),
                                ((60.0, -60.0), 8.0), ((55.0, 55.0), 8.0)))

#: v1's conditions (the same configs, in the same order, so the
#: same seed blocks), then what v1 lacks; scored by every score of :mod:`flockenv.scoring`
#: that a condition has, under win rule v2, against the analytic references.  Its order is
#: its seed blocks: append, never reorder.
SUITE = Suite(
    name="flockenv-suite", version="v2", seeds=16, seconds=120.0, quick_seeds=4,
    quick_seconds=60.0, scores="task",
    references=("vasarhelyi", "vasarhelyi2018", "vasarhelyi-tuned", "vasarhelyi2018-tuned"),
    conditions=tuple(with_quick(c, c.name in _V2_QUICK) for c in v1.SUITE.conditions) + (
        condition("fig6-line", "formation", scenario="fig6-line", seconds=360.0,
                  note="the paper's Fig. 6: a line behind a leader, r0 stepped 7-17-7 m"),
        condition("tracking-fast", "formation", scenario="tracking", target_speed=4.0,
                  note="tracking a target twice as fast (4 m/s) on the 60 m x 40 m rectangle"),
        condition("obstacle-field", "arena", **_FIELD,
                  note="200 m square with seven pillars of radius 8 m scattered in it"),
        condition("predator", "predator", scenario="predator",
                  note="a predator at 3 m/s hunts the nearest copter; seen within 40 m"),
        condition("size-1000", "size", n_agents=1000, arena_size=600.0, seconds=60.0, seeds=3,
                  note="1,000 copters in a 600 m square, 60 s, 3 seeds"),
        condition("flight-3d", "dimension", dim=3,
                  note="3D flight (dim=3): the 200 m cube; a model trained in 2D cannot fly it"),
    ),
)
