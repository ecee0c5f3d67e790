"""Stress test of node stops: start a PID node, drive it, stop it, N times; time every stop.

Issue 17 §3: a PID node ignored SIGTERM after it had printed "stopped by SIGINT" and had to
be SIGKILLed (1 of about 400 stops in the demos). Since then, once a node runs, a second
SIGINT/SIGTERM forces the exit (``os._exit`` after the node's ``on_forced_exit``), and so
does the stop deadline (``EXO_STOP_DEADLINE_S``, default 10 s): see ``exo_ros.nodes``.

Each round starts one ``pid_controller`` (RAX-1 linear ``j2``, real time), feeds it joint
states and references at ``--rate`` Hz from this process until it has answered with
commands (so the stop lands while it is busy in its callbacks), then sends SIGINT and, as
the demo runner does, SIGTERM ``--term-after`` s later if it is still alive, then SIGKILL
``--kill-after`` s after that. Measured per round: SIGINT to exit (s), the exit code, and
whether SIGTERM or SIGKILL were needed.

Printed: load average and hypervisor steal before and after; the stop-time percentiles; the
counts of forced exits (exit code 128 + n) and of kills. A kill means the bound failed.

Run: ``.venv/bin/python scripts/stop_stress.py [--rounds 200]``.
"""

from __future__ import annotations

import argparse
import os
import random
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from exo_msgs_py.network import DISCOVERY_RANGE_VAR
from exo_ros.process_group import StopSequence, stop_processes

ROOT = Path(__file__).resolve().parents[1]


def cpu_times() -> tuple[float, float]:
    """(total, steal) jiffies of the whole machine, from /proc/stat."""
    with open("/proc/stat") as f:
        fields = [float(v) for v in f.readline().split()[1:]]
    return sum(fields), fields[7] if len(fields) > 7 else 0.0


def env_for(domain: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update({"ROS_DOMAIN_ID": str(domain), DISCOVERY_RANGE_VAR: "LOCALHOST",
                "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"})
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return env


class Feeder:
    """Publishes ``/joint_states`` and ``/exo/reference`` and counts ``/exo/j2/command``."""

    def __init__(self, rate_hz: float) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import JointState
        from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

        from exo_msgs_py import qos, topics

        self.rclpy = rclpy
        self.ctx = rclpy.context.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("stop_stress_feeder", context=self.ctx)
        self.pub_state = self.node.create_publisher(JointState, topics.JOINT_STATES, qos.DATA_QOS)
        self.pub_ref = self.node.create_publisher(JointTrajectory, topics.REFERENCE, qos.DATA_QOS)
        self.commands = 0
        self.node.create_subscription(JointState, topics.command_topic("j2"), self._on_cmd,
                                      qos.DATA_QOS)
        self.state = JointState(name=["j1", "j2"], position=[0.0, 0.1], velocity=[0.0, 0.0],
                                effort=[0.0, 0.0])
        self.ref = JointTrajectory(joint_names=["j1", "j2"],
                                   points=[JointTrajectoryPoint(positions=[0.0, 0.2])])
        self.period = 1.0 / rate_hz
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.stop = False
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _on_cmd(self, _msg) -> None:
        self.commands += 1

    def _run(self) -> None:
        k = 0
        nxt = time.monotonic()
        while not self.stop and self.ctx.ok():
            stamp = self.node.get_clock().now().to_msg()
            self.state.header.stamp = stamp
            self.ref.header.stamp = stamp
            self.pub_ref.publish(self.ref)
            self.pub_state.publish(self.state)
            k += 1
            nxt += self.period
            while time.monotonic() < nxt and not self.stop:
                self.executor.spin_once(timeout_sec=max(0.0, nxt - time.monotonic()))

    def close(self) -> None:
        self.stop = True
        self.thread.join(5.0)
        self.node.destroy_node()
        self.rclpy.shutdown(context=self.ctx)


def one_round(env: dict[str, str], feeder: Feeder, args, log: Path) -> dict:
    """Start, drive, stop one PID node; return the measurements of its stop."""
    cmd = [sys.executable, "-m", "exo_ros.nodes.pid_controller", "--ros-args",
           "-r", "__node:=pid_j2", "-p", "robot:=rax1_linear", "-p", "joint:=j2",
           "-p", "mode:=realtime", "-p", f"rate_hz:={args.rate:g}"]
    with open(log, "w") as out:
        proc = subprocess.Popen(cmd, env=env, stdout=out, stderr=subprocess.STDOUT,
                                start_new_session=True)
        t_end = time.monotonic() + args.start_timeout
        while "j2: gains" not in log.read_text():  # constructed (commands of an earlier
            if proc.poll() is not None or time.monotonic() > t_end:  # round may still come)
                break
            time.sleep(0.01)
        start = feeder.commands
        while feeder.commands < start + args.min_commands:
            if proc.poll() is not None or time.monotonic() > t_end:
                proc.kill()
                proc.wait()
                return {"ok": False, "why": f"no commands (exit {proc.returncode})"}
            time.sleep(0.01)
        time.sleep(random.uniform(0.0, args.jitter))  # land at a random point of the loop
        t0 = time.monotonic()
        # the one stop sequence (exo_ros.process_group), signalling the node only
        stages = stop_processes([proc], StopSequence(args.term_after, args.kill_after),
                                group=False)
        rc = proc.returncode
        termed, killed = stages >= 2, stages >= 3
        dt = time.monotonic() - t0
    return {"ok": True, "stop_s": dt, "rc": rc, "termed": termed, "killed": killed}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=200, help="node stops to measure (200)")
    p.add_argument("--rate", type=float, default=500.0, help="state/reference rate, Hz (500)")
    p.add_argument("--term-after", type=float, default=5.0,
                   help="s after SIGINT before SIGTERM, as the demo runner (5)")
    p.add_argument("--kill-after", type=float, default=15.0,
                   help="s after SIGTERM before SIGKILL (15)")
    p.add_argument("--min-commands", type=int, default=50,
                   help="commands the node must have sent before it is stopped (50)")
    p.add_argument("--jitter", type=float, default=0.05, help="random extra run time, s")
    p.add_argument("--start-timeout", type=float, default=120.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--log-dir", default="/tmp/exo_stop_stress")
    args = p.parse_args(argv)
    random.seed(args.seed)
    log_dir = Path(args.log_dir)
    log_dir.mkdir(parents=True, exist_ok=True)
    domain = random.SystemRandom().randint(100, 200)
    env = env_for(domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", DISCOVERY_RANGE_VAR)})
    feeder = Feeder(args.rate)
    load0 = os.getloadavg()
    tot0, steal0 = cpu_times()
    print(f"stop stress: {args.rounds} rounds, pid_controller j2 real time at {args.rate:g} Hz, "
          f"domain {domain}; load average {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}",
          flush=True)
    results = []
    try:
        for i in range(args.rounds):
            r = one_round(env, feeder, args, log_dir / f"round_{i:03d}.log")
            results.append(r)
            if not r["ok"] or r["termed"] or r["killed"] or r["rc"] != 0:
                print(f"round {i}: {r}  (log {log_dir / f'round_{i:03d}.log'})", flush=True)
            elif (i + 1) % 20 == 0:
                done = [x["stop_s"] for x in results if x["ok"]]
                print(f"{i + 1}/{args.rounds}: stop p50 {np.median(done) * 1e3:.0f} ms, "
                      f"max {max(done) * 1e3:.0f} ms", flush=True)
    finally:
        feeder.close()
    load1 = os.getloadavg()
    tot1, steal1 = cpu_times()
    ok = [r for r in results if r["ok"]]
    stops = np.array([r["stop_s"] for r in ok])
    print(f"\nrounds measured: {len(ok)} of {len(results)}")
    if len(stops):
        print("SIGINT -> exit (ms): p50 {:.0f}, p90 {:.0f}, p99 {:.0f}, max {:.0f}".format(
            *(np.percentile(stops, [50, 90, 99]) * 1e3), stops.max() * 1e3))
    print(f"needed SIGTERM: {sum(r['termed'] for r in ok)}, needed SIGKILL: "
          f"{sum(r['killed'] for r in ok)}, forced exits (rc >= 128): "
          f"{sum(r['rc'] >= 128 for r in ok)}, other non-zero exits: "
          f"{sum(0 < r['rc'] < 128 for r in ok)}")
    steal = 100.0 * (steal1 - steal0) / max(tot1 - tot0, 1.0)
    print(f"load average after {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}; "
          f"hypervisor steal {steal:.1f} % during the run")
    return 0 if ok and not any(r["killed"] for r in ok) and len(ok) == len(results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
