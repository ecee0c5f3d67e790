"""The figures of the paper comparison (PNG, re-simulated from the gains in the JSON)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from comparison.common import (
    GAIT_T,
    LABELS,
    LLE_JOINTS,
    RAX1_ALGOS,
    RAX1_EVAL_T,
    RAX1_JOINTS,
    P,
)
from comparison.experiments import _lle_reading
from exo_tuner.problems import lle_gains, make_problem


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
        for col, j in enumerate(RAX1_JOINTS):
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

