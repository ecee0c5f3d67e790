"""``exo-demo`` end to end, in real processes over DDS (tiny budget: ``--quick``).

* The demo runs session, tuning, session; the printed before/after table must equal the
  metrics recomputed here from the two bags (decoded with the third-party ``mcap_ros2``
  reader, error aligned on the lockstep stamps, RMSE / ME / IAE computed with numpy), both
  bags hold every step of the session, the tuner pushed, the report and its plots exist, and
  no process the demo started is left afterwards.
* SIGINT in the middle of the first session: exit 130, and no process left.

"No process left" is checked by a marker variable in the demo's environment, which every
node inherits: no process on the machine may carry it once the demo has exited.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages

from exo_ros.bag.analysis import load_session, session_metrics
from exo_ros.bag.reader import Bag
from exo_ros.demo import table_value
from exo_sim import metrics as sm

EXO_DEMO = Path(sys.executable).parent / "exo-demo"
MARKER = "EXO_DEMO_TEST_MARKER"
RATE_HZ = 1000.0
QUICK_SESSION_S = 0.5
ROW = re.compile(r"^(\S+)\s+(RMSE \[rad\]|IAE \[rad\*s\]|ME \[rad\]|overshoot \[%\])\s+"
                 r"(\S+)\s+(\S+)\s+(.+?)\s*$")
LABEL_KEY = {"RMSE [rad]": "rmse", "IAE [rad*s]": "iae", "ME [rad]": "me",
             "overshoot [%]": "overshoot_pct"}


def marked_processes(token: str) -> list[int]:
    """Pids of live (non-zombie) processes whose environment holds ``MARKER=token``."""
    needle = f"{MARKER}={token}".encode()
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as f:
                env = f.read()
            with open(f"/proc/{entry}/stat", "rb") as f:
                state = f.read().rsplit(b")", 1)[1].split()[0]
        except OSError:
            continue
        if needle in env.split(b"\0") and state != b"Z":
            found.append(int(entry))
    return found


def wait_no_process(token: str, timeout: float = 3.0) -> list[int]:
    """Marked processes still alive after ``timeout`` s (empty = none left)."""
    t_end = time.monotonic() + timeout
    while (left := marked_processes(token)) and time.monotonic() < t_end:
        time.sleep(0.2)
    return left


def demo_env(ros_env: dict, token: str) -> dict:
    env = dict(ros_env)
    env[MARKER] = token
    env["NO_COLOR"] = "1"
    return env


def decoded_series(bag_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``{joint: (t, y, r)}`` from a bag, decoded by ``mcap_ros2``, states matched by stamp."""
    states: dict[str, dict[int, float]] = {}
    refs: dict[str, dict[int, float]] = {}
    files = sorted(bag_dir.glob("*.mcap"))
    assert files, f"no .mcap file in {bag_dir}"
    for path in files:
        for m in read_ros2_messages(str(path)):
            topic, msg = m.channel.topic, m.ros_msg
            if topic not in ("/joint_states", "/exo/reference"):
                continue
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if topic == "/joint_states":
                for n, q in zip(msg.name, msg.position, strict=True):
                    states.setdefault(n, {})[stamp] = q
            elif msg.points:
                for n, q in zip(msg.joint_names, msg.points[0].positions, strict=True):
                    refs.setdefault(n, {})[stamp] = q
    out = {}
    for joint, by_stamp in states.items():
        stamps = sorted(by_stamp)
        missing = [s for s in stamps if s not in refs[joint]]
        assert not missing, f"{joint}: states without the reference of their stamp: {missing[:5]}"
        t = (np.array(stamps) - stamps[0]) * 1e-9
        y = np.array([by_stamp[s] for s in stamps])
        r = np.array([refs[joint][s] for s in stamps])
        out[joint] = (t, y, r)
    return out


def parse_table(stdout: str) -> dict[str, dict[str, tuple[str, str]]]:
    """``{joint: {metric: (before, after)}}`` from the printed table."""
    table: dict[str, dict[str, tuple[str, str]]] = {}
    for line in stdout.splitlines():
        m = ROW.match(line)
        if m:
            table.setdefault(m.group(1), {})[LABEL_KEY[m.group(2)]] = (m.group(3), m.group(4))
    return table


def close(printed: str, value: float) -> bool:
    """The printed 6-significant-digit number is ``value``."""
    if printed == "-":
        return not math.isfinite(value)
    return math.isclose(float(printed), value, rel_tol=1e-5, abs_tol=1e-12)


@pytest.mark.timeout(420)
def test_demo_quick_end_to_end(tmp_path, ros_env):
    token = uuid.uuid4().hex
    out_dir = tmp_path / "bags"
    proc = subprocess.run(
        [str(EXO_DEMO), "--quick", "--output-dir", str(out_dir),
         "--domain-id", ros_env["ROS_DOMAIN_ID"]],
        env=demo_env(ros_env, token), capture_output=True, text=True, timeout=400)
    log = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert proc.returncode == 0, log
    assert wait_no_process(token) == [], "processes left behind by exo-demo"

    # progress was shown: the four steps and the tuner's iterations
    for step in ("[1/4]", "[2/4]", "[3/4]", "[4/4]"):
        assert step in proc.stdout, log
    assert re.search(r"tuner: left_hip \(1/2\) iteration 2/2", proc.stdout), log
    assert "tuner budget: abbo 6 x 2 per joint" in proc.stdout, log

    run_dirs = list(out_dir.glob("demo_lle_*"))
    assert len(run_dirs) == 1, run_dirs
    run_dir = run_dirs[0]
    before_bag, after_bag = run_dir / "before", run_dir / "after"
    assert (before_bag / "metadata.yaml").is_file() and (after_bag / "metadata.yaml").is_file()

    table = parse_table(proc.stdout)
    assert set(table) == {"left_hip", "left_knee", "right_hip", "right_knee"}, log
    n_steps = int(round(QUICK_SESSION_S * RATE_HZ))
    for which, bag in ((0, before_bag), (1, after_bag)):
        series = decoded_series(bag)
        own = session_metrics(load_session(Bag(bag)))  # exo-bag's code (overshoot)
        for joint, (t, y, r) in series.items():
            # every step of the session is in the bag, from t = 0
            assert len(t) == n_steps, (bag, joint, len(t))
            assert np.allclose(np.diff(t), 1.0 / RATE_HZ)
            e = r - y
            recomputed = {
                "rmse": float(np.sqrt(np.mean(e ** 2))),
                "me": float(np.max(np.abs(e))),
                "iae": float(sm.iae(t, e)),  # the project's one definition (trapezoid)
                "overshoot_pct": table_value(own[joint], "overshoot_pct"),
            }
            for key, value in recomputed.items():
                printed = table[joint][key][which]
                assert close(printed, value), (bag.name, joint, key, printed, value)

    # the tuner pushed the hips' gains, the after session ran with them and is better there
    summaries = list((run_dir / "tuner").glob("*/summary.json"))
    assert len(summaries) == 1
    summary = json.loads(summaries[0].read_text())
    assert summary["status"] == "pushed" and set(summary["joints"]) == {"left_hip", "right_hip"}
    assert summary["settings"]["population"] == 6 and summary["settings"]["iterations"] == 2
    for joint in ("left_hip", "right_hip"):
        before, after = (float(v) for v in table[joint]["iae"])
        assert after < before, (joint, before, after)
        # prediction = session: the tuner's predicted IAE is the measured one
        assert math.isclose(summary["joints"][joint]["cost"], after, rel_tol=0.02), joint
        assert math.isclose(summary["joints"][joint]["cost_in_use"], before, rel_tol=0.02)

    report = run_dir / "report" / "report.md"
    assert report.is_file() and f"report: {report}" in proc.stdout
    text = report.read_text()
    assert "| left_hip | RMSE [rad] |" in text
    pngs = list((run_dir / "report").glob("*/*.png"))
    assert len(pngs) == 8 and all(p.stat().st_size > 1000 for p in pngs), pngs
    # one before/after figure per joint, shown on the page
    compare = sorted(p.name for p in (run_dir / "report").glob("compare_*.png"))
    assert compare == [f"compare_{j}.png" for j in sorted(table)], compare
    assert all(f"]({name})" in text for name in compare), text


def start_demo(args: list[str], ros_env, token: str, marker: str):
    """Start exo-demo (marked with ``token``); a reader thread collects its output lines
    and sets the returned event once a line contains ``marker``."""
    proc = subprocess.Popen(
        [str(EXO_DEMO), *args, "--domain-id", ros_env["ROS_DOMAIN_ID"]],
        env=demo_env(ros_env, token), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        text=True)
    lines: list[str] = []
    seen = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if marker in line:
                seen.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    return proc, lines, seen, reader


def reap(proc: subprocess.Popen, reader: threading.Thread, lines: list[str]) -> str:
    """Kill the demo if it still runs; return everything it printed."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()
    reader.join(timeout=5)
    return "".join(lines)


@pytest.mark.timeout(300)
def test_demo_ctrl_c_leaves_no_process(tmp_path, ros_env):
    token = uuid.uuid4().hex
    proc, lines, seen, reader = start_demo(
        ["--quick", "--output-dir", str(tmp_path / "bags")], ros_env, token,
        "recorder listening")
    try:
        assert seen.wait(240), "".join(lines)
        # the first session is running: recorder, plant, trajectory and the PID nodes
        alive = marked_processes(token)
        assert len(alive) >= 7, (alive, "".join(lines))
        time.sleep(1.0)
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=90)
    finally:
        out = reap(proc, reader, lines)
    assert code == 130, out
    assert "interrupted" in out, out
    assert wait_no_process(token) == [], out


@pytest.mark.timeout(200)
def test_demo_failure_reports_the_reason_and_leaves_no_process(tmp_path, ros_env):
    """A node that refuses its configuration stops the demo: exit 1, its reason, no process."""
    token = uuid.uuid4().hex
    proc = subprocess.run(
        [str(EXO_DEMO), "--quick", "--robot", "rax1", "--output-dir", str(tmp_path / "bags"),
         "--domain-id", ros_env["ROS_DOMAIN_ID"],
         "--set", "nodes.trajectory.parameters.range_deg=[0.0, 500.0]"],
        env=demo_env(ros_env, token), capture_output=True, text=True, timeout=180)
    log = f"stdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert proc.returncode == 1, log
    assert "session before: node(s) failed: trajectory (exit code 2)" in proc.stderr, log
    assert "range_deg" in proc.stderr and "[0, 180] deg" in proc.stderr, log
    assert "[2/4]" not in proc.stdout, log
    assert wait_no_process(token) == [], log


@pytest.mark.timeout(300)
def test_demo_node_killed_during_tuning_is_named(tmp_path, ros_env):
    """SIGKILL to a PID node while the tuner runs: exit 1, the message names the dead node
    (not the tune call it cut short), and no process is left."""
    token = uuid.uuid4().hex
    proc, lines, tuning, reader = start_demo(
        ["--quick", "--iterations", "200", "--output-dir", str(tmp_path / "bags")], ros_env,
        token, "tuner: left_hip (1/2) iteration")
    try:
        assert tuning.wait(240), "".join(lines)
        victims = [p for p in marked_processes(token)
                   if b"__node:=pid_right_hip" in Path(f"/proc/{p}/cmdline").read_bytes()]
        assert len(victims) == 1, victims
        os.kill(victims[0], signal.SIGKILL)
        code = proc.wait(timeout=120)
    finally:
        out = reap(proc, reader, lines)
    assert code == 1, out
    assert "tuning: node(s) failed: pid_right_hip (killed by SIGKILL)" in out, out
    assert "[3/4]" not in out, out
    assert wait_no_process(token) == [], out


def test_warm_up_runs_the_tuners_code_path_with_the_bundled_gains():
    """The demo's kernel warm-up: the gains read from the bundled YAML are Table 8's, and the
    tuner warm-up is a real (tiny) tuning of the demo's kind."""
    from exo_ros.demo_gate import gains_in_files, warm_node_kernels, warm_tuner_kernels
    from exo_ros.launcher import CONFIG_DIR

    gains = gains_in_files([CONFIG_DIR / "lle_abbo_gains.yaml"])
    assert len(gains) == 24
    assert gains["gains.left_hip.kp"] == 0.633 and gains["gains.right_knee.n"] == 68.1906
    warm_node_kernels("lle")
    n = warm_tuner_kernels("lle", "abbo", "gait", "left_hip", 1000.0,
                           [CONFIG_DIR / "lle_abbo_gains.yaml"])
    assert n >= 4  # the population was evaluated
