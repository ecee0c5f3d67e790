"""Helpers to run the node graph in real processes over DDS, for tests.

The processes are :mod:`exo_ros.node_group`'s (re-exported here: :class:`NodeGroup`,
:func:`isolated_env`, :func:`write_params_file`, ...), the harness the benchmarks use too;
this file adds :class:`GraphClient`, an rclpy node of the test process that collects topics and
calls parameter services.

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

import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from exo_ros.node_group import (
    NodeGroup,
    NodeProcess,
    isolate_this_process,
    isolated_env,
    param_value,
    ros_args,
    run_node,
    write_params_file,
)
from exo_ros.node_group import node_module_command as node_command

__all__ = [
    "REPO_ROOT",
    "GraphClient",
    "NodeGroup",
    "NodeProcess",
    "isolate_this_process",
    "isolated_env",
    "node_command",
    "param_value",
    "ros_args",
    "run_node",
    "write_params_file",
]

REPO_ROOT = Path(__file__).resolve().parents[1]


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
            except Exception:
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
