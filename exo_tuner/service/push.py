"""The all-or-nothing push of new gains to the PID nodes, over a caller-supplied setter."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from exo_msgs_py.topics import pid_node_name
from exo_tuner.service.problem import gains_to_params


@dataclass(frozen=True)
class PushTarget:
    """One PID node to push to: new and previous parameter values."""

    node: str
    joint: str
    new: dict[str, float]
    old: dict[str, float]


def push_targets(
    joints: Sequence[str], new: Mapping[str, np.ndarray], in_use: Mapping[str, np.ndarray]
) -> list[PushTarget]:
    """One :class:`PushTarget` per tuned joint (its ``pid_<joint>`` node), in ``joints``
    order: the new gains and the gains in use (restored on a failed push)."""
    return [
        PushTarget(pid_node_name(j), j, gains_to_params(j, new[j]), gains_to_params(j, in_use[j]))
        for j in joints
    ]


@dataclass
class PushReport:
    """What :func:`push_all_or_nothing` did."""

    ok: bool = False
    changed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    restored: list[str] = field(default_factory=list)
    restore_failed: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(
            attempted=True,
            ok=self.ok,
            changed=list(self.changed),
            failed=dict(self.failed),
            restored=list(self.restored),
            restore_failed=dict(self.restore_failed),
        )

    def describe(self) -> str:
        """One sentence for the response."""
        if self.ok:
            return f"pushed to {', '.join(self.changed)}"
        parts = [f"push failed at {n}: {why}" for n, why in self.failed.items()]
        if self.restored:
            parts.append(f"restored the previous gains on {', '.join(self.restored)}")
        if self.restore_failed:
            parts.append(
                "could NOT restore "
                + ", ".join(f"{n} ({why})" for n, why in self.restore_failed.items())
            )
        if not self.restored and not self.restore_failed:
            parts.append("no node was changed")
        return "; ".join(parts)


#: ``setter(node, params) -> (accepted, reason)``; raises ``TimeoutError`` if no answer.
Setter = Callable[[str, dict[str, float]], tuple[bool, str]]


def _safe_set(setter: Setter, node: str, params: dict[str, float]) -> tuple[bool, str]:
    """``setter(node, params)``; a timeout or any other error counts as a failure."""
    try:
        return setter(node, params)
    except TimeoutError as exc:
        return False, f"no answer ({exc})"
    except Exception as exc:  # noqa: BLE001 - a failed call must still trigger the restore
        return False, f"{type(exc).__name__}: {exc}"


def push_all_or_nothing(targets: Sequence[PushTarget], setter: Setter) -> PushReport:
    """Push every target in order; on the first rejection or timeout restore the others.

    The node that failed is restored too (a node may have applied some parameters of the
    request, or answered too late), then every node already changed, in reverse order.
    """
    report = PushReport()
    failed: PushTarget | None = None
    for t in targets:
        ok, reason = _safe_set(setter, t.node, t.new)
        if not ok:
            failed = t
            report.failed[t.node] = reason or "rejected"
            break
        report.changed.append(t.node)
    if failed is None:
        report.ok = True
        return report
    changed = [t for t in targets if t.node in report.changed]
    for t in [failed, *reversed(changed)]:
        ok, reason = _safe_set(setter, t.node, t.old)
        if t is failed:
            continue  # best effort: it was never reported as changed
        if ok:
            report.restored.append(t.node)
        else:
            report.restore_failed[t.node] = reason or "rejected"
    return report
