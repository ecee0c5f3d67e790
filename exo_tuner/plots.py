"""PNG plots (matplotlib, Agg backend): convergence curves and tuned responses."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_convergence(
    curves: Mapping[str, object], path, *, title: str = "", log: bool = True
) -> Path:
    """Best cost per iteration.

    ``curves`` maps a label to one history ``(nit,)`` or several runs ``(runs, nit)``; several
    runs are drawn thin with their mean bold.
    """
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    for i, (label, h) in enumerate(curves.items()):
        h = np.atleast_2d(np.asarray(h, dtype=float))
        h = np.where(np.isfinite(h), h, np.nan)
        it = np.arange(1, h.shape[1] + 1)
        color = f"C{i % 10}"
        if h.shape[0] > 1:
            ax.plot(it, h.T, color=color, lw=0.5, alpha=0.35)
        ax.plot(it, np.nanmean(h, axis=0), color=color, lw=2, label=label)
    if log:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("best cost")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_response(problem, candidates: Mapping[str, np.ndarray], path, *, title: str = "") -> Path:
    """Tuned joint's position against its reference (top) and controller output (bottom)
    for each labelled design vector in ``candidates``."""
    plt = _plt()
    j = problem.joint_index
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    first = True
    for i, (label, x) in enumerate(candidates.items()):
        res = problem.simulate(np.asarray(x, dtype=float))
        if first:
            a1.plot(res.t, res.r[:, j], "k--", lw=1, label="reference")
            first = False
        a1.plot(res.t, res.q[0, :, j], color=f"C{i % 10}", label=label)
        a2.plot(res.t, res.u[0, :, j], color=f"C{i % 10}", lw=0.8)
    a1.set_ylabel(f"{problem.joint} position (rad)")
    a2.set_ylabel("controller output u")
    a2.set_xlabel("time (s)")
    a1.set_title(title)
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.legend()
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
