"""Benchmark of the ROS 2 node graph (plant_sim + 4 pid_controller + trajectory, LLE gait).

Lockstep: control steps per wall second over a lockstep run (target: >= 1000, i.e. at
least real time at 1 kHz). Real time at 500 Hz: achieved rate (target within 1 %), p99 of
the period error (target <= 1 ms) and missed steps (target 0) over ``--duration`` s.

Baseline: the previous implementation, run in the same invocation on the same machine
just before ours: the repository at ``--baseline-rev`` (default ``ba45d24``, the graph
with rclpy message objects and the real-time stepping thread), extracted with
``git archive`` into a temporary directory. Both are started the same way
(``python -P -m exo_ros.nodes.<node>`` with ``PYTHONPATH`` on the tree), so only the code
differs. ``--no-baseline`` skips it.

Every node runs in its own process over Fast DDS, on an isolated domain (localhost only).
Figures come from the plant's trace: lockstep steps/s from the monotonic wall time of every
published state; the real-time period error from the same times (taken after each
state's publication, so it includes the publication's own jitter), and, as the plant's
own summary, from the step instants. Each run also reports the load average and the
hypervisor steal time (``/proc/stat``), which no scheduling inside the machine can avoid.

    .venv/bin/python bench/bench_graph.py                 # both modes, 60 s real time
    .venv/bin/python bench/bench_graph.py --duration 10   # shorter real-time run
    .venv/bin/python bench/bench_graph.py --sched-priority 50   # plant at SCHED_FIFO 50
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from graph_helpers import NodeGroup, isolated_env  # noqa: E402

JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
GAINS = ROOT / "exo_ros" / "config" / "lle_abbo_gains.yaml"
BASELINE_REV = "ba45d24"


@dataclass(frozen=True)
class Impl:
    """One implementation of the graph: a source tree put first on ``PYTHONPATH``."""

    label: str
    tree: Path

    def command(self, node: str) -> list[str]:
        """``python -P -m exo_ros.nodes.<node>``: ``-P`` keeps the cwd off ``sys.path``."""
        return [sys.executable, "-P", "-m", f"exo_ros.nodes.{node}"]

    def env(self) -> dict:
        env = isolated_env()
        env["PYTHONPATH"] = os.pathsep.join([str(self.tree), env.get("PYTHONPATH", "")])
        return env


def extract(rev: str, dest: Path) -> Impl:
    """The repository at ``rev`` (``git archive``) in ``dest``."""
    dest.mkdir(parents=True)
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True
    ).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=archive, check=True)
    return Impl(f"baseline ({rev})", dest)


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


def run_graph(impl: Impl, mode: str, rate_hz: float, duration: float, args, tmp: Path) -> Run:
    """Run the LLE graph once with ``impl``; return the plant's trace."""
    tag = f"{impl.label.split()[0]}_{mode}"
    trace = tmp / f"trace_{tag}.npz"
    common = {"robot": "lle", "rate_hz": float(rate_hz)}
    extra = ["--executor", args.executor]
    load0, steal0, t0 = os.getloadavg()[0], steal_ticks(), time.monotonic()
    with NodeGroup(env=impl.env(), log_dir=tmp / f"logs_{tag}") as g:
        for j in JOINTS:
            g.start(
                "pid_controller",
                {**common, "joint": j, "mode": mode},
                name=f"pid_{j}",
                params_files=[GAINS],
                extra_args=extra,
                cmd=impl.command("pid_controller"),
            )
        g.start(
            "trajectory",
            {**common, "mode": "gait"},
            extra_args=extra,
            cmd=impl.command("trajectory"),
        )
        plant = {**common, "mode": mode, "duration": float(duration), "trace_file": str(trace)}
        if mode == "realtime":
            plant["sched_priority"] = args.sched_priority
        g.start("plant_sim", plant, extra_args=extra, cmd=impl.command("plant_sim"))
        rc = g.wait_exit("plant_sim", timeout=duration * 20 + 300)
        if rc != 0:
            raise RuntimeError(f"{impl.label}: plant_sim exited {rc}:\n{g.logs()}")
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


def lockstep(args, impls: list[Impl], tmp: Path) -> bool:
    """Steps per wall second in lockstep at 1 kHz, baseline then ours."""
    print(
        f"lockstep LLE graph, {args.lockstep_duration:g} s sim at 1 kHz, executor {args.executor}"
    )
    rates = []
    for impl in impls:
        run = run_graph(impl, "lockstep", 1000.0, args.lockstep_duration, args, tmp)
        rate, p50, p99 = lockstep_rate(run)
        rates.append(rate)
        print(
            f"  {impl.label:22s} {rate:7.0f} steps/s   (step wall time p50 {p50:.3f} ms, "
            f"p99 {p99:.3f} ms; {run.conditions()})"
        )
    ours = rates[-1]
    if len(rates) > 1:
        print(f"  ratio ours / baseline: {ours / rates[0]:.2f}")
    print(f"  target >= 1000 steps/s: {'PASS' if ours >= 1000 else 'FAIL'} ({ours:.0f})")
    return ours >= 1000.0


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


def realtime(args, impls: list[Impl], tmp: Path) -> bool:
    """Achieved rate, p99 period error and missed steps at ``--rate`` Hz, baseline then ours."""
    rate_hz = args.rate
    print(
        f"real time LLE graph at {rate_hz:g} Hz for {args.duration:g} s, executor "
        f"{args.executor}, plant SCHED_FIFO {args.sched_priority or 'off'}"
    )
    figs = []
    for impl in impls:
        run = run_graph(impl, "realtime", rate_hz, args.duration, args, tmp)
        f = realtime_figures(run, rate_hz)
        figs.append(f)
        print(
            f"  {impl.label:22s} rate {f['rate']:8.2f} Hz, period error p50 {f['p50']:.3f} / "
            f"p99 {f['p99']:.3f} / max {f['max']:.3f} ms (step instants p99 "
            f"{f['step_p99']:.3f} / max {f['step_max']:.3f} ms), missed {f['missed']}, stale "
            f"commands {f['stale']} of {f['steps'] * len(JOINTS)}; {run.conditions()}"
        )
    ours = figs[-1]
    if len(figs) > 1:
        base = figs[0]
        print(
            f"  ratio ours / baseline: rate error {abs(ours['rate'] - rate_hz) / rate_hz:.4f} vs "
            f"{abs(base['rate'] - rate_hz) / rate_hz:.4f}, p99 {ours['p99'] / base['p99']:.3f}, "
            f"missed {ours['missed']} vs {base['missed']}"
        )
    rate_ok = abs(ours["rate"] - rate_hz) <= 0.01 * rate_hz
    p99_ok, missed_ok = ours["p99"] <= 1.0, ours["missed"] == 0
    print(
        f"  targets: rate within 1 % {'PASS' if rate_ok else 'FAIL'}, p99 <= 1 ms "
        f"{'PASS' if p99_ok else 'FAIL'}, no missed step {'PASS' if missed_ok else 'FAIL'}"
    )
    return rate_ok and p99_ok and missed_ok


def main(argv=None) -> int:
    """Run the benchmark; exit code 0 (figures are reported, pass/fail is informative)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    p.add_argument("--duration", type=float, default=60.0, help="real-time run, wall s")
    p.add_argument("--lockstep-duration", type=float, default=5.0, help="lockstep run, sim s")
    p.add_argument("--rate", type=float, default=500.0, help="real-time rate, Hz")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument(
        "--sched-priority", type=int, default=0, help="real time: plant SCHED_FIFO (0 off)"
    )
    p.add_argument("--baseline-rev", default=BASELINE_REV, help="git revision of the baseline")
    p.add_argument("--no-baseline", action="store_true", help="measure only the working tree")
    p.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    ok = True
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()}")
    with tempfile.TemporaryDirectory(prefix="bench_graph_") as d:
        tmp = Path(d)
        impls = [] if args.no_baseline else [extract(args.baseline_rev, tmp / "baseline")]
        impls.append(Impl("ours (working tree)", ROOT))
        if args.mode in ("lockstep", "both"):
            ok &= lockstep(args, impls, tmp)
        if args.mode in ("realtime", "both"):
            ok &= realtime(args, impls, tmp)
    print(f"(bench wall time {time.monotonic() - t0:.0f} s; machine load distorts these figures)")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    raise SystemExit(main())
