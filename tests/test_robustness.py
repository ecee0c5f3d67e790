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
