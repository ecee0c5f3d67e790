"""Ms and closed-loop stability against python-control and known answers."""

from __future__ import annotations

import control
import numpy as np
import pytest

from exo_sim.closed_loop import simulate
from exo_sim.errors import ConfigError
from exo_sim.pid import PIDGains
from exo_sim.plants import LLELeg
from exo_sim.plants.lti import LTIPlant
from exo_sim.plants.rax1 import RAX1Linear
from exo_sim.robustness import (
    closed_loop_poles,
    closed_loop_stable,
    loop_transfer,
    sensitivity_peak,
)

HIP = PIDGains.from_filtered(0.633, 3.8251, 6.9418, 38.6768).as_array()
KNEE = PIDGains.from_filtered(0.3141, 1.3625, 2.7641, 68.1906).as_array()


def _control_ms(P, C, w):
    return np.abs(control.feedback(1, C * P)(1j * w)).ravel().max()


@pytest.mark.parametrize("joint", ["left_hip", "left_knee"])
def test_lle_ms_matches_python_control(joint):
    plant = LLELeg()
    gains = np.array([HIP, KNEE]) * np.array([3.0, 1.0, 1.0, 1, 1, 1])  # a livelier Kp
    q0 = [0.2, -0.3]
    ms = sensitivity_peak(plant, joint, gains, q0)
    P, C = loop_transfer(plant, joint, gains, q0).as_control()
    ref = _control_ms(P, C, np.geomspace(1e-3, 1e5, 40000))
    assert ms == pytest.approx(ref, rel=1e-4)
    assert ms >= 1.0 - 1e-9


def test_rax1_ms_matches_python_control_and_batches():
    plant = RAX1Linear()
    rng = np.random.default_rng()
    g = np.array([[7.271, 9.7748, 10.0, 0.95, 0.98, 100.0], [6.0, 8.0, 9.0, 1.0, 1.0, 200.0]])
    batch = g[None] * rng.uniform(0.7, 1.3, (4, 2, 6))
    batch[..., 3:5] = 1.0
    ms = sensitivity_peak(plant, "j2", batch)
    for c in range(4):
        s = control.tf("s")
        kp, ki, kd, _, _, n = batch[c, 1]
        ref = _control_ms(control.tf([6.376], [1, 0, 25.86]), kp + ki / s + kd * n * s / (s + n),
                          np.geomspace(1e-3, 1e5, 40000))
        assert ms[c] == pytest.approx(ref, rel=1e-4)


def test_first_order_plant_with_p_control_has_ms_one():
    plant = LTIPlant.from_tf([1.0], [1.0, 1.0])  # S = (s+1)/(s+1+Kp): |S| rises to 1
    ms, w = sensitivity_peak(plant, 0, [[2.0, 0.0, 0.0, 1.0, 1.0, 1.0]], return_frequency=True)
    assert ms == pytest.approx(1.0, abs=1e-6) and w > 1e3


def test_stability_on_a_double_integrator():
    plant = RAX1Linear()  # j1: 31.66/s², practically a double integrator
    pd = [4.0, 0.0, 2.0, 1.0, 1.0, 100.0]
    pi = [4.0, 2.0, 0.0, 1.0, 1.0, 100.0]  # s³ + k Kp s + k Ki: no s² term → unstable
    j2 = [2.0, 1.0, 1.0, 1.0, 1.0, 200.0]
    stable = closed_loop_stable(plant, np.array([[pd, j2], [pi, j2]]))
    assert stable.tolist() == [True, False]
    assert np.isinf(sensitivity_peak(plant, "j1", [pi, j2]))
    poles = closed_loop_poles(plant, [pd, j2])
    assert poles.shape == (4 + 1 + 2,) and np.all(poles.real < 0)  # plant + PD + PID states


def test_stability_agrees_with_simulation():
    plant = RAX1Linear(u_max=1e6)
    rng = np.random.default_rng()
    gains = rng.uniform(0.0, 3.0, (30, 2, 6))
    gains[..., 3:5] = 1.0
    gains[..., 5] = 100.0
    gains[:, :, 2] *= rng.integers(0, 2, (30, 2))  # some without derivative action
    gains[0] = [[4.0, 2.0, 2.0, 1, 1, 100.0], [6.0, 3.0, 2.0, 1, 1, 200.0]]  # stable
    gains[1] = [[4.0, 8.0, 0.0, 1, 1, 100.0], [6.0, 3.0, 2.0, 1, 1, 200.0]]  # unstable
    stable = closed_loop_stable(plant, gains)
    margin = np.array([p.real.max() for p in closed_loop_poles(plant, gains)])
    r = np.full((20000, 2), 0.1)
    res = simulate(plant, gains, r, 1e-3)
    late = np.where(res.unstable, np.inf, np.abs(res.e[:, -2000:]).max(axis=(1, 2)))
    clear_stable = stable & (margin < -0.3)  # decays by > e^-5 over the run
    clear_unstable = ~stable & (margin > 0.3)  # grows by > e^5
    assert clear_stable[0] and clear_unstable[1]
    assert np.all(late[clear_stable] < 1e-3)
    assert np.all(late[clear_unstable] > 1e-1)


def test_bad_joint_names_the_field():
    with pytest.raises(ConfigError, match="joint"):
        sensitivity_peak(LLELeg(), "right_hip", np.array([HIP, KNEE]))
    with pytest.raises(ConfigError, match="gains"):
        sensitivity_peak(LLELeg(), 0, np.array([HIP]))


# --- one definition: the tuned joint's loop with the leg's other joint closed -------------
AGGRESSIVE_KNEE = PIDGains.from_filtered(60.0, 20.0, 30.0, 500.0).as_array()


def _pc_pid(g):
    s = control.tf("s")
    kp, ki, kd, _, _, n = g
    return kp + ki / s + kd * n * s / (s + n)


def _pc_lle(q0):
    """Independent model: python-control state space of the linearised leg (2 × 2)."""
    plant = LLELeg()
    x0, u0 = plant.equilibrium_state(q0), plant.equilibrium_input(q0)
    A, B, C, D = plant.linearise(x0, u0)
    return plant, control.ss(A, B, C, D)


def test_lle_hip_ms_with_the_knee_closed_matches_python_control():
    # frequency-domain closure (lower LFT) of the 2 × 2 plant, not robustness' state space
    q0 = [0.5, 0.0]
    plant, P = _pc_lle(q0)
    hip = PIDGains.from_filtered(20.0, 5.0, 10.0, 200.0).as_array()
    w = np.geomspace(1e-3, 1e5, 40000)
    Pw = P(1j * w)  # (2, 2, n_w)
    Ck = _pc_pid(AGGRESSIVE_KNEE)(1j * w)
    P_hip = Pw[0, 0] - Pw[0, 1] * Ck * Pw[1, 0] / (1.0 + Ck * Pw[1, 1])
    ref_closed = np.abs(1.0 / (1.0 + _pc_pid(hip)(1j * w) * P_hip)).max()
    ref_open = np.abs(1.0 / (1.0 + _pc_pid(hip)(1j * w) * Pw[0, 0])).max()
    ms = sensitivity_peak(plant, "left_hip", np.array([hip, AGGRESSIVE_KNEE]), q0)
    assert ms == pytest.approx(ref_closed, rel=1e-4)
    assert abs(ref_closed - ref_open) > 1e-2 * ref_open  # closing the knee does matter here
    # the knee without a controller is open: None, a mask, and zero gains agree
    for gains, kw in (([hip, None], {}), (np.array([hip, AGGRESSIVE_KNEE]),
                                          {"controlled": ["left_hip"]}),
                      (np.array([hip, [0, 0, 0, 1, 1, 50.0]]), {})):
        assert sensitivity_peak(plant, "left_hip", gains, q0, **kw) == pytest.approx(
            ref_open, rel=1e-4)


def test_tuning_problem_uses_the_same_loop_for_ms_and_stability():
    from exo_tuner.problems import make_problem

    q0 = [0.5, 0.0]
    plant, P = _pc_lle(q0)
    prob = make_problem("lle", "left_hip", "iae", hold_gains=np.array([HIP, AGGRESSIVE_KNEE]))
    rng = np.random.default_rng()
    X = prob.bounds[:, 0] + rng.random((12, 4)) * (prob.bounds[:, 1] - prob.bounds[:, 0])
    ms = prob.sensitivity_peaks(X)
    for x, m in zip(X, ms, strict=True):
        g = prob.gains(x)
        K = control.append(control.ss(_pc_pid(g)), control.ss(_pc_pid(AGGRESSIVE_KNEE)))
        poles = control.feedback(P, K).poles()
        top = poles.real.max()
        if abs(top) < 1e-6 * max(1.0, np.abs(poles).max()):
            continue  # too close to the boundary to call with an independent eigen-solver
        assert prob.is_stable(x) == (top < 0) == np.isfinite(m)
        assert prob.growth_rate(x) == pytest.approx(top, rel=1e-6, abs=1e-9)
        G = prob.gains_batch(x[None])[0]
        assert m == sensitivity_peak(plant, "left_hip", G, q0)  # one implementation


def test_a_joint_without_a_controller_is_open_not_unstable():
    plant = RAX1Linear()
    j2 = [6.0, 8.0, 9.0, 1.0, 1.0, 200.0]
    free = [None, j2]  # j1 has no PID node: its undamped modes belong to no loop
    assert closed_loop_stable(plant, free)
    assert closed_loop_stable(plant, np.array([[0, 0, 0, 1, 1, 100.0], j2]))
    assert closed_loop_stable(plant, np.array([[0, 9.0, 0, 1, 1, 100.0], j2]),
                              controlled=["j2"])
    ref = _control_ms(control.tf([6.376], [1, 0, 25.86]), _pc_pid(j2),
                      np.geomspace(1e-3, 1e5, 40000))
    assert sensitivity_peak(plant, "j2", free) == pytest.approx(ref, rel=1e-4)
    # but joint j1's own loop, with no controller, is a free double integrator: not stable
    assert not closed_loop_stable(plant, free, joint="j1")
    assert np.isinf(sensitivity_peak(plant, "j1", free))
    # an unstable j1 loop is not j2's loop: decoupled, j2's Ms stays finite
    pi = [4.0, 2.0, 0.0, 1.0, 1.0, 100.0]
    assert not closed_loop_stable(plant, [pi, j2])
    assert sensitivity_peak(plant, "j2", [pi, j2]) == pytest.approx(ref, rel=1e-4)


def test_sampled_loop_ignores_a_decoupled_open_joint():
    from exo_sim.robustness import discrete_growth_rate, linearise_at

    plant = RAX1Linear()
    A, B, C = linearise_at(plant)
    g2 = [7.229, 10.0, 0.5594, 0.9999, 0.7415, 200.0]
    siso = LTIPlant.from_tf([6.376], [1.0, 0.0, 25.86])
    ref = discrete_growth_rate(siso.A, siso.B, siso.C, 0, g2, 1e-3)
    assert ref < -0.5
    assert discrete_growth_rate(A, B, C, 1, g2, 1e-3) == pytest.approx(ref, rel=1e-9)
