"""Batched closed-loop simulation: plant + one PID per joint + reference (numba, parallel).

Step order (identical in the ROS node graph), for ``k = 0 … n_steps−1``::

    t_k = k·dt;  y_k = q(x_k);  u_k = pid_step(r_k, y_k)   (saturated PID output)
    record (t_k, y_k, u_k, r_k, e_k = r_k − y_k)
    x_{k+1} = plant.step(x_k, sat(u_k + d_k), dt)          (RK4, ZOH, plant.substeps)

``d_k`` is the optional input disturbance (a load at the plant input, in input units),
zero by default. Before k = 0 every controller is at rest at ``y_0`` with output ``u0``
(:func:`exo_sim.pid.pid_reset`).

:func:`simulate` returns the time series; :func:`simulate_costs` runs the same kernel and
only accumulates per-candidate costs, without (n_cand, n_steps, …) arrays (for the tuner).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields

import numba
import numpy as np
from numba import njit, prange

from exo_sim import _kernels as K
from exo_sim._kernels_math import FASTMATH
from exo_sim.errors import ConfigError, check_finite, check_range
from exo_sim.metrics import step_instant
from exo_sim.pid import (
    CFG_AW,
    CFG_TT,
    CFG_U_MAX,
    CFG_U_MIN,
    G_B,
    G_C,
    G_KD,
    G_KI,
    G_KP,
    G_N,
    PIDConfig,
    pid_initial_state,
    pid_law,
    validate_gains,
)
from exo_sim.plants.base import Plant

#: The plant-kernel revision compiled into this module's cached code: must equal
#: ``_kernels.KERNEL_REVISION`` (see there: numba's cache does not follow other files).
KERNEL_REVISION = 2

#: |y| beyond this (rad) or a non-finite state marks a candidate unstable and stops it.
DIVERGENCE_LIMIT = 100.0

# cost layout, last axis of the kernel's cost array
(
    C_ISE,
    C_IAE,
    C_ITSE,
    C_ITAE,
    C_SUM_E2,
    C_ME,
    C_SUM_AE,
    C_PEAK_DEV,
    C_T10,
    C_T90,
    C_T_SETTLE,
    C_DIST_PEAK,
    C_U_PEAK,
) = range(13)
N_COSTS = 13
SETTLING_BAND = 0.02
#: Widest SIMD block (candidates integrated together by one thread).
MAX_LANES = 64


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def _run_block(
    kind,
    params,
    substeps,
    u_max,
    gains,
    cfg,
    r,
    dt,
    x0,
    u0,
    dist,
    k_dist,
    record,
    q_out,
    u_out,
    cost,
    unstable,
    c0,
    nc,
    w,
):
    """Simulate candidates ``c0 … c0+nc−1`` as one block of ``w`` SIMD lanes.

    Lanes beyond ``nc`` repeat the last candidate and are discarded. A lane whose state
    turns non-finite or whose |y| exceeds DIVERGENCE_LIMIT is marked unstable and frozen.
    """
    n_steps, nj = r.shape
    n = x0.shape[1]
    x = np.empty((n, w))
    k1 = np.empty((n, w))
    k2 = np.empty((n, w))
    k3 = np.empty((n, w))
    k4 = np.empty((n, w))
    xt = np.empty((n, w))
    y = np.empty((nj, w))
    u = np.empty((nj, w))
    us = np.empty((nj, w))
    u_tmp = np.empty((nj, w))
    g = np.empty((nj, 6, w))
    s_i = np.empty((nj, w))
    s_d = np.empty((nj, w))
    s_ed = np.empty((nj, w))
    y0 = np.empty((nj, w))
    c = np.zeros((nj, N_COSTS, w))
    # last alive sample's integrands [e², |e|, t e², t |e|]: the trapezoidal rule is the left
    # sum with the first sample at half weight, minus half the last sample
    f_last = np.zeros((nj, 4, w))
    aw = np.empty(nj, dtype=np.int64)
    r_end = np.empty(nj)
    for lane in range(w):
        cand = c0 + min(lane, nc - 1)
        for i in range(n):
            x[i, lane] = x0[cand, i]
        for j in range(nj):
            for m in range(6):
                g[j, m, lane] = gains[cand, j, m]
    K.output(kind, x, params, y)
    for j in range(nj):
        aw[j] = int(cfg[j, CFG_AW])
        r_end[j] = r[n_steps - 1, j]
        for lane in range(w):
            cand = c0 + min(lane, nc - 1)
            i0, d0, ed0 = pid_initial_state(
                g[j, G_KP, lane], g[j, G_B, lane], g[j, G_C, lane], y[j, lane], u0[cand, j]
            )
            s_i[j, lane] = i0
            s_d[j, lane] = d0
            s_ed[j, lane] = ed0
            y0[j, lane] = y[j, lane]
            c[j, C_T10, lane] = -1.0
            c[j, C_T90, lane] = -1.0
    # per-lane step data: sign and size of each joint's step, 2 % band
    sgn = np.empty((nj, w))
    inv_sz = np.empty((nj, w))
    band = np.empty((nj, w))
    for j in range(nj):
        for lane in range(w):
            sz = r_end[j] - y0[j, lane]
            sgn[j, lane] = 1.0 if sz > 0.0 else (-1.0 if sz < 0.0 else 0.0)
            inv_sz[j, lane] = 1.0 / sz if sz != 0.0 else 0.0
            band[j, lane] = SETTLING_BAND * abs(sz)
    on = np.ones(w)  # 1.0 while the lane is alive
    n_alive = w
    for k in range(n_steps):
        t = k * dt
        K.output(kind, x, params, y)
        # divergence: |y| beyond the limit or NaN (a non-finite state reaches y in a step)
        for lane in range(w):
            if on[lane] == 0.0:
                continue
            bad = False
            for j in range(nj):
                if not abs(y[j, lane]) <= DIVERGENCE_LIMIT:
                    bad = True
            if bad:
                on[lane] = 0.0
                n_alive -= 1
                for i in range(n):
                    x[i, lane] = 0.0
                for j in range(nj):
                    y[j, lane] = 0.0
                    s_i[j, lane] = 0.0
                    s_d[j, lane] = 0.0
                    s_ed[j, lane] = 0.0
                if record and lane < nc:
                    for kk in range(k, n_steps):
                        for j in range(nj):
                            q_out[c0 + lane, kk, j] = np.nan
                            u_out[c0 + lane, kk, j] = np.nan
        if n_alive == 0:
            break
        dist_on = 1.0 if k >= k_dist else 0.0
        wdt = 0.5 * dt if k == 0 else dt  # trapezoid weights (see f_last)
        for j in range(nj):
            rk = r[k, j]
            dk = dist[k, j]
            u_lo = cfg[j, CFG_U_MIN]
            u_hi = cfg[j, CFG_U_MAX]
            tt = cfg[j, CFG_TT]
            rend = r_end[j]
            awj = aw[j]
            for lane in range(w):
                yj = y[j, lane]
                uj, _, _, d_term, ed, i_next = pid_law(
                    g[j, G_KP, lane],
                    g[j, G_KI, lane],
                    g[j, G_KD, lane],
                    g[j, G_B, lane],
                    g[j, G_C, lane],
                    g[j, G_N, lane],
                    u_lo,
                    u_hi,
                    awj,
                    tt,
                    s_i[j, lane],
                    s_d[j, lane],
                    s_ed[j, lane],
                    rk,
                    yj,
                    dt,
                )
                s_i[j, lane] = i_next
                s_d[j, lane] = d_term
                s_ed[j, lane] = ed
                u[j, lane] = uj + dk
                u_tmp[j, lane] = uj
            for lane in range(w):
                yj = y[j, lane]
                m = on[lane]
                e = rk - yj
                ae = abs(e)
                e2 = e * e
                c[j, C_ISE, lane] += m * e2 * wdt
                c[j, C_IAE, lane] += m * ae * wdt
                c[j, C_ITSE, lane] += m * t * e2 * wdt
                c[j, C_ITAE, lane] += m * t * ae * wdt
                if m > 0.0:
                    f_last[j, 0, lane] = e2
                    f_last[j, 1, lane] = ae
                    f_last[j, 2, lane] = t * e2
                    f_last[j, 3, lane] = t * ae
                c[j, C_SUM_E2, lane] += m * e2
                c[j, C_SUM_AE, lane] += m * ae
                c[j, C_ME, lane] = max(c[j, C_ME, lane], m * ae)
                c[j, C_U_PEAK, lane] = max(c[j, C_U_PEAK, lane], m * abs(u_tmp[j, lane]))
                c[j, C_DIST_PEAK, lane] = max(c[j, C_DIST_PEAK, lane], m * dist_on * ae)
                sg = sgn[j, lane]
                dev = sg * (yj - rend) + (1.0 - abs(sg)) * abs(yj - rend)
                c[j, C_PEAK_DEV, lane] = max(c[j, C_PEAK_DEV, lane], m * dev)
                frac = (yj - y0[j, lane]) * inv_sz[j, lane]
                t10 = c[j, C_T10, lane]
                c[j, C_T10, lane] = t if (t10 < 0.0 and frac >= 0.1 and m > 0.0) else t10
                t90 = c[j, C_T90, lane]
                c[j, C_T90, lane] = t if (t90 < 0.0 and frac >= 0.9 and m > 0.0) else t90
                ts = c[j, C_T_SETTLE, lane]
                c[j, C_T_SETTLE, lane] = (
                    (t + dt) if (abs(yj - rend) >= band[j, lane] and m > 0.0) else ts
                )
            if record:
                for lane in range(nc):
                    if on[lane] > 0.0:
                        q_out[c0 + lane, k, j] = y[j, lane]
                        u_out[c0 + lane, k, j] = u_tmp[j, lane]
        K.saturate(u, u_max, us)
        K.rk4_step(kind, x, us, params, dt, substeps, k1, k2, k3, k4, xt)
    for lane in range(w):
        for j in range(nj):
            c[j, C_ISE, lane] -= 0.5 * dt * f_last[j, 0, lane]
            c[j, C_IAE, lane] -= 0.5 * dt * f_last[j, 1, lane]
            c[j, C_ITSE, lane] -= 0.5 * dt * f_last[j, 2, lane]
            c[j, C_ITAE, lane] -= 0.5 * dt * f_last[j, 3, lane]
    for lane in range(nc):
        unstable[c0 + lane] = on[lane] == 0.0
        for j in range(nj):
            for m in range(N_COSTS):
                cost[c0 + lane, j, m] = c[j, m, lane]


@njit(cache=True, parallel=True, error_model="numpy")
def _closed_loop_kernel(
    kind,
    params,
    substeps,
    u_max,
    gains,
    cfg,
    r,
    dt,
    x0,
    u0,
    dist,
    k_dist,
    record,
    q_out,
    u_out,
    cost,
    unstable,
    w,
):
    n_cand = gains.shape[0]
    n_blocks = (n_cand + w - 1) // w
    for blk in prange(n_blocks):
        c0 = blk * w
        _run_block(
            kind,
            params,
            substeps,
            u_max,
            gains,
            cfg,
            r,
            dt,
            x0,
            u0,
            dist,
            k_dist,
            record,
            q_out,
            u_out,
            cost,
            unstable,
            c0,
            min(w, n_cand - c0),
            w,
        )


# ---------------------------------------------------------------------------- results
@dataclass
class ClosedLoopResult:
    """Time series of a batched closed-loop run.

    Attributes
    ----------
    t : (n_steps,) s.   q : (n_cand, n_steps, n_joints) joint positions y_k (rad).
    u : (n_cand, n_steps, n_joints) saturated controller outputs u_k.
    r : (n_steps, n_joints) references.   e : (n_cand, n_steps, n_joints) ``r − q``.
    unstable : (n_cand,) True where the run diverged (series are NaN from then on).
    joint_names : joint order of the last axis.
    """

    t: np.ndarray
    q: np.ndarray
    u: np.ndarray
    r: np.ndarray
    e: np.ndarray
    unstable: np.ndarray
    joint_names: tuple[str, ...]


@dataclass
class ClosedLoopCosts:
    """Per-candidate, per-joint costs, each (n_cand, n_joints); from :func:`simulate_costs`.

    Every metric is the definition of :mod:`exo_sim.metrics`, computed on the fly on the
    samples ``t_k = k·dt`` of :func:`simulate`: the integrals by the trapezoidal rule
    (:func:`~exo_sim.metrics.iae` ...), ``rmse``, ``me``, ``ae`` over the samples, and for a
    step reference (constant over the run: a step at t = 0 from ``y_0`` to ``r``)
    ``overshoot`` in % of the step, ``rise_time`` 10→90 % and ``settling_time`` (the first
    sample after the last one outside the ±2 % band) as :func:`~exo_sim.metrics.step_info`
    gives them: inf if never reached / not settled within the run. Joints whose step is 0,
    or whose reference is not constant (:func:`~exo_sim.metrics.step_instant` ≠ 0), get
    NaN overshoot/rise/settling. Unstable candidates get inf.

    ``disturbance_peak`` is max |e| from the first sample with a non-zero disturbance on.
    """

    ise: np.ndarray
    iae: np.ndarray
    itse: np.ndarray
    itae: np.ndarray
    rmse: np.ndarray
    me: np.ndarray
    ae: np.ndarray
    overshoot: np.ndarray
    peak_deviation: np.ndarray
    rise_time: np.ndarray
    settling_time: np.ndarray
    disturbance_peak: np.ndarray
    u_peak: np.ndarray
    unstable: np.ndarray

    def as_dict(self) -> dict[str, np.ndarray]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


# ---------------------------------------------------------------------------- inputs
def _pid_configs(plant: Plant, pid_config) -> np.ndarray:
    nj = plant.n_joints
    if pid_config is None:
        cfgs = [PIDConfig.symmetric(lim.u_max) for lim in plant.limits]
    elif isinstance(pid_config, PIDConfig):
        cfgs = [pid_config] * nj
    else:
        cfgs = list(pid_config)
        if len(cfgs) != nj or not all(isinstance(c, PIDConfig) for c in cfgs):
            raise ConfigError("pid_config", f"must be a PIDConfig or {nj} PIDConfig objects")
    return np.array([c.as_array() for c in cfgs])


def _prepare(plant: Plant, gains, r, dt, x0, u0, pid_config, disturbance):
    nj, n = plant.n_joints, plant.n_states
    g = np.asarray(check_finite("gains", gains), dtype=float)
    if g.ndim == 2 and g.shape == (nj, 6):
        g = g[None]
    if g.ndim != 3 or g.shape[1:] != (nj, 6):
        raise ConfigError("gains", f"has shape {g.shape}, expected (n_cand, {nj}, 6)")
    # vectorised bounds check (per-row validate_gains cost as much CPU as the kernel for the
    # tuner's 32-40 candidate batches); the first bad entry is re-checked by validate_gains
    # for the usual message
    lo = np.array([0, 0, 0, 0, 0, 0.0])
    hi = np.array([1e4, 1e4, 1e4, 1, 1, 1e5])
    bad = (g < lo) | (g > hi) | (g[..., 5:6] <= 0).repeat(6, axis=-1) * (np.arange(6) == 5)
    if np.any(bad):
        c, j, m = np.argwhere(bad)[0]
        validate_gains(g[c, j], plant.joint_names[j])
    n_cand = g.shape[0]
    r = np.asarray(check_finite("r", r), dtype=float)
    if r.ndim == 1 and nj == 1:
        r = r[:, None]
    if r.ndim != 2 or r.shape[1] != nj or r.shape[0] < 1:
        raise ConfigError("r", f"has shape {r.shape}, expected (n_steps, {nj})")
    dt = float(check_range("dt", dt, 1e-7, 1.0))
    if x0 is None:
        x0 = plant.initial_state()
    x0 = np.asarray(check_finite("x0", x0), dtype=float)
    if x0.shape == (n,):
        x0 = np.broadcast_to(x0, (n_cand, n))
    if x0.shape != (n_cand, n):
        raise ConfigError("x0", f"has shape {x0.shape}, expected ({n},) or ({n_cand}, {n})")
    u0 = np.zeros(nj) if u0 is None else np.asarray(check_finite("u0", u0), dtype=float)
    if u0.shape == (nj,):
        u0 = np.broadcast_to(u0, (n_cand, nj))
    if u0.shape != (n_cand, nj):
        raise ConfigError("u0", f"has shape {u0.shape}, expected ({nj},) or ({n_cand}, {nj})")
    if disturbance is None:
        dist = np.zeros((r.shape[0], nj))
        k_dist = r.shape[0]
    else:
        dist = np.asarray(check_finite("disturbance", disturbance), dtype=float)
        if dist.shape != r.shape:
            raise ConfigError("disturbance", f"has shape {dist.shape}, expected {r.shape}")
        on = np.flatnonzero(np.any(dist != 0.0, axis=1))
        k_dist = int(on[0]) if on.size else r.shape[0]
    cfg = _pid_configs(plant, pid_config)
    return (
        np.ascontiguousarray(g),
        np.ascontiguousarray(r),
        dt,
        np.ascontiguousarray(x0),
        np.ascontiguousarray(u0),
        np.ascontiguousarray(dist),
        k_dist,
        cfg,
    )


def lanes_for(n_cand: int) -> int:
    """SIMD lanes per block: enough blocks for every thread, 8 ≤ lanes ≤ MAX_LANES.

    Wide blocks amortise the vector-loop overhead (≈ 30 ns per lane-derivative at 8 lanes,
    ≈ 9 ns at 64 on this machine's AVX-512 cores).
    """
    per_thread = -(-n_cand // max(1, numba.get_num_threads()))
    return int(min(MAX_LANES, max(8, 8 * (-(-per_thread // 8)))))


def _run(plant, g, r, dt, x0, u0, dist, k_dist, cfg, record):
    n_cand, nj = g.shape[0], plant.n_joints
    n_steps = r.shape[0]
    shape = (n_cand, n_steps, nj) if record else (1, 1, 1)
    q_out = np.empty(shape)
    u_out = np.empty(shape)
    cost = np.empty((n_cand, nj, N_COSTS))
    unstable = np.zeros(n_cand, dtype=np.bool_)
    _closed_loop_kernel(
        plant.kind,
        plant.params,
        plant.substeps,
        plant.u_max,
        g,
        cfg,
        r,
        dt,
        x0,
        u0,
        dist,
        k_dist,
        record,
        q_out,
        u_out,
        cost,
        unstable,
        lanes_for(n_cand),
    )
    return q_out, u_out, cost, unstable


def simulate(
    plant: Plant, gains, r, dt: float, x0=None, *, u0=None, pid_config=None, disturbance=None
) -> ClosedLoopResult:
    """Closed-loop time series for a batch of gain sets.

    Parameters
    ----------
    plant : any :class:`~exo_sim.plants.base.Plant`.
    gains : (n_cand, n_joints, 6) ``[Kp, Ki, Kd, b, c, N]`` per joint (a single (n_joints, 6)
        set is accepted).
    r : (n_steps, n_joints) reference positions r_k (rad).
    dt : control period (s).
    x0 : initial plant state, (n_states,) or (n_cand, n_states); default ``initial_state()``.
    u0 : controller output before k = 0, (n_joints,) or (n_cand, n_joints); default 0.
    pid_config : PIDConfig for all joints, or one per joint; default ±u_max, clamping.
    disturbance : (n_steps, n_joints) input disturbance d_k added to u_k (input units).
    """
    g, r, dt, x0, u0, dist, k_dist, cfg = _prepare(
        plant, gains, r, dt, x0, u0, pid_config, disturbance
    )
    q, u, _, unstable = _run(plant, g, r, dt, x0, u0, dist, k_dist, cfg, True)
    t = np.arange(r.shape[0]) * dt
    return ClosedLoopResult(
        t=t, q=q, u=u, r=r, e=r[None] - q, unstable=unstable, joint_names=plant.joint_names
    )


def simulate_costs(
    plant: Plant, gains, r, dt: float, x0=None, *, u0=None, pid_config=None, disturbance=None
) -> ClosedLoopCosts:
    """Same run as :func:`simulate`, returning only per-candidate costs (O(n_cand) memory)."""
    g, r, dt, x0, u0, dist, k_dist, cfg = _prepare(
        plant, gains, r, dt, x0, u0, pid_config, disturbance
    )
    _, _, c, unstable = _run(plant, g, r, dt, x0, u0, dist, k_dist, cfg, False)
    n_steps = r.shape[0]
    step = r[-1][None, :] - x0_positions(plant, x0)
    with np.errstate(invalid="ignore", divide="ignore"):
        zero = step == 0.0
        overshoot = np.where(
            zero, np.nan, 100.0 * np.maximum(c[..., C_PEAK_DEV], 0.0) / np.abs(step)
        )
        rise = np.where(
            (c[..., C_T10] >= 0) & (c[..., C_T90] >= 0), c[..., C_T90] - c[..., C_T10], np.inf
        )
        rise = np.where(zero, np.nan, rise)
        t_end = n_steps * dt
        settle = np.where(c[..., C_T_SETTLE] >= t_end - 0.5 * dt, np.inf, c[..., C_T_SETTLE])
        settle = np.where(zero, np.nan, settle)
        # step metrics are defined for a step reference only (a constant r: the step at 0)
        not_step = np.array([step_instant(r[:, jj]) != 0 for jj in range(r.shape[1])])[None, :]
        overshoot = np.where(not_step, np.nan, overshoot)
        rise = np.where(not_step, np.nan, rise)
        settle = np.where(not_step, np.nan, settle)
    out = ClosedLoopCosts(
        ise=c[..., C_ISE].copy(),
        iae=c[..., C_IAE].copy(),
        itse=c[..., C_ITSE].copy(),
        itae=c[..., C_ITAE].copy(),
        rmse=np.sqrt(c[..., C_SUM_E2] / n_steps),
        me=c[..., C_ME].copy(),
        ae=c[..., C_SUM_AE] / n_steps,
        overshoot=overshoot,
        peak_deviation=c[..., C_PEAK_DEV].copy(),
        rise_time=rise,
        settling_time=settle,
        disturbance_peak=np.where(k_dist < n_steps, c[..., C_DIST_PEAK], np.nan),
        u_peak=c[..., C_U_PEAK].copy(),
        unstable=unstable,
    )
    for name in (
        "ise",
        "iae",
        "itse",
        "itae",
        "rmse",
        "me",
        "ae",
        "overshoot",
        "peak_deviation",
        "rise_time",
        "settling_time",
        "disturbance_peak",
    ):
        getattr(out, name)[unstable] = np.inf
    return out


def x0_positions(plant: Plant, x0: np.ndarray) -> np.ndarray:
    """(n_cand, n_joints) positions of a batch of initial states."""
    return np.array([plant.positions(x) for x in np.atleast_2d(x0)])


def stack_gains(per_joint: Sequence) -> np.ndarray:
    """(1, n_joints, 6) gains array from one gain set per joint (PIDGains or 6 values)."""
    rows = [g.as_array() if hasattr(g, "as_array") else np.asarray(g, float) for g in per_joint]
    return np.array(rows)[None]
