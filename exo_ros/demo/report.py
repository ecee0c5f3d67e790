"""The before/after comparison of ``exo-demo``: metrics from the bags, the table, ``report.md``.

No ROS: the metrics are exo-bag's (:mod:`exo_ros.bag.analysis`), the plots exo-bag's report
(:mod:`exo_ros.bag.report`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from exo_msgs_py.topics import GAIN_NAMES
from exo_ros.demo.plan import Plan

#: Metrics of the before/after table: (exo-bag key, label).
TABLE_METRICS: tuple[tuple[str, str], ...] = (
    ("rmse", "RMSE [rad]"),
    ("iae", "IAE [rad*s]"),
    ("me", "ME [rad]"),
    ("overshoot_pct", "overshoot [%]"),
)



def bag_metrics(bag_dir: Path) -> tuple[Any, dict[str, dict[str, float]]]:
    """The session of a bag and its per-joint metrics, as ``exo-bag metrics`` computes them."""
    from exo_ros.bag.analysis import load_session, session_metrics
    from exo_ros.bag.reader import Bag

    session = load_session(Bag(bag_dir))
    return session, session_metrics(session)


def json_metrics(m: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """exo-bag's metrics as JSON: non-finite numbers as null (strings and None kept)."""
    return {j: {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()} for j, d in m.items()}


def fmt_num(v: float | None) -> str:
    """A table number: 6 significant digits, ``-`` if undefined."""
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.6g}"


def change_text(before: float, after: float) -> str:
    """Relative change in %, ``-`` if undefined."""
    if not (math.isfinite(before) and math.isfinite(after)) or before == 0:
        return "-"
    return f"{100.0 * (after - before) / abs(before):+.1f} %"


def table_value(m: dict[str, Any], key: str) -> float:
    """One joint's metric for the table; the overshoot of a trajectory is exo-bag's tracking
    overshoot (the step overshoot does not apply to it: ``None`` in exo-bag's metrics)."""
    v = m.get(key, math.nan)
    if key == "overshoot_pct" and v is None:
        v = m.get("tracking_overshoot_pct", math.nan)
    return math.nan if v is None else v


def comparison_rows(before: dict[str, dict[str, float]], after: dict[str, dict[str, float]]
                    ) -> list[list[str]]:
    """Rows ``[joint, metric, before, after, change]`` for every joint and table metric."""
    rows = []
    for joint in before:
        for key, label in TABLE_METRICS:
            b = table_value(before[joint], key)
            a = table_value(after.get(joint, {}), key)
            rows.append([joint, label, fmt_num(b), fmt_num(a), change_text(b, a)])
    return rows


def table_text(rows: list[list[str]]) -> str:
    """Fixed-width text table of :func:`comparison_rows`."""
    headers = ["joint", "metric", "before", "after", "change"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def write_demo_report(plan: Plan, before_bag: Path, after_bag: Path, summary: dict[str, Any],
                      rows: list[list[str]], budget_text: str,
                      sessions: dict[str, tuple[Any, dict[str, dict[str, float]]]]) -> Path:
    """exo-bag report of each session plus ``report.md`` with the comparison and the gains.

    ``sessions``: ``{'before'|'after': (session, metrics)}`` from :func:`bag_metrics`.
    """
    from exo_ros.bag.report import plot_comparison, write_report

    out = plan.run_dir / "report"
    pages = {}
    for name, (session, metrics) in sessions.items():
        pages[name] = write_report(session, metrics, out / name, f"{plan.run_dir.name}/{name}")
    before_s, after_s = sessions["before"][0], sessions["after"][0]
    gait = None
    if plan.gait_file:  # the measured band behind the tracked gait
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        gait = GaitDataReference(gait_data_curves(plan.gait_file), plan.stride_time)
    compared = {}
    for joint, s in before_s.joints.items():
        if joint in after_s.joints:
            band = None
            if gait is not None and joint in gait.joint_names:
                lo, hi = gait.band(s.t, plan.band_k)
                i = gait.joint_names.index(joint)
                band = (s.t, lo[:, i], hi[:, i], f"measured mean ± {plan.band_k:g} SD")
            compared[joint] = plot_comparison(
                {"before (papers' gains)": s, "after (tuned)": after_s.joints[joint]},
                out / f"compare_{joint}.png", f"{joint}: before / after tuning ({plan.robot})",
                band=band)
    lines = [f"# exo-demo: {plan.robot}, {plan.setup.config}", "",
             f"- session: {plan.session_s:g} s sim, lockstep; bags `{before_bag}` and "
             f"`{after_bag}`",
             f"- before: {plan.setup.gains_source}",
             *([f"- reference: measured gait `{gait.curves.source}`, stride "
                f"{plan.stride_time:g} s (from rest: blend {gait.blend_time:.2f} s), the band "
                f"behind the plots is the measured mean ± {plan.band_k:g} SD"]
               if gait is not None else []),
             f"- tuning: {budget_text}; status `{summary.get('status')}`: "
             f"{summary.get('message')}",
             f"- tuner results: `{summary.get('results', {}).get('dir')}`", "",
             "## Before / after", "",
             "| joint | metric | before | after | change |", "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", "Overshoot is exo-bag's tracking overshoot for a trajectory reference.", "",
              f"## Gains ({', '.join(GAIN_NAMES)})", "",
              "| joint | before | after | predicted IAE before | predicted IAE after |",
              "|---|---|---|---|---|"]
    for j, r in summary.get("joints", {}).items():
        g0 = ", ".join(f"{v:.4g}" for v in r["gains_in_use"].values())
        g1 = ", ".join(f"{v:.4g}" for v in (r.get("gains") or {}).values())
        lines.append(f"| {j} | {g0} | {g1} | {fmt_num(r.get('cost_in_use'))} | "
                     f"{fmt_num(r.get('cost'))} |")
    lines += ["", "## Before / after plots", "",
              "Position against the reference, and the tracking error, of both sessions. "
              "Each session alone (position, error, command; gain changes marked): "
              + ", ".join(f"[{name}]({p.relative_to(out)})" for name, p in pages.items())
              + "."]
    for joint, png in compared.items():
        lines += ["", f"### {joint}", "", f"![{joint} before/after]({png.relative_to(out)})"]
    page = out / "report.md"
    page.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return page
