"""The control path under a flood (issue #17): what made the flooded lockstep graph crawl.

Measured with the per-writer counts (``input.<topic>.lost_by_publisher``): under a 2 kHz
flood the graph's own samples were lost at the readers too, and with *reliable* readers
each loss held the writer's later samples (the plant's re-published states too) until a
repair that Fast DDS's 3 s default heartbeat starts: the RAX-1 lockstep graph made 0.15
steps/s, and with a 10 ms heartbeat it still stuck for over a minute at one step. The fix
is checked here against the sources of truth (the QoS objects the nodes subscribe with,
and Fast DDS's own XML parser); the whole-graph behaviour is tests/test_flood.py's.
"""

from __future__ import annotations

import subprocess
import sys

from rclpy.qos import HistoryPolicy, ReliabilityPolicy

from exo_msgs_py import fastdds
from exo_msgs_py.inputs import INPUT_DEPTH, REALTIME_INPUT_DEPTH


def test_control_path_inputs_are_best_effort_keep_last():
    """Every control-path reader (the plant's commands, the PID's state and reference,
    the trajectory's state) is best effort, keep-last with the input depth: a sample lost
    in a flood never holds the next one (a reliable reader delivers in order), and the
    plant's re-published state (``LOCKSTEP_RETRY_S``) gets through at once."""
    from exo_ros.nodes import pid_controller, plant_sim, trajectory

    profiles = {
        "plant_sim commands": (plant_sim.INPUT_QOS, INPUT_DEPTH),
        "trajectory /joint_states": (trajectory.INPUT_QOS, INPUT_DEPTH),
        "pid lockstep": (pid_controller.input_qos(INPUT_DEPTH), INPUT_DEPTH),
        "pid real time": (pid_controller.input_qos(REALTIME_INPUT_DEPTH), REALTIME_INPUT_DEPTH),
    }
    for what, (q, depth) in profiles.items():
        assert q.reliability == ReliabilityPolicy.BEST_EFFORT, what
        assert q.history == HistoryPolicy.KEEP_LAST and q.depth == depth, what
    # the retry is well inside the 0.2 s that made a flood a crawl, and above a step
    assert 0.001 < plant_sim.LOCKSTEP_RETRY_S <= 0.05


def test_best_effort_inputs_match_the_graphs_reliable_writers():
    """A best-effort reader matches a reliable writer (the data topics' QoS): rclpy's own
    compatibility check, not our reading of the DDS rules."""
    from rclpy.qos import QoSCompatibility, qos_check_compatible

    from exo_msgs_py import qos
    from exo_ros.nodes import plant_sim

    compat, why = qos_check_compatible(qos.DATA_QOS, plant_sim.INPUT_QOS)
    assert compat != QoSCompatibility.ERROR, why  # (a WARNING: system-default liveliness)
    # the check can fail: the other way round (a reliable reader) is refused
    compat, why = qos_check_compatible(plant_sim.INPUT_QOS, qos.DATA_QOS)
    assert compat == QoSCompatibility.ERROR and "reliab" in why.lower(), why


def test_profile_default_yields_to_the_users_profiles(tmp_path):
    env: dict[str, str] = {}
    assert fastdds.apply_profile_default(env, cwd=str(tmp_path))
    assert env[fastdds.PROFILES_VAR] == str(fastdds.PROFILES_FILE)
    for var in (fastdds.PROFILES_VAR, fastdds.LEGACY_PROFILES_VAR):
        env = {var: "/their/profiles.xml"}
        assert not fastdds.apply_profile_default(env, cwd=str(tmp_path))
        assert env == {var: "/their/profiles.xml"}
    (tmp_path / fastdds.CWD_PROFILES_FILE).write_text("<dds/>")
    env = {}
    assert not fastdds.apply_profile_default(env, cwd=str(tmp_path)) and env == {}


def test_fastdds_loads_the_graphs_profile_without_error(tmp_path):
    """Fast DDS's own XML parser reads the file (an error it prints as ``XMLPARSER``), and
    its writers' heartbeat period is short next to a control period's multiple."""
    assert 0.0 < fastdds.heartbeat_period_s() <= 0.02
    code = (
        "import os, rclpy\n"
        f"os.environ[{fastdds.PROFILES_VAR!r}] = {str(fastdds.PROFILES_FILE)!r}\n"
        "rclpy.init(); n = rclpy.create_node('profile_check')\n"
        "from std_msgs.msg import String\n"
        "n.create_publisher(String, 'profile_check', 10)\n"
        "n.destroy_node(); rclpy.shutdown(); print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, cwd=str(tmp_path))
    assert out.returncode == 0 and "ok" in out.stdout, out.stderr[-2000:]
    assert "XMLPARSER" not in out.stdout + out.stderr, out.stdout + out.stderr
    # the check can fail: a broken file does print the parser's error
    bad = tmp_path / "bad.xml"
    bad.write_text("<dds><profiles><data_writer")
    out = subprocess.run([sys.executable, "-c", code.replace(str(fastdds.PROFILES_FILE),
                                                             str(bad))],
                         capture_output=True, text=True, timeout=120, cwd=str(tmp_path))
    assert "XMLPARSER" in out.stdout + out.stderr
