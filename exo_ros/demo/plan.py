"""What ``exo-demo`` runs: the robots' setups, the plan, the environment, the graphs' commands.

No ROS and no processes: :data:`ROBOTS` (per robot: the bundled graph, the papers' gains, the
tuner and its budgets), :func:`make_plan` (the command line -> :class:`Plan`),
:func:`demo_env`, and the command lines of the session graph (:func:`session_commands`) and
of the tuning graph (:func:`tune_commands`). Also the demo's exit statuses and errors.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import random
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from exo_msgs_py import topics
from exo_msgs_py.network import apply_discovery_default
from exo_msgs_py.topics import RATE_HZ_MAX
from exo_ros.graph_commands import node_command
from exo_ros.graph_config import GraphConfig, NodeSpec, load_config
from exo_sim.errors import ConfigError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130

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
        joints=topics.joint_names("lle"),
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
    apply_discovery_default(env)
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

    def config(self) -> GraphConfig:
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
    if args.rate_hz is not None and not (
            math.isfinite(args.rate_hz) and 0 < args.rate_hz <= RATE_HZ_MAX):
        parser.error(f"--rate-hz = {args.rate_hz} is outside the allowed range "
                     f"(0, {RATE_HZ_MAX:g}]")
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
