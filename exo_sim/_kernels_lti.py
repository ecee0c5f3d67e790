"""Numba kernels of a generic LTI plant ``ẋ = A x + B u``, ``y = C x`` (lane-batched).

Flat parameter vector: ``[n, m, p, A (n·n, row-major), B (n·m), C (p·n)]`` (the three sizes
stored as floats).
"""

from __future__ import annotations

from numba import njit

from exo_sim._kernels_math import FASTMATH


@njit(cache=True, fastmath=FASTMATH, error_model="numpy")
def lti_deriv(x, u, p, out):
    """``out = A x + B u`` for states (n, W) and inputs (m, W)."""
    n = int(p[0])
    m = int(p[1])
    a0 = 3
    b0 = 3 + n * n
    for i in range(n):
        for lane in range(x.shape[1]):
            out[i, lane] = 0.0 * x[0, lane]
        for j in range(n):
            a = p[a0 + i * n + j]
            if a != 0.0:
                for lane in range(x.shape[1]):
                    out[i, lane] += a * x[j, lane]
        for j in range(m):
            b = p[b0 + i * m + j]
            if b != 0.0:
                for lane in range(x.shape[1]):
                    out[i, lane] += b * u[j, lane]


@njit(cache=True)
def lti_output(x, p, y):
    """``y = C x`` (the plant's joint positions), (p, W)."""
    n = int(p[0])
    m = int(p[1])
    n_out = int(p[2])
    c0 = 3 + n * n + n * m
    for i in range(n_out):
        for lane in range(x.shape[1]):
            acc = 0.0 * x[0, lane]
            for j in range(n):
                acc += p[c0 + i * n + j] * x[j, lane]
            y[i, lane] = acc
