"""The application layer: the ``flockenv`` command line, the paper's reproductions, and the
evaluation, comparison and sweeps of policies.  It sits above the library (the simulator,
the environments, the policies and the training code) and nothing below imports it."""
