"""Run node processes by hand, one log file each: the graph tests' and benchmarks' harness.

Where :class:`exo_ros.process_group.GraphRunner` supervises a whole graph until it stops
(``exo-launch``, ``exo-demo``), a :class:`NodeGroup` starts nodes one by one, lets the caller
drive them and stops them all with the one stop sequence
(:func:`exo_ros.process_group.stop_processes`). No ROS import.

Isolation: :func:`isolated_env` returns an environment with ``ROS_DOMAIN_ID`` (the one of the
calling environment if it is in [100, 200], else a random id in [100, 200]),
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``AMENT_PREFIX_PATH``. An rclpy node of the
calling process must run in the same domain: call :func:`isolate_this_process` before it is
created.

Example
-------
>>> env = isolate_this_process()
>>> with NodeGroup(env=env) as g:                      # doctest: +SKIP
...     g.start("plant_sim", {"robot": "lle", "duration": 0.5})
...     g.start("pid_controller", {"joint": "left_hip"}, name="pid_left_hip")
...     g.wait_exit("plant_sim", timeout=30)
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from exo_msgs_py.network import force_localhost
from exo_ros.graph_commands import format_param_value, write_params_file
from exo_ros.process_group import StopSequence, start_process, stop_processes

__all__ = [
    "SOURCE_ROOT",
    "NodeGroup",
    "NodeProcess",
    "isolate_this_process",
    "isolated_env",
    "node_module_command",
    "param_value",
    "ros_args",
    "run_node",
    "write_params_file",
]

#: The directory that holds the ``exo_ros`` package (the repository in a checkout): the
#: children's working directory and first ``PYTHONPATH`` entry.
SOURCE_ROOT = Path(__file__).resolve().parents[1]

# --- environment ---------------------------------------------------------------------------
def isolated_env(
    domain_id: int | None = None, base: Mapping[str, str] | None = None
) -> dict[str, str]:
    """Return an environment for ROS subprocesses, isolated on one domain, localhost only.

    Parameters
    ----------
    domain_id : int, optional
        Domain to use; default: ``ROS_DOMAIN_ID`` of ``base`` if it is in [100, 200], else a
        random id in [100, 200].
    base : mapping, optional
        Environment to start from (default ``os.environ``).

    Returns
    -------
    dict of str to str
    """
    env = dict(os.environ if base is None else base)
    if domain_id is None:
        cur = env.get("ROS_DOMAIN_ID", "")
        domain_id = int(cur) if cur.isdigit() and 100 <= int(cur) <= 200 else None
    if domain_id is None:
        domain_id = random.SystemRandom().randint(100, 200)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    force_localhost(env)  # forced, not the default: tests stay on the host
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.insert(0, sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    pp = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(SOURCE_ROOT) not in pp:
        env["PYTHONPATH"] = os.pathsep.join([str(SOURCE_ROOT), *pp])
    return env


def isolate_this_process(domain_id: int | None = None) -> dict[str, str]:
    """Apply :func:`isolated_env` to ``os.environ`` (before rclpy is initialised); return it.

    Parameters
    ----------
    domain_id : int, optional
        See :func:`isolated_env`.

    Returns
    -------
    dict of str to str
    """
    env = isolated_env(domain_id)
    os.environ.update(env)
    return env


# --- parameters ----------------------------------------------------------------------------
def param_value(value: Any) -> str:
    """Format ``value`` for ``--ros-args -p name:=value``.

    :func:`exo_ros.graph_commands.format_param_value` with every string quoted (so that
    rcl keeps ``'nan'`` a string), also for tuples, numpy arrays and scalars, and any other
    object as its ``str`` (e.g. a ``Path``).

    Parameters
    ----------
    value : bool, int, float, str, a list or tuple of them, a numpy array or scalar, or object

    Returns
    -------
    str
    """
    if hasattr(value, "tolist"):
        value = value.tolist()  # numpy array or scalar -> Python list or scalar
    if isinstance(value, tuple | list):
        return "[" + ", ".join(param_value(v) for v in value) + "]"
    if not isinstance(value, bool | int | float | str):
        value = str(value)  # e.g. a Path
    return format_param_value(value, quote_strings=True)  # as before: 'nan' stays text


def ros_args(
    params: Mapping[str, Any] | None = None,
    *,
    name: str | None = None,
    params_files: Iterable[str | Path] = (),
) -> list[str]:
    """Return ``['--ros-args', '-r', '__node:=name', '--params-file', f, '-p', 'k:=v', ...]``.

    Parameters
    ----------
    params : mapping, optional
        Parameters (after the files, so they win).
    name : str, optional
        Node name (``-r __node:=name``).
    params_files : iterable of path
        ``--params-file`` arguments, in order.

    Returns
    -------
    list of str
    """
    out = ["--ros-args"]
    if name:
        out += ["-r", f"__node:={name}"]
    for f in params_files:
        out += ["--params-file", str(f)]
    for k, v in (params or {}).items():
        out += ["-p", f"{k}:={param_value(v)}"]
    return out


def node_module_command(node: str, module: str | None = None) -> list[str]:
    """Command that runs node module ``exo_ros.nodes.<node>`` (or ``module``) with this Python.

    Parameters
    ----------
    node : str
        Node module name under ``exo_ros.nodes``.
    module : str, optional
        Any module to run instead.

    Returns
    -------
    list of str
    """
    return [sys.executable, "-m", module or f"exo_ros.nodes.{node}"]


# --- processes -----------------------------------------------------------------------------
class NodeProcess:
    """One node running in its own process group; stdout+stderr go to a log file.

    Parameters
    ----------
    label : str
        Name of the process (and of its log, ``<log_dir>/<label>.log``).
    cmd : list of str
        Command line.
    env : mapping
        Environment.
    log_dir : Path
        Directory of the log.
    cwd : path, optional
        Working directory (default :data:`SOURCE_ROOT`).
    """

    def __init__(self, label: str, cmd: list[str], env: Mapping[str, str], log_dir: Path,
                 cwd: str | Path | None = None) -> None:
        self.label = label
        self.cmd = list(cmd)
        self.log_path = Path(log_dir) / f"{label}.log"
        self._log = open(self.log_path, "wb")  # closed in stop()
        # no parent-death signal: a test may start a node from a thread that ends before it
        self.proc = start_process(
            self.cmd, env=env, stdout=self._log, stderr=subprocess.STDOUT,
            cwd=str(cwd or SOURCE_ROOT), parent_death=False,
        )

    @property
    def pid(self) -> int:
        """Process id."""
        return self.proc.pid

    def poll(self) -> int | None:
        """Return the exit code, or None while running."""
        return self.proc.poll()

    def wait(self, timeout: float) -> int:
        """Wait for exit; raise ``TimeoutError`` with the log tail if it does not exit."""
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired as exc:
            raise TimeoutError(
                f"{self.label} did not exit within {timeout} s; log tail:\n{self.tail()}"
            ) from exc

    def output(self) -> str:
        """Return everything the process wrote so far."""
        self._log.flush()
        return self.log_path.read_text(errors="replace")

    def tail(self, n: int = 40) -> str:
        """Return the last ``n`` log lines."""
        return "\n".join(self.output().splitlines()[-n:])

    def stop(self, timeout: float = 10.0) -> int:
        """Stop the process (this process only, not its group); return the exit code.

        Parameters
        ----------
        timeout : float
            Seconds after SIGINT before SIGTERM (then 3 s before SIGKILL).

        Returns
        -------
        int
        """
        stop_processes([self.proc], StopSequence(timeout, 3.0, 3.0), group=False)
        rc = self.proc.wait()
        self._log.close()
        return rc


class NodeGroup:
    """Start several node processes; stop them all (each by its pid) on exit.

    Parameters
    ----------
    env : mapping, optional
        Environment (default :func:`isolated_env`).
    log_dir : path, optional
        Where the per-node logs go (default: a fresh temporary directory).
    """

    def __init__(self, env: Mapping[str, str] | None = None,
                 log_dir: str | Path | None = None) -> None:
        self.env = dict(env) if env is not None else isolated_env()
        self.log_dir = Path(log_dir or tempfile.mkdtemp(prefix="exo_graph_"))
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.procs: dict[str, NodeProcess] = {}

    def start(
        self,
        node: str,
        params: Mapping[str, Any] | None = None,
        *,
        name: str | None = None,
        params_files: Iterable[str | Path] = (),
        extra_args: Iterable[str] = (),
        cmd: list[str] | None = None,
    ) -> NodeProcess:
        """Start ``exo_ros.nodes.<node>`` (or ``cmd``) as process labelled ``name or node``."""
        label = name or node
        if label in self.procs:
            raise ValueError(f"a process labelled {label!r} is already running")
        argv = (cmd or node_module_command(node)) + list(extra_args)
        argv += ros_args(params, name=name, params_files=params_files)
        p = NodeProcess(label, argv, self.env, self.log_dir)
        self.procs[label] = p
        return p

    def __getitem__(self, label: str) -> NodeProcess:
        return self.procs[label]

    def wait_exit(self, label: str, timeout: float) -> int:
        """Wait for process ``label`` to exit; raise with every log tail if it does not."""
        try:
            return self.procs[label].wait(timeout)
        except TimeoutError as exc:
            raise TimeoutError(f"{exc}\n{self.logs()}") from exc

    def check_alive(self, exclude: Iterable[str] = ()) -> None:
        """Raise ``RuntimeError`` with its log if any process (but ``exclude``) has exited."""
        exclude = set(exclude)
        for label, p in self.procs.items():
            if label not in exclude and p.poll() is not None:
                raise RuntimeError(f"{label} exited with {p.poll()}:\n{p.tail()}")

    def logs(self, n: int = 20) -> str:
        """Return the last ``n`` lines of every log."""
        return "\n".join(f"--- {k} ---\n{p.tail(n)}" for k, p in self.procs.items())

    def stop_all(self) -> dict[str, int]:
        """Stop every process (SIGINT first); return ``{label: exit code}``."""
        return {label: p.stop() for label, p in self.procs.items()}

    def __enter__(self) -> NodeGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


def run_node(
    node: str,
    params: Mapping[str, Any] | None = None,
    *,
    env: Mapping[str, str] | None = None,
    timeout: float = 30.0,
    name: str | None = None,
    params_files: Iterable[str | Path] = (),
) -> subprocess.CompletedProcess:
    """Run one node to completion and return its ``CompletedProcess`` (text output)."""
    argv = node_module_command(node) + ros_args(params, name=name, params_files=params_files)
    return subprocess.run(
        argv,
        env=dict(env) if env is not None else isolated_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=str(SOURCE_ROOT),
    )
