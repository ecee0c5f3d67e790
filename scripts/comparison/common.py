"""Shared pieces of the paper comparison: settings of the study, progress, table cells.

No exo_tuner import: what the experiments (:mod:`comparison.experiments`), the figures
(:mod:`comparison.figures`) and the page (:mod:`comparison.page`) all need.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
_SCRIPTS = str(Path(__file__).resolve().parents[1])
if _SCRIPTS not in sys.path:
    sys.path.insert(0, _SCRIPTS)

import _paper_tables as P  # noqa: E402

from exo_msgs_py.topics import joint_names  # noqa: E402

__all__ = [
    "GAIT_T", "LABELS", "LLE_JOINTS", "OBJECTIVES", "PAPER3", "RAX1_ALGOS", "RAX1_EVAL_T",
    "RAX1_JOINTS",
    "RAX1_U_UNSAT", "ROOT", "TABLE5_ALGOS", "TABLE7_ALGOS", "P", "cell", "diff", "fmt",
    "jsonable", "log", "table",
]

OBJECTIVES = ("ise", "iae", "itse", "itae")
RAX1_ALGOS = ("pso", "abc")
#: The RAX-1 joints (the contract's, :func:`exo_msgs_py.topics.joint_names`): the papers' j1, j2.
RAX1_JOINTS: tuple[str, ...] = joint_names("rax1")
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

#: Start of the run (for the progress lines and the wall time).
_T0 = time.perf_counter()


def log(msg: str) -> None:
    """Progress line with the elapsed wall time, on stderr (stdout stays clean)."""
    print(f"[{time.perf_counter() - _T0:7.1f} s] {msg}", file=sys.stderr, flush=True)


#: The three algorithms of the paper's Table 7.
PAPER3 = ("bbo_c", "bbo_c_alpha", "abbo")


# --------------------------------------------------------------------------- cells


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

