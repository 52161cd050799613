"""Per-agent reward terms, computed from the true states after a decision step.

The reward of agent ``i`` is the sum of these terms (weights in :class:`RewardConfig`):

=============  ==============================================================
term           value
=============  ==============================================================
``phi``        ``w_phi * Phi_i``: mean cosine between the agent's true velocity and
               those of the agents within ``phi_radius`` (0 if none), eq. 10 made local
``collision``  ``-w_collision * n_i``: ``n_i`` copters the agent was in collision with
               (closer than ``r_collision``) at any time during the step
``wall``       ``-w_wall * d_out / obs_pos_scale``: distance outside the flight area
               (outside the arena or inside an obstacle), 0 inside
``speed``      ``-w_speed * | |v_i| - v_flock | / v_max``
``target``     ``-w_target * max(0, |x_i - x_target| - target_radius) / obs_pos_scale``;
               0 when there is no target
=============  ==============================================================
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flockenv.jit import across_cores

__all__ = ["REWARD_TERMS", "reward_terms"]

REWARD_TERMS = ("phi", "collision", "wall", "speed", "target")


def reward_terms(sim, st, data, signed_distance: np.ndarray, flying: np.ndarray):
    """(terms, reward, outside): each term of :data:`REWARD_TERMS` as a (B, N) array
    (already weighted; 0 for an agent lost before the step, ``flying`` False), their sum,
    and each agent's distance outside the flight area (0 inside, and for a lost copter:
    :func:`flockenv.metrics.arena_exits`), from the simulator's
    :class:`~flockenv.sim.core.StepData` of the step and the agents' signed distances to
    the edge of the flight area (positive inside)."""
    c = sim.cfg
    w = c.reward
    B, N = signed_distance.shape
    out, reward, outside = np.empty((len(REWARD_TERMS), B, N)), np.empty((B, N)), np.empty((B, N))
    has_target = c.target.target_kind != "none"
    tp = sim.target_state(st)[0] if has_target else np.zeros((B, st.pos.shape[2]))
    _terms[sim.par](st.pos, st.vel, st.alive, data.touched, data.phi_agent, signed_distance,
                    flying, has_target, tp, w.w_phi, w.w_collision, w.w_wall, w.w_speed,
                    w.w_target, c.obs.obs_pos_scale, c.physics.v_max, c.task.v_flock,
                    c.target_radius, out, reward, outside)
    return dict(zip(REWARD_TERMS, out)), reward, outside


@across_cores
def _terms(pos, vel, alive, touched, phi_agent, sd, flying, has_target, target, w_phi,
           w_collision, w_wall, w_speed, w_target, pos_scale, v_max, v_flock, target_radius, out,
           reward, outside):
    """The table above, per agent, into ``out`` (terms, B, N) and ``reward`` (B, N), and
    the distance outside the flight area into ``outside`` (B, N)."""
    B, N = reward.shape
    D = pos.shape[2]
    for b in numba.prange(B):
        for i in range(N):
            s2 = 0.0
            d2 = 0.0
            for k in range(D):
                s2 += vel[b, i, k] * vel[b, i, k]
                diff = pos[b, i, k] - target[b, k]
                d2 += diff * diff
            outside[b, i] = max(0.0, -sd[b, i]) if alive[b, i] else 0.0
            t = (w_phi * phi_agent[b, i],
                 -w_collision * touched[b, i],
                 -w_wall * outside[b, i] / pos_scale,
                 -w_speed * abs(math.sqrt(s2) - v_flock) / v_max,
                 -w_target * max(0.0, math.sqrt(d2) - target_radius) / pos_scale
                 if has_target else 0.0)
            total = 0.0
            for k in range(len(t)):
                v = t[k] if flying[b, i] else t[k] * 0.0
                out[k, b, i] = v
                total += v
            reward[b, i] = total
