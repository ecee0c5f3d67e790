"""Benchmark: the per-step calls of a PID node's ``ControllerGuard``, before and after.

The node (``exo_ros/nodes/pid_controller.py``) calls ``limit_reference(t, r)`` and
``check_tracking(t, e)`` once per control step. Both are timed here on a 1 kHz sine
reference (rate-limited part of the time, no fault), for

* baseline: ``exo_sim/safety.py`` of a previous commit (default ``a74e81b``, the numpy
  implementation), loaded from ``git show`` into a temporary module;
* new: the working tree's ``exo_sim.safety``.

Both run in the same process, interleaved, best of ``repeat`` runs of ``n`` calls each.
The outputs of both are compared as well (they must be equal bit for bit).

Run: ``.venv/bin/python bench/bench_safety.py [n] [--baseline REV]``.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import exo_sim.safety as new_safety

ROOT = Path(__file__).resolve().parents[1]
BASELINE_REV = "a74e81b"  # last commit with the numpy per-step path


def load_baseline(rev: str) -> ModuleType:
    """``exo_sim/safety.py`` at ``rev`` as a module (``exo_sim_safety_<rev>``)."""
    src = subprocess.run(
        ["git", "show", f"{rev}:exo_sim/safety.py"],
        cwd=ROOT,
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    name = f"exo_sim_safety_{rev}"
    path = Path(tempfile.mkdtemp()) / f"{name}.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location(name, path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses resolve their module by name
    spec.loader.exec_module(mod)
    return mod


def make_guard(mod: ModuleType):
    """A guard as the PID node builds it (RAX-1 j1-like limits, 1 kHz, default tracking)."""
    lim = mod.JointSafetyLimits(
        "j1",
        -0.8727,
        1.5708,
        2.0,
        tracking_threshold=0.5,
        tracking_window=1.0,
        tracking_release=0.25,
    )
    g = mod.ControllerGuard(lim, mod.SafetyConfig.for_rate(1000.0))
    g.limiter.reset([0.0], -0.001)  # what the node does at its first step
    return g


def inputs(n: int) -> tuple[list[float], list[float], list[float]]:
    """Times (s), references (rad; fast enough to be rate-limited at times), errors (rad)."""
    ts = [k * 1e-3 for k in range(n)]
    rs = [0.8 * math.sin(4.0 * t) for t in ts]
    es = [0.3 * math.sin(7.0 * t) for t in ts]
    return ts, rs, es


def time_calls(fn, xs: list[float], ys: list[float]) -> float:
    """µs per call of ``fn(x, y)`` over the pairs."""
    t0 = time.perf_counter()
    for x, y in zip(xs, ys, strict=True):
        fn(x, y)
    return (time.perf_counter() - t0) / len(xs) * 1e6


def outputs(mod: ModuleType, n: int) -> list:
    """Every result of a fresh guard over the inputs (references, then faults)."""
    g = make_guard(mod)
    ts, rs, es = inputs(n)
    out = []
    for t, r, e in zip(ts, rs, es, strict=True):
        p, v, c = g.limit_reference(t, r)
        out.append((struct.pack("<dd", p, v), c, [f.message() for f in g.check_tracking(t, e)]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("n", nargs="?", type=int, default=20000, help="calls per timed run")
    ap.add_argument("--repeat", type=int, default=7, help="timed runs (best is reported)")
    ap.add_argument("--baseline", default=BASELINE_REV, help="git revision of the baseline")
    a = ap.parse_args()
    old_safety = load_baseline(a.baseline)
    ts, rs, es = inputs(a.n)
    best = {}
    for _ in range(a.repeat):
        for label, mod in (("baseline", old_safety), ("new", new_safety)):
            g = make_guard(mod)  # fresh state per run: same sequence of calls every time
            lr = time_calls(g.limit_reference, ts, rs)
            ct = time_calls(g.check_tracking, ts, es)
            b = best.setdefault(label, [math.inf, math.inf])
            b[0], b[1] = min(b[0], lr), min(b[1], ct)
    same = outputs(old_safety, 3000) == outputs(new_safety, 3000)
    print(f"ControllerGuard per-step calls, µs per call (best of {a.repeat} x {a.n})")
    print(f"{'call':<18}{'baseline ' + a.baseline:>18}{'new':>10}{'ratio':>9}")
    for i, call in enumerate(("limit_reference", "check_tracking")):
        old, new = best["baseline"][i], best["new"][i]
        print(f"{call:<18}{old:>18.2f}{new:>10.2f}{old / new:>8.1f}x")
    old, new = sum(best["baseline"]), sum(best["new"])
    print(f"{'both (per step)':<18}{old:>18.2f}{new:>10.2f}{old / new:>8.1f}x")
    print(f"results equal bit for bit over 3000 steps: {same}")
    if not same:
        sys.exit(1)


if __name__ == "__main__":
    main()
