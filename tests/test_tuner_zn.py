"""Ziegler-Nichols: ultimate gain and period by closed-loop simulation (shared engine)."""

from __future__ import annotations

import numpy as np
import pytest

from exo_sim.errors import ConfigError
from exo_tuner.zn import growth_ratio, oscillation_period, ziegler_nichols, zn_gains


def _lti(num, den):
    from exo_sim.plants.lti import LTIPlant

    return LTIPlant.from_tf(num, den)


def test_textbook_third_order_lag():
    plant = _lti([1.0], [1.0, 3.0, 3.0, 1.0])  # 1/(s+1)^3: Ku = 8, Tu = 2 pi / sqrt(3)
    res = ziegler_nichols(plant, plant.joint_names[0], dt=1e-3, t_final=30.0, k_min=0.1,
                          k_max=100.0, rtol=1e-4)
    u = res.ultimate
    assert u.exists, u.message
    assert u.ku == pytest.approx(8.0, rel=5e-3)  # ZOH at 1 kHz costs about 0.15 %
    assert u.tu == pytest.approx(2 * np.pi / np.sqrt(3), rel=5e-3)
    kp, ki, kd = zn_gains(u.ku, u.tu)
    np.testing.assert_allclose(res.gains, [kp, ki, kd, 1.0, 1.0, 100.0])


def test_zn_rule_matches_the_papers_zn_rows():
    # docs/models.md#zn: the RAX-1 paper's ZN gains fit the rule with Ku = 4.5, Tu = 2.1 (j1)
    # and Ku = 3.2, Tu = 1.4 (j2); Tables 6-7 print 2.7, 2.5714, 0.7087 and 1.92, 2.7429, 0.3360.
    np.testing.assert_allclose(zn_gains(4.5, 2.1), [2.7, 2.5714, 0.7087], atol=1e-4)
    np.testing.assert_allclose(zn_gains(3.2, 1.4), [1.92, 2.7429, 0.3360], atol=1e-4)


def test_first_order_has_no_ultimate_gain():
    plant = _lti([1.0], [1.0, 1.0])
    res = ziegler_nichols(plant, plant.joint_names[0], dt=1e-3, t_final=5.0, k_min=0.1,
                          k_max=100.0)
    assert not res.exists and res.gains is None and "stable for every K" in res.ultimate.message


def test_rax1_linear_joints_have_no_ultimate_gain():
    # G1 = 31.66/s^2 and G2 = 6.376/(s^2 + 25.86) oscillate without damping under any P gain.
    from exo_sim.plants import make_plant

    plant = make_plant("rax1_linear")
    for joint in ("j1", "j2"):
        res = ziegler_nichols(plant, joint, dt=1e-3, t_final=10.0, k_min=0.01, k_max=100.0)
        assert not res.exists and res.gains is None
        assert "not stable even at" in res.ultimate.message


def test_growth_ratio_and_period_on_synthetic_signals():
    dt = 1e-3
    t = np.arange(0, 40, dt)
    grow = np.exp(0.05 * t) * np.sin(2 * t)
    decay = np.exp(-0.05 * t) * np.sin(2 * t)
    g = growth_ratio(np.vstack([grow, decay, np.full_like(t, np.nan)]))
    assert g[0] > 1 > g[1] and g[2] == np.inf
    assert oscillation_period(np.sin(2 * t) + 3.0, dt) == pytest.approx(np.pi, rel=1e-4)
    assert np.isnan(oscillation_period(t, dt))


def test_bad_zn_input():
    with pytest.raises(ConfigError):
        zn_gains(-1.0, 2.0)
    plant = _lti([1.0], [1.0, 1.0])
    with pytest.raises(ConfigError, match="joint"):
        ziegler_nichols(plant, "nope", t_final=1.0)
