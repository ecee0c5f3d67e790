"""Robustness of a PID loop: maximum sensitivity Ms and closed-loop stability.

The plant is linearised about the operating point ``q0`` (at rest, gravity held by
``plant.equilibrium_input(q0)``). Each joint's controller is the continuous feedback part of
the 2-DOF PID (setpoint weights b, c do not enter the loop)::

    C(s) = Kp + Ki/s + Kd·N·s/(s + N)

realised as ``ż1 = e``, ``ż2 = −N z2 + e``, ``u = (Kp + Kd N) e + Ki z1 − Kd N² z2``.

* Closed-loop stability: every eigenvalue of the linearised closed loop (all joints closed)
  has a negative real part.
* Ms of joint k (``000_…`` eq. 22): ``max_ω |1/(1 + C_k(jω) P_k(jω))|``, where ``P_k`` is
  the SISO plant from u_k to y_k with the other joints closed by their own controllers (the
  leg's other joint, for the LLE). Ms is ``inf`` when the closed loop is unstable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from exo_sim.errors import ConfigError, check_finite
from exo_sim.pid import G_KD, G_KI, G_KP, G_N, validate_gains
from exo_sim.plants.base import Plant

#: Default frequency grid (rad/s) for Ms, refined around the peak.
OMEGA_MIN, OMEGA_MAX, N_OMEGA = 1e-3, 1e5, 1500
#: An eigenvalue with real part above −STABILITY_TOL·max(1, |λ|) counts as unstable.
STABILITY_TOL = 1e-9


def pid_state_space(g) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """Minimal ``(Ac, Bc, Cc, Dc)`` of ``C(s) = Kp + Ki/s + Kd N s/(s+N)`` (input e, output u).

    The integrator state exists only if Ki ≠ 0 and the filter state only if Kd ≠ 0 (an
    unused state would add an uncontrollable pole at 0 or −N to the closed loop).
    """
    kp, ki, kd, n = g[G_KP], g[G_KI], g[G_KD], g[G_N]
    poles, outs = [], []
    if ki != 0.0:
        poles.append(0.0)
        outs.append(ki)
    if kd != 0.0:
        poles.append(-n)
        outs.append(-kd * n * n)
    k = len(poles)
    return np.diag(poles).reshape(k, k), np.ones(k), np.array(outs), kp + kd * n


def pid_frequency_response(g, omega) -> np.ndarray:
    """``C(jω)`` of the feedback part for gains ``g`` = [Kp, Ki, Kd, b, c, N]."""
    s = 1j * np.asarray(omega, dtype=float)
    return g[G_KP] + g[G_KI] / s + g[G_KD] * g[G_N] * s / (s + g[G_N])


def _joint_index(plant: Plant, joint) -> int:
    if isinstance(joint, str):
        if joint not in plant.joint_names:
            raise ConfigError("joint", f"= {joint!r} is not one of {', '.join(plant.joint_names)}")
        return plant.joint_names.index(joint)
    j = int(joint)
    if not 0 <= j < plant.n_joints:
        raise ConfigError("joint",
                          f"= {joint} is outside the allowed range [0, {plant.n_joints - 1}]")
    return j


def linearise_at(plant: Plant, q0=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(A, B, C)`` of the plant at rest at ``q0`` (default: all joints at 0)."""
    q0 = np.zeros(plant.n_joints) if q0 is None else np.asarray(check_finite("q0", q0), float)
    if q0.shape != (plant.n_joints,):
        raise ConfigError("q0", f"has shape {q0.shape}, expected ({plant.n_joints},)")
    x0 = plant.equilibrium_state(q0)
    u0 = plant.equilibrium_input(q0)
    A, B, C, _ = plant.linearise(x0, u0)
    return A, B, C


def _close(A, B, C, gains, closed: list[int]):
    """Plant with the joints in ``closed`` under their PIDs (r = 0); states [x, z_closed]."""
    n = A.shape[0]
    parts = [pid_state_space(gains[j]) for j in closed]
    nz = sum(p[0].shape[0] for p in parts)
    Acl = np.zeros((n + nz, n + nz))
    Acl[:n, :n] = A
    start = n
    for (ac, bc, cc, dc), j in zip(parts, closed, strict=True):
        zs = slice(start, start + ac.shape[0])
        start += ac.shape[0]
        # u_j = cc·z − dc·y_j,  y_j = C[j] x;   ż = ac z − bc y_j
        Acl[:n, :n] -= dc * np.outer(B[:, j], C[j])
        Acl[:n, zs] += np.outer(B[:, j], cc)
        Acl[zs, :n] = -np.outer(bc, C[j])
        Acl[zs, zs] = ac
    return Acl


@dataclass(frozen=True)
class LoopTransfer:
    """Loop of joint ``joint`` opened at its input, other joints closed.

    ``A, B, C`` realise ``P_k(s)`` (u_k → y_k); ``gains`` are joint k's PID gains.
    ``L(jω) = C_k(jω) P_k(jω)``.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    gains: np.ndarray
    joint: int

    def plant_response(self, omega) -> np.ndarray:
        """``P_k(jω)``."""
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        n = self.A.shape[0]
        M = 1j * omega[:, None, None] * np.eye(n)[None] - self.A[None]
        sol = np.linalg.solve(M, np.broadcast_to(self.B, (omega.size, n))[..., None])[..., 0]
        return sol @ self.C

    def loop_response(self, omega) -> np.ndarray:
        """``L(jω) = C_k(jω) P_k(jω)``."""
        return pid_frequency_response(self.gains, omega) * self.plant_response(omega)

    def sensitivity(self, omega) -> np.ndarray:
        """``|S(jω)| = |1/(1 + L(jω))|``."""
        return np.abs(1.0 / (1.0 + self.loop_response(omega)))

    def as_control(self):
        """``(P, C)`` as python-control ``StateSpace`` and ``TransferFunction``."""
        import control

        from exo_sim.pid import PIDGains

        P = control.ss(self.A, self.B[:, None], self.C[None, :], 0.0)
        return P, PIDGains(*self.gains).transfer_function()


def _gains_batch(plant: Plant, gains) -> tuple[np.ndarray, bool]:
    g = np.asarray(check_finite("gains", gains), dtype=float)
    single = g.ndim == 2
    if single:
        g = g[None]
    if g.ndim != 3 or g.shape[1:] != (plant.n_joints, 6):
        raise ConfigError("gains", f"has shape {g.shape}, expected (n_cand, {plant.n_joints}, 6)")
    for c in range(min(g.shape[0], 64)):
        for j, nm in enumerate(plant.joint_names):
            validate_gains(g[c, j], nm)
    return g, single


def loop_transfer(plant: Plant, joint, gains_all, q0=None, *, linear=None) -> LoopTransfer:
    """The loop of ``joint`` about ``q0``, opened at its input, other joints closed.

    ``gains_all`` is (n_joints, 6); ``linear`` may pass a precomputed ``linearise_at``.
    """
    k = _joint_index(plant, joint)
    g = _gains_batch(plant, gains_all)[0][0]
    A, B, C = linearise_at(plant, q0) if linear is None else linear
    others = [j for j in range(plant.n_joints) if j != k]
    Acl = _close(A, B, C, g, others)
    n_extra = Acl.shape[0] - A.shape[0]
    Bk = np.concatenate([B[:, k], np.zeros(n_extra)])
    Ck = np.concatenate([C[k], np.zeros(n_extra)])
    return LoopTransfer(Acl, Bk, Ck, g[k].copy(), k)


def closed_loop_poles(plant: Plant, gains, q0=None, *, linear=None) -> np.ndarray:
    """Eigenvalues of the linearised closed loop: an array for one gain set, a list of arrays
    for a batch (the number of controller states depends on which gains are zero)."""
    g, single = _gains_batch(plant, gains)
    A, B, C = linearise_at(plant, q0) if linear is None else linear
    poles = [np.linalg.eigvals(_close(A, B, C, gc, list(range(plant.n_joints)))) for gc in g]
    return poles[0] if single else poles


def _stable(poles) -> np.ndarray:
    return np.array([bool(np.all(p.real < -STABILITY_TOL * np.maximum(1.0, np.abs(p))))
                     for p in poles])


def closed_loop_stable(plant: Plant, gains, q0=None, *, linear=None):
    """True where every closed-loop eigenvalue has a negative real part; (n_cand,) or bool."""
    g, single = _gains_batch(plant, gains)
    ok = _stable(closed_loop_poles(plant, g, q0, linear=linear))
    return bool(ok[0]) if single else ok


def _peak(loop: LoopTransfer, omega: np.ndarray) -> tuple[float, float]:
    s = loop.sensitivity(omega)
    i = int(np.argmax(s))
    lo, hi = omega[max(i - 1, 0)], omega[min(i + 1, omega.size - 1)]
    best_w, best = omega[i], s[i]
    for _ in range(3):  # refine around the peak
        w = np.geomspace(lo, hi, 41)
        sw = loop.sensitivity(w)
        j = int(np.argmax(sw))
        if sw[j] > best:
            best, best_w = sw[j], w[j]
        lo, hi = w[max(j - 1, 0)], w[min(j + 1, w.size - 1)]
    return float(best), float(best_w)


def sensitivity_peak(plant: Plant, joint, gains, q0=None, *, omega=None,
                     return_frequency: bool = False):
    """Ms of ``joint`` for one gain set (n_joints, 6) or a batch (n_cand, n_joints, 6).

    Returns Ms (float or (n_cand,)); with ``return_frequency`` also the peak frequency
    (rad/s). Ms = inf where the linearised closed loop is unstable.
    """
    g, single = _gains_batch(plant, gains)
    omega = np.geomspace(OMEGA_MIN, OMEGA_MAX, N_OMEGA) if omega is None else np.asarray(omega)
    lin = linearise_at(plant, q0)
    stable = closed_loop_stable(plant, g, linear=lin)
    ms = np.full(g.shape[0], np.inf)
    w_peak = np.full(g.shape[0], np.nan)
    for c in range(g.shape[0]):
        if stable[c]:
            ms[c], w_peak[c] = _peak(loop_transfer(plant, joint, g[c], linear=lin), omega)
    if single:
        return (float(ms[0]), float(w_peak[0])) if return_frequency else float(ms[0])
    return (ms, w_peak) if return_frequency else ms
