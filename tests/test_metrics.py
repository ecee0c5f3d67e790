"""Metrics: agreement with python-control, analytic integrals, batching, eq. 23."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest

from exo_sim import metrics as m
from exo_sim.errors import ConfigError

SYSTEMS = [
    # (num, den): 2nd-order under-, well- and over-damped, one with a zero, one 3rd-order
    ([4.0], [1.0, 1.2, 4.0]),
    ([25.0], [1.0, 7.0, 25.0]),
    ([1.0], [1.0, 2.4, 1.0]),
    ([3.0, 9.0], [1.0, 2.0, 9.0]),
    ([1.0], [1.0, 3.0, 3.0, 1.0]),
]
T = np.linspace(0.0, 20.0, 8001)


def _step(num, den):
    sys = ct.tf(num, den)
    return sys, ct.step_response(sys, T).outputs


@pytest.mark.parametrize(("num", "den"), SYSTEMS)
def test_step_metrics_equal_control_step_info(num, den):
    sys, y = _step(num, den)
    ref = ct.step_info(sys, T=T)
    got = m.step_info(T, y, setpoint=1.0, y0=0.0, interpolate=False)
    assert got.overshoot == pytest.approx(ref["Overshoot"], rel=1e-12, abs=1e-12)
    assert got.rise_time == pytest.approx(ref["RiseTime"], rel=1e-12)
    assert got.settling_time == pytest.approx(ref["SettlingTime"], rel=1e-12)
    assert got.peak == pytest.approx(ref["Peak"], rel=1e-12)
    assert got.peak_time == pytest.approx(ref["PeakTime"], rel=1e-12)


@pytest.mark.parametrize(("num", "den"), SYSTEMS)
def test_interpolated_step_metrics_within_one_sample_of_control(num, den):
    sys, y = _step(num, den)
    ref = ct.step_info(sys, T=T)
    dt = T[1] - T[0]
    assert m.rise_time(T, y, 1.0, 0.0, interpolate=True) == pytest.approx(ref["RiseTime"],
                                                                           abs=2 * dt)
    assert m.settling_time(T, y, 1.0, 0.0, interpolate=True) == pytest.approx(
        ref["SettlingTime"], abs=dt)


def test_underdamped_overshoot_matches_analytic_formula():
    for zeta in (0.2, 0.5, 0.8):
        _, y = _step([9.0], [1.0, 6.0 * zeta, 9.0])
        expected = 100.0 * np.exp(-np.pi * zeta / np.sqrt(1.0 - zeta**2))
        assert m.overshoot(y, 1.0) == pytest.approx(expected, rel=1e-4)


def test_step_metrics_invariant_to_offset_scale_and_direction():
    _, y = _step(*SYSTEMS[0])
    base = m.step_info(T, y, 1.0, 0.0)
    for y0, size in [(0.3, 0.5), (-1.0, -2.0), (2.0, -0.25)]:
        got = m.step_info(T, y0 + size * y, y0 + size, y0)
        assert got.overshoot == pytest.approx(base.overshoot, rel=1e-9)
        assert got.rise_time == pytest.approx(base.rise_time, rel=1e-9)
        assert got.settling_time == pytest.approx(base.settling_time, rel=1e-9)
        assert got.steady_state_error == pytest.approx(-size * (y[-1] - 1.0), abs=1e-12)


def test_batch_axes_and_time_axis_argument():
    ys = np.stack([_step(n, d)[1] for n, d in SYSTEMS])  # (5, n)
    batch = m.step_info(T, ys, 1.0, 0.0)
    for k in range(len(SYSTEMS)):
        one = m.step_info(T, ys[k], 1.0, 0.0)
        assert batch.overshoot[k] == pytest.approx(one.overshoot)
        assert batch.rise_time[k] == pytest.approx(one.rise_time)
        assert batch.settling_time[k] == pytest.approx(one.settling_time)
    # closed-loop layout (n_cand, n_steps, n_joints): time on axis 1, per-joint setpoints
    q = np.stack([ys[:2].T, 2.0 * ys[2:4].T])  # (2, n, 2)
    os_ = m.overshoot(q, setpoint=np.array([[1.0, 1.0], [2.0, 2.0]]), y0=0.0, axis=1)
    assert os_.shape == (2, 2)
    assert os_[1, 0] == pytest.approx(batch.overshoot[2])
    e = 1.0 - q
    assert m.iae(T, e, axis=1).shape == (2, 2)
    assert m.rmse(e, axis=1)[0, 1] == pytest.approx(m.rmse(1.0 - ys[1]))


def test_unsettled_and_never_rising_are_longer_than_the_record():
    t = np.linspace(0.0, 10.0, 1001)
    y = 1.0 - np.cos(2.0 * t)  # oscillates between 0 and 2 forever
    assert m.settling_time(t, y, 1.0, 0.0) == np.inf
    y_slow = 0.5 * (1.0 - np.exp(-t))  # never reaches 90 %
    assert m.rise_time(t, y_slow, 1.0, 0.0) == np.inf
    assert m.settling_time(t, np.ones_like(t), 1.0, 0.0) == 0.0  # always in the band


@pytest.mark.parametrize("a", [1.0, 2.5])
def test_error_integrals_on_exponential(a):
    t = np.linspace(0.0, 40.0 / a, 40001)
    e = -np.exp(-a * t)
    assert m.ise(t, e) == pytest.approx(1.0 / (2 * a), rel=1e-6)
    assert m.iae(t, e) == pytest.approx(1.0 / a, rel=1e-6)
    assert m.itse(t, e) == pytest.approx(1.0 / (4 * a**2), rel=1e-6)
    assert m.itae(t, e) == pytest.approx(1.0 / a**2, rel=1e-6)


def test_sample_statistics_on_a_sine():
    amp = 0.3
    t = np.linspace(0.0, 4.0, 40000, endpoint=False)  # whole periods
    e = amp * np.sin(2 * np.pi * t)
    assert m.rmse(e) == pytest.approx(amp / np.sqrt(2), rel=1e-9)
    assert m.max_error(e) == pytest.approx(amp, rel=1e-6)
    assert m.mean_abs_error(e) == pytest.approx(2 * amp / np.pi, rel=1e-6)


def test_disturbance_overshoot_analytic():
    t = np.linspace(0.0, 10.0, 100001)
    td, d = 5.0, 0.2
    s = np.clip(t - td, 0.0, None)
    y = 1.0 + d * s * np.exp(-s)  # peak d/e at one second after the load step
    expected = 100.0 * d / np.e / 1.0
    assert m.disturbance_overshoot(t, y, 1.0, td, scale=1.0) == pytest.approx(expected, rel=1e-6)
    assert m.disturbance_overshoot(t, y, 1.0, td, scale=0.5) == pytest.approx(2 * expected)


@pytest.mark.parametrize(
    ("num", "den", "k"), [([1.0], [1.0, 1.0, 0.0], 2.0), ([1.0], [1, 3, 3, 1], 4.0)]
)
def test_sensitivity_peak_equals_inverse_stability_margin(num, den, k):
    L = k * ct.tf(num, den)
    w = np.logspace(-3, 3, 200001)
    L_jw = L(1j * w)
    sm = ct.stability_margins(L)[2]  # min |1 + L|
    assert m.sensitivity_peak(L_jw) == pytest.approx(1.0 / sm, rel=1e-4)
    batch = m.sensitivity_peak(np.stack([L_jw, 0.5 * L_jw]))
    assert batch.shape == (2,) and batch[1] < batch[0]


def test_normalise_eq_23_properties():
    rng = np.random.default_rng()
    v = rng.uniform(0.1, 10.0, size=(7, 3))
    n = m.normalise(v)
    np.testing.assert_allclose(n.max(axis=0), 1.0)
    lo, hi = v.min(axis=0), v.max(axis=0)
    np.testing.assert_allclose(n.min(axis=0), 0.01 * lo / (hi - 0.99 * lo))
    np.testing.assert_allclose(m.normalise(5.0 * v), n)  # scale invariant
    assert np.all(n > 0.0)  # delta keeps the best entry off zero
    np.testing.assert_allclose(m.normalised_average(v), n.mean(axis=1))
    assert not m.normalise(np.zeros((3, 2))).any()


def test_normalised_average_reading_of_table_8():
    """000_… Table 8 joint 1: our reading of eq. 23 gives the printed IAE averages."""
    table = np.array(  # best cost, OS %, RT s, ST s, disturbance OS %, Ms; PSO/ABC x 4 costs
        [
            [0.219, 3.1780, 0.0641, 0.3, 6.6, 1.24],
            [0.16375, 0.0, 0.0750, 0.15, 6.5, 1.23],
            [0.0292, 6.8484, 0.0349, 0.9244, 6.5, 1.37],
            [0.0283, 4.9856, 0.0360, 0.1058, 6.4, 1.37],
            [0.1065, 7.7363, 0.0345, 0.254, 5.5, 1.38],
            [0.1457, 6.5768, 0.0350, 0.1217, 6.4, 1.37],
            [1.8319, 17.2245, 0.0958, 0.9244, 7.7, 1.15],
            [1.7792, 1.8361, 0.2748, 0.4130, 10.2, 1.11],
        ]
    )
    printed = np.array([0.2326, 0.1643, 0.4346, 0.2476, 0.3771, 0.2762, 0.6496, 0.5541])
    got = m.normalised_average(table)
    assert np.argmin(got) == np.argmin(printed) == 1  # ABC-IAE is the best
    assert np.median(np.abs(got - printed)) < 0.01


def test_bad_inputs_raise_config_error():
    t = np.linspace(0.0, 1.0, 11)
    with pytest.raises(ConfigError, match="setpoint"):
        m.overshoot(np.zeros(11), 0.0, 0.0)
    with pytest.raises(ConfigError, match="^t "):
        m.iae(t[:-1], np.zeros(11))
    with pytest.raises(ConfigError, match="^t "):
        m.ise(t[::-1], np.zeros(11))
    with pytest.raises(ConfigError, match="^e "):
        m.rmse([0.0, np.nan])
    with pytest.raises(ConfigError, match="threshold"):
        m.settling_time(t, t, 1.0, 0.0, threshold=-0.1)
    with pytest.raises(ConfigError, match="t_disturbance"):
        m.disturbance_overshoot(t, t, 1.0, 5.0, 1.0)


def test_tracking_overshoot_and_error_settling_time():
    t = np.linspace(0.0, 10.0, 10001)
    r = 0.5 * (1.0 - np.cos(t))  # spans [0, 1]
    excess = 0.05 * np.exp(-t) * np.sin(5.0 * t)
    y = r + excess
    exc = max(y.max() - r.max(), r.min() - y.min(), 0.0)
    assert m.tracking_overshoot(y, r) == pytest.approx(100.0 * exc / np.ptp(r))
    assert m.tracking_overshoot(r, r) == 0.0
    assert np.isnan(m.tracking_overshoot(r, np.ones_like(r)))
    # |e| = 0.05 e^{-t}|sin 5t|: the last exit from a 0.01 band is before ln(5) s
    ts = m.error_settling_time(t, r - y, 0.01)
    assert 0.5 < ts < np.log(5.0) + 1e-3
    assert np.all(np.abs(excess[t >= ts]) < 0.01)
    assert m.error_settling_time(t, np.zeros_like(t), 0.01) == 0.0
    assert m.error_settling_time(t, np.ones_like(t), 0.01) == np.inf
    batch = m.tracking_overshoot(np.stack([y, r]).T, np.stack([r, r]).T, axis=0)
    assert batch.shape == (2,) and batch[1] == 0.0


def test_step_instant_and_the_reason_for_non_steps():
    assert m.step_instant(np.full(5, 0.3)) == 0
    assert m.step_instant([0.0, 0.0, 0.5, 0.5]) == 2
    assert m.step_instant([0.0, 0.5, 0.0]) is None
    assert m.step_metrics_reason([0.0, 0.0, 0.5]) is None
    assert "not a step" in m.step_metrics_reason(np.sin(np.linspace(0, 3, 50)))


def test_percentiles_equal_numpys_bit_for_bit():
    """exo_sim.metrics.percentiles against numpy's own np.percentile (method 'linear'),
    on samples of every size from 1 to 3,000, scales over 12 decades, ties included."""
    from exo_sim.metrics import percentiles

    rng = np.random.default_rng(7)
    for _ in range(2000):
        n = int(rng.integers(1, 3000))
        x = rng.normal(size=n) * 10 ** rng.uniform(-6, 6)
        if rng.random() < 0.2:
            x = np.round(x, 1)  # ties
        q = [0.0, 100.0, 50.0, 99.0, *rng.uniform(0, 100, size=4)]
        assert np.array_equal(percentiles(x, q), np.percentile(x, q))


def test_percentiles_refuse_empty_and_out_of_range():
    from exo_sim.errors import ConfigError
    from exo_sim.metrics import percentiles

    with pytest.raises(ConfigError, match="empty"):
        percentiles([], 50)
    with pytest.raises(ConfigError, match=r"\[0, 100\]"):
        percentiles([1.0, 2.0], [50, 101])
