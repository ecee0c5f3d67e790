"""Per-joint time series and the papers' metrics from a recorded session.

Reference positions come from ``/exo/reference`` (first trajectory point, by joint name),
feedback from ``/joint_states``, the command (motor voltage or input u) from
``/exo/<joint>/command`` and gain changes from ``/parameter_events`` (``gains.<joint>.*`` in
``changed_parameters``; the gains set by one event form one change).
Series are aligned on the ``/joint_states`` stamps: each state sample is paired with the
reference stamped for the same time, or the latest earlier one (zero-order hold).
The metrics are those of :mod:`exo_sim.metrics` (one implementation in the project).
"""

from __future__ import annotations

import math
from collections import defaultdict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exo_ros.bag.reader import Bag, BagReadError

JOINT_STATES = "/joint_states"
REFERENCE = "/exo/reference"
PARAMETER_EVENTS = "/parameter_events"
METRIC_NAMES = ("rmse", "iae", "me", "ae", "overshoot_pct", "rise_time_s", "settling_time_s")


def _stamp(msg: Any, log_time: int) -> float:
    """Header stamp in s (the sim time in lockstep); the log time for unstamped types."""
    h = getattr(msg, "header", None)
    if h is not None:
        return h.stamp.sec + h.stamp.nanosec * 1e-9
    return log_time * 1e-9


def _unique_sorted(samples: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Sort by time; for repeated stamps keep the last sample."""
    arr = np.array(samples, dtype=float)
    order = np.argsort(arr[:, 0], kind="stable")
    arr = arr[order]
    keep = np.append(arr[1:, 0] != arr[:-1, 0], True)
    return arr[keep, 0], arr[keep, 1]


@dataclass
class JointSeries:
    """Aligned series of one joint (times in s from the first state)."""

    name: str
    t: np.ndarray
    actual: np.ndarray
    reference: np.ndarray
    command_t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    command: np.ndarray = field(default_factory=lambda: np.zeros(0))
    gain_changes: list[tuple[float, str]] = field(default_factory=list)

    @property
    def error(self) -> np.ndarray:
        """``e = r − y``, rad."""
        return self.reference - self.actual


@dataclass
class Session:
    """Everything :mod:`exo_ros.bag.report` needs, per joint."""

    joints: dict[str, JointSeries]
    t0: float


def load_session(bag: Bag) -> Session:
    """Read reference, feedback, commands and gain changes from a bag.

    Raises
    ------
    BagReadError
        If the bag has no ``/joint_states`` or no ``/exo/reference``.
    """
    states: dict[str, list[tuple[float, float]]] = defaultdict(list)
    refs: dict[str, list[tuple[float, float]]] = defaultdict(list)
    cmds: dict[str, list[tuple[float, float]]] = defaultdict(list)
    gains: list[tuple[float, str, str]] = []
    for raw, msg in bag.decoded(strict=True):
        topic = raw.topic
        if topic == JOINT_STATES:
            t = _stamp(msg, raw.log_time)
            for n, q in zip(msg.name, msg.position, strict=False):
                states[n].append((t, float(q)))
        elif topic == REFERENCE:
            if not msg.points:
                continue
            t = _stamp(msg, raw.log_time)
            for n, q in zip(msg.joint_names, msg.points[0].positions, strict=False):
                refs[n].append((t, float(q)))
        elif topic.startswith("/exo/") and topic.endswith("/command"):
            t = _stamp(msg, raw.log_time)
            joint = topic.split("/")[2]
            if msg.effort:
                cmds[joint].append((t, float(msg.effort[0])))
        elif topic == PARAMETER_EVENTS:
            # changes only: new_parameters are a node declaring its parameters at start-up
            t = _stamp(msg, raw.log_time)
            for p in msg.changed_parameters:
                if p.name.startswith("gains."):
                    gains.append((t, p.name, _param_text(p.value)))
    if not states:
        raise BagReadError(f"{bag.path}: no {JOINT_STATES} messages: nothing to evaluate")
    if not refs:
        raise BagReadError(f"{bag.path}: no {REFERENCE} messages: no reference to compare with")
    t0 = min(v[0][0] for v in states.values())
    joints: dict[str, JointSeries] = {}
    for name, samples in states.items():
        if name not in refs:
            continue
        ts, ys = _unique_sorted(samples)
        rt, rv = _unique_sorted(refs[name])
        idx = np.searchsorted(rt, ts + 1e-9, side="right") - 1
        keep = idx >= 0  # states before the first reference are not evaluated
        series = JointSeries(name, ts[keep] - t0, ys[keep], rv[idx[keep]])
        if cmds.get(name):
            ct, cv = _unique_sorted(cmds[name])
            series.command_t, series.command = ct - t0, cv
        series.gain_changes = _group_changes(
            [(t - t0, f"{pname.split('.')[-1]}={val}") for t, pname, val in gains
             if pname.startswith(f"gains.{name}.")])
        joints[name] = series
    if not joints:
        raise BagReadError(f"{bag.path}: no joint has both a reference and a feedback")
    return Session(joints, t0)


def _group_changes(changes: list[tuple[float, str]]) -> list[tuple[float, str]]:
    """One entry per change time: the gains set together (one atomic push) in one label."""
    out: dict[float, list[str]] = {}
    for t, label in changes:
        out.setdefault(t, []).append(label)
    return [(t, ", ".join(labels)) for t, labels in sorted(out.items())]


def _param_text(v: Any) -> str:
    for attr in ("double_value", "integer_value", "string_value", "bool_value"):
        val = getattr(v, attr, None)
        if val not in (None, "", 0, 0.0, False):
            return f"{val:g}" if isinstance(val, float) else str(val)
    return str(getattr(v, "double_value", ""))


def joint_metrics(s: JointSeries, settling_band: float = 0.02) -> dict[str, Any]:
    """RMSE, IAE, ME, AE of one joint; overshoot, rise and settling time for a step.

    Every value is the definition of :mod:`exo_sim.metrics` (the tuner's cost kernel uses
    the same ones). Overshoot, rise time (10→90 %) and settling time (band 2 % of the
    step) apply to a step reference only (:func:`exo_sim.metrics.step_instant`: a constant
    reference is a step at the first sample from the initial position, one change of value
    a step at that sample). Otherwise they are ``None`` and ``step_metrics`` says why; a
    trajectory gets the tracking metrics instead (``tracking_overshoot_pct``: excursion
    beyond the reference range, % of it; ``error_settling_time_s``: last exit of |e| from 2 %
    of the range).

    Returns
    -------
    dict
        Keys :data:`METRIC_NAMES` (``None`` where not applicable), ``step_metrics`` (``"step"``
        or ``"not applicable: <reason>"``) and, for a trajectory, the two tracking metrics.
    """
    from exo_sim import metrics as m

    e = s.error
    out: dict[str, Any] = {
        "rmse": float(m.rmse(e)),
        "iae": float(m.iae(s.t, e)) if len(e) > 1 else math.nan,
        "me": float(m.max_error(e)),
        "ae": float(m.mean_abs_error(e)),
    }
    reason = None
    k = m.step_instant(s.reference) if len(e) > 1 else None
    if len(e) < 2:
        reason = "fewer than 2 samples"
    elif k is None:
        reason = m.step_metrics_reason(s.reference)
    else:
        sp = float(s.reference[-1])
        y0 = float(s.actual[k - 1]) if k > 0 else float(s.actual[0])
        if sp == y0:
            reason = "the step is zero (the setpoint is the initial position)"
    if reason is None:
        t = s.t[k:] - s.t[k]
        out["overshoot_pct"] = float(m.overshoot(s.actual[k:], sp, y0))
        out["rise_time_s"] = float(m.rise_time(t, s.actual[k:], sp, y0))
        out["settling_time_s"] = float(m.settling_time(t, s.actual[k:], sp, y0,
                                                       threshold=settling_band))
        out["step_metrics"] = "step"
        return out
    out.update(overshoot_pct=None, rise_time_s=None, settling_time_s=None,
               step_metrics=f"not applicable: {reason}")
    span = float(np.ptp(s.reference)) if len(e) else 0.0
    if len(e) > 1 and span > 0.0:
        out["tracking_overshoot_pct"] = float(m.tracking_overshoot(s.actual, s.reference))
        out["error_settling_time_s"] = float(m.error_settling_time(s.t, e,
                                                                   settling_band * span))
    return out


def session_metrics(session: Session) -> dict[str, dict[str, Any]]:
    """:func:`joint_metrics` for every joint of the session."""
    return {name: joint_metrics(s) for name, s in session.joints.items()}
