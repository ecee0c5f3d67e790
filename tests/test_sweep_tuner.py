"""The tuner node's ``scheduler`` setting (pure logic of exo_tuner.service, no ROS):
the per-joint searches on a Dask cluster give the in-process gains; bad addresses refused.

The cluster is a LocalCluster of worker processes on 127.0.0.1, without a dashboard,
started and closed by the test.
"""

from __future__ import annotations

import numpy as np
import pytest

from exo_sim.errors import ConfigError
from exo_tuner import service as ts


def _settings(**kw) -> ts.TunerSettings:
    raw = {k: s.default for k, s in ts.SETTINGS.items()}
    raw.update(population=4, iterations=2, push=False, **kw)
    return ts.settings_from_params(raw)


def test_scheduler_setting_is_checked() -> None:
    assert ts.check_setting("scheduler", "") == ""
    assert ts.check_setting("scheduler", "10.0.0.5:8786") == "tcp://10.0.0.5:8786"
    assert ts.check_setting("scheduler", "tcp://h:8786") == "tcp://h:8786"
    for bad in ("nonsense", "tcp://host:", "tcp://host:99999", 8786):
        with pytest.raises(ConfigError, match=r"^scheduler "):
            ts.check_setting("scheduler", bad)


def test_unreachable_scheduler_is_a_clear_error() -> None:
    info = ts.plant_info_from_params({"robot": "rax1_linear", "rate_hz": 1000.0})
    st = _settings(scheduler="tcp://127.0.0.1:9", service_timeout=1.0)
    gains = ts.warm_gains(info.robot, info.controlled)
    with pytest.raises(ConfigError, match=r"^scheduler = 'tcp://127.0.0.1:9'"):
        ts.run_tuning(st, info, ts.check_joints(st, info), gains)


@pytest.mark.timeout(600)
def test_searches_on_a_cluster_give_the_in_process_gains() -> None:
    from distributed import LocalCluster

    info = ts.plant_info_from_params({"robot": "lle", "rate_hz": 1000.0})
    gains = ts.warm_gains(info.robot, info.controlled)
    local = _settings()
    joints = ts.check_joints(local, info)
    assert len(joints) == 4  # two legs: two chains of two dependent searches
    here = ts.run_tuning(local, info, joints, gains)
    progress: list[dict] = []
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=None) as cluster:
        remote = ts.run_tuning(_settings(scheduler=cluster.scheduler_address), info, joints,
                               gains, on_progress=progress.append)
    assert not remote.cancelled and list(remote.joints) == list(here.joints)
    for j in joints:
        a, b = here.joints[j], remote.joints[j]
        assert (a.success, a.message, a.nfev, a.nit) == (b.success, b.message, b.nfev, b.nit)
        if a.gains is None:
            assert b.gains is None
        else:
            np.testing.assert_array_equal(a.gains, b.gains)
            np.testing.assert_array_equal(a.x, b.x)
        assert {k: v for k, v in a.metrics.items() if v == v} == \
            {k: v for k, v in b.metrics.items() if v == v}
        assert {k: v for k, v in a.metrics_in_use.items() if v == v} == \
            {k: v for k, v in b.metrics_in_use.items() if v == v}
    assert any(r.success for r in remote.joints.values())  # not a comparison of failures
    # the knee of each leg was searched against its hip's new gains (or those in use)
    for side in ("left", "right"):
        hip = remote.joints[f"{side}_hip"]
        held = gains[f"{side}_hip"] if hip.gains is None else hip.gains
        assert remote.problems[f"{side}_knee"]["hold_gains"][0] == list(held)
    done = [p for p in progress if "joint" in p]
    assert sorted(p["joint"] for p in done) == sorted(joints)
    assert done[-1]["evaluations"] == remote.nfev
