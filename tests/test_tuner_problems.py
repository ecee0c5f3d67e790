"""Tuning problems: RAX-1 and LLE joints on the shared batched closed loop."""

from __future__ import annotations

import numpy as np
import pytest

import exo_tuner
from exo_sim.errors import ConfigError
from exo_sim.pid import PIDGains
from exo_tuner.problems import LLE_TABLE8, RAX1_BOUNDS, make_problem


@pytest.fixture(scope="module")
def hip():
    return make_problem("lle", "left_hip", "rmse", t_final=1.5)


def test_lle_design_vector_uses_from_filtered(hip):
    x = np.array(LLE_TABLE8["hip"])
    np.testing.assert_allclose(hip.gains(x), PIDGains.from_filtered(*x).as_array())
    assert hip.variables == ("kp", "ki", "kd", "n") and hip.bounds.shape == (4, 2)
    G = hip.gains_batch(np.vstack([x, 2 * x]))
    assert G.shape == (2, 2, 6)
    np.testing.assert_allclose(G[:, 1], np.repeat(hip.hold_gains[1:2], 2, axis=0))


def test_cost_only_path_matches_full_series(hip):
    from exo_sim import metrics

    rng = np.random.default_rng(0)
    X = np.vstack([LLE_TABLE8["hip"], hip.bounds[:, 0] + rng.random((3, 4)) *
                   (hip.bounds[:, 1] - hip.bounds[:, 0]) * 0.2])
    costs = hip.objective(X)
    for x, c in zip(X, costs, strict=True):
        res = hip.simulate(x)
        e = res.e[0, :, hip.joint_index]
        assert c == pytest.approx(float(metrics.rmse(e)), rel=1e-9)
    for name in ("ise", "iae", "itse", "itae"):
        p = make_problem("lle", "left_hip", name, t_final=1.5)
        assert np.all(np.isfinite(p.objective(X)))


def test_rax1_table5_bounds_and_fixed_n():
    for joint, n in (("j1", 100.0), ("j2", 200.0)):
        p = make_problem("rax1", joint, "iae")
        np.testing.assert_array_equal(p.bounds, RAX1_BOUNDS[joint])
        assert p.variables == ("kp", "ki", "kd", "b", "c")
        g = p.gains([1, 2, 3, 0.5, 0.6])
        np.testing.assert_array_equal(g, [1, 2, 3, 0.5, 0.6, n])
    assert RAX1_BOUNDS["j2"][0, 1] == 20.0 and RAX1_BOUNDS["j1"][0, 1] == 10.0


def _rax1_j1_poles(k):
    # 31.66/s^2 with Kp + Ki/s + Kd N s/(s+N): independent continuous-time check
    kp, ki, kd, _, _, n = k
    a = 31.66
    return np.roots([1.0, n, a * (kp + kd * n), a * (kp * n + ki), a * ki * n])


def test_unstable_candidate_is_never_best():
    p = make_problem("rax1", "j1", "iae", t_final=2.0)
    stable = np.array([10.0, 1.0, 5.0, 1.0, 1.0])
    unstable = np.array([0.01, 10.0, 0.01, 1.0, 1.0])
    assert p.is_stable(stable) and not p.is_stable(unstable)
    assert np.all(_rax1_j1_poles(p.gains(stable)).real < 0)
    assert np.any(_rax1_j1_poles(p.gains(unstable)).real > 0)
    assert p.growth_rate(unstable) > 0 > p.growth_rate(stable)

    # A cost that prefers the unstable corner (high Ki, low Kp and Kd): the verify hook
    # rejects every unstable would-be best, so the reported best is stable.
    def lure(X):
        return X[:, 0] + X[:, 2] - X[:, 1]

    rejected = 0
    for algo in ("abc", "pso", "abbo[blend]"):
        res = exo_tuner.minimise(lure, p.bounds, algo, seed=0, iterations=15, population=10,
                                 verify=p.is_stable)
        k = p.gains(res.x)
        assert np.isfinite(res.cost) and p.is_stable(res.x)
        assert np.all(_rax1_j1_poles(k).real < 0)
        rejected += res.settings["rejected_by_verify"]
    assert rejected > 0  # the lure did pull the searches into the unstable corner
    res = exo_tuner.tune(p, "pso", iterations=8, population=10, seed=0)
    assert np.isfinite(res.cost) and p.is_stable(res.x)
    assert res.cost == pytest.approx(p.objective(res.x[None])[0])


def test_ms_matches_an_independent_computation_and_constrains():
    import control

    x = np.array([7.229, 10.0, 0.5594, 0.9999, 0.7415])  # 000_ Table 7 ABC/IAE, j2
    free = make_problem("rax1", "j2", "iae")
    ms = float(free.sensitivity_peaks(x[None])[0])
    # eq. 9: G2 = 6.376 / (s^2 + 25.86); C = Kp + Ki/s + Kd N s/(s + N), N = 200
    g = free.gains(x)
    C = control.tf([g[0] + g[2] * g[5], g[0] * g[5] + g[1], g[1] * g[5]], [1.0, g[5], 0.0])
    P = control.tf([6.376], [1.0, 0.0, 25.86])
    w = np.logspace(-2, 4, 200_001)
    ref = np.max(np.abs(1.0 / (1.0 + C(1j * w) * P(1j * w))))
    assert ms == pytest.approx(ref, rel=1e-3)
    c_free = free.objective(x[None])[0]
    assert make_problem("rax1", "j2", "iae", ms_max=ms * 1.01).objective(x[None])[0] == c_free
    assert make_problem("rax1", "j2", "iae", ms_max=ms * 0.99).objective(x[None])[0] == np.inf
    unstable = np.array([[20.0, 20.0, 0.01, 1.0, 1.0]])
    assert not free.is_stable(unstable[0]) and free.sensitivity_peaks(unstable)[0] == np.inf


def test_gait_and_exercise_references():
    g = make_problem("lle", "right_knee", "rmse", reference="gait", t_final=1.0)
    assert g.r.shape == (1000, 2) and g.plant.joint_names == ("right_hip", "right_knee")
    assert np.isfinite(g.objective(np.array([LLE_TABLE8["knee"]]))).all()
    e = make_problem("rax1", "j2", "itae", reference="exercise", t_final=2.0)
    assert np.ptp(e.r[:, 1]) > 0.1 and np.ptp(e.r[:, 0]) == 0.0


def test_tune_improves_on_random_candidates(hip):
    rng = np.random.default_rng(1)
    lo, hi = hip.bounds.T
    rand = hip.objective(lo + rng.random((10, 4)) * (hi - lo))
    res = exo_tuner.tune(hip, "abc", iterations=4, population=10, seed=2)
    assert res.cost <= np.min(rand[np.isfinite(rand)])
    assert res.gains.shape == (6,) and res.nfev <= 5 * 10 + 4


@pytest.mark.parametrize(("args", "kwargs", "field"), [
    (("walker", "j1"), {}, "robot"),
    (("rax1", "j3"), {}, "joint"),
    (("lle", "left_ankle"), {}, "joint"),
    (("rax1", "j1", "mse"), {}, "objective"),
    (("rax1", "j1"), {"reference": "gait"}, "reference"),
    (("lle", "left_hip"), {"reference": "exercise"}, "reference"),
    (("lle", "left_hip"), {"bounds": [[0, 1]] * 3}, "bounds"),
    (("lle", "left_hip"), {"bounds": [[0, 1], [0, 1], [0, 1], [0, 5]]}, "bounds.n"),
    (("rax1", "j1"), {"ms_max": 0.5}, "ms_max"),
    (("rax1", "j1"), {"model": "quantum"}, "model"),
])
def test_bad_problem_input(args, kwargs, field):
    with pytest.raises(ConfigError) as ei:
        make_problem(*args, **kwargs)
    assert ei.value.field == field


def test_lle_knee_steps_into_flexion_with_the_metrics_of_the_opposite_step():
    """The default knee step is −0.5 rad (inside the knee ROM, −2.0…0.1 rad, docs/models.md).

    The leg is odd-symmetric in (q, i, U) about rest, so the step of the opposite sign
    gives the mirror response: the same costs and the same step metrics.
    """
    down = make_problem("lle", "left_knee", "iae", t_final=1.5)
    up = make_problem("lle", "left_knee", "iae", t_final=1.5, step=0.5)
    assert down.settings["step"] == -0.5 and up.settings["step"] == 0.5
    knee = down.plant.limits[down.joint_index]
    assert knee.q_min <= down.r[-1, down.joint_index] <= knee.q_max
    assert not knee.q_min <= up.r[-1, up.joint_index] <= knee.q_max
    X = np.array([LLE_TABLE8["knee"], [20.0, 5.0, 1.0, 80.0]])
    np.testing.assert_allclose(down.objective(X), up.objective(X), rtol=1e-9)
    y_down = down.simulate(X[0]).q[0][:, down.joint_index]
    y_up = up.simulate(X[0]).q[0][:, up.joint_index]
    np.testing.assert_allclose(y_down, -y_up, atol=1e-12)
    m_down, m_up = down.metrics(X[0], ms=False), up.metrics(X[0], ms=False)
    for key in ("overshoot", "rise_time", "settling_time", "iae", "disturbance_overshoot"):
        assert m_down[key] == pytest.approx(m_up[key], rel=1e-6, abs=1e-12), key
    assert make_problem("lle", "left_hip", t_final=1.5).settings["step"] == 0.5
