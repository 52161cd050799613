"""What an agent sees: its own GPS fix, its target, the arena, and delayed neighbour messages.

Nothing here reads the true state: an observation is built from the agent's own
(held, noisy) GPS fix and from the latest radio messages it has received.  All
vectors are in the world frame.  Scales (so an MLP sees values of order one):

======================  ============  =========================================
field                   size          content / scale
======================  ============  =========================================
``own_velocity``        D             measured velocity / ``v_max``
``target``              D             target (or arena centre) minus measured position / ``obs_pos_scale``
``target_velocity``     D             target velocity / ``v_max`` (0 for a static target)
``target_mask``         1             leader target only: 1 once a leader message has arrived
``wall``                D             vector to the nearest arena boundary / ``obs_pos_scale``
``wall_distance``       1             signed distance to it (positive inside) / ``obs_pos_scale``
``obstacle``            D             with obstacles: vector to the nearest obstacle surface / ``obs_pos_scale``
``obstacle_distance``   1             signed distance to it (positive outside it) / ``obs_pos_scale``
``r0``                  1             with an ``r0_schedule`` only: the current r0 / ``obs_pos_scale``
``neighbor_rel_pos``    K*D           per slot: message position minus own measured position / ``obs_pos_scale``
``neighbor_rel_vel``    K*D           per slot: message velocity minus own measured velocity / ``v_max``
``neighbor_age``        K             per slot: age of the message (now - its GPS fix time) / ``obs_age_scale``
``neighbor_mask``       K             per slot: 1 if it holds a neighbour, else 0 (and the slot is all 0)
======================  ============  =========================================

Neighbour slots are sorted nearest first (by the measured distance) and hold every
copter whose latest message is younger than ``comm_timeout``.  The neighbour fields
are stored field-major: ``obs[layout["neighbor_rel_pos"]].reshape(K, D)``.
"""

from __future__ import annotations

import numba
import numpy as np

from flockenv.config import FlockConfig
from flockenv.sim import kernels

__all__ = ["obs_layout", "observe"]


def obs_layout(cfg: FlockConfig) -> dict[str, slice]:
    """Field name -> slice of the flat observation vector, in order."""
    D, K = cfg.physics.dim, cfg.n_neighbors
    sizes = [("own_velocity", D), ("target", D), ("target_velocity", D)]
    if cfg.target.target_kind == "leader":
        sizes.append(("target_mask", 1))
    if cfg.arena.arena_shape != "none":
        sizes += [("wall", D), ("wall_distance", 1)]
    if cfg.arena.obstacle_circles or cfg.arena.obstacle_polygons:
        sizes += [("obstacle", D), ("obstacle_distance", 1)]
    if cfg.task.r0_schedule:
        sizes.append(("r0", 1))
    sizes += [("neighbor_rel_pos", K * D), ("neighbor_rel_vel", K * D),
              ("neighbor_age", K), ("neighbor_mask", K)]
    layout, start = {}, 0
    for name, n in sizes:
        layout[name] = slice(start, start + n)
        start += n
    return layout


def observe(sim, st, layout: dict[str, slice], out: np.ndarray | None = None) -> np.ndarray:
    """(B, N, obs_dim) float32 observations of every agent of every flock (into ``out``,
    if given: each of its entries is written)."""
    c = sim.cfg
    B, N, K = sim.B, sim.N, c.n_neighbors
    ps, vs, ags = c.obs.obs_pos_scale, c.physics.v_max, c.obs.obs_age_scale
    t = sim.time(st)
    own_p, own_v = st.fix_pos[:, :N], st.fix_vel[:, :N]
    if out is None:
        out = np.empty((B, N, next(reversed(layout.values())).stop), dtype=np.float32)

    kind = c.target.target_kind
    if kind == "leader":
        tp, tv, tt = kernels.leader_messages(st.messages, N, N)
        known = tt > -np.inf                                              # (B, N)
        out[..., layout["target"]] = np.where(known[..., None], (tp - own_p) / ps, 0.0)
        out[..., layout["target_velocity"]] = np.where(known[..., None], tv / vs, 0.0)
        out[..., layout["target_mask"]] = known[..., None]
        tp = tv = np.zeros((B, own_p.shape[2]))
    else:
        tp, tv = sim.target_state(st)  # static point, arena centre or pre-loaded path
    has_wall = "wall" in layout
    sd, vec = sim.arena.wall(own_p, sim.par) if has_wall else (own_p[..., 0], own_p)
    wall, wall_d = (layout["wall"].start, layout["wall_distance"].start) if has_wall else (0, 0)
    _own_fields[sim.par](out, own_p, own_v, kind != "leader", tp, tv, has_wall, sd, vec, ps, vs,
                         layout["own_velocity"].start, layout["target"].start,
                         layout["target_velocity"].start, wall, wall_d)
    if "obstacle" in layout:
        sd, vec = sim.arena.obstacles(own_p)
        out[..., layout["obstacle"]] = vec / ps
        out[..., layout["obstacle_distance"]] = sd[..., None] / ps

    if "r0" in layout:
        out[..., layout["r0"]] = c.task.r0_at(t)[:, None, None] / ps
    if K == 0:
        return _without_lost(out, st, N)
    slots = kernels.Slots.pack(n_agents=N, slots=K, timeout=c.radio.timeout, pos_scale=ps,
                               vel_scale=vs, age_scale=ags, pos_at=layout["neighbor_rel_pos"].start,
                               vel_at=layout["neighbor_rel_vel"].start,
                               age_at=layout["neighbor_age"].start,
                               mask_at=layout["neighbor_mask"].start)
    sim.loops.neighbor_slots(out, st.messages, own_p, own_v, t, slots, sim.split)
    return _without_lost(out, st, N)


@kernels.across_cores
def _own_fields(out, own_p, own_v, has_target, target, target_v, has_wall, sd, vec, pos_scale,
                vel_scale, off_v, off_target, off_target_v, off_wall, off_wall_d):
    """The agent's own fields (the table above) of every observation, into ``out``:
    velocity, and the target's (B, D) position and velocity and the wall's distance ``sd``
    and vector ``vec`` when asked for."""
    B, N, D = own_p.shape
    for b in numba.prange(B):
        for i in range(N):
            for k in range(D):
                out[b, i, off_v + k] = own_v[b, i, k] / vel_scale
                if has_target:
                    out[b, i, off_target + k] = (target[b, k] - own_p[b, i, k]) / pos_scale
                    out[b, i, off_target_v + k] = target_v[b, k] / vel_scale
                if has_wall:
                    out[b, i, off_wall + k] = vec[b, i, k] / pos_scale
            if has_wall:
                out[b, i, off_wall_d] = sd[b, i] / pos_scale


def _without_lost(out: np.ndarray, st, n_agents: int) -> np.ndarray:
    """A lost copter (faults) observes nothing: its rows are zero."""
    if not st.alive.all():
        out *= st.alive[:, :n_agents, None]
    return out
