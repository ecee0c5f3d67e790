"""Generic LTI plant ``ẋ = A x + B u``, ``y = C x`` (SISO or decoupled MIMO).

Used by the RAX-1 linearised model (eq. 9) and by tests on textbook plants such as
``1/(s+1)^3`` (Ziegler-Nichols). The outputs ``y`` play the role of the joint positions;
the inputs are the controller outputs (no physical units implied).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.signal

from exo_sim import _kernels as K
from exo_sim import _kernels_lti as KT
from exo_sim.errors import ConfigError, check_finite
from exo_sim.plants.base import JointLimits, Plant, check_substeps


def lti_params(A, B, C) -> np.ndarray:
    """Flat parameter vector ``[n, m, p, A, B, C]`` of ``_kernels_lti``."""
    n, m, p = A.shape[0], B.shape[1], C.shape[0]
    return np.concatenate([[n, m, p], A.ravel(), B.ravel(), C.ravel()]).astype(float)


class LTIPlant(Plant):
    """Strictly proper LTI plant with one input per output ("joint").

    Parameters
    ----------
    A, B, C : (n, n), (n, m), (m, n) matrices; D must be zero (a PID around a plant with
        direct feed-through would form an algebraic loop).
    D : optional, must be all zeros.
    joint_names : names of the m outputs (default ``y0, y1, …``).
    u_max : |u| limit per input (scalar or (m,)); default inf (no saturation).
    limits : optional JointLimits per output (overrides ``u_max``).
    substeps : RK4 sub-steps per control step (default 1).
    name : plant name.
    """

    kind = K.KIND_LTI
    deriv_kernel = staticmethod(KT.lti_deriv)
    output_kernel = staticmethod(KT.lti_output)

    def __init__(
        self,
        A,
        B,
        C,
        D=None,
        *,
        joint_names: Sequence[str] | None = None,
        u_max=np.inf,
        limits: Sequence[JointLimits] | None = None,
        substeps: int = 1,
        name: str = "lti",
    ) -> None:
        A = np.atleast_2d(np.asarray(check_finite("A", A), dtype=float))
        B = np.atleast_2d(np.asarray(check_finite("B", B), dtype=float))
        C = np.atleast_2d(np.asarray(check_finite("C", C), dtype=float))
        n = A.shape[0]
        if A.shape != (n, n):
            raise ConfigError("A", f"has shape {A.shape}, expected square")
        if B.shape[0] != n:
            raise ConfigError("B", f"has shape {B.shape}, expected ({n}, m)")
        m = B.shape[1]
        if C.shape != (m, n):
            raise ConfigError(
                "C", f"has shape {C.shape}, expected ({m}, {n}): one output per input"
            )
        if D is not None and np.any(np.asarray(D, dtype=float) != 0.0):
            raise ConfigError("D", f"= {np.asarray(D)} must be zero (strictly proper plant)")
        self.A, self.B, self.C = A, B, C
        self.name = name
        self.n_states = n
        self.joint_names = (
            tuple(joint_names) if joint_names is not None else tuple(f"y{j}" for j in range(m))
        )
        if len(self.joint_names) != m:
            raise ConfigError("joint_names", f"has {len(self.joint_names)} names, expected {m}")
        if limits is None:
            um = np.broadcast_to(np.asarray(u_max, dtype=float), (m,))
            limits = tuple(
                JointLimits(nm, -np.inf, np.inf, np.inf, float(um[j]), np.inf)
                for j, nm in enumerate(self.joint_names)
            )
        self.limits = tuple(limits)
        self.params = lti_params(A, B, C)
        self.substeps = check_substeps(substeps)

    @classmethod
    def from_tf(cls, num, den, **kw) -> LTIPlant:
        """SISO plant from a transfer function ``num(s)/den(s)`` (highest power first)."""
        A, B, C, D = scipy.signal.tf2ss(
            np.atleast_1d(num).astype(float), np.atleast_1d(den).astype(float)
        )
        if np.any(np.abs(D) > 0.0):
            raise ConfigError("num", f"= {num} gives a non-strictly-proper plant (D = {D})")
        return cls(A, B, C, **kw)

    # -------------------------------------------------------------- interface
    def initial_state(self, q=None, dq=None) -> np.ndarray:
        """Least-norm state with outputs ``q`` and output rates ``dq`` (``C x``, ``C A x``)."""
        m = self.n_joints
        q = np.zeros(m) if q is None else np.asarray(q, dtype=float).reshape(m)
        dq = np.zeros(m) if dq is None else np.asarray(dq, dtype=float).reshape(m)
        if not np.any(q) and not np.any(dq):
            return np.zeros(self.n_states)
        M = np.vstack([self.C, self.C @ self.A])
        return np.linalg.lstsq(M, np.concatenate([q, dq]), rcond=None)[0]

    def velocities(self, x) -> np.ndarray:
        """Output rates ``C A x`` (exact when ``C B = 0``, true for eq. 9 and 1/(s+1)^3)."""
        return self.C @ (self.A @ np.asarray(x, dtype=float))

    def efforts(self, x, u) -> np.ndarray:
        """The (saturated) input ``u`` itself: LTI plants model no torque."""
        return self.saturate_input(u)

    def _equilibrium(self, q) -> tuple[np.ndarray, np.ndarray]:
        n, m = self.n_states, self.n_joints
        q = np.asarray(check_finite(f"{self.name}.q", q), dtype=float).reshape(m)
        M = np.block([[self.A, self.B], [self.C, np.zeros((m, m))]])
        sol = np.linalg.lstsq(M, np.concatenate([np.zeros(n), q]), rcond=None)[0]
        return sol[:n], sol[n:]

    def equilibrium_state(self, q) -> np.ndarray:
        """State at rest with outputs ``q`` (least squares of ``A x + B u = 0, C x = q``)."""
        return self._equilibrium(q)[0]

    def equilibrium_input(self, q) -> np.ndarray:
        return self._equilibrium(q)[1]

    def energy(self, x) -> float:
        """Not defined for a generic LTI plant: returns NaN."""
        return float("nan")

    def linearise(self, x0=None, u0=None):
        """``(A, B, C, D)`` (the plant is already linear; the arguments are ignored)."""
        m = self.n_joints
        return self.A.copy(), self.B.copy(), self.C.copy(), np.zeros((m, m))
