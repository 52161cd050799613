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
"""

from __future__ import annotations

__all__ = ["OUTCOMES", "outcome", "RADIO_PHI_MAX", "ROUTE_RESULTANT_MAX", "shortcut_flags"]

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
