"""Stress the recorder's stop: start → traffic → a signal at a random moment, many times.

Each cycle starts a ``recorder`` process and a :mod:`exo_ros.bag.traffic` publisher (the
LLE graph's 11 topics per step at 1 kHz, the graph's QoS) on an isolated DDS domain, then
stops the recorder in one of these ways (chosen in turn, the moment at random):

- ``discovery``: SIGINT 0-0.6 s after the recorder announced its bag, while it discovers
  and subscribes to the topics (the traffic waits for it);
- ``burst``: SIGINT at a random moment while the traffic publishes;
- ``split``: as ``burst`` with ``split_size_mb`` small enough that the bag splits every
  few hundred steps, so the signal often lands during a split;
- ``after``: SIGINT after the traffic has finished (and every sample was acknowledged);
  then the bag must hold exactly what was sent;
- ``double``: a second SIGINT 0-50 ms after the first (finish at once);
- ``sigterm``: SIGTERM at a random moment while the traffic publishes (finish at once);
- ``long``: SIGINT 0-1 s into a 10 s run of traffic, which goes on publishing: the topics
  never go quiet, so only the recorder's own bound ends its final take.

Every cycle must end with exit status 0 and a complete bag: every file has its summary,
``metadata.yaml`` decodes by rosbag2's rules (``tests/rosbag2_rules.py``) and its counts
equal the files' counts and the recorder's own (its closing line: taken per topic, the
derived ``/tf`` and ``/tf_static``, their sum); every joint state has its ``/tf``;
``/clock`` and ``/joint_states`` hold the steps 0, 1, ..., n-1 without a gap; in ``after``
cycles the counts equal what was sent.

Reported: failures (with the cycle's log), the stop time (signal → process gone) median,
p99 and max, against the stated bound (``exo_ros/bag/stopping.py``, EXIT_BOUND_S), the
load average and the hypervisor steal during the run. Exit status 1 on any failure.

Usage: ``python bench/stress_recorder_stop.py [--cycles 200] [--seed 1] [--keep DIR]``.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

from exo_msgs_py.network import force_localhost

REPO = Path(__file__).resolve().parents[1]
MODES = ("discovery", "burst", "split", "after", "double", "sigterm", "long")
RATE = 1000.0


def _env(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain)
    force_localhost(env)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def steal_ticks() -> int:
    """Hypervisor steal time of every CPU so far, clock ticks (``/proc/stat``)."""
    with open("/proc/stat") as fh:
        fields = fh.readline().split()
    return int(fields[8]) if len(fields) > 8 else 0


@dataclass
class Cycle:
    """What one cycle did and found."""

    index: int
    mode: str
    ok: bool = False
    problems: list[str] = field(default_factory=list)
    exit_code: int | None = None
    stop_s: float | None = None  # first signal -> process gone
    messages: int = 0
    files: int = 0
    log: str = ""


def _wait_line(path: Path, text: str, proc: subprocess.Popen, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in path.read_text(errors="replace"):
            return True
        if proc.poll() is not None:
            return False
        time.sleep(0.01)
    return False


def _check_bag(bag_dir: Path, cyc: Cycle, sent: dict | None, recorder_log: str) -> None:

    from exo_ros.bag.reader import Bag
    from exo_ros.nodes.recorder import cdr_stamp_ns
    from tests import rosbag2_rules

    info = rosbag2_rules.decode_metadata_text((bag_dir / "metadata.yaml").read_text())
    bag = Bag(bag_dir)
    summary = bag.summary(scan=True)  # every chunk decompressed and CRC-checked
    if summary.truncated:
        cyc.problems.append(f"truncated files: {summary.truncated}")
    cyc.files = len(bag.files)
    meta_counts = {t["topic_metadata"]["name"]: t["message_count"]
                   for t in info["topics_with_message_count"]}
    file_counts = {n: t.count for n, t in summary.topics.items()}
    for name in set(meta_counts) | set(file_counts):
        if meta_counts.get(name, 0) != file_counts.get(name, 0):
            cyc.problems.append(f"{name}: metadata.yaml says {meta_counts.get(name, 0)}, "
                                f"the files hold {file_counts.get(name, 0)}")
    total = sum(file_counts.values())
    cyc.messages = total
    # the recorder's closing line: what it took per topic, the /tf it derived, their sum
    counts = {t: file_counts.get(t, 0) for t in set(meta_counts) | set(file_counts)}
    derived = {t: counts.get(t, 0) for t in ("/tf", "/tf_static")}
    taken = {t: n for t, n in counts.items() if t not in derived}  # 0 too: subscribed
    from exo_ros.nodes.recorder import summary_line

    expected = summary_line(bag_dir, taken, derived)
    if expected not in recorder_log:
        said = [ln for ln in recorder_log.splitlines() if f"bag {bag_dir}:" in ln]
        cyc.problems.append(f"the recorder's log does not say {expected!r}: {said}")
    # every recorded joint state has its derived /tf (the traffic's are all parseable)
    if derived["/tf"] != file_counts.get("/joint_states", 0):
        cyc.problems.append(f"/tf: {derived['/tf']} derived for "
                            f"{file_counts.get('/joint_states', 0)} joint states")
    if info["message_count"] != total:
        cyc.problems.append(f"metadata message_count {info['message_count']} != {total}")
    for topic in ("/clock", "/joint_states"):
        steps = [round(cdr_stamp_ns(m.data) * 1e-9 * RATE)
                 for m in bag.messages([topic])]
        if steps != list(range(len(steps))):
            gaps = sorted(set(range(max(steps, default=-1) + 1)) - set(steps))[:5]
            cyc.problems.append(f"{topic}: steps not 0..n-1 (missing e.g. {gaps}, "
                                f"{len(steps)} messages)")
    if sent is not None:
        for topic, n in sent.items():
            if file_counts.get(topic, 0) != n:
                cyc.problems.append(f"{topic}: sent {n}, recorded {file_counts.get(topic, 0)}")


def run_cycle(index: int, mode: str, rng: random.Random, work: Path, domain: int,
              exit_timeout: float = 30.0) -> Cycle:
    """One start → traffic → signal cycle; see the module docstring."""
    from exo_ros.bag.stopping import LAUNCHER_SIGINT_S

    cyc = Cycle(index, mode)
    env = _env(domain)
    out = work / f"c{index:04d}"
    out.mkdir(parents=True)
    rec_log = out / "recorder.log"
    # with the derived /tf: the recorder's log counts it apart from what it took
    params = ["-p", f"output_dir:={out / 'bags'}", "-p", "bag_name:=b"]
    if mode == "split":
        params += ["-p", "split_size_mb:=0.05", "-p", "chunk_size_kb:=16"]
    rec = subprocess.Popen([sys.executable, "-m", "exo_ros.nodes.recorder", "--ros-args",
                            "-r", "__node:=recorder", *params],
                           env=env, cwd=REPO, stdout=open(rec_log, "wb"),
                           stderr=subprocess.STDOUT, start_new_session=True)
    duration = {"discovery": 2.0, "long": 10.0}.get(mode) or rng.uniform(0.3, 1.5)
    traffic = subprocess.Popen(
        [sys.executable, "-m", "exo_ros.bag.traffic", "--rate", str(RATE), "--duration",
         f"{duration:.3f}", "--wait-subscribers", "60", "--linger", "0.2",
         # deep writer histories: a loss then can only come from the recorder's stop
         "--clock-depth", "5000", "--data-depth", "5000"],
        env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        start_new_session=True)
    sent = None
    try:
        if not _wait_line(rec_log, "recording to", rec, 120.0):
            cyc.problems.append("the recorder did not start")
        else:
            first = signal.SIGTERM if mode == "sigterm" else signal.SIGINT
            if mode == "discovery":
                time.sleep(rng.uniform(0.0, 0.6))
            elif mode == "after":
                line, _ = traffic.communicate(timeout=180)
                res = [json.loads(x) for x in line.splitlines() if x.startswith("{")]
                sent = next((r["sent"] for r in res if "sent" in r), None)
                if sent is None:
                    cyc.problems.append(f"traffic failed: {line[-300:]}")
            else:
                # wait for the traffic's "started" line, then a random moment of its run
                assert traffic.stdout is not None
                line = traffic.stdout.readline()
                if '"started"' not in line:
                    cyc.problems.append(f"traffic did not start: {line!r}")
                time.sleep(rng.uniform(0.0, 1.0 if mode == "long" else duration))
            t_sig = time.monotonic()
            rec.send_signal(first)
            if mode == "double":
                time.sleep(rng.uniform(0.0, 0.05))
                rec.send_signal(signal.SIGINT)
            try:
                cyc.exit_code = rec.wait(timeout=exit_timeout)
                cyc.stop_s = time.monotonic() - t_sig
            except subprocess.TimeoutExpired:
                cyc.problems.append(f"still running {exit_timeout:g} s after the signal "
                                    "(SIGKILLed)")
                rec.kill()
                rec.wait()
    finally:
        if rec.poll() is None:
            rec.kill()
            rec.wait()
        # the traffic is stopped like a node, not SIGKILLed: a Fast DDS participant killed
        # inside a shared-memory port operation can leave the port locked, and every later
        # participant on the domain then spins in its start-up (seen once in 190 cycles)
        if traffic.poll() is None:
            traffic.send_signal(signal.SIGINT)
            try:
                traffic.wait(timeout=20)
            except subprocess.TimeoutExpired:
                traffic.kill()
        traffic.wait()
    cyc.log = rec_log.read_text(errors="replace")
    if cyc.exit_code not in (None, 0):
        cyc.problems.append(f"exit status {cyc.exit_code}")
    if cyc.stop_s is not None and cyc.stop_s > LAUNCHER_SIGINT_S:
        cyc.problems.append(f"took {cyc.stop_s:.2f} s to stop, more than the launcher's "
                            f"{LAUNCHER_SIGINT_S:g} s before SIGTERM")
    bag_dir = out / "bags" / "b"
    if not cyc.problems or bag_dir.is_dir():
        try:
            _check_bag(bag_dir, cyc, sent, cyc.log)
        except Exception as exc:  # noqa: BLE001 - any failure to read is a defect
            cyc.problems.append(f"bag check: {exc.__class__.__name__}: {exc}")
    cyc.ok = not cyc.problems
    return cyc


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=200)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--keep", type=Path, default=None, help="keep the bags and logs here")
    ap.add_argument("--json", action="store_true", help="also print a JSON summary line")
    ap.add_argument("--modes", default=",".join(MODES),
                    help=f"comma-separated subset of {', '.join(MODES)} (taken in turn)")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(REPO))
    from exo_ros.bag.stopping import EXIT_BOUND_S, FINISH_S

    modes = [m for m in args.modes.split(",") if m]
    if not modes or set(modes) - set(MODES):
        ap.error(f"--modes must be a subset of {', '.join(MODES)}")
    rng = random.Random(args.seed)
    work = args.keep or Path(tempfile.mkdtemp(prefix="stress_recorder_"))
    work.mkdir(parents=True, exist_ok=True)
    # a domain no concurrent test session or benchmark on the machine holds (tests/conftest.py
    # flock); another graph on the same domain would be recorded too
    from tests.conftest import claim_domain_id

    domain = claim_domain_id("ROS_DOMAIN_ID")
    load0, steal0, t0 = os.getloadavg(), steal_ticks(), time.monotonic()
    cycles: list[Cycle] = []
    try:
        for i in range(args.cycles):
            mode = modes[i % len(modes)]
            cyc = run_cycle(i, mode, rng, work, domain)
            cycles.append(cyc)
            state = "ok" if cyc.ok else "FAIL: " + "; ".join(cyc.problems)
            stop = "-" if cyc.stop_s is None else f"{cyc.stop_s:.2f} s"
            print(f"[{i + 1:4d}/{args.cycles}] {mode:9s} stop {stop:>7s} "
                  f"{cyc.messages:6d} msgs {cyc.files:2d} files  {state}", flush=True)
            if not cyc.ok:
                print("    recorder log:\n      " + cyc.log.strip().replace("\n", "\n      "),
                      flush=True)
            elif args.keep is None:
                shutil.rmtree(work / f"c{i:04d}", ignore_errors=True)
    finally:
        if args.keep is None and all(c.ok for c in cycles):
            shutil.rmtree(work, ignore_errors=True)
    wall = time.monotonic() - t0
    steal = (steal_ticks() - steal0) / os.sysconf("SC_CLK_TCK") / (wall * os.cpu_count()) * 100
    stops = sorted(c.stop_s for c in cycles if c.stop_s is not None)
    failed = [c for c in cycles if not c.ok]

    def pct(p: float) -> float:
        return stops[min(len(stops) - 1, int(p * len(stops)))] if stops else float("nan")

    print(f"\n{len(cycles)} cycles, {len(failed)} failed "
          f"({', '.join(f'#{c.index} {c.mode}' for c in failed) or 'none'})")
    print(f"stop time (signal -> process gone): median {pct(0.5):.2f} s, p99 {pct(0.99):.2f} s,"
          f" max {stops[-1] if stops else float('nan'):.2f} s; stated bound {EXIT_BOUND_S:g} s "
          f"(bag finished <= {FINISH_S:g} s); ratio max/bound "
          f"{(stops[-1] / EXIT_BOUND_S) if stops else float('nan'):.2f}")
    print(f"load average {load0[0]:.2f} -> {os.getloadavg()[0]:.2f}, hypervisor steal "
          f"{steal:.1f} % of CPU time, {wall:.0f} s wall, {os.cpu_count()} CPUs")
    if args.json:
        print(json.dumps({"cycles": len(cycles), "failed": len(failed),
                          "stop_median_s": pct(0.5), "stop_p99_s": pct(0.99),
                          "stop_max_s": stops[-1] if stops else None,
                          "bound_s": EXIT_BOUND_S, "steal_pct": steal}))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
