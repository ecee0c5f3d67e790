"""Discrete 2-DOF PID: discretisation, gain mapping, anti-windup, bumpless, validation."""

from __future__ import annotations

import control
import numpy as np
import pytest

from exo_sim.closed_loop import simulate
from exo_sim.errors import ConfigError
from exo_sim.pid import PIDConfig, PIDController, PIDGains, validate_gains
from exo_sim.plants.lti import LTIPlant


def test_from_filtered_is_eq12_law():
    kp, ki, kd, n = 0.633, 3.8251, 6.9418, 38.6768
    g = PIDGains.from_filtered(kp, ki, kd, n)
    assert (g.b, g.c) == (1.0, 1.0)
    s = control.tf("s")
    eq12 = kp + ki / s + kd * s / (s + n)
    w = np.geomspace(1e-2, 1e4, 60)
    np.testing.assert_allclose(g.transfer_function()(1j * w), eq12(1j * w), rtol=1e-12)
    np.testing.assert_allclose(g.to_filtered(), (kp, ki, kd, n), rtol=1e-15)


def test_proportional_and_integral_terms():
    ctrl = PIDController([2.0, 5.0, 0.0, 0.5, 0.0, 10.0], dt=0.01)
    outs = [ctrl.step(1.0, 0.2) for _ in range(4)]
    for k, o in enumerate(outs):
        assert o.p == pytest.approx(2.0 * (0.5 * 1.0 - 0.2))
        assert o.i == pytest.approx(5.0 * 0.8 * 0.01 * k)  # forward Euler: I_k uses e_0..e_{k-1}
        assert o.u == pytest.approx(o.p + o.i + o.d)


@pytest.mark.parametrize("n_dt", [1e-3, 0.5, 1.0, 10.0, 1e2])
def test_derivative_filter_is_backward_euler_and_stable(n_dt):
    dt = 1e-3
    n = n_dt / dt
    kd = 0.3
    ctrl = PIDController([0.0, 0.0, kd, 1.0, 1.0, n], dt=dt)
    d = np.array([ctrl.step(1.0, 0.0).d for _ in range(50)])  # step of c·r − y by 1 at k = 0
    pole = 1.0 / (1.0 + n * dt)
    np.testing.assert_allclose(d, kd * n * pole * pole ** np.arange(50), rtol=1e-12)
    assert 0.0 < pole < 1.0 and np.all(np.diff(d) <= 0.0) and np.all(d >= 0.0)


def test_reset_starts_at_rest():
    ctrl = PIDController([1.0, 2.0, 0.5, 0.3, 0.7, 50.0], dt=1e-3)
    ctrl.reset(y0=0.4, u0=1.5)
    out = ctrl.step(0.4, 0.4)
    assert out.u == pytest.approx(1.5) and abs(out.d) < 1e-12


def test_output_saturation_flag():
    ctrl = PIDController([100.0, 0.0, 0.0, 1.0, 1.0, 10.0], config=PIDConfig(-2.0, 3.0))
    hi, lo = ctrl.step(1.0, 0.0), ctrl.step(-1.0, 0.0)
    assert (hi.u, hi.saturated, hi.u_unsat) == (3.0, True, 100.0)
    assert (lo.u, lo.saturated) == (-2.0, True)


def _windup_overshoot(mode):
    plant = LTIPlant.from_tf([1.0], [1.0, 1.0])
    gains = np.array([[[2.0, 4.0, 0.0, 1.0, 1.0, 10.0]]])
    r = np.ones((8000, 1))
    res = simulate(plant, gains, r, 1e-3, pid_config=PIDConfig(-1.2, 1.2, mode))
    return res.q[0, :, 0].max() - 1.0


def test_anti_windup_reduces_overshoot():
    none, clamp, back = (_windup_overshoot(m) for m in ("none", "clamping", "back_calculation"))
    assert none > 0.05
    assert clamp < 0.5 * none and back < 0.5 * none


def test_clamping_freezes_integrator_while_saturated():
    ctrl = PIDController([0.0, 10.0, 0.0, 1.0, 1.0, 10.0], config=PIDConfig(-1.0, 1.0, "clamping"))
    outs = [ctrl.step(1.0, 0.0) for _ in range(2000)]
    assert max(o.i for o in outs) <= 1.0 + 10.0 * 1e-3  # stops one step after saturating


def test_set_gains_is_bumpless():
    ctrl = PIDController([1.0, 2.0, 0.1, 0.5, 1.0, 40.0], dt=1e-3)
    for _ in range(200):
        before = ctrl.step(0.5, 0.3).u
    same = PIDController(ctrl.gains, dt=1e-3)
    same._s[:] = ctrl.state  # reference: the step with unchanged gains
    ref_next = same.step(0.5, 0.3).u
    ctrl.set_gains([4.0, 1.0, 0.05, 0.9, 1.0, 40.0])
    after = ctrl.step(0.5, 0.3).u
    naive_jump = abs(4.0 * (0.9 * 0.5 - 0.3) - 1.0 * (0.5 * 0.5 - 0.3))
    assert abs(after - ref_next) < 1e-2 * naive_jump
    assert abs(after - before) < 1e-2 * naive_jump


def test_validation_names_the_field():
    with pytest.raises(ConfigError, match=r"gains\.left_hip\.kp = -1\.0 is outside"):
        validate_gains([-1.0, 0, 0, 1, 1, 10], "left_hip")
    with pytest.raises(ConfigError, match=r"gains\.j2\.n"):
        validate_gains([1.0, 0, 0, 1, 1, 0.0], "j2")
    with pytest.raises(ConfigError, match=r"gains\.j1\.b"):
        PIDController([1.0, 0, 0, 1.5, 1, 10], joint="j1")
    with pytest.raises(ConfigError, match=r"gains\.knee"):
        validate_gains([1.0, 2.0], "knee")
    with pytest.raises(ConfigError, match="anti_windup"):
        PIDConfig(anti_windup="integrator_off")
    with pytest.raises(ConfigError, match="u_min"):
        PIDConfig(1.0, -1.0)
