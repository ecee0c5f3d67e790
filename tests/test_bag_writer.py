"""Bag writer, schema text, metadata.yaml format and reindex (no DDS needed)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState

from exo_ros.bag.reader import Bag, BagReadError
from exo_ros.bag.reindex import reindex_bag
from exo_ros.bag.schema import SEPARATOR, SchemaError, schema_text
from exo_ros.bag.writer import BagWriteError, BagWriter, qos_profiles_yaml

FIXTURES = Path(__file__).parent / "fixtures" / "rosbag2"
JOINTS = ["left_hip", "left_knee", "right_hip", "right_knee"]


def joint_state(k: int) -> JointState:
    m = JointState(name=JOINTS, position=[0.001 * k + i for i in range(4)],
                   velocity=[float(k)] * 4, effort=[-float(k)] * 4)
    m.header.stamp.sec, m.header.stamp.nanosec = k // 1000, (k % 1000) * 1_000_000
    return m


def write_bag(path: Path, n: int, **kw) -> BagWriter:
    qos = qos_profiles_yaml([QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)])
    w = BagWriter(path, **kw)
    tid = w.add_topic("/joint_states", "sensor_msgs/msg/JointState", qos)
    for k in range(n):
        w.write(tid, k * 1_000_000, serialize_message(joint_state(k)))
    return w


def test_schema_text_has_full_dependencies_and_decodes():
    text = schema_text("sensor_msgs/msg/JointState")
    assert f"{SEPARATOR}\nMSG: std_msgs/Header\n" in text
    assert f"{SEPARATOR}\nMSG: builtin_interfaces/Time\n" in text
    assert text.count("MSG: ") == 2
    text = schema_text("trajectory_msgs/msg/JointTrajectory")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time",
                "trajectory_msgs/JointTrajectoryPoint", "builtin_interfaces/Duration"):
        assert text.count(f"MSG: {dep}\n") == 1
    # the third-party decoder reads a real rclpy-serialised message with this text
    from mcap.records import Schema

    decode = DecoderFactory().decoder_for(
        "cdr", Schema(id=1, name="sensor_msgs/msg/JointState", encoding="ros2msg",
                      data=schema_text("sensor_msgs/msg/JointState").encode()))
    msg = decode(serialize_message(joint_state(1234)))
    assert msg.name == JOINTS
    assert msg.position == pytest.approx(joint_state(1234).position)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == (1, 234_000_000)


def test_unknown_type_is_a_clear_error():
    with pytest.raises(SchemaError, match="no installed .msg file"):
        schema_text("no_such_pkg/msg/Nothing")
    with pytest.raises(SchemaError, match="not a message type name"):
        schema_text("justaname")


def test_qos_yaml_in_rosbag2_v9_form():
    text = qos_profiles_yaml([QoSProfile(depth=7, reliability=ReliabilityPolicy.BEST_EFFORT)])
    (profile,) = yaml.safe_load(text)
    assert list(profile) == ["history", "depth", "reliability", "durability", "deadline",
                             "lifespan", "liveliness", "liveliness_lease_duration",
                             "avoid_ros_namespace_conventions"]
    assert profile["history"] == "keep_last" and profile["depth"] == 7
    assert profile["reliability"] == "best_effort"
    assert set(profile["deadline"]) == {"sec", "nsec"}
    # the fixture's (older, integer) form has the same keys
    fixture = yaml.safe_load((FIXTURES / "cdr_test" / "metadata.yaml").read_text())
    topic = fixture["rosbag2_bagfile_information"]["topics_with_message_count"][0]
    assert list(yaml.safe_load(topic["topic_metadata"]["offered_qos_profiles"])[0]) == \
        list(profile)


def test_metadata_yaml_follows_rosbag2_format(tmp_path):
    write_bag(tmp_path / "b", 50).close()
    ours = yaml.safe_load((tmp_path / "b" / "metadata.yaml").read_text())
    ref = yaml.safe_load((FIXTURES / "cdr_test" / "metadata.yaml").read_text())
    o, r = ours["rosbag2_bagfile_information"], ref["rosbag2_bagfile_information"]
    assert set(r) <= set(o)  # every key of a rosbag2 version-7 bag, plus ros_distro (v8+)
    assert o["version"] == 9 and o["storage_identifier"] == "mcap" and o["ros_distro"]
    assert set(r["topics_with_message_count"][0]) == set(o["topics_with_message_count"][0])
    assert set(r["topics_with_message_count"][0]["topic_metadata"]) == \
        set(o["topics_with_message_count"][0]["topic_metadata"])
    assert set(r["files"][0]) == set(o["files"][0])
    assert o["message_count"] == 50 == o["topics_with_message_count"][0]["message_count"]
    assert o["relative_file_paths"] == ["b_0.mcap"]
    assert o["duration"]["nanoseconds"] == 49_000_000


def test_mcap_file_is_rosbag2_flavoured(tmp_path):
    write_bag(tmp_path / "b", 300, chunk_size=4096).close()
    with open(tmp_path / "b" / "b_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    assert summary.statistics.message_count == 300
    assert summary.statistics.chunk_count > 1
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    (schema,) = summary.schemas.values()
    assert schema.encoding == "ros2msg" and schema.name == "sensor_msgs/msg/JointState"
    (channel,) = summary.channels.values()
    assert channel.message_encoding == "cdr"
    assert yaml.safe_load(channel.metadata["offered_qos_profiles"])[0]["reliability"] == \
        "reliable"


def test_split_by_size_and_duration(tmp_path):
    write_bag(tmp_path / "s", 3000, chunk_size=8192, split_size=40_000).close()
    bag = Bag(tmp_path / "s")
    assert len(bag.files) > 2
    assert bag.metadata["message_count"] == 3000
    assert sum(f["message_count"] for f in bag.metadata["files"]) == 3000
    stamps = [m.header.stamp.nanosec for _, m in bag.decoded()]
    assert len(stamps) == 3000
    write_bag(tmp_path / "d", 2500, split_duration=1.0).close()
    meta = Bag(tmp_path / "d").metadata
    assert [f["message_count"] for f in meta["files"]] == [1000, 1000, 500]


def test_writer_refuses_a_used_directory(tmp_path):
    write_bag(tmp_path / "b", 1).close()
    with pytest.raises(BagWriteError, match="already exists"):
        BagWriter(tmp_path / "b")


def test_truncated_file_reindex_keeps_every_closed_chunk(tmp_path):
    w = write_bag(tmp_path / "k", 2000, chunk_size=16 * 1024)
    w.flush()
    closed = w.files[0].message_count  # everything so far is in closed chunks
    tid = w.topic_id("/joint_states")
    for k in range(2000, 2030):  # an open chunk that never gets written: lost on a kill
        w.write(tid, k * 1_000_000, serialize_message(joint_state(k)))
    path = tmp_path / "k" / "k_0.mcap"
    data = path.read_bytes()  # as a SIGKILL leaves it: no summary, no footer
    path.write_bytes(data + b"\x06\x40\x00")  # plus a torn record header
    with pytest.raises(BagReadError, match="truncated.*reindex"):
        list(Bag(tmp_path / "k").messages())
    reports = reindex_bag(tmp_path / "k")
    assert reports[0].rewritten and reports[0].messages == closed == 2000
    bag = Bag(tmp_path / "k")
    assert bag.metadata["message_count"] == 2000
    ks = [m.header.stamp.sec * 1000 + m.header.stamp.nanosec // 1_000_000
          for _, m in bag.decoded()]
    assert ks == list(range(2000))
    assert (tmp_path / "k" / "k_0.mcap.orig").exists()


def test_reindex_cuts_a_half_written_chunk(tmp_path):
    write_bag(tmp_path / "h", 3000, chunk_size=16 * 1024).close()
    path = tmp_path / "h" / "h_0.mcap"
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    last = chunks[-1]
    cut = last.chunk_start_offset + last.chunk_length // 2
    path.write_bytes(path.read_bytes()[:cut])
    (tmp_path / "h" / "metadata.yaml").unlink()
    reindex_bag(tmp_path / "h", keep_original=False)
    bag = Bag(tmp_path / "h")
    kept = [raw.log_time for raw in bag.messages()]
    # exactly the messages of the complete chunks survive: those before the torn one
    expected = [k * 1_000_000 for k in range(3000) if k * 1_000_000 < last.message_start_time]
    assert kept == expected
    assert bag.metadata["message_count"] == len(expected) > 0
    assert len(chunks) > 2


def test_reads_rosbag2_fixtures():
    talker = Bag(FIXTURES / "talker")
    assert {t: s.count for t, s in talker.summary().topics.items()} == {
        "/topic": 10, "/rosout": 10, "/parameter_events": 0}
    assert [m.data for raw, m in talker.decoded(["/topic"])][0].startswith("Hello, world!")
    cdr = Bag(FIXTURES / "cdr_test")  # test_msgs is not installed: decoded from the schema
    decoded = list(cdr.decoded())
    assert len(decoded) == cdr.metadata["message_count"] == 7
    assert {raw.type for raw, _ in decoded} == {"test_msgs/msg/BasicTypes",
                                                "test_msgs/msg/Arrays"}
    wbag = Bag(FIXTURES / "wbag")
    assert len(wbag.files) == 5
    counts: dict[str, int] = {}
    for raw, _ in wbag.decoded():
        counts[raw.topic] = counts.get(raw.topic, 0) + 1
    meta = {t["topic_metadata"]["name"]: t["message_count"]
            for t in wbag.metadata["topics_with_message_count"]}
    assert counts == meta and sum(counts.values()) == 6074


def test_foreign_and_missing_inputs_are_clear_errors(tmp_path):
    (tmp_path / "x.mcap").write_bytes(b"PK\x03\x04 not an mcap at all")
    with pytest.raises(BagReadError, match="not an MCAP file"):
        Bag(tmp_path / "x.mcap")
    with pytest.raises(BagReadError, match="no such file"):
        Bag(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagReadError, match="not a bag"):
        Bag(tmp_path / "empty")
    bad = tmp_path / "badmeta"
    shutil.copytree(FIXTURES / "talker", bad)
    (bad / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 5, "
                                       "storage_identifier: sqlite3, relative_file_paths: []}")
    with pytest.raises(BagReadError, match="sqlite3"):
        Bag(bad)
