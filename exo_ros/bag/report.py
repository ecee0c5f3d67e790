"""Session report: PNG plots per joint and a markdown or HTML page with the metrics table.

Each joint gets one figure with three panels: reference against actual position (deg),
tracking error (deg), and the command (motor voltage, or the RAX-1 input u). Gain changes
during the session (``/parameter_events`` changing ``gains.<joint>.*``) are marked with
vertical lines on every panel. :func:`plot_comparison` overlays one joint of several
sessions (``exo-demo``'s before/after figure).
"""

from __future__ import annotations

import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from exo_ros.bag.analysis import METRIC_NAMES, JointSeries, Session

METRIC_HEADERS = {
    "rmse": "RMSE (rad)",
    "iae": "IAE (rad·s)",
    "me": "ME (rad)",
    "ae": "AE (rad)",
    "overshoot_pct": "overshoot (%)",
    "rise_time_s": "rise (s)",
    "settling_time_s": "settling (s)",
}


def plot_joint(s: JointSeries, path: Path) -> Path:
    """Write the three-panel figure of one joint to ``path`` (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 7), sharex=True)
    deg = 180.0 / math.pi
    axes[0].plot(s.t, s.reference * deg, label="reference", lw=1.2)
    axes[0].plot(s.t, s.actual * deg, label="actual", lw=1.0)
    axes[0].set_ylabel("position (deg)")
    axes[0].legend(loc="upper right")
    axes[1].plot(s.t, s.error * deg, color="tab:red", lw=1.0)
    axes[1].set_ylabel("error (deg)")
    if len(s.command):
        axes[2].plot(s.command_t, s.command, color="tab:green", lw=1.0)
    else:
        axes[2].text(0.5, 0.5, "no command recorded", transform=axes[2].transAxes, ha="center")
    axes[2].set_ylabel("command (V / u)")
    axes[2].set_xlabel("time (s)")
    for k, (t, label) in enumerate(s.gain_changes):
        for ax in axes:
            ax.axvline(t, color="k", ls="--", lw=0.8, alpha=0.7)
        axes[0].annotate(f"gains: {label}", (t, 0.97 - 0.1 * (k % 3)),
                         xycoords=("data", "axes fraction"), va="top", ha="left", fontsize=7,
                         xytext=(3, 0), textcoords="offset points",
                         bbox={"boxstyle": "round", "fc": "white", "alpha": 0.8, "lw": 0})
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(s.name)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_comparison(series: dict[str, JointSeries], path: Path, title: str,
                    band: tuple | None = None) -> Path:
    """One joint in several sessions (e.g. before/after tuning) on one PNG.

    Top: the reference (of the first session) and each session's position, deg. Bottom:
    each session's tracking error, deg. ``series``: ``{session label: JointSeries}``.
    ``band``: ``(t s, low rad, high rad, label)`` drawn behind the top panel (e.g. the
    measured gait's mean ± k·SD); NaN where there is no band.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    deg = 180.0 / math.pi
    fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    first = next(iter(series.values()))
    if band is not None:
        bt, lo, hi, blabel = band
        axes[0].fill_between(bt, np.asarray(lo) * deg, np.asarray(hi) * deg, color="tab:gray",
                             alpha=0.3, lw=0, label=blabel, zorder=0)
    axes[0].plot(first.t, first.reference * deg, color="k", ls="--", lw=1.2,
                 label="reference")
    for label, s in series.items():
        axes[0].plot(s.t, s.actual * deg, lw=1.1, label=label)
        axes[1].plot(s.t, s.error * deg, lw=1.0, label=label)
    axes[0].set_ylabel("position (deg)")
    axes[1].set_ylabel("tracking error r - y (deg)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(loc="best", fontsize=9)
    axes[1].legend(loc="best", fontsize=9)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def _fmt(v: float | None) -> str:
    """A metric for display: ``n/a`` where it does not apply, ``inf`` where it is longer
    than the record (never reached / not settled), ``—`` where undefined."""
    if v is None:
        return "n/a"
    if isinstance(v, float) and np.isinf(v):
        return "inf"
    return "—" if isinstance(v, float) and np.isnan(v) else f"{v:.4g}"


def metrics_rows(metrics: dict[str, dict[str, Any]]) -> list[list[str]]:
    """Table rows ``[joint, metric values...]`` formatted for display."""
    return [[j] + [_fmt(m[k]) for k in METRIC_NAMES] for j, m in metrics.items()]


def metrics_notes(metrics: dict[str, dict[str, Any]]) -> list[str]:
    """One line per joint whose step metrics do not apply (why), with its tracking metrics."""
    notes = []
    for j, m in metrics.items():
        if m.get("step_metrics", "step") != "step":
            extra = ""
            if "tracking_overshoot_pct" in m:
                extra = (f"; tracking overshoot {_fmt(m['tracking_overshoot_pct'])} % of the "
                         f"reference range, error settling {_fmt(m['error_settling_time_s'])} s")
            notes.append(f"{j}: overshoot, rise and settling time {m['step_metrics']}{extra}")
    return notes


def write_report(session: Session, metrics: dict[str, dict[str, Any]], out_dir: str | Path,
                 title: str, fmt: str = "md") -> Path:
    """Write the plots and the page.

    Parameters
    ----------
    session : Session
        From :func:`exo_ros.bag.analysis.load_session`.
    metrics : dict
        From :func:`exo_ros.bag.analysis.session_metrics`.
    out_dir : str or pathlib.Path
        Output directory (created).
    title : str
        Page title (the bag name).
    fmt : {'md', 'html'}
        Page format.

    Returns
    -------
    pathlib.Path
        The page (``report.md`` or ``report.html``).
    """
    if fmt not in ("md", "html"):
        raise ValueError(f"format = {fmt!r} is not one of md, html")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    plots = {j: plot_joint(s, out_dir / f"{j}.png") for j, s in session.joints.items()}
    headers = ["joint"] + [METRIC_HEADERS[k] for k in METRIC_NAMES]
    rows = metrics_rows(metrics)
    if fmt == "md":
        lines = [f"# Session report: {title}", "", "## Metrics", "",
                 "| " + " | ".join(headers) + " |",
                 "|" + "---|" * len(headers)]
        lines += ["| " + " | ".join(r) + " |" for r in rows]
        lines += ["", "Overshoot, rise (10-90 %) and settling (2 % band) time: for a step "
                  "reference only (n/a otherwise); inf: not reached within the record.", ""]
        lines += [f"- {n}" for n in metrics_notes(metrics)]
        lines += [""]
        for j, p in plots.items():
            lines += [f"## {j}", "", f"![{j}]({p.name})", ""]
        page = out_dir / "report.md"
        page.write_text("\n".join(lines), encoding="utf-8")
    else:
        esc = html.escape
        head = "".join(f"<th>{esc(h)}</th>" for h in headers)
        body = "".join("<tr>" + "".join(f"<td>{esc(c)}</td>" for c in r) + "</tr>" for r in rows)
        figs = "".join(f"<h2>{esc(j)}</h2><img src='{esc(p.name)}' alt='{esc(j)}'>"
                       for j, p in plots.items())
        page = out_dir / "report.html"
        page.write_text(
            f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>{esc(title)}</title>"
            "<style>table{border-collapse:collapse}td,th{border:1px solid #999;"
            "padding:3px 8px}</style></head><body>"
            f"<h1>Session report: {esc(title)}</h1><h2>Metrics</h2>"
            f"<table><tr>{head}</tr>{body}</table>"
            + "".join(f"<p>{esc(n)}</p>" for n in metrics_notes(metrics))
            + f"{figs}</body></html>",
            encoding="utf-8",
        )
    return page
