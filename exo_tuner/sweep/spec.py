"""The sweep file of ``exo-tune sweep``: algorithms × objectives × joints × runs × budgets.

Example (``docs/tuning.md``, section Sweeps)::

    robot: lle
    joints: [left_hip, left_knee]
    algorithms: [abbo, bbo_c, bbo_c_alpha]
    objectives: [rmse, iae]
    reference: step          # step | gait (LLE) | exercise (RAX-1)
    runs: 10                 # run r of every cell uses seed + r
    seed: 0
    budgets:                 # one entry per budget; {} = the published settings
      - {population: 40, iterations: 400}
      - {population: 20, iterations: 50, max_nfev: 800}
    # optional: model, dt, t_final, inductance, ms_max, step, metrics,
    #           settings: {pso: {w_max: 1.2, w_min: 1.2}}

Every field is checked before any task starts (:func:`load_sweep`); an error names the field
(``algorithms[1]``, ``joints[0]``, ``budgets[0].iterations``) and the allowed values.
"""

from __future__ import annotations

import inspect
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from exo_sim.errors import ConfigError, check_choice

from .tasks import ProblemSpec, Task

KEYS = (
    "robot",
    "joints",
    "algorithms",
    "objectives",
    "reference",
    "runs",
    "seed",
    "budgets",
    "model",
    "dt",
    "t_final",
    "inductance",
    "ms_max",
    "step",
    "settings",
    "metrics",
)
BUDGET_KEYS = ("iterations", "population", "max_nfev")
#: Allowed range of each budget entry.
BUDGET_RANGE = {"iterations": (1, 1_000_000), "population": (2, 100_000), "max_nfev": (1, 10**10)}


@dataclass(frozen=True)
class Budget:
    """Iterations, population and evaluation cap of a run (None: the published value)."""

    iterations: int | None = None
    population: int | None = None
    max_nfev: int | None = None

    @property
    def label(self) -> str:
        s = f"{self.population or 'pub'}x{self.iterations or 'pub'}"
        return s + (f"_max{self.max_nfev}" if self.max_nfev else "")


@dataclass
class SweepSpec:
    """A validated sweep file."""

    robot: str
    joints: list[str]
    algorithms: list[str]
    objectives: list[str]
    reference: str = "step"
    runs: int = 10
    seed: int = 0
    budgets: list[Budget] = field(default_factory=lambda: [Budget()])
    problem: dict[str, Any] = field(default_factory=dict)
    settings: dict[str, dict[str, Any]] = field(default_factory=dict)
    metrics: bool = True
    source: str = ""

    def problem_spec(self, joint: str, objective: str) -> ProblemSpec:
        return ProblemSpec(self.robot, joint, objective, self.reference, **self.problem)

    def tasks(self) -> list[Task]:
        """Every task, grouped by budget, objective, joint, algorithm, run."""
        out = []
        for b in self.budgets:
            for obj in self.objectives:
                for j in self.joints:
                    spec = self.problem_spec(j, obj)
                    for algo in self.algorithms:
                        s = tuple(sorted(self.settings.get(algo, {}).items()))
                        out += [
                            Task(
                                spec,
                                algo,
                                self.seed + r,
                                b.iterations,
                                b.population,
                                b.max_nfev,
                                s,
                                self.metrics,
                            )
                            for r in range(self.runs)
                        ]
        return out

    def as_dict(self) -> dict[str, Any]:
        return dict(
            robot=self.robot,
            joints=self.joints,
            algorithms=self.algorithms,
            objectives=self.objectives,
            reference=self.reference,
            runs=self.runs,
            seed=self.seed,
            budgets=[b.__dict__ for b in self.budgets],
            settings=self.settings,
            metrics=self.metrics,
            **self.problem,
        )


def _int(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise ConfigError(name, f"= {v!r} must be an integer in [{lo}, {hi}]")
    if not lo <= v <= hi:
        raise ConfigError(name, f"= {v} is outside the allowed range [{lo}, {hi}]")
    return v


def _list(name: str, v: Any, default: list | None = None) -> list:
    if v is None and default is not None:
        return list(default)
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v:
        raise ConfigError(name, f"= {v!r} must be a non-empty list")
    if len(set(map(str, v))) != len(v):
        raise ConfigError(name, f"= {v!r} lists an entry twice")
    return v


def parse_sweep(data: Any, source: str = "") -> SweepSpec:
    """Validate a sweep mapping (the YAML's content) into a :class:`SweepSpec`.

    Raises
    ------
    ConfigError
        Naming the field, the value and the allowed values or range.
    """
    from exo_tuner.api import ALGORITHM_NAMES, parse_algorithm
    from exo_tuner.optimisers import ALGORITHMS
    from exo_tuner.problems import LLE_JOINTS, OBJECTIVES, RAX1_JOINTS, REFERENCES, ROBOTS

    if not isinstance(data, dict):
        raise ConfigError(
            "sweep", f"must be a mapping of {', '.join(KEYS)}; got {type(data).__name__}"
        )
    for k in data:
        if k not in KEYS:
            raise ConfigError(str(k), f"is not a sweep field (one of {', '.join(KEYS)})")
    for k in ("robot", "joints", "algorithms"):
        if k not in data:
            raise ConfigError(k, "is missing (required: robot, joints, algorithms)")
    robot = check_choice("robot", data["robot"], ROBOTS)
    robot_joints = LLE_JOINTS if robot == "lle" else RAX1_JOINTS
    joints = _list("joints", data["joints"])
    for i, j in enumerate(joints):
        if j not in robot_joints:
            raise ConfigError(
                f"joints[{i}]",
                f"= {j!r} is not a joint of {robot} (one of {', '.join(robot_joints)})",
            )
    algorithms = _list("algorithms", data["algorithms"])
    for i, a in enumerate(algorithms):
        check_choice(f"algorithms[{i}]", a, ALGORITHM_NAMES)
    objectives = _list("objectives", data.get("objectives"), ["iae"])
    for i, o in enumerate(objectives):
        check_choice(f"objectives[{i}]", o, OBJECTIVES)
    reference = check_choice("reference", data.get("reference", "step"), REFERENCES)
    runs = _int("runs", data.get("runs", 10), 1, 10_000)
    seed = _int("seed", data.get("seed", 0), 0, 2**31 - 1)
    raw_b = data.get("budgets", [{}])
    if isinstance(raw_b, dict):
        raw_b = [raw_b]
    if not isinstance(raw_b, list) or not raw_b:
        raise ConfigError(
            "budgets",
            f"= {raw_b!r} must be a non-empty list of mappings of {', '.join(BUDGET_KEYS)}",
        )
    budgets = []
    for i, b in enumerate(raw_b):
        if b is None:
            b = {}
        if not isinstance(b, dict):
            raise ConfigError(
                f"budgets[{i}]", f"= {b!r} must be a mapping of {', '.join(BUDGET_KEYS)}"
            )
        for k in b:
            if k not in BUDGET_KEYS:
                raise ConfigError(
                    f"budgets[{i}].{k}", f"is not a budget field (one of {', '.join(BUDGET_KEYS)})"
                )
        budgets.append(
            Budget(
                **{
                    k: _int(f"budgets[{i}].{k}", v, *BUDGET_RANGE[k])
                    for k, v in b.items()
                    if v is not None
                }
            )
        )
    if len(set(budgets)) != len(budgets):
        raise ConfigError("budgets", "lists a budget twice")
    problem = {
        k: data[k]
        for k in ("model", "dt", "t_final", "inductance", "ms_max", "step")
        if data.get(k) is not None
    }
    settings = data.get("settings") or {}
    if not isinstance(settings, dict):
        raise ConfigError("settings", f"= {settings!r} must map an algorithm to its settings")
    for a, s in settings.items():
        if a not in algorithms:
            raise ConfigError(
                f"settings.{a}", f"is not one of the sweep's algorithms ({', '.join(algorithms)})"
            )
        if not isinstance(s, dict):
            raise ConfigError(f"settings.{a}", f"= {s!r} must be a mapping of settings")
        base, _ = parse_algorithm(a)
        params = inspect.signature(ALGORITHMS[base]).parameters
        allowed = [
            p
            for p, v in params.items()
            if v.kind == v.KEYWORD_ONLY
            and p not in ("iterations", "population", "max_nfev", "rng", "callback", "verify")
        ]
        for k in s:
            if k not in allowed:
                raise ConfigError(
                    f"settings.{a}.{k}", f"is not a setting of {base} (one of {', '.join(allowed)})"
                )
    metrics = data.get("metrics", True)
    if not isinstance(metrics, bool):
        raise ConfigError("metrics", f"= {metrics!r} must be true or false")
    spec = SweepSpec(
        robot=robot,
        joints=list(joints),
        algorithms=list(algorithms),
        objectives=list(objectives),
        reference=reference,
        runs=runs,
        seed=seed,
        budgets=budgets,
        problem=problem,
        settings=settings,
        metrics=metrics,
        source=source,
    )
    # build every problem now: its own checks (t_final, dt, reference of the robot, ...)
    for j in joints:
        for o in objectives:
            try:
                spec.problem_spec(j, o).build()
            except TypeError as exc:
                raise ConfigError("sweep", f"problem options rejected: {exc}") from exc
    return spec


def load_sweep(path) -> SweepSpec:
    """Read and validate a sweep YAML file (see the module docstring)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError("SWEEP", f"= {str(path)!r} cannot be read: {exc}") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError("SWEEP", f"= {str(path)!r} is not valid YAML: {exc}") from exc
    return parse_sweep(data, source=str(path))
