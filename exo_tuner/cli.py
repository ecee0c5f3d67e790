"""``exo-tune``: offline PID tuning from the command line.

Examples::

    exo-tune run --robot lle --joint left_hip --algorithm abbo --objective rmse --seed 1 \\
        --iterations 400 --population 40 --out out/hip
    exo-tune run --robot rax1 --joint j2 --algorithm abc --objective iae --ms-max 2.0
    exo-tune compare --robot lle --joint left_knee --algorithms abbo,bbo_c,bbo_c_alpha \\
        --runs 10 --out out/knee_cmp
    exo-tune compare --robot lle --joint left_hip --algorithms abbo,pso --runs 10 \\
        --executor dask --workers 2
    exo-tune sweep sweep.yaml --out out/sweep --executor dask --scheduler tcp://10.0.0.5:8786
    exo-tune zn --robot rax1 --joint j1

``run`` writes ``result.json``, ``gains.yaml`` (ROS 2 parameters for ``pid_<joint>``),
``convergence.png`` and ``response.png`` into ``--out``; ``compare`` writes
``compare.json``, ``convergence.png`` and ``response.png``; ``sweep`` writes a JSON per task
under ``tasks/``, ``summary.md``, ``summary.csv``, ``anova.csv``, ``summary.json`` and
``convergence/*.png`` (run it again with the same ``--out`` to run only the missing tasks);
``zn`` writes ``zn.json`` (and ``gains.yaml`` when Ku exists). Progress goes to stderr.
Bad options exit with status 2 and a message naming the option.

Executors (``compare``, ``sweep``): ``serial`` runs every task in this process; ``dask`` on a
Dask.distributed LocalCluster (one single-threaded worker process per core, on 127.0.0.1)
or, with ``--scheduler tcp://host:port``, on a running cluster; ``auto`` (default) is
``dask`` from 8 tasks on a machine with more than one core, else ``serial``. Results do not
depend on the executor (every task has its own seed).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import cast

import numpy as np

from exo_sim.errors import ConfigError

from .api import ALGORITHM_NAMES
from .problems import OBJECTIVES, REFERENCES, ROBOTS


class _Progress:
    """Throttled progress line on stderr."""

    def __init__(self, label: str, total: int | None, quiet: bool, every: float = 0.5):
        self.label, self.total, self.quiet, self.every = label, total, quiet, every
        self.last = 0.0

    def __call__(self, info) -> None:
        if self.quiet:
            return
        now = time.perf_counter()
        done = self.total is not None and info.iteration >= self.total
        if now - self.last < self.every and not done:
            return
        self.last = now
        tot = f"/{self.total}" if self.total else ""
        sys.stderr.write(
            f"\r{self.label} iteration {info.iteration}{tot}  best {info.cost:.6g}"
            f"  nfev {info.nfev}  {info.elapsed:.1f}s"
        )
        if done:
            sys.stderr.write("\n")
        sys.stderr.flush()


def _positive_int(s: str) -> int:
    try:
        v = int(s)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{s!r} is not an integer") from exc
    if v < 1:
        raise argparse.ArgumentTypeError(f"{v} is outside the allowed range [1, inf)")
    return v


def _seed(s: str) -> int:
    try:
        v = int(s)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"{s!r} is not an integer") from exc
    if v < 0:
        raise argparse.ArgumentTypeError(f"{v} is outside the allowed range [0, inf)")
    return v


def _problem_args(p: argparse.ArgumentParser, objective: bool = True) -> None:
    p.add_argument("--robot", required=True, choices=ROBOTS)
    p.add_argument(
        "--joint",
        required=True,
        help="j1, j2 (rax1); left_hip, left_knee, right_hip, right_knee (lle)",
    )
    if objective:
        p.add_argument("--objective", default="iae", choices=OBJECTIVES)
        p.add_argument(
            "--reference",
            default="step",
            choices=REFERENCES,
            help="gait_data (LLE): measured gait from --gait-file",
        )
        p.add_argument(
            "--gait-file",
            default=None,
            help="gait_data: .gcd (Vicon normal data) or .csv of hip and knee "
            "flexion over the cycle; 'normal' = gaitutils' normal data",
        )
        p.add_argument(
            "--stride-time", type=float, default=2.0, help="gait_data: stride period, s (default 2)"
        )
        p.add_argument(
            "--ms-max",
            type=float,
            default=None,
            help="constraint Ms <= MS_MAX on the linearised loop",
        )
    p.add_argument("--model", default=None, help="rax1: linear (default) or nonlinear")
    p.add_argument("--inductance", default="mH", choices=("mH", "H"), help="LLE armature")
    p.add_argument("--t-final", type=float, default=None, help="simulated time per run, s")
    p.add_argument("--dt", type=float, default=1e-3, help="control period, s")
    p.add_argument("--out", type=Path, default=Path("exo_tune_out"), help="output directory")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")
    p.add_argument("--no-plots", action="store_true")


def _executor_args(p: argparse.ArgumentParser) -> None:
    from .sweep.executors import AUTO_DASK_MIN_TASKS

    p.add_argument(
        "--executor",
        default="auto",
        choices=("auto", "serial", "dask"),
        help="where the tasks run: serial (this process), dask (a LocalCluster, or "
        f"--scheduler); auto: dask from {AUTO_DASK_MIN_TASKS} tasks on a "
        "multi-core machine (default)",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDR",
        help="Dask scheduler address of a running cluster, tcp://host:port "
        "(implies --executor dask)",
    )
    p.add_argument(
        "--workers",
        type=_positive_int,
        default=None,
        metavar="N",
        help="LocalCluster worker processes (default: one per core)",
    )
    p.add_argument(
        "--no-dashboard", action="store_true", help="LocalCluster without the Dask dashboard"
    )


def _make_executor(args, n_tasks: int):
    from .sweep.executors import make_executor

    name = args.executor
    if args.scheduler and name == "auto":
        name = "dask"
    return make_executor(
        name,
        workers=args.workers,
        scheduler=args.scheduler,
        n_tasks=n_tasks,
        dashboard=not args.no_dashboard,
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``exo-tune`` argument parser."""
    ap = argparse.ArgumentParser(prog="exo-tune", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="tune one joint with one algorithm")
    _problem_args(run)
    run.add_argument("--algorithm", default="abbo", choices=ALGORITHM_NAMES)
    run.add_argument("--seed", type=_seed, default=0)
    run.add_argument("--iterations", type=_positive_int, default=None)
    run.add_argument("--population", type=_positive_int, default=None)
    run.add_argument("--max-nfev", type=_positive_int, default=None)
    cmp_ = sub.add_parser("compare", help="N runs of several algorithms, statistics")
    _problem_args(cmp_)
    cmp_.add_argument(
        "--algorithms",
        default="abbo,bbo_c,bbo_c_alpha",
        help=f"comma-separated, from {', '.join(ALGORITHM_NAMES)}",
    )
    cmp_.add_argument("--algorithm", dest="algorithms", help="alias of --algorithms")
    cmp_.add_argument("--runs", type=_positive_int, default=10)
    cmp_.add_argument("--seed", type=_seed, default=0)
    cmp_.add_argument("--iterations", type=_positive_int, default=None)
    cmp_.add_argument("--population", type=_positive_int, default=None)
    _executor_args(cmp_)
    sw = sub.add_parser(
        "sweep",
        help="a sweep file: algorithms x objectives x joints x runs "
        "x budgets, resumable, serial or on Dask",
        description="Run every task of SWEEP (a YAML file: robot, joints, "
        "algorithms, objectives, reference, runs, seed, budgets; see "
        "docs/tuning.md) and write one results folder. Run it again with the "
        "same --out to run only the tasks not finished yet.",
    )
    sw.add_argument("sweep_file", type=Path, metavar="SWEEP", help="sweep YAML file")
    sw.add_argument(
        "--out", type=Path, default=None, help="results folder (default: <SWEEP name>_results)"
    )
    sw.add_argument("--quiet", action="store_true", help="no progress on stderr (CI)")
    sw.add_argument("--no-plots", action="store_true")
    _executor_args(sw)
    zn = sub.add_parser("zn", help="Ziegler-Nichols: Ku, Tu by simulation, classic gains")
    _problem_args(zn, objective=False)
    zn.add_argument("--k-min", type=float, default=1e-3)
    zn.add_argument("--k-max", type=float, default=1e4)
    zn.add_argument("--step", type=float, default=0.01, help="P-control step size, rad")
    return ap


def _make_problem(args):
    from .problems import make_problem

    kw = dict(model=args.model, dt=args.dt, t_final=args.t_final, inductance=args.inductance)
    if hasattr(args, "objective"):
        kw.update(reference=args.reference, ms_max=args.ms_max)
        if args.reference == "gait_data":
            if not args.gait_file:
                raise ConfigError(
                    "--gait-file",
                    "is required with --reference gait_data (a .gcd or .csv file, or 'normal')",
                )
            kw.update(gait_file=args.gait_file, stride_time=args.stride_time)
        return make_problem(args.robot, args.joint, args.objective, **kw)
    return make_problem(args.robot, args.joint, "iae", **kw)


def _cmd_run(args) -> int:
    from . import io, plots
    from .api import tune

    prob = _make_problem(args)
    prog = _Progress(f"{args.algorithm} {prob.joint}", args.iterations, args.quiet)
    res = tune(
        prob,
        args.algorithm,
        iterations=args.iterations,
        population=args.population,
        seed=args.seed,
        max_nfev=args.max_nfev,
        callback=prog,
    )
    if not args.quiet:
        sys.stderr.write("\n")
    out = args.out
    metrics = prob.metrics(res.x) if res.success else {}
    io.write_json(
        out / "result.json",
        dict(
            problem=prob.describe(),
            algorithm=args.algorithm,
            seed=args.seed,
            result=res,
            metrics=metrics,
        ),
    )
    if res.success:
        io.write_ros_params(out / "gains.yaml", {prob.joint: res.gains})
    if not args.no_plots and res.success:
        plots.plot_convergence(
            {args.algorithm: res.history},
            out / "convergence.png",
            title=f"{prob.robot} {prob.joint} {prob.objective_name}",
        )
        plots.plot_response(
            prob,
            {args.algorithm: res.x},
            out / "response.png",
            title=f"{prob.robot} {prob.joint}, tuned by {args.algorithm}",
        )
    print(
        f"{args.algorithm}: cost {res.cost:.6g} ({prob.objective_name}) after {res.nit} "
        f"iterations, {res.nfev} evaluations, {res.wall_time:.2f} s"
    )
    if not res.success:
        print("no stable candidate found; no gains written", file=sys.stderr)
        return 1
    print(
        "x = ["
        + ", ".join(f"{n}={v:.6g}" for n, v in zip(prob.variables, res.x, strict=True))
        + "]"
    )
    gains = cast(np.ndarray, res.gains)  # tune() sets them
    print("gains [kp, ki, kd, b, c, n] = " + np.array2string(gains, precision=6))
    print(f"wrote {out / 'result.json'}, {out / 'gains.yaml'}")
    return 0


def _cmd_compare(args) -> int:
    from . import io, plots
    from .compare import compare, format_table

    prob = _make_problem(args)
    algos = [a.strip() for a in args.algorithms.split(",") if a.strip()]
    bars = {}

    def progress(algo, run, info):
        key = (algo, run)
        if key not in bars:
            bars[key] = _Progress(f"{algo} run {run + 1}/{args.runs}", args.iterations, args.quiet)
        bars[key](info)

    with _make_executor(args, len(algos) * args.runs) as executor:
        res = compare(
            prob,
            algos,
            runs=args.runs,
            seed=args.seed,
            iterations=args.iterations,
            population=args.population,
            progress=progress,
            executor=executor,
            quiet=args.quiet,
        )
    if not args.quiet and executor.name == "serial":
        sys.stderr.write("\n")
    out = args.out
    io.write_json(out / "compare.json", res)
    if not args.no_plots:
        plots.plot_convergence(
            {s.algorithm: [r.history for r in s.runs] for s in res.algorithms},
            out / "convergence.png",
            title=f"{prob.robot} {prob.joint} {prob.objective_name}, {args.runs} runs",
        )
        best = {
            s.algorithm: min(s.runs, key=lambda r: r.cost).x
            for s in res.algorithms
            if np.isfinite(min(r.cost for r in s.runs))
        }
        if best:
            plots.plot_response(
                prob,
                best,
                out / "response.png",
                title=f"{prob.robot} {prob.joint}: best run of each",
            )
    print(format_table(res))
    print(f"wrote {out / 'compare.json'}")
    return 0


def _cmd_sweep(args) -> int:
    from .sweep.report import write_report
    from .sweep.runner import run_tasks
    from .sweep.spec import load_sweep
    from .sweep.store import write_json_atomic

    spec = load_sweep(args.sweep_file)  # every field checked before any task starts
    tasks = spec.tasks()
    out = args.out or Path(f"{args.sweep_file.stem}_results")
    out.mkdir(parents=True, exist_ok=True)
    write_json_atomic(out / "sweep.json", dict(file=str(args.sweep_file), sweep=spec.as_dict()))
    executor = _make_executor(args, len(tasks))
    try:
        with executor:
            run = run_tasks(tasks, executor, out_dir=out, quiet=args.quiet)
    except KeyboardInterrupt:
        from .sweep.store import ResultStore

        n = len(ResultStore(out).load(tasks)[0])
        print(
            f"exo-tune sweep: interrupted; {n} of {len(tasks)} tasks finished are kept in "
            f"{out / 'tasks'}: run the same command again to run the rest",
            file=sys.stderr,
        )
        return 130
    write_report(spec, run, out, plots=not args.no_plots)
    print(
        f"{len(tasks)} tasks ({run.skipped} skipped: finished earlier, {run.ran} run on "
        f"{run.executor}), {len(run.failed)} failed, {run.nfev:,} evaluations in "
        f"{run.wall_time:.1f} s"
    )
    print(f"wrote {out / 'summary.md'}, summary.csv, anova.csv, summary.json, convergence/, tasks/")
    if run.failed:
        print(
            f"{len(run.failed)} tasks failed: settings and tracebacks in {out / 'summary.md'}",
            file=sys.stderr,
        )
        return 1
    return 0


def _cmd_zn(args) -> int:
    from . import io
    from .zn import ziegler_nichols

    prob = _make_problem(args)
    t_final = 60.0 if args.t_final is None else args.t_final
    res = ziegler_nichols(
        prob.plant,
        prob.joint,
        dt=args.dt,
        t_final=t_final,
        step=args.step,
        hold_gains=prob.hold_gains,
        n_filter=prob.n_filter or 100.0,
        k_min=args.k_min,
        k_max=args.k_max,
    )
    io.write_json(
        args.out / "zn.json", dict(problem=prob.describe(), ultimate=res.ultimate, gains=res.gains)
    )
    u = res.ultimate
    if not u.exists:
        print(f"{prob.robot} {prob.joint}: {u.message}; no Ziegler-Nichols gains")
        return 1
    print(f"{prob.robot} {prob.joint}: Ku = {u.ku:.6g}, Tu = {u.tu:.6g} s")
    gains = cast(np.ndarray, res.gains)  # set when Ku exists
    print("ZN gains [kp, ki, kd, b, c, n] = " + np.array2string(gains, precision=6))
    try:
        io.write_ros_params(args.out / "gains.yaml", {prob.joint: res.gains})
    except ConfigError as exc:
        print(f"not written as ROS parameters: {exc}", file=sys.stderr)
        return 1
    return 0


def main(argv=None) -> int:
    """Entry point of ``exo-tune``; returns the exit status."""
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        if getattr(args, "t_final", None) is not None and not args.t_final > 0:
            raise ConfigError(
                "--t-final", f"= {args.t_final} is outside the allowed range (0, 600]"
            )
        return {"run": _cmd_run, "compare": _cmd_compare, "sweep": _cmd_sweep, "zn": _cmd_zn}[
            args.command
        ](args)
    except ConfigError as exc:
        print(f"exo-tune {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
