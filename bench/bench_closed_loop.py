"""Benchmark: batched closed-loop evaluation of one LLE leg vs solve_ivp one at a time.

Simulation: ``LLELeg()`` (L = 1.372 mH, full physics, RK4 with 4 sub-steps per 1 ms),
both joints under the 2-DOF PID, 0.5 rad hip step with the knee held at 0, 3 s at 1 kHz.

* batched: ``exo_sim.closed_loop.simulate_costs`` (the tuner's path), all threads numba has;
* baseline: the same closed loop one candidate at a time, the plant integrated over every
  1 ms control interval (ZOH) by ``scipy.integrate.solve_ivp`` (RK45, rtol 1e-8, atol 1e-10),
  the PID by ``PIDController``.

Run: ``.venv/bin/python bench/bench_closed_loop.py [n_candidates] [n_baseline]``.
"""

from __future__ import annotations

import sys
import time

import numba
import numpy as np
from scipy.integrate import solve_ivp

from exo_sim.closed_loop import simulate, simulate_costs, stack_gains
from exo_sim.pid import PIDController, PIDGains
from exo_sim.plants import LLELeg

DT = 1e-3
N_STEPS = 3000
HIP = PIDGains.from_filtered(0.633, 3.8251, 6.9418, 38.6768)
KNEE = PIDGains.from_filtered(0.3141, 1.3625, 2.7641, 68.1906)


def candidates(n: int, rng: np.random.Generator) -> np.ndarray:
    """``n`` gain sets: the paper's gains scaled by U(0.5, 2) each, b = c = 1."""
    g = np.repeat(stack_gains([HIP, KNEE]), n, axis=0) * rng.uniform(0.5, 2.0, (n, 2, 6))
    g[..., 3:5] = 1.0
    return g


def reference() -> np.ndarray:
    r = np.zeros((N_STEPS, 2))
    r[:, 0] = 0.5
    return r


def solve_ivp_one(plant: LLELeg, gains: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The same closed loop, one candidate, solve_ivp over each control interval."""
    ctrl = [PIDController(gains[j], DT) for j in range(2)]
    x = plant.initial_state()
    q = np.empty((r.shape[0], 2))
    for k in range(r.shape[0]):
        y = plant.positions(x)
        q[k] = y
        u = plant.saturate_input([ctrl[j].step(r[k, j], y[j]).u for j in range(2)])
        x = solve_ivp(lambda _t, z, u=u: plant.deriv(z, u), (0.0, DT), x, rtol=1e-8,
                      atol=1e-10).y[:, -1]
    return q


def main() -> None:
    n_cand = int(sys.argv[1]) if len(sys.argv) > 1 else 4000
    n_base = int(sys.argv[2]) if len(sys.argv) > 2 else 3
    rng = np.random.default_rng()
    plant = LLELeg()
    r = reference()
    gains = candidates(n_cand, rng)

    simulate_costs(plant, gains[:16], r, DT)  # compile / load the cache
    t0, c0 = time.perf_counter(), time.process_time()
    costs = simulate_costs(plant, gains, r, DT)
    t_batch, cpu_batch = time.perf_counter() - t0, time.process_time() - c0
    rate_batch = n_cand / t_batch

    base = gains[:n_base]
    t0 = time.perf_counter()
    q_ivp = [solve_ivp_one(plant, g, r) for g in base]
    t_base = time.perf_counter() - t0
    rate_base = n_base / t_base

    q_rk4 = simulate(plant, base, r, DT).q
    dq = max(np.abs(q_rk4[c] - q_ivp[c]).max() for c in range(n_base))

    print(f"LLE leg, {N_STEPS} steps at {1 / DT:.0f} Hz, RK4 x{plant.substeps} sub-steps, "
          f"{numba.get_num_threads()} numba threads")
    print(f"batched simulate_costs : {n_cand} gain sets in {t_batch:.2f} s "
          f"= {rate_batch:,.0f} gain sets/s ({costs.unstable.sum()} unstable)")
    print(f"  CPU time {1e3 * cpu_batch / n_cand:.3f} ms per gain set (all threads); on "
          f"{numba.get_num_threads()} otherwise idle cores that is "
          f"{numba.get_num_threads() * n_cand / cpu_batch:,.0f} gain sets/s")
    print(f"solve_ivp, one at a time: {n_base} gain sets in {t_base:.2f} s "
          f"= {rate_base:.3f} gain sets/s")
    print(f"ratio                  : {rate_batch / rate_base:,.0f}x")
    print(f"max |q_RK4 - q_solve_ivp| over the baseline candidates: {dq:.2e} rad")


if __name__ == "__main__":
    main()
