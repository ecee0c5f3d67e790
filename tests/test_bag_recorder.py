"""The ``recorder`` node against live publishers in separate processes, over DDS.

The publisher is :mod:`exo_ros.bag.traffic`: the LLE graph's 11 topics per step (plus
``/diagnostics``) with the graph's names, types and QoS, at 1 kHz. Isolation (domain id,
localhost discovery) comes from ``tests/conftest.py``.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

from exo_ros.bag.reader import Bag, BagReadError
from exo_ros.bag.reindex import reindex_bag
from exo_ros.nodes.recorder import request_qos

REPO = Path(__file__).resolve().parents[1]
RATE = 1000.0
STEP_TOPICS = 11


def _env() -> dict[str, str]:
    env = dict(os.environ)
    assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    assert 100 <= int(env["ROS_DOMAIN_ID"]) <= 200
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def start_recorder(out_dir: Path, log: Path, **params) -> subprocess.Popen:
    args = [sys.executable, "-m", "exo_ros.nodes.recorder", "--ros-args",
            "-p", f"output_dir:={out_dir}"]
    for k, v in params.items():
        args += ["-p", f"{k}:={v}"]
    return subprocess.Popen(args, env=_env(), cwd=REPO, stdout=open(log, "wb"),
                            stderr=subprocess.STDOUT, start_new_session=True)


def start_traffic(duration: float, clock_depth: int | None = None,
                  progress: int = 0, rate: float = RATE,
                  data_depth: int | None = None) -> subprocess.Popen:
    extra = ["--clock-depth", str(clock_depth)] if clock_depth else []
    extra += ["--data-depth", str(data_depth)] if data_depth else []
    extra += ["--progress", str(progress)] if progress else []
    return subprocess.Popen(
        [sys.executable, "-m", "exo_ros.bag.traffic", "--rate", str(rate),
         "--duration", str(duration), "--wait-subscribers", "60", *extra],
        env=_env(), cwd=REPO, stdout=subprocess.PIPE, text=True, start_new_session=True)


def traffic_result(proc: subprocess.Popen, timeout: float = 120) -> dict:
    out, _ = proc.communicate(timeout=timeout)
    lines = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    assert proc.returncode == 0, out
    result = {k: v for d in lines for k, v in d.items() if k not in ("progress", "time")}
    result["progress"] = [(d["progress"], d["time"]) for d in lines if "progress" in d]
    return result


def stop(proc: subprocess.Popen, sig: int = signal.SIGINT, timeout: float = 60) -> int:
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        raise


def record_session(tmp: Path, duration: float, clock_depth: int | None = None,
                   sig: int = signal.SIGINT, data_depth: int | None = None,
                   **params) -> tuple[Path, dict, int, str]:
    """Recorder + traffic; stop the recorder with ``sig`` after the traffic ends."""
    out = tmp / "bags"
    tmp.mkdir(parents=True, exist_ok=True)
    rec = start_recorder(out, tmp / "recorder.log", **params)
    try:
        result = traffic_result(start_traffic(duration, clock_depth, data_depth=data_depth))
    finally:
        rc = stop(rec, sig)
    log = (tmp / "recorder.log").read_text(errors="replace")
    (bag_dir,) = list(out.iterdir())
    return bag_dir, result, rc, log


def step_of(msg) -> int:
    """Step number k from a header stamp (t_k = k / RATE)."""
    return round((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9) * RATE)


@pytest.fixture(scope="module")
def live_bag(tmp_path_factory):
    return record_session(tmp_path_factory.mktemp("live"), 3.0)


def test_requested_qos_follows_the_offers():
    reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    q = request_qos([reliable], 1000)
    assert q.reliability == ReliabilityPolicy.RELIABLE and q.depth == 1000
    assert q.durability == DurabilityPolicy.VOLATILE
    q = request_qos([reliable, best_effort], 10)
    assert q.reliability == ReliabilityPolicy.BEST_EFFORT and q.depth == 200
    q = request_qos([latched], 10)
    assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert request_qos([latched, reliable], 10).durability == DurabilityPolicy.VOLATILE


def test_live_graph_recorded_in_full_and_decoded_by_mcap_ros2(live_bag):
    bag_dir, result, rc, log = live_bag
    assert rc == 0, log
    assert re.fullmatch(r"exo_\d{8}_\d{6}", bag_dir.name)
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["relative_file_paths"] == [f"{bag_dir.name}_0.mcap"]
    counts: dict[str, int] = {}
    steps: dict[str, list[int]] = {}
    for rel in meta["relative_file_paths"]:
        for m in read_ros2_messages(str(bag_dir / rel), log_time_order=False):
            topic = m.channel.topic
            counts[topic] = counts.get(topic, 0) + 1
            if hasattr(m.ros_msg, "header"):
                steps.setdefault(topic, []).append(step_of(m.ros_msg))
    sent = result["sent"]
    assert sum(sent.values()) == 3000 * STEP_TOPICS + 3
    # no loss: every message published on every data topic is in the bag, in order.
    # /clock is published with the graph's depth-1 history: a sample the recorder's DDS
    # thread misses (CPU starvation) cannot be resent, so it is checked separately (and
    # exactly, with a deeper clock history, in the sim-time test below).
    data = {t: n for t, n in sent.items() if t != "/clock"}
    assert {t: counts.get(t, 0) for t in data} == data
    assert counts["/clock"] >= 0.9 * sent["/clock"], (counts["/clock"], sent["/clock"])
    for topic in ("/joint_states", "/exo/reference", "/exo/left_hip/command"):
        assert steps[topic] == list(range(3000))
    # the counts agree with metadata.yaml (which also lists the recorder's own topics)
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in meta["topics_with_message_count"]}
    assert {t: meta_counts[t] for t in counts} == counts
    assert meta["message_count"] == sum(counts.values())


def test_live_bag_carries_offered_qos_and_schemas(live_bag):
    bag_dir = live_bag[0]
    with open(bag_dir / f"{bag_dir.name}_0.mcap", "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    meta = Bag(bag_dir).metadata
    assert summary.statistics.message_count == meta["message_count"] > 3000 * 10
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    by_topic = {c.topic: c for c in summary.channels.values()}
    qos = yaml.safe_load(by_topic["/joint_states"].metadata["offered_qos_profiles"])
    # DDS discovery carries reliability and durability (history/depth come back unknown/0,
    # as in rosbag2's own bags)
    assert qos[0]["reliability"] == "reliable" and qos[0]["durability"] == "volatile"
    schema = summary.schemas[by_topic["/exo/reference"].schema_id]
    assert schema.encoding == "ros2msg"
    assert b"MSG: trajectory_msgs/JointTrajectoryPoint\n" in schema.data


def test_sigkill_loses_at_most_the_last_open_chunk(tmp_path):
    out = tmp_path / "bags"
    interval = 0.25
    rec = start_recorder(out, tmp_path / "rec.log", bag_name="killed",
                         chunk_interval_s=interval)
    # 250 steps/s: the recorder keeps up even on a loaded machine, so what a kill can lose
    # is what the file format leaves open (the last chunk), not a backlog in memory
    rate = 250.0
    traffic = start_traffic(10.0, progress=25, rate=rate)
    progress: list[tuple[int, float]] = []
    try:
        while not progress or progress[-1][0] < 1000:  # kill after 1000 steps (11k messages)
            line = traffic.stdout.readline()
            assert line, "traffic ended early"
            if line.startswith('{"progress"'):
                d = json.loads(line)
                progress.append((d["progress"], d["time"]))
        time.sleep(0.5)
        os.kill(rec.pid, signal.SIGKILL)
        killed_at = time.time()
        rec.wait(timeout=10)
    finally:
        if rec.poll() is None:
            rec.kill()
        rest = traffic_result(traffic)
    bag_dir = out / "killed"
    with pytest.raises(BagReadError, match="reindex"):
        Bag(bag_dir).verify()
    reports = reindex_bag(bag_dir)
    assert reports[-1].rewritten
    bag = Bag(bag_dir)
    ks = [round(step_of(m) * rate / RATE) for _, m in bag.decoded(["/joint_states"])]
    # what survived is a gap-free prefix of the stream ...
    assert ks == list(range(len(ks)))
    # ... that ends no earlier than one chunk interval (plus scheduling slack) before the kill
    progress += rest["progress"]
    done = [(k, t) for k, t in progress if t <= killed_at - interval - 1.0]
    assert done, progress[:3]
    assert len(ks) >= done[-1][0], (len(ks), done[-1])
    meta = bag.metadata
    assert meta["message_count"] == sum(1 for _ in bag.messages())


def test_sim_time_gives_identical_streams_and_splits(tmp_path):
    streams = []
    for run, sig in (("a", signal.SIGINT), ("b", signal.SIGTERM)):
        # deep publisher histories: this test is about determinism, and a recorder starved
        # of CPU for > 0.2 s (the graph's depth 200 at 1 kHz) on a loaded machine loses data
        bag_dir, result, rc, log = record_session(
            tmp_path / run, 2.0, clock_depth=5000, data_depth=5000, sig=sig,
            bag_name=f"sim_{run}", time_source="sim", split_size_mb=0.3)
        assert rc == 0, log
        bag = Bag(bag_dir)
        assert len(bag.files) >= 2  # split by size
        stream: dict[str, list[tuple[int, str]]] = {}
        for raw, msg in bag.decoded():
            if raw.topic.startswith(("/rosout", "/parameter_events")):
                continue
            if hasattr(msg, "header"):
                assert raw.log_time == step_of(msg) * 1_000_000  # log time = sim time
            # compare content, not bytes: CDR padding bytes are not initialised by rclpy
            stream.setdefault(raw.topic, []).append((raw.log_time, repr(msg)))
        derived = {t: len(stream.pop(t, [])) for t in ("/tf", "/tf_static")}  # exo_ros.bag.tf
        assert derived == {"/tf": len(stream["/joint_states"]), "/tf_static": 1}
        assert {t: len(v) for t, v in stream.items()} == result["sent"]
        streams.append(stream)
    a, b = streams
    assert a.keys() == b.keys()
    for topic in a:
        if topic.endswith("controller_state"):  # unstamped: log time = last /clock seen
            assert [d for _, d in a[topic]] == [d for _, d in b[topic]]
        else:
            assert a[topic] == b[topic], topic
