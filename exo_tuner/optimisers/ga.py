"""Real-coded genetic algorithm, the ``001_…`` Table 4 baseline.

The paper gives only population 40, 400 iterations, crossover probability 0.1 and mutation
probability 0.1. The rest is the common real-coded GA (close to MATLAB's ``ga``):

* ``n_elite`` best individuals (default 2, 5 % of 40) pass unchanged;
* parents by binary tournament;
* with probability ``crossover_prob`` a pair is recombined by BLX-0.5, otherwise the
  children are copies of the parents;
* each gene mutates with probability ``mutation_prob`` by a Gaussian step of standard
  deviation ``sigma × (high − low)``, shrinking linearly to 10 % of that over the run;
* children are clipped to the bounds.
"""

from __future__ import annotations

import numpy as np

from exo_sim.errors import ConfigError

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
from .bbo import blx


def ga(
    objective,
    bounds,
    *,
    iterations: int = 400,
    population: int = 40,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    crossover_prob: float = 0.1,
    mutation_prob: float = 0.1,
    n_elite: int = 2,
    sigma: float = 0.1,
    tournament: int = 2,
) -> OptimiseResult:
    """Minimise ``objective`` over ``bounds`` with a real-coded GA.

    Parameters
    ----------
    objective : callable
        Batched objective, ``(n, D) -> (n,)``.
    bounds : sequence of (low, high)
    iterations, population : int
    max_nfev : int, optional
    rng : None, int or numpy.random.Generator
    callback : callable, optional
    crossover_prob, mutation_prob : float
        Table 4: 0.1 and 0.1.
    n_elite : int
        Individuals copied unchanged into the next generation.
    sigma : float
        Initial mutation step as a fraction of each bound's width.
    tournament : int
        Tournament size.

    Returns
    -------
    OptimiseResult
    """
    lo, hi = as_bounds(bounds)
    iterations = check_int("iterations", iterations, 1)
    n = check_int("population", population, 2)
    crossover_prob = check_float("crossover_prob", crossover_prob, 0.0, 1.0)
    mutation_prob = check_float("mutation_prob", mutation_prob, 0.0, 1.0)
    sigma = check_float("sigma", sigma, 0.0, 10.0)
    n_elite = check_int("n_elite", n_elite, 0, n - 1)
    tournament = check_int("tournament", tournament, 1, n)
    if n - n_elite < 1:
        raise ConfigError("n_elite", f"= {n_elite} leaves no child (population {n})")
    gen = as_rng(rng)
    tr = Tracker(objective, lo, hi, max_nfev, callback, verify)
    settings = dict(
        iterations=iterations,
        population=n,
        crossover_prob=crossover_prob,
        mutation_prob=mutation_prob,
        n_elite=n_elite,
        sigma=sigma,
        tournament=tournament,
    )
    d = lo.size
    m = n - n_elite
    message = "maximum iterations reached"
    try:
        x = uniform_population(gen, n, lo, hi)
        f = tr.evaluate(x)
        for t in range(iterations):
            order = np.argsort(f, kind="stable")
            x, f = x[order], f[order]
            m2 = m + (m % 2)
            cand = gen.integers(0, n, size=(m2, tournament))
            parents = x[cand[np.arange(m2), np.argmin(f[cand], axis=1)]]
            p1, p2 = parents[0::2], parents[1::2]
            cross = gen.random(m2 // 2) < crossover_prob
            c1 = np.where(cross[:, None], blx(gen, p1, p2, 0.5), p1)
            c2 = np.where(cross[:, None], blx(gen, p1, p2, 0.5), p2)
            kids = np.concatenate([c1, c2])[:m]
            scale = sigma * (hi - lo) * (1.0 - 0.9 * t / max(iterations - 1, 1))
            mut = gen.random((m, d)) < mutation_prob
            kids = np.where(mut, kids + gen.standard_normal((m, d)) * scale, kids)
            np.clip(kids, lo, hi, out=kids)
            fk = tr.evaluate(kids)
            x = np.concatenate([x[:n_elite], kids])
            f = np.concatenate([f[:n_elite], fk])
            if tr.end_iteration():
                break
    except BudgetExhausted:
        message = "evaluation budget reached"
    return tr.result("ga", message, settings)
