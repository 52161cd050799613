"""The batched simulator core: state arrays shaped (batch, copters, dim)."""

from flockenv.sim.core import Simulator, StepData
from flockenv.sim.state import SimState

__all__ = ["Simulator", "StepData", "SimState"]
