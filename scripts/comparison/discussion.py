"""The discussion paragraphs of the page: why our numbers differ from the papers'.

Each function computes the run's numbers that go into a block of ``page.md`` (the prose
is there) and returns the filled block; empty where its data is missing.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from comparison.common import (
    LABELS,
    LLE_JOINTS,
    OBJECTIVES,
    PAPER3,
    RAX1_ALGOS,
    RAX1_EVAL_T,
    RAX1_JOINTS,
    P,
    _conv80,
    _g,
    _pct,
    _rel_spread,
    _steps_txt,
    diff,
    fmt,
)
from comparison.template import block
from exo_sim.plants.rax1 import RAX1_U_MAX_LINEAR
from exo_tuner.stats import anova_p

__all__ = ["lle_discussion", "rax1_discussion"]


def _ratio_range(num: str, den: str) -> str:
    """Range over the PSO/ABC rows of both joints of the paper's Table 8 ratio of two costs
    (e.g. ITAE/IAE), from the published numbers."""
    r = [P.RAX1_TABLE8[j][(a, num)][0] / P.RAX1_TABLE8[j][(a, den)][0]
         for j in RAX1_JOINTS for a in RAX1_ALGOS]
    return f"{min(r):.3g}–{max(r):.3g}"


def _ratio_span() -> str:
    """Overall span of the paper's ITAE/IAE and ITSE/ISE ratios (s), rounded outwards."""
    r = [P.RAX1_TABLE8[j][(a, n)][0] / P.RAX1_TABLE8[j][(a, d)][0]
         for j in RAX1_JOINTS for a in RAX1_ALGOS for n, d in (("itae", "iae"),
                                                                 ("itse", "ise"))]
    return f"{math.floor(min(r)):.0f}–{math.ceil(max(r)):.0f}"


def rax1_discussion(rax: dict) -> str:
    """Why the RAX-1 numbers differ (the template's text with the run's numbers)."""

    def om(j: str, key: str, m: str) -> Any:
        return _g(rax, j, "ours", key, "metrics", m)

    def pm(j: str, key: str, m: str) -> Any:
        return _g(rax, j, "paper_gains_on_ours", key, "metrics", m)

    def um(j: str, key: str, m: str) -> Any:
        return _g(rax, j, "paper_gains_unsaturated", key, "metrics", m)

    c1 = om("j1", "abc/iae", "cost")
    p1 = P.RAX1_TABLE8["j1"][("abc", "iae")][0]
    ours_r = [om(j, f"{a}/itae", "cost") / om(j, f"{a}/iae", "cost")
              for j in RAX1_JOINTS for a in RAX1_ALGOS
              if om(j, f"{a}/itae", "cost") and om(j, f"{a}/iae", "cost")]
    x1 = [_g(rax, "j1", "ours", f"{a}/{o}", "x") for a in RAX1_ALGOS for o in OBJECTIVES]
    kd1 = [x[2] for x in x1 if x]
    # the search's result carries the boundary it found: ku is set (exists False) when the
    # P loop crossed a boundary but gave no sustained oscillation to measure Tu
    zn1 = _g(rax, "j1", "zn") or {}
    zn_note = ""
    if not zn1.get("exists") and zn1.get("ku") is not None:
        k = float(zn1["ku"])
        zn_note = block("rax1_zn_artefact", k=f"{k:.3g}",
                        period=f"{2 * math.pi / math.sqrt(31.66 * k):.0f}",
                        t_final=f"{zn1.get('t_final') or 60:g}")
    ms_all = [om(j, k, "ms") for j in RAX1_JOINTS for k in _g(rax, j, "ours") or {}]
    ms_all = [m for m in ms_all if m is not None]
    n_agree = 0
    for j in RAX1_JOINTS:
        for o in OBJECTIVES:
            a, b = om(j, f"pso/{o}", "cost"), om(j, f"abc/{o}", "cost")
            if a and b and abs(a - b) / min(a, b) < 0.005:
                n_agree += 1
    ms_ratio = {}
    for j in RAX1_JOINTS:
        r = [pm(j, "/".join(k), "ms") / v[5] for k, v in P.RAX1_TABLE8[j].items()
             if pm(j, "/".join(k), "ms")]
        ms_ratio[j] = f"{min(r):.2f}–{max(r):.2f}" if r else "–"
    pub_d = [100 * abs(P.RAX1_TABLE8[j][("pso", o)][0] - P.RAX1_TABLE8[j][("abc", o)][0])
             / min(P.RAX1_TABLE8[j][("pso", o)][0], P.RAX1_TABLE8[j][("abc", o)][0])
             for j in RAX1_JOINTS for o in OBJECTIVES]
    n_norm = {j: sum(1 for k, v in (_g(rax, j, "paper_norm_recomputed") or {}).items()
                     if abs(v - P.RAX1_TABLE8[j][tuple(k.split("/"))][6]) < 0.01)
              for j in RAX1_JOINTS}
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
    unsat = ("" if rt_u is None else block(
        "rax1_unsat_sentence", rt_u=fmt(rt_u, 3), n_between=n_between,
        rt_u2=f"{min(r2):.2g}–{max(r2):.2g}" if r2 else "–", n_slow2=n_slow2))
    return block(
        "rax1_why", c1=fmt(c1), p1=p1, c1_diff=diff(c1, p1),
        itae_iae=_ratio_range("itae", "iae"), itse_ise=_ratio_range("itse", "ise"),
        ours_ratio=f"{min(ours_r):.2g}–{max(ours_r):.2g} s" if ours_r else "–",
        ratio_span=_ratio_span(), kp_hi=sum(1 for x in x1 if x and x[0] >= 9.99),
        kd_min=f"{min(kd1):.2g}", kd_max=f"{max(kd1):.2g}",
        ki_low=sum(1 for x in x1 if x and x[1] <= 0.011), u_max=f"{RAX1_U_MAX_LINEAR:g}",
        rt_min_j1=f"{rt_min['j1']:.3f}", rt_min_j2=f"{rt_min['j2']:.3f}",
        n_below_j1=n_below["j1"], n_below_j2=n_below["j2"],
        rt_p=fmt(pm("j1", "abc/iae", "rise_time"), 3),
        rt_pub=P.RAX1_TABLE8["j1"][("abc", "iae")][2], unsat_sentence=unsat,
        n_agree=n_agree, pub_d_min=f"{min(pub_d):.0f}", pub_d_max=f"{max(pub_d):.0f}",
        zn_os_j1=fmt(pm("j1", "zn/-", "overshoot"), 3),
        zn_os_j2=fmt(pm("j2", "zn/-", "overshoot"), 3),
        zn_os_pub_j1=P.RAX1_TABLE8["j1"][("zn", "-")][1],
        zn_os_pub_j2=P.RAX1_TABLE8["j2"][("zn", "-")][1],
        zn_rt_j2=fmt(pm("j2", "zn/-", "rise_time"), 3), eval_t=f"{RAX1_EVAL_T:g}",
        zn_note=zn_note,
        ms_range=f"{min(ms_all):.3g}–{max(ms_all):.3g}" if ms_all else "–",
        ms_itse=fmt(pm("j2", "pso/itse", "ms"), 3), ms_itae=fmt(pm("j2", "pso/itae", "ms"), 3),
        ms_ratio_j1=ms_ratio["j1"], ms_ratio_j2=ms_ratio["j2"],
        n_norm_j1=n_norm["j1"], n_norm_j2=n_norm["j2"])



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
        parts.append(block("table5_part", joint=j, rmse_min=fmt(min(costs), 4),
                           rmse_max=fmt(max(costs), 4), spread=f"{100 * sp:.2g}",
                           os_min=fmt(min(os_), 3), os_max=fmt(max(os_), 3)))
    pub = {j: [P.LLE_TABLE5[j][a][1] for a in ("ga", "pso", "abbo")] for j in LLE_JOINTS}
    pub_txt = "; ".join(f"{j} {fmt(min(v), 3)}–{fmt(max(v), 3)} %" for j, v in pub.items())
    return block("table5_close" if close else "table5_one_run", parts="; ".join(parts),
                 published=pub_txt)


def _table7_part(j: str, v: Mapping) -> str | None:
    """One joint of the Table 7 bullet (None if a paper algorithm is missing)."""
    al = v["algorithms"]
    if not all(a in al for a in PAPER3):
        return None
    ae = {a: [r["ae"] for r in al[a]["runs"] if r["ae"] is not None] for a in PAPER3}
    mean = {a: float(np.mean(x)) for a, x in ae.items()}
    order = sorted(PAPER3, key=lambda a: mean[a])
    pub_order = sorted(PAPER3, key=lambda a: P.LLE_TABLE7[j][a])

    def tie(a: str, b: str) -> bool:
        p = anova_p([ae[a], ae[b]])
        return math.isnan(p) or p > 0.05

    ours_txt = LABELS[order[0]] + "".join(
        (" ≈ " if tie(a, b) else " < ") + LABELS[b]
        for a, b in zip(order[:-1], order[1:], strict=True))
    same = all(pub_order.index(a) <= pub_order.index(b) or tie(a, b)
               for a, b in zip(order[:-1], order[1:], strict=True))
    p_pair = anova_p([ae["abbo"], ae["bbo_c_alpha"]])
    if math.isnan(p_pair):
        pair = block("table7_pair_same")
    else:
        pair = block("table7_pair_tie" if p_pair > 0.05 else "table7_pair", p=fmt(p_pair, 2))
    cv = max(float(np.std(x, ddof=1)) / mean[a] if len(x) > 1 else 0.0 for a, x in ae.items())
    d_ab = (mean["abbo"] - mean["bbo_c_alpha"]) / mean["bbo_c_alpha"]
    return block("table7_part", joint=j, ours_order=ours_txt,
                 paper_order=" < ".join(LABELS[a] for a in pub_order),
                 not_paper_order="" if same else block("table7_not_paper_order"),
                 d_ab=_pct(d_ab), pair=pair, cv=_pct(cv, sign=False),
                 p3=fmt(v["anova_p_ae"].get("bbo_c,bbo_c_alpha,abbo"), 3),
                 paper_p=P.LLE_TABLE7[j]["p"])


def _table7_bullet(t7: Mapping) -> str:
    """Table 7: order of the three algorithms, spread, p-values, against the paper."""
    if not t7:
        return ""
    out = [t for j, v in t7.items() if (t := _table7_part(j, v)) is not None]
    if not out:
        return ""
    ratio = [P.LLE_TABLE7[j][a] / float(np.mean([r["ae"] for r in v["algorithms"][a]["runs"]
                                                 if r["ae"] is not None]))
             for j, v in t7.items() for a in PAPER3 if a in v["algorithms"]]
    return block("table7_bullet", parts="; ".join(out), ratio_min=f"{min(ratio):.2g}",
                 ratio_max=f"{max(ratio):.2g}")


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
        pub = sorted((a for a in P.LLE_CONV80[j] if a in c), key=lambda a: P.LLE_CONV80[j][a])
        t = (block("conv80_stalled", joint=j, stalled=", ".join(stalled)) if stalled
             else block("conv80_all_improved", joint=j))
        if order:
            same = order == [a for a in pub if a in with_mean]
            t += block("conv80_order",
                       ours=" < ".join(f"{LABELS[a]} {fmt(with_mean[a], 3)}" for a in order),
                       same=block("conv80_same_order" if same else "conv80_other_order"),
                       paper=" < ".join(f"{LABELS[a]} {P.LLE_CONV80[j][a]}" for a in pub))
        out.append(t)
    return block("conv80_bullet", parts="; ".join(out))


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
    return block("blend", parts=", ".join(parts)) if parts else ""


def _randomness_bullet(data: Mapping) -> str:
    """The randomness bullet: the runs behind the spreads, or the reduced budget."""
    cfg = data["settings"]
    full = (cfg["runs"] == 10 and cfg["lle_iterations"] == 400
            and cfg.get("table5_iterations", 400) == 400 and cfg["lle_population"] == 40)
    if full:
        return block("randomness_full", runs=cfg["runs"], seed_first=cfg["seed"],
                     seed_last=cfg["seed"] + cfg["runs"] - 1)
    return block("randomness_reduced")


def lle_discussion(data: dict) -> str:
    """Why the LLE numbers differ."""
    t8 = data.get("lle_table8", {})
    t5 = data.get("lle_table5", {})
    t7 = data.get("lle_table7", {})
    ae_abbo = _g(t7, "hip", "algorithms", "abbo", "ae", "mean")
    iae_ae = [P.LLE_TABLE9[s][j][3] / P.LLE_TABLE9[s][j][1]
              for s in P.LLE_TABLE9 for j in LLE_JOINTS]
    kos = _g(t8, "published", "mH/literal", "left", "knee", "step", "overshoot")
    ts5 = [_g(v, "metrics", "settling_time") for j in t5.values() for v in j.values()]
    ts5 = [t for t in ts5 if t is not None]
    best_hip = _g(t8, "ours", "hip")
    gait_os = next((v["eval"]["step"].get("overshoot") for k, v in (best_hip or {}).items()
                    if k.startswith("abbo (gait")), None)
    corner = ""
    if best_hip:
        xs = [v["x"] for k, v in best_hip.items() if "gait" in k]
        if xs:
            corner = ", ".join(fmt(c, 3) for c in xs[0])
    lines = [
        block("lle_why_head"),
        block("lle_model",
              os_mh=fmt(_g(t8, "published", "mH/literal", "left", "hip", "step", "overshoot"),
                        3),
              os_h=fmt(_g(t8, "published", "H/literal", "left", "hip", "step", "overshoot"), 3),
              os_hm=fmt(_g(t8, "published", "H/matlab", "left", "hip", "step", "overshoot"), 3),
              k_ratio=(f"{kos / P.LLE_TABLE5['knee']['abbo'][1]:.1f} times" if kos
                       else "more"),
              ae_mm=fmt(_g(t8, "published", "mH/matlab", "left", "hip", "gait", "ae"), 3)),
        block("lle_better", corner=corner,
              ts_range=f"{min(ts5):.2g}–{max(ts5):.2g} s" if ts5 else "–",
              ae_abbo=fmt(ae_abbo, 3),
              ae_ratio=(f"about {P.LLE_TABLE7['hip']['abbo'] / ae_abbo:.0f} times below"
                        if ae_abbo else "below"),
              gait_os=fmt(gait_os, 3)),
        _table5_bullet(t5),
        _table7_bullet(t7),
        _conv80_bullet(t7),
        block("lle_table9", ratio_min=f"{min(iae_ae):.0f}", ratio_max=f"{max(iae_ae):.0f}"),
        block("lle_step_size", steps=_steps_txt(data)),
        block("lle_operators", blend=_blend_txt(t5, t7)),
        _randomness_bullet(data),
    ]
    return "\n".join(x for x in lines if x)
