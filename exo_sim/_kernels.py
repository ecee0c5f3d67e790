"""Plant-independent numba kernels: lane-batched RK4 with zero-order-hold input.

Every plant is a numba derivative kernel ``f(x, u, params, out)`` plus a flat float64
``params`` array, selected by an integer ``kind`` (``KIND_*``). States are *lane-batched*:
``x`` is (n_states, W), ``u`` (n_inputs, W), one column per candidate, so the inner loops
over the W lanes vectorise (SIMD). A single state is simply W = 1 (``Plant.step``, used by
the ROS plant node); the batched closed loop (the tuner) uses blocks of 8–64 lanes. There is
exactly one implementation of each plant law, in ``_kernels_lle``, ``_kernels_rax1`` and
``_kernels_lti``.

:func:`deriv` and :func:`output` dispatch on ``kind`` at run time; each call covers all W
lanes, so the dispatch costs nothing measurable, and the code is cached on disk (passing the
kernels as first-class functions, or making ``kind`` a literal, would defeat the cache or
re-dispatch on every Python call).

The plant kernels use ``_kernels_math.sincos`` (fdlibm polynomials, Cody-Waite reduction,
within 1 ulp of libm) because libm calls do not vectorise.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from exo_sim._kernels_lle import lle_deriv, lle_leg_deriv
from exo_sim._kernels_lti import lti_deriv, lti_output
from exo_sim._kernels_math import FASTMATH
from exo_sim._kernels_rax1 import rax1_deriv

#: Revision of the plant kernels this module's compiled code embeds. Numba's disk cache
#: (``cache=True``) is keyed on the source file of each function only, not on the files of
#: the kernels it calls: when ``_kernels_lle``/``_kernels_rax1``/``_kernels_lti``/
#: ``_kernels_contact`` change, bump this here and in ``closed_loop.py``, so that both files
#: change and their stale cached code is recompiled. 2: mechanical end stops.
KERNEL_REVISION = 2

KIND_LLE_LEG = 0
KIND_LLE = 1
KIND_RAX1 = 2
KIND_LTI = 3


@njit(cache=True)
def deriv(kind, x, u, p, out):
    """State derivative of plant ``kind`` (``KIND_*``), all lanes."""
    if kind == KIND_LLE_LEG:
        lle_leg_deriv(x, u, p, out)
    elif kind == KIND_LLE:
        lle_deriv(x, u, p, out)
    elif kind == KIND_RAX1:
        rax1_deriv(x, u, p, out)
    else:
        lti_deriv(x, u, p, out)


@njit(cache=True)
def output(kind, x, p, y):
    """Joint positions (n_joints, W) of plant ``kind``."""
    if kind == KIND_LLE_LEG or kind == KIND_RAX1:
        positions_q2(x, p, y)
    elif kind == KIND_LLE:
        positions_lle(x, p, y)
    else:
        lti_output(x, p, y)


@njit(cache=True)
def positions_q2(x, p, y):
    """Joint positions (2, W) of a two-joint mechanical state ``[q1, q2, dq1, dq2, ...]``."""
    for lane in range(x.shape[1]):
        y[0, lane] = x[0, lane]
        y[1, lane] = x[1, lane]


@njit(cache=True)
def positions_lle(x, p, y):
    """Joint positions (4, W) of the two-leg LLE state (left leg rows 0–5, right 6–11)."""
    for lane in range(x.shape[1]):
        y[0, lane] = x[0, lane]
        y[1, lane] = x[1, lane]
        y[2, lane] = x[6, lane]
        y[3, lane] = x[7, lane]


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def saturate(u, u_max, out):
    """``out = clip(u, −u_max, u_max)`` element-wise; ``u`` (m, W), ``u_max`` (m,)."""
    for j in range(u.shape[0]):
        hi = u_max[j]
        for lane in range(u.shape[1]):
            out[j, lane] = min(max(u[j, lane], -hi), hi)


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def rk4_step(kind, x, u, p, dt, substeps, k1, k2, k3, k4, xt):
    """Advance ``x`` in place by ``dt``: ``substeps`` classical RK4 steps, ``u`` held (ZOH).

    Parameters
    ----------
    kind : plant kind (``KIND_*``).
    x : (n, W) states, one column per lane; overwritten with the states at ``t + dt``.
    u : (m, W) inputs, held over the step; already saturated.
    p : flat plant parameters.
    dt : control period (s).
    substeps : RK4 sub-steps of ``h = dt / substeps`` each.
    k1, k2, k3, k4, xt : (n, W) scratch arrays.
    """
    n, w = x.shape
    h = dt / substeps
    for _ in range(substeps):
        deriv(kind, x, u, p, k1)
        for j in range(n):
            for lane in range(w):
                xt[j, lane] = x[j, lane] + 0.5 * h * k1[j, lane]
        deriv(kind, xt, u, p, k2)
        for j in range(n):
            for lane in range(w):
                xt[j, lane] = x[j, lane] + 0.5 * h * k2[j, lane]
        deriv(kind, xt, u, p, k3)
        for j in range(n):
            for lane in range(w):
                xt[j, lane] = x[j, lane] + h * k3[j, lane]
        deriv(kind, xt, u, p, k4)
        for j in range(n):
            for lane in range(w):
                x[j, lane] += (h / 6.0) * (
                    k1[j, lane] + 2.0 * k2[j, lane] + 2.0 * k3[j, lane] + k4[j, lane]
                )


@njit(cache=True)
def step_once(kind, x, u, u_max, p, dt, substeps):  # pragma: no cover - jitted
    """``Plant.step`` without its checks: ``x`` (n,), ``u`` (m,) -> new (n,) state.

    The same kernels with the same arguments as ``Plant.step`` (``saturate`` then
    ``rk4_step`` on (n, 1) columns), so the result is bit-identical. Module level with the
    plant's parameters as arguments, so the compiled code is cached on disk (a closure over
    them is compiled again in every process).
    """
    n = x.shape[0]
    m = u.shape[0]
    xs = np.empty((n, 1))
    for j in range(n):
        xs[j, 0] = x[j]
    uc = np.empty((m, 1))
    for j in range(m):
        uc[j, 0] = u[j]
    us = np.empty((m, 1))
    saturate(uc, u_max, us)
    w = np.empty((5, n, 1))
    rk4_step(kind, xs, us, p, dt, substeps, w[0], w[1], w[2], w[3], w[4])
    out = np.empty(n)
    for j in range(n):
        out[j] = xs[j, 0]
    return out
