"""What a finished tuning run leads to: cancelled, checks failed, tuned, pushed, push failed.

:func:`conclude_run` is the decision the ``tuner`` node takes after :func:`run_tuning`, as a
plain function of the run and of two callables the node supplies over ROS (is a PID node's
parameter service there; set its parameters).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from exo_tuner.service.checks import failed_checks, pre_push_checks
from exo_tuner.service.problem import PlantInfo
from exo_tuner.service.push import PushReport, Setter, push_all_or_nothing, push_targets
from exo_tuner.service.run import TuningOutcome
from exo_tuner.service.settings import TunerSettings
from exo_tuner.service.summary import build_summary

#: Statuses for which the tune call succeeded (the Trigger response's ``success``).
SUCCESS_STATUSES: tuple[str, ...] = ("pushed", "tuned")


def conclude_run(
    settings: TunerSettings,
    info: PlantInfo,
    outcome: TuningOutcome,
    joints: Sequence[str],
    gains_in_use: Mapping[str, np.ndarray],
    *,
    should_stop: Callable[[], bool],
    available: Callable[[str], bool],
    setter: Setter,
) -> tuple[dict[str, Any], dict[str, np.ndarray] | None]:
    """Check the run's gains and push them all or nothing; return the summary and the gains
    to save with it (None when the run was cancelled).

    In order: a cancelled run (``outcome.cancelled`` or ``should_stop()``) pushes nothing;
    then :func:`pre_push_checks` must all pass; ``settings.push`` false stops there
    (``tuned``); a stop requested meanwhile cancels before the push; every target node must
    be ``available`` (its parameter service is there), else nothing is pushed; then
    :func:`push_all_or_nothing` with ``setter``.
    """
    common: dict[str, Any] = dict(settings=settings, info=info, outcome=outcome)
    if outcome.cancelled or should_stop():
        return build_summary("cancelled", "cancelled by ~/cancel: nothing pushed", **common), None
    checks = pre_push_checks(outcome, settings.ms_max, settings.objective)
    new = {j: r.gains for j, r in outcome.joints.items() if r.gains is not None}
    failed = failed_checks(checks)
    if failed:
        why = "; ".join(f"{c.joint}: {c.check} failed ({c.detail})" for c in failed)
        return build_summary("checks_failed", f"not pushed: {why}", checks=checks, **common), new
    if not settings.push:
        return build_summary(
            "tuned", "every check passed; push = false: nothing pushed", checks=checks, **common
        ), new
    if should_stop():
        return build_summary(
            "cancelled", "cancelled before the push: nothing pushed", checks=checks, **common
        ), new
    targets = push_targets(joints, new, gains_in_use)
    gone = [t.node for t in targets if not available(t.node)]
    if gone:
        report = PushReport(failed={n: "set_parameters service not available" for n in gone})
        return build_summary(
            "push_failed", "not pushed: " + report.describe(), checks=checks, push=report, **common
        ), new
    report = push_all_or_nothing(targets, setter)
    status = "pushed" if report.ok else "push_failed"
    return build_summary(status, report.describe(), checks=checks, push=report, **common), new
