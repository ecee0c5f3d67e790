"""Discrete 2-DOF PID law (``000_…`` eq. 11, MATLAB form), one kernel for every user.

Continuous law::

    u = Kp (b r − y) + Ki/s (r − y) + Kd · N s/(s + N) · (c r − y)

Gains vector layout everywhere: ``[Kp, Ki, Kd, b, c, N]`` (:data:`GAIN_NAMES`).

Discretisation at period ``dt`` (step ``k``)::

    P_k = Kp (b r_k − y_k)
    D_k = (D_{k−1} + Kd N (ed_k − ed_{k−1})) / (1 + N dt),   ed = c r − y   (backward Euler)
    v_k = P_k + I_k + D_k,      u_k = clip(v_k, u_min, u_max)
    I_{k+1} = I_k + Ki dt e_k  [+ anti-windup]                              (forward Euler)

The derivative filter pole ``1/(1 + N dt)`` lies in (0, 1) for every ``N dt > 0``, so it is
stable for any N. Anti-windup: ``clamping`` (no integration while saturated in the direction
that deepens saturation), ``back_calculation`` (``+ dt (u_k − v_k)/Tt``), or ``none``.

Controller state ``[I, D, ed_prev, r_prev, y_prev]``; a reset puts the loop "at rest at
``y0``" (``r_{−1} = y_{−1} = y0``), so a reference step at k = 0 gives the same derivative
kick as a continuous step response from rest.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from exo_sim.errors import ConfigError, check_choice, check_finite, check_range

#: Names of the gain vector's entries, in order: the one definition (``exo_msgs_py.topics``
#: re-exports it; parameter names ``gains.<joint>.<name>``, gains YAML keys).
GAIN_NAMES: tuple[str, ...] = ("kp", "ki", "kd", "b", "c", "n")
#: Allowed closed ranges of each gain; N must in addition be > 0.
GAIN_BOUNDS = {"kp": (0.0, 1e4), "ki": (0.0, 1e4), "kd": (0.0, 1e4), "b": (0.0, 1.0),
               "c": (0.0, 1.0), "n": (0.0, 1e5)}
ANTI_WINDUP = ("clamping", "back_calculation", "none")
AW_NONE, AW_CLAMPING, AW_BACK_CALCULATION = 0, 1, 2
_AW_CODE = {"none": AW_NONE, "clamping": AW_CLAMPING, "back_calculation": AW_BACK_CALCULATION}

# layouts of the kernel arrays
G_KP, G_KI, G_KD, G_B, G_C, G_N = range(6)
CFG_U_MIN, CFG_U_MAX, CFG_AW, CFG_TT = range(4)
S_I, S_D, S_ED, S_R, S_Y = range(5)
T_P, T_I, T_D, T_V, T_U, T_SAT = range(6)
N_CFG, N_STATE, N_TERMS = 4, 5, 6


# ---------------------------------------------------------------------------- kernels
@njit(cache=True, error_model="numpy")
def tracking_time(kp, ki, kd, tt, dt):
    """Back-calculation tracking time Tt (s): ``tt`` if > 0, else √(Ti·Td) (Ti if Td = 0).

    ``Ti = Kp/Ki``, ``Td = Kd/Kp`` (MATLAB-form Kd); 1 s if Kp or Ki is 0; never below dt.
    """
    if tt <= 0.0:
        if kp > 0.0 and ki > 0.0:
            ti = kp / ki
            td = kd / kp
            tt = np.sqrt(ti * td) if td > 0.0 else ti
        else:
            tt = 1.0
    return max(tt, dt)


@njit(cache=True, error_model="numpy")
def pid_law(kp, ki, kd, b, c, n, u_min, u_max, aw, tt, i_state, d_prev, ed_prev, r, y, dt):
    """The discrete 2-DOF PID law on scalars (pure function; see the module docstring).

    Returns
    -------
    (u, v, p_term, d_term, ed, i_next) : saturated output, unsaturated output, P and D terms,
        ``ed = c r − y`` and the integrator state for the next step. The I term of this step
        is ``i_state``.
    """
    e = r - y
    p_term = kp * (b * r - y)
    ed = c * r - y
    d_term = (d_prev + kd * n * (ed - ed_prev)) / (1.0 + n * dt)
    v = p_term + i_state + d_term
    u = v
    if u > u_max:
        u = u_max
    elif u < u_min:
        u = u_min
    d_i = ki * e * dt
    if aw == AW_CLAMPING:
        if u != v and d_i * (v - u) > 0.0:
            d_i = 0.0
    elif aw == AW_BACK_CALCULATION:
        d_i += dt * (u - v) / tracking_time(kp, ki, kd, tt, dt)
    return u, v, p_term, d_term, ed, i_state + d_i


@njit(cache=True, error_model="numpy")
def pid_step(g, cfg, s, r, y, dt, terms):
    """One step of the discrete 2-DOF PID; updates state ``s`` in place, returns ``u``.

    Parameters
    ----------
    g : (6,) gains ``[Kp, Ki, Kd, b, c, N]``.
    cfg : (4,) ``[u_min, u_max, anti_windup code, Tt]`` (``AW_*`` codes; Tt ≤ 0 = auto).
    s : (5,) state ``[I, D, ed_prev, r_prev, y_prev]``.
    r, y : reference and measurement at this step.
    dt : control period (s).
    terms : (6,) receives ``[P, I, D, v (unsaturated), u, saturated (0/1)]``.
    """
    i_term = s[S_I]
    u, v, p_term, d_term, ed, i_next = pid_law(
        g[G_KP], g[G_KI], g[G_KD], g[G_B], g[G_C], g[G_N], cfg[CFG_U_MIN], cfg[CFG_U_MAX],
        int(cfg[CFG_AW]), cfg[CFG_TT], i_term, s[S_D], s[S_ED], r, y, dt)
    s[S_I] = i_next
    s[S_D] = d_term
    s[S_ED] = ed
    s[S_R] = r
    s[S_Y] = y
    terms[T_P] = p_term
    terms[T_I] = i_term
    terms[T_D] = d_term
    terms[T_V] = v
    terms[T_U] = u
    terms[T_SAT] = 1.0 if u != v else 0.0
    return u


@njit(cache=True, error_model="numpy")
def pid_initial_state(kp, b, c, y0, u0):
    """``(I, D, ed_prev)`` of a controller at rest at ``y0`` with output ``u0``.

    "At rest" means ``r = y = y0`` before the first step, so ``u = P + I = u0`` there.
    """
    return u0 - kp * (b - 1.0) * y0, 0.0, (c - 1.0) * y0


@njit(cache=True, error_model="numpy")
def pid_reset(g, s, y0, u0):
    """Put the controller state ``s`` at rest at ``y0`` with output ``u0``."""
    i0, d0, ed0 = pid_initial_state(g[G_KP], g[G_B], g[G_C], y0, u0)
    s[S_I] = i0
    s[S_D] = d0
    s[S_ED] = ed0
    s[S_R] = y0
    s[S_Y] = y0


@njit(cache=True, error_model="numpy")
def pid_retune(g_old, g_new, s):
    """Bumpless gain change: the integrator absorbs the change of the P term.

    Uses the last ``(r, y)`` held in the state; the derivative state ``D`` is kept and
    ``ed_prev`` re-expressed with the new ``c`` so that changing c gives no kick.
    """
    r = s[S_R]
    y = s[S_Y]
    p_old = g_old[G_KP] * (g_old[G_B] * r - y)
    p_new = g_new[G_KP] * (g_new[G_B] * r - y)
    s[S_I] += p_old - p_new
    s[S_ED] = g_new[G_C] * r - y


# ---------------------------------------------------------------------------- gains
def validate_gains(gains, joint: str = "joint") -> np.ndarray:
    """Return ``gains`` as a (6,) array after checking every entry against GAIN_BOUNDS.

    Raises
    ------
    ConfigError
        Naming ``gains.<joint>.<name>``, the value and the allowed range.
    """
    if isinstance(gains, PIDGains):
        arr = gains.as_array()
    else:
        arr = np.asarray(check_finite(f"gains.{joint}", gains), dtype=float).reshape(-1)
        if arr.shape != (6,):
            raise ConfigError(f"gains.{joint}", f"has {arr.size} values, expected 6 "
                                                f"({', '.join(GAIN_NAMES)})")
    for name, value in zip(GAIN_NAMES, arr, strict=True):
        lo, hi = GAIN_BOUNDS[name]
        field = f"gains.{joint}.{name}"
        check_range(field, value, lo, hi)
        if name == "n" and value <= 0.0:
            raise ConfigError(field, f"= {value} is outside the allowed range (0, {hi:g}]")
    return arr


def import_control(what: str):
    """Import python-control (an optional dependency), or say how to install it."""
    try:
        import control
    except ImportError:
        raise ImportError(f"{what} needs python-control, an optional dependency: "
                          "pip install 'exo-stack[control]'") from None
    return control


@dataclass(frozen=True)
class PIDGains:
    """2-DOF PID gains, MATLAB form ``Kp(b r − y) + Ki/s e + Kd N s/(s+N) (c r − y)``.

    Units: Kp in u/rad, Ki in u/(rad·s), Kd in u·s/rad, N in rad/s; b, c dimensionless.
    """

    kp: float
    ki: float
    kd: float
    b: float = 1.0
    c: float = 1.0
    n: float = 100.0

    def as_array(self) -> np.ndarray:
        """``[Kp, Ki, Kd, b, c, N]``."""
        return np.array([self.kp, self.ki, self.kd, self.b, self.c, self.n], dtype=float)

    @classmethod
    def from_array(cls, values: Sequence[float], joint: str = "joint") -> PIDGains:
        """From ``[Kp, Ki, Kd, b, c, N]``, validated."""
        return cls(*(float(v) for v in validate_gains(values, joint)))

    @classmethod
    def from_filtered(cls, Kp: float, Ki: float, Kd: float, N: float) -> PIDGains:  # noqa: N803
        """From the LLE filtered PID ``Kp + Ki/s + Kd s/(s+N)`` (``001_…`` eq. 12).

        This is the only place the conversion happens: ``Kd' = Kd/N``, ``b = c = 1``.
        """
        if not N > 0.0:
            raise ConfigError("gains.n", f"= {N} is outside the allowed range (0, 1e+05]")
        return cls(float(Kp), float(Ki), float(Kd) / float(N), 1.0, 1.0, float(N))

    def to_filtered(self) -> tuple[float, float, float, float]:
        """``(Kp, Ki, Kd, N)`` of the eq. 12 form (``Kd = Kd'·N``)."""
        return self.kp, self.ki, self.kd * self.n, self.n

    def transfer_function(self):
        """Feedback part ``C(s) = Kp + Ki/s + Kd N s/(s+N)`` as a ``control.TransferFunction``.

        Needs python-control (``pip install 'exo-stack[control]'``).
        """
        control = import_control("PIDGains.transfer_function")

        kp, ki, kd, n = self.kp, self.ki, self.kd, self.n
        # (Kp s (s+N) + Ki (s+N) + Kd N s²) / (s (s+N))
        num = [kp + kd * n, kp * n + ki, ki * n]
        return control.tf(num, [1.0, n, 0.0])


# ---------------------------------------------------------------------------- config
@dataclass(frozen=True)
class PIDConfig:
    """Output limits and anti-windup of one controller.

    ``Tt`` is the back-calculation tracking time (s); 0 selects √(Ti·Td) (see
    :func:`tracking_time`).
    """

    u_min: float = -12.0
    u_max: float = 12.0
    anti_windup: str = "clamping"
    Tt: float = 0.0  # noqa: N815

    def __post_init__(self) -> None:
        for field in ("u_min", "u_max"):  # ±inf allowed (no saturation), NaN is not
            value = getattr(self, field)
            if not isinstance(value, int | float | np.floating | np.integer) or np.isnan(value):
                raise ConfigError(field, f"= {value!r} is not a number (±inf allowed)")
        if not self.u_min < self.u_max:
            raise ConfigError("u_min", f"= {self.u_min} must be below u_max = {self.u_max}")
        # a stopped (ESTOP, held) controller outputs 0: the limits must let it through
        if self.u_min > 0.0:
            raise ConfigError("u_min", f"= {self.u_min} is outside the allowed range [-inf, 0]: "
                                       "the output limits must contain 0 (u_min <= 0 <= u_max)")
        if self.u_max < 0.0:
            raise ConfigError("u_max", f"= {self.u_max} is outside the allowed range [0, inf]: "
                                       "the output limits must contain 0 (u_min <= 0 <= u_max)")
        check_choice("anti_windup", self.anti_windup, ANTI_WINDUP)
        check_range("Tt", self.Tt, 0.0, 1e4)

    @classmethod
    def for_joint(cls, u_min: float, u_max: float, u_limit: float, anti_windup: str = "clamping",
                  Tt: float = 0.0, joint: str = "joint") -> PIDConfig:  # noqa: N803
        """Output limits of a joint's controller: ``-u_limit <= u_min <= 0 <= u_max <= u_limit``.

        Zero inside the limits lets a stopped (ESTOP, held) controller output 0; limits beyond
        the joint's input limit would only be clipped again by the plant.

        Parameters
        ----------
        u_min, u_max : float
            Output limits (V, or the RAX-1 linear input units).
        u_limit : float
            The joint's |input| limit (``JointLimits.u_max``).
        anti_windup, Tt
            As for the class.
        joint : str
            Joint name, for the reason.

        Raises
        ------
        ConfigError
            Naming ``u_min`` or ``u_max``, the value and the allowed range.
        """
        lim = float(u_limit)
        why = (f"-{lim:g} <= u_min <= 0 <= u_max <= {lim:g}: the output limits must contain 0 "
               f"and lie within the input limit of {joint}")
        for field, value, lo, hi in (("u_min", u_min, -lim, 0.0), ("u_max", u_max, 0.0, lim)):
            if isinstance(value, bool) or not isinstance(value, int | float | np.number) \
                    or not lo <= value <= hi:
                raise ConfigError(field, f"= {value!r} is outside the allowed range "
                                         f"[{lo:g}, {hi:g}] ({why})")
        return cls(float(u_min), float(u_max), anti_windup, Tt)

    @classmethod
    def symmetric(cls, u_max: float, anti_windup: str = "clamping", Tt: float = 0.0) -> PIDConfig:  # noqa: N803
        """Limits ``±u_max``."""
        return cls(-float(u_max), float(u_max), anti_windup, Tt)

    def as_array(self) -> np.ndarray:
        """``[u_min, u_max, anti-windup code, Tt]`` for :func:`pid_step`."""
        return np.array([self.u_min, self.u_max, _AW_CODE[self.anti_windup], self.Tt])


@dataclass(frozen=True)
class PIDOutput:
    """Result of one :meth:`PIDController.step`: terms, output and saturation flag."""

    p: float
    i: float
    d: float
    u_unsat: float
    u: float
    saturated: bool
    error: float


class PIDController:
    """One joint's discrete 2-DOF PID (wrapper of :func:`pid_step`), used by the ROS node.

    Parameters
    ----------
    gains : PIDGains or ``[Kp, Ki, Kd, b, c, N]``.
    dt : control period (s).
    config : PIDConfig (limits, anti-windup).
    joint : joint name, used in error messages (``gains.<joint>.kp``).
    """

    def __init__(self, gains, dt: float = 1e-3, config: PIDConfig | None = None,
                 joint: str = "joint") -> None:
        self.joint = joint
        self.dt = check_range("dt", dt, 1e-9, 10.0)
        self.config = config if config is not None else PIDConfig()
        self._cfg = self.config.as_array()
        self._g = validate_gains(gains, joint).copy()
        self._s = np.zeros(N_STATE)
        self._terms = np.zeros(N_TERMS)
        self.reset()

    @property
    def gains(self) -> PIDGains:
        return PIDGains(*(float(v) for v in self._g))

    @property
    def state(self) -> np.ndarray:
        """Copy of ``[I, D, ed_prev, r_prev, y_prev]``."""
        return self._s.copy()

    def reset(self, y0: float = 0.0, u0: float = 0.0) -> None:
        """At rest at measurement ``y0`` with output ``u0``."""
        pid_reset(self._g, self._s, float(check_finite("y0", y0)), float(check_finite("u0", u0)))

    def set_gains(self, gains) -> None:
        """Change gains without a bump in the output (see :func:`pid_retune`)."""
        g_new = validate_gains(gains, self.joint).copy()
        pid_retune(self._g, g_new, self._s)
        self._g = g_new

    def step(self, r: float, y: float) -> PIDOutput:
        """Controller output for reference ``r`` and measurement ``y`` at this step."""
        u = pid_step(self._g, self._cfg, self._s, float(r), float(y), self.dt, self._terms)
        t = self._terms
        return PIDOutput(float(t[T_P]), float(t[T_I]), float(t[T_D]), float(t[T_V]), float(u),
                         bool(t[T_SAT] != 0.0), float(r) - float(y))

    def step_u(self, r: float, y: float) -> float:
        """Fast :meth:`step`: same kernel and state update, returns only ``u``.

        ``r`` and ``y`` must be Python or numpy floats (not checked). The terms of the step
        are then in :meth:`last_terms`.
        """
        return pid_step(self._g, self._cfg, self._s, r, y, self.dt, self._terms)

    def step_values(self, r: float, y: float) -> tuple[float, float, float, float, float, float]:
        """Fast :meth:`step` without the :class:`PIDOutput`: ``(u, p, i, d, saturated, error)``.

        Same kernel, same numbers as :meth:`step` (``saturated`` as 0.0/1.0, ``error = r − y``);
        ``r`` and ``y`` must be floats (not checked).
        """
        u = pid_step(self._g, self._cfg, self._s, r, y, self.dt, self._terms)
        p, i, d, _, _, sat = self._terms.tolist()
        return u, p, i, d, sat, r - y

    def last_terms(self) -> list[float]:
        """``[P, I, D, v (unsaturated), u, saturated (0/1)]`` of the last step."""
        return self._terms.tolist()

