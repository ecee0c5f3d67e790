"""RAX-1 shoulder exercises, ``000_…`` §5.3 and Table 1 (docs/models.md#shoulder-exercises).

One exercise cycles one joint between ``lo`` and ``hi`` (``range_deg``, converted to rad)
with frequency ``f = freq_hz``. Let ``A = hi − lo`` and ``φ = (τ f) mod 1`` the phase of the
cycle. Every cycle starts and ends at ``lo``:

``sine``
    ``lo + A (1 − cos 2πφ) / 2``; peak speed ``π A f``.
``ramp``
    Triangle: ``lo + 2Aφ`` for ``φ < 1/2``, then back down; speed ``2 A f`` (velocity
    reverses at the corners, the position is continuous).
``pulse``
    Square wave, high for the first half-cycle, low for the second, whose edges are
    raised-cosine moves of duration ``T_e = π A / (2 v_max)``: the edge speed peaks at
    exactly ``v_max``, so the pulse is rate-limited, never a discontinuity. Needs
    ``T_e ≤ 1/(2f)``, i.e. ``π A f ≤ v_max``.

Start from the current position: at ``t = 0`` the joint is at ``q_start`` (anywhere in the
ROM). A raised-cosine blend of duration ``T_b = π |lo − q_start| / (2 v_max)`` (peak speed
``v_max``, zero velocity at both ends) brings it to ``lo``; the cycles start at
``τ = t − T_b``. Before ``t = 0`` the reference holds ``q_start``; after ``repetitions``
cycles it holds ``lo``.

Guarantees: the position never leaves the exercise's ROM (a ``range_deg`` or ``q_start``
outside it raises :class:`~exo_sim.errors.ConfigError`), the position is continuous, and
``|vel| ≤ v_max`` everywhere (a form whose peak speed would exceed ``v_max`` raises
:class:`ConfigError` naming ``v_max``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from exo_sim.errors import ConfigError, check_choice, check_finite, check_range
from exo_sim.references.base import as_time
from exo_sim.rom import EXERCISES, RangeOfMotion, exercise_rom

__all__ = [
    "DEFAULT_V_MAX",
    "FORMS",
    "ExerciseReference",
    "ShoulderExercise",
]

FORMS: tuple[str, ...] = ("ramp", "sine", "pulse")

#: Default velocity limit, rad/s (90 °/s). Below the RAX-1 motors' output speed
#: (2590 rpm through 160:1 and 150:1: 1.70 and 1.81 rad/s), and above the 1.23 rad/s peak
#: of the paper's 0°…90° sine at 0.25 Hz.
DEFAULT_V_MAX = float(np.deg2rad(90.0))

FREQ_HZ_RANGE = (1e-3, 5.0)  # Hz
V_MAX_RANGE = (1e-3, 20.0)  # rad/s
MAX_REPETITIONS = 1_000_000


@dataclass(frozen=True)
class ShoulderExercise:
    """One RAX-1 shoulder exercise on one joint.

    Parameters
    ----------
    exercise : {'rotation', 'abduction', 'flexion'}
        Internal/external rotation (ROM −50°…90°), abduction/adduction (0°…180°),
        extension/flexion (0°…180°).
    form : {'ramp', 'sine', 'pulse'}
    range_deg : (float, float)
        ``(lo, hi)`` in degrees, ``lo < hi``, inside the exercise ROM. Default (0, 90).
    freq_hz : float
        Cycle frequency, Hz, in [0.001, 5]. Default 0.25.
    repetitions : int or None
        Number of cycles; ``None`` repeats forever.
    v_max : float
        Velocity limit, rad/s, in [0.001, 20]. Default 90 °/s.
    joint : {'j1', 'j2'} or None
        RAX-1 joint; ``None`` takes the default (rotation on ``j1``, abduction and
        flexion on ``j2``).

    Raises
    ------
    ConfigError
        Naming the field, the value and the allowed range.
    """

    exercise: str = "abduction"
    form: str = "sine"
    range_deg: tuple[float, float] = (0.0, 90.0)
    freq_hz: float = 0.25
    repetitions: int | None = None
    v_max: float = DEFAULT_V_MAX
    joint: str | None = None
    rom: RangeOfMotion = field(init=False, repr=False)
    lo: float = field(init=False, repr=False)
    hi: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        check_choice("exercise", self.exercise, EXERCISES)
        check_choice("form", self.form, FORMS)
        rom = exercise_rom(self.exercise)
        set_(self, "rom", rom)
        set_(self, "joint", rom.joint if self.joint is None else self.joint)
        check_choice("joint", self.joint, ("j1", "j2"))

        rng = np.atleast_1d(check_finite("range_deg", self.range_deg))
        if rng.shape != (2,):
            raise ConfigError("range_deg", f"= {self.range_deg!r} must be two angles (lo, hi) deg")
        lo_deg, hi_deg = float(rng[0]), float(rng[1])
        if not lo_deg < hi_deg:
            raise ConfigError("range_deg", f"= ({lo_deg:g}, {hi_deg:g}) deg must have lo < hi")
        eps = 1e-9
        if lo_deg < rom.q_min_deg - eps or hi_deg > rom.q_max_deg + eps:
            raise ConfigError(
                "range_deg",
                f"= ({lo_deg:g}, {hi_deg:g}) deg is outside the {self.exercise} range of motion "
                f"[{rom.q_min_deg:g}, {rom.q_max_deg:g}] deg",
            )
        set_(self, "range_deg", (lo_deg, hi_deg))
        set_(self, "lo", max(float(np.deg2rad(lo_deg)), rom.q_min))
        set_(self, "hi", min(float(np.deg2rad(hi_deg)), rom.q_max))

        set_(self, "freq_hz", check_range("freq_hz", self.freq_hz, *FREQ_HZ_RANGE))
        set_(self, "v_max", check_range("v_max", self.v_max, *V_MAX_RANGE))
        if self.repetitions is not None:
            reps = self.repetitions
            whole = isinstance(reps, float) and float(reps).is_integer()
            ok = isinstance(reps, (int, np.integer)) or whole
            if not ok or not 1 <= reps <= MAX_REPETITIONS:
                raise ConfigError(
                    "repetitions",
                    f"= {reps!r} is not a whole number in the allowed range [1, {MAX_REPETITIONS}] "
                    "(None repeats forever)",
                )
            set_(self, "repetitions", int(reps))

        need = self.peak_speed
        if need > self.v_max * (1.0 + 1e-12):
            raise ConfigError(
                "v_max",
                f"= {self.v_max:g} rad/s is below the {need:g} rad/s the {self.form} form needs "
                f"for range_deg = ({lo_deg:g}, {hi_deg:g}) at freq_hz = {self.freq_hz:g}; "
                f"allowed range [{need:g}, {V_MAX_RANGE[1]:g}] (or lower freq_hz or the range)",
            )

    @property
    def amplitude(self) -> float:
        """``A = hi − lo``, rad."""
        return self.hi - self.lo

    @property
    def period(self) -> float:
        """Cycle period ``1 / freq_hz``, s."""
        return 1.0 / self.freq_hz

    @property
    def peak_speed(self) -> float:
        """Peak speed of the cycle, rad/s (``2Af`` for ramp, ``πAf`` for sine and pulse)."""
        a_f = self.amplitude * self.freq_hz
        return 2.0 * a_f if self.form == "ramp" else np.pi * a_f

    def blend_time(self, q_start: float) -> float:
        """Duration of the blend from ``q_start`` (rad) to ``lo``, s."""
        q_start = self.rom.check("q_start", q_start)
        return np.pi * abs(self.lo - q_start) / (2.0 * self.v_max)

    def duration(self, q_start: float) -> float:
        """Blend plus all repetitions, s (``inf`` if ``repetitions`` is None)."""
        if self.repetitions is None:
            return float("inf")
        return self.blend_time(q_start) + self.repetitions * self.period

    def _cycle(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position and velocity of the cycles at ``tau = t − T_b ≥ 0``."""
        lo, a, f = self.lo, self.amplitude, self.freq_hz
        phi = np.mod(tau * f, 1.0)
        if self.form == "sine":
            w = 2.0 * np.pi * phi
            return lo + 0.5 * a * (1.0 - np.cos(w)), np.pi * a * f * np.sin(w)
        if self.form == "ramp":
            up = phi < 0.5
            pos = np.where(up, lo + 2.0 * a * phi, lo + 2.0 * a * (1.0 - phi))
            return pos, np.where(up, 2.0 * a * f, -2.0 * a * f)
        # pulse: raised-cosine edges of e cycles each (e <= 1/2 by the v_max check)
        e = min(np.pi * a * f / (2.0 * self.v_max), 0.5)
        rise = phi < e
        high = (phi >= e) & (phi < 0.5)
        fall = (phi >= 0.5) & (phi < 0.5 + e)
        s_rise = np.clip(phi / e, 0.0, 1.0)
        s_fall = np.clip((phi - 0.5) / e, 0.0, 1.0)
        v_edge = 0.5 * a * np.pi * f / e
        pos = np.select(
            [rise, high, fall],
            [
                lo + 0.5 * a * (1.0 - np.cos(np.pi * s_rise)),
                lo + a,
                lo + 0.5 * a * (1.0 + np.cos(np.pi * s_fall)),
            ],
            default=lo,
        )
        vel = np.select(
            [rise, fall],
            [v_edge * np.sin(np.pi * s_rise), -v_edge * np.sin(np.pi * s_fall)],
            default=0.0,
        )
        return pos, vel

    def sample(self, t, q_start: float) -> tuple[np.ndarray, np.ndarray]:
        """Reference position and velocity of the exercise joint.

        Parameters
        ----------
        t : float or array_like
            Time since the exercise started, s.
        q_start : float
            Joint position at ``t = 0``, rad; must lie in the exercise ROM.

        Returns
        -------
        pos : ndarray, same shape as ``t``
            Position, rad, inside the ROM.
        vel : ndarray, same shape as ``t``
            Velocity, rad/s, ``|vel| ≤ v_max``.
        """
        t = as_time(t)
        q_start = self.rom.check("q_start", q_start)
        t_b = self.blend_time(q_start)
        d = self.lo - q_start

        tau = t - t_b
        pos_c, vel_c = self._cycle(np.maximum(tau, 0.0))

        # blend phase s in [0, 1]; clip before dividing so that a tiny t_b cannot overflow
        s = np.clip(t, 0.0, t_b) / t_b if t_b > 0.0 else np.ones_like(t)
        pos_b = q_start + 0.5 * d * (1.0 - np.cos(np.pi * s))
        vel_b = np.sign(d) * self.v_max * np.sin(np.pi * s)  # 0.5·d·π/t_b = sign(d)·v_max

        done = (
            tau >= self.repetitions * self.period
            if self.repetitions is not None
            else np.zeros(t.shape, dtype=bool)
        )
        before = t < 0.0
        blending = (t >= 0.0) & (tau < 0.0)
        pos = np.select([before, blending, done], [q_start, pos_b, self.lo], default=pos_c)
        vel = np.select([before, blending, done], [0.0, vel_b, 0.0], default=vel_c)
        pos = np.clip(pos, self.rom.q_min, self.rom.q_max)
        return pos[()], vel[()]


@dataclass(frozen=True)
class ExerciseReference:
    """A :class:`ShoulderExercise` on a multi-joint robot (the RAX-1 ``j1, j2``).

    The exercise joint follows ``exercise.sample(t, q_start[joint])``; every other joint
    holds its start position with zero velocity.

    Attributes
    ----------
    exercise : ShoulderExercise
    q_start : tuple of float
        Joint positions at ``t = 0``, rad, one per joint.
    joint_names : tuple of str
        Default ``('j1', 'j2')``.
    """

    exercise: ShoulderExercise
    q_start: tuple[float, ...]
    joint_names: tuple[str, ...] = ("j1", "j2")

    def __post_init__(self) -> None:
        q0 = np.atleast_1d(check_finite("q_start", self.q_start))
        if q0.shape != (len(self.joint_names),):
            raise ConfigError(
                "q_start", f"has {q0.size} values, expected {len(self.joint_names)} (one per joint)"
            )
        check_choice("exercise.joint", self.exercise.joint, self.joint_names)
        object.__setattr__(self, "q_start", tuple(float(v) for v in q0))
        self.exercise.rom.check("q_start", self.q_start[self.index])

    @property
    def index(self) -> int:
        """Index of the exercise joint in ``joint_names``."""
        return self.joint_names.index(self.exercise.joint)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and velocities (rad/s), shape ``t.shape + (n_joints,)``."""
        t = as_time(t)
        p, v = self.exercise.sample(t, self.q_start[self.index])
        pos = np.broadcast_to(np.asarray(self.q_start), t.shape + (len(self.joint_names),)).copy()
        vel = np.zeros_like(pos)
        pos[..., self.index] = p
        vel[..., self.index] = v
        return pos, vel
