"""``exo-sim``: offline closed-loop simulation that prints a metrics table.

The interim main job of the project (until the ROS demo exists). It builds a plant
(:func:`exo_sim.plants.make_plant`), one PID per joint with the papers' published gains,
a reference (gait eqs. 41–44, a step, or a RAX-1 shoulder exercise), runs
:func:`exo_sim.closed_loop.simulate` and prints per-joint metrics.

Examples
--------
::

    exo-sim --robot lle --reference gait
    exo-sim --robot lle --reference step --step 0.5
    exo-sim --robot rax1_linear --exercise abduction --form sine
    exo-sim --robot rax1 --exercise flexion --form pulse --range-deg 0 60
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from exo_sim import metrics as M
from exo_sim.errors import ConfigError, check_range
from exo_sim.references import (
    DEFAULT_V_MAX,
    FORMS,
    ExerciseReference,
    GaitReference,
    ShoulderExercise,
    StepReference,
    reference_array,
)
from exo_sim.rom import EXERCISES

__all__ = ["GAIN_SETS", "JointMetrics", "build_parser", "main", "run"]

ROBOTS = ("lle", "rax1", "rax1_linear")
REFERENCES = ("gait", "step", "exercise")

# ----------------------------------------------------------------------------- published gains
#: LLE filtered PID (001_… eq. 12) ABBO gains, Table 8: (Kp, Ki, Kd, N) per joint type.
LLE_ABBO = {"hip": (0.633, 3.8251, 6.9418, 38.6768), "knee": (0.3141, 1.3625, 2.7641, 68.1906)}

#: RAX-1 2-DOF PID (000_… eq. 11), Tables 6 (j1) and 7 (j2): [Kp, Ki, Kd, b, c]; N from
#: Table 5 (100 for j1, 200 for j2). The tables are garbled: the row labelled "ZN-PID ITAE"
#: is read as PSO-PID ITAE and the unlabelled last row as ZN-PID.
RAX1_TABLES = {
    "abc-ise": ((7.271, 9.7748, 10.0, 0.9533, 0.9826), (8.7359, 10.0, 0.7251, 1.0, 0.9717)),
    "abc-iae": ((10.0, 9.9485, 5.8094, 0.9521, 0.9198), (7.229, 10.0, 0.5594, 0.9999, 0.7415)),
    "abc-itse": ((7.003, 9.9345, 10.0, 0.9401, 0.9993), (10.0, 10.0, 0.6289, 1.0, 0.6926)),
    "abc-itae": ((7.9219, 10.0, 2.339, 0.8137, 0.6124), (4.8276, 10.0, 0.5214, 1.0, 0.8247)),
    "pso-ise": ((6.8358, 10.0, 10.0, 1.0, 1.0), (11.011, 20.0, 1.1377, 1.0, 1.0)),
    "pso-iae": ((9.9531, 8.8488, 6.0963, 1.0, 0.9535), (6.1177, 20.0, 0.5864, 1.0, 0.9625)),
    "pso-itse": ((10.0, 10.0, 9.9951, 1.0, 1.0), (4.0505, 20.0, 0.4883, 0.1, 0.8429)),
    "pso-itae": ((10.0, 10.0, 3.3444, 1.0, 1.0), (4.7981, 20.0, 0.3883, 0.1, 0.1)),
    "zn": ((2.7, 2.5714, 0.7087, 1.0, 1.0), (1.92, 2.7429, 0.3360, 1.0, 1.0)),
}
RAX1_N = (100.0, 200.0)

GAIN_SETS = {"lle": ("abbo",), "rax1": tuple(RAX1_TABLES), "rax1_linear": tuple(RAX1_TABLES)}
DEFAULT_GAINS = {"lle": "abbo", "rax1": "abc-iae", "rax1_linear": "abc-iae"}


def gains_for(robot: str, name: str, joint_names: Sequence[str]) -> np.ndarray:
    """``(n_joints, 6)`` gains ``[Kp, Ki, Kd, b, c, N]`` of a published gain set."""
    from exo_sim.pid import PIDGains

    if name not in GAIN_SETS[robot]:
        raise ConfigError(
            "--gains", f"= {name!r} is not one of {', '.join(GAIN_SETS[robot])} for --robot {robot}"
        )
    rows = []
    for j, joint in enumerate(joint_names):
        if robot == "lle":
            rows.append(PIDGains.from_filtered(*LLE_ABBO[joint.split("_")[-1]]).as_array())
        else:
            rows.append(PIDGains(*RAX1_TABLES[name][j], n=RAX1_N[j]).as_array())
    return np.array(rows)


# ----------------------------------------------------------------------------- metrics table
@dataclass(frozen=True)
class JointMetrics:
    """One row of the table. Units: rad, rad·s, s, %; NaN where undefined."""

    joint: str
    rmse: float
    iae: float
    me: float
    ae: float
    overshoot: float
    rise_time: float
    settling_time: float


COLUMNS = (
    ("joint", "joint", "{:<11}"),
    ("rmse", "RMSE rad", "{:>10.4g}"),
    ("iae", "IAE rad·s", "{:>10.4g}"),
    ("me", "ME rad", "{:>10.4g}"),
    ("ae", "AE rad", "{:>10.4g}"),
    ("overshoot", "OS %", "{:>8.3g}"),
    ("rise_time", "rise s", "{:>8.3g}"),
    ("settling_time", "settle s", "{:>9.3g}"),
)


def tracking_metrics(t, q, r, joint_names, band: float = 0.02) -> list[JointMetrics]:
    """Per-joint metrics of a tracking run, ``q``/``r`` of shape (n_steps, n_joints).

    Overshoot is :func:`~exo_sim.metrics.tracking_overshoot` (excursion beyond the
    reference's range, % of the range); settling time is the last exit of ``|e|`` from
    ``band`` × the reference range (:func:`~exo_sim.metrics.error_settling_time`).
    Rise time is not defined for tracking (NaN). Joints with a constant reference get NaN
    overshoot and settling time.
    """
    e = r - q
    span = np.ptp(r, axis=0)
    os_ = M.tracking_overshoot(q, r, axis=0)
    with np.errstate(invalid="ignore"):
        ts = np.where(span > 0, M.error_settling_time(t, e, band * span, axis=0), np.nan)
    rm, ia = M.rmse(e, axis=0), M.iae(t, e, axis=0)
    me, ae = M.max_error(e, axis=0), M.mean_abs_error(e, axis=0)
    return [
        JointMetrics(n, rm[j], ia[j], me[j], ae[j], os_[j], np.nan, ts[j])
        for j, n in enumerate(joint_names)
    ]


def step_metrics(t, q, r, y0, joint: str) -> JointMetrics:
    """Metrics of one joint's step response (``q``, ``r`` 1-D)."""
    e = r - q
    info = M.step_info(t, q, r[-1], y0)
    return JointMetrics(
        joint,
        float(M.rmse(e)),
        float(M.iae(t, e)),
        float(M.max_error(e)),
        float(M.mean_abs_error(e)),
        float(info.overshoot),
        float(info.rise_time),
        float(info.settling_time),
    )


def format_table(rows: Sequence[JointMetrics]) -> str:
    """Plain-text table, one line per joint; ``-`` where a metric is undefined."""
    widths = [11 if key == "joint" else len(fmt.format(0.0)) for key, _, fmt in COLUMNS]
    head = " ".join(
        f"{title:<{w}}" if key == "joint" else f"{title:>{w}}"
        for (key, title, _), w in zip(COLUMNS, widths, strict=True)
    )
    lines = [head, "-" * len(head)]
    for row in rows:
        cells = []
        for (key, _, fmt), w in zip(COLUMNS, widths, strict=True):
            v = getattr(row, key)
            ok = key == "joint" or np.isfinite(v)
            cells.append(fmt.format(v) if ok else f"{'-':>{w}}")
        lines.append(" ".join(cells))
    return "\n".join(lines)


# ----------------------------------------------------------------------------- runs
def _plant(args):
    from exo_sim.plants import make_plant

    kw = {"inductance": args.inductance} if args.robot == "lle" else {}
    return make_plant(args.robot, **kw)


def _initial(plant, q0: np.ndarray):
    x0 = plant.initial_state(q=q0)
    u0 = plant.equilibrium_input(q0)
    return x0, u0


def run(args: argparse.Namespace) -> tuple[dict, list[JointMetrics]]:
    """Run the simulation described by parsed ``args``; returns (header info, rows)."""
    from exo_sim.closed_loop import simulate

    dt = check_range("--dt", args.dt, 1e-5, 0.05)
    if args.reference == "exercise":  # validate the exercise before building the plant
        ex = ShoulderExercise(
            args.exercise,
            args.form,
            tuple(args.range_deg),
            args.freq_hz,
            args.repetitions,
            args.v_max,
        )
    plant = _plant(args)
    names = plant.joint_names
    gains = gains_for(args.robot, args.gains, names)
    info = {
        "robot": args.robot,
        "reference": args.reference,
        "gains": args.gains,
        "dt": dt,
        "joints": list(names),
    }
    rows: list[JointMetrics] = []
    unstable = False

    if args.reference == "step":
        duration = check_range("--duration", args.duration or 3.0, dt, 600.0)
        size = check_range("--step", args.step, -np.pi, np.pi)
        n_steps = int(round(duration / dt)) + 1
        q0 = np.zeros(plant.n_joints)
        for j, name in enumerate(names):  # each joint stepped alone, the others held at 0
            y1 = q0.copy()
            y1[j] += size
            _, r, _ = reference_array(StepReference(names, tuple(q0), tuple(y1)), dt, n_steps)
            x0, u0 = _initial(plant, q0)
            res = simulate(plant, gains, r, dt, x0, u0=u0)
            unstable |= bool(res.unstable[0])
            rows.append(step_metrics(res.t, res.q[0, :, j], r[:, j], q0[j], name))
        info.update(step_rad=size, duration=duration)
    else:
        ref: GaitReference | ExerciseReference
        if args.reference == "gait":
            ref = gait = GaitReference(args.gait_f)
            q0 = np.zeros(plant.n_joints)  # eqs. 41-44 start at 0
            duration = args.duration or 3 * 2 * np.pi / gait.f
            info.update(f=gait.f)
        else:
            q0 = np.zeros(plant.n_joints)
            q0[names.index(ex.joint)] = np.deg2rad(args.q_start_deg)
            ref = ExerciseReference(ex, tuple(q0), names)
            qs = q0[names.index(ex.joint)]
            duration = args.duration or min(ex.duration(qs), ex.blend_time(qs) + 2 * ex.period)
            info.update(
                exercise=ex.exercise,
                form=ex.form,
                joint=ex.joint,
                range_deg=list(ex.range_deg),
                freq_hz=ex.freq_hz,
                v_max=ex.v_max,
            )
        duration = check_range("--duration", duration, dt, 600.0)
        n_steps = int(round(duration / dt)) + 1
        t, r, _ = reference_array(ref, dt, n_steps)
        x0, u0 = _initial(plant, q0)
        res = simulate(plant, gains, r, dt, x0, u0=u0)
        unstable = bool(res.unstable[0])
        rows = tracking_metrics(res.t, res.q[0], r, names)
        info.update(duration=duration)
    info["unstable"] = unstable
    return info, rows


# ----------------------------------------------------------------------------- CLI
EPILOG = """\
robots:
  lle          4-DOF lower-limb exoskeleton (paper 001), ABBO gains of Table 8 through
               the filtered PID of eq. 12 (Kd' = Kd/N, b = c = 1), |U| <= 12 V
  rax1_linear  RAX-1 eq. 9 model the paper tuned on, gains of Tables 6/7, |u| <= 10
  rax1         RAX-1 nonlinear model (eqs. 2-8, 24 V), the same published gains

metrics (per joint; e = r - q):
  RMSE, IAE    eq. 14 of 001 and eq. 19 of 000       ME, AE   max |e| and mean |e|
  step         each joint stepped alone, the others held at 0; OS in % of the step,
               rise 10-90 %, settling = last exit from the 2 % band
  tracking     (gait, exercise) OS = excursion beyond the reference's range in % of
               the range; settling = last exit of |e| from 2 % of the range

examples:
  exo-sim --robot lle --reference gait
  exo-sim --robot lle --reference step --step 0.5
  exo-sim --robot rax1_linear --exercise abduction --form sine
  exo-sim --robot rax1 --exercise flexion --form pulse --range-deg 0 60

exit status: 0 ok, 1 the closed loop diverged, 2 bad option or value
"""


def build_parser() -> argparse.ArgumentParser:
    """The ``exo-sim`` argument parser."""
    p = argparse.ArgumentParser(
        prog="exo-sim",
        description=(
            "Offline closed-loop simulation of an exoskeleton with the papers' published PID "
            "gains; prints per-joint RMSE, IAE, ME (max |e|), AE (mean |e|), overshoot, rise "
            "and settling time. Angles in rad, time in s; exercise ranges in degrees."
        ),
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog=EPILOG,
    )
    p.add_argument("--robot", choices=ROBOTS, default="lle", help="plant (default: lle)")
    p.add_argument(
        "--reference",
        choices=REFERENCES,
        default=None,
        help="reference kind (default: gait for lle, exercise for rax1*)",
    )
    p.add_argument(
        "--gains",
        default=None,
        help="published gain set: lle: abbo; rax1*: "
        + ", ".join(RAX1_TABLES)
        + " (default: abbo / abc-iae)",
    )
    p.add_argument(
        "--inductance",
        choices=("mH", "H"),
        default="mH",
        help="LLE armature inductance reading: 1.372 mH (default) or 1.372 H",
    )
    p.add_argument("--dt", type=float, default=1e-3, help="control period, s (default 1e-3)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help="simulated time, s (default: 3 s step, 3 strides gait, 2 exercise "
        "cycles after the blend-in)",
    )
    p.add_argument("--format", choices=("table", "json"), default="table", help="output format")
    g = p.add_argument_group("step reference")
    g.add_argument("--step", type=float, default=0.5, help="step size, rad (default 0.5)")
    g = p.add_argument_group("gait reference (eqs. 41-44)")
    g.add_argument(
        "--gait-f",
        type=float,
        default=np.pi,
        help="gait angular frequency f, rad/s (default pi: 2 s stride)",
    )
    g = p.add_argument_group("shoulder exercise (RAX-1)")
    g.add_argument(
        "--exercise",
        choices=EXERCISES,
        default="abduction",
        help="rotation (j1, ROM -50..90 deg), abduction or flexion (j2, 0..180 deg)",
    )
    g.add_argument("--form", choices=FORMS, default="sine", help="waveform (default sine)")
    g.add_argument(
        "--range-deg",
        type=float,
        nargs=2,
        default=(0.0, 90.0),
        metavar=("LO", "HI"),
        help="exercise range, deg (default 0 90)",
    )
    g.add_argument("--freq-hz", type=float, default=0.25, help="cycle frequency, Hz (0.25)")
    g.add_argument("--repetitions", type=int, default=None, help="number of cycles")
    g.add_argument(
        "--v-max",
        type=float,
        default=DEFAULT_V_MAX,
        help=f"velocity limit, rad/s (default {DEFAULT_V_MAX:.4g})",
    )
    g.add_argument(
        "--q-start-deg",
        type=float,
        default=0.0,
        help="start position of the exercise joint, deg (default 0)",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``exo-sim``; returns the exit status (0 ok, 2 bad option, 1 unstable)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.reference is None:
        args.reference = "gait" if args.robot == "lle" else "exercise"
    if args.gains is None:
        args.gains = DEFAULT_GAINS[args.robot]
    if args.robot == "lle" and args.reference == "exercise":
        parser.error("--reference exercise needs --robot rax1 or rax1_linear")
    if args.robot != "lle" and args.reference == "gait":
        parser.error("--reference gait needs --robot lle")
    try:
        info, rows = run(args)
    except ConfigError as exc:
        parser.error(str(exc))
    if args.format == "json":
        out = dict(
            info,
            metrics=[
                {
                    k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                    for k, v in vars(r).items()
                }
                for r in rows
            ],
        )
        print(json.dumps(out, default=float, indent=2))
    else:
        desc = ", ".join(f"{k}={v}" for k, v in info.items() if k not in ("joints", "unstable"))
        print(f"exo-sim: {desc}")
        print(format_table(rows))
        if info["unstable"]:
            print("WARNING: the closed loop diverged (metrics are inf/NaN)")
    return 1 if info["unstable"] else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
