"""Vectorisable math helpers shared by the plant kernels (no plant knowledge here)."""

from __future__ import annotations

import numpy as np
from numba import njit

#: LLVM fast-math flags for the kernels: FMA contraction and reciprocal division only; no
#: reassociation (it would break the Cody-Waite reduction) and no finite-math assumptions
#: (the divergence check needs NaN/inf). Kernels also use ``error_model="numpy"``: without
#: it every division carries a ZeroDivisionError exit, which stops LLVM vectorising the
#: loops over lanes.
FASTMATH = {"contract", "arcp", "nsz"}

_TWO_OVER_PI = 6.36619772367581382433e-01
_PIO2_1 = 1.57079632673412561417e00  # first 33 bits of pi/2
_PIO2_2 = 6.07710050630396597660e-11  # next 33 bits
_PIO2_3 = 2.02226624871116645580e-21  # next 33 bits
_S1, _S2, _S3 = -1.66666666666666324348e-01, 8.33333333332248946124e-03, -1.98412698298579493134e-04
_S4, _S5, _S6 = 2.75573137070700676789e-06, -2.50507602534068634195e-08, 1.58969099521155010221e-10
_C1, _C2, _C3 = 4.16666666666666019037e-02, -1.38888888888741095749e-03, 2.48015872894767294178e-05
_C4, _C5, _C6 = -2.75573143513906633035e-07, 2.08757232129817482790e-09, -1.13596475577881948265e-11


@njit(cache=True, fastmath=FASTMATH, error_model="numpy", inline="always")
def sincos(x):
    """``(sin x, cos x)``, branch-free (vectorisable); accurate for |x| < 1e5.

    fdlibm kernel polynomials on [−π/4, π/4] after a three-part Cody-Waite reduction by
    multiples of π/2. Works for complex ``x`` (the quadrant is taken from ``x.real``).
    """
    n = np.floor(x.real * _TWO_OVER_PI + 0.5)
    r = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
    z = r * r
    sr = r + r * z * (_S1 + z * (_S2 + z * (_S3 + z * (_S4 + z * (_S5 + z * _S6)))))
    cr = 1.0 - 0.5 * z + z * z * (_C1 + z * (_C2 + z * (_C3 + z * (_C4 + z * (_C5 + z * _C6)))))
    q = n - 4.0 * np.floor(n * 0.25)  # quadrant 0..3
    odd = q - 2.0 * np.floor(q * 0.5)  # 1 in quadrants 1, 3
    s_sign = 1.0 - 2.0 * np.floor(q * 0.5)  # −1 in quadrants 2, 3
    q1 = q + 1.0
    c_sign = 1.0 - 2.0 * (np.floor(q1 * 0.5) - 2.0 * np.floor(q1 * 0.25))  # −1 in 1, 2
    s = s_sign * (sr + odd * (cr - sr))
    c = c_sign * (cr + odd * (sr - cr))
    return s, c


@njit(cache=True, error_model="numpy", inline="always")
def clip_sym(t, limit):
    """Clip ``t`` to ``[-limit, limit]``; branch-free, complex-step safe (zero slope when
    clipped). Exact (returns ``t`` itself) inside the limits."""
    tr = t.real
    inside = 1.0 if abs(tr) <= limit else 0.0
    edge = limit if tr > 0.0 else -limit
    return inside * t + (1.0 - inside) * edge
