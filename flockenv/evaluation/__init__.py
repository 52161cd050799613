"""Evaluation: how policies are flown, where the work runs and how its intervals are drawn.

The one home of what every command that judges a policy shares, below the benchmark, the
tuner and the command line, which import it and are never imported by it:

- :mod:`~flockenv.evaluation.fly`: one cell's flights, every seed of a condition in one
  batch (:func:`flockenv.rollout.rollout`'s episodes), kept as per-seed scores;
- :mod:`~flockenv.evaluation.executor`: where independent cells run, in this process or
  as Ray tasks (``run_cells``), with one progress bar and retries;
- :mod:`~flockenv.evaluation.stats`: every confidence interval, a stratified bootstrap
  of ``rliable`` with a fixed seed;
- :mod:`~flockenv.evaluation.compare`: ``evaluate``, ``compare`` and ``sweep`` of
  policies on identical seeds (the ``flockenv evaluate / compare / sweep`` commands).
"""
