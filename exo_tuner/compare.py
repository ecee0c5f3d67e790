"""The ``compare`` protocol: N independent runs per algorithm on one problem.

For every algorithm: final cost and the papers' metrics of each run's best gains (mean ± sd),
its convergence curve, the iteration reaching 80 % of its final improvement; across
algorithms: one-way ANOVA p-values and the ``000_…`` eq. 23 normalised average of the
Table 8 columns. Run ``r`` of every algorithm uses the same seed (common random numbers are
irrelevant across algorithms, but it keeps a run reproducible by ``(seed, r)``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from exo_sim.errors import ConfigError

from .api import minimise, parse_algorithm
from .optimisers.base import check_int
from .stats import anova_p, summary

#: Columns of 000_ Table 8 (smaller is better) used by the normalised average.
TABLE8_COLUMNS = ("cost", "overshoot", "rise_time", "settling_time", "disturbance_overshoot", "ms")


@dataclass
class RunRecord:
    """One run: seed, best x, its cost, gains, history, budget used, metrics."""

    algorithm: str
    seed: int
    x: np.ndarray
    cost: float
    gains: np.ndarray | None
    history: np.ndarray
    nfev: int
    wall_time: float
    convergence_iteration: int | None
    metrics: dict[str, float] = field(default_factory=dict)


@dataclass
class AlgorithmSummary:
    """All runs of one algorithm and their statistics."""

    algorithm: str
    runs: list[RunRecord]
    cost: dict[str, float]
    convergence_iteration: dict[str, float]
    metrics: dict[str, dict[str, float]]
    mean_curve: np.ndarray


@dataclass
class CompareResult:
    """Outcome of :func:`compare`."""

    problem: dict
    algorithms: list[AlgorithmSummary]
    anova_p_cost: float
    anova_p: dict[str, float]
    normalised_average: dict[str, float]
    settings: dict


def normalised_averages(
    rows: dict[str, dict[str, float]], columns: Sequence[str] = TABLE8_COLUMNS
) -> dict[str, float]:
    """Eq. 23 normalised average of each row over ``columns`` (those finite in every row)."""
    from exo_sim.metrics import normalised_average

    names = list(rows)
    cols = [c for c in columns if all(np.isfinite(rows[n].get(c, np.nan)) for n in names)]
    if not names or not cols:
        return {n: float("nan") for n in names}
    table = np.array([[rows[n][c] for c in cols] for n in names], dtype=float)
    return dict(zip(names, map(float, normalised_average(table)), strict=True))


def compare(
    problem,
    algorithms: Sequence[str],
    *,
    runs: int = 10,
    seed: int = 0,
    iterations: int | None = None,
    population: int | None = None,
    max_nfev: int | None = None,
    metrics: bool = True,
    progress: Callable[[str, int, object], object] | None = None,
    settings: dict | None = None,
    executor=None,
    quiet: bool = True,
) -> CompareResult:
    """Run every algorithm ``runs`` times on ``problem``.

    Parameters
    ----------
    problem : TuningProblem, :class:`exo_tuner.sweep.ProblemSpec` or object with
        ``objective``, ``bounds`` (and optionally ``gains``, ``metrics``, ``describe``)
    algorithms : sequence of str
        Names from :data:`exo_tuner.ALGORITHM_NAMES`.
    runs : int
        Independent runs per algorithm (``001_…`` Table 7: 10).
    seed : int
        Run ``r`` uses seed ``seed + r``.
    iterations, population, max_nfev : int, optional
        Same for every algorithm; default each algorithm's published settings.
    metrics : bool
        Compute ``problem.metrics`` of each run's best x.
    progress : callable, optional
        ``progress(algorithm, run, IntermediateResult)`` after every iteration; return
        ``True`` to stop that run. Serial executor only (on Dask the iterations run on the
        workers; the sweep's task progress is printed instead unless ``quiet``).
    settings : dict, optional
        ``{algorithm: {setting: value}}`` passed to the optimisers.
    executor : SerialExecutor or DaskExecutor, optional
        Where the runs execute (:mod:`exo_tuner.sweep`); default serial, in this process.
        Every run is an independent task with its own seed, so the result does not depend
        on the executor.
    quiet : bool
        No task progress lines (the Dask executor).

    Returns
    -------
    CompareResult

    Raises
    ------
    RuntimeError
        If a run raised (its settings and traceback in the message).
    """
    from .sweep.executors import SerialExecutor
    from .sweep.runner import run_tasks
    from .sweep.tasks import Task

    runs = check_int("runs", runs, 1, 10_000)
    seed = check_int("seed", seed, 0)
    if not algorithms:
        raise ConfigError("algorithms", "is empty, expected at least one algorithm")
    for a in algorithms:
        parse_algorithm(a)
    settings = settings or {}
    t0 = time.perf_counter()
    tasks = [
        Task(
            problem,
            algo,
            seed + r,
            iterations,
            population,
            max_nfev,
            tuple(sorted(dict(settings.get(algo, {})).items())),
            metrics,
        )
        for algo in algorithms
        for r in range(runs)
    ]
    on_it = None
    if progress is not None:

        def on_it(i, info):
            return progress(tasks[i].algorithm, tasks[i].seed - seed, info)

    executor = executor or SerialExecutor()
    sweep = run_tasks(
        tasks,
        executor,
        quiet=quiet or executor.name == "serial",
        on_iteration=on_it,
        label="compare",
    )
    if sweep.failed:
        bad = sweep.failed[0]
        raise RuntimeError(
            f"{len(sweep.failed)} of {len(tasks)} runs failed; the first: {bad.task}\n{bad.error}"
        )
    records = {
        algo: [record_of(r) for r in sweep.results if r.task["algorithm"] == algo]
        for algo in algorithms
    }
    prob = problem.build() if hasattr(problem, "build") else problem
    desc = prob.describe() if hasattr(prob, "describe") else {}
    return summarise(
        desc,
        records,
        dict(
            runs=runs,
            seed=seed,
            iterations=iterations,
            population=population,
            max_nfev=max_nfev,
            executor=executor.name,
            wall_time=time.perf_counter() - t0,
        ),
    )


def record_of(res) -> RunRecord:
    """The :class:`RunRecord` of a finished :class:`exo_tuner.sweep.TaskResult`."""
    return RunRecord(
        res.task["algorithm"],
        int(res.task["seed"]),
        res.x,
        res.cost,
        res.gains,
        res.history,
        res.nfev,
        res.wall_time,
        res.convergence_iteration,
        dict(res.metrics),
    )


def summarise(problem: dict, records: dict[str, list[RunRecord]], settings: dict) -> CompareResult:
    """Statistics of the runs of each algorithm on one problem (the ``compare`` protocol).

    Parameters
    ----------
    problem : dict
        Description of the problem.
    records : dict
        ``{algorithm: [RunRecord, ...]}``, in the order of the table.
    settings : dict
        Recorded as :attr:`CompareResult.settings`.
    """
    out = []
    for algo, recs in records.items():
        runs = [np.asarray(rec.history, dtype=float) for rec in recs]
        same = len({h.shape for h in runs}) == 1
        hist = np.array(runs, dtype=float) if runs and same else np.zeros((0, 0))
        met_names = sorted(
            {k for rec in recs for k, v in rec.metrics.items() if isinstance(v, float)}
        )
        out.append(
            AlgorithmSummary(
                algorithm=algo,
                runs=recs,
                cost=summary([rec.cost for rec in recs]),
                convergence_iteration=summary(
                    [
                        np.nan if rec.convergence_iteration is None else rec.convergence_iteration
                        for rec in recs
                    ]
                ),
                metrics={
                    m: summary([rec.metrics.get(m, np.nan) for rec in recs]) for m in met_names
                },
                mean_curve=np.mean(np.where(np.isfinite(hist), hist, np.nan), axis=0)
                if hist.ndim == 2 and hist.size
                else np.array([]),
            )
        )
    p_cost = anova_p([[rec.cost for rec in s.runs] for s in out])
    common = set.intersection(*(set(s.metrics) for s in out)) if out else set()
    p_met = {m: anova_p([[rec.metrics[m] for rec in s.runs] for s in out]) for m in sorted(common)}
    rows = {
        s.algorithm: {"cost": s.cost["mean"], **{m: v["mean"] for m, v in s.metrics.items()}}
        for s in out
    }
    norm = normalised_averages(rows)
    return CompareResult(
        problem=problem,
        algorithms=out,
        anova_p_cost=p_cost,
        anova_p=p_met,
        normalised_average=norm,
        settings=settings,
    )


def format_table(res: CompareResult) -> str:
    """Plain-text summary: mean ± sd of cost and the main metrics, p-values."""
    cols = ("overshoot", "settling_time", "ae", "rmse", "ms")
    head = (
        f"{'algorithm':22s} {'cost mean ± sd':>24s} {'iter80':>7s} "
        + " ".join(f"{c:>18s}" for c in cols)
        + f" {'norm.avg':>9s}"
    )
    lines = [head]
    for s in res.algorithms:
        cells = []
        for c in cols:
            m = s.metrics.get(c)
            cells.append(f"{m['mean']:9.4g} ± {m['sd']:<6.2g}" if m else f"{'-':>18s}")
        lines.append(
            f"{s.algorithm:22s} {s.cost['mean']:12.6g} ± {s.cost['sd']:<9.3g} "
            f"{s.convergence_iteration['mean']:7.1f} "
            + " ".join(cells)
            + f" {res.normalised_average.get(s.algorithm, np.nan):9.4f}"
        )
    lines.append(f"one-way ANOVA p-value (final cost): {res.anova_p_cost:.4g}")
    for name in ("ae", "rmse"):
        if name in res.anova_p:
            lines.append(f"one-way ANOVA p-value ({name}): {res.anova_p[name]:.4g}")
    return "\n".join(lines)


@dataclass
class ObjectiveRow:
    """One controller of an objective table: algorithm, objective, its best run."""

    algorithm: str
    objective: str
    x: np.ndarray
    gains: np.ndarray | None
    metrics: dict[str, float]
    normalised_average: float = float("nan")


def compare_objectives(
    make,
    algorithms: Sequence[str],
    objectives: Sequence[str],
    *,
    seed: int = 0,
    iterations: int | None = None,
    population: int | None = None,
    columns: Sequence[str] = TABLE8_COLUMNS,
) -> list[ObjectiveRow]:
    """``000_…`` Table 8: tune once per (algorithm, objective), then normalise (eq. 23) every
    metric column over **all** the controllers of the table and average each row.

    Parameters
    ----------
    make : callable
        ``make(objective) -> TuningProblem`` (e.g. ``functools.partial(make_problem,
        'rax1', 'j1')``).
    algorithms, objectives : sequence of str
    seed, iterations, population : as in :func:`compare`.
    columns : metrics entering the normalised average; ``cost`` is the row's own objective.
    """
    if not algorithms or not objectives:
        raise ConfigError("algorithms", "and objectives must both be non-empty")
    rows = []
    for obj in objectives:
        prob = make(obj)
        for algo in algorithms:
            res = minimise(
                prob.objective,
                prob.bounds,
                algo,
                iterations=iterations,
                population=population,
                seed=seed,
                verify=getattr(prob, "is_stable", None),
            )
            met = prob.metrics(res.x) if res.success else {}
            rows.append(
                ObjectiveRow(algo, obj, res.x, prob.gains(res.x) if res.success else None, met)
            )
    norm = normalised_averages({f"{r.algorithm}/{r.objective}": r.metrics for r in rows}, columns)
    for r in rows:
        r.normalised_average = norm[f"{r.algorithm}/{r.objective}"]
    return rows
