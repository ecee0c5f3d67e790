"""Numba kernels of the mechanical end stops: a stiff, damped one-sided contact per joint.

At each joint's limits ``lo < hi`` (rad) the mechanism meets a hard stop, modelled as a
spring ``k`` (N·m/rad) and damper ``c`` (N·m·s/rad) in parallel that can only push
(Kelvin-Voigt without adhesion)::

    above hi:  δ = q − hi > 0,   τ_stop = −max(k δ + c q̇, 0)
    below lo:  δ = lo − q > 0,   τ_stop = +max(k δ − c q̇, 0)
    inside:    τ_stop = 0 (and nothing is added: the dynamics are bit for bit those
               without stops)

The spring stores ``V = ½ k δ²`` (:func:`end_stop_energy`). With ``F = max(k δ + c δ̇, 0)``
the power into the joint is ``−F δ̇`` and ``d(E + V)/dt = −(F − k δ) δ̇ ≤ 0``: the contact
never adds energy, and dissipates it through the damper (``docs/models.md``).

Works for complex states (complex-step linearisation): the contact is decided on ``.real``.
"""

from __future__ import annotations

from numba import njit


@njit(cache=True, inline="always")
def end_stop_torque(q, dq, lo, hi, k, c):
    """Torque (N·m) of the end stops at ``lo``/``hi`` (rad) on a joint at ``q``, ``dq``.

    Zero (of ``q``'s type) inside ``[lo, hi]``; see the module docstring.
    """
    t = 0.0 * q
    if q.real > hi:
        f = k * (q - hi) + c * dq
        if f.real > 0.0:
            t = -f
    elif q.real < lo:
        f = k * (lo - q) - c * dq
        if f.real > 0.0:
            t = f
    return t


@njit(cache=True, inline="always")
def end_stop_energy(q, lo, hi, k):
    """Energy (J) stored in the end-stop spring of a joint at ``q``: ``½ k δ²``, 0 inside."""
    if q > hi:
        return 0.5 * k * (q - hi) ** 2
    if q < lo:
        return 0.5 * k * (lo - q) ** 2
    return 0.0
