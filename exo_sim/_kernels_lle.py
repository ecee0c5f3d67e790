"""Numba kernels of the lower-limb exoskeleton (LLE) leg, ``001_…`` / docs/models.md#lle-plant.

One leg is a planar two-link pendulum hanging from the hip, driven by two geared DC motors.

State ``x = [q1, q2, dq1, dq2, i1, i2]`` (rad, rad/s, A); input ``u = [U1, U2]`` (V).
``q1`` is the hip angle from the downward vertical (flexion positive), ``q2`` the knee angle
relative to the thigh. Arrays are lane-batched, (6, W) and (2, W) (see ``_kernels``)::

    M(q) q̈ + V(q, q̇) + G(q) + B q̇ = τ + τ_stop,     τ = clip(Kg Km i, ±tau_max)
    L di/dt = U − R i − Kc Kg q̇

``τ_stop`` is the mechanical end stops' contact torque (``_kernels_contact``), zero inside
the stops ``[lo, hi]`` of each joint (and with ``k_stop = c_stop = 0``, stops off).

Flat parameter vector (indices ``P_*`` below)::

    m1 m2 l1 l2 d1 d2 I1 I2 Km R L Kc Kg B tau_max g
    hip_stop_lo hip_stop_hi knee_stop_lo knee_stop_hi k_stop c_stop
"""

from __future__ import annotations

from numba import njit

from exo_sim._kernels_contact import end_stop_energy, end_stop_torque
from exo_sim._kernels_math import FASTMATH, clip_sym, sincos

P_M1, P_M2, P_L1, P_L2, P_D1, P_D2, P_I1, P_I2 = range(8)
P_KM, P_R, P_L, P_KC, P_KG, P_B, P_TAU_MAX, P_G = range(8, 16)
P_LO1, P_HI1, P_LO2, P_HI2, P_K_STOP, P_C_STOP = range(16, 22)
N_PARAMS = 22
N_STATES = 6


@njit(cache=True, inline="always")
def lle_mass_constants(p, o=0):
    """``(a11, b, m22)`` with ``M11 = a11 + 2 b c2``, ``M12 = m22 + b c2``, ``M22 = m22``.

    ``a11 = I1 + I2 + m1 d1² + m2 (l1² + d2²)``, ``b = m2 l1 d2``, ``m22 = I2 + m2 d2²`` (kg·m²);
    ``o`` is the offset of the leg's parameters in ``p``.
    """
    m2, l1, d2 = p[o + P_M2], p[o + P_L1], p[o + P_D2]
    m22 = p[o + P_I2] + m2 * d2 * d2
    a11 = p[o + P_I1] + p[o + P_M1] * p[o + P_D1] ** 2 + m22 + m2 * l1 * l1
    return a11, m2 * l1 * d2, m22


@njit(cache=True, error_model="numpy", inline="always")
def lle_joint_torque(i, kt, tau_max):
    """Joint torque ``clip(kt·i, ±tau_max)`` (N·m), ``kt = Kg·Km``, current ``i`` (A)."""
    return clip_sym(kt * i, tau_max)


@njit(cache=True, error_model="numpy")
def lle_efforts(x, p, n_legs, out):
    """Joint torques of ``n_legs`` legs (:func:`lle_joint_torque` of each motor current).

    ``x`` (6 n_legs,) holds the legs' states one after the other, ``p`` their parameter
    vectors; ``out`` (2 n_legs,) receives ``[tau_hip, tau_knee]`` per leg.
    """
    for leg in range(n_legs):
        po = leg * N_PARAMS
        kt = p[po + P_KG] * p[po + P_KM]
        tau_max = p[po + P_TAU_MAX]
        out[2 * leg] = lle_joint_torque(x[leg * N_STATES + 4], kt, tau_max)
        out[2 * leg + 1] = lle_joint_torque(x[leg * N_STATES + 5], kt, tau_max)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def lle_leg_deriv_at(x, u, p, out, xo, uo, po):
    """One leg's state derivative, the leg at row offsets ``xo`` (x, out), ``uo`` (u) and
    parameter offset ``po``; all lanes."""
    a11, bb, m22 = lle_mass_constants(p, po)
    g1c = (p[po + P_M1] * p[po + P_D1] + p[po + P_M2] * p[po + P_L1]) * p[po + P_G]
    g2c = p[po + P_M2] * p[po + P_D2] * p[po + P_G]
    b = p[po + P_B]
    r_a = p[po + P_R]
    inv_l = 1.0 / p[po + P_L]
    back_emf = p[po + P_KC] * p[po + P_KG]
    kt = p[po + P_KG] * p[po + P_KM]
    tau_max = p[po + P_TAU_MAX]
    lo1, hi1, lo2, hi2 = p[po + P_LO1], p[po + P_HI1], p[po + P_LO2], p[po + P_HI2]
    k_stop, c_stop = p[po + P_K_STOP], p[po + P_C_STOP]
    for lane in range(x.shape[1]):
        q1 = x[xo, lane]
        q2 = x[xo + 1, lane]
        dq1 = x[xo + 2, lane]
        dq2 = x[xo + 3, lane]
        i1 = x[xo + 4, lane]
        i2 = x[xo + 5, lane]
        s1, c1 = sincos(q1)
        s2, c2 = sincos(q2)
        s12 = s1 * c2 + c1 * s2
        m11 = a11 + 2.0 * bb * c2
        m12 = m22 + bb * c2
        h = bb * s2
        g2 = g2c * s12
        tau1 = lle_joint_torque(i1, kt, tau_max)
        tau2 = lle_joint_torque(i2, kt, tau_max)
        r1 = tau1 + h * (2.0 * dq1 * dq2 + dq2 * dq2) - g1c * s1 - g2 - b * dq1
        r2 = tau2 - h * dq1 * dq1 - g2 - b * dq2
        if q1.real > hi1 or q1.real < lo1:  # in contact only: inside, r is untouched
            r1 = r1 + end_stop_torque(q1, dq1, lo1, hi1, k_stop, c_stop)
        if q2.real > hi2 or q2.real < lo2:
            r2 = r2 + end_stop_torque(q2, dq2, lo2, hi2, k_stop, c_stop)
        inv_det = 1.0 / (m11 * m22 - m12 * m12)
        out[xo, lane] = dq1
        out[xo + 1, lane] = dq2
        out[xo + 2, lane] = (m22 * r1 - m12 * r2) * inv_det
        out[xo + 3, lane] = (m11 * r2 - m12 * r1) * inv_det
        out[xo + 4, lane] = (u[uo, lane] - r_a * i1 - back_emf * dq1) * inv_l
        out[xo + 5, lane] = (u[uo + 1, lane] - r_a * i2 - back_emf * dq2) * inv_l


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lle_leg_deriv(x, u, p, out):
    """Time derivative of one leg's states (6, W), written to ``out``."""
    lle_leg_deriv_at(x, u, p, out, 0, 0, 0)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lle_deriv(x, u, p, out):
    """Both legs: two independent leg kernels on rows 0–5 (left) and 6–11 (right).

    ``u`` rows ``[U_left_hip, U_left_knee, U_right_hip, U_right_knee]``; ``p`` holds the left
    leg's parameters followed by the right leg's.
    """
    lle_leg_deriv_at(x, u, p, out, 0, 0, 0)
    lle_leg_deriv_at(x, u, p, out, N_STATES, 2, N_PARAMS)


@njit(cache=True)
def lle_leg_energy(x, p):
    """Kinetic + potential energy (J) of the two links of one leg, state (6,), plus the energy
    stored in the end-stop springs (zero inside the stops); zero potential at hip height."""
    s1, c1 = sincos(x[0])
    s2, c2 = sincos(x[1])
    a11, bb, m22 = lle_mass_constants(p)
    m11 = a11 + 2.0 * bb * c2
    m12 = m22 + bb * c2
    dq1 = x[2]
    dq2 = x[3]
    kin = 0.5 * (m11 * dq1 * dq1 + 2.0 * m12 * dq1 * dq2 + m22 * dq2 * dq2)
    m2, l1, d2, g = p[P_M2], p[P_L1], p[P_D2], p[P_G]
    c12 = c1 * c2 - s1 * s2
    pot = -(p[P_M1] * p[P_D1] + m2 * l1) * g * c1 - m2 * d2 * g * c12
    stops = end_stop_energy(x[0], p[P_LO1], p[P_HI1], p[P_K_STOP]) + end_stop_energy(
        x[1], p[P_LO2], p[P_HI2], p[P_K_STOP]
    )
    return kin + pot + stops
