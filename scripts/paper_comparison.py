"""Generate ``docs/paper-comparison.md``: the papers' tables beside ours, on our models.

One command regenerates the page, its raw numbers (``docs/paper-comparison.json``) and its
figures (``docs/figures/pc_*.png``)::

    .venv/bin/python scripts/paper_comparison.py            # published settings
    .venv/bin/python scripts/paper_comparison.py --quick    # tiny budgets, smoke test
    .venv/bin/python scripts/paper_comparison.py --render-only   # page + figures from the JSON

Everything is computed with the project's APIs (``exo_tuner.tune``, ``make_problem``,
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

import exo_tuner  # noqa: E402
from exo_sim.plants.rax1 import RAX1Linear  # noqa: E402
from exo_tuner.compare import TABLE8_COLUMNS, compare, normalised_averages  # noqa: E402
from exo_tuner.problems import RAX1_N, lle_gains, make_problem  # noqa: E402
from exo_tuner.stats import anova_p  # noqa: E402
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
        for obj in OBJECTIVES:
            for algo in RAX1_ALGOS:
                res = exo_tuner.tune(tune_p[obj], algo, iterations=cfg.rax_iterations,
                                     population=cfg.rax_population, seed=cfg.seed)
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
    for joint in LLE_JOINTS:
        prob = make_problem("lle", f"left_{joint}", "rmse")
        out[joint] = {}
        for algo in TABLE5_ALGOS:
            s = {}
            if algo == "pso":     # 001_ Table 4: inertia 1.2 (constant), c1 = c2 = 2
                s = dict(w_max=P.LLE_TABLE4["pso"]["inertia"],
                         w_min=P.LLE_TABLE4["pso"]["inertia"])
            res = exo_tuner.tune(prob, algo, iterations=cfg.table5_iterations,
                                 population=cfg.lle_population, seed=cfg.seed, **s)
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
                      progress=progress)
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

    from exo_tuner.plots import plot_convergence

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
                              f"LLE left {joint}, 0.5 rad step, L = 1.372 mH",
                              "motor voltage U (V)")
        made.append(_save(fig, figdir / "pc_lle_table5_steps.png"))
    t7 = data.get("lle_table7", {})
    for joint, v in t7.items():
        curves = {LABELS[a]: np.array([[np.nan if c is None else c for c in r["history"]]
                                       for r in s["runs"]], dtype=float)
                  for a, s in v["algorithms"].items()}
        path = plot_convergence(curves, figdir / f"pc_lle_convergence_{joint}.png",
                                title=f"LLE left {joint}, gait RMSE, best so far "
                                      f"({len(next(iter(v['algorithms'].values()))['runs'])}"
                                      " runs thin, mean bold)")
        made.append(path.name)
    if t7:
        fig, axes = plt.subplots(1, 2, figsize=(11, 4))
        for ax, joint in zip(axes, LLE_JOINTS, strict=True):
            algos = [a for a in t7[joint]["algorithms"] if a != "bbo"]
            vals = [[r["ae"] for r in t7[joint]["algorithms"][a]["runs"]
                     if r["ae"] is not None] for a in algos]
            ax.boxplot(vals)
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
    w("Generated by `" + cmd + "` on " + data["generated"] + " (wall time "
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
            ["seed", f"{cfg['seed']} (run r of every algorithm: seed + r)", "not given"]]
    w(table(["what", "this run", "paper"], rows) + "\n")
    if not (pub_lle and cfg["runs"] == 10 and cfg["rax_iterations"] == 150
            and cfg["rax_population"] == 20):
        w("**Reduced budget.** The LLE budgets above are smaller than the paper's. "
          + cfg.get("reduction_reason", "") + " The script's defaults are the published "
          "settings (`--lle-iterations 400 --runs 10`); run them for the full study.\n")
    w("Evaluations: " + ", ".join(f"{k} {v}" for k, v in data["nfev"].items()) + ".\n")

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
        w("0.5 rad step of the left hip/knee from rest, 3 s, tuned once per algorithm "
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
                c8 = v["conv80"] or {}
                rows.append([joint, LABELS[algo],
                             f"{fmt(ae.get('mean'))} ± {fmt(ae.get('sd'), 2)}"
                             + (f" ({diff(ae.get('mean'), pv)})" if pv else ""),
                             fmt(pv), f"{fmt(v['cost'].get('mean'))} ± "
                             f"{fmt(v['cost'].get('sd'), 2)}",
                             f"{fmt(c8.get('mean'), 3)} ({fmt(c8.get('median'), 3)})"])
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
        w("Iteration at which the best-so-far RMSE has made 80 % of its final improvement "
          "from the initial population (`exo_tuner.stats.convergence_iteration`), per run; "
          "the paper gives one number per algorithm (its Fig. 13, one run).\n")
        rows = []
        for joint in LLE_JOINTS:
            for algo in t7[joint]["algorithms"]:
                c8 = t7[joint]["algorithms"][algo]["conv80"] or {}
                pv = P.LLE_CONV80[joint].get(algo.split("[")[0]) if algo != "bbo_c_alpha" \
                    else None
                per = [r["conv80"] for r in t7[joint]["algorithms"][algo]["runs"]]
                rows.append([joint, LABELS[algo], fmt(c8.get("mean"), 3),
                             fmt(c8.get("median"), 3), ", ".join(fmt(v, 3) for v in per),
                             fmt(pv)])
        w(table(["joint", "algorithm", "ours mean", "median", "per run", "paper"], rows)
          + "\n")
        w("The paper's third number is for \"BBO\"; we list it beside Simon's BBO (our "
          "`bbo`), and give BBO-C-α without a paper value. The paper's 80 % figures come "
          "from a 400-iteration curve; with fewer iterations the same 80 % of the *final* "
          "improvement falls at a proportionally earlier iteration, so compare the order of "
          "the algorithms, not the counts, when the budget is reduced.\n")
        for joint in LLE_JOINTS:
            name = f"pc_lle_convergence_{joint}.png"
            if name in figures:
                w(f"![convergence {joint}](figures/{name})\n")
    if t8:
        w("### Table 8: the published gains on our model, and ours\n")
        w("The Table 8 gains on both inductance readings (MODELS.md §1) and both readings of "
          "the printed Kd: *literal* (eq. 12, Kd the high-frequency derivative gain) and "
          "*matlab* (the printed Kd taken as MATLAB's Kd', i.e. eq. 12's Kd = Kd'·N). Step: "
          "0.5 rad, 3 s; gait: one stride; both joints of the leg carry the same reading. "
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
        + (f"{min(ours_r):.2g}–{max(ours_r):.2g} s" if ours_r else "–") + "), as if its error "
        "occurred some 5–10 s after t = 0 (a delayed step, or a longer record); this is our "
        "reading, the paper does not say. Only rankings within a column are comparable.",
        f"- **Different optima.** On j1 our tuners put Kp on its bound (10) and keep Kd small "
        f"(Kd = {min(kd1):.2g}–{max(kd1):.2g}), with Ki at its lower bound 0.01 in {ki_low} of "
        "8 rows: on the double integrator 31.66/s² no integral action is needed for a step. "
        "The paper's gains have Ki ≈ 10 and Kd = 2.3–10. On our model those gains damp the "
        "loop heavily (31.66 (Kd s + Kp) + s² has a slow closed-loop pole near Kp/Kd, "
        "1.7 rad/s for the ABC/IAE gains): the paper's "
        f"ABC/IAE gains rise in {fmt(rt_p, 3)} s on our model against the paper's "
        f"{rt_pub} s. No reading of eq. 9 and eq. 11 that we know reproduces the paper's "
        "rise times with its own gains; the paper's simulation must differ from what it "
        "prints.",
        "- **PSO and ABC agree** on our model (same cost to 3 digits in most rows) because "
        "the optimum is on the bounds of Table 5; in the paper they differ.",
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
        f"(Ms = {fmt(pm('j2', 'pso/itse', 'ms'), 3)} and {fmt(pm('j2', 'pso/itae', 'ms'), 3)}).",
        "- **Normalised average.** Our eq. 23 reading reproduces the paper's printed values "
        "for most j1 rows from the paper's own numbers, but not for j2 (see the check lines "
        "above): the paper's normalisation set is not stated.",
        "- **Randomness.** One seed per (algorithm, objective), as the paper shows one "
        "result per cell.\n",
    ])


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
    costs5 = [v["cost"] for j in t5.values() for v in j.values() if v.get("cost")]
    spread5 = {j: (min(v["cost"] for v in d.values()), max(v["cost"] for v in d.values()))
               for j, d in t5.items()}
    c8 = {j: {a: _g(v, "algorithms", a, "conv80", "mean") for a in v.get("algorithms", {})}
          for j, v in t7.items()}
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
        "0.0355 rad.",
        "- **Table 5: the algorithms tie.** On the step every algorithm reaches the same "
        "RMSE to three digits (" + ", ".join(f"{j} {fmt(a, 4)}–{fmt(b, 4)}" for j, (a, b)
                                             in spread5.items())
        + "): the rise is limited by the 12 V supply, and the optimum is flat, so the "
        "differences in overshoot and settling between our rows come from where on that "
        "flat optimum each run stopped, not from the quality of the algorithm. The paper's "
        "large differences (49 % vs 4.3 % overshoot) are not reproduced."
        if costs5 else "",
        "- **Table 7: tiny spread, tiny p-values.** Runs of one algorithm end at nearly the "
        "same corner of the box, so the standard deviations are tiny and the ANOVA p-values "
        "far below the paper's 0.03–0.04, even with few runs. ABBO[printed] and BBO-C-α "
        "reach nearly the same gait AE, ABBO[blend] close to it; BBO-C (arithmetic "
        "migration with α = 0.1) is the worst, as in the paper. The paper's ordering "
        "ABBO < BBO-C-α is not reproduced: on our model they tie.",
        "- **80 % iterations measure the shape of a curve, not speed.** BBO-C's "
        + ", ".join(f"{j} {fmt(v.get('bbo_c'), 3)}" for j, v in c8.items())
        + " means its best cost did not improve after the first iteration at all "
        "(`convergence_iteration` returns the first iteration when there is no "
        "improvement): its small moves (0.1 of the distance to the emigrant, mutation "
        "x + σ with σ ≤ 1 on a 0–100 box) never beat the elites, so it stalls at the worst "
        "final cost; the paper's 39/57 are not comparable to that. "
        "ABBO[printed] reaches 80 % of its improvement within the first few iterations "
        "(the paper: 13 and 33), earlier than BBO (Simon) on both joints, in the paper's "
        "order. With a reduced budget the 80 % point moves earlier for every algorithm.",
        "- **Table 9 (hardware) is not a simulation.** Its IAE/AE ratio is "
        f"{min(iae_ae):.0f}–{max(iae_ae):.0f} s, i.e. a record of about that length (some six "
        "strides); ours is one 2 s stride, so our IAE is not comparable, and the prototype's "
        "friction, backlash and sensor noise are not in the model.",
        "- **Step size, window, reference period** (Table 5, Table 7, eqs. 41–44) are not "
        "given; ours are 0.5 rad / 3 s and one 2 s stride. AE and RMSE scale with them.",
        "- **Printed operators.** ABBO[printed] implements eq. 16 literally, "
        "ω(x_k − x_i + 5): a constant offset, not a blend (a random push that fades as "
        "ω → 0); ABBO[blend] is the BLX-α the text describes. On our problems both end at "
        "the same optimum.",
        "- **Randomness and budget.** Fewer runs and iterations than the paper (see "
        "Settings). We expect the full budget to bring the runs closer to the same corner, "
        "not to change the ranking, but that was not run.\n",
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
    a = ap.parse_args(argv)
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
