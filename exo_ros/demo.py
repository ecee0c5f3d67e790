"""``exo-demo``: the main job end to end — session, tune, session again, compare.

What it does (LLE by default, ``--robot rax1`` for the RAX-1 abduction exercise):

1. **Session "before"**: the bundled graph (``lle_gait`` / ``rax1_abduction``: plant_sim,
   one ``pid_<joint>`` per joint, trajectory) in lockstep with the papers' gains (LLE:
   ABBO, ``001_…`` Table 8; RAX-1: ABC-PID IAE, ``000_…`` Tables 6–7; the bundled gains
   YAML), plus the recorder writing ``<run>/before``. Ziegler-Nichols is not used: on the LLE
   its gains fall outside the PID's allowed range, and RAX-1's linearised joints have no
   P-control stability boundary (``docs/tuning.md``).
2. **Tuning**: a graph of plant_sim (waiting at step 0), the PID nodes (papers' gains) and
   the ``tuner`` node, whose settings are given as node parameters (algorithm, population,
   iterations, objective IAE on the session's reference and horizon). The demo calls
   ``/tuner/tune``, prints ``/tuner/progress``; the tuner checks the gains (stable, Ms,
   better) and pushes them to the PID nodes. The demo reads them back from every PID node
   (``GetParameters``) and checks they are the tuner's.
3. **Session "after"**: the same graph as 1, the PID nodes loading the tuner's
   ``gains.yaml`` (the pushed gains) over the papers' gains; the recorder writes
   ``<run>/after``.
4. The before/after table per joint (RMSE, IAE, ME, overshoot) from the two bags, computed by
   exo-bag's code (:mod:`exo_ros.bag.analysis`), and a report with plots
   (:mod:`exo_ros.bag.report`) in ``<run>/report/``.

How a session is restarted: every session is a fresh graph (new plant_sim at rest, new PID
nodes at rest, new trajectory, new recorder). The PID nodes have no reset service and keep
their integrator and filter state, so re-using the pushed-to nodes would start the second
session from the end state of another run; a fresh graph starts exactly where the tuner's
objective starts (the plant's initial state, the reference from t = 0, controllers at rest),
so the measured cost equals the tuner's prediction. Both sessions are started the same way:
plant_sim, trajectory and the recorder first (the lockstep plant waits at step 0 and
re-sends it), the PID nodes released only once the recorder subscribes to ``/joint_states``
and ``/exo/reference``, so both bags hold every state and reference from t = 0.

Processes: every graph is run by :class:`exo_ros.launcher.GraphRunner` (own process group per
node, parent-death signal, SIGINT → SIGTERM → SIGKILL). Nodes released later are started by
the runner through :mod:`exo_ros.demo_gate`, which imports the node and runs it when the demo
creates a file.
Numba kernels: before the first session the demo loads the nodes' kernels once itself
(:func:`exo_ros.demo_gate.warm_node_kernels`), so that the nodes load them from the on-disk
cache instead of five processes compiling the same kernels at once on the first run in a
clone; the tuner's kernels are warmed by a background process during the first
session (``python -m exo_ros.demo_gate --warm-tuner``), waited for before the tuning. On a
warm cache both take a few seconds.
Node logs go to ``<run>/demo.log``. Ctrl-C stops the graph in progress and exits 130; a
failure stops it and exits 1; nothing is left running.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from exo_msgs_py import topics
from exo_ros.launcher import (
    CONFIG_DIR,
    GraphRunner,
    NodeSpec,
    _child_setup,
    describe_exit,
    load_config,
    node_command,
)
from exo_sim.errors import ConfigError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

#: Node names the recorder's subscriptions can carry: its helper node ``recorder_taps``, or
#: ``recorder`` when ``-r __node:=recorder`` renames every node of its process (the launcher).
RECORDER_TAPS = ("recorder_taps", topics.RECORDER_NODE)
#: Seconds between seeing the recorder's readers and releasing the PID nodes.
MATCH_SETTLE_S = 2.0
#: Wall time the recorder gets after the plant's last step before the session graph stops.
RECORDER_DRAIN_S = 1.0

#: Metrics of the before/after table: (exo-bag key, label).
TABLE_METRICS: tuple[tuple[str, str], ...] = (
    ("rmse", "RMSE [rad]"),
    ("iae", "IAE [rad*s]"),
    ("me", "ME [rad]"),
    ("overshoot_pct", "overshoot [%]"),
)


@dataclass(frozen=True)
class RobotSetup:
    """What the demo runs for one robot."""

    config: str                 # bundled graph config
    gains_source: str           # for the messages
    algorithm: str
    reference: str              # tuner reference kind (matches the trajectory)
    session_s: float            # session length, sim s
    quick_session_s: float
    budget: tuple[int, int]     # (population, iterations), default
    quick_budget: tuple[int, int]
    full_budget: tuple[int, int]  # the published one
    joints: tuple[str, ...]        # tuned by default
    quick_joints: tuple[str, ...]  # --quick tunes only these (a 0.5 s session moves little)


ROBOTS: dict[str, RobotSetup] = {
    "lle": RobotSetup(
        config="lle_gait", gains_source="ABBO gains of 001_ Table 8 (lle_abbo_gains.yaml)",
        algorithm="abbo", reference="gait", session_s=2.0, quick_session_s=0.5,
        budget=(10, 5), quick_budget=(6, 2), full_budget=(40, 400),
        joints=("left_hip", "left_knee", "right_hip", "right_knee"),
        quick_joints=("left_hip", "right_hip")),
    "rax1": RobotSetup(
        config="rax1_abduction",
        gains_source="ABC-PID (IAE) gains of 000_ Tables 6-7 (rax1_abc_gains.yaml)",
        algorithm="abc", reference="exercise", session_s=4.0, quick_session_s=0.5,
        budget=(20, 10), quick_budget=(6, 2), full_budget=(20, 150),
        joints=("j2",), quick_joints=("j2",)),
}


class DemoError(RuntimeError):
    """A step of the demo failed (the message says which and why)."""


class DemoInterrupted(Exception):
    """Ctrl-C (SIGINT) or SIGTERM during the demo."""


def say(msg: str) -> None:
    """Print one progress line (flushed)."""
    print(msg, flush=True)


# --------------------------------------------------------------------------------------------
# environment
# --------------------------------------------------------------------------------------------


def demo_env(domain_id: int | None) -> dict[str, str]:
    """Environment for the demo's own rclpy and every node: one domain, localhost only.

    ``ROS_DOMAIN_ID``: ``domain_id``, else the environment's, else a random id in
    [100, 200] (so two demos on one machine do not see each other).
    ``ROS_AUTOMATIC_DISCOVERY_RANGE``: kept if set, else ``LOCALHOST``.
    """
    env = dict(os.environ)
    if domain_id is None:
        cur = env.get("ROS_DOMAIN_ID", "")
        domain_id = int(cur) if cur.isdigit() else random.SystemRandom().randint(100, 200)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    if not env.get("ROS_AUTOMATIC_DISCOVERY_RANGE") and not env.get("ROS_LOCALHOST_ONLY"):
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.insert(0, sys.prefix)
    env["AMENT_PREFIX_PATH"] = os.pathsep.join(prefixes)
    env["PYTHONUNBUFFERED"] = "1"
    env.setdefault("RCUTILS_COLORIZED_OUTPUT", "0")
    return env


# --------------------------------------------------------------------------------------------
# graphs
# --------------------------------------------------------------------------------------------


def gated(cmd: list[str], executable: str, gate: Path) -> list[str]:
    """``cmd`` (a node's command line) run through :mod:`exo_ros.demo_gate`.

    The runner starts the process at once (own process group, parent-death signal); it
    imports the node's module and loads the plant kernels, then runs the node when the demo
    creates ``gate`` (same process, so the runner's signals reach the node).
    """
    return [sys.executable, "-m", "exo_ros.demo_gate", str(gate),
            f"exo_ros.nodes.{executable}", *cmd[1:]]


@dataclass
class Plan:
    """Everything the demo needs, resolved from the command line."""

    robot: str
    setup: RobotSetup
    run_dir: Path
    session_s: float
    population: int
    iterations: int
    algorithm: str
    joints: list[str]
    seed: int
    rate_hz: float | None
    timeout: float
    overrides: list[str] = field(default_factory=list)
    gait_file: str | None = None   # LLE: measured gait (trajectory mode gait_data)
    stride_time: float = 2.0
    band_k: float = 1.0            # the report's measured band: mean ± band_k·SD

    def config(self):
        """The bundled graph config with ``--set`` overrides (and ``--rate-hz``)."""
        ov = list(self.overrides)
        if self.rate_hz is not None:
            ov.append(f"global.rate_hz={self.rate_hz!r}")
        return load_config(self.setup.config, ov)


def _with(spec: NodeSpec, **params: Any) -> NodeSpec:
    return dataclasses.replace(spec, parameters={**spec.parameters, **params})


def session_commands(plan: Plan, bag_dir: Path, gate: Path,
                     extra_params: Sequence[Path] = ()) -> list[tuple[NodeSpec, list[str]]]:
    """Commands of one session graph: recorder, plant_sim, trajectory, then the gated PIDs."""
    cfg = plan.config()
    out: list[tuple[NodeSpec, list[str]]] = []
    rec = _with(cfg.recorder, output_dir=str(bag_dir.parent), bag_name=bag_dir.name,
                time_source="sim")
    rec = dataclasses.replace(rec, required=False)
    out.append((rec, node_command(rec)))
    for spec in cfg.nodes:
        if spec.executable == "plant_sim":
            # not "required": the session worker stops the graph once the plant has finished
            # AND the recorder has had RECORDER_DRAIN_S to take the last steps
            s = _with(spec, duration=float(plan.session_s), wait_log_period=30.0)
            s = dataclasses.replace(s, required=False)
            out.append((s, node_command(s)))
        elif spec.executable == "trajectory":
            out.append((spec, node_command(spec)))
    for spec in cfg.nodes:
        if spec.executable == "pid_controller":
            s = dataclasses.replace(spec, params_files=spec.params_files + tuple(extra_params))
            out.append((s, gated(node_command(s), s.executable, gate)))
    return out


def tune_commands(plan: Plan, results_dir: Path) -> list[tuple[NodeSpec, list[str]]]:
    """Commands of the tuning graph: plant_sim (waits at step 0), the PIDs and the tuner."""
    cfg = plan.config()
    out: list[tuple[NodeSpec, list[str]]] = []
    for spec in cfg.nodes:
        if spec.executable == "plant_sim":
            s = _with(spec, wait_log_period=600.0)
            out.append((s, node_command(s)))
        elif spec.executable == "pid_controller":
            out.append((spec, node_command(spec)))
    glob = cfg.global_parameters
    tuner = NodeSpec(
        name=topics.TUNER_NODE, executable="tuner",
        parameters={
            "robot": glob.get("robot", plan.robot), "rate_hz": glob.get("rate_hz", 1000.0),
            "algorithm": plan.algorithm, "objective": "iae", "reference": plan.setup.reference,
            "joints": list(plan.joints), "population": plan.population,
            "iterations": plan.iterations, "seed": plan.seed,
            "t_final": float(plan.session_s), "push": True,
            "results_dir": str(results_dir), "service_timeout": 30.0,
            **({"gait_file": plan.gait_file, "stride_time": float(plan.stride_time)}
               if plan.gait_file else {}),
        })
    out.append((tuner, node_command(tuner)))
    return out


# --------------------------------------------------------------------------------------------
# running one graph with a worker
# --------------------------------------------------------------------------------------------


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


@dataclass
class Ctx:
    """What a worker gets: the runner (to stop the graph), a stop event, the demo node."""

    runner: GraphRunner
    stop: threading.Event
    node: DemoNode
    result: dict[str, Any] = field(default_factory=dict)
    error: BaseException | None = None


def run_graph(commands: list[tuple[NodeSpec, list[str]]], worker: Callable[[Ctx], None],
              node: DemoNode, log: IO[str], env: dict[str, str], timeout: float,
              what: str) -> Ctx:
    """Run a graph with :class:`GraphRunner` (main thread) while ``worker`` drives it.

    The graph stops when a required node exits (plant_sim at the end of its duration), when
    the worker calls ``ctx.runner.request_shutdown``, on Ctrl-C/SIGTERM, or after
    ``timeout`` s. Raises :class:`DemoInterrupted` on a signal and :class:`DemoError` if the
    worker failed or the graph failed or timed out.
    """
    runner = GraphRunner(commands, stdout=log, stderr=log, sigint_timeout=15.0,
                         sigterm_timeout=3.0, colour=False, env=env)
    ctx = Ctx(runner, threading.Event(), node)
    node.clear()

    def body() -> None:
        try:
            worker(ctx)
        except BaseException as exc:  # noqa: BLE001 - reported by the main thread
            ctx.error = exc
            runner.request_shutdown(f"the demo's {what} step failed")

    t = threading.Thread(target=body, name=f"exo_demo_{what}", daemon=True)
    t.start()
    t0 = time.monotonic()
    code = runner.run(duration=timeout)
    ctx.stop.set()
    t.join(timeout=10.0)
    if getattr(runner, "_signals", None):  # Ctrl-C / SIGTERM reached the runner
        raise DemoInterrupted()
    # A node that died on its own (before any shutdown) is the cause; the worker's error
    # (e.g. the tune call cut short by the shutdown it caused) is only a consequence.
    died = dict(runner.failures)
    if died:
        raise DemoError(_failed_text(what, died, Path(log.name)))
    if ctx.error is not None:
        raise DemoError(f"{what}: {ctx.error}") from ctx.error
    if time.monotonic() - t0 >= timeout - 0.5:
        raise DemoError(f"{what}: did not finish within {timeout:g} s (see the log)")
    failed = {n: c for n, c in runner.exit_codes.items() if c not in (0, -2, -15, 130, 143)}
    if code != 0 or failed:
        raise DemoError(_failed_text(what, failed, Path(log.name)))
    return ctx


def _failed_text(what: str, failed: dict[str, int], log_path: Path) -> str:
    reasons = _node_errors(log_path, failed)
    return (f"{what}: node(s) failed: "
            + ", ".join(f"{n} ({describe_exit(c)})" for n, c in failed.items())
            + (": " + " | ".join(reasons) if reasons else " (see the log)"))


def _node_errors(log_path: Path, nodes: dict[str, int], per_node: int = 1) -> list[str]:
    """The last error lines the failed ``nodes`` wrote to the log (their own reasons)."""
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


def stop_recorder_first(runner: GraphRunner, stop: threading.Event,
                        timeout_s: float = 60.0) -> None:
    """SIGINT the session's recorder alone and wait (at most ``timeout_s``) for its bag.

    Every publisher stays alive meanwhile: a reliable DDS writer that exits takes the
    samples its reader has not acknowledged with it, and under load that cost the bag its
    last steps. The recorder takes what DDS still holds before it finishes the bag.
    """
    for child in runner.children:
        if child.spec.executable != "recorder" or child.proc.poll() is not None:
            continue
        child.proc.send_signal(signal.SIGINT)
        deadline = time.monotonic() + timeout_s
        while child.proc.poll() is None and time.monotonic() < deadline:
            if stop.wait(0.05):
                return


def session_worker(name: str, gate: Path, session_s: float) -> Callable[[Ctx], None]:
    """Release the PID nodes once the recorder listens; print the plant's progress."""

    def work(ctx: Ctx) -> None:
        n = ctx.node.node

        def tapped(topic: str) -> bool:
            return (n.count_publishers(topic) >= 1 and any(
                i.node_name in RECORDER_TAPS for i in n.get_subscriptions_info_by_topic(topic)))

        t_end = time.monotonic() + 120.0
        while not (tapped(topics.JOINT_STATES) and tapped(topics.REFERENCE)
                   and tapped(topics.CLOCK)):
            if ctx.stop.wait(0.1):
                return
            if time.monotonic() > t_end:
                raise DemoError("the recorder and the trajectory did not appear within 120 s")
        # The demo has seen the recorder's readers; give the plant's and the trajectory's
        # writers the time to match them too (meanwhile the plant re-sends step 0).
        if ctx.stop.wait(MATCH_SETTLE_S):
            return
        gate.touch()
        say(f"      recorder listening: PID nodes released, session {name} running")
        t_start = time.monotonic()
        last = -1.0
        next_report = t_start + 2.0
        while not ctx.stop.wait(0.1):
            if topics.PLANT_NODE in ctx.runner.exit_codes:
                # the session is over: let the recorder take what is still in flight,
                # then stop it alone, before the publishers, so no step is lost
                ctx.stop.wait(RECORDER_DRAIN_S)
                stop_recorder_first(ctx.runner, ctx.stop)
                ctx.runner.request_shutdown(f"session {name} complete")
                break
            if time.monotonic() < next_report:
                continue
            next_report += 2.0
            d = ctx.node.diagnostics(topics.PLANT_NODE)
            if "sim_time" in d:
                t_sim = float(d["sim_time"])
                if t_sim != last:
                    wall = time.monotonic() - t_start
                    say(f"      session {name}: t = {t_sim:5.2f} / {session_s:g} s "
                        f"(wall {wall:4.1f} s)")
                    last = t_sim
        ctx.result["done"] = True

    return work


def tune_worker(plan: Plan) -> Callable[[Ctx], None]:
    """Call ``/tuner/tune``, print its progress, check the push, stop the graph."""

    def work(ctx: Ctx) -> None:
        from std_srvs.srv import Trigger

        box: dict[str, Any] = {}

        def call() -> None:
            try:
                box["resp"] = ctx.node.call(Trigger, topics.TUNER_TUNE, Trigger.Request(),
                                            ctx.stop, timeout=plan.timeout)
            except BaseException as exc:  # noqa: BLE001
                box["error"] = exc

        th = threading.Thread(target=call, daemon=True)
        th.start()
        last_print: dict[str, float] = {}
        t0 = time.monotonic()
        while th.is_alive():
            th.join(0.5)
            for p in ctx.node.take_progress():
                if p.get("state") != "running":
                    continue
                j, it, n_it = p.get("joint"), p.get("iteration", 0), p.get("iterations", 0)
                now = time.monotonic()
                if it == n_it or now - last_print.get(j, 0.0) >= 2.0:
                    last_print[j] = now
                    cost = p.get("best_cost")
                    say(f"      tuner: {j} ({p.get('joint_index', 0) + 1}/{p.get('n_joints')})"
                        f" iteration {it}/{n_it}, best IAE "
                        + ("-" if cost is None else f"{cost:.5g}")
                        + f", {p.get('evaluations')} evaluations, {p.get('elapsed', 0):.1f} s")
            if ctx.stop.is_set() and th.is_alive():
                return
        if "error" in box:
            raise box["error"]
        summary = json.loads(box["resp"].message)
        ctx.result["summary"] = summary
        ctx.result["wall"] = time.monotonic() - t0
        if summary.get("status") != "pushed":
            raise DemoError(f"tuning {summary.get('status')}: {summary.get('message')}")
        check_pushed(ctx, summary)
        ctx.result["done"] = True
        ctx.runner.request_shutdown("tuning done, gains pushed")

    return work


def check_pushed(ctx: Ctx, summary: dict[str, Any]) -> None:
    """Read the gains back from every tuned PID node; they must be the tuner's."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    for joint, r in summary["joints"].items():
        req = GetParameters.Request()
        names = [topics.gain_param(joint, g) for g in r["gains"]]
        req.names = names
        resp = ctx.node.call(GetParameters, f"/{topics.pid_node_name(joint)}/get_parameters",
                             req, ctx.stop, timeout=30.0)
        got = [parameter_value_to_python(v) for v in resp.values]
        want = list(r["gains"].values())
        if len(got) != len(want) or any(
                not math.isclose(float(a), float(b), rel_tol=1e-12, abs_tol=1e-15)
                for a, b in zip(got, want, strict=True)):
            raise DemoError(f"{topics.pid_node_name(joint)} holds {got}, the tuner pushed {want}")


# --------------------------------------------------------------------------------------------
# metrics, table, report
# --------------------------------------------------------------------------------------------


def bag_metrics(bag_dir: Path) -> tuple[Any, dict[str, dict[str, float]]]:
    """The session of a bag and its per-joint metrics, as ``exo-bag metrics`` computes them."""
    from exo_ros.bag.analysis import load_session, session_metrics
    from exo_ros.bag.reader import Bag

    session = load_session(Bag(bag_dir))
    return session, session_metrics(session)


def _json_metrics(m: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """exo-bag's metrics as JSON: non-finite numbers as null (strings and None kept)."""
    return {j: {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in d.items()} for j, d in m.items()}


def fmt_num(v: float | None) -> str:
    """A table number: 6 significant digits, ``-`` if undefined."""
    if v is None or not math.isfinite(v):
        return "-"
    return f"{v:.6g}"


def change_text(before: float, after: float) -> str:
    """Relative change in %, ``-`` if undefined."""
    if not (math.isfinite(before) and math.isfinite(after)) or before == 0:
        return "-"
    return f"{100.0 * (after - before) / abs(before):+.1f} %"


def table_value(m: dict[str, Any], key: str) -> float:
    """One joint's metric for the table; the overshoot of a trajectory is exo-bag's tracking
    overshoot (the step overshoot does not apply to it: ``None`` in exo-bag's metrics)."""
    v = m.get(key, math.nan)
    if key == "overshoot_pct" and v is None:
        v = m.get("tracking_overshoot_pct", math.nan)
    return math.nan if v is None else v


def comparison_rows(before: dict[str, dict[str, float]], after: dict[str, dict[str, float]]
                    ) -> list[list[str]]:
    """Rows ``[joint, metric, before, after, change]`` for every joint and table metric."""
    rows = []
    for joint in before:
        for key, label in TABLE_METRICS:
            b = table_value(before[joint], key)
            a = table_value(after.get(joint, {}), key)
            rows.append([joint, label, fmt_num(b), fmt_num(a), change_text(b, a)])
    return rows


def table_text(rows: list[list[str]]) -> str:
    """Fixed-width text table of :func:`comparison_rows`."""
    headers = ["joint", "metric", "before", "after", "change"]
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    return "\n".join(lines)


def write_demo_report(plan: Plan, before_bag: Path, after_bag: Path, summary: dict[str, Any],
                      rows: list[list[str]], budget_text: str,
                      sessions: dict[str, tuple[Any, dict[str, dict[str, float]]]]) -> Path:
    """exo-bag report of each session plus ``report.md`` with the comparison and the gains.

    ``sessions``: ``{'before'|'after': (session, metrics)}`` from :func:`bag_metrics`.
    """
    from exo_ros.bag.report import plot_comparison, write_report

    out = plan.run_dir / "report"
    pages = {}
    for name, (session, metrics) in sessions.items():
        pages[name] = write_report(session, metrics, out / name, f"{plan.run_dir.name}/{name}")
    before_s, after_s = sessions["before"][0], sessions["after"][0]
    gait = None
    if plan.gait_file:  # the measured band behind the tracked gait
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        gait = GaitDataReference(gait_data_curves(plan.gait_file), plan.stride_time)
    compared = {}
    for joint, s in before_s.joints.items():
        if joint in after_s.joints:
            band = None
            if gait is not None and joint in gait.joint_names:
                lo, hi = gait.band(s.t, plan.band_k)
                i = gait.joint_names.index(joint)
                band = (s.t, lo[:, i], hi[:, i], f"measured mean ± {plan.band_k:g} SD")
            compared[joint] = plot_comparison(
                {"before (papers' gains)": s, "after (tuned)": after_s.joints[joint]},
                out / f"compare_{joint}.png", f"{joint}: before / after tuning ({plan.robot})",
                band=band)
    lines = [f"# exo-demo: {plan.robot}, {plan.setup.config}", "",
             f"- session: {plan.session_s:g} s sim, lockstep; bags `{before_bag}` and "
             f"`{after_bag}`",
             f"- before: {plan.setup.gains_source}",
             *([f"- reference: measured gait `{gait.curves.source}`, stride "
                f"{plan.stride_time:g} s (from rest: blend {gait.blend_time:.2f} s), the band "
                f"behind the plots is the measured mean ± {plan.band_k:g} SD"]
               if gait is not None else []),
             f"- tuning: {budget_text}; status `{summary.get('status')}`: "
             f"{summary.get('message')}",
             f"- tuner results: `{summary.get('results', {}).get('dir')}`", "",
             "## Before / after", "",
             "| joint | metric | before | after | change |", "|---|---|---|---|---|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    lines += ["", "Overshoot is exo-bag's tracking overshoot for a trajectory reference.", "",
              "## Gains (kp, ki, kd, b, c, n)", "",
              "| joint | before | after | predicted IAE before | predicted IAE after |",
              "|---|---|---|---|---|"]
    for j, r in summary.get("joints", {}).items():
        g0 = ", ".join(f"{v:.4g}" for v in r["gains_in_use"].values())
        g1 = ", ".join(f"{v:.4g}" for v in (r.get("gains") or {}).values())
        lines.append(f"| {j} | {g0} | {g1} | {fmt_num(r.get('cost_in_use'))} | "
                     f"{fmt_num(r.get('cost'))} |")
    lines += ["", "## Before / after plots", "",
              "Position against the reference, and the tracking error, of both sessions. "
              "Each session alone (position, error, command; gain changes marked): "
              + ", ".join(f"[{name}]({p.relative_to(out)})" for name, p in pages.items())
              + "."]
    for joint, png in compared.items():
        lines += ["", f"### {joint}", "", f"![{joint} before/after]({png.relative_to(out)})"]
    page = out / "report.md"
    page.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return page


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def build_parser() -> argparse.ArgumentParser:
    """The ``exo-demo`` argument parser."""
    lle, rax = ROBOTS["lle"], ROBOTS["rax1"]
    p = argparse.ArgumentParser(
        prog="exo-demo",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "The main job end to end, in lockstep over ROS 2 (real processes, real DDS):\n"
            "  1. session 'before': the bundled graph (plant_sim + one PID node per joint +\n"
            "     trajectory + recorder) with the papers' gains, recorded to a bag;\n"
            "  2. tuning: the tuner node (ABBO for the LLE hips and knees, ABC for RAX-1) called\n"
            "     through /tuner/tune; it checks the gains and pushes them to the PID nodes;\n"
            "  3. session 'after': the same session with the pushed gains, recorded to a bag;\n"
            "  4. a before/after table per joint (RMSE, IAE, ME, overshoot) from the two bags\n"
            "     (exo-bag's metrics) and a report with the plots.\n"
            "\n"
            f"LLE (default): {lle.config}, {lle.gains_source}, gait, {lle.session_s:g} s.\n"
            f"RAX-1 (--robot rax1): {rax.config} (linearised model eq. 9), "
            f"{rax.gains_source},\n  0-90 deg sine at 0.25 Hz, {rax.session_s:g} s.\n"
            "Ziegler-Nichols is not used: its LLE gains are outside the PID's range and the\n"
            "RAX-1 linear joints have no P-control stability boundary (docs/tuning.md).\n"
            "\n"
            "Each session is a fresh graph (plant and controllers at rest), so the second one\n"
            "starts exactly where the tuner's objective starts; the PID nodes of the second\n"
            "session load the gains the tuner pushed (its gains.yaml)."
        ),
        epilog=(
            "budgets (population x iterations): default LLE "
            f"{lle.budget[0]}x{lle.budget[1]}, RAX-1 {rax.budget[0]}x{rax.budget[1]} per "
            "joint (the\nwhole demo in under 3 minutes on a loaded 2-core machine, also the "
            "first run in a\nclone, which compiles the numba kernels); --quick "
            f"{lle.quick_budget[0]}x{lle.quick_budget[1]} with a "
            f"{lle.quick_session_s:g} s session (a smoke test);\n--full the published "
            f"budget (ABBO {lle.full_budget[0]}x{lle.full_budget[1]}, ABC "
            f"{rax.full_budget[0]}x{rax.full_budget[1]}), which takes many minutes.\n"
            "\n"
            "output: <output-dir>/demo_<robot>_<time>/ with before/ and after/ (MCAP bags:\n"
            "exo-bag info|metrics|report, Foxglove, PlotJuggler), tuner/ (summary.json,\n"
            "gains.yaml), report/report.md (table, gains, one before/after figure per joint),\n"
            "demo.log (every node's log).\n"
            "\n"
            "ROS: ROS_DOMAIN_ID from --domain-id, else the environment, else random in\n"
            "[100, 200]; discovery LOCALHOST unless ROS_AUTOMATIC_DISCOVERY_RANGE is set.\n"
            "exit status: 0 done; 1 a step failed (message + log tail); 2 bad arguments;\n"
            "130 interrupted (Ctrl-C). No process is left behind in any case.\n"
            "\n"
            "examples:\n"
            "  exo-demo                 # LLE, about 2 minutes\n"
            "  exo-demo --robot rax1\n"
            "  exo-demo --quick         # smoke test\n"
            "  exo-demo --full          # the papers' budget (slow)"
        ),
    )
    p.add_argument("--robot", choices=sorted(ROBOTS), default="lle",
                   help="lle (gait, both legs) or rax1 (shoulder abduction); default lle")
    b = p.add_mutually_exclusive_group()
    b.add_argument("--quick", action="store_true",
                   help="tiny budget and a short session (smoke test, tests/test_demo.py)")
    b.add_argument("--full", action="store_true",
                   help="the published tuner budget (ABBO 40x400 / ABC 20x150): slow")
    p.add_argument("--population", type=int, metavar="N", help="override the population size")
    p.add_argument("--iterations", type=int, metavar="N", help="override the iterations")
    p.add_argument("--algorithm", metavar="NAME",
                   help="tuner algorithm (default abbo for lle, abc for rax1; any of "
                        "exo_tuner.ALGORITHM_NAMES)")
    p.add_argument("--joints", metavar="J,J", help="joints to tune, comma-separated "
                   "(default: LLE every joint, --quick the hips; RAX-1 j2, the abduction "
                   "joint: j1 only holds its position in this exercise)")
    p.add_argument("--session", type=float, metavar="S",
                   help="session length in sim seconds (default LLE "
                        f"{lle.session_s:g}, RAX-1 {rax.session_s:g})")
    p.add_argument("--rate-hz", type=float, metavar="HZ",
                   help="control rate of the whole graph (default: the config's, 1000)")
    p.add_argument("--seed", type=int, default=1, help="tuner seed (default 1)")
    p.add_argument("--output-dir", default="bags", metavar="DIR",
                   help="where the run folder is written (default ./bags)")
    p.add_argument("--domain-id", type=int, metavar="ID", help="ROS_DOMAIN_ID for the run")
    p.add_argument("--timeout", type=float, default=900.0, metavar="S",
                   help="give up a step (session or tuning) after S wall seconds (default 900)")
    p.add_argument("--gait-file", metavar="FILE",
                   help="LLE: follow measured gait instead of eqs. 41-44 (trajectory mode "
                        "gait_data, tuner reference gait_data): a .gcd (Vicon normal data) or "
                        ".csv of hip and knee flexion, or 'normal' (gaitutils' normal data); "
                        "the report plots the measured mean ± SD band behind the tracked gait")
    p.add_argument("--stride-time", type=float, default=2.0, metavar="S",
                   help="with --gait-file: stride period, s (default 2)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override an entry of the graph config, as exo-launch --set "
                        "(e.g. with --robot rax1: nodes.trajectory.parameters.form=ramp; a "
                        "parameter the node does not declare is ignored, with a warning)")
    return p


def make_plan(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Plan:
    """Validate the arguments into a :class:`Plan` (``parser.error`` on a bad one)."""
    setup = ROBOTS[args.robot]
    pop, its = setup.quick_budget if args.quick else (
        setup.full_budget if args.full else setup.budget)
    pop = args.population if args.population is not None else pop
    its = args.iterations if args.iterations is not None else its
    if not 2 <= pop <= 1000:
        parser.error(f"--population = {pop} is outside the allowed range [2, 1000]")
    if not 1 <= its <= 100000:
        parser.error(f"--iterations = {its} is outside the allowed range [1, 100000]")
    overrides = list(args.overrides)
    gait_file = None
    gait_session = None
    if args.gait_file:
        if args.robot != "lle":
            parser.error("--gait-file is an LLE gait; use it with --robot lle")
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        gait_file = args.gait_file if args.gait_file == "normal" else str(
            Path(args.gait_file).resolve())
        try:
            ref = GaitDataReference(gait_data_curves(gait_file), args.stride_time)
        except ConfigError as exc:
            parser.error(f"--gait-file / --stride-time: {exc}")
        setup = dataclasses.replace(setup, reference="gait_data")
        overrides += ["nodes.trajectory.parameters.mode=gait_data",
                      f"nodes.trajectory.parameters.gait_file={json.dumps(gait_file)}",
                      f"nodes.trajectory.parameters.stride_time={args.stride_time!r}"]
        gait_session = math.ceil(10.0 * (ref.blend_time + ref.stride_time)) / 10.0
    session = args.session if args.session is not None else (
        setup.quick_session_s if args.quick else gait_session or setup.session_s)
    if not (math.isfinite(session) and 0.01 <= session <= 600):
        parser.error(f"--session = {session} is outside the allowed range [0.01, 600] s")
    if args.rate_hz is not None and not (math.isfinite(args.rate_hz) and 0 < args.rate_hz <= 2e4):
        parser.error(f"--rate-hz = {args.rate_hz} is outside the allowed range (0, 20000]")
    if args.timeout <= 0 or not math.isfinite(args.timeout):
        parser.error(f"--timeout = {args.timeout} must be > 0 s")
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        parser.error(f"--domain-id = {args.domain_id} is outside the allowed range [0, 232]")
    try:
        cfg = load_config(setup.config, overrides)
    except ConfigError as exc:
        parser.error(f"bad --set: {exc}")
    robot_model = str(cfg.global_parameters.get("robot", args.robot))
    all_joints = list(topics.joint_names(robot_model))
    if args.joints:
        joints = [j.strip() for j in args.joints.split(",") if j.strip()]
    else:
        joints = list(setup.quick_joints if args.quick else setup.joints)
    bad = [j for j in joints if j not in all_joints]
    if bad or not joints:
        parser.error(f"--joints: {', '.join(bad) or '(none)'} not joints of {robot_model} "
                     f"({', '.join(all_joints)})")
    algorithm = args.algorithm or setup.algorithm
    try:
        from exo_tuner import service as ts

        ts.check_setting("algorithm", algorithm)
    except ConfigError as exc:
        parser.error(f"--algorithm: {exc}")
    stamp = time.strftime("%Y%m%d_%H%M%S")
    base = Path(args.output_dir) / f"demo_{args.robot}_{stamp}"
    run_dir, k = base, 1
    while run_dir.exists():
        k += 1
        run_dir = base.with_name(f"{base.name}_{k}")
    return Plan(robot=args.robot, setup=setup, run_dir=run_dir.resolve(), session_s=session,
                population=pop, iterations=its, algorithm=algorithm, joints=joints,
                seed=args.seed, rate_hz=args.rate_hz, timeout=args.timeout,
                overrides=overrides, gait_file=gait_file, stride_time=args.stride_time)


def start_tuner_warm_up(plan: Plan, log: IO[str], env: dict[str, str]) -> subprocess.Popen:
    """Start, in the background, the numba warm-up of the tuning step.

    ``python -m exo_ros.demo_gate --warm-tuner``: a tiny tuning of the demo's own kind, so
    that on the first run in a clone (cold numba cache) the tuner's kernels are compiled
    while the first session runs, not after it. On a warm cache it only loads them (a few
    seconds of one core). Own process group, dies with the demo (parent-death signal).
    """
    cfg = plan.config()
    robot = str(cfg.global_parameters.get("robot", plan.robot))
    rate = float(cfg.global_parameters.get("rate_hz", 1000.0))
    pid = next((s for s in cfg.nodes if s.executable == "pid_controller"), None)
    files = [str(f) for f in (pid.params_files if pid is not None else ())]
    # gait_data runs the very kernels of gait (the reference is only an array): warm those
    reference = "gait" if plan.setup.reference == "gait_data" else plan.setup.reference
    cmd = [sys.executable, "-m", "exo_ros.demo_gate", "--warm-tuner", robot, plan.algorithm,
           reference, plan.joints[0], repr(rate), *files]
    parent = os.getpid()

    def setup() -> None:  # pragma: no cover - runs in the child
        _child_setup(parent)

    log.write(f"[exo-demo] starting the tuner's kernel warm-up: {' '.join(cmd)}\n")
    log.flush()
    return subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=log, stderr=log, env=env,
                            start_new_session=True, preexec_fn=setup)


def finish_warm_up(proc: subprocess.Popen) -> None:
    """Wait for the tuner's kernel warm-up (it is needed next); a failure only warns."""
    if proc.poll() is None:
        say("      waiting for the tuner's numba kernels (compiled on the first run only)")
        t0 = time.monotonic()
        proc.wait()
        say(f"      kernels ready after {time.monotonic() - t0:.1f} s")
    if proc.returncode != 0:
        say(f"      warning: the kernel warm-up failed ({describe_exit(proc.returncode)}, see "
            "demo.log); the tuner compiles them itself")


def stop_process(proc: subprocess.Popen | None) -> None:
    """Kill ``proc``'s process group if it is still running, and reap it."""
    if proc is None or proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


def _log_tail(path: Path, n: int = 25) -> str:
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    return "\n".join("    " + line for line in lines[-n:])


def run(plan: Plan, env: dict[str, str]) -> int:
    """Run the four steps; return the exit status."""
    plan.run_dir.mkdir(parents=True)
    log_path = plan.run_dir / "demo.log"
    before_bag, after_bag = plan.run_dir / "before", plan.run_dir / "after"
    budget = (f"{plan.algorithm} {plan.population} x {plan.iterations} per joint on "
              f"{', '.join(plan.joints)} (IAE, {plan.setup.reference}, {plan.session_s:g} s)")
    full = plan.setup.full_budget
    say(f"exo-demo: {plan.robot} ({plan.setup.config}), run folder {plan.run_dir}")
    say(f"  ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, node logs in {log_path}")
    say(f"  tuner budget: {budget}; the papers' budget is {full[0]} x {full[1]} (--full)")
    t_all = time.monotonic()
    warm: subprocess.Popen | None = None
    with open(log_path, "a", buffering=1, encoding="utf-8") as log:
        node = DemoNode()
        try:
            warm = start_tuner_warm_up(plan, log, env)
            say("  loading the nodes' numba kernels (the first run in a clone compiles them: "
                "up to a minute)")
            t0 = time.monotonic()
            from exo_ros.demo_gate import warm_node_kernels

            try:
                warm_node_kernels(str(plan.config().global_parameters.get("robot", plan.robot)))
                say(f"  kernels loaded in {time.monotonic() - t0:.1f} s")
            except Exception as exc:  # noqa: BLE001 - only a speed-up: the nodes compile them
                say(f"  warning: loading the kernels failed ({exc}); the nodes compile them")
            say(f"[1/4] session before ({plan.setup.gains_source}) -> {before_bag}")
            t0 = time.monotonic()
            gate = plan.run_dir / ".gate_before"
            run_graph(session_commands(plan, before_bag, gate),
                      session_worker("before", gate, plan.session_s), node, log, env,
                      plan.timeout, "session before")
            say(f"      done in {time.monotonic() - t0:.1f} s")

            say(f"[2/4] tuning: {budget}")
            t0 = time.monotonic()
            finish_warm_up(warm)
            ctx = run_graph(tune_commands(plan, plan.run_dir / "tuner"), tune_worker(plan),
                            node, log, env, plan.timeout, "tuning")
            summary = ctx.result["summary"]
            gains_yaml = Path(summary["results"]["params"])
            say(f"      {summary['status']}: {summary['message']} "
                f"({summary.get('evaluations')} evaluations, tuner "
                f"{summary.get('wall_time', 0):.1f} s, step {time.monotonic() - t0:.1f} s)")
            say(f"      gains read back from every PID node; saved as {gains_yaml}")

            say(f"[3/4] session after (pushed gains) -> {after_bag}")
            t0 = time.monotonic()
            gate = plan.run_dir / ".gate_after"
            run_graph(session_commands(plan, after_bag, gate, [gains_yaml]),
                      session_worker("after", gate, plan.session_s), node, log, env,
                      plan.timeout, "session after")
            say(f"      done in {time.monotonic() - t0:.1f} s")
        finally:
            stop_process(warm)
            node.close()
    say("[4/4] metrics from the bags (exo-bag metrics) and report")
    try:
        sessions = {"before": bag_metrics(before_bag), "after": bag_metrics(after_bag)}
    except Exception as exc:  # noqa: BLE001 - a bag that cannot be read is a failure
        raise DemoError(f"cannot compute the metrics from the bags: {exc}") from exc
    before, after = sessions["before"][1], sessions["after"][1]
    for name, (session, _m) in sessions.items():
        if session.t0 > 0.0:
            say(f"      warning: the {name} bag starts at t = {session.t0:g} s: the recorder "
                "missed the first steps (the metrics cover the recorded part only)")
    rows = comparison_rows(before, after)
    (plan.run_dir / "metrics.json").write_text(json.dumps(
        {"before": _json_metrics(before), "after": _json_metrics(after),
         "bags": {"before": str(before_bag), "after": str(after_bag)}}, indent=2) + "\n")
    say("")
    say(f"Before ({plan.setup.gains_source.split(' (')[0]}) / after (tuned) per joint, "
        f"{plan.session_s:g} s session:")
    say(table_text(rows))
    say("")
    say("      writing the report (plots)...")
    page = write_demo_report(plan, before_bag, after_bag, summary, rows, budget, sessions)
    say(f"bags:   {before_bag}  {after_bag}")
    say(f"report: {page}")
    say(f"exo-demo: done in {time.monotonic() - t_all:.1f} s")
    return EXIT_OK


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``exo-demo``; returns the exit status (see ``--help``)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    plan = make_plan(args, parser)
    env = demo_env(args.domain_id)
    os.environ.update(env)  # the demo's own node joins the same domain

    def on_term(signum: int, _frame: object) -> None:
        raise DemoInterrupted()

    previous = signal.signal(signal.SIGTERM, on_term)
    # Ctrl-C is KeyboardInterrupt in every step, also when started with SIGINT ignored
    # (`exo-demo &` from a script); GraphRunner handles it while a graph runs
    previous_int = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return run(plan, env)
    except (KeyboardInterrupt, DemoInterrupted):
        say("exo-demo: interrupted; every node was stopped")
        return EXIT_INTERRUPTED
    except DemoError as exc:
        print(f"exo-demo: error: {exc}", file=sys.stderr, flush=True)
        tail = _log_tail(plan.run_dir / "demo.log")
        if tail:
            print(f"last lines of {plan.run_dir / 'demo.log'}:\n{tail}", file=sys.stderr)
        return EXIT_FAILED
    finally:
        signal.signal(signal.SIGTERM, previous)
        signal.signal(signal.SIGINT, previous_int)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())

__all__ = ["CONFIG_DIR", "ROBOTS", "build_parser", "comparison_rows", "main", "run"]
