"""Flood benchmark (issue #17 section 2): the LLE graph with and without a bad-input flood,
side by side in the same run on the same machine.

The flood: fuzzer processes (``tests/flood_fuzzer.py``) on the graph's ``ROS_DOMAIN_ID``
publishing about ``--flood-rate`` (default 2,000) bad messages per second on *every* input
topic (``/exo/<joint>/command`` x 4, ``/joint_states``, ``/exo/reference``): NaN, inf, wrong
names, empty arrays, 10,000-element arrays, wrong stamps, in turn. The achieved flood rate
is printed (a loaded machine may not reach the target).

Figures, for the distributed graph (one process per node) and, with ``--host``, the
control host (one process; its command topics carry only foreign traffic):

- real time at ``--rate`` Hz (default 500) for ``--duration`` s (default 20), recorder on:
  p99 period error without and with the flood, side by side, and the plant's
  ``/joint_states`` in the bag (every step's state must be there: no state lost);
  target: the flooded p99 within the clean p99 (ratio <= 1; a loaded machine adds noise
  to both), no state lost;
- lockstep at 1 kHz for ``--lockstep-duration`` sim s (default 5): steps per wall second
  without and with the flood; target: at most 2x slower (ratio flooded / clean >= 0.5).

Each run prints the load average and the hypervisor steal (``/proc/stat``). Targets live
here, never in the tests. Re-run on a quiet machine::

    .venv/bin/python bench/bench_flood.py                 # distributed graph
    .venv/bin/python bench/bench_flood.py --host          # and the control host
    .venv/bin/python bench/bench_flood.py --duration 60 --lockstep-duration 10 --host
    .venv/bin/python bench/bench_flood.py --host-only --sched-priority 50   # loop at FIFO
    .venv/bin/python bench/bench_flood.py --host-only --sched-priority 50 --pin

``--pin`` puts the graph's processes on CPU 0 and the fuzzers and the recorder on the other
CPUs (``taskset``): on a 2-core machine it tells the flood's cost inside the graph (its DDS
threads receiving the flood, the takes) from the fuzzers' share of the CPUs.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))
sys.path.insert(0, str(ROOT / "bench"))
sys.path.insert(0, str(ROOT))

from bench_graph import (  # noqa: E402  (the graph benchmark's measuring helpers)
    GAINS,
    JOINTS,
    Run,
    command,
    lockstep_rate,
    realtime_figures,
    steal_ticks,
)
from graph_helpers import NodeGroup, isolated_env, write_params_file  # noqa: E402

from exo_msgs_py import fastcdr, topics  # noqa: E402

FUZZER = ROOT / "tests" / "flood_fuzzer.py"
INPUTS = [topics.command_topic(j) for j in JOINTS] + [topics.JOINT_STATES, topics.REFERENCE]


#: ``--pin``: the graph's CPUs and the others' (fuzzers, recorder); None: not pinned.
PIN: dict[str, str] | None = None


def pinned(cmd: list[str], role: str) -> list[str]:
    """``cmd`` under ``taskset -c`` of ``role``'s CPUs (``graph`` or ``other``) with ``--pin``."""
    return cmd if PIN is None else ["taskset", "-c", PIN[role], *cmd]


def start_fuzzers(env, n: int, rate: float, log_dir: Path) -> list[tuple[subprocess.Popen, Path]]:
    """``n`` fuzzer processes sharing the input topics, each topic at ``rate`` msg/s."""
    procs = []
    for i in range(n):
        mine = INPUTS[i::n]
        if not mine:
            continue
        cmd = [sys.executable, str(FUZZER), "--robot", "lle", "--rate", str(rate),
               "--duration", "100000", "--linger", "0"]  # no --wait-match: hosted, /joint_states
        # and /exo/reference may have no reader at all (lockstep, no recorder)
        for t in mine:
            cmd += ["--topic", t]
        out = log_dir / f"fuzzer_{i}.json"
        procs.append((subprocess.Popen(pinned(cmd, "other"), env=env, stdout=open(out, "w"),
                                       stderr=subprocess.STDOUT, cwd=str(ROOT)), out))
    return procs


def stop_fuzzers(procs) -> dict[str, float]:
    """Stop the fuzzers (SIGINT: they print their summary); return the achieved rates."""
    import signal

    rates: dict[str, float] = {}
    for p, _ in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p, out in procs:
        try:
            p.wait(timeout=30)
        except subprocess.TimeoutExpired:
            p.terminate()
            p.wait(timeout=10)
        for line in out.read_text(errors="replace").splitlines():
            if line.startswith("{"):
                rates.update(json.loads(line)["rate_hz"])
    return rates


def run(deployment: str, mode: str, rate_hz: float, duration: float, args, tmp: Path, *,
        flood: bool) -> tuple[Run, dict[str, float], Path | None]:
    """One LLE run (recorder on in real time); return the trace, the flood rates, the bag."""
    tag = f"{deployment}_{mode}_{'flood' if flood else 'clean'}"
    trace = tmp / f"trace_{tag}.npz"
    common = {"robot": "lle", "rate_hz": float(rate_hz)}
    plant = {**common, "mode": mode, "duration": float(duration), "trace_file": str(trace)}
    if mode == "realtime" and args.sched_priority:
        plant["sched_priority"] = args.sched_priority  # the loop above the fuzzers
    record = mode == "realtime"
    env = isolated_env()
    log_dir = tmp / f"logs_{tag}"
    load0, steal0, t0 = os.getloadavg()[0], steal_ticks(), time.monotonic()
    fuzzers: list = []
    rates: dict[str, float] = {}
    with NodeGroup(env=env, log_dir=log_dir) as g:
        try:
            if record:
                g.start("recorder", {"output_dir": str(tmp / "bags"), "bag_name": tag,
                                     "mode": mode}, cmd=pinned(command("recorder"), "other"))
                time.sleep(1.0)
            if deployment == "host":
                sections = {"plant_sim": plant, "trajectory": {**common, "mode": "gait"},
                            "control_host": {"wait_subscribers": 1 if record else 0}}
                for j in JOINTS:
                    sections[f"pid_{j}"] = {**common, "joint": j, "mode": mode}
                params = write_params_file(tmp / f"host_{tag}.yaml", sections)
                g.start("control_host", params_files=[GAINS, params],
                        cmd=pinned(command("control_host"), "graph"))
                main = "control_host"
            else:
                for j in JOINTS:
                    g.start("pid_controller", {**common, "joint": j, "mode": mode},
                            name=f"pid_{j}", params_files=[GAINS],
                            cmd=pinned(command("pid_controller"), "graph"))
                g.start("trajectory", {**common, "mode": "gait"},
                        cmd=pinned(command("trajectory"), "graph"))
                g.start("plant_sim", plant, cmd=pinned(command("plant_sim"), "graph"))
                main = "plant_sim"
            if flood:
                fuzzers = start_fuzzers(env, args.fuzzers, args.flood_rate, log_dir)
            rc = g.wait_exit(main, timeout=duration * 30 + 300)
        finally:
            if fuzzers:
                rates = stop_fuzzers(fuzzers)
        if rc != 0:
            raise RuntimeError(f"{tag}: {main} exited {rc}:\n{g.logs()}")
        if record:
            time.sleep(2.0)  # the recorder takes what is in flight, then stops (SIGINT)
    wall = time.monotonic() - t0
    steal = (steal_ticks() - steal0) / os.sysconf("SC_CLK_TCK") / (wall * os.cpu_count()) * 100
    with np.load(trace) as d:
        tr = {k: d[k] for k in d.files}
    bag = (tmp / "bags" / tag) if record else None
    return Run(tr, wall, (load0, os.getloadavg()[0]), steal), rates, bag


def states_in_bag(bag: Path, stamps: np.ndarray) -> int:
    """How many of the plant's step stamps have their ``/joint_states`` in ``bag`` (the
    fuzzer's own /joint_states are recorded too: only the plant's stamps count)."""
    from exo_ros.bag.reader import Bag

    want = set(int(s) for s in stamps)
    found = set()
    for m in Bag(bag).messages([topics.JOINT_STATES]):
        try:
            t_ns = fastcdr.decode_joint_state(m.data)[0]
        except Exception:  # noqa: BLE001 - a fuzzer's bad message
            continue
        if t_ns in want:
            found.add(t_ns)
    return len(found)


def flood_note(rates: dict[str, float]) -> str:
    if not rates:
        return ""
    v = list(rates.values())
    return f"flood {min(v):.0f}-{max(v):.0f} msg/s per topic on {len(v)} topics"


def realtime(dep: str, args, tmp: Path) -> bool:
    print(f"real time {dep}: LLE at {args.rate:g} Hz for {args.duration:g} s, recorder on")
    figs = {}
    for flood in (False, True):
        r, rates, bag = run(dep, "realtime", args.rate, args.duration, args, tmp, flood=flood)
        f = realtime_figures(r, args.rate)
        n_bag = states_in_bag(bag, r.trace["t_ns"]) if bag and bag.exists() else -1
        figs[flood] = (f, n_bag)
        label = "flooded" if flood else "clean"
        print(f"  {label:8s} period error p50 {f['p50']:.3f} / p99 {f['p99']:.3f} / max "
              f"{f['max']:.3f} ms, missed {f['missed']} of {f['steps']}, stale commands "
              f"{f['stale']}; /joint_states in the bag {n_bag} of {f['steps']}; "
              f"{r.conditions()} {flood_note(rates)}")
    (clean, _), (flooded, n_bag) = figs[False], figs[True]
    ratio = flooded["p99"] / max(clean["p99"], 1e-9)
    p99_ok, lost_ok = ratio <= 1.0, n_bag == flooded["steps"]
    print(f"  p99 side by side: clean {clean['p99']:.3f} ms, flooded {flooded['p99']:.3f} ms, "
          f"ratio {ratio:.2f}")
    print(f"  targets: flooded p99 within the clean p99 {'PASS' if p99_ok else 'FAIL'}; "
          f"no state lost {'PASS' if lost_ok else 'FAIL'} ({n_bag} of {flooded['steps']})")
    return p99_ok and lost_ok


def lockstep(dep: str, args, tmp: Path) -> bool:
    print(f"lockstep {dep}: LLE at 1 kHz for {args.lockstep_duration:g} sim s")
    rates = {}
    for flood in (False, True):
        r, fl, _ = run(dep, "lockstep", 1000.0, args.lockstep_duration, args, tmp, flood=flood)
        rate, p50, p99 = lockstep_rate(r)
        rates[flood] = rate
        print(f"  {'flooded' if flood else 'clean':8s} {rate:7.0f} steps/s (step p50 {p50:.3f} "
              f"ms, p99 {p99:.3f} ms; {r.conditions()}) {flood_note(fl)}")
    ratio = rates[True] / rates[False]
    ok = ratio >= 0.5
    print(f"  ratio flooded / clean {ratio:.2f}; target at most 2x slower (>= 0.5) "
          f"{'PASS' if ok else 'FAIL'}")
    return ok


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    p.add_argument("--duration", type=float, default=20.0, help="real-time run, wall s")
    p.add_argument("--lockstep-duration", type=float, default=5.0, help="lockstep run, sim s")
    p.add_argument("--rate", type=float, default=500.0, help="real-time rate, Hz")
    p.add_argument("--flood-rate", type=float, default=2000.0, help="bad msg/s per topic")
    p.add_argument("--fuzzers", type=int, default=2, help="fuzzer processes")
    p.add_argument("--host", action="store_true", help="also the control host")
    p.add_argument("--host-only", action="store_true", help="only the control host")
    p.add_argument("--sched-priority", type=int, default=0,
                   help="real time: the plant's (the host's) threads at SCHED_FIFO this "
                   "priority, above the fuzzers (needs CAP_SYS_NICE; 0 = off)")
    p.add_argument("--pin", action="store_true",
                   help="the graph on CPU 0, the fuzzers and the recorder on the others")
    p.add_argument("--strict", action="store_true", help="exit 1 if a target is missed")
    args = p.parse_args(argv)
    global PIN
    if args.pin:
        n = os.cpu_count() or 1
        if n < 2:
            p.error("--pin needs at least 2 CPUs")
        PIN = {"graph": "0", "other": f"1-{n - 1}" if n > 2 else "1"}
    t0 = time.monotonic()
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()}; real time "
          f"SCHED_FIFO {args.sched_priority or 'off'}; {args.fuzzers} fuzzer processes at "
          f"{args.flood_rate:g} msg/s per topic"
          + (f"; pinned: graph CPU {PIN['graph']}, fuzzers and recorder CPU {PIN['other']}"
             if PIN else ""))
    ok = True
    with tempfile.TemporaryDirectory(prefix="bench_flood_") as d:
        tmp = Path(d)
        deps = ("host",) if args.host_only else ("distributed", "host") if args.host else (
            "distributed",)
        for dep in deps:
            if args.mode in ("realtime", "both"):
                ok &= realtime(dep, args, tmp)
            if args.mode in ("lockstep", "both"):
                ok &= lockstep(dep, args, tmp)
    print(f"(bench wall time {time.monotonic() - t0:.0f} s; machine load distorts these figures)")
    return 0 if ok or not args.strict else 1


if __name__ == "__main__":
    raise SystemExit(main())
