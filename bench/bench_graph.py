"""Benchmark of the node graph, LLE gait: the composed control host against the distributed
graph, in the same run on the same machine.

- **distributed**: plant_sim + 4 pid_controller + trajectory, one process each over Fast DDS
  (the baseline; the same working tree);
- **composed**: the same node classes in one ``control_host`` process, the control path in
  memory, every topic still published from a queue (``exo_ros.control_host``).

Figures (issue #12 targets):

- lockstep steps per wall second, every topic published and recorded (``--record``, the
  default: a recorder process records every topic; target composed >= 3,000);
- lockstep steps per wall second with the publications off (``control_host.publish =
  false``; composed only, the distributed graph cannot run without its topics; target >=
  20,000);
- real time at ``--rate`` Hz (default 1000) for ``--duration`` s (default 60), recorder on:
  achieved rate (within 0.1 %), p99 period error (<= 0.3 ms), stale commands (0), missed
  steps (<= 0.1 %).

"Recorded" means one of two recorders, both measured (``--recorder``, default ``both``):
``process``, the standalone ``recorder`` process taking every topic from DDS (what the
distributed graph uses), or ``host``, the recorder composed into the host
(``control_host.record:=true``: the hot-path topics go to the bag in memory and are still
published on DDS). The targets are checked on the in-host recorder when it was measured.

Figures come from plant_sim's trace (the monotonic wall time of every step). Each run also
reports the load average and the hypervisor steal time (``/proc/stat``), which no
scheduling inside the machine can avoid. Every node runs on an isolated domain (localhost).

    .venv/bin/python bench/bench_graph.py                     # the full target set
    .venv/bin/python bench/bench_graph.py --strict            # ... and exit 1 on a miss
    .venv/bin/python bench/bench_graph.py --mode realtime --duration 10
    .venv/bin/python bench/bench_graph.py --sched-priority 50 # SCHED_FIFO 50 (CAP_SYS_NICE)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from exo_msgs_py import topics  # noqa: E402
from exo_ros.node_group import NodeGroup, isolated_env, write_params_file  # noqa: E402

JOINTS = topics.joint_names("lle")
GAINS = ROOT / "exo_ros" / "config" / "lle_abbo_gains.yaml"


EPILOG = """\
The full issue #12 target set in one command (both modes; about 6 min on a quiet machine):

    .venv/bin/python bench/bench_graph.py --strict

targets (composed host, LLE gait; checked on the in-host recorder):
  lockstep, publications off (control_host.publish:=false)   >= 20,000 steps/s
  lockstep, every topic published and recorded              >= 3,000 steps/s
  real time 1 kHz, 60 s, recorder recording every topic:     rate within 0.1 %,
      p99 period error <= 0.3 ms, 0 stale commands, missed steps <= 0.1 %

Each run prints the machine's load average (start -> end) and the hypervisor steal time
during it (lockstep also the rate at the median step time: what the host does when it is
not preempted, a load-robust indication, not the target figure); the distributed graph
runs in the same invocation as the baseline, and the ratios are printed. A loaded machine
(other jobs on the 2 cores) distorts every figure: compare the ratios, and re-run on a
quiet machine for the absolute ones.
"""


def command(node: str) -> list[str]:
    """``python -P -m exo_ros.nodes.<node>``: ``-P`` keeps the cwd off ``sys.path``."""
    return [sys.executable, "-P", "-m", f"exo_ros.nodes.{node}"]


def steal_ticks() -> int:
    """Hypervisor steal time of every CPU so far, clock ticks (``/proc/stat``)."""
    try:
        with open("/proc/stat") as f:
            return int(f.readline().split()[8])
    except (OSError, IndexError, ValueError):
        return 0


@dataclass
class Run:
    """The plant's trace of one run, with the machine's state during it."""

    trace: dict
    wall_s: float
    load: tuple[float, float]  # 1-min load average at start and end
    steal_pct: float  # hypervisor steal, % of the CPUs' time during the run

    def conditions(self) -> str:
        return f"load {self.load[0]:.2f} -> {self.load[1]:.2f}, steal {self.steal_pct:.1f} %"


def run_graph(
    deployment: str,
    mode: str,
    rate_hz: float,
    duration: float,
    args,
    tmp: Path,
    *,
    record: str | None,
    publish: bool = True,
) -> Run:
    """Run the LLE graph once, ``distributed`` or ``composed``; return the plant's trace.

    ``record``: None, ``"process"`` (the standalone recorder) or ``"host"`` (composed
    only: the recorder inside the control host)."""
    tag = f"{deployment}_{mode}_{record or 'norec'}_{'pub' if publish else 'nopub'}"
    trace = tmp / f"trace_{tag}.npz"
    common = {"robot": "lle", "rate_hz": float(rate_hz)}
    plant = {**common, "mode": mode, "duration": float(duration), "trace_file": str(trace)}
    if mode == "realtime":
        plant["sched_priority"] = args.sched_priority
    extra = ["--executor", args.executor]
    load0, steal0, t0 = os.getloadavg()[0], steal_ticks(), time.monotonic()
    with NodeGroup(env=isolated_env(), log_dir=tmp / f"logs_{tag}") as g:
        rec_params = {"output_dir": str(tmp / "bags"), "bag_name": tag, "mode": mode}
        if record == "process":
            g.start("recorder", rec_params, cmd=command("recorder"))
            time.sleep(1.0)
        if deployment == "composed":
            host = {"publish": publish, "wait_subscribers": 1 if record == "process" else 0,
                    "record": record == "host"}
            sections = {
                "plant_sim": plant,
                "trajectory": {**common, "mode": "gait"},
                "control_host": host,
            }
            if record == "host":
                sections["recorder"] = rec_params
            for j in JOINTS:
                sections[f"pid_{j}"] = {**common, "joint": j, "mode": mode}
            params = write_params_file(tmp / f"host_{tag}.yaml", sections)
            g.start(
                "control_host",
                params_files=[GAINS, params],
                extra_args=extra,
                cmd=command("control_host"),
            )
            main = "control_host"
        else:
            for j in JOINTS:
                g.start(
                    "pid_controller",
                    {**common, "joint": j, "mode": mode},
                    name=f"pid_{j}",
                    params_files=[GAINS],
                    extra_args=extra,
                    cmd=command("pid_controller"),
                )
            g.start(
                "trajectory", {**common, "mode": "gait"}, extra_args=extra,
                cmd=command("trajectory"),
            )  # fmt: skip
            g.start("plant_sim", plant, extra_args=extra, cmd=command("plant_sim"))
            main = "plant_sim"
        rc = g.wait_exit(main, timeout=duration * 20 + 300)
        if rc != 0:
            raise RuntimeError(f"{deployment}: {main} exited {rc}:\n{g.logs()}")
    wall = time.monotonic() - t0
    steal = (steal_ticks() - steal0) / os.sysconf("SC_CLK_TCK") / (wall * os.cpu_count()) * 100
    with np.load(trace) as d:
        tr = {k: d[k] for k in d.files}
    return Run(tr, wall, (load0, os.getloadavg()[0]), steal)


def lockstep_rate(run: Run) -> tuple[float, float, float]:
    """Steps per wall second (after the first 10 %, at most 200 steps) and step p50/p99 ms."""
    wall = run.trace["wall_ns"].astype(float) * 1e-9
    n = len(wall)
    skip = min(n // 10, 200)  # leave out the first steps (discovery, caches warming up)
    per_step = np.diff(wall[skip:]) * 1e3
    rate = (n - 1 - skip) / (wall[-1] - wall[skip])
    return rate, float(np.percentile(per_step, 50)), float(np.percentile(per_step, 99))


def recorders(args) -> list[str]:
    """The composed host's recorder variants to measure (``--recorder``)."""
    if args.no_record:
        return []
    return ["process", "host"] if args.recorder == "both" else [args.recorder]


def variants(args) -> list[tuple[str, str | None, str]]:
    """``(deployment, recorder, label)`` of every run with publications on."""
    if args.no_record:
        return [("distributed", None, "distributed"), ("composed", None, "composed")]
    out = [("distributed", "process", "distributed, recorder process")]
    for rec in recorders(args):
        out.append(("composed", rec, f"composed, recorder {'in host' if rec == 'host' else rec}"))
    return out


def lockstep(args, tmp: Path) -> bool:
    """Steps per wall second in lockstep at 1 kHz: distributed then composed (recorded
    unless ``--no-record``), then composed with the publications off."""
    rec = not args.no_record
    print(
        f"lockstep LLE graph, {args.lockstep_duration:g} s sim at 1 kHz, every topic published"
        + (" and recorded" if rec else "") + f", executor {args.executor}"
    )
    rates = {}
    for dep, recorder, label in variants(args):
        run = run_graph(dep, "lockstep", 1000.0, args.lockstep_duration, args, tmp,
                        record=recorder)  # fmt: skip
        rate, p50, p99 = lockstep_rate(run)
        rates[label] = rate
        print(
            f"  {label:34s} {rate:7.0f} steps/s   (step wall time p50 {p50:.3f} ms = "
            f"{1e3 / p50:.0f} steps/s at the median, p99 {p99:.3f} ms; {run.conditions()})"
        )
    labels = list(rates)
    base = rates[labels[0]]
    for label in labels[1:]:
        print(f"  ratio {label} / {labels[0]}: {rates[label] / base:.2f}")
    run = run_graph(
        "composed", "lockstep", 1000.0, args.quiet_duration, args, tmp, record=None,
        publish=False,
    )  # fmt: skip
    quiet, p50, p99 = lockstep_rate(run)
    print(
        f"  {'composed, publications off':34s} {quiet:7.0f} steps/s   (step wall time p50 "
        f"{p50 * 1e3:.1f} us = {1e3 / p50:.0f} steps/s at the median, p99 {p99 * 1e3:.1f} us;"
        f" {run.conditions()})"
    )
    ours = labels[-1]  # the in-host recorder when measured
    ok_pub, ok_quiet = rates[ours] >= 3000, quiet >= 20000
    print(
        f"  targets: {ours} >= 3,000 steps/s {'PASS' if ok_pub else 'FAIL'} "
        f"({rates[ours]:.0f}); publications off >= 20,000 steps/s "
        f"{'PASS' if ok_quiet else 'FAIL'} ({quiet:.0f})"
    )
    return ok_pub and ok_quiet


def realtime_figures(run: Run, rate_hz: float) -> dict[str, float]:
    """Rate, period error (publication times) and counters of a real-time run."""
    tr = run.trace
    wall = tr["wall_ns"].astype(float) * 1e-9
    dt = 1.0 / rate_hz
    periods = np.diff(wall)
    err_ms = np.abs(periods - dt) * 1e3
    return {
        "rate": (len(wall) - 1) / (wall[-1] - wall[0]),
        "p50": float(np.percentile(err_ms, 50)),
        "p99": float(np.percentile(err_ms, 99)),
        "max": float(err_ms.max()),
        "step_p99": float(tr.get("period_error_p99_ms", np.nan)),
        "step_max": float(tr.get("period_error_max_ms", np.nan)),
        "missed": int(tr["missed_steps"])
        if "missed_steps" in tr
        else int(np.sum(periods > 2 * dt)),
        "stale": int(tr["stale_commands"]) if "stale_commands" in tr else -1,
        "steps": len(wall),
    }


def realtime(args, tmp: Path) -> bool:
    """Achieved rate, period error, missed steps, stale commands at ``--rate`` Hz:
    distributed then composed, recorder on unless ``--no-record``."""
    rate_hz = args.rate
    rec = not args.no_record
    print(
        f"real time LLE graph at {rate_hz:g} Hz for {args.duration:g} s, executor "
        f"{args.executor}, SCHED_FIFO {args.sched_priority or 'off'}, recorder "
        f"{'on' if rec else 'off'}"
    )
    figs = {}
    for dep, recorder, label in variants(args):
        run = run_graph(dep, "realtime", rate_hz, args.duration, args, tmp, record=recorder)
        f = realtime_figures(run, rate_hz)
        figs[label] = f
        print(
            f"  {label:34s} rate {f['rate']:8.2f} Hz, period error p50 {f['p50']:.3f} / "
            f"p99 {f['p99']:.3f} / max {f['max']:.3f} ms (step instants p99 "
            f"{f['step_p99']:.3f} / max {f['step_max']:.3f} ms), missed {f['missed']} of "
            f"{f['steps']}, stale commands {f['stale']} of {f['steps'] * len(JOINTS)}; "
            f"{run.conditions()}"
        )
    labels = list(figs)
    base = figs[labels[0]]
    for label in labels[1:]:
        o = figs[label]
        print(
            f"  ratio {label} / {labels[0]}: p99 {o['p99'] / max(base['p99'], 1e-9):.3f}, "
            f"missed {o['missed']} vs {base['missed']}, stale {o['stale']} vs {base['stale']}"
        )
    ours = figs[labels[-1]]
    print(f"  targets checked on: {labels[-1]}")
    rate_ok = abs(ours["rate"] - rate_hz) <= 0.001 * rate_hz
    p99_ok = ours["p99"] <= 0.3
    stale_ok = ours["stale"] == 0
    missed_ok = ours["missed"] <= 0.001 * ours["steps"]
    print(
        f"  targets (composed): rate within 0.1 % {'PASS' if rate_ok else 'FAIL'}, p99 <= "
        f"0.3 ms {'PASS' if p99_ok else 'FAIL'}, 0 stale {'PASS' if stale_ok else 'FAIL'}, "
        f"missed <= 0.1 % {'PASS' if missed_ok else 'FAIL'}"
    )
    return rate_ok and p99_ok and stale_ok and missed_ok


def main(argv=None) -> int:
    """Run the benchmark; exit code 0 (figures are reported, pass/fail is informative)."""
    p = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    p.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    p.add_argument("--duration", type=float, default=60.0, help="real-time run, wall s")
    p.add_argument("--lockstep-duration", type=float, default=5.0, help="lockstep run, sim s")
    p.add_argument("--rate", type=float, default=1000.0, help="real-time rate, Hz")
    p.add_argument(
        "--quiet-duration", type=float, default=20.0,
        help="lockstep run with the publications off, sim s",
    )  # fmt: skip
    p.add_argument("--no-record", action="store_true", help="record nothing")
    p.add_argument(
        "--recorder", choices=("process", "host", "both"), default="both",
        help="the composed host's recorder: the standalone recorder process, the recorder "
        "composed into the host (control_host.record:=true), or both (default; the "
        "distributed graph always uses the process)",
    )  # fmt: skip
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument(
        "--sched-priority", type=int, default=0, help="real time: SCHED_FIFO (0 off)"
    )
    p.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    ok = True
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()}, steal "
          f"{steal_ticks() / os.sysconf('SC_CLK_TCK'):.0f} CPU-s since boot")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as d:
        tmp = Path(d)
        if args.mode in ("lockstep", "both"):
            ok &= lockstep(args, tmp)
        if args.mode in ("realtime", "both"):
            ok &= realtime(args, tmp)
    print(f"(bench wall time {time.monotonic() - t0:.0f} s; machine load distorts these figures)")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    raise SystemExit(main())
