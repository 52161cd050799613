"""The task layer: what agents observe and what they are rewarded for, as registered
fields and terms (:mod:`flockenv.task.spec`), the built-in ones
(:mod:`flockenv.task.fields`, :mod:`flockenv.task.terms`) and what the flock tracks
(:mod:`flockenv.task.target`)."""

from flockenv.task.spec import FlockView, ObsField, RewardTerm, SensorView, Task, param, size_of

__all__ = ["ObsField", "RewardTerm", "Task", "SensorView", "FlockView", "size_of", "param"]
