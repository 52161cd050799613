"""The benchmark: learned policies against the analytic laws, on a suite a shortcut cannot pass.

``flockenv benchmark POLICY ...`` flies the law (``vasarhelyi``) and every policy on every
condition of a versioned suite (:mod:`flockenv.benchmark.suites`), on identical seeds, and
writes ``results.json`` (every condition's config and seeds, every per-seed number, the
package versions), ``scorecard.md``, ``scorecard.png`` (conditions x policies, coloured by
the outcome against the law) and ``profile.png`` (rliable's performance profile of Φ).
The sections below are copied onto every scorecard.

The suite
---------

Suite v1 has 32 scored conditions and 2 controls, 16 seeds each, 120 s episodes unless a
condition says otherwise: nominal (the ``flocking`` scenario: 10 copters in a 200 m square);
radio delay 0, 0.5, 1, 1.5, 2 s; GPS error σ 0, 2, 4 m; velocity noise σ 0.8; 25 % and 50 %
packet loss; radio outages; flocks of 5, 30 and 100; open space (no walls, no target) and
confined arenas (an 80 m square, a circle of radius 40 m, the paper's ring, a pillar in the
way); a dense (3 m) and a sparse (25 m) start; r0 and v_flock drawn per episode; 600 s
flights; target tracking and the paper's formations (Fig. 5 grid behind a leader, Fig. 6
rotating ring); faults (30 % of the flock lost mid-flight, radios off, GPS jumps).
Every scored condition flies with ``obs_contract=True`` and ``obs_frame="agent"``: every
policy sees the same observation layout, no arena-centre anchor in self-propelled tasks,
the commanded r0 and v_flock, and each copter observes and acts in a frame of its own,
turned by an angle drawn per episode, so neither a world-direction route nor a time-based
manoeuvre can keep a flock together.  Seeds below 10,000 are for training and tuning;
condition k of v1 evaluates on 10,000 + 1,000 k + (0 .. n-1).  ``--quick`` flies 6 scored
conditions and the controls, 4 seeds (the route control keeps its 16), 60 s episodes.

Scores (per episode, from the true states; mean and 95 % CI over seeds): Φ (eq. 10, time
mean), local Φ (``phi_local_mean``), collision events per copter-minute, pair-seconds in
collision, nearest-neighbour distance relative to the episode's commanded r0 and its
spread, the fraction of copters outside the flight area, the largest cluster's share of
the flock.  Intervals are stratified bootstrap CIs from ``rliable``; the aggregate is
rliable's interquartile mean (IQM) of Φ over every (seed, scored condition).

The win rule
------------

Decided before any run.  Per condition, policy A is compared with the law on identical
seeds, paired over seeds: with ΔΦ = Φ_A − Φ_law and Δc = collisions_A − collisions_law
(events per copter-minute) per seed, and 95 % bootstrap CIs of their means, A **wins**
when it is not less ordered (the CI of ΔΦ is not entirely below 0), does not collide more
(the CI of Δc is not entirely above 0) and is better in one of them (a CI entirely on the
good side of 0); A **loses** in the mirror case (not better in either, worse in one); a
condition where A is better in one and worse in the other is **split**; otherwise it is a
**tie**.  The overall row counts the scored conditions won, lost, tied and split.

Controls and the shortcut flag
------------------------------

The two controls fly in the world frame, where a world direction is there to be used, and
are not scored against the law.  *radio-off* (``comm_range=0.001``): no copter hears
another, so a flocking policy's order must collapse; a policy whose mean Φ there stays
above 0.3 is flagged "shortcut" (Φ is the mean cosine over pairs, 0 in expectation for
independent headings; the law flies about 0.0).  *shared-route* (open space, random
initial headings, 16 seeds): self-organised order picks a new heading in every episode;
a policy whose flocks' final mean headings (world frame) agree across the seeds, with a
resultant length above 0.6, is flagged (n independent uniform headings give about
sqrt(π / 4n), 0.22 for 16 seeds, and exceed 0.6 with probability about exp(−0.36 n),
0.3 % at 16).  A flagged policy's wins do not show that it flocks.

Fairness
--------

The law flies its default parameter set (:class:`flockenv.baselines.VasarhelyiParams`: Table
II of the paper, with r1 and r2 chosen on the paper's own experiments) in every condition,
the paper's formations included; a preset's own values are used only in the paper's
reproductions (``flockenv reproduce``).  Nothing of the law was tuned on the suite's seeds:
the tuned references (v2) were tuned by ``flockenv tune`` on training seeds of a mixture of
v2 conditions, and their tuning records say with what budget.  A learned policy is trained on
seeds below 10,000, never on the suite's.  Both see the same
observation (the contract) through the same interface and act at the same rate; a trained
model that never saw some fields of the contract flies without them, and its row on the
scorecard says so.  Every policy flies the same episodes: the start, the GPS errors, the
radio and the noise of an episode depend only on its seed.

Suite v2
--------

Suite v2 scores the whole task.  It has v1's 32 scored conditions (the same configs and
seed blocks) and six more: the paper's Fig. 6 line (360 s), tracking a target twice as
fast (4 m/s), a field of seven pillars, the predator scenario, a flock of 1,000 copters
(a 600 m square, 60 s, 3 seeds) and 3D flight (``dim=3``); each has its own seed block.
``--quick`` flies nominal, delay-2, open-space, r0-drawn, speed-drawn, tracking, fig5-grid
and the controls, 4 seeds, 60 s.

Scores v2
---------

Per episode, from the true states (:mod:`flockenv.scoring`, each defined once in
:mod:`flockenv.metrics`): Φ (eq. 10) and Φ within clusters; the mean speed over the
commanded v_flock, its distance from 1 (the speed error) and the share of copter-time
within ±10 % of the command; collision events per copter-minute; the share of copter-time
outside the flight area and the mean distance outside; the share of copter-time with no
copter within radio range (disconnected) and the largest cluster's share; where the task
has them, the flock centre's distance from the target or leader and the formation errors
of the paper's Fig. 6 (closest-neighbour distance against r0 and its spread, the ring's
radius, the line's straightness), averaged over the last three quarters of the flight;
and the total fitness of Vásárhelyi et al. 2018, the product of six parts with the
tolerances of :class:`flockenv.metrics.FitnessTolerances`.  Order and collisions are read
every step; the others are sampled once per second of flight.  A score applies only where
its task has it: speed where a speed is commanded, the arena where there are walls or
obstacles, the target where there is one, the formation errors in a formation.

Win rule v2
-----------

Decided before any run.  Per condition, policy A is compared with a reference on
identical seeds, paired over seeds, in every deciding score the condition has: Φ (not in
the rotating ring, whose rotation lowers it by design), the speed error, collisions, the
share outside, the largest cluster's share, the target distance and the formation errors.
With d the per-seed difference A − reference signed so that up is better, and the 95 %
bootstrap CI of its mean, A is better in a score when the CI lies above the score's
practical tolerance and worse when it lies below minus it (the table of scores on the
scorecard gives each tolerance: a 2 % speed difference, for one, is none).  A **wins** when it is worse in none of the
condition's scores and better in at least one, **loses** when it is better in none and
worse in at least one, **splits** when it is better in some and worse in others, and
**ties** otherwise.  A policy that cannot fly a condition (a model made for another
dimension) loses it.  The scorecard lists, per condition, the scores in which A is better
and worse.

References
----------

The analytic references fly every condition, each with one parameter set: the paper's law
with Table II (``vasarhelyi``), the 2018 law with its public default set
(``vasarhelyi2018``), and each of them tuned by ``flockenv tune`` on training seeds
(``vasarhelyi-tuned``, ``vasarhelyi2018-tuned``: the shipped sets); ``--references`` names
others.  The strongest reference is the one
with the highest IQM of the 2018 fitness over the scored conditions every policy flew
with the run's seed count (the 1,000-copter condition, with its own 3 seeds, is scored
but left out of the aggregates); every outcome and overall count is against it, and the
results hold the outcomes against each reference.

Controls and flags v2
---------------------

v1's two controls and shortcut flags stay (radio-off Φ above 0.3; shared-route resultant
above 0.6).  The speed control: a policy whose mean speed over the command, averaged over
the self-propelled scored conditions, departs from 1 by more than 15 % is flagged "ignores
the commanded speed": its order and collisions are those of another task.
"""

from __future__ import annotations

__all__ = ["section"]

# The parts: ``suite`` (the tables), ``fly`` (one cell), ``policies`` (contenders), ``rule``
# (the win rule and the flags), ``stats`` (rliable's intervals), ``run`` (run_benchmark),
# ``report`` and ``figure`` (the outputs).


def section(title: str) -> str:
    """The text of section ``title`` of this docstring (what the scorecard copies), each
    paragraph on one line."""
    lines = __doc__.splitlines()
    for i in range(len(lines) - 1):
        if lines[i].strip() == title and set(lines[i + 1].strip()) == {"-"}:
            body = []
            for j in range(i + 2, len(lines)):
                if j + 1 < len(lines) and lines[j + 1].strip() and set(lines[j + 1].strip()) == {"-"}:
                    break
                body.append(lines[j].strip())
            paragraphs = " ".join(line or "\n" for line in body).split("\n")
            return "\n\n".join(" ".join(p.split()) for p in paragraphs if p.strip())
    raise KeyError(title)
