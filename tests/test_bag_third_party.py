"""Every message of a recorded graph decodes in the third-party readers.

A real LLE lockstep graph (plant_sim, 4 pid_controller, trajectory, recorder, each its own
process over DDS) is recorded; then every message of the bag must decode with

- rclpy's ``deserialize_message`` (the installed type),
- mcap-ros2-support's decoder (from the schema text in the file),
- rosbags (``Stores.LATEST``), which requires the exact CDR length, reading the bag
  through its own ``rosbag2.Reader`` (its own reading of ``metadata.yaml`` too).

Before the fast-path encoders published the exact CDR content, rosbags refused every
``/exo/<joint>/command`` and ``/exo/reference`` with "CDR message size mismatch".
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from graph_helpers import NodeGroup, isolated_env
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import deserialize_message

from exo_msgs_py import topics
from exo_ros.nodes.recorder import import_msg_type

rosbags = pytest.importorskip("rosbags", reason="rosbags is in the test extra")
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

GAINS = Path(__file__).resolve().parents[1] / "exo_ros" / "config" / "lle_abbo_gains.yaml"


@pytest.fixture(scope="module")
def graph_bag(tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("third_party")
    joints = topics.joint_names("lle")
    base = {"robot": "lle", "rate_hz": 1000.0}
    with NodeGroup(env=isolated_env(), log_dir=tmp / "logs") as g:
        g.start("recorder", {"output_dir": str(tmp / "bags"), "bag_name": "gait",
                             "mode": "lockstep", "split_size_mb": 0.5})
        time.sleep(1.0)
        for j in joints:
            g.start("pid_controller", {**base, "joint": j, "mode": "lockstep"},
                    name=topics.pid_node_name(j), params_files=[GAINS])
        g.start("trajectory", {**base, "mode": "gait", "gait_freq": float(np.pi)})
        g.start("plant_sim", {**base, "mode": "lockstep", "duration": 1.0})
        assert g.wait_exit("plant_sim", 400) == 0, g.logs()
        time.sleep(0.5)
        codes = g.stop_all()
    assert codes["recorder"] == 0, g.logs()
    return tmp / "bags" / "gait"


# packages with no PyPI wheel, so no rclpy type to decode with: the recorder's derived /tf and
# /tf_static (tf2_msgs/msg/TFMessage) are decoded by rosbags and mcap-ros2-support only
NO_WHEEL = {"tf2_msgs"}


def test_every_message_decodes_in_rclpy_mcap_ros2_and_rosbags(graph_bag):
    store = get_typestore(Stores.LATEST)
    failures: dict[tuple[str, str], list[str]] = {}
    counts: dict[str, int] = {}
    with Reader(graph_bag) as reader:
        assert reader.ros_distro == "kilted"
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            decoders = [("rosbags", lambda d, c=conn: store.deserialize_cdr(d, c.msgtype))]
            if conn.msgtype.split("/")[0] not in NO_WHEEL:  # rclpy needs the Python type
                cls = import_msg_type(conn.msgtype)
                decoders.append(("rclpy", lambda d, cls=cls: deserialize_message(d, cls)))
            for name, decode in decoders:
                try:
                    decode(raw)
                except Exception as exc:  # noqa: BLE001 - collected and reported below
                    failures.setdefault((conn.topic, name), []).append(str(exc)[:120])
        meta_counts = {c.topic: c.msgcount for c in reader.connections}
    mcap_counts: dict[str, int] = {}
    for path in sorted(graph_bag.glob("*.mcap")):
        for m in read_ros2_messages(str(path), log_time_order=False):  # decodes each one
            mcap_counts[m.channel.topic] = mcap_counts.get(m.channel.topic, 0) + 1
    assert len(list(graph_bag.glob("*.mcap"))) > 1  # split: the test crosses files
    summary = {k: (len(v), v[0]) for k, v in failures.items()}
    assert not failures, summary
    assert counts == mcap_counts
    assert {t: n for t, n in meta_counts.items() if n} == counts
    for topic in ("/joint_states", "/exo/reference", "/exo/left_hip/command",
                  "/exo/left_hip/controller_state", "/clock"):
        assert counts.get(topic, 0) > 500, (topic, counts)
