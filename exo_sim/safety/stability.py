"""Stability of a gain set: the sampled loop of one joint (exo_sim.robustness)."""

from __future__ import annotations

import numpy as np


def pid_loop_matrix(A, B, C, joint: int, gains, dt: float) -> np.ndarray:
    """Discrete closed-loop matrix of one joint under the ``exo_sim.pid`` law, r = 0:
    :func:`exo_sim.robustness.pid_loop_matrix` (the one implementation)."""
    from exo_sim import robustness

    return robustness.pid_loop_matrix(A, B, C, joint, gains, dt)


def loop_growth_rate(A, B, C, joint: int, gains, dt: float) -> float:
    """``ln(rho) / dt`` (1/s) of the sampled loop of ``joint``: < 0 stable, > 0 unstable
    (:func:`exo_sim.robustness.discrete_growth_rate`, the one implementation; the other
    joints are held at their operating point, their decoupled modes do not count).

    A growth rate of ``s`` multiplies the amplitude of the slowest mode by ``e^s`` per second.
    """
    from exo_sim import robustness

    return robustness.discrete_growth_rate(A, B, C, joint, gains, dt)


def plant_loop_growth_rate(plant, joint: int, gains, dt: float, q0=None) -> float:
    """:func:`loop_growth_rate` of ``plant`` linearised at rest at ``q0`` (default: the
    ROM point nearest 0), with the plant's ``linearise``/``equilibrium_*`` methods."""
    if q0 is None:
        q0 = [min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits]
    from exo_sim import robustness

    A, B, C = robustness.linearise_at(plant, np.asarray(q0, dtype=float))
    return loop_growth_rate(A, B, C, joint, gains, dt)
