"""Compiled inner loops of the simulator (numba, cached on disk after the first run).

:func:`substeps` flies every flock through one decision interval: the velocity
controller at every physics step, the GPS fixes and the radio broadcasts at their
ticks.  :func:`broadcast` is the one broadcast both :func:`substeps` and a reset
use.  All random numbers come in pre-drawn from each flock's own generator; the
arithmetic is the model of :mod:`flockenv.sim.core`, written out per copter.
"""

from __future__ import annotations

import math

import numba
import numpy as np

__all__ = ["substeps", "broadcast"]


@numba.njit(cache=True)
def broadcast(b, t, pos, fix_pos, fix_vel, fix_time, outage_until, silent, u_loss, u_jit,
              comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent,
              ring_arrival, ring_pos, ring_vel, ring_time, ring_head):
    """Flock ``b`` broadcasts every copter's latest fix at time ``t`` into its next ring slot.

    Receiver i hears sender j (i != j) if they are within ``comm_range``, the sender's
    radio is not in an outage, neither is ``silent``, and the packet is not lost
    (``u_loss[i, j] < P(d)`` loses it).  It arrives at ``fix_time + delay +
    (2 u_jit - 1) jitter``, never before ``t``.
    """
    M, D = pos.shape[1], pos.shape[2]
    slot = ring_head[b]
    for i in range(M):
        for j in range(M):
            arrival = np.inf
            if i != j and not silent[b, i] and not silent[b, j] and outage_until[b, j] <= t:
                d2 = 0.0
                for k in range(D):
                    diff = pos[b, j, k] - pos[b, i, k]
                    d2 += diff * diff
                d = math.sqrt(d2)
                if d <= comm_range:
                    lost = False
                    if packet_loss > 0.0:
                        p = packet_loss
                        if loss_exponent != 0.0:
                            p = packet_loss * (d / max(loss_distance, 1e-9)) ** loss_exponent
                        lost = u_loss[i, j] < p
                    if not lost:
                        arrival = max(fix_time[b] + delay + (2.0 * u_jit[i, j] - 1.0) * jitter, t)
            ring_arrival[slot, b, i, j] = arrival
    for m in range(M):
        for k in range(D):
            ring_pos[slot, b, m, k] = fix_pos[b, m, k]
            ring_vel[slot, b, m, k] = fix_vel[b, m, k]
    ring_time[slot, b] = fix_time[b]
    ring_head[b] = (slot + 1) % ring_arrival.shape[0]


@numba.njit(cache=True)
def substeps(pos, vel, v_cmd, gps_err_pos, gps_err_vel, fix_pos, fix_vel, fix_time, tick,
             noise, gps_xi, u_loss, u_jit, flying, silent, frozen, jump, outage_until,
             h, inv_tau, a_max, gps_ticks, comm_ticks, gps_a, gps_b, gps_va, gps_vb,
             comm_range, delay, jitter, packet_loss, loss_distance, loss_exponent,
             ring_arrival, ring_pos, ring_vel, ring_time, ring_head):
    """One decision of every flock, in place.  ``noise`` (B, n_sub, M, D) is pre-scaled;
    ``gps_xi`` (B, n_gps, 2, M, D) and ``u_loss``/``u_jit`` (B, n_bc, M, M) are consumed
    in order, one block per GPS fix and per broadcast."""
    B, M, D = pos.shape
    n_sub = noise.shape[1]
    acc = np.empty(D)
    for b in range(B):
        n_gps = 0
        n_bc = 0
        for s in range(n_sub):
            for m in range(M):
                if not flying[b, m]:  # a lost copter has landed
                    continue
                a2 = 0.0
                for k in range(D):
                    acc[k] = (v_cmd[b, m, k] - vel[b, m, k] - gps_err_vel[b, m, k]) * inv_tau
                    a2 += acc[k] * acc[k]
                scale = min(1.0, a_max / max(math.sqrt(a2), 1e-300))
                for k in range(D):
                    vel[b, m, k] += acc[k] * scale * h + noise[b, s, m, k]
                    pos[b, m, k] += vel[b, m, k] * h
            tick[b] += 1
            t = tick[b] * h
            if tick[b] % gps_ticks == 0:
                g = min(n_gps, gps_xi.shape[1] - 1)
                for m in range(M):
                    for k in range(D):
                        gps_err_pos[b, m, k] = gps_a * gps_err_pos[b, m, k] + gps_b * gps_xi[b, g, 0, m, k]
                        gps_err_vel[b, m, k] = gps_va * gps_err_vel[b, m, k] + gps_vb * gps_xi[b, g, 1, m, k]
                        if not frozen[b, m]:
                            fix_pos[b, m, k] = pos[b, m, k] + gps_err_pos[b, m, k] + jump[b, m, k]
                            fix_vel[b, m, k] = vel[b, m, k] + gps_err_vel[b, m, k]
                fix_time[b] = t
                n_gps += 1
            if tick[b] % comm_ticks == 0:
                j = min(n_bc, u_loss.shape[1] - 1)
                broadcast(b, t, pos, fix_pos, fix_vel, fix_time, outage_until, silent,
                          u_loss[b, j], u_jit[b, j], comm_range, delay, jitter, packet_loss,
                          loss_distance, loss_exponent, ring_arrival, ring_pos, ring_vel,
                          ring_time, ring_head)
                n_bc += 1
