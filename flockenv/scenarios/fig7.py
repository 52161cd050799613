"""Paper Fig. 7: a self-propelled flock of 9 in a ring-shaped area (r_in = 15 m, r_out = 45 m).

The ``ring-arena`` scenario with 9 copters taking off at rest, for 300 s, of which
the paper shows three 90 s periods after take-off (r0 = 10 m, v_flock = 2 m/s).
The flock should organise itself into coherent swirling.
"""

from flockenv.scenarios import ring_arena
from flockenv.scenarios.paths import IMPERFECTIONS

NAME = "fig7"

DEFAULTS = dict(ring_arena.DEFAULTS, n_agents=9, max_seconds=300.0, init_speed=0.0,
                **IMPERFECTIONS)
