"""The results folder of a sweep: summary table, ANOVA tables, convergence figures.

Files written by :func:`write_report` into the output folder (beside ``tasks/``)::

    summary.md      one table per cell (joint × objective × budget) as ``exo-tune compare``
                    prints it, the ANOVA p-values, and every failed task with its settings
                    and traceback
    summary.csv     one row per cell and algorithm: runs, failures, mean ± sd of the cost
                    and of the main metrics, 80 % iteration, normalised average
    anova.csv       one row per cell and measure: the one-way ANOVA p-value across algorithms
    summary.json    the full statistics of every cell (the CompareResult of compare.json)
    convergence/<robot>_<joint>_<objective>_<budget>.png
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from .runner import SweepRun
from .spec import SweepSpec
from .store import write_json_atomic

#: Metrics of the summary table.
TABLE_METRICS = ("overshoot", "settling_time", "ae", "rmse", "ms")


def cells(spec: SweepSpec, run: SweepRun):
    """Yield ``(name, budget, problem spec, {algorithm: [TaskResult]})`` per cell."""
    by_key = {r.key: r for r in run.results}
    for b in spec.budgets:
        for obj in spec.objectives:
            for j in spec.joints:
                ps = spec.problem_spec(j, obj)
                per = {}
                for algo in spec.algorithms:
                    per[algo] = [
                        by_key[t.key]
                        for t in run.tasks
                        if t.problem == ps
                        and t.algorithm == algo
                        and t.iterations == b.iterations
                        and t.population == b.population
                        and t.max_nfev == b.max_nfev
                    ]
                yield f"{spec.robot}_{j}_{obj}_{b.label}", b, ps, per


def _pad(histories: Sequence[np.ndarray]) -> np.ndarray:
    """Runs of unequal length (an evaluation cap) padded with their last value."""
    n = max(h.size for h in histories)
    return np.array(
        [np.concatenate([h, np.full(n - h.size, h[-1] if h.size else np.nan)]) for h in histories],
        dtype=float,
    )


def write_report(spec: SweepSpec, run: SweepRun, out_dir, *, plots: bool = True) -> dict:
    """Write the summary, ANOVA tables and figures; return the summary dict."""
    from exo_tuner import io
    from exo_tuner.compare import format_table, record_of, summarise

    out = Path(out_dir)
    md = [
        f"# Sweep {spec.source or ''}".rstrip(),
        "",
        f"{len(run.tasks)} tasks: {run.ran} run now on {run.executor}, {run.skipped} "
        f"finished earlier; {len(run.failed)} failed; {run.nfev:,} evaluations. "
        f"Runs: {spec.runs} per algorithm, seeds {spec.seed}…{spec.seed + spec.runs - 1}.",
        "",
    ]
    rows, anova_rows, results = [], [], {}
    figdir = out / "convergence"
    for name, b, ps, per in cells(spec, run):
        records = {a: [record_of(r) for r in rs if r.ok] for a, rs in per.items()}
        records = {a: rs for a, rs in records.items() if rs}
        failed = {a: sum(not r.ok for r in rs) for a, rs in per.items()}
        md += [f"## {spec.robot} {ps.joint}, {ps.objective}, {ps.reference}, budget {b.label}", ""]
        if not records:
            md += ["every task of this cell failed (see Failures)", ""]
            continue
        res = summarise(
            ps.build().describe(), records, dict(runs=spec.runs, seed=spec.seed, **b.__dict__)
        )
        results[name] = res
        md += ["```", format_table(res), "```", ""]
        for s in res.algorithms:
            row = dict(
                cell=name,
                joint=ps.joint,
                objective=ps.objective,
                budget=b.label,
                algorithm=s.algorithm,
                runs=len(s.runs),
                failed=failed[s.algorithm],
                cost_mean=s.cost["mean"],
                cost_sd=s.cost["sd"],
                iter80_mean=s.convergence_iteration["mean"],
                normalised_average=res.normalised_average.get(s.algorithm),
            )
            for m in TABLE_METRICS:
                v = s.metrics.get(m, {})
                row[f"{m}_mean"], row[f"{m}_sd"] = v.get("mean"), v.get("sd")
            rows.append(row)
        anova_rows.append(dict(cell=name, measure="cost", p=res.anova_p_cost))
        anova_rows += [dict(cell=name, measure=m, p=p) for m, p in res.anova_p.items()]
        if plots:
            curves = {
                a: _pad([np.asarray(r.history, dtype=float) for r in rs])
                for a, rs in records.items()
            }
            from exo_tuner.plots import plot_convergence

            plot_convergence(
                curves,
                figdir / f"{name}.png",
                title=f"{spec.robot} {ps.joint} {ps.objective}, {b.label}, {spec.runs} runs",
            )
    if run.failed:
        md += ["## Failures", ""]
        for r in run.failed:
            md += [
                f"### {r.task.get('algorithm')} seed {r.task.get('seed')} (task {r.key})",
                "",
                "settings: `" + str(io.to_jsonable(r.task)) + "`",
                "",
                "```",
                (r.error or "").rstrip(),
                "```",
                "",
            ]
    (out / "summary.md").write_text("\n".join(md) + "\n")
    _csv(out / "summary.csv", rows)
    _csv(out / "anova.csv", anova_rows)
    summary = dict(
        sweep=spec.as_dict(),
        tasks=len(run.tasks),
        ran=run.ran,
        skipped=run.skipped,
        executor=run.executor,
        evaluations=run.nfev,
        wall_time=run.wall_time,
        failed=[dict(key=r.key, task=r.task, error=r.error) for r in run.failed],
        cells=results,
    )
    write_json_atomic(out / "summary.json", io.to_jsonable(summary))
    return summary


def _csv(path: Path, rows: list[dict]) -> None:
    cols = list(rows[0]) if rows else ["cell"]
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        for r in rows:
            w.writerow(
                {
                    k: ("" if v is None or (isinstance(v, float) and not np.isfinite(v)) else v)
                    for k, v in r.items()
                }
            )
