"""A publisher that appears after the recorder started (real processes over DDS).

A transient-local publisher is recorded from its first message: it publishes its messages
before the recorder can have discovered it, and every one is in the bag (the recorder
subscribes transient-local when every publisher offers it, and takes the history).
The helper node keeps its own name when the recorder's process is renamed with
``-r __node:=...`` (it used to be renamed too: "Publisher already registered for node name").
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from mcap_ros2.reader import read_ros2_messages

REPO = Path(__file__).resolve().parents[1]
N = 50

PUBLISHER = f"""
import rclpy, time
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("late_publisher")
qos = QoSProfile(depth={N}, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.TRANSIENT_LOCAL)
pub = node.create_publisher(String, "/late/status", qos)
for i in range({N}):
    pub.publish(String(data=f"m{{i}}"))  # all of them before any reader can be matched
while pub.get_subscription_count() == 0:
    time.sleep(0.01)
assert pub.wait_for_all_acked(Duration(seconds=60))
print("acked", flush=True)
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    assert env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") == "LOCALHOST"
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def test_late_transient_local_publisher_is_recorded_from_its_first_message(tmp_path):
    log = tmp_path / "recorder.log"
    rec = subprocess.Popen(
        [sys.executable, "-m", "exo_ros.nodes.recorder", "--ros-args", "-r", "__node:=recorder",
         "-p", f"output_dir:={tmp_path}", "-p", "bag_name:=late"],
        env=_env(), cwd=REPO, stdout=open(log, "wb"), stderr=subprocess.STDOUT)
    try:
        for _ in range(6000):  # the recorder is up (its bag exists) before the publisher
            if "recording to" in log.read_text(errors="replace"):
                break
            if rec.poll() is not None:
                raise AssertionError(log.read_text())
            time.sleep(0.02)
        pub = subprocess.run([sys.executable, "-c", PUBLISHER], env=_env(), cwd=REPO,
                             capture_output=True, text=True, timeout=120)
        assert pub.returncode == 0 and "acked" in pub.stdout, pub.stderr
    finally:
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=60) == 0, log.read_text()
    out = log.read_text(errors="replace")
    assert "already registered" not in out, out
    got = [m.ros_msg.data for p in sorted((tmp_path / "late").glob("*.mcap"))
           for m in read_ros2_messages(str(p)) if m.channel.topic == "/late/status"]
    assert got == [f"m{i}" for i in range(N)]
