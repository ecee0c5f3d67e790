"""Benchmark of the offline tuner (issue 3).

ABBO, 40 habitats × 400 iterations (``001_…`` Table 4), RMSE of a 0.5 rad, 3 s, 1 kHz step of
the LLE left hip (nonlinear leg, knee held by its Table 8 gains). Prints, from the same
run:

* wall time, evaluations and evaluations per second of the tuner (batched, cost-only
  closed loop of ``exo_sim.closed_loop.simulate_costs``);
* peak memory (``resource.getrusage`` max RSS of the process, and the ``tracemalloc`` peak of
  Python-level allocations during the run);
* the evaluations per second of a straightforward objective that simulates each candidate
  with ``scipy.integrate.solve_ivp`` (continuous PID as extra ODE states, the same plant
  derivative, RK45, output sampled at 1 kHz), measured on a subset of candidates;
* their ratio.

Targets: wall <= 15 s, peak memory < 500 MB, ratio >= 30.
Usage: ``python bench/bench_tuner.py [--iterations 400] [--population 40] [--subset 8]``.
"""

from __future__ import annotations

import argparse
import os
import resource
import time
import tracemalloc

import numpy as np
from scipy.integrate import solve_ivp

import exo_tuner
from exo_tuner.problems import make_problem


def solve_ivp_rmse(problem, x) -> float:
    """Straightforward objective: one solve_ivp over the whole run for one candidate.

    Continuous 2-DOF PID per joint, ``u = sat(Kp (b r − y) + z_i + Kd N (c r − y) − N z_d)``
    with ``ż_i = Ki (r − y)`` and ``ż_d = N ((c r − y) − z_d)``; constant step reference.
    """
    plant = problem.plant
    G = problem.gains_batch(np.atleast_2d(x))[0]
    r = problem.r[-1]
    umax = plant.u_max
    ns = plant.n_states
    nj = plant.n_joints
    qi = plant.q_index

    def rhs(t, s):
        xs = s[:ns]
        zi = s[ns:ns + nj]
        zd = s[ns + nj:]
        y = xs[qi]
        kp, ki, kd, b, c, n = G.T
        ed = c * r - y
        u = kp * (b * r - y) + zi + kd * n * (ed - zd)
        u = np.clip(u, -umax, umax)
        return np.concatenate([plant.deriv(xs, u), ki * (r - y), n * (ed - zd)])

    s0 = np.concatenate([problem.x0, np.zeros(nj), -problem.plant.positions(problem.x0)])
    t = problem.t
    sol = solve_ivp(rhs, (0.0, t[-1]), s0, t_eval=t, rtol=1e-6, atol=1e-8)
    if not sol.success:
        return float("inf")
    e = problem.r[:, problem.joint_index] - sol.y[qi[problem.joint_index]]
    return float(np.sqrt(np.mean(e**2)))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--iterations", type=int, default=400)
    ap.add_argument("--population", type=int, default=40)
    ap.add_argument("--subset", type=int, default=6, help="candidates for the solve_ivp rate")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    prob = make_problem("lle", "left_hip", "rmse", reference="step", t_final=3.0, dt=1e-3)
    # warm-up: compile / load the numba kernels outside the timed region
    t = time.perf_counter()
    prob.objective(np.array([[0.633, 3.8251, 6.9418, 38.6768]]))
    print(f"kernel warm-up (compile or cache load): {time.perf_counter() - t:.2f} s")

    tracemalloc.start()
    t0 = time.perf_counter()
    c0 = time.process_time()
    res = exo_tuner.tune(prob, "abbo", iterations=args.iterations,
                         population=args.population, seed=args.seed)
    wall = time.perf_counter() - t0
    cpu = time.process_time() - c0
    _, py_peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    rate = res.nfev / wall
    print(f"ABBO {args.population}x{args.iterations}: {res.nfev} evaluations "
          f"(elites are not re-evaluated) in {wall:.2f} s -> {rate:.0f} evals/s")
    print(f"  16,000 evaluations at this rate: {16000 / rate:.2f} s (target <= 15 s)")
    print(f"  CPU time {cpu:.2f} s (all threads) -> {res.nfev / cpu:.0f} evals per CPU-second; "
          f"on an idle 2-core machine about {cpu / 2:.2f} s wall "
          f"(load average now {os.getloadavg()[0]:.1f})")
    print(f"  best RMSE {res.cost:.6g} rad, x = {np.array2string(res.x, precision=4)}")
    print(f"  peak memory: max RSS {rss_mb:.0f} MB, tracemalloc peak {py_peak / 2**20:.1f} MB "
          "(target < 500 MB)")

    rng = np.random.default_rng(args.seed)
    lo, hi = prob.bounds.T
    sub = np.vstack([res.x, lo + rng.random((args.subset - 1, lo.size)) * (hi - lo)])
    t = time.perf_counter()
    c0 = time.process_time()
    base = np.array([solve_ivp_rmse(prob, x) for x in sub])
    t_base = time.perf_counter() - t
    cpu_base = time.process_time() - c0
    base_rate = sub.shape[0] / t_base
    ours = prob.objective(sub)
    ok = np.isfinite(base) & np.isfinite(ours)
    rel = np.abs(base[ok] - ours[ok]) / np.abs(base[ok])
    print(f"baseline solve_ivp per candidate: {sub.shape[0]} candidates in {t_base:.2f} s -> "
          f"{base_rate:.2f} evals/s")
    print(f"  RMSE agreement with the discrete loop: median relative difference "
          f"{np.median(rel) if rel.size else float('nan'):.3g}")
    ratio = rate / base_rate
    print(f"  CPU time {cpu_base:.2f} s -> {sub.shape[0] / cpu_base:.2f} evals per CPU-second")
    print(f"ratio (ours / baseline): {ratio:.0f}x wall, "
          f"{(res.nfev / cpu) / (sub.shape[0] / cpu_base):.0f}x per CPU-second (target >= 30x)")
    verdict = wall * 16000 / res.nfev <= 15.0 and rss_mb < 500 and ratio >= 30
    print("PASS" if verdict else "FAIL (see figures above; machine load matters)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
