"""Ziegler-Nichols tuning from the ultimate gain ``Ku`` and period ``Tu``, found by
closed-loop simulation with P control (docs/models.md#zn).

The search is a bracketing on a geometric grid of P gains, each grid simulated in one
batched call of the shared closed-loop engine:

1. Simulate a small step under ``u = K (r − y)`` for every ``K`` of the grid.
2. Classify each run by the growth of its oscillation: the peak deviation from the mean in
   the last quarter of the record over the one in the quarter before (``> 1``: unstable).
3. The first unstable ``K`` after a stable one brackets ``Ku``; refine the bracket on a new
   grid until its relative width is below ``rtol``; ``Ku`` is interpolated where the log of
   the growth ratio crosses 0.
4. ``Tu`` is the mean spacing of the upward mean crossings at ``K = Ku``.

``Ku`` does not exist when the loop is stable for every gain up to ``k_max`` (phase never
reaches −180°), or when it is not stable even at ``k_min`` (e.g. a double integrator or an
undamped oscillator under P control, such as both RAX-1 linear joints). Then no gains are
returned, only the reason.

Classic rule: ``Kp = 0.6 Ku``, ``Ti = Tu/2``, ``Td = Tu/8``, i.e. ``Ki = 1.2 Ku/Tu`` and
``Kd = 0.075 Ku Tu`` (MATLAB form, ``b = c = 1``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import cast

import numpy as np

from exo_sim.errors import ConfigError

from .optimisers.base import check_float, check_int


@dataclass(frozen=True)
class UltimateResult:
    """Outcome of the ultimate-gain search.

    Attributes
    ----------
    exists : bool
        Whether a stability boundary was found in ``[k_min, k_max]``.
    ku, tu : float or None
        Ultimate gain and period (s), ``None`` when ``exists`` is False.
    message : str
        How it was found, or why it does not exist.
    k_range : tuple of float
        The searched ``(k_min, k_max)``.
    n_sim : int
        Closed-loop simulations run.
    """

    exists: bool
    ku: float | None
    tu: float | None
    message: str
    k_range: tuple[float, float]
    n_sim: int


@dataclass(frozen=True)
class ZNResult:
    """Ziegler-Nichols gains with the ``Ku``, ``Tu`` they come from.

    ``gains`` is the MATLAB-form vector ``[Kp, Ki, Kd, b, c, N]``, or ``None`` when ``Ku``
    does not exist.
    """

    ultimate: UltimateResult
    gains: np.ndarray | None

    @property
    def exists(self) -> bool:
        return self.ultimate.exists


def zn_gains(ku: float, tu: float) -> tuple[float, float, float]:
    """Classic Ziegler-Nichols PID: ``(Kp, Ki, Kd)`` from ``Ku`` and ``Tu``."""
    ku = check_float("ku", ku, 1e-300, np.inf)
    tu = check_float("tu", tu, 1e-300, np.inf)
    kp = 0.6 * ku
    return kp, kp / (tu / 2.0), kp * tu / 8.0


def growth_ratio(y: np.ndarray) -> np.ndarray:
    """Oscillation growth of each response row: peak |y − mean| in the last quarter over
    the quarter before (0 if the last quarter is flat to 1e-9 of max |y|). Non-finite
    responses give ``inf``."""
    y = np.asarray(y, dtype=float)
    n = y.shape[-1]
    q2, q3 = n // 2, (3 * n) // 4
    with np.errstate(invalid="ignore", over="ignore"):
        mean = np.mean(y[..., q2:], axis=-1, keepdims=True)
        a1 = np.max(np.abs(y[..., q2:q3] - mean), axis=-1)
        a2 = np.max(np.abs(y[..., q3:] - mean), axis=-1)
        ratio = a2 / np.maximum(a1, 1e-300)
        # a response that has settled to rounding level is stable, whatever the ratio says
        settled = a2 <= 1e-9 * np.max(np.abs(y), axis=-1)
    bad = ~np.all(np.isfinite(y), axis=-1)
    ratio = np.where(settled, 0.0, ratio)
    return np.where(bad | ~np.isfinite(ratio), np.inf, ratio)


def oscillation_period(y: np.ndarray, dt: float) -> float:
    """Mean spacing (s) of the upward mean crossings in the second half of ``y``; ``nan``
    with fewer than two crossings."""
    z = y[y.size // 2 :]
    z = z - z.mean()
    i = np.nonzero((z[:-1] < 0) & (z[1:] >= 0))[0]
    if i.size < 2:
        return float("nan")
    tc = (i + z[i] / (z[i] - z[i + 1])) * dt  # linear interpolation of the crossing
    return float(np.mean(np.diff(tc)))


def find_ultimate(
    response: Callable[[np.ndarray], np.ndarray],
    dt: float,
    *,
    k_min: float = 1e-3,
    k_max: float = 1e4,
    n_grid: int = 16,
    rtol: float = 1e-4,
    max_rounds: int = 12,
) -> UltimateResult:
    """Find ``Ku`` and ``Tu`` of a P-controlled loop.

    Parameters
    ----------
    response : callable
        ``response(K)`` with ``K`` of shape ``(n,)`` returns the closed-loop outputs
        ``(n, n_steps)`` under ``u = K (r − y)`` for a step ``r`` (one batched simulation).
    dt : float
        Sample time of the responses, s.
    k_min, k_max : float
        Searched gain range (geometric grid).
    n_grid : int
        Gains per batched simulation.
    rtol : float
        Relative width of the final bracket.
    max_rounds : int
        Maximum number of refinement rounds.

    Returns
    -------
    UltimateResult
    """
    dt = check_float("dt", dt, 1e-9, 10.0)
    k_min = check_float("k_min", k_min, 1e-12, np.inf)
    k_max = check_float("k_max", k_max, k_min * (1 + 1e-9), np.inf)
    n_grid = check_int("n_grid", n_grid, 3, 10_000)
    rtol = check_float("rtol", rtol, 1e-12, 1.0)
    max_rounds = check_int("max_rounds", max_rounds, 1, 100)
    rng = (k_min, k_max)
    ks = np.geomspace(k_min, k_max, n_grid)
    g = growth_ratio(response(ks))
    n_sim = n_grid
    unstable = g >= 1.0
    if unstable[0]:
        return UltimateResult(
            False,
            None,
            None,
            f"the P loop is not stable even at K = {k_min:g} (growth ratio "
            f"{g[0]:.4g}); no stability boundary, Ku does not exist",
            rng,
            n_sim,
        )
    if not unstable.any():
        return UltimateResult(
            False,
            None,
            None,
            f"the P loop is stable for every K up to {k_max:g} (growth ratio "
            f"{g[-1]:.4g}); Ku does not exist in the searched range",
            rng,
            n_sim,
        )
    i = int(np.argmax(unstable))
    lo, hi, glo, ghi = ks[i - 1], ks[i], g[i - 1], g[i]
    for _ in range(max_rounds):
        if hi / lo - 1.0 <= rtol:
            break
        ks = np.geomspace(lo, hi, n_grid)[1:-1]
        gk = growth_ratio(response(ks))
        n_sim += ks.size
        un = gk >= 1.0
        j = int(np.argmax(un)) if un.any() else ks.size
        new_lo = ks[j - 1] if j > 0 else lo
        new_glo = gk[j - 1] if j > 0 else glo
        new_hi = ks[j] if j < ks.size else hi
        new_ghi = gk[j] if j < ks.size else ghi
        lo, hi, glo, ghi = new_lo, new_hi, new_glo, new_ghi
    # interpolate log(growth) = 0 between the bracket ends (log K axis)
    if np.isfinite(ghi) and ghi > 0 and glo > 0 and np.log(ghi) != np.log(glo):
        s = -np.log(glo) / (np.log(ghi) - np.log(glo))
        ku = float(np.exp(np.log(lo) + s * (np.log(hi) - np.log(lo))))
    else:
        ku = float(np.sqrt(lo * hi))
    y = np.asarray(response(np.array([ku])))[0]
    n_sim += 1
    tu = oscillation_period(y, dt)
    if not np.isfinite(tu):
        return UltimateResult(
            False,
            ku,
            None,
            f"stability boundary near K = {ku:.6g} but no "
            "sustained oscillation to measure Tu (lengthen t_final)",
            rng,
            n_sim,
        )
    return UltimateResult(
        True,
        ku,
        tu,
        f"Ku = {ku:.6g} bracketed to [{lo:.6g}, {hi:.6g}], "
        f"Tu = {tu:.6g} s from the mean crossings at Ku",
        rng,
        n_sim,
    )


def p_response(
    plant,
    joint: str,
    *,
    dt: float = 1e-3,
    t_final: float = 60.0,
    step: float = 0.01,
    hold_gains=None,
    n_filter: float = 100.0,
    x0=None,
) -> Callable[[np.ndarray], np.ndarray]:
    """Build ``response(K)`` for :func:`find_ultimate` on one joint of ``plant``.

    The joint gets ``u = K (r − y)`` and a step of ``step`` rad from its initial position;
    the plant's other joints are held at their initial positions by ``hold_gains``
    (``(n_joints, 6)`` MATLAB-form gains; rows of the tuned joint are ignored).
    Uses the shared engine :func:`exo_sim.closed_loop.simulate`.
    """
    from exo_sim.closed_loop import simulate
    from exo_sim.pid import PIDConfig

    names = tuple(plant.joint_names)
    if joint not in names:
        raise ConfigError("joint", f"= {joint!r} is not one of {', '.join(names)}")
    j = names.index(joint)
    nj = len(names)
    n = int(round(check_float("t_final", t_final, dt, 1e5) / dt))
    x0 = plant.initial_state() if x0 is None else np.asarray(x0, dtype=float)
    q0 = np.asarray(plant.positions(x0), dtype=float)
    r = np.tile(q0, (n, 1))
    r[:, j] += step
    base = np.zeros((nj, 6)) if hold_gains is None else np.array(hold_gains, dtype=float)
    base[:, 3:5] = np.where(base[:, 3:5] == 0, 1.0, base[:, 3:5])
    base[:, 5] = np.where(base[:, 5] <= 0, n_filter, base[:, 5])

    # The controller output is limited like the plant input (an unlimited plant, e.g. a
    # bare LTIPlant, gets a finite but huge limit the PID config accepts).
    cfg = [PIDConfig.symmetric(min(float(lim.u_max), 1e12)) for lim in plant.limits]

    def response(ks: np.ndarray) -> np.ndarray:
        g = np.repeat(base[None], ks.size, axis=0)
        g[:, j, :] = [0.0, 0.0, 0.0, 1.0, 1.0, n_filter]
        g[:, j, 0] = ks
        res = simulate(plant, g, r, dt, x0, pid_config=cfg)
        return np.asarray(res.q)[:, :, j]

    return response


def ziegler_nichols(
    plant,
    joint: str,
    *,
    dt: float = 1e-3,
    t_final: float = 60.0,
    step: float = 0.01,
    hold_gains=None,
    n_filter: float = 100.0,
    k_min: float = 1e-3,
    k_max: float = 1e4,
    rtol: float = 1e-4,
) -> ZNResult:
    """Ziegler-Nichols on one joint of ``plant``: ``Ku``, ``Tu`` and the classic gains.

    See :func:`p_response` and :func:`find_ultimate` for the parameters. ``gains`` is
    ``None`` when ``Ku`` does not exist; nothing is invented.
    """
    resp = p_response(
        plant, joint, dt=dt, t_final=t_final, step=step, hold_gains=hold_gains, n_filter=n_filter
    )
    ult = find_ultimate(resp, dt, k_min=k_min, k_max=k_max, rtol=rtol)
    if not ult.exists:
        return ZNResult(ult, None)
    kp, ki, kd = zn_gains(cast(float, ult.ku), cast(float, ult.tu))  # set when it exists
    return ZNResult(ult, np.array([kp, ki, kd, 1.0, 1.0, n_filter]))
