"""A node's stop is bounded: a second SIGINT/SIGTERM, or the stop deadline, forces the exit.

Issue 17 §3: after the first signal, later signals did nothing, so a stall in
``destroy_node``, rclpy's shutdown or the interpreter's exit could only end with SIGKILL.
Here a node built on :func:`exo_ros.nodes.common.run_node` stalls in C on its way out (a
self-deadlocked pthread mutex, GIL released, which no signal interrupts and where no Python
signal handler can run), like a stuck rmw call. The 200-stop measurement of real PID nodes
is ``scripts/stop_stress.py``.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import textwrap
import time

import pytest
from graph_helpers import isolated_env

STALL_NODE = textwrap.dedent(
    """
    import ctypes, sys
    from exo_ros.nodes import STOP, install_stop_handlers
    install_stop_handlers()
    from exo_ros.nodes.common import ExoNode, run_node

    class Stall(ExoNode):
        def __init__(self):
            super().__init__("stall_node")
            self.ticks = 0
            self.create_timer(0.05, self.tick)

        def tick(self):  # printed from a callback: the node spins
            self.ticks += 1
            if self.ticks == 1:
                print("ready", flush=True)

        def on_forced_exit(self):
            print("on_forced_exit: state saved", flush=True)

        def on_shutdown(self):
            print("stalling", flush=True)
            libc = ctypes.CDLL(None)
            m = ctypes.create_string_buffer(64)
            libc.pthread_mutex_init(m, None)
            libc.pthread_mutex_lock(m)
            libc.pthread_mutex_lock(m)  # deadlock in C

    sys.exit(run_node(Stall, ["stall_node"], "stall_node"))
    """
)


def start_stall(tmp_path, **env_extra) -> subprocess.Popen:
    script = tmp_path / "stall_node.py"
    script.write_text(STALL_NODE)
    env = {**isolated_env(), **env_extra}
    return subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_line(proc: subprocess.Popen, needle: str, timeout: float = 120.0) -> None:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        line = proc.stdout.readline()
        if needle in line:
            return
        if not line and proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode} before {needle!r}: "
                                 f"{proc.stderr.read()}")
    raise AssertionError(f"no {needle!r} within {timeout} s")


def finish(proc: subprocess.Popen, timeout: float = 60.0) -> tuple[int, str, str]:
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        raise AssertionError(f"the node did not exit: it had to be SIGKILLed\n{err}") from None
    return proc.returncode, out, err


@pytest.mark.parametrize(("first", "second"), [(signal.SIGINT, signal.SIGTERM),
                                               (signal.SIGTERM, signal.SIGINT),
                                               (signal.SIGINT, signal.SIGINT)])
def test_a_second_signal_forces_the_exit_of_a_stalled_stop(tmp_path, first, second):
    # deadline far away: only the second signal can end this stop
    proc = start_stall(tmp_path, EXO_STOP_DEADLINE_S="3600")
    wait_line(proc, "ready")
    proc.send_signal(first)
    wait_line(proc, "stalling")  # the stop is stuck in C now
    assert proc.poll() is None
    proc.send_signal(second)
    rc, out, err = finish(proc)
    assert rc == 128 + int(second), err
    assert "on_forced_exit: state saved" in out  # the state hook ran before os._exit
    assert f"stopped by {first.name}" in err
    assert f"second stop signal ({second.name}): forced exit ({128 + int(second)})" in err


def test_the_stop_deadline_forces_the_exit_without_a_second_signal(tmp_path):
    proc = start_stall(tmp_path, EXO_STOP_DEADLINE_S="1.0")
    wait_line(proc, "ready")
    proc.send_signal(signal.SIGINT)
    wait_line(proc, "stalling")
    rc, out, err = finish(proc)
    assert rc == 128 + int(signal.SIGINT), err
    assert "on_forced_exit: state saved" in out
    assert "still stopping 1 s after SIGINT: forced exit (130)" in err


def test_a_normal_stop_is_not_forced(tmp_path):
    """Without a stall, SIGINT then an immediate SIGTERM (the demo runner's escalation,
    landing during the clean stop) still ends the node: cleanly or forced, never killed."""
    script = tmp_path / "plain_node.py"
    script.write_text(STALL_NODE.replace("def on_shutdown", "def _unused"))
    env = isolated_env()
    for second in (None, signal.SIGTERM):
        proc = subprocess.Popen([sys.executable, str(script)], env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, start_new_session=True)
        wait_line(proc, "ready")
        proc.send_signal(signal.SIGINT)
        if second is not None:
            proc.send_signal(second)
        rc, out, err = finish(proc)
        if second is None:
            assert rc == 0 and "forced exit" not in err and "on_forced_exit" not in out, err
        else:  # the two may arrive in either order
            assert rc in (0, 128 + int(signal.SIGINT), 128 + int(second)), err


def test_a_process_that_does_not_spin_through_run_node_is_left_alone(tmp_path):
    """The recorder imports ``exo_ros.nodes`` (the watcher starts) but installs its own
    handlers and never sets ``STOP["spinning"]``: its signals are its own (its bag)."""
    script = tmp_path / "own_handlers.py"
    script.write_text(textwrap.dedent(
        """
        import signal, sys, time
        from exo_ros.nodes import install_stop_handlers
        install_stop_handlers()  # as at the import of exo_ros.nodes in a node process
        got = []
        signal.signal(signal.SIGINT, lambda s, f: got.append(s))
        signal.signal(signal.SIGTERM, lambda s, f: got.append(s))
        print("ready", flush=True)
        while len(got) < 3:
            time.sleep(0.01)
        time.sleep(1.5)  # past a 1 s stop deadline: still alive, saving its data
        print("saved", len(got), flush=True)
        """))
    proc = subprocess.Popen([sys.executable, str(script)],
                            env={**isolated_env(), "EXO_STOP_DEADLINE_S": "1.0"},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    wait_line(proc, "ready")
    for s in (signal.SIGINT, signal.SIGTERM, signal.SIGINT):
        proc.send_signal(s)
        time.sleep(0.05)
    rc, out, err = finish(proc)
    assert rc == 0 and "saved 3" in out and "forced exit" not in err, (rc, out, err)
