"""Batched closed loop: node-graph equivalence, dt → 0 limit, steady state, costs, errors."""

from __future__ import annotations

import control
import numpy as np
import pytest

from exo_sim import metrics
from exo_sim.closed_loop import simulate, simulate_costs, stack_gains
from exo_sim.errors import ConfigError
from exo_sim.pid import PIDConfig, PIDController, PIDGains
from exo_sim.plants import LLE, LLELeg
from exo_sim.plants.lti import LTIPlant

DT = 1e-3
HIP = PIDGains.from_filtered(0.633, 3.8251, 6.9418, 38.6768)
KNEE = PIDGains.from_filtered(0.3141, 1.3625, 2.7641, 68.1906)


def _graph(plant, gains, r, dt, dist=None, configs=None):
    """The node graph's arithmetic: Plant.step + one PIDController per joint."""
    nj = plant.n_joints
    configs = configs or [PIDConfig.symmetric(lim.u_max) for lim in plant.limits]
    x = plant.initial_state()
    ctrl = [PIDController(gains[j], dt, configs[j]) for j in range(nj)]
    for j, c in enumerate(ctrl):
        c.reset(plant.positions(x)[j])
    q, u = [], []
    for k in range(r.shape[0]):
        y = plant.positions(x)
        uk = np.array([ctrl[j].step(r[k, j], y[j]).u for j in range(nj)])
        q.append(y)
        u.append(uk)
        x = plant.step(x, uk + (0.0 if dist is None else dist[k]), dt)
    return np.array(q), np.array(u)


def test_batched_engine_equals_node_graph_arithmetic():
    plant = LLE()
    rng = np.random.default_rng()
    n = 250
    r = np.column_stack([np.full(n, 0.3), np.full(n, -0.4), np.full(n, 0.1), np.zeros(n)])
    dist = np.zeros((n, 4))
    dist[150:, 2] = -2.0
    base = np.array([HIP.as_array(), KNEE.as_array(), HIP.as_array(), KNEE.as_array()])
    batch = base[None] * rng.uniform(0.5, 3.0, (5, 4, 6))
    batch[..., 3:5] = rng.uniform(0.2, 1.0, (5, 4, 2))
    res = simulate(plant, batch, r, DT, disturbance=dist)
    for c in (0, 4):
        q, u = _graph(plant, batch[c], r, DT, dist)
        np.testing.assert_allclose(res.q[c], q, rtol=0, atol=1e-12)
        np.testing.assert_allclose(res.u[c], u, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(res.e, r[None] - res.q)


def test_candidate_results_do_not_depend_on_the_batch():
    plant = LLELeg()
    rng = np.random.default_rng()
    g = stack_gains([HIP, KNEE])
    batch = np.repeat(g, 37, axis=0) * rng.uniform(0.5, 2.0, (37, 2, 6))
    batch[..., 3:5] = 1.0
    r = np.zeros((400, 2))
    r[:, 0] = 0.5
    all_costs = simulate_costs(plant, batch, r, DT)
    for c in (0, 17, 36):
        alone = simulate_costs(plant, batch[c:c + 1], r, DT)
        np.testing.assert_allclose(alone.ise[0], all_costs.ise[c], rtol=1e-9)
        np.testing.assert_allclose(alone.overshoot[0, 0], all_costs.overshoot[c, 0], rtol=1e-9)


def _continuous_step(g: PIDGains, t):
    """python-control: y for a unit step of r on 1/(s+1)^3 under the continuous 2-DOF PID."""
    s = control.tf("s")
    P = 1 / (s + 1) ** 3
    d = g.kd * g.n * s / (s + g.n)
    c_r = g.kp * g.b + g.ki / s + g.c * d
    c_y = g.kp + g.ki / s + d
    T = control.minreal(P * c_r / (1 + P * c_y), verbose=False)
    return control.forced_response(T, t, np.ones_like(t)).outputs


def test_discrete_pid_converges_to_continuous_closed_loop():
    plant = LTIPlant.from_tf([1.0], [1.0, 3.0, 3.0, 1.0])
    g = PIDGains(1.2, 0.6, 0.5, 0.6, 0.4, 20.0)
    errors = []
    for dt in (1e-2, 1e-3, 1e-4):
        n = int(round(10.0 / dt))
        t = np.arange(n) * dt
        res = simulate(plant, g.as_array()[None, None], np.ones((n, 1)), dt)
        errors.append(np.abs(res.q[0, :, 0] - _continuous_step(g, t)).max())
    assert errors[2] < 2e-3
    assert errors[0] > errors[1] > errors[2]
    assert errors[1] / errors[2] > 5.0  # first order in dt (ZOH + forward-Euler integrator)


def test_pid_on_lle_reaches_the_setpoint():
    plant = LLELeg()
    n = 8000
    r = np.zeros((n, 2))
    r[:, 0] = 0.5
    r[:, 1] = -0.5
    res = simulate(plant, stack_gains([HIP, KNEE]), r, DT)
    np.testing.assert_allclose(res.q[0, -1], [0.5, -0.5], atol=1e-3)
    assert not res.unstable[0]


def test_costs_match_the_time_series():
    plant = LLELeg()
    n = 3000
    r = np.zeros((n, 2))
    r[:, 0] = 0.5
    dist = np.zeros((n, 2))
    dist[2000:, 0] = 1.0
    g = np.repeat(stack_gains([HIP, KNEE]), 3, axis=0) * np.array([1.0, 1.5, 0.7])[:, None, None]
    g[..., 3:5] = 1.0
    res = simulate(plant, g, r, DT, disturbance=dist)
    cost = simulate_costs(plant, g, r, DT, disturbance=dist)
    # every cost is exo_sim.metrics' definition of the same metric on the time series
    e, t = res.e, res.t
    for name, fn in (("ise", metrics.ise), ("iae", metrics.iae), ("itse", metrics.itse),
                     ("itae", metrics.itae)):
        np.testing.assert_allclose(getattr(cost, name), fn(t, e, axis=1), rtol=1e-12,
                                   atol=1e-15, err_msg=name)
    np.testing.assert_allclose(cost.rmse, metrics.rmse(e, axis=1), rtol=1e-12)
    np.testing.assert_allclose(cost.me, metrics.max_error(e, axis=1), rtol=1e-12)
    np.testing.assert_allclose(cost.ae, metrics.mean_abs_error(e, axis=1), rtol=1e-12)
    np.testing.assert_allclose(cost.disturbance_peak, np.abs(e[:, 2000:]).max(1), rtol=1e-12)
    q = res.q[:, :, 0]
    info = metrics.step_info(t, q, 0.5, q[:, 0])
    np.testing.assert_allclose(cost.overshoot[:, 0], info.overshoot, rtol=1e-9)
    np.testing.assert_allclose(cost.settling_time[:, 0], info.settling_time, atol=1e-12)
    np.testing.assert_allclose(cost.rise_time[:, 0], info.rise_time, atol=1e-12)
    assert np.isinf(cost.settling_time[2, 0]) == np.isinf(info.settling_time[2])
    assert np.all(np.isnan(cost.overshoot[:, 1]))  # the knee has no step


def test_divergence_is_flagged():
    plant = LTIPlant.from_tf([1.0], [1.0, -3.0])  # unstable open loop: 0.1·e^{3t}
    g = np.array([[[0.0, 0.0, 0.0, 1.0, 1.0, 1.0]], [[8.0, 2.0, 0.0, 1.0, 1.0, 1.0]]])
    r = np.ones((3000, 1))
    res = simulate(plant, g, r, DT, x0=[0.1])
    assert res.unstable.tolist() == [True, False]
    assert np.isnan(res.q[0, -1, 0]) and np.isfinite(res.q[1]).all()
    cost = simulate_costs(plant, g, r, DT, x0=[0.1])
    assert np.isinf(cost.ise[0, 0]) and np.isfinite(cost.ise[1, 0])


def test_bad_input_names_the_field():
    plant = LLELeg()
    g = stack_gains([HIP, KNEE])
    r = np.zeros((10, 2))
    with pytest.raises(ConfigError, match="gains"):
        simulate(plant, np.zeros((1, 3, 6)), r, DT)
    with pytest.raises(ConfigError, match=r"\br\b"):
        simulate(plant, g, np.zeros((10, 3)), DT)
    with pytest.raises(ConfigError, match="disturbance"):
        simulate(plant, g, r, DT, disturbance=np.zeros((9, 2)))
    bad = np.repeat(g, 100, axis=0)
    bad[77, 1, 2] = -3.0
    with pytest.raises(ConfigError, match=r"gains\.left_knee\.kd = -3"):
        simulate_costs(plant, bad, r, DT)
    with pytest.raises(ConfigError, match="dt"):
        simulate(plant, g, r, 0.0)
