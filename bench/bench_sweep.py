"""Benchmark of tuning sweeps on Dask.distributed (issue 14).

One run prints, side by side:

* **Throughput.** 16 LLE tasks (ABBO, 20 habitats × 50 iterations, RMSE of the left hip's
  0.5 rad step, seeds 0…15): the serial executor (this process, numba's default threads)
  against a Dask LocalCluster of 2 single-threaded worker processes (1 numba thread each).
  Total evaluations/s of both and their ratio (target ≥ 1.7×). The cluster is started and
  its workers warmed (numba cache loaded) before the clock starts; its start-up time is
  printed apart.
* **Per-task speed.** Mean task time serially with numba's default threads, serially with
  1 numba thread, and on the cluster: whether numba's own threading already uses both cores
  in serial, and how much two concurrent tasks slow each other down.
* **Overhead.** Scheduler overhead per task with tiny tasks (RAX-1 j1, 20 ms of simulated
  time, 2 candidates × 1 iteration, no metrics):
  ``(wall × workers − Σ task time) / tasks`` (target ≤ 50 ms); and Dask's own round trip
  with no-op tasks, ``wall × workers / tasks``.
* **Scaling model inputs** for ``docs/scaling.md``: evaluations per task of each algorithm of
  the full paper sweep at 40 × 400 (from short runs), the time per evaluation at population
  40 on one thread, and the projected wall time of the full sweep (6 algorithms × 10 runs ×
  5 objectives × 4 LLE joints) on N = 1, 8, 64, 512 workers.
* load average and hypervisor steal (``/proc/stat``) over each phase: the machine is shared,
  so the ratio measured here is a lower bound of what two idle cores give.

Usage: ``python bench/bench_sweep.py [--tasks 16] [--iterations 50] [--population 20]
[--tiny 200] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import time

import numba
import numpy as np

from exo_tuner.sweep import DaskExecutor, ProblemSpec, SerialExecutor, Task, run_tasks

#: The full paper sweep of issue 14.
FULL_ALGORITHMS = ("ga", "pso", "abbo", "bbo", "bbo_c", "bbo_c_alpha")
FULL_RUNS, FULL_OBJECTIVES, FULL_JOINTS = 10, 5, 4
FULL_BUDGET = (40, 400)  # population, iterations
PROJECT_N = (1, 8, 64, 256, 512, 1200, 2400)


def steal_ticks() -> int:
    """Hypervisor steal of every CPU so far, clock ticks (``/proc/stat``)."""
    try:
        with open("/proc/stat") as f:
            parts = f.readline().split()
        return int(parts[8])
    except (OSError, IndexError, ValueError):
        return 0


class Phase:
    """Wall time, CPU time, load average and steal over a ``with`` block.

    ``cpu``: cumulative CPU seconds of the processes doing the work (default: this process,
    every thread); the CPU time is the load-independent cost."""

    def __init__(self, name: str, cpu=time.process_time) -> None:
        self.name, self.cpu_fn = name, cpu

    def __enter__(self) -> Phase:
        self.load0, self.steal0, self.t0 = os.getloadavg()[0], steal_ticks(), time.monotonic()
        self.cpu0 = self.cpu_fn()
        return self

    def __exit__(self, *exc) -> None:
        self.wall = time.monotonic() - self.t0
        self.cpu = self.cpu_fn() - self.cpu0
        ticks = steal_ticks() - self.steal0
        self.steal = 100.0 * ticks / os.sysconf("SC_CLK_TCK") / (self.wall * os.cpu_count())
        self.load1 = os.getloadavg()[0]

    def env(self) -> str:
        return f"load {self.load0:.2f} -> {self.load1:.2f}, steal {self.steal:.1f} %"


def lle_tasks(n: int, population: int, iterations: int) -> list[Task]:
    spec = ProblemSpec("lle", "left_hip", "rmse")
    return [Task(spec, "abbo", seed, iterations, population) for seed in range(n)]


def tiny_tasks(n: int) -> list[Task]:
    """Tasks of about a millisecond: 2 candidates, 1 iteration, a 20-step RAX-1 run."""
    spec = ProblemSpec("rax1", "j1", "iae", t_final=0.02)
    return [Task(spec, "pso", 1000 + s, 1, 2, metrics=False) for s in range(n)]


def nfev_of(algorithm: str, population: int, iterations: int) -> int:
    """Evaluations of one run at ``population × iterations``, from runs of 2 and 3 iterations
    (initial population + a constant number per iteration)."""
    spec = ProblemSpec("lle", "left_hip", "rmse")
    n2 = run_tasks([Task(spec, algorithm, 0, 2, population, metrics=False)],
                   SerialExecutor(), quiet=True).results[0].nfev
    n3 = run_tasks([Task(spec, algorithm, 0, 3, population, metrics=False)],
                   SerialExecutor(), quiet=True).results[0].nfev
    return n2 + (n3 - n2) * (iterations - 2)


def project(task_s: list[float], overhead_s: float, n_workers: int,
            scheduler_s: float) -> dict:
    """Wall time of the tasks on ``n_workers``: each task, in submission order, goes to the
    first worker free (greedy list scheduling, as the scheduler hands queued tasks to idle
    workers); the scheduler's serial share ``tasks × scheduler_s`` when that is larger."""
    loads = np.zeros(n_workers)
    for t in task_s:
        loads[np.argmin(loads)] += t + overhead_s
    compute = float(loads.max())
    sched = len(task_s) * scheduler_s
    wall = max(compute, sched)
    ideal = (sum(task_s) + len(task_s) * overhead_s) / n_workers
    return dict(workers=n_workers, wall_s=wall, compute_s=compute, scheduler_s=sched,
                efficiency=ideal / wall, busy_workers=min(n_workers, len(task_s)))


def print_model(m: dict) -> None:
    """The projection table of the full paper sweep from the model inputs ``m``."""
    # the order of an `exo-tune sweep` file: objective, joint, algorithm, run
    nf = m["nfev_per_task"]
    task_s = [nf[a] * m["eval_s_pop40_1thread"] for _ in range(FULL_OBJECTIVES * FULL_JOINTS)
              for a in FULL_ALGORITHMS for _ in range(FULL_RUNS)]
    proj = [project(task_s, m["overhead_s"], n, m["scheduler_s"]) for n in PROJECT_N]
    print(f"  per evaluation {1e3 * m['eval_s_pop40_1thread']:.3f} ms (population 40, one "
          f"core), overhead {1e3 * m['overhead_s']:.1f} ms per task, scheduler "
          f"{1e3 * m['scheduler_s']:.1f} ms per task")
    print(f"  {'N':>5s} {'wall h:mm:ss':>12s} {'efficiency':>10s} {'busy':>5s} {'rounds':>6s}")
    for p in proj:
        rounds = math.ceil(len(task_s) / p["workers"])
        w = int(round(p["wall_s"]))
        print(f"  {p['workers']:5d} {w // 3600:6d}:{w % 3600 // 60:02d}:{w % 60:02d} "
              f"{100 * p['efficiency']:9.1f}% {p['busy_workers']:5d} {rounds:6d}")
    print(f"  (one task alone: {max(task_s) / 60:.2f} min: no N does better; "
          f"{len(task_s)} tasks keep at most {len(task_s)} workers busy)")
    m["projection"] = proj


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", type=int, default=16)
    ap.add_argument("--iterations", type=int, default=50)
    ap.add_argument("--population", type=int, default=20)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--tiny", type=int, default=200, help="tiny tasks for the overhead")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    ap.add_argument("--model-only", default=None, metavar="JSON",
                    help="print the scaling model from the numbers of a previous --json run")
    args = ap.parse_args(argv)
    if args.model_only:
        with open(args.model_only) as f:
            print_model(json.load(f)["model"])
        return 0
    out: dict = dict(cpus=os.cpu_count(), affinity=len(os.sched_getaffinity(0)),
                     numba_threads_serial=numba.get_num_threads())
    print(f"machine: {os.cpu_count()} CPUs, load average {os.getloadavg()}, numba threads "
          f"in this process {numba.get_num_threads()} "
          f"(threading layer {numba.config.THREADING_LAYER})")

    tasks = lle_tasks(args.tasks, args.population, args.iterations)
    warm = lle_tasks(1, 4, 1)
    run_tasks(warm, SerialExecutor(), quiet=True)  # numba cache load outside the clock

    with Phase("serial") as ps:
        serial = run_tasks(tasks, SerialExecutor(), quiet=True)
    s_rate = serial.nfev / ps.wall
    out["serial"] = dict(wall_s=ps.wall, cpu_s=ps.cpu, nfev=serial.nfev, evals_per_s=s_rate,
                         task_mean_s=float(np.mean([r.wall_time for r in serial.results])),
                         load=[ps.load0, ps.load1], steal_pct=ps.steal)

    numba.set_num_threads(1)
    sub = tasks[:4]
    with Phase("serial, 1 numba thread") as p1:
        one = run_tasks(sub, SerialExecutor(), quiet=True)
    numba.set_num_threads(out["numba_threads_serial"])
    out["serial_1thread"] = dict(wall_s=p1.wall, cpu_s=p1.cpu, nfev=one.nfev,
                                 evals_per_s=one.nfev / p1.wall,
                                 task_mean_s=float(np.mean([r.wall_time
                                                            for r in one.results])),
                                 load=[p1.load0, p1.load1], steal_pct=p1.steal)

    t0 = time.monotonic()
    with DaskExecutor(workers=args.workers, dashboard=False) as ex:
        run_tasks(lle_tasks(args.workers * 2, 4, 1), ex, quiet=True)  # warm every worker
        start_s = time.monotonic() - t0
        def cluster_cpu() -> float:  # workers + this process (client and scheduler)
            return time.process_time() + sum(ex.client.run(time.process_time).values())

        def workers_cpu() -> float:
            return sum(ex.client.run(time.process_time).values())

        w0 = workers_cpu()
        with Phase("dask", cpu=cluster_cpu) as pd:
            dask = run_tasks(tasks, ex, quiet=True)
        w_cpu = workers_cpu() - w0
        d_rate = dask.nfev / pd.wall
        same = all(a.outcome() == b.outcome()
                   for a, b in zip(serial.results, dask.results, strict=True))
        out["dask"] = dict(workers=args.workers, start_s=start_s, wall_s=pd.wall, cpu_s=pd.cpu,
                           workers_cpu_s=w_cpu,
                           nfev=dask.nfev, evals_per_s=d_rate,
                           task_mean_s=float(np.mean([r.wall_time for r in dask.results])),
                           identical_to_serial=same, load=[pd.load0, pd.load1],
                           steal_pct=pd.steal, numba_threads=ex.threads_by_host)
        tiny = tiny_tasks(args.tiny)
        run_tasks(tiny_tasks(args.workers * 2), ex, quiet=True)
        with Phase("tiny") as pt:
            tr = run_tasks(tiny, ex, quiet=True)
        compute = sum(r.wall_time for r in tr.results)
        per = (pt.wall * args.workers - compute) / len(tiny)
        out["overhead"] = dict(tasks=len(tiny), wall_s=pt.wall, compute_s=compute,
                               per_task_s=per, tasks_per_s=len(tiny) / pt.wall,
                               load=[pt.load0, pt.load1], steal_pct=pt.steal)
        # Dask alone: a no-op task (abs of an int) through submit + as_completed + result
        from distributed import as_completed

        ex.client.gather(ex.client.map(abs, range(-args.workers * 2, 0), pure=False))
        with Phase("noop") as pn:
            futs = ex.client.map(abs, range(-args.tiny, 0), pure=False)
            for f in as_completed(futs):
                f.result()
        out["overhead"]["noop_per_task_s"] = pn.wall * args.workers / args.tiny
        out["overhead"]["noop_env"] = dict(load=[pn.load0, pn.load1], steal_pct=pn.steal)
    with Phase("tiny serial") as pts:
        run_tasks(tiny, SerialExecutor(), quiet=True)
    out["overhead"]["serial_wall_s"] = pts.wall

    # scaling model inputs: evaluations per task at 40 x 400, time per evaluation at 40
    pop, its = FULL_BUDGET
    nfev = {a: nfev_of(a, pop, its) for a in FULL_ALGORITHMS}
    numba.set_num_threads(1)
    probe = [Task(ProblemSpec("lle", "left_hip", "rmse"), "abbo", 0, 10, pop, metrics=False)]
    with Phase("probe") as pp:
        pr = run_tasks(probe, SerialExecutor(), quiet=True)
    numba.set_num_threads(out["numba_threads_serial"])
    eval_s = pp.cpu / pr.results[0].nfev  # CPU s per evaluation: a dedicated core's wall s
    n_cells = FULL_RUNS * FULL_OBJECTIVES * FULL_JOINTS
    sched_s = 0.001  # scheduler CPU per task: see docs/scaling.md (Dask's own figure)
    out["model"] = dict(nfev_per_task=nfev, eval_s_pop40_1thread=eval_s,
                        tasks=len(FULL_ALGORITHMS) * n_cells,
                        total_nfev=int(sum(nfev[a] for a in nfev) * n_cells),
                        overhead_s=max(per, 0.0), scheduler_s=sched_s,
                        probe_load=[pp.load0, pp.load1], probe_steal_pct=pp.steal)

    s, o1, d, ov = out["serial"], out["serial_1thread"], out["dask"], out["overhead"]
    print(f"\n{args.tasks} tasks, ABBO {args.population} x {args.iterations}, LLE left hip "
          "RMSE step")
    print(f"  {'':34s} {'wall s':>8s} {'evals':>7s} {'evals/s':>9s} {'task s':>8s} "
          f"{'CPU s':>7s} {'evals/CPU-s':>11s}  load, steal")
    print(f"  {'serial (numba ' + str(out['numba_threads_serial']) + ' threads)':34s} "
          f"{s['wall_s']:8.2f} {s['nfev']:7d} {s['evals_per_s']:9.0f} {s['task_mean_s']:8.3f} "
          f"{ps.cpu:7.1f} {s['nfev'] / ps.cpu:11.0f}  {ps.env()}")
    print(f"  {'serial (numba 1 thread), 4 tasks':34s} {o1['wall_s']:8.2f} {o1['nfev']:7d} "
          f"{o1['evals_per_s']:9.0f} {o1['task_mean_s']:8.3f} {p1.cpu:7.1f} "
          f"{o1['nfev'] / p1.cpu:11.0f}  {p1.env()}")
    print(f"  {'dask LocalCluster ' + str(args.workers) + ' workers':34s} {d['wall_s']:8.2f} "
          f"{d['nfev']:7d} {d['evals_per_s']:9.0f} {d['task_mean_s']:8.3f} {pd.cpu:7.1f} "
          f"{d['nfev'] / pd.cpu:11.0f}  {pd.env()}")
    ratio = d["evals_per_s"] / s["evals_per_s"]
    out["ratio"] = ratio
    # what two idle cores would give: each worker then runs at its CPU rate
    d_idle = args.workers * d["nfev"] / pd.cpu
    o_idle = o1["nfev"] / p1.cpu
    out["idle_estimate"] = dict(dask_evals_per_s=d_idle, serial_1thread_evals_per_s=o_idle,
                                ratio=d_idle / o_idle)
    print(f"  ratio dask / serial: {ratio:.2f}x (target >= 1.7x); results identical to "
          f"serial: {d['identical_to_serial']}")
    print(f"  CPU of the dask phase: workers {d['workers_cpu_s']:.1f} s "
          f"({d['nfev'] / d['workers_cpu_s']:.0f} evals per worker CPU-second), client and "
          f"scheduler {d['cpu_s'] - d['workers_cpu_s']:.1f} s")
    print(f"  idle-core estimate from CPU time: dask {args.workers} workers {d_idle:.0f} "
          f"evals/s ({args.workers} x evaluations per worker CPU-second, scheduler and client "
          f"CPU included), serial 1 numba thread {o_idle:.0f} evals/s: {d_idle / o_idle:.2f}x")
    print(f"  numba threading in serial: 1 -> {out['numba_threads_serial']} threads speeds a "
          f"task up {o1['task_mean_s'] / s['task_mean_s']:.2f}x; a task on the cluster takes "
          f"{d['task_mean_s'] / o1['task_mean_s']:.2f}x a 1-thread serial task")
    print(f"  cluster start + warm-up (not in the figures above): {d['start_s']:.1f} s")
    print(f"\ntiny tasks ({ov['tasks']}, RAX-1 j1 20 ms, PSO 2 x 1, "
          f"{1e3 * ov['compute_s'] / ov['tasks']:.1f} ms each): {ov['wall_s']:.2f} s on dask "
          f"({ov['tasks_per_s']:.0f} tasks/s), {ov['serial_wall_s']:.2f} s serial; overhead "
          f"per task {1e3 * ov['per_task_s']:.1f} ms (target <= 50 ms)  {pt.env()}")
    print(f"no-op tasks ({ov['tasks']}, abs(int)): {1e3 * ov['noop_per_task_s']:.1f} ms per "
          f"task per worker (Dask's own round trip)  {pn.env()}")
    m = out["model"]
    print(f"\nfull paper sweep model: {m['tasks']} tasks, {m['total_nfev']:,} evaluations; "
          f"{1e3 * eval_s:.3f} ms per evaluation at population 40 on one thread "
          f"({pp.env()})")
    print("  evaluations per task at 40 x 400: "
          + ", ".join(f"{a} {n}" for a, n in nfev.items()))
    print_model(m)
    if args.json:
        with open(args.json, "w") as f:
            json.dump(out, f, indent=1, default=float)
        print(f"wrote {args.json}")
    return 0 if math.isfinite(ratio) else 1


if __name__ == "__main__":
    raise SystemExit(main())
