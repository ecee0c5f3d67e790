"""Reference trajectories: steps, RAX-1 shoulder exercises, LLE gait (eqs. 41–44), LLE gait
from measured gait data (:mod:`exo_sim.references.gait_data`).

Every reference object has ``joint_names`` and ``sample(t) -> (pos, vel)``; the trajectory
node calls it with a scalar ``t`` and the offline simulation with a time vector, through
the same function. See :mod:`exo_sim.references.base`.
"""

from exo_sim.references.base import Reference, reference_array
from exo_sim.references.gait import GAIT_JOINTS, GaitReference, gait_reference
from exo_sim.references.gait_data import GaitCurves, GaitDataReference, load_gait_file
from exo_sim.references.shoulder import (
    DEFAULT_V_MAX,
    FORMS,
    ExerciseReference,
    ShoulderExercise,
)
from exo_sim.references.step import StepReference, step_reference

__all__ = [
    "DEFAULT_V_MAX",
    "FORMS",
    "GAIT_JOINTS",
    "GaitCurves",
    "GaitDataReference",
    "ExerciseReference",
    "GaitReference",
    "Reference",
    "ShoulderExercise",
    "StepReference",
    "gait_reference",
    "load_gait_file",
    "reference_array",
    "step_reference",
]
