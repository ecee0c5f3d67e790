"""Benchmark of the ROS 2 node graph (plant_sim + 4 pid_controller + trajectory, LLE gait).

Lockstep: control steps per wall second over a lockstep run (target: >= 1000, i.e. at
least real time at 1 kHz). Real time at 500 Hz: achieved rate (target within 1 %), p99 of
the period error (target <= 1 ms) and missed steps (target 0) over ``--duration`` s.

Every node runs in its own process over Fast DDS, on an isolated domain (localhost only).
Figures come from the plant's trace (monotonic wall time of every published state).

    .venv/bin/python bench/bench_graph.py                 # both, 60 s real time
    .venv/bin/python bench/bench_graph.py --duration 10   # shorter real-time run
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT))

from graph_helpers import NodeGroup, isolated_env  # noqa: E402

JOINTS = ("left_hip", "left_knee", "right_hip", "right_knee")
GAINS = ROOT / "exo_ros" / "config" / "lle_abbo_gains.yaml"


def run_graph(
    mode: str, rate_hz: float, duration: float, executor: str, tmp: Path, prio: int = 0
) -> dict:
    """Run the LLE graph once; return the plant's trace as a dict of arrays."""
    env = isolated_env()
    trace = tmp / f"trace_{mode}.npz"
    common = {"robot": "lle", "rate_hz": float(rate_hz)}
    extra = ["--executor", executor]
    with NodeGroup(env=env, log_dir=tmp / f"logs_{mode}") as g:
        for j in JOINTS:
            g.start(
                "pid_controller",
                {**common, "joint": j, "mode": mode},
                name=f"pid_{j}",
                params_files=[GAINS],
                extra_args=extra,
            )
        g.start("trajectory", {**common, "mode": "gait"}, extra_args=extra)
        g.start(
            "plant_sim",
            {
                **common,
                "mode": mode,
                "duration": float(duration),
                "trace_file": str(trace),
                "sched_priority": prio,
            },
            extra_args=extra,
        )
        rc = g.wait_exit("plant_sim", timeout=duration * 20 + 300)
        if rc != 0:
            raise RuntimeError(f"plant_sim exited {rc}:\n{g.logs()}")
    with np.load(trace) as d:
        return {k: d[k] for k in d.files}


def lockstep(args, tmp: Path) -> bool:
    """Steps per wall second in lockstep at 1 kHz."""
    tr = run_graph("lockstep", 1000.0, args.lockstep_duration, args.executor, tmp)
    wall = tr["wall_ns"].astype(float) * 1e-9
    n = len(wall)
    skip = min(n // 10, 200)  # leave out the first steps (discovery, caches warming up)
    rate = (n - 1 - skip) / (wall[-1] - wall[skip])
    per_step = np.diff(wall[skip:]) * 1e3
    base = 1000.0
    print(f"lockstep LLE graph, {n} steps ({args.lockstep_duration:g} s sim at 1 kHz)")
    print(f"  baseline (target, real time at 1 kHz): {base:.0f} steps/s")
    print(
        f"  ours:  {rate:.0f} steps/s   (step wall time p50 {np.percentile(per_step, 50):.3f}"
        f" ms, p99 {np.percentile(per_step, 99):.3f} ms)"
    )
    print(f"  ratio: {rate / base:.2f}  -> {'PASS' if rate >= base else 'FAIL'}")
    return rate >= base


def realtime(args, tmp: Path) -> bool:
    """Achieved rate, p99 period error and missed steps at 500 Hz."""
    rate_hz = args.rate
    tr = run_graph("realtime", rate_hz, args.duration, args.executor, tmp, args.sched_priority)
    wall = tr["wall_ns"].astype(float) * 1e-9
    dt = 1.0 / rate_hz
    periods = np.diff(wall)
    err_ms = np.abs(periods - dt) * 1e3
    achieved = (len(wall) - 1) / (wall[-1] - wall[0])
    p99 = float(np.percentile(err_ms, 99))
    missed = int(tr["missed_steps"]) if "missed_steps" in tr else int(np.sum(periods > 2 * dt))
    stale = int(tr["stale_commands"]) if "stale_commands" in tr else -1
    rate_ok = abs(achieved - rate_hz) <= 0.01 * rate_hz
    print(
        f"real time LLE graph at {rate_hz:g} Hz for {args.duration:g} s ({len(wall)} steps, "
        f"SCHED_FIFO {args.sched_priority or 'off'})"
    )
    print(
        f"  achieved rate: baseline {rate_hz:g} Hz, ours {achieved:.2f} Hz, "
        f"ratio {achieved / rate_hz:.4f} (target within 1 %) -> {'PASS' if rate_ok else 'FAIL'}"
    )
    print(
        f"  period error p99: baseline 1.000 ms, ours {p99:.3f} ms, ratio {p99 / 1.0:.3f} "
        f"-> {'PASS' if p99 <= 1.0 else 'FAIL'}  (p50 {np.percentile(err_ms, 50):.3f} ms, "
        f"max {err_ms.max():.3f} ms)"
    )
    print(
        f"  missed steps: baseline 0, ours {missed} -> {'PASS' if missed == 0 else 'FAIL'}"
        f"  (commands not yet answered when the next step ran: {stale})"
    )
    return rate_ok and p99 <= 1.0 and missed == 0


def main(argv=None) -> int:
    """Run the benchmark; exit code 0 (figures are reported, pass/fail is informative)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    p.add_argument("--duration", type=float, default=60.0, help="real-time run, wall s")
    p.add_argument("--lockstep-duration", type=float, default=5.0, help="lockstep run, sim s")
    p.add_argument("--rate", type=float, default=500.0, help="real-time rate, Hz")
    p.add_argument("--executor", choices=("events", "single"), default="events")
    p.add_argument(
        "--sched-priority", type=int, default=0, help="plant stepping thread SCHED_FIFO (0 off)"
    )
    p.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = p.parse_args(argv)
    t0 = time.monotonic()
    ok = True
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
