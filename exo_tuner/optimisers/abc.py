"""Artificial bee colony (Karaboga 2005), as ``000_…`` §4.3 and docs/models.md#abc describe it.

* Colony of ``colony`` bees, ``SN = colony / 2`` food sources (Table 4: colony 20).
* Initialisation ``x = x_min + rand·(x_max − x_min)`` (eq. 14 with its typo fixed).
* Employed and onlooker bees change **one** random dimension ``j`` of a source:
  ``v_ij = x_ij + φ (x_ij − x_kj)``, ``φ ~ U[−a, a]``, ``k ≠ i`` (eq. 15), then greedy
  selection on the fitness of eq. 16.
* Onlookers pick sources with probability ``p_i = fit_i / Σ fit`` (eq. 17).
* Scout: at most one per cycle, the source with the most trials, if its trials exceed
  ``limit`` (Table 4: 72); it is replaced by a random source.

Batched reading: all employed bees of a cycle build their candidates from the sources as
they were at the start of the phase and are evaluated in one call; the same holds for the
onlookers (greedy selection is then applied in bee order, so two onlookers on the same
source are compared one after the other). Karaboga's sequential loop lets a later bee see an
earlier bee's update within the same phase; nothing else differs.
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
    roulette,
    uniform_population,
)


def abc_fitness(cost: np.ndarray) -> np.ndarray:
    """Eq. 16: ``1/(1+f)`` for ``f >= 0``, ``1 + |f|`` for ``f < 0`` (``inf`` cost -> 0)."""
    cost = np.asarray(cost, dtype=float)
    with np.errstate(divide="ignore", over="ignore"):
        return np.where(cost >= 0, 1.0 / (1.0 + np.abs(cost)), 1.0 + np.abs(cost))


def _neighbour_moves(gen, x, idx, a, lo, hi):
    """Eq. 15 on one random dimension of each source in ``idx``; returns candidates, dims."""
    sn, d = x.shape
    m = idx.size
    # partner k != i, uniform over the other sources
    k = gen.integers(0, sn - 1, size=m)
    k = k + (k >= idx)
    j = gen.integers(0, d, size=m)
    phi = gen.uniform(-a, a, size=m)
    v = x[idx].copy()
    rows = np.arange(m)
    v[rows, j] = x[idx, j] + phi * (x[idx, j] - x[k, j])
    np.clip(v, lo, hi, out=v)
    return v


def scout_index(trials: np.ndarray, limit: int) -> int | None:
    """The single source abandoned this cycle: most trials, if above ``limit``; else None."""
    i = int(np.argmax(trials))
    return i if trials[i] > limit else None


def abc(
    objective,
    bounds,
    *,
    iterations: int = 150,
    population: int = 20,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    limit: int = 72,
    a: float = 1.0,
) -> OptimiseResult:
    """Minimise ``objective`` over ``bounds`` with the artificial bee colony.

    Parameters
    ----------
    objective : callable
        Batched objective, ``(n, D) -> (n,)``.
    bounds : sequence of (low, high)
    iterations : int
        Cycles (Table 4: 150).
    population : int
        Colony size; ``population // 2`` food sources (Table 4: 20).
    max_nfev : int, optional
        Evaluation budget.
    rng : None, int or numpy.random.Generator
    callback : callable, optional
        ``callback(IntermediateResult)``; return ``True`` to stop.
    limit : int
        Abandonment limit (Table 4: 72; the rule ``0.6·D·colony`` gives 60 for D = 5).
    a : float
        Bound of ``φ ~ U[−a, a]``.

    Returns
    -------
    OptimiseResult
    """
    lo, hi = as_bounds(bounds)
    iterations = check_int("iterations", iterations, 1)
    colony = check_int("population", population, 4)
    limit = check_int("limit", limit, 1)
    a = check_float("a", a, 1e-9, 10.0)
    sn = colony // 2
    gen = as_rng(rng)
    tr = Tracker(objective, lo, hi, max_nfev, callback, verify)
    settings = dict(iterations=iterations, population=colony, food_sources=sn, limit=limit, a=a)
    message = "maximum iterations reached"
    all_idx = np.arange(sn)
    try:
        x = uniform_population(gen, sn, lo, hi)
        f = tr.evaluate(x)
        fit = abc_fitness(f)
        trials = np.zeros(sn, dtype=int)
        for _ in range(iterations):
            # employed bees: one per source
            v = _neighbour_moves(gen, x, all_idx, a, lo, hi)
            fv = tr.evaluate(v)
            fitv = abc_fitness(fv)
            better = fitv > fit
            x[better], f[better], fit[better] = v[better], fv[better], fitv[better]
            trials = np.where(better, 0, trials + 1)
            # onlooker bees: sources picked by eq. 17
            idx = roulette(gen, fit if fit.sum() > 0 else np.ones(sn), sn)
            v = _neighbour_moves(gen, x, idx, a, lo, hi)
            fv = tr.evaluate(v)
            fitv = abc_fitness(fv)
            for m, i in enumerate(idx):
                if fitv[m] > fit[i]:
                    x[i], f[i], fit[i], trials[i] = v[m], fv[m], fitv[m], 0
                else:
                    trials[i] += 1
            # scout bee: at most one per cycle
            s = scout_index(trials, limit)
            if s is not None:
                xs = uniform_population(gen, 1, lo, hi)
                fs = tr.evaluate(xs)
                x[s], f[s], fit[s], trials[s] = xs[0], fs[0], abc_fitness(fs)[0], 0
            if tr.end_iteration():
                break
    except BudgetExhausted:
        message = "evaluation budget reached"
    return tr.result("abc", message, settings)
