"""Benchmark of the ``recorder`` node at the LLE graph's full rate.

Runs the recorder and :mod:`exo_ros.bag.traffic` (the LLE graph's 11 topics per step at
1 kHz, the graph's QoS) in separate processes over DDS on an isolated domain, then reports:

- messages sent and recorded per topic, and the loss (must be 0);
- the offered message rate (all topics together) and the recorder's CPU time per message;
- the bag size, and the bag size per minute of an LLE gait session at 1 kHz
  (MiB/min, measured on the recorded bytes of the same message types and rates).

Usage: ``python bench/bench_recorder.py [--duration 10] [--rate 1000] [--json]``.
``--flat-out`` publishes the same steps as fast as the publisher can (with deep
histories) to measure the recorder's capacity. Exit status 1 if anything was lost.
``--size-of BAG --sim-seconds T`` only prints the per-topic size budget (MiB/min) of a
bag recorded from the real graph.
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
from pathlib import Path

from exo_msgs_py.network import force_localhost

REPO = Path(__file__).resolve().parents[1]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(100, 200))
    force_localhost(env)
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _cpu_seconds(pid: int) -> float:
    """utime + stime of a process (Linux /proc), s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def run(duration: float, rate: float, keep: Path | None, flat_out: bool = False,
        publishers: int = 1) -> dict:
    """One recorder + traffic session; return the measurements."""
    sys.path.insert(0, str(REPO))
    from exo_ros.bag.reader import Bag

    env = _env()
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    rec = subprocess.Popen(
        [sys.executable, "-m", "exo_ros.nodes.recorder", "--ros-args",
         "-p", f"output_dir:={tmp}", "-p", "bag_name:=bench"],
        env=env, cwd=REPO, stdout=open(tmp / "recorder.log", "wb"), stderr=subprocess.STDOUT,
        start_new_session=True)
    cmd = [sys.executable, "-m", "exo_ros.bag.traffic", "--rate", str(rate),
           "--duration", str(duration), "--wait-subscribers", "60",
           *(["--realtime", "0", "--clock-depth", "20000", "--data-depth", "20000"]
             if flat_out else [])]
    try:
        procs = [subprocess.Popen(cmd, env=env, cwd=REPO, stdout=subprocess.PIPE,
                                  stderr=subprocess.PIPE, text=True)
                 for _ in range(publishers)]
        outputs = [p.communicate(timeout=duration * 10 + 120) for p in procs]
        cpu_before_stop = _cpu_seconds(rec.pid)
    finally:
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=120)
    sent: dict[str, int] = {}
    elapsed = 0.0
    for out, err in outputs:
        lines = [json.loads(x) for x in out.splitlines() if x.startswith("{")]
        result = {k: v for d in lines for k, v in d.items()}
        if "sent" not in result:
            raise SystemExit(f"traffic failed: {out} {err[-2000:]}")
        for t, n in result["sent"].items():
            sent[t] = sent.get(t, 0) + n
        elapsed = max(elapsed, result["elapsed_s"])
    bag = Bag(tmp / "bench")
    summary = bag.summary()
    recorded = {t: (summary.topics[t].count if t in summary.topics else 0) for t in sent}
    lost = {t: sent[t] - recorded[t] for t in sent if sent[t] != recorded[t]}
    n_sent = sum(sent.values())
    traffic_bytes = sum(f.stat().st_size for f in bag.files)
    sim_s = duration
    out = {
        "rate_hz": rate,
        "duration_s": duration,
        "messages_sent": n_sent,
        "messages_recorded": sum(recorded.values()),
        "lost": lost,
        "publishers": publishers,
        "offered_rate_msgs_s": sum(sent.values()) / elapsed if elapsed else 0.0,
        "recorder_cpu_s": cpu_before_stop,
        "recorder_cpu_us_per_msg": 1e6 * cpu_before_stop / max(n_sent, 1),
        "bag_bytes": traffic_bytes,
        "bag_mib_per_minute": traffic_bytes / sim_s * 60 / 2**20,
        "recorder_log_tail": (tmp / "recorder.log").read_text(errors="replace")[-300:],
    }
    if keep is not None:
        shutil.copytree(tmp / "bench", keep, dirs_exist_ok=True)
    shutil.rmtree(tmp, ignore_errors=True)
    return out


def size_per_minute(bag_path: Path, sim_seconds: float | None = None) -> dict:
    """Estimate MiB per minute of session from a recorded bag, per topic.

    Per topic: mean CDR size x message rate (messages / session duration), scaled by the
    bag's overall compression ratio (file bytes / CDR bytes).
    """
    sys.path.insert(0, str(REPO))
    from exo_ros.bag.reader import Bag

    bag = Bag(bag_path)
    sizes: dict[str, list[int]] = {}
    for raw in bag.messages():
        sizes.setdefault(raw.topic, [0, 0])
        sizes[raw.topic][0] += 1
        sizes[raw.topic][1] += len(raw.data)
    duration = sim_seconds or bag.summary().duration_s
    file_bytes = sum(f.stat().st_size for f in bag.files)
    cdr_bytes = sum(b for _, b in sizes.values())
    ratio = file_bytes / cdr_bytes if cdr_bytes else 1.0
    per_topic = {t: {"count": n, "mean_bytes": b / n, "rate_hz": n / duration,
                     "mib_per_min": b / duration * 60 * ratio / 2**20}
                 for t, (n, b) in sorted(sizes.items())}
    return {"duration_s": duration, "compression_ratio": ratio,
            "mib_per_min": sum(v["mib_per_min"] for v in per_topic.values()),
            "topics": per_topic}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="s of traffic")
    ap.add_argument("--rate", type=float, default=1000.0, help="graph steps per second")
    ap.add_argument("--keep", type=Path, help="copy the bag here")
    ap.add_argument("--publishers", type=int, default=1,
                    help="traffic processes publishing the same topics at once")
    ap.add_argument("--flat-out", action="store_true",
                    help="publish as fast as possible (deep histories): recorder capacity")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--size-of", type=Path,
                    help="only estimate MiB/min from this recorded bag (e.g. a real gait run)")
    ap.add_argument("--sim-seconds", type=float, help="session length of --size-of, s")
    args = ap.parse_args(argv)
    if args.size_of:
        est = size_per_minute(args.size_of, args.sim_seconds)
        if args.json:
            print(json.dumps(est, indent=2))
        else:
            for t, v in est["topics"].items():
                print(f"{t:<36} {v['rate_hz']:8.1f} Hz  {v['mean_bytes']:7.1f} B  "
                      f"{v['mib_per_min']:6.2f} MiB/min")
            print(f"total {est['mib_per_min']:.1f} MiB per minute "
                  f"(zstd ratio {est['compression_ratio']:.2f})")
        return 0
    r = run(args.duration, args.rate, args.keep, args.flat_out, args.publishers)
    if args.json:
        print(json.dumps(r, indent=2))
    else:
        print(f"offered rate        {r['offered_rate_msgs_s']:.0f} msg/s "
              f"({args.publishers} x {args.rate:g} Hz x 11 topics + diagnostics"
              f"{', flat out' if args.flat_out else ''})")
        print(f"sent / recorded     {r['messages_sent']} / {r['messages_recorded']}")
        print(f"lost                {r['lost'] or 'none'}")
        print(f"recorder CPU        {r['recorder_cpu_s']:.2f} s "
              f"= {r['recorder_cpu_us_per_msg']:.1f} us/message "
              f"(~{1e6 / r['recorder_cpu_us_per_msg']:.0f} msg/s per core)")
        print(f"bag size            {r['bag_bytes'] / 2**20:.2f} MiB for {args.duration:g} s "
              f"= {r['bag_mib_per_minute']:.1f} MiB per minute of LLE gait session")
    return 1 if r["lost"] else 0


if __name__ == "__main__":
    sys.exit(main())
