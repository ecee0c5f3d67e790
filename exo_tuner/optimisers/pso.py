"""Particle swarm optimisation with linearly decreasing inertia (Eberhart & Shi).

``000_…`` eqs. 12–13 and Table 3: 20 particles, 150 iterations, ``w`` falls linearly from
0.9 to 0.4, ``c1 = c2 = 2``. The paper gives no velocity limit; a clamp at
``v_max_frac × (high − low)`` per dimension (Eberhart & Shi's usual choice, 0.2) keeps the
swarm from exploding with ``c1 + c2 = 4``. Positions are clipped to the bounds and the
velocity component that hit a bound is zeroed.
"""

from __future__ import annotations

import numpy as np

from .base import (
    BudgetExhausted,
    OptimiseResult,
    Tracker,
    as_bounds,
    as_rng,
    check_float,
    check_int,
    uniform_population,
)


def inertia_schedule(iterations: int, w_max: float = 0.9, w_min: float = 0.4) -> np.ndarray:
    """Inertia weight for each iteration: linear from ``w_max`` to ``w_min``."""
    if iterations == 1:
        return np.array([w_max])
    return w_max - (w_max - w_min) * np.arange(iterations) / (iterations - 1)


def pso(
    objective,
    bounds,
    *,
    iterations: int = 150,
    population: int = 20,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    w_max: float = 0.9,
    w_min: float = 0.4,
    c1: float = 2.0,
    c2: float = 2.0,
    v_max_frac: float = 0.2,
) -> OptimiseResult:
    """Minimise ``objective`` over ``bounds`` with PSO.

    Parameters
    ----------
    objective : callable
        Batched objective, ``(n, D) -> (n,)``.
    bounds : sequence of (low, high)
    iterations, population : int
        Iterations after the initial swarm, and number of particles.
    max_nfev : int, optional
        Evaluation budget.
    rng : None, int or numpy.random.Generator
    callback : callable, optional
        ``callback(IntermediateResult)``; return ``True`` to stop.
    w_max, w_min, c1, c2, v_max_frac : float
        Inertia schedule, acceleration coefficients and velocity clamp.

    Returns
    -------
    OptimiseResult
    """
    lo, hi = as_bounds(bounds)
    iterations = check_int("iterations", iterations, 1)
    n = check_int("population", population, 2)
    w_max = check_float("w_max", w_max, 0.0, 2.0)
    w_min = check_float("w_min", w_min, 0.0, w_max)
    c1 = check_float("c1", c1, 0.0, 10.0)
    c2 = check_float("c2", c2, 0.0, 10.0)
    v_max_frac = check_float("v_max_frac", v_max_frac, 1e-6, 10.0)
    gen = as_rng(rng)
    tr = Tracker(objective, lo, hi, max_nfev, callback, verify)
    settings = dict(
        iterations=iterations,
        population=n,
        w_max=w_max,
        w_min=w_min,
        c1=c1,
        c2=c2,
        v_max_frac=v_max_frac,
    )
    vmax = v_max_frac * (hi - lo)
    ws = inertia_schedule(iterations, w_max, w_min)
    message = "maximum iterations reached"
    try:
        x = uniform_population(gen, n, lo, hi)
        v = gen.uniform(-vmax, vmax, size=x.shape)
        f = tr.evaluate(x)
        pbest, pcost = x.copy(), f.copy()
        for t in range(iterations):
            g = pbest[np.argmin(pcost)]
            r1, r2 = gen.random(x.shape), gen.random(x.shape)
            v = ws[t] * v + c1 * r1 * (pbest - x) + c2 * r2 * (g - x)
            np.clip(v, -vmax, vmax, out=v)
            x = x + v
            hit = (x < lo) | (x > hi)
            np.clip(x, lo, hi, out=x)
            v[hit] = 0.0
            f = tr.evaluate(x)
            better = f < pcost
            pbest[better], pcost[better] = x[better], f[better]
            if tr.end_iteration():
                break
    except BudgetExhausted:
        message = "evaluation budget reached"
    return tr.result("pso", message, settings)
