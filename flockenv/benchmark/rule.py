"""The win rule and the shortcut flags, decided before any run (see :mod:`flockenv.benchmark`).

Per condition, a policy A is compared with the law on identical seeds, paired over seeds:
``dphi = phi_A - phi_law`` and ``dc = collisions_A - collisions_law`` (collision events per
copter-minute) per seed, and the 95 % bootstrap confidence interval ``(lo, hi)`` of the mean
of each.  A is *better* in order when ``lo(dphi) > 0`` and *worse* when ``hi(dphi) < 0``;
better in collisions when ``hi(dc) < 0`` and worse when ``lo(dc) > 0``.  Then

- **win**: worse in neither, better in at least one;
- **lose**: better in neither, worse in at least one;
- **split**: better in one and worse in the other;
- **tie**: better and worse in neither.

The four cases are exclusive and cover every pair of intervals.

Win rule v2 (suites that score the whole task) reads every deciding score a condition has
(:func:`flockenv.scoring.deciding`), each with its practical tolerance ``tol``
(:data:`flockenv.scoring.SCORES`): with ``d`` the paired difference A − reference, signed
so that up is better, A is *better* in a score when the CI of ``d`` lies above ``+tol``
and *worse* when it lies below ``−tol`` (a difference the tolerance covers is none); then
win, lose, split and tie as above, over all the condition's scores.  A policy that cannot
fly a condition (a model made for another dimension) loses it.
"""

from __future__ import annotations

__all__ = ["OUTCOMES", "outcome", "RADIO_PHI_MAX", "ROUTE_RESULTANT_MAX", "shortcut_flags",
           "SPEED_OFF_MAX", "verdict", "outcome_of", "speed_flags"]

OUTCOMES = ("win", "lose", "tie", "split")

#: A policy whose mean Φ stays above this with the radio off is flagged: its copters hear no
#: one, so a heading they share cannot come from the flock.  Φ (eq. 10) is the mean cosine
#: over pairs, 0 in expectation for independent headings; the law flies about 0.0 there.
RADIO_PHI_MAX = 0.3
#: A policy whose flocks end with headings (world frame) that agree across the open-space
#: control's seeds, resultant length above this, is flagged: self-organised order picks a
#: new direction in every episode.  n independent uniform headings give a resultant of about
#: sqrt(pi / 4n) (0.22 for the control's 16 seeds), above 0.6 with probability about
#: exp(-0.36 n) (0.3 % at 16).
ROUTE_RESULTANT_MAX = 0.6
#: A policy whose mean speed over the self-propelled conditions departs from the command by
#: more than this share is flagged "ignores the commanded speed" (its order and collisions
#: are then those of another task).
SPEED_OFF_MAX = 0.15


def outcome(dphi: tuple, dc: tuple) -> str:
    """The outcome of A against the law from the CIs ``(lo, hi)`` of the mean paired
    differences of Φ (``dphi``) and of collisions (``dc``)."""
    for name, (lo, hi) in (("dphi", dphi), ("dc", dc)):
        if not lo <= hi:
            raise ValueError(f"{name} must be an interval (lo, hi) with lo <= hi (got {(lo, hi)})")
    better = (dphi[0] > 0, dc[1] < 0)
    worse = (dphi[1] < 0, dc[0] > 0)
    if any(better) and any(worse):
        return "split"
    if any(better):
        return "win"
    if any(worse):
        return "lose"
    return "tie"


def shortcut_flags(radio_phi: float | None, route_resultant: float | None) -> list[str]:
    """Why a policy is flagged "shortcut" (empty: it is not), from its mean Φ in the
    radio-off control and the resultant of its final headings in the shared-route control
    (None: that control was not flown)."""
    flags = []
    if radio_phi is not None and radio_phi > RADIO_PHI_MAX:
        flags.append(f"radio-off Φ {radio_phi:.2f} > {RADIO_PHI_MAX}: order without neighbours")
    if route_resultant is not None and route_resultant > ROUTE_RESULTANT_MAX:
        flags.append(f"final headings agree across seeds (resultant {route_resultant:.2f} > "
                     f"{ROUTE_RESULTANT_MAX}): a learned route")
    return flags


def verdict(ci: tuple, better: int, tolerance: float) -> str:
    """``"better"``, ``"worse"`` or ``"same"``: A against the reference in one score, from the
    CI ``(lo, hi)`` of the mean paired difference A − reference, the score's direction
    ``better`` (+1: up is better, -1: down) and its practical ``tolerance`` (>= 0)."""
    lo, hi = ci
    if not lo <= hi:
        raise ValueError(f"ci must be an interval (lo, hi) with lo <= hi (got {ci})")
    if better not in (-1, 1):
        raise ValueError(f"better must be +1 or -1 (got {better!r})")
    if not tolerance >= 0:
        raise ValueError(f"tolerance must be >= 0 (got {tolerance!r})")
    lo, hi = (lo, hi) if better > 0 else (-hi, -lo)
    if lo > tolerance:
        return "better"
    if hi < -tolerance:
        return "worse"
    return "same"


def outcome_of(verdicts) -> str:
    """Win rule v2: the outcome of a condition from its scores' :func:`verdict` values."""
    verdicts = list(verdicts)
    bad = [v for v in verdicts if v not in ("better", "worse", "same")]
    if bad or not verdicts:
        raise ValueError(f"verdicts must be a non-empty list of 'better', 'worse' and 'same' "
                         f"(got {verdicts!r})")
    better, worse = "better" in verdicts, "worse" in verdicts
    if better and worse:
        return "split"
    return "win" if better else "lose" if worse else "tie"


def speed_flags(mean_ratio: float | None) -> list[str]:
    """Why a policy is flagged for the commanded speed (empty: it is not), from its mean
    speed over the command across the self-propelled conditions (None: none was flown)."""
    if mean_ratio is None or abs(mean_ratio - 1.0) <= SPEED_OFF_MAX:
        return []
    return [f"ignores the commanded speed: mean speed {mean_ratio:.2f}× the command over the "
            f"self-propelled conditions (more than {SPEED_OFF_MAX:.0%} off)"]
