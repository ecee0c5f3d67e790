"""``metadata.yaml`` and the MCAP ``rosbag2`` record, decoded by rosbag2's own rules.

:mod:`tests.rosbag2_rules` transcribes ``convert<BagMetadata>::decode`` (rosbag2_storage
``yaml.hpp``) and the QoS decoders of ``qos.cpp``. Every key rosbag2 reads for the version a
file declares is checked with its type; the same rules run on the bags rosbag2 itself
wrote (``tests/fixtures/rosbag2``), so the transcription is checked against real files too.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from exo_ros.bag.provenance import PROVENANCE_RECORD, project_version
from exo_ros.bag.reindex import reindex_bag
from exo_ros.bag.writer import BagWriter, qos_profiles_yaml
from tests import rosbag2_rules as rules

FIXTURES = Path(__file__).parent / "fixtures" / "rosbag2"
FIXTURE_BAGS = ("talker", "cdr_test", "wbag")


def _write(path: Path, n: int = 400, **kw) -> Path:
    reliable = qos_profiles_yaml([QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)])
    latched = qos_profiles_yaml([
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                   durability=DurabilityPolicy.TRANSIENT_LOCAL),
        QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT),
    ])
    w = BagWriter(path, chunk_size=4096, **kw)
    js = w.add_topic("/joint_states", "sensor_msgs/msg/JointState", reliable)
    st = w.add_topic("/status", "std_msgs/msg/String", latched)
    w.add_topic("/silent", "std_msgs/msg/String", "")  # no publisher offered a profile
    for k in range(n):
        m = JointState(name=["a"], position=[0.01 * k], velocity=[0.0], effort=[0.0])
        w.write(js, k * 1_000_000, serialize_message(m))
        if k % 10 == 0:
            w.write(st, k * 1_000_000, serialize_message(String(data=f"s{k}")))
    return w.close()


def _file_counts(bag_dir: Path, files: list[str]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for name in files:
        with open(bag_dir / name, "rb") as fh:
            summary = make_reader(fh).get_summary()
        for cid, n in summary.statistics.channel_message_counts.items():
            topic = summary.channels[cid].topic
            counts[topic] = counts.get(topic, 0) + n
    return counts


def test_our_metadata_yaml_decodes_by_rosbag2_rules(tmp_path):
    bag = _write(tmp_path / "b", split_size=8_000, compression="none")
    info = rules.decode_metadata_text((bag / "metadata.yaml").read_text())
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["ros_distro"] == "kilted"
    assert len(info["relative_file_paths"]) > 1  # the split happened
    assert [f["path"] for f in info["files"]] == info["relative_file_paths"]
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert set(topics) == {"/joint_states", "/status", "/silent"}
    # version 9: a sequence of QoS maps with policy names, one per offering publisher
    js = topics["/joint_states"]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["form"], q["history"], q["depth"], q["reliability"], q["durability"])
            for q in js] == [("names", "keep_last", 200, "reliable", "volatile")]
    st = topics["/status"]["topic_metadata"]["offered_qos_profiles"]
    assert [(q["reliability"], q["durability"]) for q in st] == \
        [("reliable", "transient_local"), ("best_effort", "volatile")]
    assert topics["/silent"]["topic_metadata"]["offered_qos_profiles"] == []
    # the counts are what the files hold
    counts = _file_counts(bag, info["relative_file_paths"])
    assert {n: t["message_count"] for n, t in topics.items()} == \
        {"/joint_states": 400, "/status": 40, "/silent": 0}
    assert counts == {"/joint_states": 400, "/status": 40}
    assert info["message_count"] == 440 == sum(f["message_count"] for f in info["files"])
    assert info["duration"] == 399_000_000 and info["starting_time"] == 0
    # provenance of the writer
    assert info["custom_data"]["exo_stack_version"] == project_version()
    assert len(info["custom_data"]["exo_stack_commit"].split("-")[0]) == 40


def test_mcap_records_decode_by_rosbag2_mcap_plugin_rules(tmp_path):
    """The ``rosbag2`` record's serialized_metadata is decoded on its root node and each
    channel's ``offered_qos_profiles`` is a string (rosbag2_storage_mcap mcap_storage.cpp)."""
    bag = _write(tmp_path / "b", split_size=8_000, compression="none")
    files = sorted(bag.glob("*.mcap"))
    assert len(files) > 1
    for path in files:
        with open(path, "rb") as fh:
            reader = make_reader(fh)
            records = {m.name: m.metadata for m in reader.iter_metadata()}
            summary = reader.get_summary()
            library = reader.get_header().library
        node = yaml.safe_load(records["rosbag2"]["serialized_metadata"])
        info = rules.bag_metadata(node, f"{path.name}:serialized_metadata")
        assert info["version"] == 9 and records["rosbag2"]["ROS_DISTRO"] == "kilted"
        assert records[PROVENANCE_RECORD]["exo_stack_version"] == project_version()
        assert records[PROVENANCE_RECORD]["exo_stack_commit"] == \
            info["custom_data"]["exo_stack_commit"]
        for ch in summary.channels.values():
            profiles = rules.qos_string(ch.metadata["offered_qos_profiles"],
                                        f"{path.name}:{ch.topic}")
            assert all(q["form"] == "names" for q in profiles)
        assert f"exo-stack {project_version()}" in library


@pytest.mark.parametrize("name", FIXTURE_BAGS)
def test_rosbag2_written_fixtures_decode_by_the_same_rules(name):
    info = rules.decode_metadata_text((FIXTURES / name / "metadata.yaml").read_text())
    assert info["version"] in (4, 7)
    total = sum(t["message_count"] for t in info["topics_with_message_count"])
    assert total == info["message_count"]
    for t in info["topics_with_message_count"]:
        for q in t["topic_metadata"]["offered_qos_profiles"]:
            assert q["form"] == "integers"  # versions < 9 write the rmw enum values


def test_the_rules_refuse_a_version_9_qos_string():
    """What rosbag2 did with our files before: a string where version 9 wants a sequence."""
    text = (FIXTURES / "cdr_test" / "metadata.yaml").read_text()
    doc = yaml.safe_load(text)
    info = doc["rosbag2_bagfile_information"]
    info["version"] = 9
    info["ros_distro"] = "kilted"
    with pytest.raises(rules.Rosbag2DecodeError, match="sequence of QoS maps"):
        rules.bag_metadata(info)
    for t in info["topics_with_message_count"]:
        t["topic_metadata"]["offered_qos_profiles"] = yaml.safe_load(
            t["topic_metadata"]["offered_qos_profiles"])
    assert rules.bag_metadata(info)["version"] == 9  # integers are auto-detected (qos.cpp)


def test_reindex_writes_version_9_metadata_from_our_and_rosbag2_channels(tmp_path):
    # ours, killed: last file without summary, no metadata.yaml
    bag = _write(tmp_path / "b", split_size=8_000, compression="none")
    last = sorted(bag.glob("*.mcap"))[-1]
    data = last.read_bytes()
    last.write_bytes(data[: len(data) * 2 // 3])
    os.remove(bag / "metadata.yaml")
    reindex_bag(bag, keep_original=False)
    info = rules.decode_metadata_text((bag / "metadata.yaml").read_text())
    assert info["version"] == 9
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert topics["/joint_states"]["topic_metadata"]["offered_qos_profiles"][0]["form"] == \
        "names"
    assert "reindexed_by" in info["custom_data"]
    # rosbag2's own bag (integer QoS in its channels, version 4): rewritten as version 9
    copy = tmp_path / "talker"
    shutil.copytree(FIXTURES / "talker", copy)
    reindex_bag(copy, keep_original=False)
    info = rules.decode_metadata_text((copy / "metadata.yaml").read_text())
    assert info["version"] == 9
    profiles = [q for t in info["topics_with_message_count"]
                for q in t["topic_metadata"]["offered_qos_profiles"]]
    assert profiles and all(q["form"] == "names" for q in profiles)
    assert {q["durability"] for q in profiles} == {"volatile", "transient_local"}
