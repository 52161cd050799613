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

import numpy as np


__all__ = ["REWARD_TERMS", "reward_terms"]

REWARD_TERMS = ("phi", "collision", "wall", "speed", "target")


def reward_terms(sim, st, data, outside_distance: np.ndarray) -> dict[str, np.ndarray]:
    """Each term of :data:`REWARD_TERMS` as a (B, N) array (already weighted), from the
    simulator's :class:`~flockenv.sim.core.StepData` of the step and the agents' distances
    outside the flight area."""
    c, N = sim.cfg, sim.N
    w = c.reward
    x, v = st.pos[:, :N], st.vel[:, :N]
    terms = {
        "phi": w.w_phi * data.phi_agent,  # lost copters are nobody's neighbours
        "collision": -w.w_collision * data.touched[:, :N],
        "wall": -w.w_wall * outside_distance / c.obs.obs_pos_scale,
        "speed": -w.w_speed * np.abs(np.linalg.norm(v, axis=-1) - c.task.v_flock) / c.physics.v_max,
    }
    if c.target.target_kind == "none":
        terms["target"] = np.zeros_like(terms["phi"])
    else:
        tp, _ = sim.target_state(st)
        d = np.linalg.norm(x - tp[:, None], axis=-1)
        terms["target"] = -w.w_target * np.maximum(0.0, d - c.target_radius) / c.obs.obs_pos_scale
    return {k: np.asarray(terms[k], dtype=np.float64) for k in REWARD_TERMS}
