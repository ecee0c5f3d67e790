"""Helpers to run the node graph in real processes over DDS, for tests and benchmarks.

Everything here is general: any node module of ``exo_ros.nodes`` (or any command) can be
started, any topic collected, any node's parameters set.

Isolation: :func:`isolated_env` returns an environment with ``ROS_DOMAIN_ID`` (the one the
test session claimed in ``tests/conftest.py`` if set, else a random id in [100, 200]),
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and ``AMENT_PREFIX_PATH``. The collector node of
the calling process must run in the same domain: call :func:`isolate_this_process` (the
conftest already did it for pytest) before :class:`GraphClient` is created.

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
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from exo_msgs_py.network import force_localhost

REPO_ROOT = Path(__file__).resolve().parents[1]


# --- environment ---------------------------------------------------------------------------
def isolated_env(domain_id: int | None = None, base: Mapping[str, str] | None = None) -> dict:
    """Return an environment for ROS subprocesses, isolated on one domain, localhost only.

    Parameters
    ----------
    domain_id : int, optional
        Domain to use; default: ``ROS_DOMAIN_ID`` of ``base`` if it is in [100, 200], else a
        random id in [100, 200].
    base : mapping, optional
        Environment to start from (default ``os.environ``).
    """
    env = dict(os.environ if base is None else base)
    if domain_id is None:
        cur = env.get("ROS_DOMAIN_ID", "")
        domain_id = int(cur) if cur.isdigit() and 100 <= int(cur) <= 200 else None
    if domain_id is None:
        domain_id = random.SystemRandom().randint(100, 200)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    force_localhost(env)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.insert(0, sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    pp = [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p]
    if str(REPO_ROOT) not in pp:
        env["PYTHONPATH"] = os.pathsep.join([str(REPO_ROOT), *pp])
    return env


def isolate_this_process(domain_id: int | None = None) -> dict:
    """Apply :func:`isolated_env` to ``os.environ`` (before rclpy is initialised); return it."""
    env = isolated_env(domain_id)
    os.environ.update(env)
    return env


# --- parameters ----------------------------------------------------------------------------
def param_value(value: Any) -> str:
    """Format ``value`` for ``--ros-args -p name:=value`` (YAML; floats keep a dot)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(param_value(v) for v in value) + "]"
    if isinstance(value, str):
        return yaml.safe_dump(value, default_style="'").strip().removesuffix("...").strip()
    return str(value)


def ros_args(
    params: Mapping[str, Any] | None = None,
    *,
    name: str | None = None,
    params_files: Iterable[str | Path] = (),
) -> list[str]:
    """Return ``['--ros-args', '-r', '__node:=name', '-p', 'k:=v', '--params-file', f, ...]``."""
    out = ["--ros-args"]
    if name:
        out += ["-r", f"__node:={name}"]
    for f in params_files:
        out += ["--params-file", str(f)]
    for k, v in (params or {}).items():
        out += ["-p", f"{k}:={param_value(v)}"]
    return out


def write_params_file(path: str | Path, params_by_node: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write a ROS params YAML ``{node: {ros__parameters: {...}}}`` (``/**`` allowed)."""
    path = Path(path)
    doc = {node: {"ros__parameters": dict(p)} for node, p in params_by_node.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


# --- processes -----------------------------------------------------------------------------
class NodeProcess:
    """One node running in its own process; stdout+stderr go to a log file."""

    def __init__(self, label: str, cmd: list[str], env: Mapping[str, str], log_dir: Path):
        self.label = label
        self.cmd = list(cmd)
        self.log_path = Path(log_dir) / f"{label}.log"
        self._log = open(self.log_path, "wb")
        self.proc = subprocess.Popen(
            self.cmd,
            env=dict(env),
            stdout=self._log,
            stderr=subprocess.STDOUT,
            cwd=str(REPO_ROOT),
            start_new_session=True,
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
        """SIGINT, then SIGTERM, then SIGKILL (this process only); return the exit code."""
        for sig, wait in ((signal.SIGINT, timeout), (signal.SIGTERM, 3.0), (signal.SIGKILL, 3.0)):
            if self.proc.poll() is not None:
                break
            try:
                self.proc.send_signal(sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=wait)
            except subprocess.TimeoutExpired:
                continue
        rc = self.proc.wait()
        self._log.close()
        return rc


def node_command(node: str, module: str | None = None) -> list[str]:
    """Command that runs node module ``exo_ros.nodes.<node>`` with this interpreter."""
    return [sys.executable, "-m", module or f"exo_ros.nodes.{node}"]


class NodeGroup:
    """Start several node processes; stop them all (each by its pid) on exit.

    Parameters
    ----------
    env : mapping, optional
        Environment (default :func:`isolated_env`).
    log_dir : path, optional
        Where the per-node logs go (default: a fresh temporary directory).
    """

    def __init__(self, env: Mapping[str, str] | None = None, log_dir: str | Path | None = None):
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
        argv = (cmd or node_command(node)) + list(extra_args)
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

    def __exit__(self, *exc) -> None:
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
    argv = node_command(node) + ros_args(params, name=name, params_files=params_files)
    return subprocess.run(
        argv,
        env=dict(env) if env is not None else isolated_env(),
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=str(REPO_ROOT),
    )


# --- in-process client: collect topics, call parameter services ------------------------------
class GraphClient:
    """An rclpy node in the calling process, spun in a background thread.

    Uses its own rclpy ``Context``, so several clients (or tests) do not interfere. Create it
    after :func:`isolate_this_process` so that it joins the graph's domain.
    """

    def __init__(self, name: str = "graph_client"):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._lock = threading.Lock()
        self._msgs: dict[str, list[Any]] = defaultdict(list)
        self._subs: list[Any] = []
        self._clients: dict[tuple[str, str], Any] = {}
        self._stop = False
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while not self._stop and self.context.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # context shut down under us
                if self._stop:
                    return
                raise

    def collect(self, topic: str, msg_type: type, depth: int = 100_000, qos=None) -> None:
        """Subscribe to ``topic`` (reliable, deep history) and keep every message received."""
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        if qos is None:
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE
            )

        def cb(msg, _topic=topic):
            with self._lock:
                self._msgs[_topic].append(msg)

        with self._lock:
            self._subs.append(self.node.create_subscription(msg_type, topic, cb, qos))

    def messages(self, topic: str) -> list[Any]:
        """Return a copy of the messages received on ``topic`` so far."""
        with self._lock:
            return list(self._msgs[topic])

    def wait_for(self, predicate: Callable[[], bool], timeout: float, what: str = "") -> None:
        """Poll ``predicate`` every 20 ms; raise ``TimeoutError`` naming ``what``."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return
            time.sleep(0.02)
        raise TimeoutError(f"timed out after {timeout} s waiting for {what or predicate}")

    def wait_for_messages(self, topic: str, n: int, timeout: float) -> list[Any]:
        """Wait until at least ``n`` messages arrived on ``topic``; return them."""
        self.wait_for(lambda: len(self.messages(topic)) >= n, timeout, f"{n} messages on {topic}")
        return self.messages(topic)

    def wait_for_node(self, node_name: str, timeout: float) -> None:
        """Wait until a node called ``node_name`` is discovered."""
        self.wait_for(
            lambda: node_name in self.node.get_node_names(), timeout, f"node {node_name!r}"
        )

    def wait_for_node_ready(self, node_name: str, timeout: float) -> None:
        """Wait until ``node_name`` answers ``get_parameters`` (its executor is spinning).

        A node is discovered as soon as rclpy creates it, but it answers services only once
        its constructor (imports, numba caches, parameter checks) has finished.
        """
        self.wait_for_node(node_name, timeout)
        self.get_parameters(node_name, ["use_sim_time"], timeout=timeout)

    def _param_client(self, node_name: str, srv: str, srv_type: type, timeout: float):
        """A cached client of ``/<node>/<srv>``, once the service is discovered."""
        key = (node_name.lstrip("/"), srv)
        cli = self._clients.get(key)
        if cli is None:
            cli = self.node.create_client(srv_type, f"/{key[0]}/{srv}")
            self._clients[key] = cli
        if not cli.wait_for_service(timeout_sec=timeout):
            raise TimeoutError(f"service /{key[0]}/{srv} not available after {timeout} s")
        return cli

    def _call(self, cli, request, timeout: float, attempt_s: float = 2.0):
        """Call a service; re-send the request every ``attempt_s`` until ``timeout``.

        Re-sending covers the DDS start-up race in which the server answers before it has
        matched this client's response reader (the answer is then lost). Only idempotent
        requests (get/set parameters) are sent through here.
        """
        end = time.monotonic() + timeout
        while True:
            future = cli.call_async(request)
            until = min(end, time.monotonic() + attempt_s)
            while not future.done() and time.monotonic() < until:
                time.sleep(0.005)
            if future.done():
                return future.result()
            cli.remove_pending_request(future)
            if time.monotonic() >= end:
                raise TimeoutError(f"no answer from {cli.srv_name} within {timeout} s")

    def set_parameters(
        self, node_name: str, params: Mapping[str, Any], timeout: float = 30.0
    ) -> list[Any]:
        """Call ``/<node>/set_parameters``; return the ``SetParametersResult`` list."""
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        cli = self._param_client(node_name, "set_parameters", SetParameters, timeout)
        req = SetParameters.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        return list(self._call(cli, req, timeout).results)

    def set_parameters_atomically(
        self, node_name: str, params: Mapping[str, Any], timeout: float = 30.0
    ) -> Any:
        """Call ``/<node>/set_parameters_atomically``; return the ``SetParametersResult``."""
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter

        cli = self._param_client(
            node_name, "set_parameters_atomically", SetParametersAtomically, timeout
        )
        req = SetParametersAtomically.Request()
        req.parameters = [Parameter(k, value=v).to_parameter_msg() for k, v in params.items()]
        return self._call(cli, req, timeout).result

    def get_parameters(
        self, node_name: str, names: Iterable[str], timeout: float = 30.0
    ) -> dict[str, Any]:
        """Call ``/<node>/get_parameters``; return ``{name: python value}``."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        names = list(names)
        cli = self._param_client(node_name, "get_parameters", GetParameters, timeout)
        req = GetParameters.Request()
        req.names = names
        values = self._call(cli, req, timeout).values
        return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}

    def close(self) -> None:
        """Stop the spin thread and shut the context down."""
        self._stop = True
        self._thread.join(timeout=5.0)
        self.executor.shutdown()
        self.node.destroy_node()
        if self.context.ok():
            self._rclpy.shutdown(context=self.context)

    def __enter__(self) -> GraphClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
