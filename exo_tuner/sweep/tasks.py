"""A sweep as data: :class:`Task` ``(problem, algorithm, seed, budget)`` and :func:`run_task`.

A task is independent of every other one and of where it runs: its random stream is its own
``seed`` (never a worker's), and its problem is rebuilt from a :class:`ProblemSpec` (or is a
picklable problem object). So the serial and the Dask executors give the same
:class:`TaskResult` bit for bit; only ``wall_time`` and ``worker`` differ.

No ROS and no Dask import here: :func:`run_task` is a plain function.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from functools import lru_cache
from typing import Any

import numpy as np

#: Version of the task / result JSON layout (a result of another version is not reused).
RESULT_FORMAT = 1


@dataclass(frozen=True)
class ProblemSpec:
    """Arguments of :func:`exo_tuner.problems.make_problem`, as plain, hashable data.

    Attributes
    ----------
    robot, joint, objective, reference : str
    model : str or None
    dt : float
        Control period, s.
    t_final : float or None
        Simulated time per evaluation, s (None: the problem's default).
    inductance : {'mH', 'H'}
        LLE armature reading.
    ms_max : float or None
        Constraint ``Ms <= ms_max``.
    step : float or None
        Step size, rad (None: the problem's default).
    """

    robot: str
    joint: str
    objective: str = "iae"
    reference: str = "step"
    model: str | None = None
    dt: float = 1e-3
    t_final: float | None = None
    inductance: str = "mH"
    ms_max: float | None = None
    step: float | None = None

    def build(self):
        """The :class:`~exo_tuner.problems.TuningProblem` (cached per process)."""
        return _build_problem(self)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @property
    def label(self) -> str:
        """``robot/joint/objective/reference``."""
        return f"{self.robot}/{self.joint}/{self.objective}/{self.reference}"


@lru_cache(maxsize=64)
def _build_problem(spec: ProblemSpec):
    from exo_tuner.problems import make_problem

    return make_problem(
        spec.robot,
        spec.joint,
        spec.objective,
        reference=spec.reference,
        model=spec.model,
        dt=spec.dt,
        t_final=spec.t_final,
        inductance=spec.inductance,
        ms_max=spec.ms_max,
        step=spec.step,
    )


@dataclass(frozen=True)
class Task:
    """One tuning run: a problem, an algorithm, a seed and a budget.

    Attributes
    ----------
    problem : ProblemSpec or problem object
        A spec (rebuilt where the task runs) or any object with ``objective`` and ``bounds``
        (and optionally ``gains``, ``metrics``, ``is_stable``, ``describe``), which must
        then pickle for the Dask executor.
    algorithm : str
        One of :data:`exo_tuner.ALGORITHM_NAMES`.
    seed : int
        The run's own random seed.
    iterations, population, max_nfev : int or None
        Budget (None: the algorithm's published settings / no evaluation cap).
    settings : tuple of (name, value)
        Algorithm settings, sorted by name.
    metrics : bool
        Compute the papers' metrics of the best x.
    """

    problem: Any
    algorithm: str
    seed: int
    iterations: int | None = None
    population: int | None = None
    max_nfev: int | None = None
    settings: tuple = ()
    metrics: bool = True

    def budget(self) -> dict[str, int | None]:
        return dict(iterations=self.iterations, population=self.population, max_nfev=self.max_nfev)

    def describe(self) -> dict[str, Any]:
        """JSON-friendly description (what a result file records and resume matches)."""
        p = self.problem
        if isinstance(p, ProblemSpec):
            prob = p.as_dict()
        elif hasattr(p, "describe"):
            prob = p.describe()
        else:
            prob = {"object": type(p).__name__}
        return dict(
            format=RESULT_FORMAT,
            problem=_plain(prob),
            algorithm=self.algorithm,
            seed=int(self.seed),
            **self.budget(),
            settings={k: _plain(v) for k, v in self.settings},
            metrics=bool(self.metrics),
        )

    @property
    def key(self) -> str:
        """Stable id of the task: a hash of :meth:`describe` (file name of its result)."""
        text = json.dumps(self.describe(), sort_keys=True, allow_nan=False)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @property
    def label(self) -> str:
        p = self.problem
        prob = p.label if isinstance(p, ProblemSpec) else type(p).__name__
        return (
            f"{prob} {self.algorithm} seed {self.seed} "
            f"{self.population or '-'}x{self.iterations or '-'}"
        )


@dataclass
class TaskResult:
    """Outcome of one :class:`Task`.

    ``error`` holds the traceback of a task that raised (the other fields are then empty);
    ``wall_time`` (s), ``worker`` and ``host`` say how and where it ran and are the only
    fields that may differ between executors.
    """

    key: str
    task: dict
    x: np.ndarray | None = None
    cost: float = float("inf")
    gains: np.ndarray | None = None
    history: np.ndarray = field(default_factory=lambda: np.zeros(0))
    nfev: int = 0
    nit: int = 0
    success: bool = False
    message: str = ""
    convergence_iteration: int | None = None
    metrics: dict[str, Any] = field(default_factory=dict)
    error: str | None = None
    wall_time: float = 0.0
    worker: str = ""
    host: str = ""

    #: fields that describe the run, not its outcome
    RUN_FIELDS = ("wall_time", "worker", "host")

    @property
    def ok(self) -> bool:
        return self.error is None

    def outcome(self) -> dict[str, Any]:
        """Every field except :attr:`RUN_FIELDS`, as JSON-safe data (for comparisons)."""
        d = self.to_json()
        for k in self.RUN_FIELDS:
            d.pop(k)
        return d

    def to_json(self) -> dict[str, Any]:
        """JSON-safe dict; floats are written exactly (``repr``), inf/NaN as strings."""
        return {f.name: _plain(getattr(self, f.name), exact=True) for f in fields(self)}

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> TaskResult:
        """Inverse of :meth:`to_json` (bit for bit)."""
        kw = {f.name: d[f.name] for f in fields(cls) if f.name in d}
        for name in ("x", "gains", "history"):
            if kw.get(name) is not None:
                kw[name] = np.array([_unfloat(v) for v in kw[name]], dtype=float)
        kw["cost"] = _unfloat(kw.get("cost", "inf"))
        kw["metrics"] = {
            k: _unfloat(v) if isinstance(v, (str, float)) else v
            for k, v in (kw.get("metrics") or {}).items()
        }
        return cls(**kw)


def _unfloat(v):
    if isinstance(v, str):
        return float(v)  # 'inf', '-inf', 'nan'
    return v if v is None or isinstance(v, bool) else float(v)


def _plain(obj, exact: bool = False):
    """Numpy and non-finite values to JSON types (non-finite as strings when ``exact``)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v, exact) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v, exact) for v in obj]
    if isinstance(obj, np.ndarray):
        return [_plain(v, exact) for v in obj.tolist()]
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        v = float(obj)
        if np.isfinite(v):
            return v
        return repr(v) if exact else None
    return obj


#: Numba threads a Dask worker gives each task (set by the worker plugin); None: leave as is.
_WORKER_NUMBA_THREADS: int | None = None


def set_worker_numba_threads(n: int | None) -> None:
    """Numba threads every later task of this process uses (:class:`NumbaThreads` plugin)."""
    global _WORKER_NUMBA_THREADS
    _WORKER_NUMBA_THREADS = None if n is None else max(1, int(n))


def _apply_numba_threads() -> None:
    if _WORKER_NUMBA_THREADS is None:
        return
    import numba

    # set_num_threads is per calling thread: a Dask task thread must set it itself
    numba.set_num_threads(min(_WORKER_NUMBA_THREADS, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]


def _worker_name() -> str:
    """The Dask worker's address when running in one, else ``pid <pid>``."""
    import sys

    if "distributed" in sys.modules:
        try:
            return str(sys.modules["distributed"].get_worker().address)
        except ValueError:  # not in a worker
            pass
    return f"pid {os.getpid()}"


def run_task(task: Task, callback: Callable | None = None) -> TaskResult:
    """Run one task; never raises for an error of the task itself.

    Parameters
    ----------
    task : Task
    callback : callable, optional
        ``callback(IntermediateResult)`` after every iteration (serial executor only);
        returning True stops the run.

    Returns
    -------
    TaskResult
        With ``error`` set (the traceback) if building the problem or the run raised.
    """
    from exo_tuner.api import minimise
    from exo_tuner.stats import convergence_iteration

    t0 = time.perf_counter()
    out = TaskResult(
        key=task.key, task=task.describe(), host=socket.gethostname(), worker=_worker_name()
    )
    try:
        _apply_numba_threads()
        p = task.problem
        prob = p.build() if isinstance(p, ProblemSpec) else p
        res = minimise(
            prob.objective,
            prob.bounds,
            task.algorithm,
            iterations=task.iterations,
            population=task.population,
            seed=task.seed,
            max_nfev=task.max_nfev,
            callback=callback,
            verify=getattr(prob, "is_stable", None),
            **dict(task.settings),
        )
        out.x = np.asarray(res.x, dtype=float)
        out.cost = float(res.cost)
        out.history = np.asarray(res.history, dtype=float)
        out.nfev, out.nit = int(res.nfev), int(res.nit)
        out.success, out.message = bool(res.success), str(res.message)
        out.convergence_iteration = (
            convergence_iteration(res.history) if np.isfinite(res.history).any() else None
        )
        out.gains = prob.gains(res.x) if hasattr(prob, "gains") else None
        if task.metrics and hasattr(prob, "metrics"):
            out.metrics = dict(prob.metrics(res.x))
    except Exception:  # noqa: BLE001 - reported with the task's settings in the summary
        out.error = traceback.format_exc()
        out.x, out.gains, out.metrics = None, None, {}
    out.wall_time = time.perf_counter() - t0
    return out
