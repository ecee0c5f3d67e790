"""``tuner``: the tuning service node — tune on request, check the gains, push them.

A thin ROS layer over :mod:`exo_tuner.service` (the tuning pipeline, no ROS).
Workflow: ``ros2 param set /tuner <setting> <value>`` then ``ros2 service call /tuner/tune
std_srvs/srv/Trigger``. Full description: ``docs/tuning-service.md``.

Interfaces
----------
``~/tune`` (``std_srvs/Trigger``)
    Runs one tuning; the response's ``message`` is the JSON summary (also saved with a params
    YAML under ``results_dir``). A call while a run is in progress is refused at once.
``~/cancel`` (``std_srvs/Trigger``)
    Stops the run in progress after the current iteration; nothing is pushed.
``~/progress`` (``std_msgs/String``, JSON)
    At least once per iteration: ``state``, ``joint``, ``iteration``, ``iterations``,
    ``best_cost``, ``evaluations``, ``elapsed``; a final message with the run's status.

Parameters: the settings of :data:`exo_tuner.service.SETTINGS` (``algorithm``,
``objective``, ``reference``, ``joints``, ``population``, ``iterations``, ``seed``,
``ms_max``, ``push``, ``t_final``, ``step``, ``results_dir``, ``service_timeout``,
``scheduler``), validated on every set (a bad value is rejected with the field and the allowed
range). ``scheduler`` (``tcp://host:port``; empty = in this process) sends the per-joint
searches to a Dask cluster (progress then once per joint and every second); reading the
model and gains, the checks and the push stay here.

Model and rate are read at each call from ``plant_sim``'s parameters (GetParameters), the
gains in use from the PID nodes' parameters; the push uses ``SetParameters`` on every
``pid_<joint>`` node, all or nothing.

Concurrency: a ``MultiThreadedExecutor``; ``~/tune`` runs in a reentrant callback group (its
own executor thread, so parameter services, ``~/cancel`` and a refused second ``~/tune``
are answered while it works); calls to other nodes use a separate reentrant group and wait
on a ``threading.Event``.
"""

from __future__ import annotations

import json
import sys
import threading
import time
import traceback
from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
import rclpy
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String
from std_srvs.srv import Trigger

from exo_msgs_py import convert, topics
from exo_ros.nodes import STOP, stop_signal_name
from exo_ros.nodes.common import EXIT_CONFIG, EXIT_OK, ExoNode
from exo_sim.errors import ConfigError
from exo_tuner import service as ts

#: Progress topic (relative to the node: ``/tuner/progress``).
PROGRESS_TOPIC = "~/progress"
PROGRESS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.VOLATILE)


#: How long the warm-up waits for ``plant_sim``'s parameters (which robot to warm), s.
WARM_WAIT_S = 10.0
#: s before an unanswered parameter request is sent again (then each wait doubles,
#: :meth:`TunerNode.call`).
RESEND_FIRST_S = 1.0


def call_with_resend(cli: Any, request: Any, timeout: float,
                     first_wait: float = RESEND_FIRST_S) -> Any:
    """Call an idempotent service (the parameter services) and wait for its answer.

    A request not answered within ``first_wait`` s is sent again, each wait doubling, until
    ``timeout`` s: rmw_fastrtps drops a response when the client's response reader has not
    matched the server's response writer within 100 ms of the request (ros2/rmw_fastrtps#467),
    which a new client on a loaded machine hits; that one request then never answers. The
    first answer is returned; the other pending requests are forgotten.

    Parameters
    ----------
    cli : rclpy.client.Client
        Client of a node that an executor spins.
    request
        The service request (sent unchanged each time).
    timeout : float
        s for the service to appear and, from then, for an answer.
    first_wait : float
        s before the first resend.

    Raises
    ------
    TimeoutError
        The service is not available, or no request was answered, within ``timeout``.
    """
    name = cli.srv_name
    if not cli.wait_for_service(timeout_sec=timeout):
        raise TimeoutError(f"{name} is not available after {timeout:g} s")
    end = time.monotonic() + timeout
    wait = first_wait
    answered = threading.Event()
    futures = []
    try:
        while True:
            future = cli.call_async(request)
            futures.append(future)
            future.add_done_callback(lambda _f: answered.set())
            if answered.wait(max(0.0, min(wait, end - time.monotonic()))):
                break
            if time.monotonic() >= end:
                raise TimeoutError(f"{name} did not answer within {timeout:g} s")
            wait *= 2.0
        done = next(f for f in futures if f.done())
        if done.result() is None:
            raise TimeoutError(f"{name} did not answer within {timeout:g} s")
        return done.result()
    finally:
        for f in futures:
            if not f.done():
                cli.remove_pending_request(f)


class TunerNode(ExoNode):
    """The tuning service node (see the module docstring)."""

    def __init__(self) -> None:
        super().__init__(topics.TUNER_NODE)
        self.tune_group = ReentrantCallbackGroup()
        self.cancel_group = MutuallyExclusiveCallbackGroup()
        self.client_group = ReentrantCallbackGroup()
        for name, spec in ts.SETTINGS.items():
            desc = ParameterDescriptor(description=spec.description,
                                       dynamic_typing=not isinstance(spec.default, (str, list)))
            value = self.declare_parameter(name, spec.default, desc).value
            ts.check_setting(name, value)  # bad -p value: ConfigError, exit 2
        self.add_on_set_parameters_callback(self.check_parameters)

        self._busy = threading.Lock()
        self._cancel = threading.Event()
        self._stopping = threading.Event()
        self._remote_clients: dict[tuple[str, str], Any] = {}
        self._remote_lock = threading.Lock()
        self.run_state: dict[str, Any] = {"state": "idle"}
        self.runs = 0
        self.pub_progress = self.create_publisher(String, PROGRESS_TOPIC, PROGRESS_QOS)
        self.srv_tune = self.create_service(Trigger, "~/tune", self.on_tune,
                                            callback_group=self.tune_group)
        self.srv_cancel = self.create_service(Trigger, "~/cancel", self.on_cancel,
                                              callback_group=self.cancel_group)
        self.start_diagnostics(self.make_status)
        self.warm = threading.Event()
        threading.Thread(target=self.warm_up, name="tuner_warm_up", daemon=True).start()
        self.get_logger().info(f"ready: {self.get_fully_qualified_name()}/tune, /cancel, "
                               f"/progress; settings {self.settings_values()}")

    def warm_up(self) -> None:
        """Compile/load what the first call runs, in the background (:func:`ts.warm_up`).

        The plant is read from ``plant_sim`` (waiting up to :data:`WARM_WAIT_S`); without
        it every robot is warmed.

        The first call would otherwise spend seconds (tens on a loaded machine) importing
        python-control/scipy and loading numba kernels; a call made meanwhile just waits on
        the import lock.
        """
        t0 = time.monotonic()
        try:
            try:  # the running plant (robot, rate, inductance): what the first call tunes
                plant = self.get_remote_params(topics.PLANT_NODE, ts.PLANT_PARAMS, WARM_WAIT_S)
                ts.plant_info_from_params(plant)
            except Exception:  # noqa: BLE001 - no plant_sim yet: warm every robot
                plant = None
            warmed = ts.warm_up(plant, self.settings_values())
            self.get_logger().info(
                f"warm-up done in {time.monotonic() - t0:.1f} s ({', '.join(warmed)})"
            )
        except Exception as exc:  # noqa: BLE001 - only a speed-up; the call reports errors
            self.get_logger().warning(f"warm-up failed (the first call will be slower): {exc}")
        finally:
            self.warm.set()

    # -- parameters ----------------------------------------------------------------------
    def check_parameters(self, params: list[Parameter]) -> SetParametersResult:
        """Reject a bad setting with the field and the allowed range or choices."""
        for p in params:
            if p.name in ts.SETTINGS:
                try:
                    ts.check_setting(p.name, p.value)
                except ConfigError as exc:
                    return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def settings_values(self) -> dict[str, Any]:
        """Current values of the tuner settings."""
        return {n: self.get_parameter(n).value for n in ts.SETTINGS}

    # -- calls to other nodes ----------------------------------------------------------------
    def _client(self, node: str, srv: str, srv_type: type):
        key = (node, srv)
        with self._remote_lock:
            cli = self._remote_clients.get(key)
            if cli is None:
                cli = self.create_client(srv_type, f"/{node}/{srv}",
                                         callback_group=self.client_group)
                self._remote_clients[key] = cli
        return cli

    def call(self, node: str, srv: str, srv_type: type, request: Any, timeout: float) -> Any:
        """Call ``/<node>/<srv>`` (idempotent: :func:`call_with_resend`); raise
        ``TimeoutError`` if unavailable or no answer."""
        return call_with_resend(self._client(node, srv, srv_type), request, timeout)

    def get_remote_params(self, node: str, names: Sequence[str], timeout: float
                          ) -> dict[str, Any]:
        """``{name: value or None}`` of ``node``'s parameters (undeclared ones: None)."""
        req = GetParameters.Request()
        req.names = list(names)
        values = self.call(node, "get_parameters", GetParameters, req, timeout).values
        if len(values) == len(names):
            return {n: parameter_value_to_python(v) for n, v in zip(names, values, strict=True)}
        out: dict[str, Any] = {}  # one name is not declared: the service answered nothing
        for n in names:
            req = GetParameters.Request()
            req.names = [n]
            v = self.call(node, "get_parameters", GetParameters, req, timeout).values
            out[n] = parameter_value_to_python(v[0]) if len(v) == 1 else None
        return out

    def make_setter(self, timeout: float):
        """A :data:`exo_tuner.service.Setter` over ``/<node>/set_parameters_atomically``.

        Atomic: the PID node validates and applies the six gains as one set (with
        ``set_parameters`` each gain is checked on its own, against the other gains still
        in use, and a check of the whole loop can reject a mixed intermediate set).
        """

        def setter(node: str, params: dict[str, float]) -> tuple[bool, str]:
            req = SetParametersAtomically.Request()
            req.parameters = [Parameter(k, value=float(v)).to_parameter_msg()
                              for k, v in params.items()]
            result = self.call(node, "set_parameters_atomically", SetParametersAtomically,
                               req, timeout).result
            return bool(result.successful), ("" if result.successful else result.reason)

        return setter

    # -- services --------------------------------------------------------------------------
    def on_cancel(self, request: Trigger.Request, response: Trigger.Response
                  ) -> Trigger.Response:
        """Ask the run in progress to stop after the current iteration."""
        if not self._busy.locked():
            response.success = False
            response.message = "no tuning run in progress: nothing to cancel"
            return response
        self._cancel.set()
        response.success = True
        st = self.run_state
        response.message = (f"cancelling: the run stops after the current iteration "
                            f"(joint {st.get('joint')}, iteration {st.get('iteration')}); "
                            "nothing will be pushed")
        self.get_logger().info(response.message)
        return response

    def on_tune(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        """Run one tuning (in this executor thread); refuse if one is in progress."""
        if not self._busy.acquire(blocking=False):
            st = self.run_state
            why = ("a tuning run is already in progress (started "
                   f"{time.time() - st.get('started', time.time()):.1f} s ago, joint "
                   f"{st.get('joint')}, iteration {st.get('iteration')}/"
                   f"{st.get('iterations')}); wait for its response or call "
                   f"{topics.TUNER_CANCEL}")
            response.success = False
            response.message = json.dumps(ts.build_summary("refused", why))
            self.get_logger().warning(why)
            return response
        try:
            self._cancel.clear()
            self.runs += 1
            self.run_state = {"state": "starting", "started": time.time()}
            try:
                summary = self.tune_once()
            except Exception as exc:  # noqa: BLE001 - every failure becomes a clear response
                kind = "" if isinstance(exc, (ConfigError, TimeoutError)) else \
                    f"{type(exc).__name__}: "
                summary = ts.build_summary("error", f"{kind}{exc}; nothing pushed")
                detail = "" if not kind else "\n" + traceback.format_exc()
                self.get_logger().error(f"tune failed: {kind}{exc}{detail}")
            response.success = summary["status"] in ts.SUCCESS_STATUSES
            response.message = json.dumps(summary, allow_nan=False)
            self.publish_progress({"state": summary["status"], "message": summary["message"],
                                   "evaluations": summary.get("evaluations"),
                                   "elapsed": summary.get("wall_time")})
            self.get_logger().info(f"tune: {summary['status']}: {summary['message']}")
        finally:
            self.run_state = {"state": "idle"}
            self._busy.release()
        return response

    # -- one run ----------------------------------------------------------------------------
    def should_stop(self) -> bool:
        """True once ``~/cancel`` was called or the node shuts down."""
        return self._cancel.is_set() or self._stopping.is_set()

    def publish_progress(self, info: dict[str, Any]) -> None:
        """Publish one progress message (JSON) and remember it for diagnostics."""
        if info.get("state") == "running":
            self.run_state.update(info)
        msg = String()
        msg.data = json.dumps(ts.jsonable(info))
        self.pub_progress.publish(msg)

    def tune_once(self) -> dict[str, Any]:
        """Read the settings, the plant and the gains in use; tune; check; push; save."""
        settings = ts.settings_from_params(self.settings_values())
        timeout = settings.service_timeout
        try:
            plant_values = self.get_remote_params(topics.PLANT_NODE, ts.PLANT_PARAMS, timeout)
        except TimeoutError as exc:
            raise TimeoutError(f"cannot read the model from {topics.PLANT_NODE}: {exc} "
                               "(is plant_sim running?)") from exc
        info = ts.plant_info_from_params(plant_values)
        joints = ts.check_joints(settings, info)
        needed = ts.gains_needed(info, joints)
        in_use: dict[str, np.ndarray] = {}
        pid_params: dict[str, dict[str, Any]] = {}
        for j in needed:
            node = topics.pid_node_name(j)
            names = [topics.gain_param(j, g) for g in topics.GAIN_NAMES]
            names += list(ts.PID_CONFIG_PARAMS)
            try:
                values = self.get_remote_params(node, names, timeout)
            except TimeoutError as exc:
                raise TimeoutError(f"cannot read the gains in use of {j}: {exc}") from exc
            in_use[j] = ts.gains_from_params(j, values)
            pid_params[j] = {k: values.get(k) for k in ts.PID_CONFIG_PARAMS}
        if settings.push:  # match the push clients now, not after a long run
            for j in joints:
                node = topics.pid_node_name(j)
                cli = self._client(node, "set_parameters", SetParameters)
                if not cli.wait_for_service(timeout_sec=timeout):
                    raise TimeoutError(f"cannot push to {node}: /{node}/set_parameters is not "
                                       f"available after {timeout:g} s")
        self.run_state.update(state="running", joints=list(joints),
                              iterations=settings.iterations)
        self.get_logger().info(
            f"tuning {list(joints)} on {info.robot} at {info.rate_hz:g} Hz: "
            f"{settings.algorithm} {settings.population} x {settings.iterations}, "
            f"{settings.objective} on a {settings.reference}")
        outcome = ts.run_tuning(settings, info, joints, in_use,
                                on_progress=self.publish_progress, should_stop=self.should_stop,
                                pid_params=pid_params)
        summary, gains = ts.conclude_run(
            settings, info, outcome, joints, in_use, should_stop=self.should_stop,
            available=lambda node: self._client(node, "set_parameters",
                                                SetParameters).service_is_ready(),
            setter=self.make_setter(timeout))
        return self._save(settings, summary, gains)

    def _save(self, settings: ts.TunerSettings, summary: dict[str, Any],
              gains: dict[str, np.ndarray] | None) -> dict[str, Any]:
        try:
            summary["results"] = ts.save_results(settings.results_dir, summary, gains)
        except OSError as exc:
            summary["results"] = {"error": f"could not save to {settings.results_dir}: {exc}"}
        return summary

    # -- diagnostics / end ------------------------------------------------------------------
    def make_status(self) -> Iterable[Any]:
        """Diagnostics: idle or the run's joint, iteration and best cost."""
        st = dict(self.run_state)
        values = {k: st[k] for k in ("joint", "iteration", "iterations", "best_cost",
                                     "evaluations", "elapsed") if k in st}
        values["runs"] = self.runs
        return [self.status(convert.LEVEL_OK, st.get("state", "idle"), values)]

    def on_shutdown(self) -> None:
        """Stop a run in progress (nothing is pushed)."""
        self._stopping.set()


def _parse_cli(argv: Sequence[str]) -> None:
    """``tuner --help``: the module docstring (services, parameters); no other option."""
    import argparse

    argparse.ArgumentParser(
        prog="tuner", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="ROS arguments go after --ros-args (e.g. -p algorithm:=abc).",
    ).parse_args(rclpy.utilities.remove_ros_args(list(argv))[1:])


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``tuner``: spin :class:`TunerNode` on a ``MultiThreadedExecutor``."""
    argv = list(sys.argv if args is None else args)
    if args is not None and (not argv or argv[0].startswith("-")):
        argv = ["tuner", *argv]
    _parse_cli(argv)  # --help (and a usage error) before anything starts
    rclpy.init(args=argv)
    node: TunerNode | None = None
    try:
        try:
            node = TunerNode()
        except ConfigError as exc:
            print(f"[tuner] configuration error: {exc}", file=sys.stderr, flush=True)
            rclpy.logging.get_logger("tuner").error(f"configuration error: {exc}")
            return EXIT_CONFIG
        executor = MultiThreadedExecutor(num_threads=4)
        executor.add_node(node)
        # a stop signal from now on only ends the spin (exo_ros.nodes._on_stop_signal; during
        # start-up it exits 0 at once): on_shutdown still cancels a running tuning
        STOP["spinning"] = True
        try:
            executor.spin_until_future_complete(node.done)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        finally:
            if stop_signal_name() is not None:
                print(f"[tuner] stopped by {stop_signal_name()}", file=sys.stderr, flush=True)
            node.on_shutdown()
            try:
                executor.shutdown(timeout_sec=2.0)
            except Exception:  # noqa: BLE001 - best effort at exit
                pass
    finally:
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.try_shutdown()
    return EXIT_OK


if __name__ == "__main__":
    raise SystemExit(main())
