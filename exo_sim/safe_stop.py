"""Active safe stop: the plant input while the graph is in ESTOP (docs/safety.md).

Two laws, chosen by the ``safety_supervisor`` parameter ``safety.safe_stop``:

``short``
    Zero input. The simulated motors are voltage driven, so zero volts across the armature
    *is* a short circuit: the back-EMF drives a current that brakes the joint
    (dynamic braking; joint damping ``N² Kτ Kb / R``). The LLE and the RAX-1 nonlinear
    plants brake this way; the RAX-1 linear model (eq. 9) has no motor and coasts.
``damping`` (default)
    A damping law on the measured joint velocity, ``u_j = −clip(K_j q̇_j, ±u_max_j)``: full
    reverse supply while the joint moves fast, a linear damper near rest. It also brakes a
    model without back-EMF (eq. 9). ``K_j`` comes from the plant's sampled dynamics
    (:func:`damping_gains`), so that the braking loop is stable at the control rate.

The laws are pure functions of the measured velocities; :class:`SafeStop` holds one
plant's gains and limits. End stops (``docs/models.md``) bound the position in either mode.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError, check_choice, check_range
from exo_sim.safety import SafetyState

SAFE_STOP_MODES = ("short", "damping")
DEFAULT_SAFE_STOP = "damping"
#: Target contraction per control period of the sampled braking loop (0 = dead beat).
DEFAULT_POLE = 0.5


def damping_input(
    dq: Sequence[float], gains: Sequence[float], limits: Sequence[float]
) -> list[float]:
    """The damping law ``u_j = −clip(K_j q̇_j, −u_max_j, u_max_j)`` (plain floats).

    Parameters
    ----------
    dq : joint velocities, rad/s.
    gains : ``K_j``, input units per rad/s (V·s/rad).
    limits : ``u_max_j``, input units (V).
    """
    out = []
    for v, k, lim in zip(dq, gains, limits, strict=True):
        u = -k * v
        out.append(lim if u > lim else -lim if u < -lim else u)
    return out


def _zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import expm

    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A * dt, B * dt
    E = expm(M)
    return E[:n, :n], E[:n, n:]


def _velocity_map(plant) -> np.ndarray:
    """(n_joints, n_states) ``dq = Cv x`` (velocities are linear in the state)."""
    n = plant.n_states
    base = np.asarray(plant.velocities(np.zeros(n)), dtype=float)
    return np.column_stack([np.asarray(plant.velocities(e), dtype=float) - base for e in np.eye(n)])


def braking_loop_radius(plant, gains, dt: float, q0) -> float:
    """Spectral radius of the sampled braking loop linearised at rest at ``q0`` (< 1: stable).

    ``x+ = (Ad − Bd K Cv) x`` with the plant's ZOH discretisation at ``dt`` and
    ``u = −K q̇`` unsaturated. Eigenvalues at exactly 1 (within 1e-7) are left out: the
    positions of joints without stiffness, which a damper cannot and need not move.
    """
    from exo_sim import robustness

    A, B, _ = robustness.linearise_at(plant, np.asarray(q0, dtype=float))
    Ad, Bd = _zoh(A, B, dt)
    Acl = Ad - Bd @ np.diag(np.asarray(gains, dtype=float)) @ _velocity_map(plant)
    lam = np.linalg.eigvals(Acl)
    lam = lam[np.abs(lam - 1.0) > 1e-7]
    return float(np.max(np.abs(lam))) if lam.size else 0.0


def damping_gains(plant, dt: float, pole: float = DEFAULT_POLE) -> np.ndarray:
    """Per-joint gains ``K_j`` of the damping law for ``plant`` sampled at ``dt`` (s).

    ``K_j = (1 − pole) / g_j``, with ``g_j`` the velocity of joint ``j`` one period after a
    unit input step from rest (ZOH, linearised at the middle of the ROM): alone, each joint's
    velocity would then shrink by ``pole`` per period. The gains are halved until the coupled
    sampled loop is stable (:func:`braking_loop_radius` < 1) at the middle of the ROM, at the
    rest nearest 0 and at both ends of every joint's ROM; where gravity alone makes a rest
    unstable (a leg above horizontal: no damper holds it), braking must not make it worse.
    """
    check_range("safe_stop.pole", pole, 0.0, 0.95)
    check_range("dt", dt, 1e-6, 1.0)
    from exo_sim import robustness

    mid = np.array([0.5 * (lim.q_min + lim.q_max) for lim in plant.limits])
    A, B, _ = robustness.linearise_at(plant, mid)
    _, Bd = _zoh(A, B, dt)
    g = np.diag(_velocity_map(plant) @ Bd)
    if np.any(g <= 0.0):
        raise ConfigError(
            "safety.safe_stop",
            f"= 'damping' needs every joint's velocity to "
            f"follow its input; one-step gains {g.tolist()}",
        )
    gains = (1.0 - pole) / g
    # the middle, the rest nearest 0, and both ends of every joint's ROM; where gravity makes
    # the rest unstable (a leg above horizontal), braking must not make it worse
    rest = np.array([min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits])
    points = [mid, rest]
    for j, lim in enumerate(plant.limits):
        for q in (lim.q_min, lim.q_max):
            p = mid.copy()
            p[j] = q
            points.append(p)
    zero = np.zeros(plant.n_joints)
    bounds = [max(1.0 - 1e-9, braking_loop_radius(plant, zero, dt, p)) for p in points]
    for _ in range(20):
        if all(
            braking_loop_radius(plant, gains, dt, p) < b
            for p, b in zip(points, bounds, strict=True)
        ):
            return gains
        gains = 0.5 * gains
    raise ConfigError(
        "safety.safe_stop",
        f"= 'damping': no stable braking gains found for {plant.name} at dt = {dt:g} s",
    )


@dataclass(frozen=True)
class SafeStop:
    """The ESTOP input law of one plant.

    Attributes
    ----------
    mode : ``'short'`` or ``'damping'`` (:data:`SAFE_STOP_MODES`).
    gains : per-joint ``K_j`` of the damping law, input units per rad/s.
    limits : per-joint ``u_max_j``, input units.
    """

    mode: str
    gains: tuple[float, ...]
    limits: tuple[float, ...]

    def __post_init__(self) -> None:
        check_choice("safety.safe_stop", self.mode, SAFE_STOP_MODES)
        if len(self.gains) != len(self.limits):
            raise ConfigError(
                "safe_stop.gains", f"has {len(self.gains)} values, expected {len(self.limits)}"
            )

    @classmethod
    def for_plant(
        cls, plant, dt: float, mode: str = DEFAULT_SAFE_STOP, pole: float = DEFAULT_POLE
    ) -> SafeStop:
        """The law for ``plant`` at control period ``dt`` (s)."""
        check_choice("safety.safe_stop", mode, SAFE_STOP_MODES)
        limits = tuple(float(lim.u_max) for lim in plant.limits)
        if mode == "short":
            return cls(mode, tuple(0.0 for _ in limits), limits)
        gains = damping_gains(plant, dt, pole)
        return cls(mode, tuple(float(k) for k in gains), limits)

    def input(self, dq: Sequence[float]) -> np.ndarray:
        """The plant input for measured joint velocities ``dq`` (rad/s)."""
        return np.array(self.values(dq), dtype=float)

    def values(self, dq: Sequence[float]) -> list[float]:
        """:meth:`input` as a list of floats."""
        if self.mode == "short":
            return [0.0] * len(self.limits)
        return damping_input(dq, self.gains, self.limits)


def supervised_input(
    supervisor, safe_stop: SafeStop, t: float, q, dq, u, now: float | None = None
) -> np.ndarray:
    """The plant node's input for one step: the supervisor's checks, then the safe stop.

    ``supervisor.filter_input`` (``exo_sim.safety.PlantSupervisor``: limits, watchdogs,
    e-stop state, ramp-in) and, while the state is ESTOP, ``safe_stop.input(dq)`` instead
    of the commands. ``plant_sim`` and the offline worst-case tests call this one function.
    """
    return np.array(
        supervised_values(supervisor, safe_stop, t, q, dq, np.asarray(u, dtype=float).tolist(), now)
    )


def supervised_values(
    supervisor, safe_stop: SafeStop, t: float, q, dq, u: list, now: float | None = None
) -> list:
    """:func:`supervised_input` on plain float lists (``u``: list; returns a new list)."""
    out = supervisor.filter_values(t, q, dq, u, now)
    if supervisor.state is SafetyState.ESTOP:
        out = safe_stop.values(dq)
    return out
