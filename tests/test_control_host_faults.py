"""Faults with real processes, the graph composed in one control host.

- e-stop then reset: tests/test_faults.py's own test, run on the host (its ``start_graph``
  swapped for one that starts the host with the same node parameters), so both
  deployments pass the very same assertions (zero input in ESTOP, no jump at the reset,
  each PID's reference restarting from the measured position);
- a reference beyond the range of motion: clamped to the soft ROM by each hosted PID's
  guard, the position never leaves the ROM. (In the host the reference comes from the
  hosted trajectory in memory; a rogue ``/exo/reference`` publisher is foreign and cannot
  reach the controllers, so the request beyond the ROM is made with a soft margin that
  the gait's knee range exceeds.)
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import test_faults as tf
from graph_helpers import NodeGroup, write_params_file
from test_faults import client, graph  # noqa: F401 - the fixtures of test_faults

from exo_sim.plants import make_plant
from exo_sim.references import GaitReference, reference_array

pytestmark = pytest.mark.timeout(420)
HOST_CMD = [sys.executable, "-m", "exo_ros.nodes.control_host"]


def start_composed(
    g: NodeGroup,
    robot: str,
    joints,
    gains: Path,
    *,
    plant: dict,
    pid: dict | None = None,
    trajectory: dict | None = None,
    pid_per_joint: dict | None = None,
) -> None:
    """``test_faults.start_graph`` for the control host: the same parameters per node, one
    process labelled ``plant_sim`` (its end is the plant's end)."""
    assert trajectory is not None, "the host always hosts its trajectory node"
    common = {"robot": robot, "rate_hz": plant["rate_hz"], "mode": plant.get("mode", "lockstep")}
    sections = {
        "plant_sim": {**common, **plant},
        "trajectory": {"robot": robot, "rate_hz": plant["rate_hz"], **trajectory},
        "control_host": {},
    }
    for j in joints:
        sections[f"pid_{j}"] = {
            **common, "joint": j, **(pid or {}), **((pid_per_joint or {}).get(j, {})),
        }  # fmt: skip
    params = write_params_file(g.log_dir / "host_params.yaml", sections)
    g.start("plant_sim", params_files=[gains, params], cmd=HOST_CMD)


def test_estop_then_reset_without_a_jump_on_the_host(graph, client, tmp_path, monkeypatch):  # noqa: F811
    """The distributed graph's e-stop test, verbatim, on the host in real time at 1 kHz
    (in lockstep the host would finish the whole run before the e-stop call arrives)."""

    def realtime_host(g, robot, joints, gains, *, plant, **kw):
        start_composed(g, robot, joints, gains, plant={**plant, "mode": "realtime"}, **kw)

    monkeypatch.setattr(tf, "start_graph", realtime_host)
    tf.test_estop_then_reset_resumes_from_the_current_position_without_a_jump(
        graph, client, tmp_path
    )


def test_reference_beyond_the_rom_is_clamped_on_the_host(graph, client, tmp_path):  # noqa: F811
    rate, seconds, margin = 1000.0, 3.0, 0.25
    trace = tmp_path / "plant.npz"
    start_composed(
        graph,
        "lle",
        tf.LLE,
        tf.LLE_GAINS,
        plant={"rate_hz": rate, "duration": seconds, "trace_file": str(trace)},
        pid={"safety.soft_margin": margin},
        trajectory={"mode": "gait"},
    )
    assert graph.wait_exit("plant_sim", 300) == 0, graph.logs()
    d = tf.load_trace(trace)
    q = d["q"]
    n = q.shape[0]
    lim = make_plant("lle").limits
    _, raw, _ = reference_array(GaitReference(f=np.pi), 1.0 / rate, n)
    beyond = 0
    for i, j in enumerate(tf.LLE):
        lo, hi = lim[i].q_min + margin, lim[i].q_max - margin
        asked_out = (raw[:, i] < lo) | (raw[:, i] > hi)
        beyond += int(asked_out.sum())
        states = client.messages(f"/exo/{j}/controller_state")
        refs = np.array([m.data[1] for m in states])
        assert len(refs) > 0.9 * n, (j, len(refs))
        assert np.all(refs >= lo - 1e-12) and np.all(refs <= hi + 1e-12), (j, refs.min())
        if asked_out.any():
            assert np.any((refs == lo) | (refs == hi)), j  # it sat at the bound
        assert lim[i].q_min - 1e-9 <= q[:, i].min() and q[:, i].max() <= lim[i].q_max + 1e-9
    assert beyond > 0  # the gait did ask for references beyond the soft ROM
    clamped = [
        int(tf.kv(tf.last_status(client, f"pid_{j}")).get("reference_clamped", "0"))
        for j in tf.LLE
        if tf.last_status(client, f"pid_{j}") is not None
    ]
    assert sum(clamped) > 0
    assert tf.fault_statuses(client) == []  # clamping is not a fault
