"""Common plant interface: limits, RK4 stepping with ZOH input, linearisation.

A plant is a flat float64 parameter vector plus two lane-batched numba kernels,
``deriv_kernel(x, u, p, out)`` and ``output_kernel(x, p, y)`` (joint positions), with
``x`` (n_states, W), ``u`` (n_joints, W), ``y`` (n_joints, W). :class:`Plant` wraps them
for one state at a time (W = 1); ``exo_sim.closed_loop`` calls the same kernels for many
candidates at once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from exo_sim import _kernels as K
from exo_sim.errors import ConfigError, check_range, check_shape

#: Complex-step size used by :meth:`Plant.linearise` (exact to rounding for analytic laws).
COMPLEX_STEP = 1e-30


@dataclass(frozen=True)
class JointLimits:
    """Limits of one joint.

    Attributes
    ----------
    name : joint name.
    q_min, q_max : range of motion (rad).
    v_max : speed limit (rad/s).
    u_max : |input| limit (V, or the RAX-1 linear input units).
    tau_max : |joint torque| limit (N·m); ``inf`` where not modelled.
    """

    name: str
    q_min: float
    q_max: float
    v_max: float
    u_max: float
    tau_max: float


class Plant:
    """Base class of every plant (see ``docs/architecture.md``).

    Subclasses set ``name``, ``joint_names``, ``n_states``, ``limits``, ``params``,
    ``substeps``, ``deriv_kernel`` and ``output_kernel``, and implement :meth:`efforts`,
    :meth:`equilibrium_state` and :meth:`energy`.
    """

    name: str = "plant"
    joint_names: tuple[str, ...] = ()
    n_states: int = 0
    limits: tuple[JointLimits, ...] = ()
    params: np.ndarray
    substeps: int = 1
    kind: int = -1
    deriv_kernel: Callable
    output_kernel: Callable
    #: indices of joint positions / velocities in the state (mechanical plants)
    q_index: np.ndarray
    dq_index: np.ndarray

    # ------------------------------------------------------------------ sizes and limits
    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def u_max(self) -> np.ndarray:
        """(n_joints,) input limits."""
        return np.array([lim.u_max for lim in self.limits])

    def _check_x(self, x) -> np.ndarray:
        return check_shape(f"{self.name}.state", x, (self.n_states,))

    def _check_u(self, u) -> np.ndarray:
        return check_shape(f"{self.name}.input", u, (self.n_joints,))

    # ------------------------------------------------------------------ dynamics
    def initial_state(self, q=None, dq=None) -> np.ndarray:
        """State with joint positions ``q`` (rad) and velocities ``dq`` (rad/s), zero currents."""
        x = np.zeros(self.n_states)
        if q is not None:
            x[self.q_index] = check_shape(f"{self.name}.q", q, (self.n_joints,))
        if dq is not None:
            x[self.dq_index] = check_shape(f"{self.name}.dq", dq, (self.n_joints,))
        return x

    def deriv(self, x, u) -> np.ndarray:
        """``ẋ = f(x, u)`` (n_states,); ``u`` is used as given (not saturated)."""
        x = np.asarray(x)
        u = np.asarray(u)
        dtype = np.result_type(x, u, float)
        out = np.empty((self.n_states, 1), dtype=dtype)
        self.deriv_kernel(
            np.ascontiguousarray(x, dtype=dtype).reshape(-1, 1),
            np.ascontiguousarray(u, dtype=dtype).reshape(-1, 1),
            self.params,
            out,
        )
        return out[:, 0]

    def saturate_input(self, u) -> np.ndarray:
        """Clip ``u`` to ``±u_max`` per joint."""
        u = self._check_u(u)
        return np.clip(u, -self.u_max, self.u_max)

    def step(self, x, u, dt: float) -> np.ndarray:
        """State after one control period ``dt`` (s): RK4, ``substeps`` sub-steps, ZOH ``u``.

        ``u`` is saturated to ``±u_max`` first (same kernel as the batched closed loop).
        Returns a new array.
        """
        x = self._check_x(x)
        dt = check_range("dt", dt, 1e-9, 10.0)
        u = self._check_u(u).reshape(-1, 1)
        us = np.empty_like(u)
        K.saturate(u, self.u_max, us)
        xs = x.reshape(-1, 1).copy()
        w = np.empty((5, self.n_states, 1))
        K.rk4_step(self.kind, xs, us, self.params, dt, self.substeps, w[0], w[1], w[2], w[3], w[4])
        return xs[:, 0]

    def stepper(self) -> Callable[[np.ndarray, np.ndarray, float], np.ndarray]:
        """Return a fast :meth:`step`: validated once here, then one jitted call per step.

        ``f(x, u, dt) -> x_next`` runs the very same kernels as :meth:`step`
        (``_kernels.step_once``: ``saturate`` then ``rk4_step``, same arguments), so the
        result is bit-identical; it only skips the per-call argument checks (``x``:
        (n_states,) floats, ``u``: (n_joints,) floats, ``dt`` in (0, 10] s are the caller's
        responsibility). The returned array is new. ``step_once`` is a module-level,
        disk-cached kernel taking the plant's parameters as arguments (a closure over them
        was compiled again in every process). The stepper checks itself against
        :meth:`step` on a test state and falls back to :meth:`step` if they differ.
        """
        return _make_stepper(self)

    def positions(self, x) -> np.ndarray:
        """(n_joints,) joint positions (rad; LTI plants: the output ``C x``)."""
        x = np.asarray(x)
        dtype = x.dtype if np.iscomplexobj(x) else float
        y = np.empty((self.n_joints, 1), dtype=dtype)
        self.output_kernel(np.ascontiguousarray(x, dtype=dtype).reshape(-1, 1), self.params, y)
        return y[:, 0]

    def velocities(self, x) -> np.ndarray:
        """(n_joints,) joint velocities (rad/s)."""
        return np.asarray(x, dtype=float)[self.dq_index].copy()

    def efforts(self, x, u) -> np.ndarray:  # pragma: no cover - abstract
        """(n_joints,) joint torques (N·m)."""
        raise NotImplementedError

    def equilibrium_state(self, q) -> np.ndarray:  # pragma: no cover - abstract
        """State at rest at ``q`` under :meth:`equilibrium_input` (currents holding gravity)."""
        raise NotImplementedError

    def equilibrium_input(self, q) -> np.ndarray:
        """Input that holds the plant at rest at joint positions ``q`` (gravity holding)."""
        x = self.equilibrium_state(q)
        return self._equilibrium_input_of_state(x)

    def _equilibrium_input_of_state(self, x) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def end_stop_limits(self) -> np.ndarray:
        """(n_joints, 2) ``[[lo, hi]]`` of the mechanical end stops, rad; ±inf: none (this
        base plant and the LTI plants have none)."""
        return np.tile([-np.inf, np.inf], (self.n_joints, 1))

    def energy(self, x) -> float:  # pragma: no cover - abstract
        """Kinetic + potential energy of the links (J)."""
        raise NotImplementedError

    def check_state(self, x) -> np.ndarray:
        """Validate a state vector (finite, right length) and return it."""
        return self._check_x(x)

    # ------------------------------------------------------------------ linearisation
    def linearise(self, x0, u0) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Jacobians ``(A, B, C, D)`` of ``ẋ = f(x, u)``, ``y = positions(x)`` at ``(x0, u0)``.

        Computed by complex-step differentiation of the same numba kernels that integrate the
        plant (exact to rounding; the torque clip has zero slope when saturated). ``D = 0``.
        The result can be passed to ``control.ss(A, B, C, D)``.
        """
        x0 = self._check_x(x0).astype(complex)
        u0 = self._check_u(u0).astype(complex)
        n, m = self.n_states, self.n_joints
        A = np.empty((n, n))
        B = np.empty((n, m))
        C = np.empty((m, n))
        h = COMPLEX_STEP
        for j in range(n):
            xp = x0.copy()
            xp[j] += 1j * h
            A[:, j] = self.deriv(xp, u0).imag / h
            C[:, j] = self.positions(xp).imag / h
        for j in range(m):
            up = u0.copy()
            up[j] += 1j * h
            B[:, j] = self.deriv(x0, up).imag / h
        return A, B, C, np.zeros((m, m))

    def __repr__(self) -> str:
        return f"{type(self).__name__}(joints={self.joint_names}, substeps={self.substeps})"


def check_substeps(value) -> int:
    """Validate an RK4 sub-step count (integer in [1, 1000])."""
    v = check_range("substeps", value, 1, 1000)
    if int(v) != v:
        raise ConfigError("substeps", f"= {value} must be an integer in [1, 1000]")
    return int(v)


def _make_stepper(plant: Plant):
    kind = int(plant.kind)
    params = np.ascontiguousarray(plant.params, dtype=float)
    substeps = int(plant.substeps)
    u_max = np.ascontiguousarray(plant.u_max, dtype=float)
    n, m = int(plant.n_states), int(plant.n_joints)
    _step = K.step_once  # module level, cache=True: loaded from disk, not compiled per process
    ndarray, f64 = np.ndarray, np.float64

    def step(x, u, dt):
        if type(x) is not ndarray or x.dtype != f64:
            x = np.asarray(x, dtype=float)
        if type(u) is not ndarray or u.dtype != f64:
            u = np.asarray(u, dtype=float)
        return _step(kind, x.reshape(-1), u.reshape(-1), u_max, params, float(dt), substeps)

    rng = np.random.default_rng(0)
    x0 = np.asarray(plant.initial_state(), dtype=float) + 1e-3 * rng.standard_normal(n)
    u0 = 2.0 * rng.standard_normal(m)
    try:
        same = all(
            np.array_equal(step(x0, u * u0, 1e-3), plant.step(x0, u * u0, 1e-3))
            for u in (1.0, 10.0)
        )
    except Exception:  # noqa: BLE001 - any kernel signature change: use plant.step
        same = False
    return step if same else plant.step
