"""The demo's own rclpy node: diagnostics, tuner progress and service calls, spun in a thread."""

from __future__ import annotations

import json
import threading
import time
from typing import Any

from exo_msgs_py import topics
from exo_ros.demo.plan import DemoError


class DemoNode:
    """The demo's own rclpy node (graph queries, diagnostics, the tune call), spun in a thread."""

    def __init__(self) -> None:
        import rclpy
        from rclpy.executors import MultiThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
        self.rclpy = rclpy
        self.node = rclpy.create_node("exo_demo")
        self.executor = MultiThreadedExecutor(num_threads=2)
        self.executor.add_node(self.node)
        self.diag: dict[str, dict[str, str]] = {}
        self.progress: list[dict[str, Any]] = []
        self._lock = threading.Lock()
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import String

        self.node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, 50)
        from rclpy.qos import QoSProfile, ReliabilityPolicy

        self.node.create_subscription(
            String, "/tuner/progress", self._on_progress,
            QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE))
        self.thread = threading.Thread(target=self._spin, name="exo_demo_spin", daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception:  # noqa: BLE001 - ends with the context
            pass

    def _on_diag(self, msg: Any) -> None:
        with self._lock:
            for st in msg.status:
                self.diag[st.name] = {kv.key: kv.value for kv in st.values}

    def _on_progress(self, msg: Any) -> None:
        try:
            info = json.loads(msg.data)
        except ValueError:
            return
        with self._lock:
            self.progress.append(info)

    def take_progress(self) -> list[dict[str, Any]]:
        """Progress messages received since the last call."""
        with self._lock:
            out, self.progress = self.progress, []
        return out

    def diagnostics(self, name: str) -> dict[str, str]:
        """Last diagnostics key/values of node ``name`` (empty if none yet)."""
        with self._lock:
            return dict(self.diag.get(name, {}))

    def clear(self) -> None:
        """Forget the diagnostics and progress of a previous graph."""
        with self._lock:
            self.diag.clear()
            self.progress.clear()

    def call(self, srv_type: type, name: str, request: Any, stop: threading.Event,
             timeout: float, service_wait: float = 120.0) -> Any:
        """Call a service, waiting at most ``timeout`` s; ``stop`` aborts the wait."""
        cli = self.node.create_client(srv_type, name)
        try:
            t_end = time.monotonic() + service_wait
            while not cli.wait_for_service(timeout_sec=0.5):
                if stop.is_set():
                    raise DemoError(f"stopped while waiting for {name}")
                if time.monotonic() > t_end:
                    raise DemoError(f"{name} is not available after {service_wait:g} s")
            future = cli.call_async(request)
            t_end = time.monotonic() + timeout
            while not future.done():
                if stop.is_set():
                    raise DemoError(f"stopped while waiting for the answer of {name}")
                if time.monotonic() > t_end:
                    raise DemoError(f"{name} did not answer within {timeout:g} s")
                time.sleep(0.1)
            return future.result()
        finally:
            self.node.destroy_client(cli)

    def close(self) -> None:
        """Stop spinning and shut rclpy down."""
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:  # noqa: BLE001
            pass
        self.node.destroy_node()
        self.rclpy.try_shutdown()
        self.thread.join(timeout=2.0)
