"""One decision of flight: the velocity controller and its noise at every physics step,
the GPS fixes, and the broadcasts at the radio's ticks (what the radio needs to work
out who heard them is noted in a :class:`~flockenv.sim.kernels.records.Sent`).  A
reset's first broadcast: :func:`send`.

Per physics step, the controller of the model (:mod:`flockenv.sim.core`, item 1; its
numpy definition :func:`flockenv.reference.controller_step`, which the tests hold these
loops to bit for bit), with ``v_desired`` the command in force (the copter's reaction
time: ``Commands.before`` up to physics step ``Physics.switch`` of the decision,
``Commands.now`` from it on), and every ``Clock.gps_ticks`` steps the errors advance
(``err = decay err + kick xi``) and a new fix ``true + err`` is taken, unless frozen.  The
normals ``xi`` are drawn in this order from the flock's stream.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from flockenv.jit import jit
from flockenv.sim.kernels.parts import flock_items, part_rows
from flockenv.sim.kernels.records import GPS, Clock, Commands, Flight, Held, Physics, Ring, Sent
from flockenv.sim.kernels.streams import standard_normal

__all__ = ["substeps", "send"]


@jit(inline="always")
def _send(b, t, next_word, flight, ring, sent):
    """Flock ``b`` broadcasts at time ``t``: every copter's latest fix goes into the next
    ring slot, and what the radio needs is noted in ``sent`` (the true positions, the
    time and the first of the ``2 M**2`` words of stream it draws from, ``next_word``);
    returns the next free word.  A fix broadcast again (no GPS update since) is not
    copied: ``ring.src`` points to the slot that first carried it, so merges read one
    copy."""
    pos = flight.pos
    M, D = pos.shape[1], pos.shape[2]
    ring_slots = ring.pos.shape[0]
    e = sent.count[b]
    sent.count[b] += 1
    sent.stream[b] = flight.rng_key[b]
    slot = ring.head[b]
    for m in range(M):
        for k in range(D):
            sent.positions[e, b, m, k] = pos[b, m, k]
    previous = (slot + ring_slots - 1) % ring_slots
    if ring.time[previous, b] == flight.fix_time[b]:
        ring.src[slot, b] = ring.src[previous, b]
    else:
        ring.src[slot, b] = slot
        for m in range(M):
            for k in range(D):
                ring.pos[slot, b, m, k] = flight.fix_pos[b, m, k]
                ring.vel[slot, b, m, k] = flight.fix_vel[b, m, k]
    ring.time[slot, b] = flight.fix_time[b]
    sent.time[e, b], sent.first_word[e, b], sent.slot[e, b] = t, next_word, slot
    ring.head[b] = (slot + 1) % ring_slots
    return next_word + np.uint64(2 * M * M)


@jit
def send(flocks, t, flight, ring, sent):
    """:func:`_send` for each of ``flocks`` (a reset's first broadcast)."""
    flight, ring, sent = Flight(*flight), Ring(*ring), Sent(*sent)
    counter = flight.rng_counter
    for b in flocks:
        counter[b] = _send(b, t, counter[b], flight, ring, sent)


@jit(inline="always")
def _cap(a2, a_max):
    """The factor that caps an acceleration of squared norm ``a2`` at ``a_max``:
    ``min(1, a_max / |a|)``.  A little under ``a_max**2`` the quotient is above 1 whatever
    its rounding, so the factor is 1 with no root or division: a copter stays below or at
    the cap for many physics steps, so the branch is mostly predicted."""
    if a2 <= (a_max * (1.0 - 1e-12)) ** 2:
        return 1.0
    return min(1.0, a_max / max(math.sqrt(a2), 1e-300))


@jit
def _fly(b0, b1, commands, held, flight, ring, sent, clock, physics, gps):
    """:func:`substeps` for flocks ``b0 .. b1 - 1``."""
    commands, held = Commands(*commands), Held(*held)
    flight, ring, sent = Flight(*flight), Ring(*ring), Sent(*sent)
    clock, physics, gps = Clock(*clock), Physics(*physics), GPS(*gps)
    pos, vel, tick = flight.pos, flight.vel, flight.tick
    gps_err_pos, gps_err_vel = flight.gps_err_pos, flight.gps_err_vel
    fix_pos, fix_vel, fix_time = flight.fix_pos, flight.fix_vel, flight.fix_time
    flying, frozen, jump = held.flying, held.frozen, held.jump
    dt, gps_ticks, comm_ticks = clock.dt, clock.gps_ticks, clock.comm_ticks
    inv_tau, a_max, noise = physics.inv_tau, physics.a_max, physics.noise
    before, now, switch = commands.before, commands.now, physics.switch
    pos_decay, pos_kick = gps.pos_decay, gps.pos_kick
    vel_decay, vel_kick = gps.vel_decay, gps.vel_kick
    M, D = pos.shape[1], pos.shape[2]
    acc = np.empty(D)
    for b in range(b0, b1):
        stream = flight.rng_key[b]
        word = flight.rng_counter[b]  # the next word of its stream
        sent.count[b] = 0
        to_gps, to_comm = gps_ticks - tick[b] % gps_ticks, comm_ticks - tick[b] % comm_ticks
        for s in range(clock.ticks):
            desired = before if s < switch else now
            for m in range(M):
                if not flying[b, m]:  # a lost copter has landed
                    continue
                if D == 2:  # the loop below in scalars (the same operations: a fifth faster)
                    v0, v1 = vel[b, m, 0], vel[b, m, 1]
                    a0 = (desired[b, m, 0] - v0 - gps_err_vel[b, m, 0]) * inv_tau
                    a1 = (desired[b, m, 1] - v1 - gps_err_vel[b, m, 1]) * inv_tau
                    a2 = 0.0 + a0 * a0
                    a2 += a1 * a1
                    scale = _cap(a2, a_max)
                    z, word = standard_normal(stream, word)
                    v0 += a0 * scale * dt + noise * z
                    z, word = standard_normal(stream, word)
                    v1 += a1 * scale * dt + noise * z
                    vel[b, m, 0], vel[b, m, 1] = v0, v1
                    pos[b, m, 0] += v0 * dt
                    pos[b, m, 1] += v1 * dt
                    continue
                a2 = 0.0
                for k in range(D):
                    acc[k] = (desired[b, m, k] - vel[b, m, k] - gps_err_vel[b, m, k]) * inv_tau
                    a2 += acc[k] * acc[k]
                scale = _cap(a2, a_max)
                for k in range(D):
                    z, word = standard_normal(stream, word)
                    vel[b, m, k] += acc[k] * scale * dt + noise * z
                    pos[b, m, k] += vel[b, m, k] * dt
            tick[b] += 1
            t = tick[b] * dt
            to_gps -= 1
            to_comm -= 1
            if to_gps == 0:  # (counted down: no division a physics step)
                to_gps = gps_ticks
                for m in range(M):
                    for k in range(D):
                        z, word = standard_normal(stream, word)
                        gps_err_pos[b, m, k] = pos_decay * gps_err_pos[b, m, k] + pos_kick * z
                        z, word = standard_normal(stream, word)
                        gps_err_vel[b, m, k] = vel_decay * gps_err_vel[b, m, k] + vel_kick * z
                        if not frozen[b, m]:
                            fix_pos[b, m, k] = pos[b, m, k] + gps_err_pos[b, m, k] + jump[b, m, k]
                            fix_vel[b, m, k] = vel[b, m, k] + gps_err_vel[b, m, k]
                fix_time[b] = t
            if to_comm == 0:
                to_comm = comm_ticks
                word = _send(b, t, word, flight, ring, sent)
        flight.rng_counter[b] = word


def substeps(commands, held, flight, ring, sent, clock, physics, gps):
    """One decision (``clock.ticks`` physics steps) of every flock, in place, under the
    desired velocities ``commands`` (``before`` up to physics step ``physics.switch``,
    ``now`` from it on) and the faults ``held``: the velocity
    controller, the GPS fixes and, at the radio's ticks, the broadcasts (:func:`_send`;
    :func:`~flockenv.sim.kernels.listen_pairs` and :func:`~flockenv.sim.kernels.hear`
    work out who heard them).  The diffusion noise and the GPS error innovations are
    drawn in order from each flock's stream, from word ``flight.rng_counter[b]`` on, each
    broadcast taking a block."""
    B, M = Commands(*commands).now.shape[:2]
    n_items = flock_items(B, M)
    for item in numba.prange(n_items):
        b0, b1 = part_rows(item, n_items, B)
        _fly(b0, b1, commands, held, flight, ring, sent, clock, physics, gps)
