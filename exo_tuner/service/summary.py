"""The JSON summary of a tune call, and the run folder (``summary.json``, ``gains.yaml``)."""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from exo_tuner.io import write_json, write_ros_params
from exo_tuner.service.checks import Check
from exo_tuner.service.problem import PlantInfo, gains_dict
from exo_tuner.service.push import PushReport
from exo_tuner.service.run import TuningOutcome
from exo_tuner.service.settings import TunerSettings


def jsonable(v: Any) -> Any:
    """JSON-safe copy of ``v``: numpy scalars/arrays to Python, inf/NaN to ``None``."""
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    return v


def build_summary(
    status: str,
    message: str,
    *,
    settings: TunerSettings | None = None,
    info: PlantInfo | None = None,
    outcome: TuningOutcome | None = None,
    checks: Sequence[Check] = (),
    push: PushReport | None = None,
    extra: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The JSON summary of a tune call (the Trigger response's ``message``).

    ``status``: ``pushed``, ``tuned`` (push false), ``checks_failed``, ``push_failed``,
    ``cancelled``, ``refused``, ``error``. Non-finite numbers become ``null``.
    """
    out: dict[str, Any] = {"status": status, "message": message}
    if settings is not None:
        out.update(
            algorithm=settings.algorithm,
            objective=settings.objective,
            reference=settings.reference,
            settings=settings.as_dict(),
        )
    if info is not None:
        out["plant"] = info.as_dict()
    if outcome is not None:
        joints = {}
        for j, r in outcome.joints.items():
            joints[j] = dict(
                gains=None if r.gains is None else gains_dict(r.gains),
                gains_in_use=gains_dict(r.gains_in_use),
                cost=r.metrics.get("cost"),
                cost_in_use=r.metrics_in_use.get("cost"),
                ms=r.metrics.get("ms"),
                ms_in_use=r.metrics_in_use.get("ms"),
                ms_search=r.metrics.get("ms_search"),
                metrics=r.metrics,
                metrics_in_use=r.metrics_in_use,
                evaluations=r.nfev,
                iterations=r.nit,
                wall_time=r.wall_time,
                optimiser_message=r.message,
            )
        out["joints"] = joints
        costs = [r.metrics.get("cost") for r in outcome.joints.values()]
        known = [c for c in costs if c is not None]
        out["cost"] = float(sum(known)) if costs and len(known) == len(costs) else None
        out["evaluations"] = outcome.nfev
        out["wall_time"] = outcome.wall_time
        out["problems"] = outcome.problems
        out["warnings"] = list(outcome.warnings)
    out["checks"] = [c.as_dict() for c in checks]
    out["push"] = push.as_dict() if push is not None else dict(attempted=False)
    if extra:
        out.update(extra)
    return jsonable(out)


def save_results(
    results_dir: str | Path, summary: Mapping[str, Any], gains: Mapping[str, np.ndarray] | None
) -> dict[str, str]:
    """Write ``summary.json`` and (if ``gains``) ``gains.yaml`` to a fresh run folder.

    The YAML is :func:`exo_tuner.io.write_ros_params` (``pid_<joint>: ros__parameters``),
    loadable with ``--params-file`` by the PID nodes. Returns ``{'dir', 'summary',
    'params'}`` paths.
    """

    base = Path(results_dir)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = base / stamp
    k = 1
    while run.exists():
        k += 1
        run = base / f"{stamp}-{k}"
    run.mkdir(parents=True)
    paths = {"dir": str(run.resolve()), "summary": str((run / "summary.json").resolve())}
    if gains:
        paths["params"] = str(write_ros_params(run / "gains.yaml", dict(gains)).resolve())
    write_json(run / "summary.json", {**summary, "results": paths})
    return paths
