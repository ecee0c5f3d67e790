"""The bag writer process (exo_ros.bag.process): the same bag as the writer thread, a bag
finished when the recording process is SIGKILLed, and a failing child reported."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from exo_msgs_py import topics
from exo_msgs_py.fastcdr import JointStateEncoder
from exo_ros.bag.process import BagProcessError, ProcessBagWriter
from exo_ros.bag.reader import Bag
from exo_ros.bag.tf import TfBagWriter
from exo_ros.bag.writer import BagWriter, qos_profiles_yaml

pytestmark = pytest.mark.graph  # starts the writer process

LLE = topics.joint_names("lle")
QOS = qos_profiles_yaml([{"history": 1, "depth": 1000, "reliability": 1, "durability": 2,
                          "deadline": 0, "lifespan": 0, "liveliness": 1,
                          "liveliness_lease_duration": 0,
                          "avoid_ros_namespace_conventions": False}])
SETTINGS = {"chunk_size": 64 * 1024, "chunk_interval": 0.5, "split_size": None,
            "split_duration": None, "custom_data": {"recorder": "test"}}


def feed(out, n: int) -> None:
    """``n`` joint states at 1 kHz (and a late-registered topic), as the recorder puts them."""
    js = out.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState", QOS, "")
    enc = JointStateEncoder(LLE)
    for k in range(n):
        t = 10 * 10**9 + k * 10**6
        q = [0.001 * k, -0.002 * k, 0.0005 * k, -0.001 * k]
        out.queue.append((js, t, enc.encode(t, q, [0.0] * 4, [0.0] * 4), t))
        if k == n // 2:
            s = out.add_topic("/late", "std_msgs/msg/String", QOS, "")
            out.queue.append((s, t, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00\x00", t))


def stored(bag_dir: Path) -> list[tuple[str, int, int, bytes]]:
    return [(m.topic, m.log_time, m.publish_time, m.data) for m in Bag(bag_dir).messages()]


class Direct:
    """The writer stack called in order, in this thread: what the child must write."""

    def __init__(self, writer) -> None:
        self.writer = writer
        self.queue = self

    def add_topic(self, name: str, type_name: str, qos: str = "", type_hash: str = "") -> int:
        return self.writer.add_topic(name, type_name, qos, type_hash)

    def append(self, item: tuple[int, int, bytes, int]) -> None:
        self.writer.write(*item)


def by_topic(msgs) -> dict[str, list]:
    out: dict[str, list] = {}
    for m in msgs:
        out.setdefault(m[0], []).append(m)
    return out


def test_process_writer_writes_what_the_writer_stack_writes(tmp_path):
    """Every message, its times and bytes, in order per topic, and the derived /tf equal
    those of the same writer stack called directly (the file order of /tf among the other
    topics depends on when the writers tick); rosbags reads the bag."""
    a, b = tmp_path / "direct", tmp_path / "process"
    direct = TfBagWriter(BagWriter(a, **SETTINGS))
    feed(Direct(direct), 3000)
    direct.close()
    proc = ProcessBagWriter({"bag_dir": str(b), "derive_tf": True, **SETTINGS})
    feed(proc, 3000)
    assert proc.close() == b
    ours, theirs = stored(b), stored(a)
    assert by_topic(ours) == by_topic(theirs)
    assert sorted(ours) == sorted(theirs)
    assert sum(1 for m in ours if m[0] == topics.TF) == 3000
    assert proc.summary["messages"] == 3001 and proc.summary["topics"] == 2
    assert proc.derived() == direct.derived == {topics.TF: 3000, topics.TF_STATIC: 1}
    with AnyReader([b], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = [c for c in reader.connections if c.topic == topics.JOINT_STATES]
        n = 0
        for conn, _, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            assert list(msg.name) == list(LLE)
            n += 1
        assert n == 3000


RECORD_THEN_DIE = textwrap.dedent("""
    import os, signal, sys, time
    from exo_ros.bag.process import ProcessBagWriter
    sys.path.insert(0, {tests!r})
    from test_bag_process import SETTINGS, feed
    out = ProcessBagWriter({{"bag_dir": {bag!r}, "derive_tf": False, **SETTINGS}})
    feed(out, 2000)
    while out.queue:  # handed to the pipe, not yet in the bag
        time.sleep(0.01)
    print(out._proc.pid, flush=True)
    os.kill(os.getpid(), signal.SIGKILL)
""")


def test_bag_is_finished_when_the_recording_process_is_killed(tmp_path):
    """SIGKILL of the recording process: the child sees its input end and finishes the bag
    (summary and metadata.yaml) with every message it was handed."""
    bag = tmp_path / "killed"
    script = RECORD_THEN_DIE.format(tests=str(Path(__file__).parent), bag=str(bag))
    run = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == -signal.SIGKILL, run.stderr
    child = int(run.stdout.split()[0])
    deadline = time.monotonic() + 60
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(child), "the writer process outlived its input"
    assert (bag / "metadata.yaml").exists()
    msgs = stored(bag)
    assert sum(1 for m in msgs if m[0] == topics.JOINT_STATES) == 2000
    assert Bag(bag).verify() == len(msgs)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as fh:  # a zombie (not yet reaped by init) is gone
        return fh.read().split(")")[-1].split()[0] != "Z"


def test_a_failing_writer_process_is_reported(tmp_path):
    """A bag directory that is already used: the child refuses it; close() says so."""
    used = tmp_path / "used"
    BagWriter(used).close()
    out = ProcessBagWriter({"bag_dir": str(used), "derive_tf": False, **SETTINGS})
    feed(out, 10)
    with pytest.raises(BagProcessError, match="exited with code 1"):
        out.close()


def test_writer_thread_keeps_a_message_of_a_topic_registered_during_its_drain(tmp_path):
    """A topic registered while the writer thread drains, and its first message queued at
    once (the recorder discovering a topic): the message is written, not lost. (The thread
    took it before registering the topic; the IndexError of the unknown id ended its drain
    loop as if the queue were empty, and the message was gone.)"""
    from exo_ros.bag.threaded import QueuedBagWriter

    class Hook(TfBagWriter):
        out = None

        def write(self, topic_id, *args, **kw):
            super().write(topic_id, *args, **kw)
            if topic_id == 0 and self.out is not None:  # during the thread's drain
                out, self.out = self.out, None
                late = out.add_topic("/late", "std_msgs/msg/String", QOS, "")
                out.queue.append((late, 1, b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00\x00", 1))

    writer = Hook(BagWriter(tmp_path / "b", **SETTINGS))
    out = QueuedBagWriter(writer)
    js = out.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState", QOS, "")
    writer.out = out
    enc = JointStateEncoder(LLE)
    out.queue.append((js, 0, enc.encode(0, [0.0] * 4, [0.0] * 4, [0.0] * 4), 0))
    out.close()
    assert [m[0] for m in stored(tmp_path / "b") if m[0] != topics.TF_STATIC].count("/late") == 1
