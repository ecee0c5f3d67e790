"""The page ``paper-comparison.md``, rendered from the run's JSON and the template ``page.md``.

The prose lives in ``page.md`` (blocks of :class:`string.Template`, :mod:`comparison.template`);
this module fills in the tables and puts the blocks together, :mod:`comparison.discussion`
the paragraphs on why the numbers differ. The page is a pure function of the JSON:
:func:`render` of the same data gives the same text.
"""

from __future__ import annotations

import shlex
from collections.abc import Mapping, Sequence
from typing import Any

from comparison.common import (
    GAIT_T,
    LABELS,
    LLE_JOINTS,
    OBJECTIVES,
    RAX1_ALGOS,
    RAX1_EVAL_T,
    RAX1_JOINTS,
    P,
    _conv80,
    _conv_cell,
    _g,
    _sd,
    _steps_txt,
    cell,
    diff,
    fmt,
    table,
)
from comparison.discussion import lle_discussion, rax1_discussion
from comparison.template import block
from exo_tuner.compare import TABLE8_COLUMNS
from exo_tuner.problems import RAX1_N

__all__ = ["render"]


# --------------------------------------------------------------------------- page


def render(data: dict, figures: Sequence[str]) -> str:
    """The markdown page from the computed data.

    Parameters
    ----------
    data : dict
        The run's JSON (``paper-comparison.json``).
    figures : sequence of str
        File names of the figures that exist (their images are linked).

    Returns
    -------
    str
    """
    cfg = data["settings"]
    L: list[str] = []
    w = L.append
    w(block("title"))
    cmd = cfg["command"]
    rr = cfg.get("reduction_reason") or ""
    if rr and shlex.quote(rr) not in cmd:
        cmd = cmd.replace(rr, shlex.quote(rr))
    w(block("generated", command=cmd, generated=data["generated"],
            wall_time=f"{data['wall_time']:.0f}"))
    if cfg["quick"]:
        w(block("quick"))
    w(block("ours_marked"))
    w(block("settings_head"))
    w(table(["what", "this run", "paper"], _settings_rows(cfg)) + "\n")
    src = data.get("source") or {}
    regen = ("nice -n 19 .venv/bin/python scripts/paper_comparison.py" if cfg["command"]
             == ".venv/bin/python scripts/paper_comparison.py" else "nice -n 19 " + cmd)
    code = ((f" Code: commit `{src['commit'][:12]}`" if src.get("commit") else "")
            + ((", with uncommitted changes in " + ", ".join(f"`{d}`" for d in src["dirty"]))
               if src.get("dirty") else "") + ("." if src.get("commit") else ""))
    w(block("regenerate", minutes=f"{data['wall_time'] / 60:.0f}", regen=regen, code=code))
    pub_lle = (cfg["lle_iterations"] == 400 and cfg["lle_population"] == 40
               and cfg.get("table5_iterations", 400) == 400)
    if not (pub_lle and cfg["runs"] == 10 and cfg["rax_iterations"] == 150
            and cfg["rax_population"] == 20):
        w(block("reduced", reason=cfg.get("reduction_reason", "")))
    w(block("nfev", nfev=", ".join(f"{k} {v}" for k, v in data["nfev"].items())))
    rax = data.get("rax1")
    if rax:
        L += _rax1_section(rax, figures)
    t5, t7, t8 = data.get("lle_table5"), data.get("lle_table7"), data.get("lle_table8")
    if t5 or t7 or t8:
        w(block("lle_head"))
        w(block("lle_plant"))
    if t5:
        L += _table5_section(data, t5, figures)
    if t7:
        L += _table7_section(cfg, t7, figures)
    if t8:
        L += _table8_section(data, t8, figures)
    if t5 or t7 or t8:
        w(lle_discussion(data))
    w(block("notes_head"))
    for n in P.NOTES:
        w(block("note", note=n))
    w("")
    return "\n".join(L)


def _settings_rows(cfg: Mapping[str, Any]) -> list[list[str]]:
    """Rows of the settings table: this run's budgets and seeds beside the papers'."""
    return [["RAX-1 PSO, ABC", f"{cfg['rax_population']} × {cfg['rax_iterations']}",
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


# --------------------------------------------------------------------------- RAX-1


def _rax1_section(rax: Mapping, figures: Sequence[str]) -> list[str]:
    """The RAX-1 section: ZN, then per joint Table 8, the gains, the paper's gains."""
    out = [block("rax1_head"), block("rax1_plant", eval_t=f"{RAX1_EVAL_T:g}"),
           block("zn_head")]
    for j in RAX1_JOINTS:
        z = rax[j]["zn"]
        ku, tu = P.RAX1_ZN_KU_TU[j]
        if z["exists"]:
            out.append(block("zn_found", joint=j, ku=fmt(z["ku"]), tu=fmt(z["tu"]),
                             paper_ku=ku, paper_tu=tu))
        else:
            out.append(block("zn_none", joint=j, why=z["message"].rstrip("."), paper_ku=ku,
                             paper_tu=tu))
    out += ["", block("zn_rows")]
    for j in RAX1_JOINTS:
        out += _rax1_joint(rax[j], j)
    if "pc_rax1_steps.png" in figures:
        out.append(block("rax1_steps_figure"))
    out.append(rax1_discussion(rax))
    return out


def _rax1_joint(r: Mapping, j: str) -> list[str]:
    """Table 8 of one RAX-1 joint, its gains, the paper's gains with and without saturation."""
    out = [block("rax1_table8_head", joint=j)]
    if j == "j1":
        out.append(block("rax1_not_settled"))
    head = ["controller", "cost", "O.S (%)", "R.T (s)", "S.T (s)",
            "dist. O.S (%)", "Ms", "norm. avg"]
    rows = []
    for obj in OBJECTIVES:
        for algo in RAX1_ALGOS:
            pv = P.RAX1_TABLE8[j][(algo, obj)]
            o = r["ours"][f"{algo}/{obj}"]
            m = o["metrics"]
            ov = [m.get(c) for c in TABLE8_COLUMNS] + [o.get("normalised_average")]
            rows.append([f"{LABELS[algo]}-PID / {obj.upper()} ours"]
                        + [cell(a, b) for a, b in zip(ov, pv, strict=True)])
            rows.append([f"{LABELS[algo]}-PID / {obj.upper()} paper"] + [fmt(b) for b in pv])
    pz = P.RAX1_TABLE8[j][("zn", "-")]
    mz = r["paper_gains_on_ours"]["zn/-"]["metrics"]
    rows.append(["ZN-PID, **paper's gains** on our model"] + ["–"]
                + [cell(mz.get(c), b) for c, b in zip(TABLE8_COLUMNS[1:], pz[1:6], strict=True)]
                + ["–"])
    rows.append(["ZN-PID paper"] + [fmt(b) for b in pz])
    out.append(table(head, rows) + "\n")
    out.append(block("rax1_gains_head", n_filter=f"{RAX1_N[j]:g}",
                     table=6 if j == "j1" else 7))
    rows = []
    for obj in OBJECTIVES:
        for algo in RAX1_ALGOS:
            x = r["ours"][f"{algo}/{obj}"]["x"]
            g = P.RAX1_GAINS[j][(algo, obj)]
            rows.append([f"{LABELS[algo]} / {obj.upper()}", ", ".join(fmt(v, 4) for v in x),
                         ", ".join(f"{v:g}" for v in g)])
    out.append(table(["controller", "ours", "paper"], rows) + "\n")
    out.append(block("rax1_paper_gains_head", joint=j))
    rows = []
    for (ctrl, obj), pv in P.RAX1_TABLE8[j].items():
        o = r["paper_gains_on_ours"][f"{ctrl}/{obj}"]
        m = o["metrics"]
        ov = [m.get(c) for c in TABLE8_COLUMNS] + [o.get("normalised_average")]
        name = ("ZN-PID (cost: IAE " + fmt(m.get("iae")) + ")" if ctrl == "zn"
                else f"{LABELS[ctrl]}-PID / {obj.upper()}")
        rows.append([name] + [cell(a, b) for a, b in zip(ov, pv, strict=True)])
    out.append(table(head, rows) + "\n")
    un = r.get("paper_gains_unsaturated")
    if un:
        out.append(block("rax1_unsat_head", u_unsat=fmt(r.get("u_unsat"), 2), joint=j))
        rows = []
        for (ctrl, obj), pv in P.RAX1_TABLE8[j].items():
            k = f"{ctrl}/{obj}"
            ms = r["paper_gains_on_ours"][k]["metrics"]
            mu = un[k]["metrics"]
            row = ["ZN-PID" if ctrl == "zn" else f"{LABELS[ctrl]}-PID / {obj.upper()}"]
            for c, i in (("overshoot", 1), ("rise_time", 2), ("settling_time", 3)):
                row += [cell(ms.get(c), pv[i]), cell(mu.get(c), pv[i]), fmt(pv[i])]
            rows.append(row)
        out.append(table(["controller", "O.S (%) sat. 10", "no sat.", "paper",
                          "R.T (s) sat. 10", "no sat.", "paper",
                          "S.T (s) sat. 10", "no sat.", "paper"], rows) + "\n")
    nc = r["paper_norm_recomputed"]
    checks = ", ".join(
        f"{k.upper()} {fmt(v, 3)} (printed {fmt(P.RAX1_TABLE8[j][tuple(k.split('/'))][6], 3)})"
        for k, v in nc.items())
    out.append(block("rax1_norm_check", joint=j, checks=checks))
    return out


# --------------------------------------------------------------------------- LLE tables


def _table5_section(data: Mapping, t5: Mapping, figures: Sequence[str]) -> list[str]:
    """LLE Table 5: the step responses of GA, PSO and ABBO."""
    steps = _steps_txt(data)
    out = [block("table5_head"),
           block("table5_text", steps=f"{steps[0].upper()}{steps[1:]}",
                 seed=data["settings"]["seed"])]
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
    out.append(table(head, rows) + "\n")
    if "pc_lle_table5_steps.png" in figures:
        out.append(block("table5_figure"))
    return out


def _group_name(k: str) -> str:
    """Display name of an ANOVA group key (``bbo_c,bbo_c_alpha,abbo``)."""
    return (k.replace("bbo_c_alpha", "BBO-C-α").replace("bbo_c", "BBO-C")
            .replace("abbo[blend]", "ABBO[blend]").replace("abbo", "ABBO[printed]"))


def _table7_section(cfg: Mapping, t7: Mapping, figures: Sequence[str]) -> list[str]:
    """LLE Table 7 over repeated runs, the ANOVA, and the 80 % convergence iterations."""
    out = [block("table7_head"), block("table7_text", gait_t=f"{GAIT_T:g}")]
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
    out.append(table(head, rows) + "\n")
    rows = [[joint, _group_name(k), fmt(p, 3), fmt(t7[joint]["anova_p_rmse"][k], 3),
             fmt(P.LLE_TABLE7[joint]["p"], 4)]
            for joint in LLE_JOINTS for k, p in t7[joint]["anova_p_ae"].items()]
    out.append(table(["joint", "groups", "ANOVA p (AE) ours", "p (RMSE) ours", "p paper"],
                     rows) + "\n")
    if "pc_lle_table7_ae.png" in figures:
        out.append(block("table7_figure"))
    out += [block("conv80_head"), block("conv80_text")]
    rows = []
    for joint in LLE_JOINTS:
        for algo in t7[joint]["algorithms"]:
            c8 = _conv80(t7[joint]["algorithms"][algo]["runs"])
            pv = (P.LLE_CONV80[joint].get(algo.split("[")[0]) if algo != "bbo_c_alpha"
                  else None)
            rows.append([joint, LABELS[algo], fmt(c8["mean"], 3), fmt(c8["median"], 3),
                         f"{c8['n']} of {c8['of']}", ", ".join(fmt(v, 3) for v in c8["per"]),
                         cell(c8["mean"], pv, 3) if pv else "–", fmt(pv)])
    out.append(table(["joint", "algorithm", "ours mean", "median", "runs improved", "per run",
                      "mean vs paper", "paper"], rows) + "\n")
    shorter = block("conv80_shorter") if cfg["lle_iterations"] != 400 else ""
    out.append(block("conv80_bbo", shorter=shorter))
    for joint in LLE_JOINTS:
        name = f"pc_lle_convergence_{joint}.png"
        if name in figures:
            out.append(block("convergence_figure", joint=joint, name=name))
    return out


def _table8_section(data: Mapping, t8: Mapping, figures: Sequence[str]) -> list[str]:
    """LLE Table 8: the published gains on our model (and Table 9), beside ours."""
    out = [block("table8_head"), block("table8_text", steps=_steps_txt(data))]
    head = ["L / reading", "joint", "step O.S (%)", "step S.T (s)", "step AE (rad)",
            "gait AE (rad)", "gait ME (rad)", "gait RMSE (rad)", "gait IAE"]
    rows = []
    for key, sides in t8["published"].items():
        for joint in LLE_JOINTS:
            e = sides["left"][joint]
            s, g = e["step"], e["gait"]
            abbo = P.LLE_TABLE5[joint]["abbo"]
            rows.append([key, joint, cell(s.get("overshoot"), abbo[1]),
                         cell(s.get("settling_time"), abbo[0]), cell(s.get("ae"), abbo[2]),
                         fmt(g.get("ae")), fmt(g.get("me")), fmt(g.get("rmse")),
                         fmt(g.get("iae"))])
    out += [table(head, rows) + "\n", block("table8_step_note"), block("table9_text")]
    rows = []
    pub = t8["published"]["mH/literal"]
    for side in ("left", "right"):
        for joint in LLE_JOINTS:
            g = pub[side][joint]["gait"]
            pv = P.LLE_TABLE9[side][joint]
            rows.append([f"{side} {joint}", cell(g.get("me"), pv[0]), fmt(pv[0]),
                         cell(g.get("ae"), pv[1]), fmt(pv[1]), fmt(g.get("rmse")),
                         fmt(pv[2]), cell(g.get("iae"), pv[3]), fmt(pv[3])])
    out.append(table(["joint", "ME ours", "paper", "AE ours", "paper", "RMSE ours",
                      "'RSME' paper", "IAE ours", "paper"], rows) + "\n")
    out.append(block("ours_gains_text"))
    rows = []
    for joint in LLE_JOINTS:
        rows.append([joint, "Table 8 (paper)", ", ".join(f"{v:g}" for v in P.LLE_TABLE8[joint]),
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
                         fmt(e["step"].get("overshoot")), fmt(e["step"].get("settling_time")),
                         fmt(e["step"].get("ae")), fmt(e["gait"].get("ae")),
                         fmt(e["gait"].get("rmse"))])
    out.append(table(["joint", "gains", "Kp, Ki, Kd, N", "step O.S (%)", "step S.T (s)",
                      "step AE", "gait AE", "gait RMSE"], rows) + "\n")
    if "pc_lle_gait.png" in figures:
        out.append(block("gait_figure"))
    return out
