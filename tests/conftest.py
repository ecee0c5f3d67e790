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

Markers ``unit`` and ``graph`` (registered in ``pyproject.toml``): every test gets one at
collection (:func:`pytest_collection_modifyitems`), from what its code uses
(:func:`uses_graph`): ``graph`` if the test, one of its fixtures, or a function or class of
``tests/``, ``bench/`` or ``scripts/`` it refers to (followed transitively) starts a process
(``subprocess``, ``multiprocessing``, a Dask ``LocalCluster``, the graph helpers'
``NodeGroup`` / ``run_node``) or a DDS participant (``rclpy.init``, ``rclpy.create_node``,
``GraphClient``, the ``ros_env`` fixture); ``unit`` otherwise. A test may set either marker
itself; then it is kept. ``make unit`` runs ``pytest -m unit``. A test classified ``unit``
that still starts a process or calls ``rclpy.init`` (through code of the packages) is named
at the end of the session, so that the rule can be told (mark it ``graph``).

Safety net: at the end of the session, any process that a test started and left running
(a direct child of the pytest process) gets SIGTERM, then SIGKILL, and is reported, so that
a failed DDS test does not leave nodes behind on the shared machine.
"""

from __future__ import annotations

import fcntl
import inspect
import os
import random
import signal
import sys
import tempfile
import time
import types
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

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




# --- markers: unit / graph -------------------------------------------------------------------
TESTS_DIR = Path(__file__).resolve().parent
#: Code whose functions the rule follows: the tests and the repository's tools they import.
FOLLOWED_DIRS = (TESTS_DIR, TESTS_DIR.parent / "bench", TESTS_DIR.parent / "scripts")
#: Names whose use means: the code starts a process or a DDS participant.
GRAPH_NAMES = frozenset({
    "subprocess", "Popen", "multiprocessing", "ProcessPoolExecutor", "LocalCluster", "fork",
    "NodeGroup", "GraphClient", "run_node", "isolate_this_process", "create_node",
    "executable",  # sys.executable: a command line for a child Python
    "DaskExecutor", "GraphRunner",  # exo_tuner.sweep's cluster, exo_ros.launcher's processes
})  # fmt: skip
#: String constants that select a process-starting path (``--executor dask``).
GRAPH_STRINGS = frozenset({"dask"})
#: Fixtures that only a graph test needs.
GRAPH_FIXTURES = frozenset({"ros_env", "ros_domain_id"})


def _code_names(code: types.CodeType) -> set[str]:
    """Global and attribute names used by ``code`` and its nested functions/comprehensions,
    and its string constants."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _code_names(const)
        elif isinstance(const, str) and const in GRAPH_STRINGS:
            names.add(const)
    return names


def _in_tests(obj: Any) -> bool:
    try:
        path = Path(inspect.getfile(obj)).resolve()
    except (TypeError, OSError):
        return False
    return any(path.is_relative_to(d) for d in FOLLOWED_DIRS)


def uses_graph(obj: Any, _seen: set[int] | None = None) -> bool:
    """True if the function or class ``obj`` starts a process or a DDS participant, itself or
    through the functions and classes of ``tests/`` it refers to (followed transitively)."""
    seen = set() if _seen is None else _seen
    if id(obj) in seen:
        return False
    seen.add(id(obj))
    obj = inspect.unwrap(obj)
    inner = getattr(getattr(obj, "hypothesis", None), "inner_test", None)
    if inner is not None:  # a @given test: its body
        obj = inner
    if inspect.isclass(obj):
        members = [v for v in vars(obj).values() if inspect.isfunction(v)
                   or isinstance(v, (staticmethod, classmethod, property))]
        funcs = [getattr(m, "__func__", None) or getattr(m, "fget", None) or m
                 for m in members]
        return any(uses_graph(f, seen) for f in funcs if f is not None)
    code = getattr(obj, "__code__", None)
    if code is None:
        return False
    names = _code_names(code)
    if names & (GRAPH_NAMES | GRAPH_STRINGS) or ("rclpy" in names and "init" in names):
        return True
    glob = getattr(obj, "__globals__", {})
    for name in names:
        ref = glob.get(name)
        if isinstance(ref, types.ModuleType) and ref.__name__.split(".")[0] == "rclpy" \
                and "init" in names:
            return True
        if (inspect.isfunction(ref) or inspect.isclass(ref)) and _in_tests(ref) \
                and uses_graph(ref, seen):
            return True
        if isinstance(ref, types.ModuleType) and _in_tests(ref):  # e.g. a bench/ module
            for attr in names:
                sub = getattr(ref, attr, None)
                if (inspect.isfunction(sub) or inspect.isclass(sub)) and _in_tests(sub) \
                        and uses_graph(sub, seen):
                    return True
    return False


def _fixture_funcs(item: pytest.Item) -> list[Any]:
    info = getattr(item, "_fixtureinfo", None)
    out = []
    for name in getattr(item, "fixturenames", ()):
        if name == "_unit_tests_start_no_process":  # the watch below, not the test's
            continue
        for fdef in (info.name2fixturedefs.get(name, ()) if info is not None else ()):
            out.append((name, fdef.func))
    return out


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark every test ``unit`` or ``graph`` (unless it carries one of them already)."""
    for item in items:
        if item.get_closest_marker("unit") or item.get_closest_marker("graph"):
            continue
        fixtures = _fixture_funcs(item)
        graph = any(n in GRAPH_FIXTURES for n, _ in fixtures) or uses_graph(
            getattr(item, "function", None) or item.obj
        ) or any(_in_tests(f) and uses_graph(f) for _, f in fixtures)
        item.add_marker(pytest.mark.graph if graph else pytest.mark.unit)


_MISCLASSIFIED: dict[str, str] = {}


@pytest.fixture(autouse=True)
def _unit_tests_start_no_process(request: pytest.FixtureRequest) -> Iterator[None]:
    """Note a ``unit`` test that starts a process or calls ``rclpy.init`` (reported at the end
    of the session: the marker rule missed it)."""
    if request.node.get_closest_marker("unit") is None:
        yield
        return
    import subprocess

    real_popen_init = subprocess.Popen.__init__
    name = request.node.nodeid

    def popen_init(self, *args: Any, **kwargs: Any) -> None:
        _MISCLASSIFIED.setdefault(name, "starts a process")
        real_popen_init(self, *args, **kwargs)

    rclpy = sys.modules.get("rclpy")
    real_init = getattr(rclpy, "init", None)

    def rclpy_init(*args: Any, **kwargs: Any) -> Any:
        _MISCLASSIFIED.setdefault(name, "calls rclpy.init")
        return real_init(*args, **kwargs)

    import multiprocessing.process as mp_process

    real_start = mp_process.BaseProcess.start

    def process_start(self: Any) -> None:
        _MISCLASSIFIED.setdefault(name, "starts a multiprocessing process")
        real_start(self)

    subprocess.Popen.__init__ = popen_init  # type: ignore[method-assign]
    mp_process.BaseProcess.start = process_start  # type: ignore[method-assign]
    if real_init is not None:
        rclpy.init = rclpy_init
    try:
        yield
    finally:
        subprocess.Popen.__init__ = real_popen_init  # type: ignore[method-assign]
        mp_process.BaseProcess.start = real_start  # type: ignore[method-assign]
        if real_init is not None:
            rclpy.init = real_init


def pytest_terminal_summary(terminalreporter: Any) -> None:
    """Name the ``unit`` tests that started a process or a participant anyway."""
    if _MISCLASSIFIED:
        terminalreporter.write_line(
            "marked unit but started a process or rclpy (mark them graph, or extend "
            "tests/conftest.py GRAPH_NAMES):", yellow=True)
        for nodeid, what in sorted(_MISCLASSIFIED.items()):
            terminalreporter.write_line(f"  {nodeid}: {what}", yellow=True)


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
