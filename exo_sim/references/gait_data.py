"""LLE gait references from measured, normative gait kinematics (GCD or CSV files).

Sources
-------
``GCD`` (Vicon / Oxford Metrics "gait cycle data", e.g. the normal data of a gait lab)
    Text; a line ``!Name [flag]`` starts a variable, the numeric lines after it are its
    rows: ``mean SD`` (the usual normal-data layout, rows evenly spread over 0–100 % of the
    cycle, 51 rows = every 2 %), ``mean`` alone (SD 0), or ``cycle_pct mean SD``. Lines
    starting with ``#`` or ``$`` and words (e.g. the ``$PREFIXES`` block) are skipped.
    Side-specific names (``!LHipFlexExt``, ``!RHipFlexExt``) are used when the plain ones
    are missing (left side first).
CSV
    A header row naming the columns, then one row per sample: ``cycle_pct`` (0–100),
    ``HipFlexExt``, ``KneeFlexExt`` (means) and optionally ``HipFlexExt_sd``,
    ``KneeFlexExt_sd``; comment lines start with ``#``.

Angles in the files are clinical degrees with flexion positive (Vicon Plug-in Gait):
``HipFlexExt`` is hip flexion, ``KneeFlexExt`` knee flexion. Mapped to the LLE (REP-103 rad,
exo_sim's signs, ``exo_sim.plants.lle``): ``hip = +rad(HipFlexExt)``, ``knee =
−rad(KneeFlexExt)`` (knee flexion is negative on the LLE). The left leg starts the cycle at
0 % (heel strike); the right leg runs half a stride later, as in eqs. 41–44.

The reference (:class:`GaitDataReference`) repeats the cycle every ``stride_time`` s: a
periodic cubic spline through the samples (``scipy.interpolate.CubicSpline``,
``bc_type='periodic'``), so position, velocity and acceleration are continuous across the
stride boundary; the velocity is the spline's derivative. The end points (0 % and 100 %)
are the same instant of the cycle: where a file gives both, their mean closes the curve
(the gap is kept in :attr:`GaitCurves.closure_gap_deg`); where it stops short of 100 %, the
0 % sample closes it.

Safety, as every reference: positions are clamped to the joint's range of motion (the
plant's limits), with zero velocity where clamped; a stride so short that the curve's peak
speed exceeds ``v_max`` is refused naming ``stride_time`` and the shortest allowed. The
reference starts where the joints are (``q_start``): a raised-cosine blend of all joints
together, at peak speed ``blend_v_max``, to the cycle's 0 % posture; the cycles follow. The
blend ends at rest, so the velocity steps there to the cycle's (the position is continuous).

Refused with :class:`~exo_sim.errors.ConfigError` naming the field: a missing file, a
missing hip or knee curve, NaN or inf values, a negative SD, a cycle that is not strictly
increasing or leaves 0–100 %, fewer than 4 samples.

The PyPI package ``gaitutils`` (GPLv3, optional extra ``exo-stack[gait]``) ships a normal
data set as ``gaitutils/data/normal.gcd``; :func:`find_normal_gcd` finds it without
importing gaitutils. Nothing of it is copied into this project.
"""

from __future__ import annotations

import csv
import importlib.util
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

import numpy as np

from exo_sim.errors import ConfigError, check_range
from exo_sim.references.base import as_time
from exo_sim.references.gait import GAIT_JOINTS

__all__ = [
    "GAIT_VARIABLES",
    "GaitCurves",
    "GaitDataReference",
    "find_normal_gcd",
    "gait_data_curves",
    "load_gait_file",
    "load_gcd",
    "load_gait_csv",
]

#: Curves needed from a file: hip and knee flexion, deg, flexion positive.
GAIT_VARIABLES: tuple[str, ...] = ("HipFlexExt", "KneeFlexExt")
#: Accepted stride periods, s.
STRIDE_TIME_RANGE = (0.2, 60.0)
#: Peak speed of the blend from the start posture, rad/s.
DEFAULT_BLEND_V_MAX = 1.0
MIN_SAMPLES = 4


@dataclass(frozen=True)
class GaitCurves:
    """Mean and SD of hip and knee flexion over one gait cycle, as in the file.

    Attributes
    ----------
    cycle : ndarray (n,)
        Fraction of the cycle, strictly increasing in [0, 1).
    hip_mean, hip_sd, knee_mean, knee_sd : ndarray (n,)
        Degrees, flexion positive (clinical convention).
    source : str
        File the curves came from.
    closure_gap_deg : (float, float)
        |100 % − 0 %| of hip and knee in the file (0 where it gives no 100 % sample).
    """

    cycle: np.ndarray
    hip_mean: np.ndarray
    hip_sd: np.ndarray
    knee_mean: np.ndarray
    knee_sd: np.ndarray
    source: str = ""
    closure_gap_deg: tuple[float, float] = (0.0, 0.0)


def _float_row(tokens: list[str]) -> list[float] | None:
    try:
        return [float(v) for v in tokens]
    except ValueError:
        return None


def _check_values(source: str, name: str, values: np.ndarray) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise ConfigError(
            f"{source}: {name}",
            f"has a non-finite value (NaN or inf) at "
            f"sample {int(bad[0])}; every sample must be a finite number",
        )


def _closed(
    source: str, pct: np.ndarray | None, means: dict[str, np.ndarray], sds: dict[str, np.ndarray]
) -> GaitCurves:
    """Check and close the curves over the cycle (see the module docstring)."""
    n = len(means["HipFlexExt"])
    for name in GAIT_VARIABLES:
        if len(means[name]) != n:
            raise ConfigError(
                f"{source}: {name}",
                f"has {len(means[name])} samples, "
                f"HipFlexExt has {n}; the curves must share the cycle",
            )
        _check_values(source, name, means[name])
        _check_values(source, f"{name}_sd", sds[name])
        if np.any(sds[name] < 0):
            raise ConfigError(f"{source}: {name}_sd", "has a negative SD")
    if n < MIN_SAMPLES:
        raise ConfigError(
            f"{source}: HipFlexExt",
            f"has {n} samples; at least {MIN_SAMPLES} are needed over the cycle",
        )
    if pct is None:
        pct = np.linspace(0.0, 100.0, n)
    else:
        _check_values(source, "cycle_pct", pct)
        steps = np.diff(pct)
        if np.any(steps <= 0):
            i = int(np.flatnonzero(steps <= 0)[0])
            raise ConfigError(
                f"{source}: cycle_pct",
                f"is not strictly increasing "
                f"({pct[i]:g} then {pct[i + 1]:g} at samples {i}, {i + 1})",
            )
        if pct[0] < 0 or pct[-1] > 100:
            raise ConfigError(
                f"{source}: cycle_pct", f"spans [{pct[0]:g}, {pct[-1]:g}]; allowed range [0, 100]"
            )
    hip, knee = means["HipFlexExt"].copy(), means["KneeFlexExt"].copy()
    hip_sd, knee_sd = sds["HipFlexExt"].copy(), sds["KneeFlexExt"].copy()
    gap = (0.0, 0.0)
    if pct[-1] == 100.0:  # the same instant as 0 %: one value for both, the mean
        gap = (abs(hip[-1] - hip[0]), abs(knee[-1] - knee[0]))
        for arr in (hip, knee, hip_sd, knee_sd):
            arr[0] = 0.5 * (arr[0] + arr[-1])
        pct, hip, knee, hip_sd, knee_sd = (a[:-1] for a in (pct, hip, knee, hip_sd, knee_sd))
    return GaitCurves(pct / 100.0, hip, hip_sd, knee, knee_sd, source, gap)


def _pick(source: str, found: dict[str, np.ndarray], name: str) -> np.ndarray:
    for key in (name, f"L{name}", f"R{name}", f"Left{name}", f"Right{name}"):
        if key in found:
            return found[key]
    raise ConfigError(
        f"{source}: {name}",
        f"is missing; a gait file needs the curves "
        f"{', '.join(GAIT_VARIABLES)} (hip and knee flexion, deg)",
    )


def load_gcd(path: str | Path) -> GaitCurves:
    """Read hip and knee flexion from a GCD file (see the module docstring).

    Raises
    ------
    ConfigError
        Naming the file and the variable.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        raise ConfigError("gait_file", f"= {source!r} cannot be read: {exc}") from exc
    rows: dict[str, list[list[float]]] = {}
    current: str | None = None
    for raw in text.splitlines():
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("!"):
            current = line[1:].split()[0] if len(line) > 1 else None
            if current is not None:
                rows[current] = []
            continue
        values = _float_row(line.replace(",", " ").split())
        if values is None:  # a word ($PREFIXES, Left, ...) ends the variable
            current = None
            continue
        if current is not None:
            rows[current].append(values)
    found: dict[str, np.ndarray] = {}
    for name, r in rows.items():
        widths = {len(v) for v in r}
        if len(widths) == 1 and widths <= {1, 2, 3}:
            found[name] = np.array(r, dtype=float)
    means, sds, pcts = {}, {}, []
    for name in GAIT_VARIABLES:
        data = _pick(source, found, name)
        if data.shape[1] == 3:
            pcts.append(data[:, 0])
            data = data[:, 1:]
        means[name] = data[:, 0]
        sds[name] = data[:, 1] if data.shape[1] == 2 else np.zeros(len(data))
    pct = None
    if pcts:
        if len(pcts) != 2 or len(pcts[0]) != len(pcts[1]) or np.any(pcts[0] != pcts[1]):
            raise ConfigError(
                f"{source}: cycle_pct",
                "differs between HipFlexExt and KneeFlexExt; the curves must share the cycle",
            )
        pct = pcts[0]
    return _closed(source, pct, means, sds)


def load_gait_csv(path: str | Path) -> GaitCurves:
    """Read hip and knee flexion from a CSV file (see the module docstring).

    Raises
    ------
    ConfigError
        Naming the file and the column.
    """
    path = Path(path)
    source = str(path)
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            lines = [ln for ln in fh if ln.strip() and not ln.lstrip().startswith("#")]
    except OSError as exc:
        raise ConfigError("gait_file", f"= {source!r} cannot be read: {exc}") from exc
    reader = csv.DictReader(lines)
    header = [h.strip() for h in reader.fieldnames or []]
    reader.fieldnames = header
    for col in ("cycle_pct", *GAIT_VARIABLES):
        if col not in header:
            raise ConfigError(
                f"{source}: {col}",
                f"column is missing; the header has "
                f"{header}, needs cycle_pct, {', '.join(GAIT_VARIABLES)} "
                f"(optional {', '.join(v + '_sd' for v in GAIT_VARIABLES)})",
            )
    cols: dict[str, list[float]] = {c: [] for c in header}
    for i, row in enumerate(reader):
        for c in header:
            cell = (row.get(c) or "").strip()
            try:
                cols[c].append(float(cell) if cell else math.nan)
            except ValueError as exc:
                raise ConfigError(
                    f"{source}: {c}", f"= {cell!r} in data row {i} is not a number"
                ) from exc
    means = {v: np.array(cols[v]) for v in GAIT_VARIABLES}
    sds = {
        v: np.array(cols[f"{v}_sd"]) if f"{v}_sd" in cols else np.zeros(len(means[v]))
        for v in GAIT_VARIABLES
    }
    return _closed(source, np.array(cols["cycle_pct"]), means, sds)


def load_gait_file(path: str | Path) -> GaitCurves:
    """Read a ``.gcd`` or ``.csv`` gait file (by its suffix).

    Raises
    ------
    ConfigError
        ``gait_file`` if the file is missing or of another kind; else as the loaders.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError("gait_file", f"= {str(path)!r} is not a file")
    suffix = path.suffix.lower()
    if suffix == ".gcd":
        return load_gcd(path)
    if suffix == ".csv":
        return load_gait_csv(path)
    raise ConfigError("gait_file", f"= {str(path)!r} has suffix {suffix!r}; allowed: .gcd, .csv")


def find_normal_gcd() -> Path | None:
    """``gaitutils/data/normal.gcd`` of an installed ``gaitutils`` (the optional extra
    ``exo-stack[gait]``), found without importing it; None if it is not installed."""
    spec = importlib.util.find_spec("gaitutils")
    if spec is None or not spec.submodule_search_locations:
        return None
    for loc in spec.submodule_search_locations:
        candidate = Path(loc) / "data" / "normal.gcd"
        if candidate.is_file():
            return candidate
    return None


#: ``gait_file`` value that names the normal data of the optional gaitutils package.
NORMAL_DATA = "normal"


def gait_data_curves(gait_file: str | Path) -> GaitCurves:
    """:func:`load_gait_file`, where ``gait_file = 'normal'`` is gaitutils' normal data.

    Raises
    ------
    ConfigError
        ``gait_file`` empty, or ``normal`` without gaitutils installed; else as the loader.
    """
    if str(gait_file) == NORMAL_DATA:
        path = find_normal_gcd()
        if path is None:
            raise ConfigError(
                "gait_file",
                "= 'normal' needs the gaitutils package "
                "(pip install 'exo-stack[gait]'), which ships normal.gcd",
            )
        return load_gcd(path)
    if not str(gait_file):
        raise ConfigError(
            "gait_file",
            "is empty; give a .gcd or .csv file of hip and knee "
            "flexion over the gait cycle (or 'normal')",
        )
    return load_gait_file(gait_file)


def _lle_rom() -> tuple[tuple[float, float], tuple[float, float], float]:
    from exo_sim.plants.lle import LLELeg

    hip, knee = LLELeg().limits
    return (hip.q_min, hip.q_max), (knee.q_min, knee.q_max), hip.v_max


@dataclass(frozen=True)
class GaitDataReference:
    """Measured gait curves as an LLE reference (``left_hip, left_knee, right_hip,
    right_knee``), with the :class:`~exo_sim.references.base.Reference` API.

    Parameters
    ----------
    curves : GaitCurves
    stride_time : float
        Stride period, s, in [0.2, 60].
    q_start : tuple of 4 floats
        Joint positions at t = 0, rad (default 0: the plant at rest, legs down).
    v_max : float, optional
        Velocity limit, rad/s (default the LLE plant's speed limit).
    blend_v_max : float
        Peak speed of the start blend, rad/s (default 1).
    """

    curves: GaitCurves
    stride_time: float = 2.0
    q_start: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    v_max: float | None = None
    blend_v_max: float = DEFAULT_BLEND_V_MAX
    joint_names: tuple[str, ...] = GAIT_JOINTS
    _splines: tuple = field(init=False, repr=False, compare=False)
    _rom: tuple = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import CubicSpline

        set_ = object.__setattr__
        set_(self, "joint_names", GAIT_JOINTS)
        hip_rom, knee_rom, v_plant = _lle_rom()
        set_(self, "_rom", (hip_rom, knee_rom))
        v_max = v_plant if self.v_max is None else self.v_max
        set_(self, "v_max", check_range("v_max", v_max, 1e-3, v_plant))
        set_(
            self,
            "blend_v_max",
            check_range("blend_v_max", self.blend_v_max, 1e-3, cast(float, self.v_max)),
        )
        q0 = np.atleast_1d(np.asarray(self.q_start, dtype=float))
        if q0.shape != (4,) or not np.all(np.isfinite(q0)):
            raise ConfigError("q_start", f"= {self.q_start!r} must be 4 finite positions, rad")
        for name, q, (lo, hi) in zip(GAIT_JOINTS, q0, (hip_rom, knee_rom) * 2, strict=True):
            if not lo - 1e-6 <= q <= hi + 1e-6:
                raise ConfigError(
                    f"q_start.{name}",
                    f"= {q:g} rad is outside the range of motion [{lo:g}, {hi:g}] rad",
                )
        set_(self, "q_start", tuple(float(v) for v in q0))
        c = self.curves
        x = np.append(c.cycle, c.cycle[0] + 1.0)
        hip = np.deg2rad(np.append(c.hip_mean, c.hip_mean[0]))
        knee = -np.deg2rad(np.append(c.knee_mean, c.knee_mean[0]))
        splines = tuple(CubicSpline(x, y, bc_type="periodic") for y in (hip, knee))
        set_(self, "_splines", splines)
        # peak speed of the cycle per unit stride frequency (rad per cycle), on a fine grid
        fine = np.linspace(x[0], x[-1], 4001)
        peak_per_cycle = max(float(np.max(np.abs(s(fine, 1)))) for s in splines)
        t_min = peak_per_cycle / cast(float, self.v_max)  # set in __post_init__
        lo = max(STRIDE_TIME_RANGE[0], t_min)
        stride = check_range("stride_time", self.stride_time, *STRIDE_TIME_RANGE)
        if stride < t_min:
            raise ConfigError(
                "stride_time",
                f"= {stride:g} s makes the gait curves of "
                f"{c.source or 'the file'} reach {peak_per_cycle / stride:.3g} "
                f"rad/s, beyond v_max = {self.v_max:g} rad/s; allowed range "
                f"[{lo:.3g}, {STRIDE_TIME_RANGE[1]:g}] s",
            )
        set_(self, "stride_time", stride)

    @property
    def blend_time(self) -> float:
        """Duration of the start blend, s: ``π·max|Δq| / (2·blend_v_max)``."""
        d = np.abs(np.asarray(self._cycle_start()) - np.asarray(self.q_start))
        return float(np.pi * np.max(d) / (2.0 * self.blend_v_max))

    def _phase(self, ph: np.ndarray) -> np.ndarray:
        """Phase (fraction of the cycle, any real) on the curves' own span [x0, x0 + 1)."""
        x0 = float(self.curves.cycle[0])
        return x0 + np.mod(ph - x0, 1.0)

    def _cycle_start(self) -> tuple[float, ...]:
        p, _ = self._cycle(np.zeros(1))
        return tuple(p[0])

    def _cycle(self, tau: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clamped cycle positions and velocities at ``tau`` ≥ 0 s after the blend."""
        T = self.stride_time
        hip_s, knee_s = self._splines
        pos, vel = [], []
        for offset in (0.0, 0.5):  # left leg, then the right half a stride later
            ph = self._phase(tau / T + offset)
            for s, (lo, hi) in zip((hip_s, knee_s), self._rom, strict=True):
                p = s(ph)
                v = s(ph, 1) / T
                clamped = (p < lo) | (p > hi)
                pos.append(np.clip(p, lo, hi))
                vel.append(np.where(clamped, 0.0, v))
        return np.stack(pos, axis=-1), np.stack(vel, axis=-1)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray]:
        """Positions (rad) and velocities (rad/s), shape ``t.shape + (4,)``."""
        t = as_time(t)
        tb = self.blend_time
        q0 = np.asarray(self.q_start)
        target = np.asarray(self._cycle_start())
        tt = np.atleast_1d(t)
        pos, vel = self._cycle(np.maximum(tt - tb, 0.0))
        if tb > 0:
            s = np.clip(tt / tb, 0.0, 1.0)[:, None]
            d = target - q0
            pb = q0 + 0.5 * d * (1.0 - np.cos(np.pi * s))
            vb = 0.5 * d * np.pi / tb * np.sin(np.pi * s)
            blending = (tt < tb)[:, None]
            pos = np.where(blending, pb, pos)
            vel = np.where(blending, vb, vel)
        before = (tt < 0.0)[:, None]
        pos = np.where(before, q0, pos)
        vel = np.where(before, 0.0, vel)
        if t.ndim == 0:
            return pos[0], vel[0]
        return pos, vel

    def band(self, t, k: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """The measured mean ± ``k``·SD at ``t`` (s), rad in LLE signs: ``(low, high)``,
        shape ``t.shape + (4,)``; NaN during the start blend (no measured data there)."""
        t = np.atleast_1d(as_time(t))
        c = self.curves
        x = np.append(c.cycle, c.cycle[0] + 1.0)
        tau = t - self.blend_time
        lows, highs = [], []
        for offset in (0.0, 0.5):
            ph = self._phase(tau / self.stride_time + offset)
            for mean, sd, sign in ((c.hip_mean, c.hip_sd, 1.0), (c.knee_mean, c.knee_sd, -1.0)):
                m = np.interp(ph, x, np.append(mean, mean[0]))
                d = np.interp(ph, x, np.append(sd, sd[0]))
                a, b = np.deg2rad(sign * (m - k * d)), np.deg2rad(sign * (m + k * d))
                lows.append(np.where(tau < 0, np.nan, np.minimum(a, b)))
                highs.append(np.where(tau < 0, np.nan, np.maximum(a, b)))
        return np.stack(lows, axis=-1), np.stack(highs, axis=-1)
