"""Adaptive BBO (``001_…`` §5, Algorithm 1), on the shared engine of :mod:`.bbo`.

Schedules (eqs. 19–23), iteration ``j = 1..jmax``, ``a = j/jmax``, ``b = 1 − a``::

    ω = 1.2 b        α1 = 2.3 b + 2.6        α2 = 2.3 a + 0.1        (α1 + α2 = 5)

Variants (docs/models.md#printed-equations):

* ``printed``: eq. 16 as printed, ``ω((x_k + α1) − (x_i − α2)) = ω (x_k − x_i + 5)``. Here
  ``x_{i−1}`` of the paper is read as habitat ``i``'s value from the previous iteration (the
  value being replaced). This is an offset, not a blend, and in the last iteration ω = 0.
* ``blend``: the BLX-α blend of ``x_i`` and ``x_k`` the text describes, with α shrinking as
  ``α = alpha_max · b`` (``alpha_max`` = 0.5, Eshelman & Schaffer's usual BLX-0.5).

Both use the printed mutation (eq. 25, ``x + σ``, σ ~ U[0, 1]) and eq. 26 (negative values set
to 0) by default; 20 % elites, mutation probability 0.1, 40 habitats × 400 iterations.
"""

from __future__ import annotations

import numpy as np

from exo_sim.errors import check_choice

from .base import OptimiseResult, check_float
from .bbo import bbo_engine, blx


def abbo_schedule(a: float) -> tuple[float, float, float]:
    """Return ``(ω, α1, α2)`` for ``a = j / jmax`` (eqs. 19–23, ω_int = 1.2)."""
    b = 1.0 - a
    return 1.2 * b, 2.3 * b + 2.6, 2.3 * a + 0.1


def printed_migration(xi: np.ndarray, xk: np.ndarray, a: float) -> np.ndarray:
    """Eq. 16 as printed: ``ω((x_k + α1) − (x_i − α2))``, equal to ``ω (x_k − x_i + 5)``."""
    w, a1, a2 = abbo_schedule(a)
    return w * ((xk + a1) - (xi - a2))


def blend_migration(
    gen: np.random.Generator, xi: np.ndarray, xk: np.ndarray, a: float, alpha_max: float = 0.5
) -> np.ndarray:
    """BLX-α blend of ``x_i`` and ``x_k`` with ``α = alpha_max · (1 − a)``."""
    return blx(gen, xi, xk, alpha_max * (1.0 - a))


def abbo(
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
    alpha_max: float = 0.5,
    nonnegative: bool = True,
) -> OptimiseResult:
    """Minimise ``objective`` over ``bounds`` with ABBO.

    Parameters
    ----------
    objective : callable
        Batched objective, ``(n, D) -> (n,)``.
    bounds : sequence of (low, high)
    iterations, population : int
        Table 4: 400 and 40.
    max_nfev : int, optional
    rng : None, int or numpy.random.Generator
    callback : callable, optional
    variant : {'printed', 'blend'}
    elite_frac, mutation_prob : float
        0.2 and 0.1.
    mutation : {'printed', 'uniform'}
    alpha_max : float
        Initial α of the ``blend`` variant.
    nonnegative : bool
        Eq. 26.

    Returns
    -------
    OptimiseResult
    """
    variant = check_choice("variant", variant, ("printed", "blend"))
    alpha_max = check_float("alpha_max", alpha_max, 0.0, 10.0)
    if variant == "printed":

        def op(gen, xi, xk, a):
            return printed_migration(xi, xk, a)
    else:

        def op(gen, xi, xk, a):
            return blend_migration(gen, xi, xk, a, alpha_max)

    return bbo_engine(
        objective,
        bounds,
        migration=op,
        name=f"abbo[{variant}]",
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
        settings={"variant": variant, "alpha_max": alpha_max},
    )
