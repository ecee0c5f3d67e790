"""The experiments of the paper comparison: RAX-1 Tables 6-8 and ZN, LLE Tables 5, 7 and 8.

Every tuning run is an independent :class:`exo_tuner.sweep.Task` with its own seed, run on the
chosen executor; the evaluations of the tuned gains run in this process. Each ``run_*``
returns the JSON-ready section of ``paper-comparison.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Sequence

import numpy as np

from comparison.common import (
    GAIT_T,
    LABELS,
    LLE_JOINTS,
    OBJECTIVES,
    RAX1_ALGOS,
    RAX1_EVAL_T,
    RAX1_JOINTS,
    RAX1_U_UNSAT,
    TABLE5_ALGOS,
    P,
    _metrics,
    log,
)
from exo_sim.plants.rax1 import RAX1Linear
from exo_tuner.compare import TABLE8_COLUMNS, compare, normalised_averages
from exo_tuner.problems import RAX1_N, lle_gains, make_problem
from exo_tuner.stats import anova_p
from exo_tuner.sweep import Task, run_tasks
from exo_tuner.zn import ziegler_nichols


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
    for j in RAX1_JOINTS:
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
        # the paper gives no saturation limits (docs/models.md#rax1-linear: |u| <= 10): its gains on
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
