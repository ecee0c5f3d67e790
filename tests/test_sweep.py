"""Sweeps (exo_tuner.sweep): serial == Dask bit for bit, resume, a killed worker, bad files.

Every Dask cluster here is a LocalCluster of worker processes on 127.0.0.1 without a
dashboard, started and closed by the test itself.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from exo_tuner.cli import main
from exo_tuner.sweep import DaskExecutor, SerialExecutor, run_tasks
from exo_tuner.sweep.spec import load_sweep, parse_sweep
from exo_tuner.sweep.store import ResultStore

#: 2 algorithms x 2 seeds x 2 joints, tiny budget.
SMALL = dict(robot="lle", joints=["left_hip", "left_knee"], algorithms=["abbo", "pso"],
             objectives=["rmse"], runs=2, seed=3, budgets=[{"population": 6,
                                                             "iterations": 3}])
EXE = [sys.executable, "-m", "exo_tuner.cli"]


def outcomes(run) -> dict[str, dict]:
    """``{task key: result outcome}`` (everything but wall time and where it ran)."""
    return {r.key: r.outcome() for r in run.results}


@pytest.fixture(scope="module")
def serial_small():
    spec = parse_sweep(SMALL)
    return spec, run_tasks(spec.tasks(), SerialExecutor(), quiet=True)


def test_serial_results_are_complete(serial_small):
    spec, run = serial_small
    assert len(run.results) == 8 and not run.failed
    seeds = sorted({r.task["seed"] for r in run.results})
    assert seeds == [3, 4]
    for r in run.results:  # each run is a real optimisation: a finite best, 3 iterations
        assert np.isfinite(r.cost) and r.history.shape == (3,)
        assert np.all(np.diff(r.history) <= 0)  # best-so-far never gets worse
        assert r.cost == r.history[-1]


def test_serial_and_dask_identical(serial_small):
    spec, serial = serial_small
    with DaskExecutor(workers=2, dashboard=False) as ex:
        dask = run_tasks(spec.tasks(), ex, quiet=True)
        workers = set(ex.client.scheduler_info(n_workers=-1)["workers"])
    assert not dask.failed
    assert all(r.worker in workers for r in dask.results)  # really ran on the cluster
    assert outcomes(dask) == outcomes(serial)
    for a, b in zip(serial.results, dask.results, strict=True):
        assert a.x.tobytes() == b.x.tobytes() and a.history.tobytes() == b.history.tobytes()


def test_compare_cli_dask_equals_serial(tmp_path):
    args = ["compare", "--robot", "rax1", "--joint", "j1", "--algorithms", "abc,pso",
            "--runs", "2", "--iterations", "3", "--population", "6", "--quiet", "--no-plots"]
    assert main([*args, "--executor", "serial", "--out", str(tmp_path / "s")]) == 0
    assert main([*args, "--executor", "dask", "--workers", "2", "--no-dashboard",
                 "--out", str(tmp_path / "d")]) == 0
    s = json.loads((tmp_path / "s" / "compare.json").read_text())
    d = json.loads((tmp_path / "d" / "compare.json").read_text())
    for x in (s, d):
        x["settings"].pop("wall_time")
        x["settings"].pop("executor")
        for a in x["algorithms"]:
            for r in a["runs"]:
                r.pop("wall_time")
    assert s == d


def _write(tmp_path: Path, data: dict, name: str = "sweep.yaml") -> Path:
    p = tmp_path / name
    p.write_text(yaml.safe_dump(data))
    return p


def test_resume_after_kill_runs_only_missing_tasks(tmp_path):
    data = dict(SMALL, runs=4, budgets=[{"population": 6, "iterations": 4}])  # 16 tasks
    sweep = _write(tmp_path, data)
    out = tmp_path / "out"
    cmd = [*EXE, "sweep", str(sweep), "--out", str(out), "--executor", "serial",
           "--no-plots"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 300
        while len(list((out / "tasks").glob("*.json"))) < 2:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "no task finished"
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(30)
    tasks = load_sweep(sweep).tasks()
    finished, _ = ResultStore(out).load(tasks)
    assert 2 <= len(finished) < len(tasks)
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    assert (f"skipped {len(finished)} of {len(tasks)} tasks already finished"
            in again.stderr), again.stderr
    assert f"({len(finished)} skipped: finished earlier, {len(tasks) - len(finished)} run" \
        in again.stdout
    resumed, notes = ResultStore(out).load(tasks)
    assert len(resumed) == len(tasks)
    full = run_tasks(tasks, SerialExecutor(), quiet=True)
    assert {k: r.outcome() for k, r in resumed.items()} == outcomes(full)
    # the results written before the kill were not run again
    for k, r in finished.items():
        assert resumed[k].wall_time == r.wall_time
    summary = (out / "summary.md").read_text()
    assert "16 tasks" in summary and "left_knee" in summary


def test_half_written_result_is_not_a_result(tmp_path, serial_small):
    spec, run = serial_small
    store = ResultStore(tmp_path)
    for r in run.results:
        store.save(r)
    victim = store.path(spec.tasks()[0])
    victim.write_text(victim.read_text()[:200])  # as a non-atomic writer killed midway
    done, notes = store.load(spec.tasks())
    assert len(done) == len(run.results) - 1 and victim.name in notes[0]
    again = run_tasks(spec.tasks(), SerialExecutor(), out_dir=tmp_path, quiet=True)
    assert again.ran == 1 and again.skipped == len(run.results) - 1
    assert outcomes(again) == outcomes(run)


def _executing(dask_worker) -> list:
    return [str(k) for k, ts in dask_worker.state.tasks.items() if ts.state == "executing"]


def test_worker_killed_mid_task_gives_identical_results():
    spec = parse_sweep(dict(SMALL, algorithms=["abbo"], joints=["left_hip"], runs=4,
                            budgets=[{"population": 20, "iterations": 25}]))
    tasks = spec.tasks()
    serial = run_tasks(tasks, SerialExecutor(), quiet=True)
    killed: dict = {}
    with DaskExecutor(workers=2, dashboard=False) as ex:
        client = ex.client

        def killer() -> None:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline and not killed:
                busy = {a: k for a, k in client.run(_executing).items() if k}
                if busy:
                    addr = sorted(busy)[0]
                    pid = client.run(os.getpid, workers=[addr])[addr]
                    killed.update(address=addr, pid=pid, task=busy[addr][0])
                    os.kill(pid, signal.SIGKILL)
                    return
                time.sleep(0.05)

        t = threading.Thread(target=killer, daemon=True)
        t.start()
        dask = run_tasks(tasks, ex, quiet=True)
        t.join(10)
    assert killed, "no task was seen executing"
    assert not dask.failed, [r.error for r in dask.failed]
    assert outcomes(dask) == outcomes(serial)
    key = next(r.key for r in dask.results if killed["task"].startswith(f"exo-task-{r.key}"))
    rerun = next(r for r in dask.results if r.key == key)
    assert rerun.worker != killed["address"]  # the killed task ran again elsewhere


@pytest.mark.parametrize("change, field", [
    (dict(algorithms=["abbo", "simulated_annealing"]), "algorithms[1]"),
    (dict(joints=["left_hip", "j1"]), "joints[1]"),
    (dict(budgets=[{"population": 6, "iterations": -5}]), "budgets[0].iterations"),
    (dict(runs=0), "runs"),
    (dict(budgets=[{"population": 6, "iteration": 5}]), "budgets[0].iteration"),
    (dict(objectives=["mse"]), "objectives[0]"),
])
def test_bad_sweep_file_refused_before_any_task(tmp_path, capsys, change, field):
    sweep = _write(tmp_path, dict(SMALL, **change))
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--executor", "serial"]) == 2
    err = capsys.readouterr().err
    assert f"error: {field} " in err, err
    assert not out.exists()  # nothing started, nothing written


def test_failing_task_reported_others_finish(tmp_path, capsys):
    sweep = _write(tmp_path, dict(SMALL, joints=["left_hip"],
                                  settings={"pso": {"w_max": "fast"}}))
    out = tmp_path / "out"
    assert main(["sweep", str(sweep), "--out", str(out), "--executor", "serial",
                 "--quiet", "--no-plots"]) == 1
    assert "2 tasks failed" in capsys.readouterr().err
    summary = (out / "summary.md").read_text()
    fail = summary[summary.index("## Failures"):]
    assert fail.count("### pso seed") == 2 and "'w_max': 'fast'" in fail
    assert "Traceback (most recent call last)" in fail
    d = json.loads((out / "summary.json").read_text())
    assert len(d["failed"]) == 2
    abbo = d["cells"]["lle_left_hip_rmse_6x3"]["algorithms"]
    assert [a["algorithm"] for a in abbo] == ["abbo"] and len(abbo[0]["runs"]) == 2


def test_progress_lines_and_quiet(serial_small, capsys):
    spec, run = serial_small
    tasks = spec.tasks()[:2]
    run_tasks(tasks, SerialExecutor(), quiet=False)
    err = capsys.readouterr().err
    last = err.strip().splitlines()[-1]
    assert last.startswith("sweep: 2/2 tasks") and "evaluations/s" in last
    assert "ETA 0:00:00" in last
    run_tasks(tasks, SerialExecutor(), quiet=True)
    assert capsys.readouterr().err == ""
