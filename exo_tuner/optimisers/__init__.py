"""Population optimisers with one API (see :mod:`.base`)."""

from collections.abc import Callable

from .abbo import abbo, abbo_schedule, blend_migration, printed_migration
from .abc import abc, abc_fitness, scout_index
from .base import IntermediateResult, OptimiseResult, as_bounds
from .bbo import bbo, bbo_c, bbo_c_alpha
from .ga import ga
from .pso import inertia_schedule, pso

#: name -> (function, default settings); ``variant`` chosen by ``name[variant]`` or kwarg.
ALGORITHMS: dict[str, Callable[..., OptimiseResult]] = {
    "abc": abc,
    "pso": pso,
    "abbo": abbo,
    "ga": ga,
    "bbo": bbo,
    "bbo_c": bbo_c,
    "bbo_c_alpha": bbo_c_alpha,
}

#: Published (iterations, population) per algorithm: 000_ Tables 3-4, 001_ Table 4.
PUBLISHED_SETTINGS = {
    "abc": (150, 20),
    "pso": (150, 20),
    "abbo": (400, 40),
    "ga": (400, 40),
    "bbo": (400, 40),
    "bbo_c": (400, 40),
    "bbo_c_alpha": (400, 40),
}

__all__ = [
    "ALGORITHMS",
    "PUBLISHED_SETTINGS",
    "IntermediateResult",
    "OptimiseResult",
    "abbo",
    "abbo_schedule",
    "abc",
    "abc_fitness",
    "as_bounds",
    "bbo",
    "bbo_c",
    "bbo_c_alpha",
    "blend_migration",
    "ga",
    "inertia_schedule",
    "printed_migration",
    "pso",
    "scout_index",
]
