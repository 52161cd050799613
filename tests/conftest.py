"""Shared test setup."""

# The package first, before any test module imports torch: its thread policy must see
# the OpenMP runtime unstarted, or the suite would run the serial builds only (and never
# test the loops across cores).
import flockenv  # noqa: F401
