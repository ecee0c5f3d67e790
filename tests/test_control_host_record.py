"""The control host's in-host recorder (``control_host.record:=true``).

The recorder node composed into the host (as rosbag2's recorder composed with the nodes it
records) gets the hot-path topics from the publication queue in memory and the others
through its DDS taps. Its bag must hold what the standalone ``recorder`` process records
from the same host: the same topics with the same types, offered QoS and type hashes, the
same messages in the same order with the same stamps; and every message must decode in
the third-party readers of tests/test_bag_third_party.py (rosbags, mcap-ros2-support) and
rclpy. Real processes on the session's isolated domain (tests/conftest.py).
"""

from __future__ import annotations

import struct
import time
from pathlib import Path

import numpy as np
import pytest
from graph_helpers import NodeGroup, isolated_env
from mcap_ros2.reader import read_ros2_messages
from rclpy.serialization import deserialize_message
from test_control_host import host_params
from test_graph_lockstep import LLE_GAINS

from exo_msgs_py import topics
from exo_ros.bag.reader import Bag
from exo_ros.nodes.recorder import import_msg_type

rosbags = pytest.importorskip("rosbags", reason="rosbags is in the test extra")
from rosbags.rosbag2 import Reader  # noqa: E402
from rosbags.typesys import Stores, get_typestore  # noqa: E402

TIMEOUT = 300.0
STEPS = 500
JOINTS = topics.joint_names("lle")
HOT = [topics.JOINT_STATES, topics.REFERENCE, "/clock"] + [
    t for j in JOINTS for t in (topics.command_topic(j), topics.controller_state_topic(j))
]
HEADERLESS = {topics.controller_state_topic(j) for j in JOINTS}


def record(tmp_path: Path, in_host: bool) -> Path:
    """Run the LLE host for STEPS lockstep steps, recorded in the host or by the
    standalone recorder process; return the bag directory."""
    tag = "in_host" if in_host else "standalone"
    out = tmp_path / "bags"
    rec = {"output_dir": str(out), "bag_name": tag, "mode": "lockstep"}
    host = {"record": True} if in_host else {"wait_subscribers": 1}
    params = host_params(tmp_path, "lle", {"duration": STEPS / 1000.0}, {"mode": "gait"}, host)
    if in_host:  # the recorder's section in the host's params file
        import yaml

        doc = yaml.safe_load(params.read_text())
        doc["recorder"] = {"ros__parameters": rec}
        params.write_text(yaml.safe_dump(doc))
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / f"logs_{tag}") as g:
        if not in_host:
            g.start("recorder", rec)
            time.sleep(1.0)
        g.start("control_host", params_files=[LLE_GAINS, params])
        assert g.wait_exit("control_host", TIMEOUT) == 0, g.logs()
        assert "Traceback" not in g["control_host"].output()
        if not in_host:
            time.sleep(1.0)  # the recorder takes what DDS still holds
            assert g.stop_all()["recorder"] == 0
    return out / tag


def by_topic(bag_dir: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in Bag(bag_dir).messages():
        out.setdefault(m.topic, []).append(m)
    return out


def topic_meta(bag_dir: Path) -> dict[str, dict]:
    meta = Bag(bag_dir).metadata
    return {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> tuple[Path, Path]:
    tmp = tmp_path_factory.mktemp("host_record")
    return record(tmp, in_host=True), record(tmp, in_host=False)


def test_in_host_bag_holds_what_the_standalone_recorder_records(bags):
    mine, theirs = bags
    meta_a, meta_b = topic_meta(mine), topic_meta(theirs)
    # the same topics with the same types (every topic of the host's graph)
    assert {t: m["topic_metadata"]["type"] for t, m in meta_a.items()} == {
        t: m["topic_metadata"]["type"] for t, m in meta_b.items()
    }
    a, b = by_topic(mine), by_topic(theirs)
    for topic in HOT:
        ma, mb = meta_a[topic]["topic_metadata"], meta_b[topic]["topic_metadata"]
        for key in ("offered_qos_profiles", "type_description_hash", "serialization_format"):
            assert ma[key] == mb[key], (topic, key)
        assert meta_a[topic]["message_count"] == meta_b[topic]["message_count"], topic
        # the same messages in the same order
        assert [m.data for m in a[topic]] == [m.data for m in b[topic]], topic
        if topic not in HEADERLESS:  # stamped from the message: the same stamps
            assert [m.log_time for m in a[topic]] == [m.log_time for m in b[topic]], topic
    assert len(a[topics.JOINT_STATES]) == STEPS
    assert len(a["/tf"]) == STEPS and "/tf_static" in a  # derived as the standalone does
    for topic in HEADERLESS:
        # a header-less message is stamped with the last /clock: in the host, that of its
        # own cycle (its first value is the cycle's time, s)
        for m in a[topic]:
            (t,) = struct.unpack_from("<d", m.data, len(m.data) - 9 * 8)
            assert m.log_time == round(t * 1e9), topic
    for topic in ("/diagnostics", "/exo/safety_state", "/robot_description"):
        assert a.get(topic), topic


def test_in_host_bag_decodes_in_rosbags_mcap_ros2_and_rclpy(bags):
    mine, _ = bags
    store = get_typestore(Stores.LATEST)
    counts: dict[str, int] = {}
    with Reader(mine) as reader:
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            store.deserialize_cdr(raw, conn.msgtype)
            if not conn.msgtype.startswith("tf2_msgs/"):  # no PyPI wheel: no rclpy type
                deserialize_message(raw, import_msg_type(conn.msgtype))
    mcap_counts: dict[str, int] = {}
    for path in sorted(mine.glob("*.mcap")):
        for m in read_ros2_messages(str(path), log_time_order=False):
            mcap_counts[m.channel.topic] = mcap_counts.get(m.channel.topic, 0) + 1
    assert counts == mcap_counts
    stamps = np.array(
        [m.log_time for m in Bag(mine).messages([topics.JOINT_STATES])], dtype=np.int64
    )
    assert np.array_equal(stamps, np.arange(STEPS) * 1_000_000)
