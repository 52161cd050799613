"""The simulator's sensor and actuator models, one short numpy function each.

The simulator flies these models in compiled loops (:mod:`flockenv.sim.kernels`),
fast but long; this module states each once more as the readable definition that
the tests hold those loops to, number for number (as :mod:`flockenv.metrics` is for
the pass over pairs).  Every function works on arrays with any leading dimensions
(flocks, copters, ...) and takes the random numbers it needs as arguments: standard
normals ``xi``/``z``, uniforms ``u`` in [0, 1).  Which word of a flock's random
stream feeds which number is the simulator's business (see ``tests/test_reference.py``).

At a reset the GPS errors are drawn from their stationary law (:func:`stationary_error`),
the fix is the true state plus the error, and every copter broadcasts it at t = 0 (the
merge of decision 0 takes in what has arrived by then).  Then one decision of
``n_sub`` physics steps of ``h`` goes, in order:

1. every physics step, every copter that flies (not lost): :func:`controller_step`;
2. after a step that ends a GPS period, every copter (a lost one too): both errors
   take a :func:`gps_error_step`, then a new :func:`gps_fix` is taken;
3. after a step that ends a radio period: every copter broadcasts its latest fix;
   :func:`heard`, :func:`nearest` and :func:`arrival_time` say who gets it and when,
   :func:`merge_decision` which decision's merge takes it in;
4. at the decision's end: each receiver holds, per sender, the newest fix merged
   (:func:`held_messages`), of which observations show those younger than
   ``comm_timeout`` (:func:`shown`); then radio outages begin (:func:`outage_step`).

Faults (:func:`active_faults`) are read at the decision's start and held through it.
Shapes: positions and velocities ``(..., M, D)``; pair arrays ``(..., M, M)`` indexed
``[receiver i, sender j]``; per-broadcast arrays carry a broadcast axis ``E`` before
the copters.  Where the compiled loops round an expression in a particular order, the
code below rounds it the same way (noted where it matters), so the two agree exactly.
"""

from __future__ import annotations

import math

import numpy as np

from flockenv.config import FAULT_KINDS

__all__ = [
    "acceleration",
    "controller_step",
    "gps_coefficients",
    "stationary_error",
    "gps_error_step",
    "gps_fix",
    "pair_squared_distance",
    "in_range",
    "loss_probability",
    "heard",
    "nearest",
    "arrival_time",
    "merge_decision",
    "held_messages",
    "shown",
    "outage_probability",
    "outage_step",
    "active_faults",
    "CLOCK_TOL",
]

#: An arrival at most ``CLOCK_TOL * h`` after a decision's time is taken in by that
#: decision's merge (so ``t_fix + comm_delay == t`` never misses it by a rounding).
CLOCK_TOL = 1e-6


def _squared_norm(v: np.ndarray) -> np.ndarray:
    """``|v|**2`` over the last axis, summed axis by axis in order (as the loops add it)."""
    s = v[..., 0] * v[..., 0]
    for k in range(1, v.shape[-1]):
        s = s + v[..., k] * v[..., k]
    return s


# --------------------------------------------------------------------- actuator


def acceleration(v_des, v, err_vel, *, tau_ctrl: float, a_max: float) -> np.ndarray:
    """The velocity controller's command, ``(..., D)``::

        a = (v_des - v_measured) / tau_ctrl,   v_measured = v + e_v,
        a <- a * min(1, a_max / |a|)            (norm capped at a_max)

    ``e_v`` (``err_vel``) is the GPS velocity error in force: the controller regulates
    what it measures.  (Rounded as the loops do: ``((v_des - v) - e_v) * (1 / tau)``.)
    """
    a = (v_des - v - err_vel) * (1.0 / tau_ctrl)
    norm = np.sqrt(_squared_norm(a))[..., None]
    return a * np.minimum(1.0, a_max / np.maximum(norm, 1e-300))


def controller_step(x, v, v_des, err_vel, xi, *, h: float, tau_ctrl: float, a_max: float,
                    noise_sigma: float, flying=None) -> tuple[np.ndarray, np.ndarray]:
    """One physics step of every copter: ``(x, v)`` after it::

        v <- v + a h + sqrt(2 noise_sigma h) xi,    x <- x + v h   (the new v)

    with ``a`` the :func:`acceleration` and ``xi`` ``(..., M, D)`` standard normals.
    A copter not ``flying`` (``(..., M)`` bool; lost) has landed: it stays where it is,
    at rest, and draws no noise (its ``xi`` is ignored).
    """
    a = acceleration(v_des, v, err_vel, tau_ctrl=tau_ctrl, a_max=a_max)
    v_new = v + (a * h + math.sqrt(2.0 * noise_sigma * h) * xi)
    x_new = x + v_new * h
    if flying is None:
        return x_new, v_new
    f = np.asarray(flying, bool)[..., None]
    return np.where(f, x_new, x), np.where(f, v_new, 0.0)


def command_in_force(issued: list, start: np.ndarray, tick: int, *, lag_ticks: int,
                     n_sub: int) -> np.ndarray:
    """The desired velocity the controller follows in the physics step from ``tick``: the
    base unit reacts ``lag_ticks`` physics steps late, so it is the command of decision
    ``(tick - lag_ticks) // n_sub`` (``issued[k]``, ``n_sub`` steps a decision); before
    the first command takes effect, the start velocity, as if it had been commanded."""
    k = (tick - lag_ticks) // n_sub
    return start if k < 0 else issued[k]


# -------------------------------------------------------------------------- GPS


def gps_coefficients(*, period: float, tau: float, sigma: float) -> tuple[float, float]:
    """``(a, b)`` of the exact discretisation of an Ornstein-Uhlenbeck error of
    correlation time ``tau`` and stationary std ``sigma`` at the GPS ``period``::

        a = exp(-period / tau),   b = sigma sqrt(1 - a**2)

    (``period`` is a whole number of physics steps, ``gps_ticks * h``.)
    """
    a = math.exp(-period / tau)
    return a, sigma * math.sqrt(1 - a ** 2)


def stationary_error(z, sigma: float) -> np.ndarray:
    """A GPS error drawn from its stationary law, ``e = sigma z`` (``N(0, sigma**2)`` per
    axis): errors start so, and :func:`gps_error_step` keeps the law, since
    ``a**2 sigma**2 + b**2 = sigma**2``."""
    return sigma * np.asarray(z, float)


def gps_error_step(err, z, a: float, b: float) -> np.ndarray:
    """The error one GPS period later: ``e <- a e + b z`` (``z`` standard normals)."""
    return a * err + b * z


def gps_fix(x, v, err_pos, err_vel, fix_pos, fix_vel, *, frozen=None, jump=None):
    """The new fix ``(fix_pos, fix_vel)``, taken at a GPS update and held until the next::

        fix_pos = x + e_x (+ jump),   fix_vel = v + e_v

    ``jump`` ``(..., M, D)`` is the offset of a ``gps_jump`` fault in force; a copter
    whose GPS is ``frozen`` (``(..., M)`` bool, ``gps_freeze``) keeps the fix it had
    (``fix_pos``, ``fix_vel``).  Its errors go on evolving all the same.
    """
    new_pos = x + err_pos + (0.0 if jump is None else jump)
    new_vel = v + err_vel
    if frozen is None:
        return new_pos, new_vel
    f = np.asarray(frozen, bool)[..., None]
    return np.where(f, fix_pos, new_pos), np.where(f, fix_vel, new_vel)


# ------------------------------------------------------------------------ radio


def pair_squared_distance(x) -> np.ndarray:
    """``d2[..., i, j] = |x_j - x_i|**2`` of positions ``(..., M, D)``: ``(..., M, M)``."""
    x = np.asarray(x, float)
    return _squared_norm(x[..., None, :, :] - x[..., :, None, :])


def in_range(d2, comm_range: float) -> np.ndarray:
    """A sender at distance ``d = sqrt(d2)`` is within range if ``d <= comm_range``
    (the boundary included; an infinite range reaches everyone)."""
    return np.sqrt(d2) <= comm_range


def loss_probability(d2, *, packet_loss: float, loss_distance: float,
                     exponent: float) -> np.ndarray:
    """The chance a packet sent over ``d = sqrt(d2)`` is lost::

        P(d) = packet_loss * (d / d_loss) ** exponent

    (``exponent`` 0: the constant ``packet_loss``; ``d_loss``, ``loss_distance``, is
    ``packet_loss_distance`` or else ``comm_range``, and at least 1e-9 m).
    """
    ratio = np.sqrt(d2) / max(loss_distance, 1e-9)
    return packet_loss * ratio ** exponent


def heard(d2, u_loss, silent, sending, *, comm_range: float, packet_loss: float,
          loss_distance: float, exponent: float) -> np.ndarray:
    """``(..., M, M)`` bool: receiver i gets sender j's broadcast (``d2`` and the loss
    uniforms ``u_loss`` per pair ``[i, j]``, from the true positions at sending).

    It does if ``i != j``, the receiver is not ``silent`` (``(..., M)``: radio off or
    lost), the sender is ``sending`` (not silent and not in an outage), the sender is
    :func:`in_range`, and the packet is not lost: ``u_loss >= P(d)``
    (:func:`loss_probability`).  Receivers in an outage still hear.
    """
    M = np.shape(d2)[-1]
    ok = ~np.eye(M, dtype=bool) & ~np.asarray(silent, bool)[..., :, None] \
        & np.asarray(sending, bool)[..., None, :]
    p = loss_probability(d2, packet_loss=packet_loss, loss_distance=loss_distance,
                         exponent=exponent)
    return ok & in_range(d2, comm_range) & ~(u_loss < p)


def nearest(heard_pairs, d2, capacity: int) -> np.ndarray:
    """Of the senders a receiver heard in one broadcast, the ``capacity`` nearest
    (``comm_capacity``; equally near: the lower sender first) are kept: ``heard_pairs``
    less the rest.  A flock of up to ``capacity + 1`` copters keeps everything heard."""
    M = np.shape(d2)[-1]
    j = np.arange(M)
    a = d2[..., :, None, :]   # [i, ., j'] against [i, j, .]
    b = d2[..., :, :, None]
    nearer = (a < b) | ((a == b) & (j < j[:, None]))
    rank = (nearer & heard_pairs[..., :, None, :]).sum(-1)  # heard senders before j
    return heard_pairs & (rank < capacity)


def arrival_time(t_send, t_fix, u_jitter, *, delay: float, jitter: float) -> np.ndarray:
    """When a broadcast sent at ``t_send`` with a fix of time ``t_fix`` reaches a
    receiver (``u_jitter`` a uniform per pair)::

        t_arrive = max(t_fix + delay + (2 u - 1) jitter, t_send)

    never before it was sent.
    """
    return np.maximum(t_fix + delay + (2.0 * u_jitter - 1.0) * jitter, t_send)


def merge_decision(t_arrive, *, h: float, n_sub: int) -> np.ndarray:
    """The decision whose merge takes in an arrival at ``t_arrive``: the first ``k >= 0``
    with ``t_arrive <= t_k + CLOCK_TOL h``, ``t_k = (k n_sub) h`` the simulator's clock at
    the end of decision k (rounded as that clock is: ``float(tick) * h``)."""
    a = np.asarray(t_arrive, float)
    tol = CLOCK_TOL * h

    def clock(k):
        return (k * n_sub) * h + tol

    k = np.maximum(np.ceil((a - tol) / (n_sub * h)), 0.0)  # the answer, or one off
    k = np.where((k > 0) & (a <= clock(k - 1)), k - 1, k)
    return np.where(a > clock(k), k + 1, k)


def held_messages(merged_at, fix_time, fix_pos, fix_vel, *, decision: int, capacity: int):
    """What each receiver holds after the merge of decision ``decision``: ``(pos, vel, time)``,
    ``(..., M, M, D)`` twice and ``(..., M, M)`` (time -inf: nothing from that sender).

    ``merged_at`` ``(..., E, M, M)`` is the decision whose merge takes broadcast e from
    sender j in at receiver i (inf: never, not heard); broadcast e carries the fixes
    ``fix_pos``/``fix_vel`` ``(..., E, M, D)`` of time ``fix_time`` ``(..., E)``.
    Per sender the newest fix merged so far is kept, whatever the order of arrival.  A
    table holds at most ``capacity`` (``comm_capacity``) senders: those whose newest fix
    is the newest (equally new: the higher sender), as a full table that forgets its
    oldest message keeps them.
    """
    t = np.where(np.asarray(merged_at) <= decision, np.asarray(fix_time)[..., :, None, None],
                 -np.inf)                                        # (..., E, M, M)
    newest = t.argmax(-3)[..., None, :, :]                      # (..., 1, M, M)
    time = np.take_along_axis(t, newest, -3)[..., 0, :, :]
    pick = newest[..., None]                                     # (..., 1, M, M, 1)
    pos = np.take_along_axis(np.asarray(fix_pos)[..., :, None, :, :], pick, -4)[..., 0, :, :, :]
    vel = np.take_along_axis(np.asarray(fix_vel)[..., :, None, :, :], pick, -4)[..., 0, :, :, :]
    M = time.shape[-1]
    j = np.arange(M)
    a, b = time[..., :, None, :], time[..., :, :, None]
    newer = (a > b) | ((a == b) & (j > j[:, None]))
    rank = (newer & (a > -np.inf)).sum(-1)                      # held senders kept before j
    time = np.where(rank < capacity, time, -np.inf)
    return pos, vel, time


def shown(msg_time, t, timeout: float) -> np.ndarray:
    """Held messages an observation at time ``t`` shows: those younger than
    ``comm_timeout``, ``msg_time > t - timeout`` (older ones are forgotten; a table
    still holds them).  Only agents' messages fill the neighbour slots: a leader
    copter's are the target's."""
    return np.asarray(msg_time) > np.asarray(t) - timeout


def outage_probability(*, rate: float, dt_decision: float) -> float:
    """The chance a radio's outage begins in a decision: ``1 - exp(-outage_rate dt)``."""
    return 1.0 - math.exp(-rate * dt_decision)


def outage_step(outage_until, t, u_start, u_length, *, rate: float, duration: float,
                dt_decision: float) -> np.ndarray:
    """``outage_until`` after a decision ending at ``t``; a radio is silent (sends
    nothing) while ``t < outage_until``.  A radio not in an outage begins one if
    ``u_start < 1 - exp(-rate dt_decision)``, lasting ``-duration log(1 - u_length)``
    (exponential, mean ``outage_duration``)."""
    t = np.asarray(t, float)[..., None]
    begins = (u_start < outage_probability(rate=rate, dt_decision=dt_decision)) \
        & (outage_until <= t)
    return np.where(begins, t + -np.log1p(-u_length) * duration, outage_until)


# ----------------------------------------------------------------------- faults


def active_faults(t, *, agent, kind, start, end, jump, n_copters: int) -> dict:
    """The faults in force at times ``t`` ``(...,)``: per kind of
    :data:`flockenv.config.FAULT_KINDS`, ``(..., M)`` bool, and ``"jump"``, the
    ``(..., M, D)`` summed offset of the ``gps_jump`` faults in force.

    Fault f (of copter ``agent[f]``, kind index ``kind[f]``; arrays ``(..., F)``,
    ``jump`` ``(..., F, D)``) is in force while ``start <= t < end``, read at decision
    times (a nanosecond late, so a fault set at a decision's time holds for it).
    """
    tt = np.asarray(t, float)[..., None] + 1e-9
    on = (start <= tt) & (tt < end)                                  # (..., F)
    copter = np.asarray(agent)[..., None] == np.arange(n_copters)    # (..., F, M)
    out = {name: (copter & (on & (kind == i))[..., None]).any(-2)
           for i, name in enumerate(FAULT_KINDS)}
    jumping = copter & (on & (kind == FAULT_KINDS.index("gps_jump")))[..., None]
    out["jump"] = (jumping[..., None] * np.asarray(jump)[..., :, None, :]).sum(-3)
    return out
