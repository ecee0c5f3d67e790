"""One bounded wait for the readers' acknowledgements (exo_ros.acked.wait_all_acked).

Used by every node that ends by itself (``ExoNode.wait_all_acked``), the control host's
final flush and the synthetic traffic of ``exo_ros.bag.traffic``: no other loop over
``wait_for_all_acked`` in the packages. Its behaviour against a real reader in another
process: acknowledged when the reader runs; not acknowledged (False, bounded) while the
reader's process is stopped (SIGSTOP: it cannot acknowledge); a publisher without a reader
is skipped. Real processes on the session's isolated domain (tests/conftest.py).
"""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from graph_helpers import GraphClient, isolated_env
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from exo_ros.acked import wait_all_acked

REPO = Path(__file__).resolve().parents[1]
TOPIC = "/acked_test"
READER = textwrap.dedent(
    f"""\
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import String
    rclpy.init()
    node = rclpy.create_node("acked_reader")
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(String, "{TOPIC}", lambda m: None, qos)
    print("ready", flush=True)
    rclpy.spin(node)
    """
)


def test_the_packages_have_one_ack_wait_loop():
    """``wait_for_all_acked`` is called in exo_ros/acked.py only; the three former loops
    (control host flush, traffic, ExoNode) call the helper."""
    callers = []
    for path in sorted((REPO / "exo_ros").rglob("*.py")):
        tree = ast.parse(path.read_text(), str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.Attribute) and node.attr == "wait_for_all_acked":
                callers.append(str(path.relative_to(REPO)))
    assert sorted(set(callers)) == ["exo_ros/acked.py"], callers
    for rel in ("exo_ros/control_host.py", "exo_ros/bag/traffic.py", "exo_ros/nodes/common.py"):
        assert "wait_all_acked(" in (REPO / rel).read_text(), rel


@pytest.fixture()
def reader(tmp_path):
    script = tmp_path / "reader.py"
    script.write_text(READER)
    proc = subprocess.Popen([sys.executable, str(script)], env=isolated_env(),
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "ready"
    yield proc
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGCONT)
        proc.terminate()
        proc.wait(timeout=30)


def test_acknowledged_when_the_reader_runs_not_while_it_is_stopped(reader):
    qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
    with GraphClient("acked_writer") as client:
        pub = client.node.create_publisher(String, TOPIC, qos)
        lonely = client.node.create_publisher(String, "/acked_test_nobody", qos)
        client.wait_for(lambda: pub.get_subscription_count() == 1, 60.0, "the reader")
        for i in range(10):
            pub.publish(String(data=str(i)))
            lonely.publish(String(data=str(i)))
        assert wait_all_acked([lonely, pub], 60.0)
        os.kill(reader.pid, signal.SIGSTOP)  # it cannot acknowledge any more
        try:
            pub.publish(String(data="unacknowledged"))
            assert not wait_all_acked([pub, lonely], 0.5)
            assert not wait_all_acked([pub, pub], 0.2)  # the bound is spent: still returns
        finally:
            os.kill(reader.pid, signal.SIGCONT)
        assert wait_all_acked([pub], 60.0)
