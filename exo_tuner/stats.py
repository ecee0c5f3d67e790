"""Statistics of repeated runs: convergence iteration, mean ± sd, one-way ANOVA."""

from __future__ import annotations

import warnings

import numpy as np
from scipy import stats as sps

from exo_sim.errors import ConfigError

from .optimisers.base import check_float


def convergence_iteration(history, fraction: float = 0.8) -> int | None:
    """First iteration (1-based) at which the best cost has made ``fraction`` of its final
    improvement (``001_…`` §7: "reached 80 percent of its optimal value").

    The improvement is measured from the first finite entry of ``history`` (the best cost
    after the first iteration, as the optimisers record it) to its last entry. Returns
    ``None`` for a run that never improved on that entry (no convergence speed to
    measure); raises :class:`ConfigError` if no entry is finite.
    """
    fraction = check_float("fraction", fraction, 0.0, 1.0)
    h = np.asarray(history, dtype=float).reshape(-1)
    finite = np.isfinite(h)
    if not finite.any():
        raise ConfigError("history", "has no finite cost; no convergence to measure")
    i0 = int(np.argmax(finite))
    start, end = h[i0], h[-1]
    if not start > end:
        return None
    target = start - fraction * (start - end)
    reached = np.nonzero(finite & (h <= target + 1e-12 * abs(target)))[0]
    return int(reached[0]) + 1


def summary(values) -> dict[str, float]:
    """Mean, sample standard deviation, min, median and max of ``values`` (finite only);
    ``n_failed`` counts non-finite entries."""
    v = np.asarray(values, dtype=float).reshape(-1)
    f = v[np.isfinite(v)]
    if f.size == 0:
        nan = float("nan")
        return dict(mean=nan, sd=nan, min=nan, median=nan, max=nan, n=0, n_failed=int(v.size))
    return dict(
        mean=float(f.mean()),
        sd=float(f.std(ddof=1)) if f.size > 1 else 0.0,
        min=float(f.min()),
        median=float(np.median(f)),
        max=float(f.max()),
        n=int(f.size),
        n_failed=int(v.size - f.size),
    )


def anova_p(groups) -> float:
    """One-way ANOVA p-value (:func:`scipy.stats.f_oneway`) over groups of finite values;
    ``nan`` when fewer than two groups have two values, or when every value is equal."""
    gs = [np.asarray(g, dtype=float) for g in groups]
    gs = [g[np.isfinite(g)] for g in gs]
    gs = [g for g in gs if g.size >= 2]
    if len(gs) < 2:
        return float("nan")
    allv = np.concatenate(gs)
    if np.all(allv == allv[0]):
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return float(sps.f_oneway(*gs).pvalue)
