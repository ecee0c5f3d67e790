"""Metrics of a gain set on a tuning problem, and the search's robustness constraint.

:func:`evaluate_gains` gives the costs, step metrics and the linearised loop's stability and
``Ms`` (:mod:`exo_sim.robustness`, the contract's one implementation) that the pre-push checks
read; :func:`constrained_objective` makes those checks a hard constraint of the search.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from exo_sim.errors import ConfigError


def evaluate_gains(
    prob, gains_all: np.ndarray, pid_config=None, x: np.ndarray | None = None
) -> dict[str, Any]:
    """Metrics of a full gain set ``(n_joints, 6)`` on ``prob``'s tuned joint.

    ``cost`` is the objective (the tracking cost alone, no Ms constraint), then ``ise``,
    ``iae``, ``itse``, ``itae``, ``rmse``, ``me``, ``ae``, ``overshoot``, ``rise_time``,
    ``settling_time`` (``None`` unless the reference is a step, with the reason in
    ``step_metrics``), ``u_peak``, ``unstable`` (the simulation diverged). ``pid_config``:
    the controllers' limits (:func:`exo_sim.closed_loop.simulate_costs`; default ± u_max).

    Linearised loop at the problem's operating point (``operating_point``):

    * ``stable`` and ``ms`` (the pre-push checks): :func:`exo_sim.robustness.closed_loop_stable`
      (every controlled joint of the problem's plant closed by ``gains_all``; a joint held by
      zero gains has no controller and stays open) and
      :func:`exo_sim.robustness.sensitivity_peak` (the tuned joint's loop with the other
      joints closed) — the contract's one implementation (``robustness`` names it).
    * ``ms_search``, ``growth_rate``: the problem's
      :meth:`~exo_tuner.problems.TuningProblem.sensitivity_peaks` and
      :meth:`~exo_tuner.problems.TuningProblem.growth_rate` (the same functions of
      :mod:`exo_sim.robustness`, with the other joints at the problem's held gains, which
      differ from ``gains_all`` once another joint has been tuned), when the tuned joint's
      design vector ``x`` is given.
    """
    from exo_sim.closed_loop import simulate_costs

    G = np.asarray(gains_all, dtype=float)
    c = simulate_costs(prob.plant, G[None], prob.r, prob.dt, prob.x0, pid_config=pid_config)
    j = prob.joint_index
    out: dict[str, Any] = {}
    for k, v in c.as_dict().items():
        v = np.asarray(v)
        out[k] = bool(v[0]) if v.ndim == 1 else float(v[0, j])
    out["cost"] = out[prob.objective_name] if not out["unstable"] else math.inf
    # overshoot, rise and settling time are defined for a step only (exo_sim.metrics)
    from exo_sim.metrics import step_instant, step_metrics_reason

    reason = step_metrics_reason(prob.r[:, j])
    if reason is None and step_instant(prob.r[:, j]) != 0:
        reason = "the step is not at t = 0 (the cost kernel measures from t = 0)"
    if reason is not None:
        out.update(
            overshoot=None,
            rise_time=None,
            settling_time=None,
            step_metrics=f"not applicable: {reason}",
        )
    else:
        out["step_metrics"] = "step"
    out.update(stable=None, ms=None, ms_search=None, growth_rate=None)
    notes = []
    if x is not None:
        if not np.allclose(prob.gains(x), G[j], rtol=1e-12, atol=0.0):
            raise ConfigError(
                "x",
                f"= {np.asarray(x).tolist()} does not give the gains of {prob.joint} in gains_all",
            )
        try:
            out["growth_rate"] = float(prob.growth_rate(x))
            out["ms_search"] = float(prob.sensitivity_peaks(np.atleast_2d(x))[0])
        except Exception as exc:  # noqa: BLE001 - reported
            notes.append(f"search loop: {type(exc).__name__}: {exc}")
    q0 = np.asarray(prob.operating_point, dtype=float)
    from exo_sim import robustness  # imported on first use (python-control, scipy)

    try:
        out["stable"] = bool(robustness.closed_loop_stable(prob.plant, G, q0))
        out["ms"] = float(robustness.sensitivity_peak(prob.plant, prob.joint, G, q0))
        out["robustness"] = "exo_sim.robustness (the controlled joints closed)"
    except Exception as exc:  # noqa: BLE001 - reported, and the checks then fail
        notes.append(f"exo_sim.robustness: {type(exc).__name__}: {exc}")
    if notes:
        out["linearised"] = "; ".join(notes)
    return out


def constrained_objective(prob, ms_max: float, joints_checked: Sequence[str]):
    """``prob``'s objective with the pre-push robustness checks as a hard constraint.

    A candidate costs ``inf`` unless the loop linearised at ``prob.operating_point`` with
    the candidate and the held gains is stable and ``Ms <= ms_max`` for every joint of
    ``joints_checked`` (the tuned joint and the joints of the same plant tuned before it),
    computed by :mod:`exo_sim.robustness` exactly as
    :func:`~exo_tuner.service.checks.pre_push_checks` will.
    """
    from exo_sim import robustness

    q0 = np.asarray(prob.operating_point, dtype=float)
    checked = [j for j in joints_checked if j in prob.plant.joint_names]

    def objective(X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        cost = np.array(prob.objective(X), dtype=float)
        ok = np.flatnonzero(np.isfinite(cost))
        if ok.size:
            G = prob.gains_batch(X[ok])
            worst = np.zeros(ok.size)
            for j in checked:  # inf where the linearised closed loop is unstable
                ms = np.atleast_1d(robustness.sensitivity_peak(prob.plant, j, G, q0))
                worst = np.maximum(worst, ms)
            cost[ok[~(worst <= ms_max)]] = np.inf
        return cost

    return objective
