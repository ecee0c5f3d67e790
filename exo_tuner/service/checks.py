"""The pre-push checks: the gains may be pushed only if every one passes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from exo_tuner.service.run import TuningOutcome


@dataclass(frozen=True)
class Check:
    """One pre-push check of one joint."""

    check: str  # 'found', 'stable', 'ms', 'better'
    joint: str
    passed: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(check=self.check, joint=self.joint, passed=self.passed, detail=self.detail)


def pre_push_checks(outcome: TuningOutcome, ms_max: float, objective: str) -> list[Check]:
    """The checks that must all pass before any push, for every tuned joint.

    * ``found``: the optimiser found gains with a finite cost;
    * ``stable``: the closed loop with the new gains is stable on the linearised model;
    * ``ms``: ``Ms <= ms_max`` on that loop;
    * ``better``: the new gains' cost is lower than the gains in use on the same objective.
    """
    out: list[Check] = []
    for joint, r in outcome.joints.items():
        if r.gains is None:
            out.append(
                Check("found", joint, False, f"no gains with a finite {objective} ({r.message})")
            )
            continue
        out.append(Check("found", joint, True, f"{r.nit} iterations, {r.nfev} evaluations"))
        m, old = r.metrics, r.metrics_in_use
        stable = m.get("stable")
        if stable is None:
            out.append(
                Check(
                    "stable",
                    joint,
                    False,
                    "cannot verify the linearised loop: " + str(m.get("linearised", "no result")),
                )
            )
        else:
            ok = bool(stable) and not m.get("unstable", False)
            out.append(
                Check(
                    "stable",
                    joint,
                    ok,
                    f"closed loop {'stable' if stable else 'UNSTABLE'} on the "
                    f"linearised model ({m.get('robustness')})"
                    + ("" if not m.get("unstable") else "; the nonlinear simulation diverged"),
                )
            )
        ms = m.get("ms")
        if ms is None or not math.isfinite(ms):
            out.append(Check("ms", joint, False, f"Ms = {ms} (needs a finite Ms <= {ms_max:g})"))
        else:
            out.append(
                Check(
                    "ms",
                    joint,
                    ms <= ms_max,
                    f"Ms = {ms:.4g} {'<=' if ms <= ms_max else '>'} ms_max = {ms_max:g}",
                )
            )
        new_c, old_c = m.get("cost", math.inf), old.get("cost", math.inf)
        better = math.isfinite(new_c) and new_c < old_c
        out.append(
            Check(
                "better",
                joint,
                better,
                f"{objective} new = {new_c:.6g} {'<' if better else '>='} in use = {old_c:.6g}",
            )
        )
    return out


def failed_checks(checks: Sequence[Check]) -> list[Check]:
    """The checks that failed."""
    return [c for c in checks if not c.passed]
