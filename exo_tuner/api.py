"""Top-level entry points: :func:`minimise` (any batched objective) and :func:`tune` (a
PID tuning problem from :mod:`exo_tuner.problems`)."""

from __future__ import annotations

from exo_sim.errors import ConfigError, check_choice

from .optimisers import ALGORITHMS, PUBLISHED_SETTINGS, OptimiseResult

#: Every accepted algorithm name, variants written ``name[variant]``.
ALGORITHM_NAMES = (
    "abc",
    "pso",
    "abbo",
    "abbo[printed]",
    "abbo[blend]",
    "ga",
    "bbo",
    "bbo_c",
    "bbo_c_alpha",
    "bbo_c_alpha[printed]",
    "bbo_c_alpha[blend]",
)


def parse_algorithm(name: str) -> tuple[str, str | None]:
    """Split ``'abbo[blend]'`` into ``('abbo', 'blend')``; validate the name."""
    check_choice("algorithm", name, ALGORITHM_NAMES)
    if "[" in name:
        base, variant = name[:-1].split("[")
        return base, variant
    return name, None


def minimise(
    objective,
    bounds,
    algorithm: str = "abbo",
    *,
    iterations: int | None = None,
    population: int | None = None,
    seed=None,
    rng=None,
    max_nfev: int | None = None,
    callback=None,
    verify=None,
    **settings,
) -> OptimiseResult:
    """Minimise a batched objective with one of the algorithms.

    Parameters
    ----------
    objective : callable
        ``(n, D) -> (n,)`` costs, the whole population in one call.
    bounds : sequence of (low, high)
    algorithm : str
        One of :data:`ALGORITHM_NAMES`.
    iterations, population : int, optional
        Default: the published settings (:data:`PUBLISHED_SETTINGS`).
    seed, rng : int or numpy.random.Generator, optional
        ``rng`` wins if both are given.
    max_nfev : int, optional
        Evaluation budget.
    callback : callable, optional
        ``callback(IntermediateResult)``; return ``True`` to stop.
    verify : callable, optional
        ``verify(x) -> bool``, checked on every would-be new best; False makes its cost inf.
    **settings
        Algorithm-specific settings (e.g. ``limit`` for ABC).

    Returns
    -------
    OptimiseResult
    """
    base, variant = parse_algorithm(algorithm)
    it_def, pop_def = PUBLISHED_SETTINGS[base]
    if variant is not None:
        if "variant" in settings and settings["variant"] != variant:
            raise ConfigError(
                "variant", f"= {settings['variant']!r} contradicts algorithm = {algorithm!r}"
            )
        settings["variant"] = variant
    fn = ALGORITHMS[base]
    try:
        return fn(
            objective,
            bounds,
            iterations=it_def if iterations is None else iterations,
            population=pop_def if population is None else population,
            max_nfev=max_nfev,
            rng=seed if rng is None else rng,
            callback=callback,
            verify=verify,
            **settings,
        )
    except TypeError as exc:
        raise ConfigError(
            "settings", f"= {sorted(settings)} not accepted by {base}: {exc}"
        ) from exc


def tune(
    problem,
    algorithm: str = "abbo",
    *,
    iterations: int | None = None,
    population: int | None = None,
    seed=None,
    rng=None,
    max_nfev: int | None = None,
    callback=None,
    **settings,
) -> OptimiseResult:
    """Tune the PID gains of ``problem`` (see :func:`exo_tuner.problems.make_problem`).

    Same parameters as :func:`minimise`; every would-be best is checked with
    ``problem.is_stable`` (linearised loop), so an unstable candidate is never reported.
    The result's ``gains`` holds the best ``[Kp, Ki, Kd, b, c, N]``.
    """
    res = minimise(
        problem.objective,
        problem.bounds,
        algorithm,
        iterations=iterations,
        population=population,
        seed=seed,
        rng=rng,
        max_nfev=max_nfev,
        callback=callback,
        verify=getattr(problem, "is_stable", None),
        **settings,
    )
    res.gains = problem.gains(res.x)
    return res
