"""Numba kernels of the RAX-1 nonlinear shoulder model, ``000_…`` eqs. 2–8 and Table 2.

State ``x = [q1, q2, dq1, dq2, i1, i2]`` (rad, rad/s, A); input ``u = [U1, U2]`` (V);
lane-batched arrays (6, W), (2, W) as in ``_kernels``.
``j1`` is internal/external rotation, ``j2`` extension/flexion (angle from the arm hanging
down).

Rigid body (eq. 3 taken as printed, plus the rotor inertia reflected through the gear)::

    d11 = m1 ac1² + m2 (a1² + ac2² + d1² + 2 a1 ac2 c2 − 2 ac2 d1 s2) + I1 + I2 + Jm N1²
    d12 = m2 (a1 ac2 c2 − d1 ac2 s2 + ac2²)
    d22 = m2 ac2² + I2 + Jm N2²
    h   = ½ ∂d11/∂q2 = −m2 ac2 (a1 s2 + d1 c2)                      (eq. 4)
    d11 q̈1 + d12 q̈2 + h (2 q̇1 q̇2 + q̇2²) + φ1 + Bm N1² q̇1 = τ1     (eq. 7)
    d12 q̈1 + d22 q̈2 − h q̇1²             + φ2 + Bm N2² q̇2 = τ2

Assumption on gravity (the paper does not give it): the j1 axis is vertical, so gravity does
no work on j1 (φ1 = 0, as eq. 9's G1 has no stiffness) and P = m2 g ac2 (1 − cos q2),
φ2 = m2 g ac2 sin q2.

Motor per joint (EC-90 flat + harmonic drive, efficiency 1)::

    L di/dt = U − R i − Kb N q̇,      τ = clip(N Kτ i, ±tau_max)

Mechanical end stops (``_kernels_contact``): ``τ_stop`` is added to ``τ`` of a joint outside
its stops ``[lo, hi]``; inside (and with ``k_stop = c_stop = 0``) nothing is added.

Flat parameter vector (indices ``P_*``)::

    a1 a2 d1 m1 m2 ac1 ac2 I1 I2 g Kt R L Kb Jm Bm N1 N2 tau_max1 tau_max2
    j1_stop_lo j1_stop_hi j2_stop_lo j2_stop_hi k_stop c_stop
"""

from __future__ import annotations

from numba import njit

from exo_sim._kernels_contact import end_stop_energy, end_stop_torque
from exo_sim._kernels_math import FASTMATH, clip_sym, sincos

(P_A1, P_A2, P_D1, P_M1, P_M2, P_AC1, P_AC2, P_I1, P_I2, P_G) = range(10)
(P_KT, P_R, P_L, P_KB, P_JM, P_BM, P_N1, P_N2, P_TAU1, P_TAU2) = range(10, 20)
P_LO1, P_HI1, P_LO2, P_HI2, P_K_STOP, P_C_STOP = range(20, 26)
N_PARAMS = 26
N_STATES = 6


@njit(cache=True, inline="always")
def rax1_mass_matrix(s2, c2, p):
    """Inertia entries ``(d11, d12, d22)`` (kg·m², rotor inertia included) of eq. 3."""
    m2, a1, ac2, d1 = p[P_M2], p[P_A1], p[P_AC2], p[P_D1]
    jm = p[P_JM]
    d22 = m2 * ac2 * ac2 + p[P_I2] + jm * p[P_N2] ** 2
    d12 = m2 * (a1 * ac2 * c2 - d1 * ac2 * s2 + ac2 * ac2)
    d11 = (
        p[P_M1] * p[P_AC1] ** 2
        + m2 * (a1 * a1 + ac2 * ac2 + d1 * d1 + 2.0 * a1 * ac2 * c2 - 2.0 * ac2 * d1 * s2)
        + p[P_I1]
        + p[P_I2]
        + jm * p[P_N1] ** 2
    )
    return d11, d12, d22


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def rax1_deriv(x, u, p, out):
    """Time derivative of the RAX-1 nonlinear states (6, W), written to ``out``."""
    m2, ac2, a1, d1 = p[P_M2], p[P_AC2], p[P_A1], p[P_D1]
    # d(q2) = const + m2 ac2 (a1 c2 − d1 s2) · [2, 1, 0]   (eq. 3)
    d11_0, d12_0, d22 = rax1_mass_matrix(0.0, 0.0, p)
    n1 = p[P_N1]
    n2 = p[P_N2]
    kt1 = n1 * p[P_KT]
    kt2 = n2 * p[P_KT]
    tau1_max = p[P_TAU1]
    tau2_max = p[P_TAU2]
    grav = m2 * p[P_G] * ac2
    bm1 = p[P_BM] * n1 * n1
    bm2 = p[P_BM] * n2 * n2
    inv_l = 1.0 / p[P_L]
    r_a = p[P_R]
    kb1 = p[P_KB] * n1
    kb2 = p[P_KB] * n2
    lo1, hi1, lo2, hi2 = p[P_LO1], p[P_HI1], p[P_LO2], p[P_HI2]
    k_stop, c_stop = p[P_K_STOP], p[P_C_STOP]
    for lane in range(x.shape[1]):
        q1 = x[0, lane]
        q2 = x[1, lane]
        dq1 = x[2, lane]
        dq2 = x[3, lane]
        i1 = x[4, lane]
        i2 = x[5, lane]
        s2, c2 = sincos(q2)
        w = m2 * ac2 * (a1 * c2 - d1 * s2)
        d11 = d11_0 + 2.0 * w
        d12 = d12_0 + w
        h = -m2 * ac2 * (a1 * s2 + d1 * c2)
        tau1 = clip_sym(kt1 * i1, tau1_max)
        tau2 = clip_sym(kt2 * i2, tau2_max)
        r1 = tau1 - h * (2.0 * dq1 * dq2 + dq2 * dq2) - bm1 * dq1
        r2 = tau2 + h * dq1 * dq1 - grav * s2 - bm2 * dq2
        if q1.real > hi1 or q1.real < lo1:  # in contact only: inside, r is untouched
            r1 = r1 + end_stop_torque(q1, dq1, lo1, hi1, k_stop, c_stop)
        if q2.real > hi2 or q2.real < lo2:
            r2 = r2 + end_stop_torque(q2, dq2, lo2, hi2, k_stop, c_stop)
        inv_det = 1.0 / (d11 * d22 - d12 * d12)
        out[0, lane] = dq1
        out[1, lane] = dq2
        out[2, lane] = (d22 * r1 - d12 * r2) * inv_det
        out[3, lane] = (d11 * r2 - d12 * r1) * inv_det
        out[4, lane] = (u[0, lane] - r_a * i1 - kb1 * dq1) * inv_l
        out[5, lane] = (u[1, lane] - r_a * i2 - kb2 * dq2) * inv_l


@njit(cache=True)
def rax1_energy(x, p):
    """Kinetic (links + reflected rotors) + potential energy (J) of state (6,), plus the
    energy stored in the end-stop springs (zero inside the stops); P = 0 with the arm down."""
    s2, c2 = sincos(x[1])
    d11, d12, d22 = rax1_mass_matrix(s2, c2, p)
    dq1 = x[2]
    dq2 = x[3]
    kin = 0.5 * (d11 * dq1 * dq1 + 2.0 * d12 * dq1 * dq2 + d22 * dq2 * dq2)
    stops = end_stop_energy(x[0], p[P_LO1], p[P_HI1], p[P_K_STOP]) + end_stop_energy(
        x[1], p[P_LO2], p[P_HI2], p[P_K_STOP]
    )
    return kin + p[P_M2] * p[P_G] * p[P_AC2] * (1.0 - c2) + stops
