"""``exo-demo``: the command line and the four steps (session, tuning, session, report)."""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from exo_ros.demo.client import DemoNode
from exo_ros.demo.plan import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    EXIT_OK,
    ROBOTS,
    DemoError,
    DemoInterrupted,
    Plan,
    demo_env,
    make_plan,
    say,
    session_commands,
    tune_commands,
)
from exo_ros.demo.report import (
    bag_metrics,
    comparison_rows,
    json_metrics,
    table_text,
    write_demo_report,
)
from exo_ros.demo.session import (
    finish_warm_up,
    run_graph,
    session_worker,
    start_tuner_warm_up,
    stop_process,
    tune_worker,
)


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
    except Exception as exc:  # a bag that cannot be read is a failure (re-raised)
        raise DemoError(f"cannot compute the metrics from the bags: {exc}") from exc
    before, after = sessions["before"][1], sessions["after"][1]
    for name, (session, _m) in sessions.items():
        if session.t0 > 0.0:
            say(f"      warning: the {name} bag starts at t = {session.t0:g} s: the recorder "
                "missed the first steps (the metrics cover the recorded part only)")
    rows = comparison_rows(before, after)
    (plan.run_dir / "metrics.json").write_text(json.dumps(
        {"before": json_metrics(before), "after": json_metrics(after),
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
