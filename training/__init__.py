"""Training, evaluation and comparison of learned policies against the analytic law."""
