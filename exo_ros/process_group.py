"""Processes of a node graph: start, log prefixes, the stop sequence, the dead-node report.

No ROS import. Used by ``exo-launch`` (:mod:`exo_ros.launcher`), ``exo-demo``
(:mod:`exo_ros.demo`), the graph tests and the benchmarks (through
:mod:`exo_ros.node_group`):

* :func:`start_process`: every node in its own process group (killed as a whole at the end)
  and, on Linux, with a parent-death signal, so nothing outlives the process that started it;
* :func:`log_prefix`: the ``[<name>]`` prefix of every line a node prints (and
  :func:`node_error_lines`, which reads a node's errors back from a log of such lines);
* :class:`StopSequence`: the one stop sequence, SIGINT, then SIGTERM, then SIGKILL, each after
  a timeout; :func:`stop_processes` runs it to completion, :class:`GraphRunner` steps through
  it while it keeps reading the nodes' output;
* :func:`describe_exit`, :data:`CLEAN_SHUTDOWN_CODES`, :func:`failed_nodes_text`: the report of
  a node that died.

This module is about 670 lines: :class:`GraphRunner` alone, one supervision loop, is half of
it; its parts only make sense together.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import math
import os
import selectors
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from exo_ros.graph_config import NodeSpec
from exo_sim.errors import ConfigError

__all__ = [
    "CLEAN_SHUTDOWN_CODES",
    "GraphRunner",
    "StopSequence",
    "child_setup",
    "describe_exit",
    "failed_nodes_text",
    "log_prefix",
    "node_error_lines",
    "start_process",
    "stop_processes",
]

_PR_SET_PDEATHSIG = 1
_libc: ctypes.CDLL | None = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover - exotic libc
        _libc = None

_COLOURS = ("36", "32", "35", "33", "34", "31", "96", "92", "95", "93", "94")
#: Exit statuses of a node stopped by the stop sequence's SIGINT or SIGTERM (or exiting 0):
#: killed by the signal (negative) or exiting with 128 + the signal, as the nodes do.
CLEAN_SHUTDOWN_CODES: frozenset[int] = frozenset(
    {
        0,
        -signal.SIGINT,
        -signal.SIGTERM,
        128 + signal.SIGINT,
        128 + signal.SIGTERM,
    }
)


# --------------------------------------------------------------------------------------------
# start
# --------------------------------------------------------------------------------------------


def child_setup(parent_pid: int) -> None:  # pragma: no cover - runs in the child
    """Runs in the child between fork and exec: die with the parent (Linux).

    Parameters
    ----------
    parent_pid : int
        Pid of the starting process; if it is already gone, the child exits at once.
    """
    if _libc is not None:
        _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)


def start_process(
    cmd: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    stdout: int | IO | None = subprocess.PIPE,
    stderr: int | IO | None = subprocess.PIPE,
    cwd: str | os.PathLike[str] | None = None,
    parent_death: bool = True,
) -> subprocess.Popen[bytes]:
    """Start ``cmd`` in its own process group (session), stdin from ``/dev/null``.

    Parameters
    ----------
    cmd : sequence of str
        The command line.
    env : mapping, optional
        The child's environment (default: this process's).
    stdout, stderr : int or file, optional
        As for :class:`subprocess.Popen` (default: pipes).
    cwd : str or PathLike, optional
        Working directory of the child.
    parent_death : bool
        On Linux, SIGTERM the child when the thread that started it dies
        (``PR_SET_PDEATHSIG``), so nothing outlives a killed launcher. Start long-lived
        children from the main thread, or pass False.

    Returns
    -------
    subprocess.Popen

    Raises
    ------
    OSError
        If the executable cannot be run.
    """
    parent = os.getpid()
    preexec = (lambda: child_setup(parent)) if parent_death and _libc is not None else None
    return subprocess.Popen(
        list(cmd),
        stdin=subprocess.DEVNULL,
        stdout=stdout,
        stderr=stderr,
        env=None if env is None else dict(env),
        cwd=cwd,
        start_new_session=True,
        preexec_fn=preexec,
    )


# --------------------------------------------------------------------------------------------
# log prefixes and the dead-node report
# --------------------------------------------------------------------------------------------


def log_prefix(name: str, index: int = 0, width: int = 0, colour: bool = False) -> str:
    """The prefix of a node's output lines: ``[<name>]``, padded, optionally coloured.

    Parameters
    ----------
    name : str
        Node name.
    index : int
        Position of the node in the graph (picks the colour).
    width : int
        Longest node name of the graph (the tags are padded to line up).
    colour : bool
        Wrap the tag in an ANSI colour.

    Returns
    -------
    str
        E.g. ``"[plant_sim]      "``.
    """
    tag = f"[{name}]".ljust(width + 2)
    if colour:
        return f"\033[{_COLOURS[index % len(_COLOURS)]}m{tag}\033[0m "
    return f"{tag} "


def describe_exit(returncode: int) -> str:
    """Return a human-readable exit status: ``exit code 3`` or ``killed by SIGKILL``.

    Parameters
    ----------
    returncode : int
        ``Popen.returncode`` (negative: killed by that signal).

    Returns
    -------
    str
    """
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


def node_error_lines(log_path: Path, nodes: Iterable[str], per_node: int = 1) -> list[str]:
    """The last error lines ``nodes`` wrote to a log of :func:`log_prefix`-ed lines.

    Parameters
    ----------
    log_path : Path
        The log (uncoloured prefixes).
    nodes : iterable of str
        Node names.
    per_node : int
        Lines kept per node (the last ones).

    Returns
    -------
    list of str
        ``"<name>: <line>"`` for every line of a node that mentions ``error``; empty if the
        log cannot be read.
    """
    try:
        lines = log_path.read_text(errors="replace").splitlines()
    except OSError:
        return []
    out = []
    for name in nodes:
        mine = [ln.split("]", 1)[1].strip() for ln in lines
                if ln.startswith(f"[{name}]") and "error" in ln.lower()]
        out += [f"{name}: {m}" for m in mine[-per_node:]]
    return out


def failed_nodes_text(what: str, failed: Mapping[str, int], log_path: Path) -> str:
    """One line on the nodes of a step that failed: names, exit statuses, their own reasons.

    Parameters
    ----------
    what : str
        The step (``"session before"``, ...).
    failed : mapping of str to int
        Exit status per failed node.
    log_path : Path
        The log of the nodes' output (see :func:`node_error_lines`).

    Returns
    -------
    str
    """
    reasons = node_error_lines(log_path, failed)
    return (f"{what}: node(s) failed: "
            + ", ".join(f"{n} ({describe_exit(c)})" for n, c in failed.items())
            + (": " + " | ".join(reasons) if reasons else " (see the log)"))


# --------------------------------------------------------------------------------------------
# the stop sequence
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class StopSequence:
    """SIGINT, then SIGTERM, then SIGKILL, each sent when the previous one's timeout ran out.

    Attributes
    ----------
    sigint_timeout : float
        Seconds to wait after SIGINT before sending SIGTERM.
    sigterm_timeout : float
        Seconds to wait after SIGTERM before sending SIGKILL.
    sigkill_timeout : float
        Seconds to wait after SIGKILL for the process to be reaped.
    """

    sigint_timeout: float = 5.0
    sigterm_timeout: float = 3.0
    sigkill_timeout: float = 2.0

    def __post_init__(self) -> None:
        if min(self.sigint_timeout, self.sigterm_timeout, self.sigkill_timeout) < 0:
            raise ConfigError("timeouts", "must be >= 0 s")

    def stages(self) -> tuple[tuple[signal.Signals, float], ...]:
        """The ``(signal, timeout s)`` stages, in order.

        Returns
        -------
        tuple of (signal.Signals, float)
        """
        return (
            (signal.SIGINT, self.sigint_timeout),
            (signal.SIGTERM, self.sigterm_timeout),
            (signal.SIGKILL, self.sigkill_timeout),
        )


def _send(proc: subprocess.Popen, sig: int, group: bool) -> bool:
    """Send ``sig`` to ``proc`` (its process group if ``group``); False if it is gone."""
    try:
        if group:
            os.killpg(proc.pid, sig)
        else:
            proc.send_signal(sig)
    except (ProcessLookupError, PermissionError):
        return False
    return True


def stop_processes(
    procs: Sequence[subprocess.Popen],
    sequence: StopSequence | None = None,
    *,
    group: bool = True,
) -> int:
    """Run the stop sequence on ``procs`` until every one has exited; reap them.

    Each stage signals the processes still running and waits (at most its timeout) for all
    of them; after SIGKILL, the wait for the reaping is unbounded.

    Parameters
    ----------
    procs : sequence of subprocess.Popen
        The processes.
    sequence : StopSequence, optional
        The timeouts (default :class:`StopSequence` ()).
    group : bool
        Signal each process's group (True) or only the process (False).

    Returns
    -------
    int
        The stages needed: 0 none (every process had exited), 1 SIGINT, 2 SIGTERM,
        3 SIGKILL.
    """
    sequence = sequence or StopSequence()
    used = 0
    for sig, timeout in sequence.stages():
        alive = [p for p in procs if p.poll() is None]
        if not alive:
            break
        alive = [p for p in alive if _send(p, sig, group)]
        if not alive:
            break
        used += 1
        deadline = time.monotonic() + timeout
        for p in alive:
            try:
                p.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                break
    for p in procs:
        p.wait()
    return used


# --------------------------------------------------------------------------------------------
# the supervisor of a running graph
# --------------------------------------------------------------------------------------------


class _Child:
    """One running node: its process, its output pipes and their partial lines."""

    def __init__(self, spec: NodeSpec, cmd: list[str], proc: subprocess.Popen[bytes]) -> None:
        self.spec = spec
        self.cmd = cmd
        self.proc = proc
        self.pending: dict[int, bytes] = {}
        self.open_fds: set[int] = set()
        self.reported = False

    @property
    def name(self) -> str:
        return self.spec.name


class GraphRunner:
    """Run a list of node commands as separate process groups until told to stop.

    Parameters
    ----------
    commands : sequence of (NodeSpec, list of str)
        What :func:`graph_commands` returns (any command works; the tests use tiny dummies).
    stdout, stderr : text stream, optional
        Where prefixed node output goes (child stdout to ``stdout``, child stderr to
        ``stderr``); the launcher's own messages go to ``stderr``.
    sigint_timeout : float
        Seconds to wait after SIGINT before sending SIGTERM (:class:`StopSequence`).
    sigterm_timeout : float
        Seconds to wait after SIGTERM before sending SIGKILL.
    shutdown_on_required_exit : bool
        Shut the graph down when a required node exits on its own (default True).
    colour : bool, optional
        Colour the prefixes; default: when ``stdout`` is a terminal and NO_COLOR is unset.
    env : mapping, optional
        Environment of the children (default ``os.environ``); PYTHONUNBUFFERED=1 is added.
    """

    def __init__(
        self,
        commands: Sequence[tuple[NodeSpec, list[str]]],
        *,
        stdout: IO[str] | None = None,
        stderr: IO[str] | None = None,
        sigint_timeout: float = 5.0,
        sigterm_timeout: float = 3.0,
        shutdown_on_required_exit: bool = True,
        colour: bool | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        names = [spec.name for spec, _ in commands]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ConfigError("nodes", f"names must be unique; repeated: {', '.join(dupes)}")
        self.stop_sequence = StopSequence(sigint_timeout, sigterm_timeout)
        self.commands = list(commands)
        self.out = stdout if stdout is not None else sys.stdout
        self.err = stderr if stderr is not None else sys.stderr
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.shutdown_on_required_exit = shutdown_on_required_exit
        if colour is None:
            colour = bool(getattr(self.out, "isatty", lambda: False)()) and not os.environ.get(
                "NO_COLOR"
            )
        self.colour = colour
        self.env = dict(os.environ if env is None else env)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.children: list[_Child] = []
        self.failures: list[tuple[str, int]] = []
        self.exit_codes: dict[str, int] = {}
        self._width = max((len(n) for n in names), default=0)
        self._signals: list[int] = []
        self._stage = 0  # 0 running, 1 SIGINT sent, 2 SIGTERM sent, 3 SIGKILL sent
        self._stage_deadline = math.inf
        self._shutdown_reason = ""

    # -- output -----------------------------------------------------------------------------

    def _prefix(self, name: str, index: int) -> str:
        return log_prefix(name, index, self._width, self.colour)

    def log(self, message: str) -> None:
        """Write a launcher message, ``[exo-launch] message``, to ``stderr``."""
        self.err.write(f"[exo-launch] {message}\n")
        self.err.flush()

    def _emit(self, child: _Child, fd: int, data: bytes, final: bool = False) -> None:
        buf = child.pending.get(fd, b"") + data
        lines = buf.split(b"\n")
        child.pending[fd] = b"" if final else lines.pop()
        stream = self.out if fd == self._fd_kind(child, "stdout") else self.err
        prefix = self._prefix(child.name, self.children.index(child))
        for line in lines:
            if final and not line:
                continue
            stream.write(prefix + line.decode("utf-8", "replace").rstrip("\r") + "\n")
        stream.flush()

    @staticmethod
    def _fd_kind(child: _Child, kind: str) -> int:
        pipe = child.proc.stdout if kind == "stdout" else child.proc.stderr
        return pipe.fileno() if pipe is not None else -1

    # -- signals ----------------------------------------------------------------------------

    def _on_signal(self, signum: int, _frame: object) -> None:
        self._signals.append(signum)

    @property
    def received_signals(self) -> tuple[int, ...]:
        """The SIGINT/SIGTERM/SIGHUP this runner received while it ran, in order."""
        return tuple(self._signals)

    def _signal_children(self, sig: int) -> None:
        for child in self.children:
            if child.proc.poll() is None:
                _send(child.proc, sig, group=True)

    def request_shutdown(self, reason: str) -> None:
        """Start the shutdown sequence (SIGINT to every node) if it is not running yet."""
        if self._stage == 0:
            self._shutdown_reason = reason
            self.log(f"shutting down ({reason}): SIGINT to every node")
            self._escalate()

    def _escalate(self) -> None:
        if self._stage >= 3:
            return
        self._stage += 1
        sig, timeout = self.stop_sequence.stages()[self._stage - 1]
        if self._stage > 1:
            alive = [c.name for c in self.children if c.proc.poll() is None]
            if not alive:
                return
            self.log(f"{signal.Signals(sig).name} to {', '.join(alive)}")
        self._signal_children(sig)
        if self._stage == 1:  # a node may ask for longer (e.g. a recorder finishing its bag)
            own = [
                c.spec.sigint_timeout
                for c in self.children
                if c.proc.poll() is None and c.spec.sigint_timeout is not None
            ]
            timeout = max([timeout, *own])
        self._stage_deadline = time.monotonic() + timeout

    # -- main loop --------------------------------------------------------------------------

    def _start(self, sel: selectors.BaseSelector) -> bool:
        for spec, cmd in self.commands:
            try:
                proc = start_process(cmd, env=self.env)
            except OSError as exc:
                self.log(f"cannot start node '{spec.name}' ({shlex.join(cmd)}): {exc}")
                self.failures.append((spec.name, 127))
                return False
            child = _Child(spec, cmd, proc)
            self.children.append(child)
            for pipe in (proc.stdout, proc.stderr):
                assert pipe is not None
                os.set_blocking(pipe.fileno(), False)
                sel.register(pipe.fileno(), selectors.EVENT_READ, child)
                child.open_fds.add(pipe.fileno())
            self.log(f"started '{spec.name}' (pid {proc.pid}): {shlex.join(cmd)}")
        return True

    def _check_exits(self) -> None:
        for child in self.children:
            code = child.proc.poll()
            if code is None or child.reported:
                continue
            child.reported = True
            self.exit_codes[child.name] = code
            status = describe_exit(code)
            if self._stage == 0:
                level = "died" if code != 0 else "exited"
                self.log(f"node '{child.name}' (pid {child.proc.pid}) {level}: {status}")
                if code != 0:
                    self.failures.append((child.name, code))
                if child.spec.required and self.shutdown_on_required_exit:
                    self.request_shutdown(f"required node '{child.name}' stopped")
            elif code not in CLEAN_SHUTDOWN_CODES:
                self.log(f"node '{child.name}' (pid {child.proc.pid}) stopped uncleanly: {status}")
            else:
                self.log(f"node '{child.name}' stopped ({status})")

    def run(self, duration: float | None = None) -> int:
        """Start every node and supervise the graph until it is shut down.

        Shutdown starts on SIGINT/SIGTERM/SIGHUP to the launcher (a second one escalates),
        after ``duration`` seconds, when a required node exits, or when every node has exited.

        Parameters
        ----------
        duration : float, optional
            Stop the graph after this many seconds.

        Returns
        -------
        int
            0 if no node failed; 1 if a node could not start or exited on its own with a
            non-zero status (or was killed by a signal) before the shutdown.
        """
        handled = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        previous = {s: signal.getsignal(s) for s in handled}
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        old_wakeup = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
        for s in handled:
            signal.signal(s, self._on_signal)
        sel = selectors.DefaultSelector()
        sel.register(wake_r, selectors.EVENT_READ, None)
        try:
            started = self._start(sel)
            if not started:
                self.request_shutdown("a node failed to start")
            deadline = time.monotonic() + duration if duration is not None else math.inf
            handled_signals = 0
            all_exited_since: float | None = None
            while True:
                now = time.monotonic()
                wake_at = deadline if self._stage == 0 else self._stage_deadline
                timeout = min(0.1, max(0.0, wake_at - now))
                for key, _ in sel.select(timeout):
                    if key.data is None:
                        try:
                            os.read(wake_r, 4096)
                        except BlockingIOError:
                            pass
                    else:
                        self._read_one(sel, key)
                while handled_signals < len(self._signals):
                    sig = self._signals[handled_signals]
                    handled_signals += 1
                    if self._stage == 0:
                        self.request_shutdown(f"received {signal.Signals(sig).name}")
                    else:
                        self.log(f"received {signal.Signals(sig).name} again: escalating")
                        self._escalate()
                self._check_exits()
                now = time.monotonic()
                if self._stage == 0 and now >= deadline:
                    self.request_shutdown(f"--duration {duration:g} s elapsed")
                if self._stage == 0 and all(c.reported for c in self.children):
                    self.request_shutdown("every node has exited")
                if self._stage > 0 and now >= self._stage_deadline:
                    if not any(c.proc.poll() is None for c in self.children):
                        self._stage_deadline = math.inf
                    elif self._stage < 3:
                        self._escalate()
                    else:
                        break  # SIGKILL did not reap it in time; _cleanup waits once more
                if all(c.reported for c in self.children):
                    open_fds = any(c.open_fds for c in self.children)
                    if not open_fds:
                        break
                    # A grandchild may hold a pipe open; do not wait for it forever.
                    all_exited_since = all_exited_since or now
                    if now - all_exited_since > 1.0:
                        break
        finally:
            self._cleanup(sel)
            for s, handler in previous.items():
                signal.signal(s, handler)
            signal.set_wakeup_fd(old_wakeup)
            os.close(wake_r)
            os.close(wake_w)
        if self.failures:
            names = ", ".join(f"{n} ({describe_exit(c)})" for n, c in self.failures)
            self.log(f"graph stopped with failed nodes: {names}")
            return 1
        self.log("graph stopped cleanly")
        return 0

    def _read_one(self, sel: selectors.BaseSelector, key: selectors.SelectorKey) -> None:
        child: _Child = key.data
        fd = key.fd
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:
            self._emit(child, fd, data)
        else:
            self._emit(child, fd, b"", final=True)
            sel.unregister(fd)
            child.open_fds.discard(fd)

    def _cleanup(self, sel: selectors.BaseSelector) -> None:
        """Kill whatever is left (including grandchildren in the process groups), reap, close."""
        for child in self.children:
            if child.proc.poll() is None:
                self.log(f"killing '{child.name}' (pid {child.proc.pid})")
            _send(child.proc, signal.SIGKILL, group=True)
        for child in self.children:
            try:
                child.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - unkillable (D state)
                self.log(f"'{child.name}' (pid {child.proc.pid}) did not die after SIGKILL")
            if not child.reported and child.proc.returncode is not None:
                self._check_exits()
            for fd in list(child.open_fds):
                try:
                    while data := os.read(fd, 65536):
                        self._emit(child, fd, data)
                except OSError:
                    pass
                self._emit(child, fd, b"", final=True)
                try:
                    sel.unregister(fd)
                except (KeyError, ValueError):
                    pass
                child.open_fds.discard(fd)
            for pipe in (child.proc.stdout, child.proc.stderr):
                if pipe is not None:
                    pipe.close()
        sel.close()
