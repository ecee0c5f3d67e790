"""Generate ``docs/paper-comparison.md``: the papers' tables beside ours, on our models.

One command regenerates the page, its raw numbers (``docs/paper-comparison.json``) and its
figures (``docs/figures/pc_*.png``)::

    .venv/bin/python scripts/paper_comparison.py            # published settings
    .venv/bin/python scripts/paper_comparison.py --quick    # tiny budgets, smoke test
    .venv/bin/python scripts/paper_comparison.py --render-only   # page + figures from the JSON
    .venv/bin/python scripts/paper_comparison.py --executor dask --workers 2   # on Dask
    .venv/bin/python scripts/paper_comparison.py --executor dask --scheduler tcp://host:8786

Every tuning run (RAX-1 tables, LLE Tables 5 and 7) is an independent task with its own seed
(:mod:`exo_tuner.sweep`), so ``--executor dask`` gives the same numbers as the default
``serial``, only sooner; the evaluations of the tuned gains run in this process.

Everything is computed with the project's APIs (``exo_tuner.sweep`` tasks, ``make_problem``,
``exo_tuner.compare.compare``, ``exo_tuner.zn.ziegler_nichols``, the metrics of
``TuningProblem.metrics``); the published numbers come from ``scripts/_paper_tables.py``.

* RAX-1 (``000_…``): PSO-PID and ABC-PID under ISE, IAE, ITSE, ITAE per joint (Tables 6–8),
  the paper's own gains (ZN included) on our eq. 9 model, our Ziegler-Nichols search.
* LLE (``001_…``): GA, PSO, ABBO step metrics (Table 5), BBO-C, BBO-C-α, ABBO over N runs on
  the gait with the ANOVA p-value (Table 7), 80 % convergence iterations, the Table 8 gains on
  both inductance readings beside our ABBO gains.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import shlex
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

import _paper_tables as P  # noqa: E402

from exo_sim.plants.rax1 import RAX1_U_MAX_LINEAR, RAX1Linear  # noqa: E402
from exo_tuner.compare import TABLE8_COLUMNS, compare, normalised_averages  # noqa: E402
from exo_tuner.problems import RAX1_N, lle_gains, make_problem  # noqa: E402
from exo_tuner.stats import anova_p  # noqa: E402
from exo_tuner.sweep import Task, make_executor, run_tasks  # noqa: E402
from exo_tuner.zn import ziegler_nichols  # noqa: E402

OBJECTIVES = ("ise", "iae", "itse", "itae")
RAX1_ALGOS = ("pso", "abc")
TABLE5_ALGOS = ("ga", "pso", "abbo", "abbo[blend]")
TABLE7_ALGOS = ("bbo_c", "bbo_c_alpha", "abbo", "abbo[blend]", "bbo")
LLE_JOINTS = ("hip", "knee")
#: RAX-1 metrics window (s): longer than the 2 s tuning window so that slow responses (the
#: paper's ZN settles in 4.5 s) can settle; the cost column is the 2 s tuning cost.
RAX1_EVAL_T = 5.0
#: "No saturation" reading of the RAX-1 input (the largest limit RAX1Linear takes).
RAX1_U_UNSAT = 1e6
#: LLE gait window (s): one stride at f = π rad/s (eqs. 41–44).
GAIT_T = 2.0
LABELS = {"pso": "PSO", "abc": "ABC", "zn": "ZN", "ga": "GA", "abbo": "ABBO[printed]",
          "abbo[blend]": "ABBO[blend]", "bbo_c": "BBO-C", "bbo_c_alpha": "BBO-C-α",
          "bbo": "BBO (Simon)"}

_T0 = time.perf_counter()


def log(msg: str) -> None:
    """Progress line with the elapsed wall time, on stderr (stdout stays clean)."""
    print(f"[{time.perf_counter() - _T0:7.1f} s] {msg}", file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- formatting


def fmt(v: Any, digits: int = 4) -> str:
    """One table cell: ``–`` for missing, ``∞`` for inf, else ``digits`` significant digits."""
    if v is None:
        return "–"
    v = float(v)
    if math.isnan(v):
        return "–"
    if math.isinf(v):
        return "∞"
    if v == 0:
        return "0"
    return f"{v:.{digits}g}"


def diff(ours: Any, paper: Any) -> str:
    """How far ``ours`` is from ``paper``: relative (%) where the paper's value is non-zero,
    absolute otherwise; empty where either is missing or not finite."""
    if ours is None or paper is None:
        return ""
    o, p = float(ours), float(paper)
    if not (math.isfinite(o) and math.isfinite(p)):
        return ""
    if p == 0:
        return f"{o - p:+.3g}"
    rel = 100.0 * (o - p) / abs(p)
    return "0 %" if abs(rel) < 0.5 else f"{rel:+.0f} %"


def cell(ours: Any, paper: Any, digits: int = 4) -> str:
    """``ours (Δ vs paper)``."""
    d = diff(ours, paper)
    return fmt(ours, digits) + (f" ({d})" if d else "")


def table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A markdown table."""
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def jsonable(o: Any) -> Any:
    """Plain JSON types: arrays to lists, non-finite floats to None, floats to 6 digits."""
    if isinstance(o, Mapping):
        return {str(k): jsonable(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [jsonable(v) for v in o]
    if isinstance(o, np.ndarray):
        return jsonable(o.tolist())
    if isinstance(o, (bool, np.bool_)):
        return bool(o)
    if isinstance(o, (int, np.integer)):
        return int(o)
    if isinstance(o, (float, np.floating)):
        f = float(o)
        return float(f"{f:.6g}") if math.isfinite(f) else None
    return o


def _metrics(m: Mapping[str, Any]) -> dict[str, float]:
    return {k: float(v) for k, v in m.items() if isinstance(v, (float, int, np.floating))
            and not isinstance(v, bool)}


# --------------------------------------------------------------------------- RAX-1


def _run(cfg: argparse.Namespace, tasks: list, label: str) -> list:
    """Run independent tuning tasks on the chosen executor; their results in task order
    (each with ``x``, ``cost``, ``history``, ``nfev``, ``wall_time``, ``success``)."""
    run = run_tasks(tasks, cfg.executor_obj, quiet=cfg.executor_obj.name == "serial",
                    label=label)
    if run.failed:
        bad = run.failed[0]
        raise RuntimeError(f"{label}: {len(run.failed)} runs failed; the first: {bad.task}\n"
                           f"{bad.error}")
    return run.results


def run_rax1(cfg: argparse.Namespace) -> dict:
    """RAX-1 Tables 6–8 on the eq. 9 linear model, and Ziegler-Nichols."""
    out: dict = {}
    for j in ("j1", "j2"):
        t0 = time.perf_counter()
        tune_p = {o: make_problem("rax1", j, o) for o in OBJECTIVES}
        eval_p = {o: make_problem("rax1", j, o, t_final=RAX1_EVAL_T) for o in OBJECTIVES}

        def evaluate(x, obj: str, tp=tune_p, ep=eval_p) -> dict[str, float]:
            m = _metrics(ep[obj].metrics(np.asarray(x, dtype=float)))
            m["cost"] = float(tp[obj].objective(np.atleast_2d(x))[0])
            return m

        log(f"RAX-1 {j}: Ziegler-Nichols ultimate-gain search (P control, eq. 9)")
        zn = ziegler_nichols(tune_p["iae"].plant, j, t_final=cfg.zn_t_final,
                             hold_gains=tune_p["iae"].hold_gains, n_filter=RAX1_N[j])
        zn_d = dict(exists=zn.exists, ku=zn.ultimate.ku, tu=zn.ultimate.tu,
                    message=zn.ultimate.message, n_sim=zn.ultimate.n_sim,
                    gains=None if zn.gains is None else zn.gains.tolist())
        ku_txt = f"Ku = {zn.ultimate.ku:.4g}" if zn.exists else "no Ku"
        log(f"RAX-1 {j}: ZN {ku_txt}: "
            f"{zn.ultimate.message}")
        ours: dict[str, dict] = {}
        cells = [(obj, algo) for obj in OBJECTIVES for algo in RAX1_ALGOS]
        done = _run(cfg, [Task(tune_p[obj], algo, cfg.seed, cfg.rax_iterations,
                               cfg.rax_population, metrics=False) for obj, algo in cells],
                    f"RAX-1 {j}")
        for (obj, algo), res in zip(cells, done, strict=True):
            m = evaluate(res.x, obj) if res.success else {}
            ours[f"{algo}/{obj}"] = dict(x=res.x.tolist(), cost=res.cost, metrics=m,
                                         nfev=res.nfev, wall_time=res.wall_time,
                                         success=res.success)
            log(f"RAX-1 {j} {LABELS[algo]}/{obj.upper()}: cost {res.cost:.4g}, "
                f"OS {m.get('overshoot', float('nan')):.3g} %, {res.nfev} evals, "
                f"{res.wall_time:.1f} s")
        norm = normalised_averages({k: v["metrics"] for k, v in ours.items()},
                                   TABLE8_COLUMNS)
        for k, v in ours.items():
            v["normalised_average"] = norm[k]
        paper_on_ours: dict[str, dict] = {}
        for (ctrl, obj), g in P.RAX1_GAINS[j].items():
            o = "iae" if obj == "-" else obj
            m = evaluate(g, o)
            if ctrl == "zn":
                m["cost"] = float("nan")    # the paper gives ZN no cost (cost under IAE below)
                m["iae"] = float(tune_p["iae"].objective(np.atleast_2d(g))[0])
            paper_on_ours[f"{ctrl}/{obj}"] = dict(x=list(g), metrics=m)
        norm_p = normalised_averages({k: v["metrics"] for k, v in paper_on_ours.items()
                                      if not k.startswith("zn")}, TABLE8_COLUMNS)
        for k, v in paper_on_ours.items():
            v["normalised_average"] = norm_p.get(k, float("nan"))
        # the paper gives no saturation limits (MODELS.md §2 reads |u| <= 10): its gains on
        # eq. 9 without saturation (|u| <= 1e6), the other end of that reading
        unsat = {o: dataclasses.replace(make_problem("rax1", j, o, t_final=RAX1_EVAL_T),
                                        plant=RAX1Linear(u_max=RAX1_U_UNSAT))
                 for o in OBJECTIVES}
        unsat_tune = {o: dataclasses.replace(tune_p[o], plant=RAX1Linear(u_max=RAX1_U_UNSAT))
                      for o in OBJECTIVES}
        paper_unsat: dict[str, dict] = {}
        for (ctrl, obj), g in P.RAX1_GAINS[j].items():
            o = "iae" if obj == "-" else obj
            m = _metrics(unsat[o].metrics(np.asarray(g, dtype=float)))
            m.pop("disturbance_overshoot", None)   # the load is 10 % of the input limit
            m["cost"] = (float("nan") if ctrl == "zn"
                         else float(unsat_tune[o].objective(np.atleast_2d(g))[0]))
            paper_unsat[f"{ctrl}/{obj}"] = dict(x=list(g), metrics=m)
        log(f"RAX-1 {j}: the paper's gains evaluated without saturation")
        # eq. 23 applied to the paper's own Table 8 numbers (consistency check of the reading)
        prow = {f"{c}/{o}": dict(zip(TABLE8_COLUMNS, vals[:6], strict=True))
                for (c, o), vals in P.RAX1_TABLE8[j].items() if c != "zn"}
        norm_check = normalised_averages(prow, TABLE8_COLUMNS)
        zn_d["t_final"] = cfg.zn_t_final
        out[j] = dict(zn=zn_d, ours=ours, paper_gains_on_ours=paper_on_ours,
                      paper_gains_unsaturated=paper_unsat, u_unsat=RAX1_U_UNSAT,
                      paper_norm_recomputed=norm_check, wall_time=time.perf_counter() - t0)
    return out


# --------------------------------------------------------------------------- LLE


def _lle_reading(x: Sequence[float], reading: str) -> list[float]:
    """Eq. 12 vector of a published ``(Kp, Ki, Kd, N)``: ``literal`` (Kd of eq. 12) or
    ``matlab`` (the printed Kd read as MATLAB's Kd', i.e. eq. 12's Kd = Kd'·N)."""
    kp, ki, kd, n = (float(v) for v in x)
    return [kp, ki, kd, n] if reading == "literal" else [kp, ki, kd * n, n]


def lle_eval(x: Sequence[float], side: str, joint: str, inductance: str = "mH",
             hold: dict[str, Sequence[float]] | None = None) -> dict[str, dict]:
    """Step (0.5 rad, 3 s) and gait (one stride) metrics of one eq. 12 vector."""
    hold_g = None if hold is None else np.array([lle_gains(hold[k]) for k in LLE_JOINTS])
    out = {}
    for ref, kw in (("step", {}), ("gait", dict(reference="gait", t_final=GAIT_T))):
        p = make_problem("lle", f"{side}_{joint}", "rmse", inductance=inductance,
                         hold_gains=hold_g, **kw)
        out[ref] = _metrics(p.metrics(np.asarray(x, dtype=float)))
    return out


def run_table5(cfg: argparse.Namespace) -> dict:
    """``001_…`` Table 5: GA, PSO, ABBO (both variants) tuned on the step (RMSE)."""
    out: dict = {}
    probs = {joint: make_problem("lle", f"left_{joint}", "rmse") for joint in LLE_JOINTS}
    # 001_ Table 4: PSO inertia 1.2 (constant), c1 = c2 = 2
    pso = dict(w_max=P.LLE_TABLE4["pso"]["inertia"], w_min=P.LLE_TABLE4["pso"]["inertia"])
    cells = [(joint, algo) for joint in LLE_JOINTS for algo in TABLE5_ALGOS]
    done = _run(cfg, [Task(probs[joint], algo, cfg.seed, cfg.table5_iterations,
                           cfg.lle_population,
                           settings=tuple(sorted(pso.items())) if algo == "pso" else (),
                           metrics=False) for joint, algo in cells], "LLE Table 5")
    for (joint, algo), res in zip(cells, done, strict=True):
        prob = probs[joint]
        out.setdefault(joint, {})
        s = pso if algo == "pso" else {}
        m = _metrics(prob.metrics(res.x)) if res.success else {}
        out[joint][algo] = dict(x=res.x.tolist(), cost=res.cost, metrics=m,
                                history=res.history, nfev=res.nfev,
                                wall_time=res.wall_time, settings=s)
        log(f"LLE Table 5 {joint} {LABELS[algo]}: RMSE {res.cost:.4g}, OS "
            f"{m.get('overshoot', float('nan')):.3g} %, ts "
            f"{m.get('settling_time', float('nan')):.3g} s, {res.nfev} evals, "
            f"{res.wall_time:.1f} s")
    return out


def run_table7(cfg: argparse.Namespace) -> dict:
    """``001_…`` Table 7 and the 80 % convergence: N runs per algorithm on the gait."""
    out: dict = {}
    every = max(cfg.lle_iterations // 4, 1)
    for joint in LLE_JOINTS:
        prob = make_problem("lle", f"left_{joint}", "rmse", reference="gait", t_final=GAIT_T)
        t_run = [time.perf_counter()]

        def progress(algo: str, run: int, info, joint=joint, t_run=t_run) -> None:
            if info.iteration % every == 0 or info.iteration == cfg.lle_iterations:
                log(f"LLE Table 7 {joint} {LABELS[algo]} run {run + 1}/{cfg.runs}: it "
                    f"{info.iteration}/{cfg.lle_iterations}, RMSE {info.cost:.4g}")

        res = compare(prob, list(cfg.table7_algorithms), runs=cfg.runs, seed=cfg.seed,
                      iterations=cfg.lle_iterations, population=cfg.lle_population,
                      progress=progress, executor=cfg.executor_obj, quiet=False)
        algos = {}
        for s in res.algorithms:
            algos[s.algorithm] = dict(
                cost=s.cost, conv80=s.convergence_iteration,
                ae=s.metrics.get("ae"), rmse=s.metrics.get("rmse"), me=s.metrics.get("me"),
                runs=[dict(seed=r.seed, x=r.x.tolist(), cost=r.cost, nfev=r.nfev,
                           wall_time=r.wall_time, conv80=r.convergence_iteration,
                           improved=bool(np.isfinite(r.history).any()
                                         and r.history[np.isfinite(r.history)][0]
                                         > r.history[-1]),
                           ae=r.metrics.get("ae"), rmse=r.metrics.get("rmse"),
                           history=r.history) for r in s.runs])
        ae = {a: [r["ae"] for r in v["runs"]] for a, v in algos.items()}
        p_sets = {"bbo_c,bbo_c_alpha,abbo": ("bbo_c", "bbo_c_alpha", "abbo"),
                  "bbo_c,bbo_c_alpha,abbo[blend]": ("bbo_c", "bbo_c_alpha", "abbo[blend]")}
        anova = {k: anova_p([ae[a] for a in v if a in ae]) for k, v in p_sets.items()}
        anova_cost = {k: anova_p([[r["cost"] for r in algos[a]["runs"]] for a in v
                                  if a in algos]) for k, v in p_sets.items()}
        out[joint] = dict(algorithms=algos, anova_p_ae=anova, anova_p_rmse=anova_cost,
                          wall_time=res.settings["wall_time"])
        log(f"LLE Table 7 {joint}: done in {res.settings['wall_time']:.0f} s, ANOVA p (AE) "
            + ", ".join(f"{k}: {v:.3g}" for k, v in anova.items()))
    return out


def run_table8(t5: dict, t7: dict) -> dict:
    """``001_…`` Table 8 gains on our model (inductance × reading) and our ABBO gains."""
    out: dict = {"published": {}, "ours": {}}
    for ind in ("mH", "H"):
        for reading in ("literal", "matlab"):
            key = f"{ind}/{reading}"
            hold = {k: _lle_reading(P.LLE_TABLE8[k], reading) for k in LLE_JOINTS}
            out["published"][key] = {
                side: {j: lle_eval(hold[j], side, j, ind, hold) for j in LLE_JOINTS}
                for side in ("left", "right")}
            log(f"LLE Table 8 gains on L = 1.372 {ind}, {reading} eq. 12 reading: evaluated")
    for joint in LLE_JOINTS:
        cands = {}
        for algo in ("abbo", "abbo[blend]"):
            if algo in t5.get(joint, {}):
                cands[f"{algo} (step)"] = t5[joint][algo]["x"]
            runs = t7.get(joint, {}).get("algorithms", {}).get(algo, {}).get("runs", [])
            if runs:
                best = min(runs, key=lambda r: r["cost"])
                cands[f"{algo} (gait, best of {len(runs)})"] = best["x"]
        out["ours"][joint] = {k: dict(x=x, eval=lle_eval(x, "left", joint))
                              for k, x in cands.items()}
    return out


# --------------------------------------------------------------------------- figures


def _save(fig, path: Path) -> str:
    """Lay out, write (100 dpi) and close ``fig``; return the file name."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path.name


def _plot_step_column(axes, prob, cands: dict, published_prefix: str, title: str,
                      u_label: str) -> None:
    """Plot the step responses (top) and inputs (bottom) of ``cands`` on one figure column.

    Candidates whose label starts with ``published_prefix`` (the papers' gains) are dotted.
    """
    ji = prob.joint_index
    for i, (lab, x) in enumerate(cands.items()):
        res = prob.simulate(np.asarray(x, dtype=float))
        if i == 0:
            axes[0].plot(res.t, res.r[:, ji], "k--", lw=1, label="reference")
        ls = ":" if lab.startswith(published_prefix) else "-"
        axes[0].plot(res.t, res.q[0, :, ji], ls, color=f"C{i}", label=lab)
        axes[1].plot(res.t, res.u[0, :, ji], ls, color=f"C{i}", lw=0.8)
    axes[0].set_title(title)
    axes[0].set_ylabel("position (rad)")
    axes[1].set_ylabel(u_label)
    axes[1].set_xlabel("time (s)")
    for a in axes:
        a.grid(True, alpha=0.3)
    axes[0].legend(fontsize=8)


def make_figures(data: dict, figdir: Path) -> list[str]:
    """PNG figures from the computed data (responses are re-simulated from the gains)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt


    figdir.mkdir(parents=True, exist_ok=True)
    made = []
    rax = data.get("rax1", {})
    if rax:
        fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        for col, j in enumerate(("j1", "j2")):
            prob = make_problem("rax1", j, "iae", t_final=RAX1_EVAL_T)
            cands = {f"ours {LABELS[a]}/IAE": rax[j]["ours"][f"{a}/iae"]["x"]
                     for a in RAX1_ALGOS}
            cands["paper ABC/IAE gains"] = rax[j]["paper_gains_on_ours"]["abc/iae"]["x"]
            cands["paper ZN gains"] = rax[j]["paper_gains_on_ours"]["zn/-"]["x"]
            _plot_step_column(axes[:, col], prob, cands, "paper",
                              f"RAX-1 {j}, 1 rad step, eq. 9 linear model",
                              "controller output u (|u| ≤ 10)")
        made.append(_save(fig, figdir / "pc_rax1_steps.png"))
    t5 = data.get("lle_table5", {})
    t8 = data.get("lle_table8", {})
    if t5:
        fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        for col, joint in enumerate(LLE_JOINTS):
            prob = make_problem("lle", f"left_{joint}", "rmse")
            cands = {LABELS[a]: v["x"] for a, v in t5[joint].items()}
            cands["Table 8 (published, mH)"] = list(P.LLE_TABLE8[joint])
            _plot_step_column(axes[:, col], prob, cands, "Table",
                              f"LLE left {joint}, {prob.settings['step']:+g} rad step, "
                              "L = 1.372 mH",
                              "motor voltage U (V)")
        made.append(_save(fig, figdir / "pc_lle_table5_steps.png"))
    t7 = data.get("lle_table7", {})
    for joint, v in t7.items():
        fig, ax = plt.subplots(figsize=(8, 4.5))
        n_runs = 0
        for i, (a, s) in enumerate(v["algorithms"].items()):
            h = np.array([[np.nan if c is None else c for c in r["history"]]
                          for r in s["runs"]], dtype=float)
            n_runs = h.shape[0]
            it = np.arange(1, h.shape[1] + 1)
            ax.plot(it, h.T, color=f"C{i}", lw=0.5, alpha=0.35)
            ax.plot(it, np.nanmean(h, axis=0), color=f"C{i}", lw=2, label=LABELS[a])
        for a, c in P.LLE_CONV80[joint].items():
            if a in v["algorithms"]:
                i = list(v["algorithms"]).index(a)
                ax.axvline(c, color=f"C{i}", ls=":", lw=1)
        ax.set_yscale("log")
        ax.set_xscale("log")
        ax.set_xlabel("iteration (log scale)")
        ax.set_ylabel("best-so-far gait RMSE (rad)")
        ax.set_title(f"LLE left {joint}: convergence on the gait\n({n_runs} runs thin, mean "
                     "bold; dotted: the paper's 80 % iteration)", fontsize=10)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
        made.append(_save(fig, figdir / f"pc_lle_convergence_{joint}.png"))
    if t7:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, joint in zip(axes, LLE_JOINTS, strict=True):
            algos = [a for a in t7[joint]["algorithms"] if a != "bbo"]
            vals = [[r["ae"] for r in t7[joint]["algorithms"][a]["runs"]
                     if r["ae"] is not None] for a in algos]
            ax.boxplot(vals)
            for i, vv in enumerate(vals, start=1):
                ax.plot(np.full(len(vv), float(i)), vv, "k.", ms=3, alpha=0.6)
            ax.set_xticks(range(1, len(algos) + 1), [LABELS[a] for a in algos], fontsize=8)
            ax.set_ylabel("gait AE of the best gains (rad)")
            ax.set_title(f"LLE left {joint}: AE over the runs (Table 7)")
            ax.grid(True, alpha=0.3)
        made.append(_save(fig, figdir / "pc_lle_table7_ae.png"))
    if t8:
        fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
        for row, ind in enumerate(("mH", "H")):
            for col, joint in enumerate(LLE_JOINTS):
                ax = axes[row, col]
                # (label, eq. 12 vector, reading of the held joint)
                cands = [("Table 8 gains, literal eq. 12", "literal", None)]
                if ind == "mH":
                    for lab, v in t8.get("ours", {}).get(joint, {}).items():
                        if "gait" in lab:
                            algo = lab.split(" ")[0]
                            cands.append((f"ours {LABELS.get(algo, algo)} "
                                          f"{lab[len(algo) + 1:]}", "literal", v["x"]))
                else:
                    cands.append(("Table 8 gains, Kd read as MATLAB Kd'", "matlab", None))
                lo, hi = None, None
                for i, (lab, reading, x) in enumerate(cands):
                    hold = {k: _lle_reading(P.LLE_TABLE8[k], reading) for k in LLE_JOINTS}
                    hold_g = np.array([lle_gains(hold[k]) for k in LLE_JOINTS])
                    prob = make_problem("lle", f"left_{joint}", "rmse", reference="gait",
                                        t_final=GAIT_T, inductance=ind, hold_gains=hold_g)
                    ji = prob.joint_index
                    res = prob.simulate(np.asarray(hold[joint] if x is None else x,
                                                   dtype=float))
                    if i == 0:
                        ax.plot(res.t, res.r[:, ji], "k--", lw=1, label="reference")
                        lo, hi = float(res.r[:, ji].min()), float(res.r[:, ji].max())
                    ax.plot(res.t, res.q[0, :, ji], color=f"C{i}", label=lab)
                span = hi - lo
                ax.set_ylim(lo - 0.5 * span, hi + 0.5 * span)
                ax.set_title(f"left {joint}, gait (eqs. 41–44), L = 1.372 {ind}")
                ax.set_ylabel("position (rad)")
                ax.grid(True, alpha=0.3)
                ax.legend(fontsize=7)
        for ax in axes[1]:
            ax.set_xlabel("time (s)")
        made.append(_save(fig, figdir / "pc_lle_gait.png"))
    return made


# --------------------------------------------------------------------------- page


def _steps_txt(data: Mapping) -> str:
    """The LLE step of each joint, from the run (the knee steps into flexion, −0.5 rad)."""
    st = data.get("lle_step") or {}
    if not st:
        return "a 0.5 rad step"
    return "a step of " + " and ".join(f"{v:+g} rad (left {j})".replace("-", "−")
                                       for j, v in st.items())


def _improved(run: Mapping) -> bool:
    """Whether a run's best cost fell after its first iteration (from the JSON history)."""
    if "improved" in run:
        return bool(run["improved"])
    h = [c for c in run.get("history") or [] if c is not None]
    return bool(h) and h[0] > h[-1]


def _conv80(runs: Sequence[Mapping]) -> dict[str, Any]:
    """80 % iterations of the runs that improved after their first iteration (``None`` for a
    run that never did: ``convergence_iteration`` returns ``None`` there; JSON written
    before that change holds 1, so the ``improved`` flag decides)."""
    per = [r["conv80"] if _improved(r) else None for r in runs]
    ok = [v for v in per if v is not None]
    return dict(per=per, n=len(ok), of=len(per),
                mean=float(np.mean(ok)) if ok else None,
                median=float(np.median(ok)) if ok else None)


def _conv_cell(c: Mapping) -> str:
    if not c["n"]:
        return f"no improvement in {c['of']} runs"
    out = f"{fmt(c['mean'], 3)} ({fmt(c['median'], 3)})"
    return out + (f", {c['n']} of {c['of']} runs improved" if c["n"] < c["of"] else "")


def _g(d: Mapping | None, *keys: str) -> Any:
    for k in keys:
        if not isinstance(d, Mapping) or k not in d:
            return None
        d = d[k]
    return d


def render(data: dict, figures: Sequence[str]) -> str:
    """The markdown page from the computed data."""
    cfg = data["settings"]
    L: list[str] = []
    w = L.append
    w("# Paper comparison: the papers' tables beside ours\n")
    cmd = cfg["command"]
    rr = cfg.get("reduction_reason") or ""
    if rr and shlex.quote(rr) not in cmd:
        cmd = cmd.replace(rr, shlex.quote(rr))
    w("Generated by `" + cmd + "`, started " + data["generated"] + " (wall time "
      f"{data['wall_time']:.0f} s). Do not edit by hand; the raw numbers are in "
      "`paper-comparison.json`, the published ones in `scripts/_paper_tables.py`.\n")
    if cfg["quick"]:
        w("> **Quick mode (smoke test):** tiny budgets, the numbers below mean nothing.\n")
    w("Every number marked *ours* is computed by the script on our models (MODELS.md) "
      "with the project's tuners and metrics; beside it, in parentheses, its difference from "
      "the paper: relative where the paper's value is non-zero, absolute otherwise. "
      "The papers' numbers are transcribed, not fitted: no model was adjusted to match a "
      "table.\n")
    w("## Settings of this run\n")
    pub_lle = (cfg["lle_iterations"] == 400 and cfg["lle_population"] == 40
               and cfg.get("table5_iterations", 400) == 400)
    rows = [["RAX-1 PSO, ABC", f"{cfg['rax_population']} × {cfg['rax_iterations']}",
             "20 × 150 (Tables 3–4)"],
            ["LLE GA, PSO, ABBO (Table 5)",
             f"{cfg['lle_population']} × {cfg.get('table5_iterations', cfg['lle_iterations'])}"
             ", 1 run", "40 × 400 (Table 4)"],
            ["LLE BBO-C, BBO-C-α, ABBO (Table 7)",
             f"{cfg['lle_population']} × {cfg['lle_iterations']}, {cfg['runs']} runs",
             "40 × 400, 10 runs"],
            ["seeds", f"RAX-1 and Table 5: one run per cell, seed {cfg['seed']}; Table 7: run "
             f"r = 0…{cfg['runs'] - 1} of every algorithm uses seed {cfg['seed']} + r",
             "not given"]]
    w(table(["what", "this run", "paper"], rows) + "\n")
    src = data.get("source") or {}
    regen = ("nice -n 19 .venv/bin/python scripts/paper_comparison.py" if cfg["command"]
             == ".venv/bin/python scripts/paper_comparison.py" else "nice -n 19 " + cmd)
    w(f"**Regenerate** (from the repository root, about {data['wall_time'] / 60:.0f} min on "
      f"the 2-core machine this page was made on): `{regen}`. The defaults are the papers' "
      "published budgets; `--render-only` rebuilds the page and figures from the JSON. "
      "Seeds are fixed, so the same command on the same code gives the same numbers "
      "(up to floating-point differences across machines)."
      + (f" Code: commit `{src['commit'][:12]}`" if src.get("commit") else "")
      + ((", with uncommitted changes in " + ", ".join(f"`{d}`" for d in src["dirty"]))
         if src.get("dirty") else "") + ("." if src.get("commit") else "") + "\n")
    if not (pub_lle and cfg["runs"] == 10 and cfg["rax_iterations"] == 150
            and cfg["rax_population"] == 20):
        w("**Reduced budget.** The LLE budgets above are smaller than the paper's. "
          + cfg.get("reduction_reason", "") + " The script's defaults are the published "
          "settings (`--lle-iterations 400 --runs 10`); run them for the full study.\n")
    w("Objective evaluations: " + ", ".join(f"{k} {v}" for k, v in data["nfev"].items())
      + ". A 40 × 400 run of a BBO variant evaluates 40 + 32 × 400 = 12,840 candidates (the "
      "8 elites are not re-evaluated); GA, PSO and ABC count by their own rules "
      "(docs/tuning.md).\n")

    # ---------------------------------------------------------------- RAX-1
    rax = data.get("rax1")
    if rax:
        w("## RAX-1 (000_, Joyo et al. 2019)\n")
        w("Plant: eq. 9 linear model, decoupled joints, |u| ≤ 10, 2-DOF PID of eq. 11 with "
          "N = 100 (j1) and 200 (j2), bounds of Table 5, 1 rad step from rest, 1 kHz. "
          "Tuning window 2 s (the *cost* column: the objective over that window); the other "
          f"metrics over a {RAX1_EVAL_T:g} s window so that slow responses can settle. "
          "Disturbance overshoot: a step load of 10 % of the input limit at the plant input "
          "once the step has settled, peak deviation in % of the step. Ms on the loop "
          "linearised at the final position. Normalised average: eq. 23 (δ = 0.99) on the "
          "six columns, over the eight PSO/ABC controllers of the joint.\n")
        w("### Ziegler-Nichols\n")
        for j in ("j1", "j2"):
            z = rax[j]["zn"]
            ku, tu = P.RAX1_ZN_KU_TU[j]
            w(f"- **{j}**: `exo_tuner.zn.ziegler_nichols` "
              + (f"finds Ku = {fmt(z['ku'])}, Tu = {fmt(z['tu'])} s." if z["exists"] else
                 "finds **no Ku**: " + z["message"].rstrip(".") + ".") +
              f" The paper's ZN gains fit Ku = {ku}, Tu = {tu} s (MODELS.md §5).")
        w("")
        w("On eq. 9 both joints oscillate undamped under any P gain (31.66/s² and "
          "6.376/(s² + 25.86)), so there is no stability boundary to find and the rule has "
          "nothing to start from. The ZN rows below are therefore **the paper's ZN gains** "
          "(Tables 6–7) simulated on our model, not gains we derived.\n")
        for j in ("j1", "j2"):
            w(f"### Table 8, {j}: ours (tuned here) beside the paper\n")
            if j == "j1":
                w("(S.T –: not settled within the metrics window.)\n")
            head = ["controller", "cost", "O.S (%)", "R.T (s)", "S.T (s)",
                    "dist. O.S (%)", "Ms", "norm. avg"]
            rows = []
            for obj in OBJECTIVES:
                for algo in RAX1_ALGOS:
                    pv = P.RAX1_TABLE8[j][(algo, obj)]
                    o = rax[j]["ours"][f"{algo}/{obj}"]
                    m = o["metrics"]
                    ov = [m.get(c) for c in TABLE8_COLUMNS] + [o.get("normalised_average")]
                    rows.append([f"{LABELS[algo]}-PID / {obj.upper()} ours"]
                                + [cell(a, b) for a, b in zip(ov, pv, strict=True)])
                    rows.append([f"{LABELS[algo]}-PID / {obj.upper()} paper"]
                                + [fmt(b) for b in pv])
            pz = P.RAX1_TABLE8[j][("zn", "-")]
            mz = rax[j]["paper_gains_on_ours"]["zn/-"]["metrics"]
            rows.append(["ZN-PID, **paper's gains** on our model"] + ["–"]
                        + [cell(mz.get(c), b) for c, b in zip(TABLE8_COLUMNS[1:], pz[1:6],
                                                              strict=True)] + ["–"])
            rows.append(["ZN-PID paper"] + [fmt(b) for b in pz])
            w(table(head, rows) + "\n")
            w(f"Our gains (`[Kp, Ki, Kd, b, c]`, N = {RAX1_N[j]:g}) beside Table "
              f"{6 if j == 'j1' else 7}:\n")
            rows = []
            for obj in OBJECTIVES:
                for algo in RAX1_ALGOS:
                    x = rax[j]["ours"][f"{algo}/{obj}"]["x"]
                    g = P.RAX1_GAINS[j][(algo, obj)]
                    rows.append([f"{LABELS[algo]} / {obj.upper()}",
                                 ", ".join(fmt(v, 4) for v in x),
                                 ", ".join(f"{v:g}" for v in g)])
            w(table(["controller", "ours", "paper"], rows) + "\n")
            w(f"The paper's own gains (Tables 6–7) on our model, {j} (same metrics, "
              "normalised over these eight rows):\n")
            rows = []
            for (ctrl, obj), pv in P.RAX1_TABLE8[j].items():
                o = rax[j]["paper_gains_on_ours"][f"{ctrl}/{obj}"]
                m = o["metrics"]
                ov = [m.get(c) for c in TABLE8_COLUMNS] + [o.get("normalised_average")]
                name = ("ZN-PID (cost: IAE " + fmt(m.get("iae")) + ")" if ctrl == "zn"
                        else f"{LABELS[ctrl]}-PID / {obj.upper()}")
                rows.append([name] + [cell(a, b) for a, b in zip(ov, pv, strict=True)])
            w(table(head, rows) + "\n")
            un = rax[j].get("paper_gains_unsaturated")
            if un:
                w(f"The paper's gains on eq. 9 with our saturation |u| ≤ 10 and without it "
                  f"(|u| ≤ {fmt(rax[j].get('u_unsat'), 2)}), {j}: the paper gives no limits "
                  "(MODELS.md §2), so these two bracket the reading. In parentheses: the "
                  "difference from the paper.\n")
                rows = []
                for (ctrl, obj), pv in P.RAX1_TABLE8[j].items():
                    k = f"{ctrl}/{obj}"
                    ms = rax[j]["paper_gains_on_ours"][k]["metrics"]
                    mu = un[k]["metrics"]
                    name = ("ZN-PID" if ctrl == "zn" else f"{LABELS[ctrl]}-PID / {obj.upper()}")
                    row = [name]
                    for c, i in (("overshoot", 1), ("rise_time", 2), ("settling_time", 3)):
                        row += [cell(ms.get(c), pv[i]), cell(mu.get(c), pv[i]), fmt(pv[i])]
                    rows.append(row)
                w(table(["controller", "O.S (%) sat. 10", "no sat.", "paper",
                         "R.T (s) sat. 10", "no sat.", "paper",
                         "S.T (s) sat. 10", "no sat.", "paper"], rows) + "\n")
            nc = rax[j]["paper_norm_recomputed"]
            w(f"Check of our eq. 23 reading on the paper's own Table 8 numbers ({j}): "
              + ", ".join(f"{k.upper()} {fmt(v, 3)} (printed {fmt(P.RAX1_TABLE8[j][tuple(k.split('/'))][6], 3)})"  # noqa: E501
                          for k, v in nc.items()) + ".\n")
        if "pc_rax1_steps.png" in figures:
            w("![RAX-1 steps](figures/pc_rax1_steps.png)\n")
        w(_rax1_discussion(rax))

    # ---------------------------------------------------------------- LLE
    t5 = data.get("lle_table5")
    t7 = data.get("lle_table7")
    t8 = data.get("lle_table8")
    if t5 or t7 or t8:
        w("## LLE (001_, Amiri & Ramli 2022)\n")
        w("Plant: nonlinear leg of MODELS.md §1, L = 1.372 mH unless stated, filtered PID "
          "of eq. 12 read literally, |U| ≤ 12 V, 1 kHz; the leg's other joint held by its "
          "Table 8 gains; design vector [Kp, Ki, Kd, N], bounds of docs/tuning.md; "
          "objective RMSE (Table 4).\n")
    if t5:
        w("### Table 5: step responses (GA, PSO, ABBO)\n")
        w(f"{_steps_txt(data)[0].upper()}{_steps_txt(data)[1:]} from rest, 3 s, tuned once "
          "per algorithm "
          f"(seed {cfg['seed']}). PSO with Table 4's constant inertia 1.2, c1 = c2 = 2 "
          "(our velocity clamp 0.2 of the range). Settling: last exit from the 2 % band; "
          "AE: mean |e| over the 3 s.\n")
        head = ["joint", "method", "S.T (s) ours", "paper", "O.S (%) ours", "paper",
                "AE (rad) ours", "paper", "RMSE (cost)"]
        rows = []
        for joint in LLE_JOINTS:
            for algo, v in t5[joint].items():
                pv = P.LLE_TABLE5[joint].get("abbo" if algo.startswith("abbo") else algo)
                m = v["metrics"]
                rows.append([joint, LABELS[algo], cell(m.get("settling_time"), pv[0]),
                             fmt(pv[0]), cell(m.get("overshoot"), pv[1]), fmt(pv[1]),
                             cell(m.get("ae"), pv[2]), fmt(pv[2]), fmt(v["cost"])])
        w(table(head, rows) + "\n")
        if "pc_lle_table5_steps.png" in figures:
            w("![LLE steps](figures/pc_lle_table5_steps.png)\n")
    if t7:
        w("### Table 7: BBO-C, BBO-C-α and ABBO over repeated runs\n")
        w("**Our choice of objective and reference.** The paper tunes with RMSE (Table 4) "
          "and reports in Table 7 the \"average error of trajectory error\" of the ten "
          "gain sets. Its values (0.032–0.048 rad) are two to three times its step AE "
          "(Table 5, 0.012–0.015 rad) and of the order of its gait AE (Table 9, 0.020–0.024 "
          "rad), so we read Table 7 as the gait: each run tunes the left hip or knee on "
          f"RMSE over one {GAIT_T:g} s stride of eqs. 41–44 (f = π rad/s, the other joint "
          "following its own gait curve under its Table 8 gains), and the table reports the "
          "mean ± sd over the runs of the AE (mean |e|) of each run's best gains on that "
          "stride. The p-value is scipy's one-way ANOVA of those AE values over the three "
          "algorithms (the paper's \"t-test of ANOVA\").\n")
        head = ["joint", "algorithm", "AE ours mean ± sd (rad)", "paper AE",
                "RMSE (cost) mean ± sd", "80 % iteration mean (median)"]
        rows = []
        for joint in LLE_JOINTS:
            for algo, v in t7[joint]["algorithms"].items():
                pv = P.LLE_TABLE7[joint].get(algo.split("[")[0]) if algo != "bbo" else None
                ae = v["ae"] or {}
                rows.append([joint, LABELS[algo],
                             f"{fmt(ae.get('mean'))} ± {_sd(ae)}"
                             + (f" ({diff(ae.get('mean'), pv)})" if pv else ""),
                             fmt(pv), f"{fmt(v['cost'].get('mean'))} ± {_sd(v['cost'])}",
                             _conv_cell(_conv80(v["runs"]))])
        w(table(head, rows) + "\n")
        rows = []
        for joint in LLE_JOINTS:
            for k, p in t7[joint]["anova_p_ae"].items():
                rows.append([joint, k.replace("bbo_c_alpha", "BBO-C-α").replace(
                    "bbo_c", "BBO-C").replace("abbo[blend]", "ABBO[blend]").replace(
                    "abbo", "ABBO[printed]"), fmt(p, 3),
                    fmt(t7[joint]["anova_p_rmse"][k], 3), fmt(P.LLE_TABLE7[joint]["p"], 4)])
        w(table(["joint", "groups", "ANOVA p (AE) ours", "p (RMSE) ours", "p paper"], rows)
          + "\n")
        if "pc_lle_table7_ae.png" in figures:
            w("![Table 7 AE](figures/pc_lle_table7_ae.png)\n")
        w("### 80 % convergence iterations\n")
        w("Iteration at which the best-so-far RMSE has made 80 % of its final improvement, "
          "the improvement counted from the best cost after the first iteration "
          "(`exo_tuner.stats.convergence_iteration`), per run; a run whose best cost never "
          "fell after the first iteration has no 80 % point (–) and is left out of the mean "
          "and median. The paper gives one number per algorithm (its Fig. 13, one run).\n")
        rows = []
        for joint in LLE_JOINTS:
            for algo in t7[joint]["algorithms"]:
                c8 = _conv80(t7[joint]["algorithms"][algo]["runs"])
                pv = P.LLE_CONV80[joint].get(algo.split("[")[0]) if algo != "bbo_c_alpha" \
                    else None
                rows.append([joint, LABELS[algo], fmt(c8["mean"], 3), fmt(c8["median"], 3),
                             f"{c8['n']} of {c8['of']}",
                             ", ".join(fmt(v, 3) for v in c8["per"]),
                             cell(c8["mean"], pv, 3) if pv else "–", fmt(pv)])
        w(table(["joint", "algorithm", "ours mean", "median", "runs improved", "per run",
                 "mean vs paper", "paper"], rows) + "\n")
        w("The paper's third number is for \"BBO\"; we list it beside Simon's BBO (our "
          "`bbo`), and give BBO-C-α without a paper value."
          + (" The paper's 80 % figures come from a 400-iteration curve; with fewer "
             "iterations the same 80 % of the *final* improvement falls at an earlier "
             "iteration, so compare the order of the algorithms, not the counts."
             if cfg["lle_iterations"] != 400 else "") + "\n")
        for joint in LLE_JOINTS:
            name = f"pc_lle_convergence_{joint}.png"
            if name in figures:
                w(f"![convergence {joint}](figures/{name})\n")
    if t8:
        w("### Table 8: the published gains on our model, and ours\n")
        w("The Table 8 gains on both inductance readings (MODELS.md §1) and both readings of "
          "the printed Kd: *literal* (eq. 12, Kd the high-frequency derivative gain) and "
          "*matlab* (the printed Kd taken as MATLAB's Kd', i.e. eq. 12's Kd = Kd'·N). Step: "
          f"{_steps_txt(data)}, 3 s; gait: one stride; both joints of the leg carry the same "
          "reading. "
          "S.T –: not settled within the window.\n")
        head = ["L / reading", "joint", "step O.S (%)", "step S.T (s)", "step AE (rad)",
                "gait AE (rad)", "gait ME (rad)", "gait RMSE (rad)", "gait IAE"]
        rows = []
        for key, sides in t8["published"].items():
            for joint in LLE_JOINTS:
                e = sides["left"][joint]
                s, g = e["step"], e["gait"]
                rows.append([key, joint, cell(s.get("overshoot"), P.LLE_TABLE5[joint]["abbo"][1]),
                             cell(s.get("settling_time"), P.LLE_TABLE5[joint]["abbo"][0]),
                             cell(s.get("ae"), P.LLE_TABLE5[joint]["abbo"][2]),
                             fmt(g.get("ae")), fmt(g.get("me")), fmt(g.get("rmse")),
                             fmt(g.get("iae"))])
        w(table(head, rows) + "\n")
        w("(Step differences are against the paper's ABBO row of Table 5, which these gains "
          "are said to produce.)\n")
        w("Gait with the Table 8 gains (L = 1.372 mH, literal) beside the paper's experiment "
          "on the prototype (Table 9), both legs. Table 9 is measured on hardware over an "
          "unstated duration, and its 'RSME' column exceeds ME, which no RMS of the same "
          "error can, so it is garbled:\n")
        rows = []
        pub = t8["published"]["mH/literal"]
        for side in ("left", "right"):
            for joint in LLE_JOINTS:
                g = pub[side][joint]["gait"]
                pv = P.LLE_TABLE9[side][joint]
                rows.append([f"{side} {joint}", cell(g.get("me"), pv[0]), fmt(pv[0]),
                             cell(g.get("ae"), pv[1]), fmt(pv[1]), fmt(g.get("rmse")),
                             fmt(pv[2]), cell(g.get("iae"), pv[3]), fmt(pv[3])])
        w(table(["joint", "ME ours", "paper", "AE ours", "paper", "RMSE ours",
                 "'RSME' paper", "IAE ours", "paper"], rows) + "\n")
        w("Our ABBO gains beside Table 8 (eq. 12 form, L = 1.372 mH):\n")
        rows = []
        for joint in LLE_JOINTS:
            rows.append([joint, "Table 8 (paper)", ", ".join(f"{v:g}" for v in
                                                            P.LLE_TABLE8[joint]),
                         fmt(_g(pub, "left", joint, "step", "overshoot")),
                         fmt(_g(pub, "left", joint, "step", "settling_time")),
                         fmt(_g(pub, "left", joint, "step", "ae")),
                         fmt(_g(pub, "left", joint, "gait", "ae")),
                         fmt(_g(pub, "left", joint, "gait", "rmse"))])
            for lab, v in t8["ours"][joint].items():
                e = v["eval"]
                rows.append([joint, "ours " + lab.replace("abbo[blend]", "ABBO[blend]")
                             .replace("abbo", "ABBO[printed]"),
                             ", ".join(fmt(c, 4) for c in v["x"]),
                             fmt(e["step"].get("overshoot")),
                             fmt(e["step"].get("settling_time")), fmt(e["step"].get("ae")),
                             fmt(e["gait"].get("ae")), fmt(e["gait"].get("rmse"))])
        w(table(["joint", "gains", "Kp, Ki, Kd, N", "step O.S (%)", "step S.T (s)",
                 "step AE", "gait AE", "gait RMSE"], rows) + "\n")
        if "pc_lle_gait.png" in figures:
            w("![LLE gait](figures/pc_lle_gait.png)\n")
    if t5 or t7 or t8:
        w(_lle_discussion(data))
    w("## Garbled, missing or ambiguous cells in the papers\n")
    for n in P.NOTES:
        w(f"- {n}")
    w("")
    return "\n".join(L)


def _ratio_range(num: str, den: str) -> str:
    """Range over the PSO/ABC rows of both joints of the paper's Table 8 ratio of two costs
    (e.g. ITAE/IAE), from the published numbers."""
    r = [P.RAX1_TABLE8[j][(a, num)][0] / P.RAX1_TABLE8[j][(a, den)][0]
         for j in ("j1", "j2") for a in RAX1_ALGOS]
    return f"{min(r):.3g}–{max(r):.3g}"


def _ratio_span() -> str:
    """Overall span of the paper's ITAE/IAE and ITSE/ISE ratios (s), rounded outwards."""
    r = [P.RAX1_TABLE8[j][(a, n)][0] / P.RAX1_TABLE8[j][(a, d)][0]
         for j in ("j1", "j2") for a in RAX1_ALGOS for n, d in (("itae", "iae"),
                                                                 ("itse", "ise"))]
    return f"{math.floor(min(r)):.0f}–{math.ceil(max(r)):.0f}"


def _rax1_discussion(rax: dict) -> str:
    """Why the RAX-1 numbers differ (text with the run's numbers)."""
    import re

    def om(j, key, m):
        return _g(rax, j, "ours", key, "metrics", m)

    def pm(j, key, m):
        return _g(rax, j, "paper_gains_on_ours", key, "metrics", m)

    c1 = om("j1", "abc/iae", "cost")
    p1 = P.RAX1_TABLE8["j1"][("abc", "iae")][0]
    ours_r = [om(j, f"{a}/itae", "cost") / om(j, f"{a}/iae", "cost")
              for j in ("j1", "j2") for a in RAX1_ALGOS
              if om(j, f"{a}/itae", "cost") and om(j, f"{a}/iae", "cost")]
    x1 = [_g(rax, "j1", "ours", f"{a}/{o}", "x") for a in RAX1_ALGOS for o in OBJECTIVES]
    ki_low = sum(1 for x in x1 if x and x[1] <= 0.011)
    kd1 = [x[2] for x in x1 if x]
    z1 = _g(rax, "j1", "zn", "message") or ""
    mk = re.search(r"near K = ([0-9.eE+-]+)", z1)
    zn_note = ""
    if mk:
        k = float(mk.group(1))
        zn_note = (f" The j1 'boundary near K = {k:.3g}' is an artefact of the record length: "
                   "the undamped P loop 31.66 K/(s² + 31.66 K) oscillates with period "
                   f"2π/√(31.66 K) = {2 * math.pi / math.sqrt(31.66 * k):.0f} s there, too few "
                   f"periods in the {_g(rax, 'j1', 'zn', 't_final') or 60:g} s record to tell "
                   "growth from decay; no gain makes the loop decay, so no Ku exists.")
    ms_all = [om(j, k, "ms") for j in ("j1", "j2") for k in _g(rax, j, "ours") or {}]
    ms_all = [m for m in ms_all if m is not None]
    ms_rng = f"{min(ms_all):.3g}–{max(ms_all):.3g}" if ms_all else "–"
    def um(j, key, m):
        return _g(rax, j, "paper_gains_unsaturated", key, "metrics", m)

    kp_hi = sum(1 for x in x1 if x and x[0] >= 9.99)
    n_agree = 0
    for j in ("j1", "j2"):
        for o in OBJECTIVES:
            a, b = om(j, f"pso/{o}", "cost"), om(j, f"abc/{o}", "cost")
            if a and b and abs(a - b) / min(a, b) < 0.005:
                n_agree += 1
    ms_ratio = {}
    for j in ("j1", "j2"):
        r = [pm(j, "/".join(k), "ms") / v[5] for k, v in P.RAX1_TABLE8[j].items()
             if pm(j, "/".join(k), "ms")]
        ms_ratio[j] = f"{min(r):.2f}–{max(r):.2f}" if r else "–"
    pub_d = [100 * abs(P.RAX1_TABLE8[j][("pso", o)][0] - P.RAX1_TABLE8[j][("abc", o)][0])
             / min(P.RAX1_TABLE8[j][("pso", o)][0], P.RAX1_TABLE8[j][("abc", o)][0])
             for j in ("j1", "j2") for o in OBJECTIVES]
    n_norm = {j: sum(1 for k, v in (_g(rax, j, "paper_norm_recomputed") or {}).items()
                     if abs(v - P.RAX1_TABLE8[j][tuple(k.split("/"))][6]) < 0.01)
              for j in ("j1", "j2")}
    # bang-bang lower bound on the 10-90 % rise of a 1 rad step on b/s² from rest
    rt_min = {j: (math.sqrt(1.8) - math.sqrt(0.2)) / math.sqrt(b * RAX1_U_MAX_LINEAR)
              for j, b in (("j1", 31.66), ("j2", 6.376))}
    n_below = {j: sum(1 for v in P.RAX1_TABLE8[j].values() if v[2] < rt_min[j])
               for j in rt_min}
    n_between = 0
    for k, v in P.RAX1_TABLE8["j1"].items():
        a, b = pm("j1", "/".join(k), "rise_time"), um("j1", "/".join(k), "rise_time")
        if a is not None and b is not None and min(a, b) <= v[2] <= max(a, b):
            n_between += 1
    rt_u = um("j1", "abc/iae", "rise_time")
    r2 = [um("j2", "/".join(k), "rise_time") for k in P.RAX1_TABLE8["j2"] if k[0] != "zn"]
    r2 = [r for r in r2 if r is not None]
    n_slow2 = 0
    for k, v in P.RAX1_TABLE8["j2"].items():
        a, b = pm("j2", "/".join(k), "rise_time"), um("j2", "/".join(k), "rise_time")
        if a is not None and b is not None and min(a, b) > v[2]:
            n_slow2 += 1
    rt_u2 = f"{min(r2):.2g}–{max(r2):.2g}" if r2 else "–"
    rt_p = pm("j1", "abc/iae", "rise_time")
    rt_pub = P.RAX1_TABLE8["j1"][("abc", "iae")][2]
    return "\n".join([
        "### Why the RAX-1 numbers differ\n",
        "- **Cost scale.** Our ABC/IAE cost on j1 is " + fmt(c1) + f" against the paper's "
        f"{p1} ({diff(c1, p1)}). The paper gives neither the step size, nor the window, nor "
        "the saturation limits behind its costs (ours: 1 rad, 2 s, |u| ≤ 10, MODELS.md §2), "
        "and every integral of the error scales with them. Its time-weighted costs are "
        f"much larger than the unweighted ones (ITAE/IAE = {_ratio_range('itae', 'iae')} s, "
        f"ITSE/ISE = {_ratio_range('itse', 'ise')} s in Table 8; ours "
        + (f"{min(ours_r):.2g}–{max(ours_r):.2g} s" if ours_r else "–") + "). Such a ratio "
        "is the error-weighted mean time, so the bulk of the paper's error came some "
        f"{_ratio_span()} s after t = 0 (a delayed step, or a longer record); this is our "
        "reading, the paper does not say. Only rankings within a column are comparable.",
        f"- **Different optima.** On j1 our tuners put Kp on its upper bound (10) in {kp_hi} "
        f"of 8 rows and keep Kd small (Kd = {min(kd1):.2g}–{max(kd1):.2g}), with Ki at its "
        f"lower bound 0.01 in {ki_low} of 8 rows: on the double integrator 31.66/s² no "
        "integral action is needed for a step. The paper's gains have Ki ≈ 10 and "
        "Kd = 2.3–10.",
        "- **Saturation, which the paper does not give, decides how its gains behave on our "
        f"model.** With a 1 rad step and |u| ≤ {RAX1_U_MAX_LINEAR:g}, eq. 9 cannot rise "
        "(10 → 90 %) faster than 0.894/√(b·u_max) s even at full input throughout (b = 31.66 "
        f"on j1, 6.376 on j2): {rt_min['j1']:.3f} s on j1, {rt_min['j2']:.3f} s on j2 "
        "(slower still with j2's spring term). The paper's rise times are below that bound "
        f"in {n_below['j1']} of 9 j1 rows and {n_below['j2']} of 9 j2 rows, so its "
        "simulation cannot have used our limit with our step size. With our limit the "
        "paper's large Kd is clipped and the slow closed-loop pole near Kp/Kd (1.7 rad/s "
        "for ABC/IAE: 31.66 (Kd s + Kp) + s² = 0) shows: its j1 ABC/IAE gains rise in "
        f"{fmt(rt_p, 3)} s on our model against the paper's {rt_pub} s."
        + ((" Without saturation the setpoint-weighted derivative (c ≈ 1) mostly cancels "
            f"that pole and the same gains rise in {fmt(rt_u, 3)} s. The paper's j1 rise "
            f"time lies between the two readings in {n_between} of 9 rows: a limit "
            "somewhere between ours and none would be consistent with it; we do not fit "
            f"one. On j2 saturation changes little (rise {rt_u2} s without it for the "
            "PSO/ABC rows): eq. 9's G2 with the printed j2 gains rises more slowly than "
            f"Table 8 under both readings in {n_slow2} of 9 rows, and no reading of eq. 9 "
            "and eq. 11 that we know reproduces the paper's j2 rise times with its own "
            "gains.") if rt_u is not None else ""),
        f"- **PSO and ABC end close together** on our model: same cost within 0.5 % in "
        f"{n_agree} of 8 (objective, joint) cells, because the optimum lies on the bounds of "
        "Table 5 (Kp = 10 on j1, Ki ≈ 20 on j2) and both reach it; in the paper they differ "
        f"by {min(pub_d):.0f}–{max(pub_d):.0f} % in cost.",
        "- **ZN.** We find no Ku (above), so the ZN rows are the paper's gains on our "
        f"model: overshoot {fmt(pm('j1', 'zn/-', 'overshoot'), 3)} % (j1) and "
        f"{fmt(pm('j2', 'zn/-', 'overshoot'), 3)} % (j2) against the paper's "
        f"{P.RAX1_TABLE8['j1'][('zn', '-')][1]} % and {P.RAX1_TABLE8['j2'][('zn', '-')][1]} %; "
        f"on j2 they rise in {fmt(pm('j2', 'zn/-', 'rise_time'), 3)} s and do not settle "
        f"within {RAX1_EVAL_T:g} s. The paper's Ku, Tu cannot come from eq. 9; it does not "
        "say where they come from (hardware or the nonlinear model)." + zn_note,
        "- **Disturbance overshoot** depends on a load the paper does not give (ours: 10 % "
        "of the input limit), so only its ranking is comparable.",
        "- **Ms** (eq. 22 on the linear loop) is the most comparable column; our tuned "
        f"loops have Ms = {ms_rng}, inside the 1.2–2.0 'robust' range or below it. Some of "
        "the paper's j2 gains (PSO ITSE, ITAE) are close to instability on our model "
        f"(Ms = {fmt(pm('j2', 'pso/itse', 'ms'), 3)} and {fmt(pm('j2', 'pso/itae', 'ms'), 3)}). "
        "Ms depends on C(s) and P(s) only, not on the step, the window or the saturation, so "
        "the paper's own gains on eq. 9 with eq. 11 should give its Ms if that is the loop it "
        f"analysed. They do not: ours/paper = {ms_ratio['j1']} on j1 and {ms_ratio['j2']} on "
        "j2 over the nine rows. This is the cleanest sign that the paper's loop differs from "
        "the printed eq. 9 and eq. 11 (eq. 22 prints 1/|1 − C·P|, the sign convention of a "
        "controller that feeds back −y; we read it as the usual 1/|1 + C·P|).",
        "- **Normalised average.** Applied to the paper's own Table 8 numbers, our eq. 23 "
        f"reading (each column over the eight PSO/ABC rows of a joint) gives the printed value "
        f"within 0.01 in {n_norm['j1']} of 8 j1 rows and {n_norm['j2']} of 8 j2 rows (see "
        "the check lines above): the paper's normalisation set is not stated, and ours is "
        "one reading of it. Our own normalised averages are over our eight rows, so they "
        "rank our controllers; they are not on the paper's scale.",
        "- **Randomness.** One seed per (algorithm, objective), as the paper shows one "
        "result per cell.\n",
    ])

PAPER3 = ("bbo_c", "bbo_c_alpha", "abbo")


def _sd(summary: Mapping) -> str:
    """A standard deviation with 2 digits; 0 where it is rounding noise (< 1e-9 of the mean)."""
    sd, mean = summary.get("sd"), summary.get("mean")
    if sd is not None and mean and abs(sd) < 1e-9 * abs(mean):
        return "0"
    return fmt(sd, 2)


def _pct(v: float, sign: bool = True) -> str:
    """A fraction as a percentage with two significant digits (``0 %`` when exactly 0)."""
    if v == 0:
        return "0 %"
    return f"{100 * v:+.2g} %" if sign else f"{100 * v:.2g} %"


def _rel_spread(vals: Sequence[float]) -> float:
    """(max − min)/min of positive values."""
    return (max(vals) - min(vals)) / min(vals)


def _table5_bullet(t5: Mapping) -> str:
    """Table 5 (one run per algorithm): how far apart the algorithms end."""
    if not t5:
        return ""
    parts, close = [], True
    for j, d in t5.items():
        costs = [v["cost"] for v in d.values()]
        os_ = [_g(v, "metrics", "overshoot") for v in d.values()]
        os_ = [o for o in os_ if o is not None]
        sp = _rel_spread(costs)
        close &= sp < 0.01
        parts.append(f"{j}: RMSE {fmt(min(costs), 4)}–{fmt(max(costs), 4)} "
                     f"({100 * sp:.2g} % apart), overshoot {fmt(min(os_), 3)}–"
                     f"{fmt(max(os_), 3)} %")
    pub = {j: [P.LLE_TABLE5[j][a][1] for a in ("ga", "pso", "abbo")] for j in LLE_JOINTS}
    pub_txt = "; ".join(f"{j} {fmt(min(v), 3)}–{fmt(max(v), 3)} %" for j, v in pub.items())
    head = ("- **Table 5: the algorithms end within 1 % of each other.** " if close else
            "- **Table 5: one run per algorithm.** ")
    return (head + "; ".join(parts) + ". The rise is limited by the 12 V supply and the "
            "optimum is flat, so the differences in overshoot and settling between our rows "
            "come from where on that flat optimum each single run stopped (one seed, as the "
            "paper's one row per algorithm), not from the quality of the algorithm. The "
            f"paper's spread of overshoot ({pub_txt}) is not reproduced.")


def _table7_bullet(t7: Mapping) -> str:
    """Table 7: order of the three algorithms, spread, p-values, against the paper."""
    if not t7:
        return ""
    out = []
    for j, v in t7.items():
        al = v["algorithms"]
        if not all(a in al for a in PAPER3):
            continue
        ae = {a: [r["ae"] for r in al[a]["runs"] if r["ae"] is not None] for a in PAPER3}
        mean = {a: float(np.mean(x)) for a, x in ae.items()}
        order = sorted(PAPER3, key=lambda a: mean[a])
        pub_order = sorted(PAPER3, key=lambda a: P.LLE_TABLE7[j][a])

        def tie(a: str, b: str, ae=ae) -> bool:
            p = anova_p([ae[a], ae[b]])
            return math.isnan(p) or p > 0.05

        ours_txt = LABELS[order[0]] + "".join(
            (" ≈ " if tie(a, b) else " < ") + LABELS[b] for a, b in zip(order[:-1], order[1:],
                                                                       strict=True))
        same = all(pub_order.index(a) <= pub_order.index(b) or tie(a, b)
                   for a, b in zip(order[:-1], order[1:], strict=True))
        p_pair = anova_p([ae["abbo"], ae["bbo_c_alpha"]])
        p3 = v["anova_p_ae"].get("bbo_c,bbo_c_alpha,abbo")
        cv = max(float(np.std(x, ddof=1)) / mean[a] if len(x) > 1 else 0.0
                 for a, x in ae.items())
        d_ab = (mean["abbo"] - mean["bbo_c_alpha"]) / mean["bbo_c_alpha"]
        txt = (f"{j}: ours {ours_txt}"
               + " (paper: " + " < ".join(LABELS[a] for a in pub_order)
               + ("" if same else "; not the paper's order") + ")"
               + f"; ABBO[printed] vs BBO-C-α {_pct(d_ab)} "
               + ("(the same AE in every run of both: a tie)" if math.isnan(p_pair)
                  else f"(two-group p = {fmt(p_pair, 2)}"
                  + (": a tie within the run-to-run spread)" if p_pair > 0.05 else ")"))
               + "; the largest run-to-run sd is "
               f"{_pct(cv, sign=False)} of its mean; three-group p = {fmt(p3, 3)} "
               f"(paper {P.LLE_TABLE7[j]['p']})")
        out.append(txt)
    if not out:
        return ""
    ratio = [P.LLE_TABLE7[j][a] / float(np.mean([r["ae"] for r in v["algorithms"][a]["runs"]
                                                 if r["ae"] is not None]))
             for j, v in t7.items() for a in PAPER3 if a in v["algorithms"]]
    return ("- **Table 7: order, spread and p-values.** " + "; ".join(out) + ". Our mean AE "
            f"is {min(ratio):.2g}–{max(ratio):.2g} times below the paper's (see the model "
            "bullets above), "
            "and the runs of one algorithm end close together, so a p-value far below the "
            "paper's says that the algorithms end at different costs, not that one is much "
            "better: compare the relative differences.")


def _conv80_bullet(t7: Mapping) -> str:
    """80 % iterations: stalled runs, the order of the means against the paper's."""
    if not t7:
        return ""
    out = []
    for j, v in t7.items():
        c = {a: _conv80(s["runs"]) for a, s in v["algorithms"].items()}
        stalled = [f"{LABELS[a]} {x['of'] - x['n']} of {x['of']}" for a, x in c.items()
                   if x["n"] < x["of"]]
        with_mean = {a: x["mean"] for a, x in c.items()
                     if x["mean"] is not None and a in P.LLE_CONV80[j]}
        order = sorted(with_mean, key=lambda a: with_mean[a])
        pub = sorted((a for a in P.LLE_CONV80[j] if a in c),
                     key=lambda a: P.LLE_CONV80[j][a])
        t = f"{j}: " + (", ".join(stalled) + " runs never improved after the first iteration"
                        if stalled else "every run improved after the first iteration")
        if order:
            t += ("; by mean 80 % iteration " + " < ".join(
                f"{LABELS[a]} {fmt(with_mean[a], 3)}" for a in order)
                + (" (the paper's order; paper: " if order == [a for a in pub
                                                            if a in with_mean]
                   else " (not the paper's order; paper: ")
                + " < ".join(f"{LABELS[a]} {P.LLE_CONV80[j][a]}" for a in pub) + ")")
        out.append(t)
    return ("- **80 % iterations measure the shape of a curve, not speed.** " + "; ".join(out)
            + ". A run that stalls from the start (BBO-C's moves are 0.1 of the distance to "
            "the emigrant, and the printed mutation x + σ, σ ≤ 1, only adds on a 0–100 box) "
            "has no 80 % point, and one that does improve creeps by those small steps, so its "
            "80 % point comes late; a run that finds the corner of the box in its first few "
            "iterations has an early one. The paper's counts come from one run each on its "
            "own model.")


def _blend_txt(t5: Mapping, t7: Mapping) -> str:
    """How far ABBO[printed] and ABBO[blend] end apart."""
    parts = []
    for j in LLE_JOINTS:
        a, b = _g(t5, j, "abbo", "cost"), _g(t5, j, "abbo[blend]", "cost")
        if a and b:
            parts.append(f"Table 5 {j} {_pct((b - a) / a)}")
        a = _g(t7, j, "algorithms", "abbo", "cost", "mean")
        b = _g(t7, j, "algorithms", "abbo[blend]", "cost", "mean")
        if a and b:
            parts.append(f"Table 7 {j} {_pct((b - a) / a)} (mean)")
    return ("Final RMSE of ABBO[blend] relative to ABBO[printed]: " + ", ".join(parts) + "."
            if parts else "")


def _randomness_bullet(data: Mapping) -> str:
    cfg = data["settings"]
    full = (cfg["runs"] == 10 and cfg["lle_iterations"] == 400
            and cfg.get("table5_iterations", 400) == 400 and cfg["lle_population"] == 40)
    if full:
        return ("- **Randomness.** Table 7 and the 80 % iterations are over "
                f"{cfg['runs']} runs per algorithm (seeds {cfg['seed']}…"
                f"{cfg['seed'] + cfg['runs'] - 1}), at the paper's 40 × 400; the ± columns, "
                "the per-run lists and the thin curves show the spread. Table 5 is one run per "
                "algorithm, as in the paper, so its rows carry the randomness of one seed.\n")
    return ("- **Randomness and budget.** Fewer runs or iterations than the paper (see "
            "Settings); the spreads and p-values above are over those runs only. The "
            "published budget is the script's default.\n")


def _lle_discussion(data: dict) -> str:
    """Why the LLE numbers differ."""
    t8 = data.get("lle_table8", {})
    t5 = data.get("lle_table5", {})
    os_mh = _g(t8, "published", "mH/literal", "left", "hip", "step", "overshoot")
    os_h = _g(t8, "published", "H/literal", "left", "hip", "step", "overshoot")
    os_hm = _g(t8, "published", "H/matlab", "left", "hip", "step", "overshoot")
    ae_mm = _g(t8, "published", "mH/matlab", "left", "hip", "gait", "ae")
    t7 = data.get("lle_table7", {})
    ae_abbo = _g(t7, "hip", "algorithms", "abbo", "ae", "mean")
    iae_ae = [P.LLE_TABLE9[s][j][3] / P.LLE_TABLE9[s][j][1]
              for s in P.LLE_TABLE9 for j in LLE_JOINTS]
    kos = _g(t8, "published", "mH/literal", "left", "knee", "step", "overshoot")
    k_ratio = f"{kos / P.LLE_TABLE5['knee']['abbo'][1]:.1f} times" if kos else "more"
    ts5 = [_g(v, "metrics", "settling_time") for j in t5.values() for v in j.values()]
    ts5 = [t for t in ts5 if t is not None]
    ts_rng = f"{min(ts5):.2g}–{max(ts5):.2g} s" if ts5 else "–"
    ae_ratio = (f"about {P.LLE_TABLE7['hip']['abbo'] / ae_abbo:.0f} times below"
                if ae_abbo else "below")
    best_hip = _g(t8, "ours", "hip")
    gait_os = next((v["eval"]["step"].get("overshoot") for k, v in (best_hip or {}).items()
                    if k.startswith("abbo (gait")), None)
    corner = ""
    if best_hip:
        xs = [v["x"] for k, v in best_hip.items() if "gait" in k]
        if xs:
            corner = ", ".join(fmt(c, 3) for c in xs[0])
    lines = [
        "### Why the LLE numbers differ\n",
        "- **Model reading (MODELS.md §1).** The Table 8 gains give "
        f"{fmt(os_mh, 3)} % hip step overshoot on L = 1.372 mH (paper: 4.3 %), "
        f"{fmt(os_h, 3)} % on the printed 1.372 H, and {fmt(os_hm, 3)} % with the MATLAB "
        "reading of Kd on 1.372 H (a large oscillation bounded only by the 12 V supply). "
        "The mH/literal reading matches the paper's hip overshoot but settles later and "
        f"overshoots the knee {k_ratio} as much; no reading reproduces all of Table 5 with "
        "Table 8's gains, so the paper's simulation must differ from what it prints (a "
        "missing value, a unit or the motor model). With the MATLAB reading on mH the same "
        f"gains track the gait much better (hip AE {fmt(ae_mm, 3)} rad), another hint that "
        "the printed form is ambiguous.",
        "- **Our tuned gains are much better than the paper's on our model.** With a fast "
        "armature (mH) and the wide bounds of docs/tuning.md (the paper gives none beyond "
        "gains ≥ 0) the tuners push the gains towards the box (hip gait optimum "
        f"[{corner}]). Our tuned steps settle in {ts_rng} instead of the paper's 0.2–1.6 s, "
        f"and our gait AE (ABBO hip mean {fmt(ae_abbo, 3)} rad) is {ae_ratio} Table 7's "
        "0.0355 rad. Where the optimum lies on the bounds, our optimum and our AE are set by "
        "the bounds we chose, not by the algorithms; and a gait-tuned controller is not a "
        "step-tuned one: the best gait gains overshoot the step by "
        f"{fmt(gait_os, 3)} % (hip, table above).",
        _table5_bullet(t5),
        _table7_bullet(t7),
        _conv80_bullet(t7),
        "- **Table 9 (hardware) is not a simulation.** Its IAE/AE ratio is "
        f"{min(iae_ae):.0f}–{max(iae_ae):.0f} s, i.e. a record of about that length (some six "
        "strides); ours is one 2 s stride, so our IAE is not comparable, and the prototype's "
        "friction, backlash and sensor noise are not in the model.",
        "- **Step size, window, reference period** (Table 5, Table 7, eqs. 41–44) are not "
        f"given; ours are {_steps_txt(data)} over 3 s and one 2 s stride. AE and RMSE scale "
        "with them.",
        "- **Printed operators.** ABBO[printed] implements eq. 16 literally, "
        "ω(x_k − x_i + 5): a constant offset, not a blend (a random push that fades as "
        "ω → 0); ABBO[blend] is the BLX-α the text describes. " + _blend_txt(t5, t7),
        _randomness_bullet(data),
    ]
    return "\n".join(x for x in lines if x)


# --------------------------------------------------------------------------- main


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options (defaults: the papers' published settings)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="tiny budgets (smoke test); writes to build/paper-comparison-quick "
                         "unless --out-dir is given")
    ap.add_argument("--render-only", action="store_true",
                    help="re-render the page and figures from the JSON of a previous run")
    ap.add_argument("--out-dir", type=Path, default=None, help="default: docs/")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--runs", type=int, default=10, help="Table 7 runs per algorithm")
    ap.add_argument("--lle-iterations", type=int, default=400)
    ap.add_argument("--lle-population", type=int, default=40)
    ap.add_argument("--table5-iterations", type=int, default=None,
                    help="LLE Table 5 iterations (default: --lle-iterations)")
    ap.add_argument("--rax-iterations", type=int, default=150)
    ap.add_argument("--rax-population", type=int, default=20)
    ap.add_argument("--zn-t-final", type=float, default=60.0)
    ap.add_argument("--table7-algorithms", default=",".join(TABLE7_ALGOS))
    ap.add_argument("--skip", default="", help="comma list of sections to skip: "
                    "rax1,table5,table7,table8")
    ap.add_argument("--reduction-reason", default="",
                    help="sentence for the page explaining a reduced budget")
    ap.add_argument("--executor", default="serial", choices=("serial", "dask"),
                    help="where the tuning runs execute: serial (this process, default) or "
                    "dask (a LocalCluster, one worker per core, or --scheduler); the numbers "
                    "are the same")
    ap.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="Dask scheduler of a running cluster, tcp://host:port (implies "
                    "--executor dask)")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="LocalCluster worker processes (default: one per core)")
    a = ap.parse_args(argv)
    if a.scheduler:
        a.executor = "dask"
    if a.quick:
        a.runs, a.lle_iterations, a.lle_population = 2, 2, 6
        a.rax_iterations, a.rax_population, a.zn_t_final = 2, 4, 2.0
        a.table5_iterations = 2
    if a.table5_iterations is None:
        a.table5_iterations = a.lle_iterations
    if a.out_dir is None:
        a.out_dir = ROOT / ("build/paper-comparison-quick" if a.quick else "docs")
    a.table7_algorithms = tuple(s for s in a.table7_algorithms.split(",") if s)
    a.skip = {s for s in a.skip.split(",") if s}
    return a


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison (or re-render it) and write the page, JSON and figures."""
    cfg = parse_args(argv)
    out: Path = cfg.out_dir
    out.mkdir(parents=True, exist_ok=True)
    jpath, mpath = out / "paper-comparison.json", out / "paper-comparison.md"
    if cfg.render_only:
        data = json.loads(jpath.read_text())
    else:
        args = list(sys.argv[1:] if argv is None else argv)
        cmd = shlex.join([".venv/bin/python", "scripts/paper_comparison.py", *args])
        data: dict = dict(
            generated=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            settings=dict(command=cmd, quick=cfg.quick, seed=cfg.seed, runs=cfg.runs,
                          lle_iterations=cfg.lle_iterations,
                          lle_population=cfg.lle_population,
                          table5_iterations=cfg.table5_iterations,
                          rax_iterations=cfg.rax_iterations,
                          rax_population=cfg.rax_population, zn_t_final=cfg.zn_t_final,
                          table7_algorithms=list(cfg.table7_algorithms),
                          reduction_reason=cfg.reduction_reason),
            paper=dict(rax1_table8={j: {f"{c}/{o}": v for (c, o), v in d.items()}
                                    for j, d in P.RAX1_TABLE8.items()},
                       lle_table5=P.LLE_TABLE5, lle_table7=P.LLE_TABLE7,
                       lle_conv80=P.LLE_CONV80, lle_table8=P.LLE_TABLE8,
                       lle_table9=P.LLE_TABLE9, notes=list(P.NOTES)))
        data["source"] = _source_state()
        data["lle_step"] = {j: make_problem("lle", f"left_{j}", "rmse").settings.get("step")
                            for j in LLE_JOINTS}
        if data["source"].get("dirty"):
            log("note: uncommitted changes in " + ", ".join(data["source"]["dirty"])
                + " (recorded in the JSON)")
        log("warming up the kernels (numba compile or cache load)")
        make_problem("lle", "left_hip", "rmse").objective(np.array([P.LLE_TABLE8["hip"]]))
        steps: list[tuple[str, Callable[[], dict]]] = [
            ("rax1", lambda: run_rax1(cfg)),
            ("lle_table5", lambda: run_table5(cfg)),
            ("lle_table7", lambda: run_table7(cfg)),
            ("lle_table8", lambda: run_table8(data.get("lle_table5", {}),
                                              data.get("lle_table7", {}))),
        ]
        skip_map = {"rax1": "rax1", "lle_table5": "table5", "lle_table7": "table7",
                    "lle_table8": "table8"}
        with make_executor(cfg.executor, workers=cfg.workers,
                           scheduler=cfg.scheduler) as cfg.executor_obj:
            for key, fn in steps:
                if skip_map[key] in cfg.skip:
                    continue
                log(f"--- {key}")
                data[key] = jsonable(fn())
        data["nfev"] = _count_nfev(data)
        data["wall_time"] = time.perf_counter() - _T0
        text = json.dumps(jsonable(data), indent=1, allow_nan=False)
        jpath.write_text(text + "\n")
        data = json.loads(text)        # the page is rendered from exactly what the JSON holds
        log(f"wrote {jpath}")
    log("figures")
    figs = make_figures(data, out / "figures")
    mpath.write_text(render(data, figs))
    log(f"wrote {mpath} and {len(figs)} figures in {out / 'figures'}")
    return 0


def _source_state() -> dict:
    """Commit of the code that produced the numbers, and the uncommitted files under the
    packages and scripts the numbers depend on (empty when the tree is clean)."""
    import subprocess

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    status = git("status", "--porcelain", "--", "exo_sim", "exo_tuner", "scripts")
    return dict(commit=git("rev-parse", "HEAD").strip() or None,
                dirty=sorted({ln[3:] for ln in status.splitlines() if ln[3:]}))


def _count_nfev(data: dict) -> dict[str, int]:
    """Objective evaluations spent per section."""
    n: dict[str, int] = {}
    if "rax1" in data:
        n["RAX-1"] = sum(v["nfev"] for j in data["rax1"].values() for v in j["ours"].values())
    if "lle_table5" in data:
        n["LLE Table 5"] = sum(v["nfev"] for j in data["lle_table5"].values()
                               for v in j.values())
    if "lle_table7" in data:
        n["LLE Table 7"] = sum(r["nfev"] for j in data["lle_table7"].values()
                               for a in j["algorithms"].values() for r in a["runs"])
    return n


if __name__ == "__main__":
    raise SystemExit(main())
