"""Running one graph of the demo while a worker thread drives it.

:func:`run_graph` runs a graph with :class:`exo_ros.process_group.GraphRunner` in the main
thread while a worker (:func:`session_worker`: release the PID nodes once the recorder
listens, stop the recorder first; :func:`tune_worker`: call ``/tuner/tune``, check the push)
drives it through the demo's node (:class:`exo_ros.demo.client.DemoNode`). Also the tuner's
kernel warm-up in the background.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from exo_msgs_py import topics
from exo_ros.demo.client import DemoNode
from exo_ros.demo.plan import DemoError, DemoInterrupted, Plan, say
from exo_ros.graph_config import NodeSpec
from exo_ros.process_group import (
    CLEAN_SHUTDOWN_CODES,
    GraphRunner,
    describe_exit,
    failed_nodes_text,
    start_process,
)

#: Node names the recorder's subscriptions can carry: its helper node ``recorder_taps``, or
#: ``recorder`` when ``-r __node:=recorder`` renames every node of its process (the launcher).
RECORDER_TAPS = ("recorder_taps", topics.RECORDER_NODE)
#: Seconds between seeing the recorder's readers and releasing the PID nodes.
MATCH_SETTLE_S = 2.0
#: Wall time the recorder gets after the plant's last step before the session graph stops.
RECORDER_DRAIN_S = 1.0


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
    if runner.received_signals:  # Ctrl-C / SIGTERM reached the runner
        raise DemoInterrupted()
    # A node that died on its own (before any shutdown) is the cause; the worker's error
    # (e.g. the tune call cut short by the shutdown it caused) is only a consequence.
    died = dict(runner.failures)
    if died:
        raise DemoError(failed_nodes_text(what, died, Path(log.name)))
    if ctx.error is not None:
        raise DemoError(f"{what}: {ctx.error}") from ctx.error
    if time.monotonic() - t0 >= timeout - 0.5:
        raise DemoError(f"{what}: did not finish within {timeout:g} s (see the log)")
    failed = {n: c for n, c in runner.exit_codes.items() if c not in CLEAN_SHUTDOWN_CODES}
    if code != 0 or failed:
        raise DemoError(failed_nodes_text(what, failed, Path(log.name)))
    return ctx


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
    log.write(f"[exo-demo] starting the tuner's kernel warm-up: {' '.join(cmd)}\n")
    log.flush()
    return start_process(cmd, env=env, stdout=log, stderr=log)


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
