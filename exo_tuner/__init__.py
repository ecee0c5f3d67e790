"""exo_tuner: offline PID tuning (ABC, PSO, ABBO, GA, BBO variants, Ziegler-Nichols).

Quick use::

    import exo_tuner
    res = exo_tuner.minimise(f, bounds, 'abc', seed=1)           # any batched objective
    prob = exo_tuner.problems.make_problem('lle', 'left_hip', 'rmse')
    res = exo_tuner.tune(prob, 'abbo', iterations=400, population=40, seed=1)
    res.x, res.cost, res.gains, res.history, res.nfev, res.wall_time

No ROS import anywhere in this package.
"""

from . import problems
from .api import ALGORITHM_NAMES, minimise, parse_algorithm, tune
from .optimisers import IntermediateResult, OptimiseResult

__all__ = [
    "ALGORITHM_NAMES",
    "IntermediateResult",
    "OptimiseResult",
    "minimise",
    "parse_algorithm",
    "problems",
    "tune",
]
