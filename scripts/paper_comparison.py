"""Generate ``docs/paper-comparison.md``: the papers' tables beside ours, on our models.

One command regenerates the page, its raw numbers (``docs/paper-comparison.json``) and its
figures (``docs/figures/pc_*.png``)::

    .venv/bin/python scripts/paper_comparison.py            # published settings
    .venv/bin/python scripts/paper_comparison.py --quick    # tiny budgets, smoke test
    .venv/bin/python scripts/paper_comparison.py --render-only   # page + figures from the JSON
    .venv/bin/python scripts/paper_comparison.py --executor dask --workers 2   # on Dask
    .venv/bin/python scripts/paper_comparison.py --executor dask --scheduler tcp://host:8786

Every tuning run (RAX-1 tables, LLE Tables 5 and 7) is an independent task with its own seed
(:mod:`exo_tuner.sweep`), so ``--executor dask`` gives the same numbers as the default
``serial``, only sooner; the evaluations of the tuned gains run in this process.

Everything is computed with the project's APIs (``exo_tuner.sweep`` tasks, ``make_problem``,
``exo_tuner.compare.compare``, ``exo_tuner.zn.ziegler_nichols``, the metrics of
``TuningProblem.metrics``); the published numbers come from ``scripts/_paper_tables.py``.

* RAX-1 (``000_…``): PSO-PID and ABC-PID under ISE, IAE, ITSE, ITAE per joint (Tables 6–8),
  the paper's own gains (ZN included) on our eq. 9 model, our Ziegler-Nichols search.
* LLE (``001_…``): GA, PSO, ABBO step metrics (Table 5), BBO-C, BBO-C-α, ABBO over N runs on
  the gait with the ANOVA p-value (Table 7), 80 % convergence iterations, the Table 8 gains on
  both inductance readings beside our ABBO gains.

The parts, one job each, are in ``scripts/comparison/``: ``experiments`` (the tuning runs and
evaluations), ``figures`` (the PNGs), ``page`` (the page, rendered from the template
``page.md``) and ``common`` (settings of the study, progress lines, table cells). This file is
the command line.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from comparison import common  # noqa: E402
from comparison.common import LLE_JOINTS, TABLE7_ALGOS, P, _sd, fmt, jsonable, log  # noqa: E402
from comparison.experiments import run_rax1, run_table5, run_table7, run_table8  # noqa: E402
from comparison.figures import make_figures  # noqa: E402
from comparison.page import render  # noqa: E402

from exo_tuner.problems import make_problem  # noqa: E402
from exo_tuner.sweep import make_executor  # noqa: E402

__all__ = ["_sd", "fmt", "main", "parse_args", "render"]


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options (defaults: the papers' published settings)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true",
                    help="tiny budgets (smoke test); writes to build/paper-comparison-quick "
                         "unless --out-dir is given")
    ap.add_argument("--render-only", action="store_true",
                    help="re-render the page and figures from the JSON of a previous run")
    ap.add_argument("--out-dir", type=Path, default=None, help="default: docs/")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--runs", type=int, default=10, help="Table 7 runs per algorithm")
    ap.add_argument("--lle-iterations", type=int, default=400)
    ap.add_argument("--lle-population", type=int, default=40)
    ap.add_argument("--table5-iterations", type=int, default=None,
                    help="LLE Table 5 iterations (default: --lle-iterations)")
    ap.add_argument("--rax-iterations", type=int, default=150)
    ap.add_argument("--rax-population", type=int, default=20)
    ap.add_argument("--zn-t-final", type=float, default=60.0)
    ap.add_argument("--table7-algorithms", default=",".join(TABLE7_ALGOS))
    ap.add_argument("--skip", default="", help="comma list of sections to skip: "
                    "rax1,table5,table7,table8")
    ap.add_argument("--reduction-reason", default="",
                    help="sentence for the page explaining a reduced budget")
    ap.add_argument("--executor", default="serial", choices=("serial", "dask"),
                    help="where the tuning runs execute: serial (this process, default) or "
                    "dask (a LocalCluster, one worker per core, or --scheduler); the numbers "
                    "are the same")
    ap.add_argument("--scheduler", default=None, metavar="ADDR",
                    help="Dask scheduler of a running cluster, tcp://host:port (implies "
                    "--executor dask)")
    ap.add_argument("--workers", type=int, default=None, metavar="N",
                    help="LocalCluster worker processes (default: one per core)")
    a = ap.parse_args(argv)
    if a.scheduler:
        a.executor = "dask"
    if a.quick:
        a.runs, a.lle_iterations, a.lle_population = 2, 2, 6
        a.rax_iterations, a.rax_population, a.zn_t_final = 2, 4, 2.0
        a.table5_iterations = 2
    if a.table5_iterations is None:
        a.table5_iterations = a.lle_iterations
    if a.out_dir is None:
        a.out_dir = ROOT / ("build/paper-comparison-quick" if a.quick else "docs")
    a.table7_algorithms = tuple(s for s in a.table7_algorithms.split(",") if s)
    a.skip = {s for s in a.skip.split(",") if s}
    return a


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison (or re-render it) and write the page, JSON and figures."""
    cfg = parse_args(argv)
    out: Path = cfg.out_dir
    out.mkdir(parents=True, exist_ok=True)
    jpath, mpath = out / "paper-comparison.json", out / "paper-comparison.md"
    if cfg.render_only:
        data = json.loads(jpath.read_text())
    else:
        args = list(sys.argv[1:] if argv is None else argv)
        cmd = shlex.join([".venv/bin/python", "scripts/paper_comparison.py", *args])
        data: dict = dict(
            generated=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            settings=dict(command=cmd, quick=cfg.quick, seed=cfg.seed, runs=cfg.runs,
                          lle_iterations=cfg.lle_iterations,
                          lle_population=cfg.lle_population,
                          table5_iterations=cfg.table5_iterations,
                          rax_iterations=cfg.rax_iterations,
                          rax_population=cfg.rax_population, zn_t_final=cfg.zn_t_final,
                          table7_algorithms=list(cfg.table7_algorithms),
                          reduction_reason=cfg.reduction_reason),
            paper=dict(rax1_table8={j: {f"{c}/{o}": v for (c, o), v in d.items()}
                                    for j, d in P.RAX1_TABLE8.items()},
                       lle_table5=P.LLE_TABLE5, lle_table7=P.LLE_TABLE7,
                       lle_conv80=P.LLE_CONV80, lle_table8=P.LLE_TABLE8,
                       lle_table9=P.LLE_TABLE9, notes=list(P.NOTES)))
        data["source"] = _source_state()
        data["lle_step"] = {j: make_problem("lle", f"left_{j}", "rmse").settings.get("step")
                            for j in LLE_JOINTS}
        if data["source"].get("dirty"):
            log("note: uncommitted changes in " + ", ".join(data["source"]["dirty"])
                + " (recorded in the JSON)")
        log("warming up the kernels (numba compile or cache load)")
        make_problem("lle", "left_hip", "rmse").objective(np.array([P.LLE_TABLE8["hip"]]))
        steps: list[tuple[str, Callable[[], dict]]] = [
            ("rax1", lambda: run_rax1(cfg)),
            ("lle_table5", lambda: run_table5(cfg)),
            ("lle_table7", lambda: run_table7(cfg)),
            ("lle_table8", lambda: run_table8(data.get("lle_table5", {}),
                                              data.get("lle_table7", {}))),
        ]
        skip_map = {"rax1": "rax1", "lle_table5": "table5", "lle_table7": "table7",
                    "lle_table8": "table8"}
        with make_executor(cfg.executor, workers=cfg.workers,
                           scheduler=cfg.scheduler) as cfg.executor_obj:
            for key, fn in steps:
                if skip_map[key] in cfg.skip:
                    continue
                log(f"--- {key}")
                data[key] = jsonable(fn())
        data["nfev"] = _count_nfev(data)
        data["wall_time"] = time.perf_counter() - common._T0
        text = json.dumps(jsonable(data), indent=1, allow_nan=False)
        jpath.write_text(text + "\n")
        data = json.loads(text)        # the page is rendered from exactly what the JSON holds
        log(f"wrote {jpath}")
    log("figures")
    figs = make_figures(data, out / "figures")
    mpath.write_text(render(data, figs))
    log(f"wrote {mpath} and {len(figs)} figures in {out / 'figures'}")
    return 0


def _source_state() -> dict:
    """Commit of the code that produced the numbers, and the uncommitted files under the
    packages and scripts the numbers depend on (empty when the tree is clean)."""
    import subprocess

    def git(*a: str) -> str:
        try:
            return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True,
                                  timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            return ""

    status = git("status", "--porcelain", "--", "exo_sim", "exo_tuner", "scripts")
    return dict(commit=git("rev-parse", "HEAD").strip() or None,
                dirty=sorted({ln[3:] for ln in status.splitlines() if ln[3:]}))


def _count_nfev(data: dict) -> dict[str, int]:
    """Objective evaluations spent per section."""
    n: dict[str, int] = {}
    if "rax1" in data:
        n["RAX-1"] = sum(v["nfev"] for j in data["rax1"].values() for v in j["ours"].values())
    if "lle_table5" in data:
        n["LLE Table 5"] = sum(v["nfev"] for j in data["lle_table5"].values()
                               for v in j.values())
    if "lle_table7" in data:
        n["LLE Table 7"] = sum(r["nfev"] for j in data["lle_table7"].values()
                               for a in j["algorithms"].values() for r in a["runs"])
    return n


if __name__ == "__main__":
    raise SystemExit(main())
