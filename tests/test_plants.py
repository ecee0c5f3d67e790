"""Plants: energy, linearisation, eq. 9, integration accuracy, equilibrium, bad input."""

from __future__ import annotations

import control
import numpy as np
import pytest
import scipy.linalg
from scipy.integrate import solve_ivp

from exo_sim._kernels_math import sincos
from exo_sim.errors import ConfigError
from exo_sim.pid import PIDController, PIDGains
from exo_sim.plants import LLE, LLELeg, make_plant
from exo_sim.plants.lti import LTIPlant
from exo_sim.plants.rax1 import RAX1Linear, RAX1Nonlinear

DT = 1e-3
PAPER_HIP = PIDGains.from_filtered(0.633, 3.8251, 6.9418, 38.6768)
PAPER_KNEE = PIDGains.from_filtered(0.3141, 1.3625, 2.7641, 68.1906)


def _energy_drift(plant, x, seconds=5.0):
    e0 = plant.energy(x)
    worst = 0.0
    u = np.zeros(plant.n_joints)
    for _ in range(int(round(seconds / DT))):
        x = plant.step(x, u, DT)
        worst = max(worst, abs(plant.energy(x) - e0))
    return worst, e0, x


@pytest.mark.parametrize("plant", [  # the links alone (the end stops: tests/test_end_stops.py)
    LLELeg(B=0.0, Km=0.0, Kc=0.0, end_stops=False),
    RAX1Nonlinear(Bm=0.0, Kt=0.0, Kb=0.0, end_stops=False),
], ids=["lle_leg", "rax1"])
def test_energy_conserved_without_friction_and_input(plant):
    x = plant.initial_state([0.8, -0.6], [2.0, -3.0])
    drift, e0, x_end = _energy_drift(plant, x)
    assert abs(e0) > 0.1
    assert drift <= 1e-6 * abs(e0)
    assert not np.allclose(x_end[:4], x[:4])  # it did move


def test_energy_decreases_with_friction():
    plant = LLELeg(Km=0.0, Kc=0.0, end_stops=False)
    x = plant.initial_state([0.8, -0.6], [2.0, -3.0])
    energies = [plant.energy(x)]
    for _ in range(500):
        x = plant.step(x, [0.0, 0.0], DT)
        energies.append(plant.energy(x))
    assert np.all(np.diff(energies) <= 1e-12)


def test_lle_two_legs_are_two_independent_leg_kernels():
    both = LLE()
    left, right = LLELeg("left"), LLELeg("right")
    xl = left.initial_state([0.3, -0.4], [0.5, 1.0])
    xr = right.initial_state([-0.1, -0.2], [0.0, -2.0])
    ul, ur = np.array([3.0, -2.0]), np.array([-1.0, 5.0])
    x = np.concatenate([xl, xr])
    for _ in range(50):
        x = both.step(x, np.concatenate([ul, ur]), DT)
        xl, xr = left.step(xl, ul, DT), right.step(xr, ur, DT)
    np.testing.assert_allclose(x, np.concatenate([xl, xr]), rtol=0, atol=1e-14)
    assert both.joint_names == ("left_hip", "left_knee", "right_hip", "right_knee")
    np.testing.assert_array_equal(both.positions(x), np.r_[xl[:2], xr[:2]])


def _lle_reference_deriv(x, u, p):
    """docs/models.md#lle-plant written out independently with numpy (no kernel code)."""
    m1, m2, l1, _, d1, d2, i1, i2, km, r, ind, kc, kg, b, tau_max, g = p[:16]  # no stops
    q1, q2, dq1, dq2, c1, c2 = x
    M = np.array([[i1 + i2 + m1 * d1**2 + m2 * (l1**2 + d2**2 + 2 * l1 * d2 * np.cos(q2)),
                   i2 + m2 * (d2**2 + l1 * d2 * np.cos(q2))],
                  [i2 + m2 * (d2**2 + l1 * d2 * np.cos(q2)), i2 + m2 * d2**2]])
    h = m2 * l1 * d2 * np.sin(q2)
    V = np.array([-h * (2 * dq1 * dq2 + dq2**2), h * dq1**2])
    G = np.array([(m1 * d1 + m2 * l1) * g * np.sin(q1) + m2 * d2 * g * np.sin(q1 + q2),
                  m2 * d2 * g * np.sin(q1 + q2)])
    tau = np.clip(kg * km * np.array([c1, c2]), -tau_max, tau_max)
    ddq = np.linalg.solve(M, tau - V - G - b * np.array([dq1, dq2]))
    di = (np.asarray(u) - r * np.array([c1, c2]) - kc * kg * np.array([dq1, dq2])) / ind
    return np.concatenate([[dq1, dq2], ddq, di])


def test_lle_kernel_matches_model_card_equations():
    rng = np.random.default_rng()
    plant = LLELeg(end_stops=False)  # the states below reach beyond the stops
    for _ in range(20):
        x = rng.uniform([-1, -2, -5, -5, -1, -1], [2, 0.1, 5, 5, 1, 1])
        u = rng.uniform(-12, 12, 2)
        ref = _lle_reference_deriv(x, u, plant.params)
        np.testing.assert_allclose(plant.deriv(x, u), ref, rtol=1e-12, atol=1e-9)


def _central_jacobians(plant, x0, u0, h=1e-6):
    n, m = plant.n_states, plant.n_joints
    A = np.column_stack([(plant.deriv(x0 + h * e, u0) - plant.deriv(x0 - h * e, u0)) / (2 * h)
                         for e in np.eye(n)])
    B = np.column_stack([(plant.deriv(x0, u0 + h * e) - plant.deriv(x0, u0 - h * e)) / (2 * h)
                         for e in np.eye(m)])
    return A, B


@pytest.mark.parametrize("plant", [LLELeg(), LLE(), RAX1Nonlinear(), LLELeg(inductance="H")],
                         ids=["lle_leg", "lle", "rax1", "lle_leg_H"])
def test_linearisation_agrees_with_finite_differences(plant):
    rng = np.random.default_rng()
    for _ in range(3):
        x0 = plant.initial_state(rng.uniform(-0.6, 0.6, plant.n_joints),
                                 rng.uniform(-2, 2, plant.n_joints))
        x0 += rng.uniform(-0.1, 0.1, plant.n_states) * (x0 == 0)  # small currents
        u0 = rng.uniform(-5, 5, plant.n_joints)
        A, B, C, D = plant.linearise(x0, u0)
        Afd, Bfd = _central_jacobians(plant, x0, u0)
        scale_a, scale_b = np.abs(A).max(), np.abs(B).max()
        assert np.abs(A - Afd).max() <= 1e-6 * scale_a
        assert np.abs(B - Bfd).max() <= 1e-6 * scale_b
        np.testing.assert_array_equal(C @ x0, plant.positions(x0))
        assert not D.any()


def test_rax1_linear_transfer_functions_equal_eq9():
    plant = RAX1Linear()
    A, B, C, D = plant.linearise()
    sys = control.ss(A, B, C, D)
    w = np.geomspace(0.1, 100.0, 50)
    g_expected = [control.tf([31.66], [1.0, 0.0, 5.551e-13]),
                  control.tf([6.376], [1.0, 0.0, 25.86])]
    resp = sys(1j * w)  # (2, 2, n_w)
    for j in range(2):
        np.testing.assert_allclose(resp[j, j], g_expected[j](1j * w), rtol=1e-9)
        assert np.abs(resp[j, 1 - j]).max() == 0.0  # decoupled
        keep = [2 * j, 2 * j + 1]  # joint j's own states (the others are uncontrollable)
        assert not A[np.ix_(keep, [2 * (1 - j), 2 * (1 - j) + 1])].any()
        tf = control.ss2tf(control.ss(A[np.ix_(keep, keep)], B[keep][:, [j]], C[[j]][:, keep], 0))
        num, den = np.trim_zeros(tf.num[0][0], "f"), tf.den[0][0]
        np.testing.assert_allclose(num / den[0], g_expected[j].num[0][0], rtol=1e-9)
        np.testing.assert_allclose(den / den[0], g_expected[j].den[0][0], rtol=1e-9, atol=1e-15)
    assert plant.u_max.tolist() == [10.0, 10.0]


def test_lti_zoh_step_matches_exact_discretisation():
    plant = LTIPlant.from_tf([1.0], [1.0, 3.0, 3.0, 1.0])  # 1/(s+1)^3
    dt = 0.01
    M = scipy.linalg.expm(np.block([[plant.A, plant.B], [np.zeros((1, 4))]]) * dt)
    phi, gam = M[:3, :3], M[:3, 3:]
    rng = np.random.default_rng()
    x = xe = np.zeros(3)
    for _ in range(200):
        u = rng.uniform(-1, 1, 1)
        x = plant.step(x, u, dt)
        xe = phi @ xe + gam @ u
    np.testing.assert_allclose(x, xe, atol=1e-10)
    np.testing.assert_allclose(plant.equilibrium_input([2.0]), [2.0])


def _zoh_reference_step(plant, x, u):
    """solve_ivp (DOP853, rtol 1e-12) over one control interval, u held."""
    sol = solve_ivp(lambda _t, z: plant.deriv(z, u), (0.0, DT), x, method="DOP853",
                    rtol=1e-12, atol=1e-13)
    return sol.y[:, -1]


# the knee starts at 0.3 rad, beyond its end stop (0.15): the links alone here; the stops'
# contact against solve_ivp is in tests/test_end_stops.py
@pytest.mark.parametrize(("plant", "scale"), [(LLELeg(end_stops=False), 0.1),
                                              (RAX1Nonlinear(end_stops=False), 0.02)],
                         ids=["lle_leg", "rax1"])
def test_rk4_substeps_match_solve_ivp_open_loop(plant, scale):
    # voltages small enough that the torque clip (a kink RK4 cannot resolve) stays inactive;
    # random held levels, then the worst case for the current: a full ± swing every interval
    rng = np.random.default_rng()
    levels = np.repeat(rng.uniform(-1.0, 1.0, (10, 2)), 10, axis=0)
    swings = np.tile([[1.0, -1.0], [-1.0, 1.0]], (25, 1))
    inputs = np.vstack([levels, swings]) * scale * plant.u_max
    x = xr = plant.initial_state([0.2, 0.3])
    i_scale = 0.0
    for u in inputs:
        x = plant.step(x, u, DT)
        xr = _zoh_reference_step(plant, xr, u)
        i_scale = max(i_scale, np.abs(xr[4:]).max())
        assert np.all(np.abs(plant.efforts(xr)) < [lim.tau_max for lim in plant.limits])
        assert np.abs(x[:2] - xr[:2]).max() < 1e-6
        # the current's response to a voltage step within one interval: ~0.1 %
        assert np.abs(x[4:] - xr[4:]).max() < 2e-3 * i_scale


def test_lle_closed_loop_rk4_matches_solve_ivp():
    plant = LLELeg()
    ctrl = [PIDController(PAPER_HIP, DT, joint="left_hip"),
            PIDController(PAPER_KNEE, DT, joint="left_knee")]
    x = xr = plant.initial_state()
    worst = 0.0
    for _ in range(150):
        u = np.array([c.step(r, q).u for c, r, q in
                      zip(ctrl, (0.5, 0.0), plant.positions(x), strict=True)])
        x = plant.step(x, u, DT)
        xr = _zoh_reference_step(plant, xr, u)
        worst = max(worst, np.abs(x[:2] - xr[:2]).max())
    assert worst < 1e-5


def test_equilibrium_input_holds_the_leg():
    # RAX-1 j2 at -0.4 rad is beyond its end stop (-0.05): the links alone there
    for plant in (LLELeg(), RAX1Nonlinear(end_stops=False), LLE()):
        q = np.linspace(0.2, -0.4, plant.n_joints)
        x = plant.equilibrium_state(q)
        u = plant.equilibrium_input(q)
        assert np.abs(plant.deriv(x, u)).max() < 1e-9
        x1 = x
        for _ in range(100):
            x1 = plant.step(x1, u, DT)
        np.testing.assert_allclose(plant.positions(x1), q, atol=1e-9)


def test_input_is_saturated_by_step():
    plant = LLELeg()
    x = plant.initial_state([0.1, -0.1])
    np.testing.assert_array_equal(plant.step(x, [100.0, -50.0], DT),
                                  plant.step(x, [12.0, -12.0], DT))
    tau = plant.efforts(np.array([0, 0, 0, 0, 10.0, -10.0]))
    np.testing.assert_array_equal(tau, [9.6, -9.6])


def test_limits_cover_gait_and_steps():
    leg = LLELeg()
    hip, knee = leg.limits
    assert hip.q_min <= -0.17 and hip.q_max >= 0.5
    assert knee.q_min <= -0.7 and knee.q_max >= 0.0
    assert hip.u_max == 12.0 and hip.tau_max == 9.6


def test_inductance_variants():
    assert LLELeg().param("L") == pytest.approx(1.372e-3)
    heavy = LLELeg(inductance="H")
    assert heavy.param("L") == pytest.approx(1.372) and heavy.substeps == 1
    assert LLELeg().substeps == 4


def test_sincos_matches_libm():
    x = np.random.default_rng().uniform(-100.0, 100.0, 5000)
    s = np.array([sincos(v)[0] for v in x])
    c = np.array([sincos(v)[1] for v in x])
    assert np.abs(s - np.sin(x)).max() < 4e-16
    assert np.abs(c - np.cos(x)).max() < 4e-16


def test_bad_input_names_the_field():
    with pytest.raises(ConfigError, match="inductance"):
        LLELeg(inductance="uH")
    with pytest.raises(ConfigError, match=r"lle\.B = -1"):
        LLELeg(B=-1.0)
    with pytest.raises(ConfigError, match=r"lle\.mass"):
        LLELeg(mass=1.0)
    with pytest.raises(ConfigError, match="robot"):
        make_plant("wheelchair")
    with pytest.raises(ConfigError, match=r"lle_leg\.state"):
        LLELeg().step(np.zeros(5), [0, 0], DT)
    with pytest.raises(ConfigError, match="substeps"):
        LLELeg(substeps=0)
    with pytest.raises(ConfigError, match="D"):
        LTIPlant.from_tf([1.0, 0.0], [1.0, 1.0])


@pytest.mark.parametrize("robot", ["lle", "lle_leg", "rax1", "rax1_linear"])
def test_stepper_is_the_disk_cached_kernel_and_bit_identical_to_step(robot):
    # the stepper calls the module-level exo_sim._kernels.step_once (cache=True, the plant's
    # parameters as arguments): a closure over them was compiled again in every process
    from numba.core.caching import NullCache

    from exo_sim import _kernels as K
    from exo_sim.plants import make_plant

    assert not isinstance(K.step_once._cache, NullCache)
    plant = make_plant(robot)
    step = plant.stepper()
    assert step is not plant.step  # the self-check passed: not the fallback
    assert step.__closure__ is not None and any(
        c.cell_contents is K.step_once for c in step.__closure__
    )
    rng = np.random.default_rng(7)
    x = np.asarray(plant.initial_state(), dtype=float)
    for _ in range(200):
        u = 3.0 * rng.standard_normal(plant.n_joints)  # saturation included
        x_fast, x_ref = step(x, u, 1e-3), plant.step(x, u, 1e-3)
        assert np.array_equal(x_fast, x_ref)
        x = x_ref
