"""Biogeography-based optimisation: Simon's BBO and the BBO-C / BBO-C-α baselines.

One engine, :func:`bbo_engine`, shared by every BBO variant (ABBO included, see
:mod:`.abbo`); only the migration operator and the mutation differ.

Each iteration (Simon 2008; ``001_…`` §5 and Algorithm 1):

1. The habitats are sorted by cost, best first. Rank ``r = 0..n−1`` gets emigration rate
   ``μ_r = (n − r)/(n + 1)`` and immigration rate ``λ_r = 1 − μ_r`` (Simon's linear model:
   good habitats emigrate). ``001_…`` Fig. 7's caption reads the other way round; that would
   migrate features from bad habitats into good ones, so we take Simon's.
2. The best ``elite_frac`` (20 %) stay unchanged.
3. Every other habitat ``i``, dimension by dimension: with probability ``λ_i`` it immigrates
   from a habitat ``k`` picked by roulette on ``μ`` (eqs. 17–18), with the variant's operator
   ``x_i ← op(x_i, x_k)``.
4. Mutation, element by element with probability ``mutation_prob`` (0.1).
5. Negative values are set to 0 if ``nonnegative`` (eq. 26), then everything is clipped to the
   bounds; the new habitats are evaluated in one batch.

Migration operators (``x_i`` the immigrating habitat's current value, ``x_k`` the
emigrant's, ``001_…`` Table 6):

* ``copy``: Simon's BBO, ``x_k``.
* ``arithmetic``: BBO-C, ``x_i + α1 (x_k − x_i)``, α1 = 0.1.
* ``printed_const``: BBO-C-α as printed, ``ω((x_k + α1) − (x_i − α1))``, α1 = 0.1, ω = 1.2,
  which is ``1.2 (x_k − x_i) + 0.24``.
* ``blx_const``: BBO-C-α as the text describes it, a BLX-α blend of ``x_i`` and ``x_k`` with
  constant α = 0.1.

Mutations: ``printed`` (``001_…`` eq. 25, ``x + σ``, σ ~ U[0, 1], only ever adds; the paper
says all its BBO variants share it) and ``uniform`` (Simon: a fresh uniform value in the
bounds).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from exo_sim.errors import ConfigError, check_choice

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

# op(gen, xi, xk, a) -> new values; a = j / jmax in (0, 1]
MigrationOp = Callable[[np.random.Generator, np.ndarray, np.ndarray, float], np.ndarray]


def blx(gen: np.random.Generator, xi: np.ndarray, xk: np.ndarray, alpha: float) -> np.ndarray:
    """BLX-α blend: uniform in ``[min − α I, max + α I]``, ``I = |x_k − x_i|``."""
    lo = np.minimum(xi, xk)
    span = np.abs(xk - xi)
    return lo - alpha * span + gen.random(xi.shape) * (1.0 + 2.0 * alpha) * span


def _copy(gen, xi, xk, a):
    return xk.copy()


def _arithmetic(gen, xi, xk, a, alpha1=0.1):
    return xi + alpha1 * (xk - xi)


def _printed_const(gen, xi, xk, a, alpha1=0.1, omega=1.2):
    return omega * ((xk + alpha1) - (xi - alpha1))


def _blx_const(gen, xi, xk, a, alpha=0.1):
    return blx(gen, xi, xk, alpha)


MIGRATIONS: dict[str, MigrationOp] = {
    "copy": _copy,
    "arithmetic": _arithmetic,
    "printed_const": _printed_const,
    "blx_const": _blx_const,
}
MUTATIONS = ("printed", "uniform")


def rates(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Simon's linear emigration ``μ`` and immigration ``λ`` rates, rank 0 (best) first."""
    mu = (n - np.arange(n)) / (n + 1.0)
    return mu, 1.0 - mu


def bbo_engine(
    objective,
    bounds,
    *,
    migration: MigrationOp,
    name: str,
    iterations: int,
    population: int,
    max_nfev: int | None,
    rng,
    callback,
    elite_frac: float,
    verify=None,
    mutation_prob: float,
    mutation: str,
    nonnegative: bool,
    settings: dict,
) -> OptimiseResult:
    """Run the BBO loop of the module docstring with the given migration operator."""
    lo, hi = as_bounds(bounds)
    iterations = check_int("iterations", iterations, 1)
    n = check_int("population", population, 2)
    elite_frac = check_float("elite_frac", elite_frac, 0.0, 1.0)
    mutation_prob = check_float("mutation_prob", mutation_prob, 0.0, 1.0)
    mutation = check_choice("mutation", mutation, MUTATIONS)
    n_elite = int(round(elite_frac * n))
    if n_elite >= n:
        raise ConfigError(
            "elite_frac",
            f"= {elite_frac} leaves no habitat to migrate "
            f"(population {n}); allowed range [0, {(n - 1) / n:.3g}]",
        )
    gen = as_rng(rng)
    tr = Tracker(objective, lo, hi, max_nfev, callback, verify)
    settings = dict(
        iterations=iterations,
        population=n,
        elite_frac=elite_frac,
        mutation_prob=mutation_prob,
        mutation=mutation,
        nonnegative=nonnegative,
        **settings,
    )
    mu, lam = rates(n)
    message = "maximum iterations reached"
    d = lo.size
    try:
        x = uniform_population(gen, n, lo, hi)
        if nonnegative:
            np.maximum(x, 0.0, out=x)
        f = tr.evaluate(x)
        order = np.argsort(f, kind="stable")
        x, f = x[order], f[order]
        for j in range(1, iterations + 1):
            a = j / iterations
            xi = x[n_elite:]
            m = n - n_elite
            imm = gen.random((m, d)) < lam[n_elite:, None]
            k = roulette(gen, mu, m * d).reshape(m, d)
            xk = x[k, np.arange(d)[None, :]]
            new = np.where(imm, migration(gen, xi, xk, a), xi)
            mut = gen.random((m, d)) < mutation_prob
            if mutation == "printed":
                new = np.where(mut, new + gen.random((m, d)), new)
            else:
                new = np.where(mut, uniform_population(gen, m, lo, hi), new)
            if nonnegative:
                np.maximum(new, 0.0, out=new)
            np.clip(new, lo, hi, out=new)
            fn = tr.evaluate(new)
            x = np.concatenate([x[:n_elite], new])
            f = np.concatenate([f[:n_elite], fn])
            order = np.argsort(f, kind="stable")
            x, f = x[order], f[order]
            if tr.end_iteration():
                break
    except BudgetExhausted:
        message = "evaluation budget reached"
    return tr.result(name, message, settings)


def bbo(
    objective,
    bounds,
    *,
    iterations: int = 400,
    population: int = 40,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    elite_frac: float = 0.2,
    mutation_prob: float = 0.1,
    mutation: str = "uniform",
    nonnegative: bool = False,
) -> OptimiseResult:
    """Simon's BBO: migration copies the emigrant's value, uniform mutation.

    Parameters
    ----------
    objective : callable
        Batched objective, ``(n, D) -> (n,)``.
    bounds : sequence of (low, high)
    iterations, population : int
    max_nfev : int, optional
    rng : None, int or numpy.random.Generator
    callback : callable, optional
    elite_frac, mutation_prob : float
    mutation : {'uniform', 'printed'}
    nonnegative : bool
        Apply eq. 26 (negative values set to 0).

    Returns
    -------
    OptimiseResult
    """
    return bbo_engine(
        objective,
        bounds,
        migration=_copy,
        name="bbo",
        iterations=iterations,
        population=population,
        max_nfev=max_nfev,
        rng=rng,
        callback=callback,
        verify=verify,
        elite_frac=elite_frac,
        mutation_prob=mutation_prob,
        mutation=mutation,
        nonnegative=nonnegative,
        settings={"migration": "copy"},
    )


def bbo_c(
    objective,
    bounds,
    *,
    iterations: int = 400,
    population: int = 40,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    elite_frac: float = 0.2,
    mutation_prob: float = 0.1,
    mutation: str = "printed",
    alpha1: float = 0.1,
    nonnegative: bool = True,
) -> OptimiseResult:
    """BBO-C (``001_…`` Table 6): arithmetic migration ``x_i + α1 (x_k − x_i)``.

    Same parameters as :func:`bbo`, plus ``alpha1`` (Table 6: 0.1).
    """
    alpha1 = check_float("alpha1", alpha1, 0.0, 1.0)

    def op(gen, xi, xk, a):
        return _arithmetic(gen, xi, xk, a, alpha1)

    return bbo_engine(
        objective,
        bounds,
        migration=op,
        name="bbo_c",
        iterations=iterations,
        population=population,
        max_nfev=max_nfev,
        rng=rng,
        callback=callback,
        verify=verify,
        elite_frac=elite_frac,
        mutation_prob=mutation_prob,
        mutation=mutation,
        nonnegative=nonnegative,
        settings={"migration": "arithmetic", "alpha1": alpha1},
    )


def bbo_c_alpha(
    objective,
    bounds,
    *,
    iterations: int = 400,
    population: int = 40,
    max_nfev: int | None = None,
    rng=None,
    callback=None,
    verify=None,
    variant: str = "printed",
    elite_frac: float = 0.2,
    mutation_prob: float = 0.1,
    mutation: str = "printed",
    alpha1: float = 0.1,
    omega: float = 1.2,
    nonnegative: bool = True,
) -> OptimiseResult:
    """BBO-C-α (``001_…`` Table 6), constant parameters.

    Parameters
    ----------
    variant : {'printed', 'blend'}
        ``printed``: ``ω((x_k + α1) − (x_i − α1))``; ``blend``: BLX-α with α = ``alpha1``.
    alpha1, omega : float
        Table 6: 0.1 and 1.2 (``omega`` unused by ``blend``).

    Other parameters as in :func:`bbo`.
    """
    variant = check_choice("variant", variant, ("printed", "blend"))
    alpha1 = check_float("alpha1", alpha1, 0.0, 10.0)
    omega = check_float("omega", omega, 0.0, 10.0)
    if variant == "printed":

        def op(gen, xi, xk, a):
            return _printed_const(gen, xi, xk, a, alpha1, omega)
    else:

        def op(gen, xi, xk, a):
            return blx(gen, xi, xk, alpha1)

    return bbo_engine(
        objective,
        bounds,
        migration=op,
        name=f"bbo_c_alpha[{variant}]",
        iterations=iterations,
        population=population,
        max_nfev=max_nfev,
        rng=rng,
        callback=callback,
        verify=verify,
        elite_frac=elite_frac,
        mutation_prob=mutation_prob,
        mutation=mutation,
        nonnegative=nonnegative,
        settings={"variant": variant, "alpha1": alpha1, "omega": omega},
    )
