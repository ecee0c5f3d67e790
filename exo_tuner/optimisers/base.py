"""Common machinery of every optimiser: bounds, budgets, result and callback.

Every optimiser in :mod:`exo_tuner.optimisers` has the same signature::

    result = algo(objective, bounds, *, iterations=..., population=..., max_nfev=None,
                  rng=None, callback=None, **algorithm_settings)

* ``objective(X) -> costs``: ``X`` is a ``(n, D)`` array of candidates, the return value a
  ``(n,)`` array of costs. The whole population is evaluated in **one** call. Non-finite
  costs (NaN, inf: for example an unstable closed loop) are treated as ``+inf`` and are never
  reported as the best.
* ``bounds``: a sequence of ``(low, high)`` pairs, or an object with ``lb`` and ``ub``
  (:class:`scipy.optimize.Bounds`). Every candidate handed to the objective lies inside.
* ``rng``: ``None``, an int seed or a :class:`numpy.random.Generator`. The same seed gives
  the same result.
* ``max_nfev``: evaluation budget. A population batch that would exceed it is not
  evaluated, so ``result.nfev <= max_nfev`` always.
* ``callback(intermediate: IntermediateResult) -> bool | None``: called after every
  iteration; returning ``True`` (or raising :class:`StopIteration`) stops the run.
* ``verify(x) -> bool`` (optional): called on a candidate only when it would become the new
  best; if it returns False the candidate's cost becomes ``inf`` (for the optimiser too).
  :func:`exo_tuner.tune` passes the problem's linearised-stability check.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from exo_sim.errors import ConfigError

Objective = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class IntermediateResult:
    """State handed to the callback after each iteration.

    Attributes
    ----------
    iteration : int
        Iterations completed (1-based).
    x : ndarray
        Best candidate so far.
    cost : float
        Its cost (``inf`` while no finite cost has been seen).
    nfev : int
        Objective evaluations so far (candidates, not calls).
    elapsed : float
        Wall time since the start, s.
    history : ndarray
        Best cost after each completed iteration.
    """

    iteration: int
    x: np.ndarray
    cost: float
    nfev: int
    elapsed: float
    history: np.ndarray


@dataclass
class OptimiseResult:
    """Outcome of an optimiser run.

    Attributes
    ----------
    x : ndarray
        Best candidate found.
    cost : float
        Its cost; ``inf`` if no candidate had a finite cost.
    history : ndarray
        Best cost after each iteration (``history[0]`` after the first iteration).
    nfev : int
        Number of candidates evaluated.
    nit : int
        Iterations completed.
    wall_time : float
        Wall-clock duration, s.
    algorithm : str
        Algorithm name (with variant).
    success : bool
        ``True`` if a finite-cost candidate was found.
    message : str
        Why the run stopped.
    settings : dict
        Algorithm settings actually used.
    gains : ndarray or None
        Filled by :func:`exo_tuner.tune`: the MATLAB-form gains vector
        ``[Kp, Ki, Kd, b, c, N]`` of ``x``.
    """

    x: np.ndarray
    cost: float
    history: np.ndarray
    nfev: int
    nit: int
    wall_time: float
    algorithm: str
    success: bool
    message: str
    settings: dict = field(default_factory=dict)
    gains: np.ndarray | None = None


def as_bounds(bounds) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(lo, hi)`` float arrays from ``bounds``.

    Parameters
    ----------
    bounds : sequence of (low, high) or object with ``lb`` and ``ub``

    Raises
    ------
    ConfigError
        If a bound is not finite or ``low >= high``.
    """
    if hasattr(bounds, "lb") and hasattr(bounds, "ub"):
        lo = np.atleast_1d(np.asarray(bounds.lb, dtype=float))
        hi = np.atleast_1d(np.asarray(bounds.ub, dtype=float))
    else:
        try:
            arr = np.asarray(bounds, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError("bounds", f"= {bounds!r} is not a sequence of (low, high)") from exc
        if arr.ndim != 2 or arr.shape[1] != 2 or arr.shape[0] < 1:
            raise ConfigError("bounds", f"has shape {arr.shape}, expected (D, 2) with D >= 1")
        lo, hi = arr[:, 0].copy(), arr[:, 1].copy()
    if lo.shape != hi.shape:
        raise ConfigError("bounds", f"lb has shape {lo.shape} but ub has shape {hi.shape}")
    for j in range(lo.size):
        if not (np.isfinite(lo[j]) and np.isfinite(hi[j])):
            raise ConfigError(f"bounds[{j}]", f"= ({lo[j]}, {hi[j]}) must be finite")
        if not lo[j] < hi[j]:
            raise ConfigError(f"bounds[{j}]", f"= ({lo[j]}, {hi[j]}) must satisfy low < high")
    return lo, hi


def as_rng(rng) -> np.random.Generator:
    """Return a Generator from ``None``, an int seed or a Generator."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        if rng is not None and rng < 0:
            raise ConfigError("seed", f"= {rng} is outside the allowed range [0, inf)")
        return np.random.default_rng(rng)
    raise ConfigError("rng", f"= {rng!r} is not None, an int seed or a numpy Generator")


def check_int(field_name: str, value, lo: int, hi: float = np.inf) -> int:
    """Return ``value`` as int if it is an integer in ``[lo, hi]``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ConfigError(field_name, f"= {value!r} is not an integer in [{lo}, {hi:g}]")
    if not lo <= value <= hi:
        raise ConfigError(field_name, f"= {value} is outside the allowed range [{lo}, {hi:g}]")
    return int(value)


def check_float(field_name: str, value, lo: float, hi: float) -> float:
    """Return ``value`` as float if it is finite and in ``[lo, hi]``."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ConfigError(field_name, f"= {value!r} is not a number") from exc
    if not (np.isfinite(v) and lo <= v <= hi):
        raise ConfigError(field_name, f"= {value} is outside the allowed range [{lo:g}, {hi:g}]")
    return v


class BudgetExhausted(Exception):
    """Raised inside an optimiser when the next batch would exceed the budget."""


class Tracker:
    """Counts evaluations, keeps the best candidate and the history, runs the callback.

    Parameters
    ----------
    objective : callable
        Batched objective ``(n, D) -> (n,)``.
    lo, hi : ndarray
        Bounds; every batch is checked against them.
    max_nfev : int or None
        Evaluation budget.
    callback : callable or None
        See the module docstring.
    """

    def __init__(
        self,
        objective: Objective,
        lo: np.ndarray,
        hi: np.ndarray,
        max_nfev: int | None,
        callback: Callable | None,
        verify: Callable[[np.ndarray], bool] | None = None,
    ) -> None:
        if not callable(objective):
            raise ConfigError("objective", f"= {objective!r} is not callable")
        if callback is not None and not callable(callback):
            raise ConfigError("callback", f"= {callback!r} is not callable")
        self.objective = objective
        self.lo, self.hi = lo, hi
        self.max_nfev = None if max_nfev is None else check_int("max_nfev", max_nfev, 1)
        self.callback = callback
        self.verify = verify
        self.n_rejected = 0
        self.nfev = 0
        self.best_x = 0.5 * (lo + hi)
        self.best_cost = np.inf
        self.history: list[float] = []
        self.t0 = time.perf_counter()
        self.stop_message = ""

    def can_evaluate(self, n: int) -> bool:
        """Whether ``n`` more evaluations fit in the budget."""
        return self.max_nfev is None or self.nfev + n <= self.max_nfev

    def evaluate(self, X: np.ndarray) -> np.ndarray:
        """Evaluate a batch in one call; non-finite costs become ``inf``.

        Raises
        ------
        BudgetExhausted
            If the batch does not fit in the evaluation budget.
        """
        X = np.ascontiguousarray(X, dtype=float)
        if not self.can_evaluate(X.shape[0]):
            raise BudgetExhausted
        # Candidates are clipped by every optimiser; this guards the contract cheaply.
        np.clip(X, self.lo, self.hi, out=X)
        costs = np.asarray(self.objective(X), dtype=float).reshape(-1)
        if costs.shape[0] != X.shape[0]:
            raise ConfigError(
                "objective",
                f"returned {costs.shape[0]} costs for {X.shape[0]} "
                "candidates, expected one cost per candidate",
            )
        costs = np.where(np.isfinite(costs), costs, np.inf)
        self.nfev += X.shape[0]
        while True:
            i = int(np.argmin(costs))
            if not costs[i] < self.best_cost:
                break
            if self.verify is not None and not self.verify(X[i]):
                costs[i] = np.inf  # rejected (e.g. unstable): the optimiser sees inf too
                self.n_rejected += 1
                continue
            self.best_cost = float(costs[i])
            self.best_x = X[i].copy()
            break
        return costs

    def end_iteration(self) -> bool:
        """Record the history entry, run the callback; return ``True`` to stop."""
        self.history.append(self.best_cost)
        if self.callback is None:
            return False
        info = IntermediateResult(
            iteration=len(self.history),
            x=self.best_x.copy(),
            cost=self.best_cost,
            nfev=self.nfev,
            elapsed=time.perf_counter() - self.t0,
            history=np.asarray(self.history),
        )
        try:
            stop = bool(self.callback(info))
        except StopIteration:
            stop = True
        if stop:
            self.stop_message = "stopped by the callback"
        return stop

    def result(self, algorithm: str, message: str, settings: dict) -> OptimiseResult:
        """Build the :class:`OptimiseResult`."""
        success = bool(np.isfinite(self.best_cost))
        if not success:
            message += "; no candidate had a finite cost"
        return OptimiseResult(
            x=self.best_x.copy(),
            cost=self.best_cost,
            history=np.asarray(self.history),
            nfev=self.nfev,
            nit=len(self.history),
            wall_time=time.perf_counter() - self.t0,
            algorithm=algorithm,
            success=success,
            message=self.stop_message or message,
            settings=settings
            if self.verify is None
            else {**settings, "rejected_by_verify": self.n_rejected},
        )


def uniform_population(
    rng: np.random.Generator, n: int, lo: np.ndarray, hi: np.ndarray
) -> np.ndarray:
    """``n`` candidates drawn uniformly in the box: ``lo + rand * (hi - lo)``."""
    return lo + rng.random((n, lo.size)) * (hi - lo)


def roulette(rng: np.random.Generator, weights: np.ndarray, size: int) -> np.ndarray:
    """Indices drawn with probability proportional to ``weights`` (cumulative-sum wheel)."""
    c = np.cumsum(weights)
    c /= c[-1]
    return np.minimum(np.searchsorted(c, rng.random(size), side="right"), len(weights) - 1)


Bounds = Sequence[tuple[float, float]]
