"""Robustness of a PID loop: maximum sensitivity Ms and closed-loop stability.

The plant is linearised about the operating point ``q0`` (at rest, gravity held by
``plant.equilibrium_input(q0)``). Each joint's controller is the continuous feedback part of
the 2-DOF PID (setpoint weights b, c do not enter the loop)::

    C(s) = Kp + Ki/s + Kd·N·s/(s + N)

realised as ``ż1 = e``, ``ż2 = −N z2 + e``, ``u = (Kp + Kd N) e + Ki z1 − Kd N² z2``.

This module is the project's **one** implementation of Ms and of loop stability
(``exo_tuner.problems``, ``exo_sim.safety`` and ``exo_tuner.service`` call it).

* Controlled joints: a joint is closed by its PID unless it has no controller — its gains
  row is ``None``, it is left out by ``controlled``, or Kp = Ki = Kd = 0 (C ≡ 0, the same
  as no controller). An uncontrolled joint's input stays at the operating point (open).
* The loop of a set of channels: the states of the closed loop that are structurally both
  driven by one of the channels' inputs and seen by one of their outputs
  (:func:`structural_channel`, exact block-triangular decoupling, no tolerance). Modes no
  controlled channel drives or sees (e.g. a decoupled, uncontrolled RAX-1 joint's undamped
  modes) belong to no loop and no gain can move them, so they do not count.
* Stability (:func:`closed_loop_stable`, :func:`growth_rate`): every eigenvalue of that
  continuous loop has a negative real part; ``joint=k`` asks for joint k's loop (the other
  joints closed), ``joint=None`` for every controlled joint's loop.
* Ms of joint k (eq. 22, docs/models.md#metrics): ``max_ω |1/(1 + C_k(jω) P_k(jω))|``,
  where ``P_k`` is the SISO plant from u_k to y_k with the other joints closed by their own
  controllers (the leg's other joint, for the LLE). Ms is ``inf`` when joint k's loop is
  unstable.
* The sampled loop (:func:`pid_loop_matrix`, :func:`discrete_growth_rate`): the discrete
  ``exo_sim.pid`` law around the ZOH plant, one joint closed, for the safety layer (it sees
  the small destabilisation by the sampling that the continuous loop does not).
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


def structural_channel(A, b, c) -> np.ndarray:
    """Indices of the states both reachable from the input pattern ``b`` and reaching the
    output pattern ``c`` in the non-zero pattern of ``A`` (exact structural decoupling, no
    tolerances). ``b`` may be (n,) or (n, m) and ``c`` (n,) or (p, n) (several channels).

    The reachable set and the observing set are A-invariant, so the eigenvalues of
    ``A[keep][:, keep]`` are exactly the modes the channels can excite and see.
    """
    A = np.asarray(A)
    n = A.shape[0]
    nz = A != 0.0
    b = np.asarray(b).reshape(n, -1)
    c = np.asarray(c).reshape(-1, n)

    def closure(start, adj):
        seen = set(int(i) for i in np.flatnonzero(start))
        todo = list(seen)
        while todo:
            k = todo.pop()
            for i in np.flatnonzero(adj[:, k]):
                if int(i) not in seen:
                    seen.add(int(i))
                    todo.append(int(i))
        return seen

    reach = closure(np.any(b != 0.0, axis=1), nz)  # k -> i if A[i, k] != 0
    observe = closure(np.any(c != 0.0, axis=0), nz.T)  # i -> k if A[k, i] != 0 (reverse)
    return np.array(sorted(reach & observe), dtype=int)


def _joint_index(plant: Plant, joint) -> int:
    if isinstance(joint, str):
        if joint not in plant.joint_names:
            raise ConfigError("joint", f"= {joint!r} is not one of {', '.join(plant.joint_names)}")
        return plant.joint_names.index(joint)
    j = int(joint)
    if not 0 <= j < plant.n_joints:
        raise ConfigError(
            "joint", f"= {joint} is outside the allowed range [0, {plant.n_joints - 1}]"
        )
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
        from exo_sim.pid import PIDGains, import_control

        control = import_control("LoopTransfer.as_control")

        P = control.ss(self.A, self.B[:, None], self.C[None, :], 0.0)
        return P, PIDGains(*self.gains).transfer_function()


#: Gains of a joint without a controller (C ≡ 0).
NO_CONTROLLER = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 1.0])


def _gains_batch(plant: Plant, gains) -> tuple[np.ndarray, bool]:
    if isinstance(gains, list | tuple) and any(row is None for row in gains):
        gains = [NO_CONTROLLER if row is None else row for row in gains]  # one gain set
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


def _controlled_mask(plant: Plant, controlled) -> np.ndarray:
    """(n_joints,) bool: joints that may have a controller (``None``: all)."""
    if controlled is None:
        return np.ones(plant.n_joints, dtype=bool)
    mask = np.zeros(plant.n_joints, dtype=bool)
    for j in controlled:
        if isinstance(j, bool | np.bool_):
            raise ConfigError("controlled", "must list joint names or indices, not booleans")
        mask[_joint_index(plant, j)] = True
    return mask


def _closed_joints(g_set: np.ndarray, mask: np.ndarray, skip: int | None = None) -> list[int]:
    """Joints closed by their PID: allowed by ``mask`` and with a non-zero controller."""
    return [
        j
        for j in range(g_set.shape[0])
        if j != skip and mask[j] and np.any(g_set[j, [G_KP, G_KI, G_KD]] != 0.0)
    ]


def loop_transfer(
    plant: Plant, joint, gains_all, q0=None, *, linear=None, controlled=None
) -> LoopTransfer:
    """The loop of ``joint`` about ``q0``, opened at its input, the other controlled joints
    closed (a joint without a controller stays open).

    ``gains_all`` is (n_joints, 6) (a row may be ``None``: no controller); ``linear`` may
    pass a precomputed ``linearise_at``; ``controlled`` lists the joints that have a
    controller (default: every joint whose gains are not all zero).
    """
    k = _joint_index(plant, joint)
    g = _gains_batch(plant, gains_all)[0][0]
    A, B, C = linearise_at(plant, q0) if linear is None else linear
    others = _closed_joints(g, _controlled_mask(plant, controlled), skip=k)
    Acl = _close(A, B, C, g, others)
    n_extra = Acl.shape[0] - A.shape[0]
    Bk = np.concatenate([B[:, k], np.zeros(n_extra)])
    Ck = np.concatenate([C[k], np.zeros(n_extra)])
    return LoopTransfer(Acl, Bk, Ck, g[k].copy(), k)


def _loop_matrix(A, B, C, g_set, mask, joint: int | None) -> np.ndarray:
    """Closed loop (controlled joints closed) restricted to the loop of ``joint`` (its
    channel u_k -> y_k) or, for ``None``, of every controlled joint."""
    closed = _closed_joints(g_set, mask)
    Acl = _close(A, B, C, g_set, closed)
    channels = closed if joint is None else [joint]
    if not channels:
        return np.zeros((0, 0))
    extra = Acl.shape[0] - A.shape[0]
    b = np.vstack([B[:, channels], np.zeros((extra, len(channels)))])
    c = np.hstack([C[channels], np.zeros((len(channels), extra))])
    keep = structural_channel(Acl, b, c)
    return Acl[np.ix_(keep, keep)]


def closed_loop_poles(
    plant: Plant, gains, q0=None, *, linear=None, joint=None, controlled=None
) -> np.ndarray | list[np.ndarray]:
    """Eigenvalues of the linearised loop of ``joint`` (default: of every controlled joint):
    an array for one gain set, a list of arrays for a batch (the number of controller states
    depends on which gains are zero)."""
    g, single = _gains_batch(plant, gains)
    A, B, C = linearise_at(plant, q0) if linear is None else linear
    mask = _controlled_mask(plant, controlled)
    k = None if joint is None else _joint_index(plant, joint)
    poles = [np.linalg.eigvals(_loop_matrix(A, B, C, gc, mask, k)) for gc in g]
    return poles[0] if single else poles


def _stable(poles) -> np.ndarray:
    return np.array(
        [bool(np.all(p.real < -STABILITY_TOL * np.maximum(1.0, np.abs(p)))) for p in poles]
    )


def closed_loop_stable(plant: Plant, gains, q0=None, *, linear=None, joint=None, controlled=None):
    """True where every eigenvalue of the loop (:func:`closed_loop_poles`) has a negative
    real part; (n_cand,) or bool."""
    g, single = _gains_batch(plant, gains)
    ok = _stable(closed_loop_poles(plant, g, q0, linear=linear, joint=joint, controlled=controlled))
    return bool(ok[0]) if single else ok


def growth_rate(plant: Plant, gains, q0=None, *, linear=None, joint=None, controlled=None):
    """Largest real part (1/s; < 0 stable) of the loop's eigenvalues
    (:func:`closed_loop_poles`): (n_cand,) or float; −inf for a loop without states."""
    g, single = _gains_batch(plant, gains)
    poles = closed_loop_poles(plant, g, q0, linear=linear, joint=joint, controlled=controlled)
    rate = np.array([float(p.real.max()) if p.size else -np.inf for p in poles])
    return float(rate[0]) if single else rate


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


def sensitivity_peak(
    plant: Plant,
    joint,
    gains,
    q0=None,
    *,
    omega=None,
    return_frequency: bool = False,
    linear=None,
    controlled=None,
):
    """Ms of ``joint`` for one gain set (n_joints, 6) or a batch (n_cand, n_joints, 6).

    Returns Ms (float or (n_cand,)); with ``return_frequency`` also the peak frequency
    (rad/s). Ms = inf where the linearised loop of ``joint`` is unstable.
    """
    g, single = _gains_batch(plant, gains)
    omega = np.geomspace(OMEGA_MIN, OMEGA_MAX, N_OMEGA) if omega is None else np.asarray(omega)
    lin = linearise_at(plant, q0) if linear is None else linear
    stable = closed_loop_stable(plant, g, linear=lin, joint=joint, controlled=controlled)
    ms = np.full(g.shape[0], np.inf)
    w_peak = np.full(g.shape[0], np.nan)
    for c in range(g.shape[0]):
        if stable[c]:
            loop = loop_transfer(plant, joint, g[c], linear=lin, controlled=controlled)
            ms[c], w_peak[c] = _peak(loop, omega)
    if single:
        return (float(ms[0]), float(w_peak[0])) if return_frequency else float(ms[0])
    return (ms, w_peak) if return_frequency else ms


# --------------------------------------------------------------------------- sampled loop
def pid_loop_matrix(A, B, C, joint: int, gains, dt: float) -> np.ndarray:
    """Discrete closed-loop matrix of one joint under the ``exo_sim.pid`` law, r = 0.

    The plant ``dx/dt = A x + B u, y = C x`` is discretised with a zero-order hold over
    ``dt``. Only input/output ``joint`` is closed; the other inputs are held at their
    operating point. The controller is :func:`exo_sim.pid.pid_step` without saturation::

        u_k = -Kp y_k + I_k + D_k
        I_{k+1} = I_k - Ki dt y_k
        D_k = (D_{k-1} - Kd N (y_k - y_{k-1})) / (1 + N dt)

    Returns ``M`` with ``z_{k+1} = M z_k``, ``z = [x, I, D_{k-1}, y_{k-1}]`` (without ``I``
    when ``Ki = 0``).
    """
    from scipy.linalg import expm

    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)[:, [joint]]
    C = np.asarray(C, dtype=float).reshape(-1, A.shape[0])[[joint], :]
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = A
    aug[:n, n:] = B
    e = expm(aug * dt)
    Ad, Bd = e[:n, :n], e[:n, n:]
    kp, ki, kd, _b, _c, nf = (float(v) for v in np.asarray(gains, dtype=float)[:6])
    a = 1.0 / (1.0 + nf * dt)
    # rows: u_k and D_k as functions of z_k
    d_row = np.hstack([-a * kd * nf * C, [[0.0, a, a * kd * nf]]])
    u_row = np.hstack([-kp * C, [[1.0, 0.0, 0.0]]]) + d_row
    M = np.zeros((n + 3, n + 3))
    M[:n, :] = np.hstack([Ad, np.zeros((n, 3))]) + Bd @ u_row
    M[n, :] = np.hstack([-ki * dt * C, [[1.0, 0.0, 0.0]]])
    M[n + 1, :] = d_row
    M[n + 2, :n] = C
    if ki == 0.0:  # the integrator is then a constant, decoupled mode (eigenvalue 1): drop it
        keep = [i for i in range(n + 3) if i != n]
        M = M[np.ix_(keep, keep)]
    return M


def discrete_growth_rate(A, B, C, joint: int, gains, dt: float) -> float:
    """``ln(rho) / dt`` (1/s; < 0 stable) of the sampled loop of ``joint``
    (:func:`pid_loop_matrix`), restricted to the plant states of its channel
    (:func:`structural_channel`: a decoupled, open joint's modes are no part of the loop).

    A growth rate of ``s`` multiplies the amplitude of the slowest mode by ``e^s`` per second.
    """
    A = np.atleast_2d(np.asarray(A, dtype=float))
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    C = np.asarray(C, dtype=float).reshape(-1, A.shape[0])
    keep = structural_channel(A, B[:, joint], C[joint])
    M = pid_loop_matrix(
        A[np.ix_(keep, keep)], B[keep][:, [joint]], C[[joint]][:, keep], 0, gains, dt
    )
    rho = float(np.max(np.abs(np.linalg.eigvals(M))))
    return float(np.log(max(rho, 1e-300)) / dt)
