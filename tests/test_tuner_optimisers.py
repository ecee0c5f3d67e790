"""Optimisers of exo_tuner on test functions with a known optimum, and their rules."""

from __future__ import annotations

import numpy as np
import pytest

import exo_tuner
from exo_sim.errors import ConfigError
from exo_tuner.optimisers import (
    abbo_schedule,
    abc_fitness,
    inertia_schedule,
    printed_migration,
    scout_index,
)
from exo_tuner.optimisers.bbo import blx, rates

# Shifted test functions on a positive box (PID gains are >= 0, eq. 26), optimum c, f(c) = 0.
C4 = np.array([1.5, 2.5, 0.7, 3.1])
C5 = np.array([1.5, 2.5, 0.7, 3.1, 1.9])


def sphere(c):
    return lambda X: ((X - c) ** 2).sum(1)


def rosenbrock(c):
    def f(X):
        Y = X - c + 1.0
        return (100 * (Y[:, 1:] - Y[:, :-1] ** 2) ** 2 + (1 - Y[:, :-1]) ** 2).sum(1)
    return f


def rastrigin(c):
    def f(X):
        Y = X - c
        return 10 * Y.shape[1] + (Y**2 - 10 * np.cos(2 * np.pi * Y)).sum(1)
    return f


SEEDS = range(8)

# (algorithm, function, dimension, tolerance on f, minimum success rate over SEEDS),
# every run at the algorithm's published budget (ABC/PSO 20 x 150, the others 40 x 400).
# A Rastrigin run counts as a success below 0.5, i.e. in the global basin (local minima >= 1).
CASES = [
    ("abc", "sphere", 5, 1e-6, 1.0),
    ("abc", "rosenbrock", 4, 0.5, 1.0),
    ("abc", "rastrigin", 4, 0.5, 1.0),
    ("pso", "sphere", 5, 1e-6, 1.0),
    ("pso", "rosenbrock", 4, 0.5, 0.5),
    ("ga", "sphere", 5, 1e-4, 1.0),
    ("ga", "rosenbrock", 4, 1.0, 1.0),
    ("ga", "rastrigin", 4, 0.5, 0.5),
    ("bbo", "sphere", 5, 1e-2, 1.0),
    ("bbo", "rosenbrock", 4, 0.5, 1.0),
    ("bbo", "rastrigin", 4, 0.5, 1.0),
    ("abbo[blend]", "sphere", 5, 1e-2, 1.0),
    ("abbo[blend]", "rosenbrock", 4, 1.0, 1.0),
    ("bbo_c_alpha[blend]", "sphere", 4, 1.0, 1.0),
    ("bbo_c_alpha[blend]", "rosenbrock", 4, 1.0, 1.0),
]
FUNCS = {"sphere": sphere, "rosenbrock": rosenbrock, "rastrigin": rastrigin}


@pytest.mark.parametrize(("algo", "fname", "dim", "tol", "rate"), CASES)
def test_reaches_known_optimum(algo, fname, dim, tol, rate):
    c = C5 if dim == 5 else C4
    f = FUNCS[fname](c)
    costs = np.array([exo_tuner.minimise(f, [(0.0, 5.0)] * dim, algo, seed=s).cost
                      for s in SEEDS])
    assert np.mean(costs < tol) >= rate, costs


def test_pso_rastrigin_needs_a_larger_budget():
    # At 20 x 150 PSO mostly stops in a local minimum; at 40 x 400 it finds the basin more often.
    f = rastrigin(C4)
    small = [exo_tuner.minimise(f, [(0, 5)] * 4, "pso", seed=s).cost for s in SEEDS]
    big = [exo_tuner.minimise(f, [(0, 5)] * 4, "pso", seed=s, iterations=400,
                              population=40).cost for s in SEEDS]
    assert np.median(big) <= np.median(small)
    assert np.mean(np.array(big) < 0.5) >= 0.25


@pytest.mark.parametrize("base", ["abbo", "bbo_c_alpha"])
def test_printed_operators_are_weaker_than_the_blend(base):
    # The printed migration is an offset, not a blend (docs/models.md#printed-equations);
    # it gets near the optimum
    # of a sphere but not onto it, the BLX-alpha reading does far better.
    f = sphere(C4)
    printed = [exo_tuner.minimise(f, [(0, 5)] * 4, f"{base}[printed]", seed=s).cost
               for s in SEEDS]
    blend = [exo_tuner.minimise(f, [(0, 5)] * 4, f"{base}[blend]", seed=s).cost for s in SEEDS]
    assert np.max(printed) < 1.5  # in the neighbourhood of the optimum
    assert np.median(blend) < 0.5 * np.median(printed)


def test_bbo_c_is_an_optimiser_with_uniform_mutation():
    # With the printed, only-adding mutation, BBO-C drifts towards the upper bounds.
    f = sphere(C4)
    uni = [exo_tuner.minimise(f, [(0, 5)] * 4, "bbo_c", seed=s, mutation="uniform").cost
           for s in SEEDS]
    pri = [exo_tuner.minimise(f, [(0, 5)] * 4, "bbo_c", seed=s).cost for s in SEEDS]
    assert np.max(uni) < 0.5
    assert np.median(uni) < np.median(pri)


@pytest.mark.parametrize("algo", exo_tuner.ALGORITHM_NAMES)
def test_bounds_respected_and_result_fields(algo):
    lo = np.array([-2.0, 0.5, 1.0, -1.0])
    hi = np.array([3.0, 0.6, 9.0, 4.0])
    seen = []

    def f(X):
        seen.append(X.copy())
        return ((X - np.array([10.0, -10.0, 0.0, 10.0])) ** 2).sum(1)  # optimum outside

    res = exo_tuner.minimise(f, np.c_[lo, hi], algo, seed=3, iterations=30, population=10)
    X = np.concatenate(seen)
    assert np.all(X >= lo) and np.all(X <= hi)
    assert np.all(res.x >= lo) and np.all(res.x <= hi)
    assert res.nfev == X.shape[0]
    assert res.nit == 30 == res.history.size
    assert np.all(np.diff(res.history) <= 0)
    assert res.cost == pytest.approx(f(res.x[None])[0])
    assert res.wall_time > 0 and res.success


@pytest.mark.parametrize("algo", exo_tuner.ALGORITHM_NAMES)
def test_same_seed_same_answer_different_seeds_different_paths(algo):
    f = rastrigin(C4)
    kw = dict(iterations=20, population=10)
    a = exo_tuner.minimise(f, [(0, 5)] * 4, algo, seed=11, **kw)
    b = exo_tuner.minimise(f, [(0, 5)] * 4, algo, rng=np.random.default_rng(11), **kw)
    c = exo_tuner.minimise(f, [(0, 5)] * 4, algo, seed=12, **kw)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.history, b.history)
    assert not np.array_equal(a.history, c.history) or not np.array_equal(a.x, c.x)


@pytest.mark.parametrize("algo", ["abc", "pso", "abbo", "ga", "bbo_c"])
def test_evaluation_budget_and_callback_stop(algo):
    f = sphere(C4)
    res = exo_tuner.minimise(f, [(0, 5)] * 4, algo, seed=0, max_nfev=157)
    assert res.nfev <= 157 and "budget" in res.message
    seen = []

    def cb(info):
        seen.append(info)
        return info.iteration >= 3

    res = exo_tuner.minimise(f, [(0, 5)] * 4, algo, seed=0, callback=cb)
    assert res.nit == 3 and len(seen) == 3 and "callback" in res.message
    assert seen[-1].cost == res.cost and seen[-1].nfev == res.nfev
    assert [s.iteration for s in seen] == [1, 2, 3]


@pytest.mark.parametrize("algo", ["abc", "pso", "abbo[blend]", "ga", "bbo"])
def test_non_finite_cost_never_best(algo):
    # The unconstrained optimum (x0 = 4) lies where the objective reports "unstable" (inf/NaN).
    def f(X):
        cost = ((X - 4.0) ** 2).sum(1)
        cost[X[:, 0] > 2.0] = np.inf
        cost[X[:, 1] > 4.5] = np.nan
        return cost

    res = exo_tuner.minimise(f, [(0, 5)] * 4, algo, seed=1, iterations=40, population=20)
    assert np.isfinite(res.cost) and res.x[0] <= 2.0 and res.x[1] <= 4.5
    res = exo_tuner.minimise(lambda X: np.full(len(X), np.nan), [(0, 1)] * 2, algo, seed=1,
                             iterations=3, population=6)
    assert not res.success and res.cost == np.inf


def test_abc_fitness_and_scout_selection():
    np.testing.assert_allclose(abc_fitness(np.array([0.0, 1.0, 3.0, -2.0, np.inf])),
                               [1.0, 0.5, 0.25, 3.0, 0.0])
    assert scout_index(np.array([3, 80, 75, 80]), 72) == 1  # most trials (first on a tie)
    assert scout_index(np.array([3, 72, 10]), 72) is None  # must exceed the limit


def _nfev_per_cycle(limit, cycles, colony=20):
    seen = [0]

    def cb(info):
        seen.append(info.nfev)

    exo_tuner.minimise(lambda X: np.ones(len(X)), [(0, 1)] * 3, "abc", seed=0,
                       iterations=cycles, population=colony, limit=limit, callback=cb)
    return np.diff(seen)[1:]  # the first entry includes the initial sources


def test_abc_at_most_one_scout_per_cycle():
    sn = 10
    # Flat objective: no source ever improves, so trials keep growing for all of them.
    inc = _nfev_per_cycle(limit=5, cycles=60)
    assert set(np.unique(inc)) <= {2 * sn, 2 * sn + 1}
    assert np.sum(inc == 2 * sn + 1) >= 20  # scouts happen, one at a time
    inc = _nfev_per_cycle(limit=10_000, cycles=60)
    assert np.all(inc == 2 * sn)  # never below the limit


def test_abc_default_limit_is_72():
    assert exo_tuner.minimise(sphere(C4), [(0, 5)] * 4, "abc", seed=0,
                              iterations=2).settings["limit"] == 72


def test_abbo_schedules():
    a = np.linspace(0.0, 1.0, 11)
    w, a1, a2 = np.array([abbo_schedule(v) for v in a]).T
    np.testing.assert_allclose(w, 1.2 * (1 - a))
    np.testing.assert_allclose(a1, 2.3 * (1 - a) + 2.6)
    np.testing.assert_allclose(a2, 2.3 * a + 0.1)
    np.testing.assert_allclose(a1 + a2, 5.0)
    assert np.all(np.diff(w) < 0) and np.all(np.diff(a1) < 0) and np.all(np.diff(a2) > 0)
    assert w[0] == pytest.approx(1.2) and w[-1] == pytest.approx(0.0)
    rng = np.random.default_rng(0)
    xi, xk = rng.random(50) * 4, rng.random(50) * 4
    for av in (0.1, 0.5, 0.9):
        np.testing.assert_allclose(printed_migration(xi, xk, av),
                                   1.2 * (1 - av) * (xk - xi + 5.0))


def test_blx_spread_and_bbo_rates():
    rng = np.random.default_rng(0)
    xi, xk = np.zeros(20000), np.ones(20000)
    y = blx(rng, xi, xk, 0.5)
    assert y.min() >= -0.5 and y.max() <= 1.5 and y.min() < -0.45 and y.max() > 1.45
    mu, lam = rates(40)
    assert np.all(np.diff(mu) < 0) and np.allclose(mu + lam, 1)


def test_pso_inertia_linear():
    w = inertia_schedule(150)
    assert w[0] == pytest.approx(0.9) and w[-1] == pytest.approx(0.4)
    np.testing.assert_allclose(np.diff(w), -0.5 / 149)


@pytest.mark.parametrize(("kwargs", "field"), [
    (dict(bounds=[(1.0, 1.0)]), "bounds[0]"),
    (dict(bounds=[(0.0, np.inf)]), "bounds[0]"),
    (dict(bounds=[1.0, 2.0]), "bounds"),
    (dict(iterations=0), "iterations"),
    (dict(population=1), "population"),
    (dict(algorithm="simplex"), "algorithm"),
    (dict(seed=-1), "seed"),
    (dict(max_nfev=0), "max_nfev"),
    (dict(algorithm="abbo", variant="fancy"), "variant"),
    (dict(algorithm="abc", limit=0), "limit"),
    (dict(algorithm="pso", bogus=1), "settings"),
])
def test_bad_input_raises_config_error(kwargs, field):
    kw = dict(bounds=[(0.0, 1.0)] * 2, algorithm="abbo", iterations=5, population=10)
    kw.update(kwargs)
    with pytest.raises(ConfigError) as ei:
        exo_tuner.minimise(sphere(np.zeros(2)), kw.pop("bounds"), kw.pop("algorithm"), **kw)
    assert ei.value.field == field
