"""Session-wide test isolation for every test that starts ROS 2 processes.

When pytest loads it (``pytest_configure``: before any test module is collected, so before
any imports ``rclpy``) this conftest exports into ``os.environ``, so that every subprocess
started by a test inherits them:

``ROS_DOMAIN_ID``
    A random domain id in ``[100, 200]`` that no other concurrent test run on this
    machine holds: the id is claimed with an exclusive ``flock`` on
    ``$TMPDIR/exo_ros_domain_<id>.lock`` for the whole session. Set
    ``EXO_TEST_ROS_DOMAIN_ID`` to force a given id.
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
    Discovery never leaves the machine (``ROS_STATIC_PEERS`` is cleared).
``AMENT_PREFIX_PATH``
    ``sys.prefix`` (the venv, an ament prefix holding the rclpy wheels and the
    ``exo_ros`` package index entry) first, then whatever was set before.
``ROS_LOG_DIR``
    A per-session temporary directory, so that test runs do not fill ``~/.ros/log``.

The fixture :func:`ros_env` returns a copy of the environment for ``subprocess`` calls;
:func:`ros_domain_id` returns the claimed id.

:func:`claim_domain_id` is the domain locking on its own, for the benchmarks: importing this
module changes nothing (``bench/bench_recorder.py`` imports it the way
``bench/bench_graph.py`` imports ``tests/graph_helpers.py``, and honours ``ROS_DOMAIN_ID``).

Safety net: at the end of the session, any process that a test started and left running
(a direct child of the pytest process) gets SIGTERM, then SIGKILL, and is reported, so that
a failed DDS test does not leave nodes behind on the shared machine.
"""

from __future__ import annotations

import fcntl
import os
import random
import signal
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import IO

import pytest

from exo_msgs_py.network import DISCOVERY_RANGE_VAR, force_localhost

DOMAIN_ID_MIN = 100
DOMAIN_ID_MAX = 200

_lock_handle: IO[str] | None = None


def claim_domain_id(forced_var: str = "EXO_TEST_ROS_DOMAIN_ID") -> int:
    """Claim a ROS domain id that no other concurrent test session on this machine holds.

    The id is held with an exclusive ``flock`` on ``$TMPDIR/exo_ros_domain_<id>.lock``
    until this process exits (the descriptor is not inherited by subprocesses).

    Parameters
    ----------
    forced_var : str
        Environment variable that, when set, forces the id (no lock is taken): the test
        session uses ``EXO_TEST_ROS_DOMAIN_ID``, a benchmark ``ROS_DOMAIN_ID``.

    Returns
    -------
    int
        The claimed domain id, in ``[DOMAIN_ID_MIN, DOMAIN_ID_MAX]`` (or the forced one).

    Raises
    ------
    RuntimeError
        If ``forced_var`` is malformed or every id in the range is taken.
    """
    global _lock_handle
    forced = os.environ.get(forced_var)
    if forced:
        try:
            value = int(forced)
        except ValueError as exc:
            raise RuntimeError(f"{forced_var} = {forced!r} is not an integer in [0, 232]") from exc
        if not 0 <= value <= 232:
            raise RuntimeError(f"{forced_var} = {value} is outside [0, 232]")
        return value
    candidates = list(range(DOMAIN_ID_MIN, DOMAIN_ID_MAX + 1))
    random.SystemRandom().shuffle(candidates)
    lock_dir = Path(tempfile.gettempdir())
    for domain_id in candidates:
        handle = open(lock_dir / f"exo_ros_domain_{domain_id}.lock", "a+")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        _lock_handle = handle  # kept open (and locked) until the interpreter exits
        return domain_id
    raise RuntimeError(
        f"every ROS_DOMAIN_ID in [{DOMAIN_ID_MIN}, {DOMAIN_ID_MAX}] is held by another test run"
    )


def _isolate_environment() -> None:
    """Export the isolation variables into ``os.environ`` (inherited by subprocesses)."""
    os.environ["ROS_DOMAIN_ID"] = str(claim_domain_id())
    force_localhost(os.environ)  # the range LOCALHOST, no static peers, no ROS_LOCALHOST_ONLY
    previous = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes = [sys.prefix] + [p for p in previous if p != sys.prefix]
    os.environ["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    os.environ["ROS_LOG_DIR"] = tempfile.mkdtemp(prefix="exo_ros_test_log_")
    # The console scripts live beside the interpreter; make sure subprocesses find them.
    bin_dir = str(Path(sys.executable).parent)
    path = os.environ.get("PATH", "").split(os.pathsep)
    if bin_dir not in path:
        os.environ["PATH"] = os.pathsep.join([bin_dir, *path])


SHM_DIR = Path("/dev/shm")


def remove_stale_fastdds_segments(shm_dir: Path = SHM_DIR) -> list[str]:
    """Remove Fast DDS shared-memory files that no live process has open or mapped.

    A process killed while it creates a shared-memory port (a test that SIGKILLs a node
    during start-up) leaves a segment that was never initialised; Fast DDS 3.2 then spins
    forever in ``SharedMemGlobal::open_port_internal`` in every later participant that opens
    that port, whatever its domain (seen here: a whole suite hung in ``rmw_create_node``).
    A file that no process holds is garbage. Called once, at session start (CI runs on the
    machine a session leaves); not before each test: removed while this process's own
    participants were alive, some files that no process has open or mapped at that instant
    still mattered (a module-scoped probe node then never discovered the nodes the next
    tests started). Returns the names removed.
    """
    files = [*shm_dir.glob("fastdds_*"), *shm_dir.glob("sem.fastdds_*")]
    if not files:
        return []
    in_use: set[str] = set()
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            for fd in (proc / "fd").iterdir():
                target = os.readlink(fd)
                if target.startswith(str(shm_dir)):
                    in_use.add(target.removesuffix(" (deleted)"))
            for line in (proc / "maps").read_text().splitlines():
                i = line.find(str(shm_dir))
                if i >= 0:
                    in_use.add(line[i:].removesuffix(" (deleted)"))
        except OSError:  # the process ended, or is not ours to read
            continue
    removed = []
    for f in files:
        if str(f) not in in_use:
            try:
                f.unlink()
                removed.append(f.name)
            except OSError:
                pass
    return removed


def pytest_configure(config: pytest.Config) -> None:
    """Isolate the session (runs before any test module is collected and imports rclpy)."""
    _isolate_environment()
    remove_stale_fastdds_segments()




def pytest_report_header(config: pytest.Config) -> list[str]:
    """Print the isolation settings at the top of the pytest report."""
    return [
        f"ROS isolation: ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']} "
        f"{DISCOVERY_RANGE_VAR}={os.environ[DISCOVERY_RANGE_VAR]} "
        f"AMENT_PREFIX_PATH={os.environ['AMENT_PREFIX_PATH']}"
    ]


@pytest.fixture(scope="session")
def ros_domain_id() -> int:
    """Return the ROS domain id claimed for this test session.

    Returns
    -------
    int
        The value of ``ROS_DOMAIN_ID`` exported for this session.
    """
    return int(os.environ["ROS_DOMAIN_ID"])


@pytest.fixture()
def ros_env() -> Iterator[dict[str, str]]:
    """Return a copy of the isolated environment, for ``subprocess`` ``env=``.

    Yields
    ------
    dict[str, str]
        A fresh copy of ``os.environ`` (with the isolation variables) that a test may modify.
    """
    yield dict(os.environ)


def _leftover_children() -> dict[int, str]:
    """Live direct children of this process, ``{pid: command line}`` (Linux ``/proc``)."""
    me = os.getpid()
    found: dict[int, str] = {}
    for entry in Path("/proc").iterdir() if Path("/proc").is_dir() else ():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            fields = stat.rsplit(")", 1)[1].split()
            state, ppid = fields[0], int(fields[1])
            if ppid != me or state == "Z":
                continue
            cmd = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        if "multiprocessing" in cmd:  # e.g. the resource tracker, which exits by itself
            continue
        found[int(entry.name)] = cmd.strip()
    return found


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    """Stop (by pid) the processes tests left running, and say which they were."""
    leftovers = _leftover_children()
    if not leftovers:
        return
    for sig, wait in ((signal.SIGTERM, 3.0), (signal.SIGKILL, 2.0)):
        alive = [p for p in _leftover_children() if p in leftovers]  # still our children
        for pid in alive:
            try:
                if os.getpgid(pid) == pid:  # own process group (start_new_session): the
                    os.killpg(pid, sig)  # whole group, grandchildren included
                else:
                    os.kill(pid, sig)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline and any(p in _leftover_children() for p in alive):
            time.sleep(0.05)
    for pid in leftovers:  # reap, so no zombie is left either
        try:
            os.waitpid(pid, os.WNOHANG)
        except ChildProcessError:
            pass
    reporter = session.config.pluginmanager.get_plugin("terminalreporter")
    lines = [f"  pid {pid}: {cmd[:200]}" for pid, cmd in sorted(leftovers.items())]
    message = "tests left these processes running; conftest stopped them:\n" + "\n".join(lines)
    if reporter is not None:
        reporter.write_line(message, yellow=True)
    else:
        print(message, file=sys.stderr)
