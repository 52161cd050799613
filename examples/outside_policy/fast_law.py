"""The paper's law told to fly faster than commanded: a policy the speed control must flag.

    PYTHONPATH=examples/outside_policy flockenv benchmark fast_law:make --quick

It is the built-in ``vasarhelyi`` law, flown on an observation whose commanded speed
(the ``v_flock`` field of the contract) is multiplied by ``FACTOR``, so it flocks as the law
does at 1.75 times the speed it was asked for.  Benchmark v2 flags it "ignores the
commanded speed"; suite v1, which scores only order and collisions, cannot see it.
"""

from flockenv.baselines import VasarhelyiPolicy

FACTOR = 1.75


class FasterLaw:
    def __init__(self, config, layout, factor=FACTOR):
        self.law = VasarhelyiPolicy(config)
        self.speed = layout["v_flock"]
        self.factor = factor

    def reset(self, seeds):
        pass   # the law keeps no state between steps

    def act_batch(self, obs):
        told = obs.copy()
        told[:, self.speed] *= self.factor
        return self.law.act_batch(told)


def make(config, layout):
    return FasterLaw(config, layout)
