"""The running plant as the tuner sees it, and the tuning problem of one joint on it.

:func:`plant_info_from_params` turns the parameters read from ``plant_sim`` into
:class:`PlantInfo`; :func:`check_joints` checks the joints to tune against it;
:func:`build_problem` makes the :class:`exo_tuner.problems.TuningProblem` of one joint on
that model, rate and initial state. Gains move between a (6,) vector and the PID nodes'
parameters ``gains.<joint>.<gain>`` with :func:`gains_from_params` / :func:`gains_to_params`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from exo_msgs_py.topics import GAIN_NAMES, RATE_HZ_MAX, ROBOT_JOINTS
from exo_sim.errors import ConfigError, check_choice, check_range
from exo_tuner.service.settings import TunerSettings

#: Gains of a joint without a PID node (``plant_sim`` applies u = 0 to it): output 0.
ZERO_GAINS = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 100.0])
#: ``plant_sim`` robot -> (``make_problem`` robot, model).
PROBLEM_MODEL: dict[str, tuple[str, str | None]] = {
    "lle": ("lle", None),
    "rax1": ("rax1", "nonlinear"),
    "rax1_linear": ("rax1", "linear"),
}
#: Parameters read from ``plant_sim`` (unset ones come back as None).
PLANT_PARAMS: tuple[str, ...] = (
    "robot",
    "rate_hz",
    "mode",
    "initial_positions",
    "initial_velocities",
    "controlled_joints",
    "inductance",
)

#: Lowest ``plant_sim`` rate the tuner accepts, Hz: the tuner's own bound, kept as it was
#: before the move (the nodes accept ``(0, RATE_HZ_MAX]``); a slower plant is refused.
TUNER_RATE_HZ_MIN = 1.0


@dataclass(frozen=True)
class PlantInfo:
    """What the tuner needs from the running ``plant_sim``.

    Attributes
    ----------
    robot : str
        ``lle`` | ``rax1`` | ``rax1_linear``.
    rate_hz : float
    mode : str
    joints : tuple of str
        Every joint of the robot, plant order.
    controlled : tuple of str
        Joints with a PID node (the others get u = 0).
    q0, dq0 : ndarray
        Initial positions (rad) and velocities (rad/s), plant order.
    inductance : str
        LLE armature reading (``mH`` unless ``plant_sim`` says otherwise).
    """

    robot: str
    rate_hz: float
    mode: str
    joints: tuple[str, ...]
    controlled: tuple[str, ...]
    q0: np.ndarray
    dq0: np.ndarray
    inductance: str = "mH"

    @property
    def dt(self) -> float:
        """Control period, s."""
        return 1.0 / self.rate_hz

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(
            robot=self.robot,
            rate_hz=self.rate_hz,
            mode=self.mode,
            joints=list(self.joints),
            controlled=list(self.controlled),
            initial_positions=self.q0.tolist(),
            initial_velocities=self.dq0.tolist(),
            inductance=self.inductance,
        )


def plant_info_from_params(values: Mapping[str, Any]) -> PlantInfo:
    """Turn the parameters read from ``plant_sim`` into :class:`PlantInfo`.

    Parameters
    ----------
    values : mapping
        ``{name: python value or None}`` for :data:`PLANT_PARAMS`.

    Raises
    ------
    ConfigError
        ``plant_sim.<name>`` when a value is missing or outside what the tuner supports.
    """
    robot = values.get("robot")
    if robot is None:
        raise ConfigError("plant_sim.robot", "is not set: cannot tell which model to tune on")
    robot = check_choice("plant_sim.robot", robot, tuple(PROBLEM_MODEL))
    rate = values.get("rate_hz")
    if rate is None:
        raise ConfigError("plant_sim.rate_hz", "is not set: cannot tell the control rate")
    rate = float(check_range("plant_sim.rate_hz", float(rate), TUNER_RATE_HZ_MIN, RATE_HZ_MAX))
    joints = ROBOT_JOINTS[robot]
    n = len(joints)

    def vec(name: str) -> np.ndarray:
        v = values.get(name)
        if v is None:
            return np.zeros(n)
        arr = np.asarray(list(v), dtype=float)
        if arr.shape != (n,):
            raise ConfigError(f"plant_sim.{name}", f"has {arr.size} values, expected {n}")
        return arr

    ctl = values.get("controlled_joints")
    controlled = joints if ctl is None else tuple(j for j in joints if j in list(ctl))
    inductance = values.get("inductance") or "mH"
    return PlantInfo(
        robot=robot,
        rate_hz=rate,
        mode=str(values.get("mode") or "lockstep"),
        joints=joints,
        controlled=controlled,
        q0=vec("initial_positions"),
        dq0=vec("initial_velocities"),
        inductance=str(inductance),
    )


def check_joints(settings: TunerSettings, info: PlantInfo) -> tuple[str, ...]:
    """Return the joints to tune (``settings.joints`` or every controlled joint).

    Raises
    ------
    ConfigError
        ``joints`` naming a joint the running robot does not have or that has no PID node.
    """
    joints = settings.joints or info.controlled
    if not joints:
        raise ConfigError("joints", f"is empty and plant_sim ({info.robot}) controls no joint")
    for j in joints:
        if j not in info.joints:
            raise ConfigError(
                "joints",
                f"holds {j!r}, not a joint of the running robot "
                f"{info.robot!r} (one of {', '.join(info.joints)})",
            )
        if j not in info.controlled:
            raise ConfigError(
                "joints",
                f"holds {j!r}, which plant_sim does not control "
                f"(controlled_joints = {list(info.controlled)})",
            )
    if settings.reference in ("gait", "gait_data") and info.robot != "lle":
        raise ConfigError(
            "reference",
            f"= {settings.reference!r} needs the LLE; plant_sim runs "
            f"{info.robot!r} (use step or exercise)",
        )
    if settings.reference == "exercise" and info.robot == "lle":
        raise ConfigError(
            "reference",
            "= 'exercise' is a RAX-1 shoulder exercise; plant_sim "
            "runs 'lle' (use step, gait or gait_data)",
        )
    return tuple(joints)


def problem_joints(robot: str, joint: str) -> tuple[str, ...]:
    """Joints of the plant of the tuning problem of ``joint`` (the LLE leg, or j1, j2)."""
    if robot == "lle":
        side = joint.split("_")[0]
        return (f"{side}_hip", f"{side}_knee")
    return ROBOT_JOINTS[robot]


def gains_needed(info: PlantInfo, joints: Sequence[str]) -> list[str]:
    """The controlled joints whose gains in use a run on ``joints`` reads: every controlled
    joint of the tuned joints' problem plants (the others are held at those gains), in plant
    order."""
    return [
        j
        for j in info.joints
        if j in info.controlled and any(j in problem_joints(info.robot, jt) for jt in joints)
    ]


def gains_from_params(joint: str, values: Mapping[str, Any]) -> np.ndarray:
    """(6,) gains of ``joint`` from ``{'gains.<joint>.kp': ..., ...}`` read from its node.

    Raises
    ------
    ConfigError
        If a gain is missing or not a number.
    """
    out = np.empty(6)
    for i, g in enumerate(GAIN_NAMES):
        name = f"gains.{joint}.{g}"
        v = values.get(name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ConfigError(f"pid_{joint}.{name}", f"= {v!r} is not a finite number")
        out[i] = float(v)
    return out


#: PID output-limit parameters read with the gains (the prediction simulates them).
PID_CONFIG_PARAMS: tuple[str, ...] = ("u_min", "u_max", "anti_windup", "tt")


def pid_configs_for(
    prob, configs: Mapping[str, Mapping[str, Any]] | None
) -> tuple[list, list[str]]:
    """Per-joint :class:`exo_sim.pid.PIDConfig` of ``prob``'s plant, and warnings.

    A joint whose node parameters are in ``configs`` gets its ``u_min``, ``u_max``,
    ``anti_windup``, ``tt``; the others the offline default (± the joint's input limit,
    clamping). A warning names every node that differs from the default, because the search
    itself runs with the default limits.
    """
    from exo_sim.pid import PIDConfig

    out, warnings = [], []
    for j, lim in zip(prob.plant.joint_names, prob.plant.limits, strict=True):
        default = PIDConfig.symmetric(float(lim.u_max))
        values = (configs or {}).get(j)
        if not values or any(values.get(k) is None for k in PID_CONFIG_PARAMS):
            out.append(default)
            continue
        cfg = PIDConfig(
            float(values["u_min"]),
            float(values["u_max"]),
            str(values["anti_windup"]),
            float(values["tt"]),
        )
        if cfg != default:
            warnings.append(
                f"pid_{j} runs u in [{cfg.u_min:g}, {cfg.u_max:g}], "
                f"{cfg.anti_windup}: the search used [{default.u_min:g}, "
                f"{default.u_max:g}], clamping (the predicted costs use the node's)"
            )
        out.append(cfg)
    return out, warnings


def gains_to_params(joint: str, gains: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{'gains.<joint>.kp': ..., ...}`` of (6,) gains."""
    return {f"gains.{joint}.{g}": float(v) for g, v in zip(GAIN_NAMES, gains, strict=True)}


def gains_dict(gains: Sequence[float] | np.ndarray) -> dict[str, float]:
    """``{'kp': ..., ..., 'n': ...}``."""
    return {g: float(v) for g, v in zip(GAIN_NAMES, gains, strict=True)}


def build_problem(
    settings: TunerSettings, info: PlantInfo, joint: str, gain_set: Mapping[str, np.ndarray]
):
    """The tuning problem of ``joint`` on the running plant's model, rate and initial state.

    Parameters
    ----------
    settings : TunerSettings
    info : PlantInfo
    joint : str
    gain_set : mapping
        Gains in use (or already tuned) of every controlled joint; the other joints of the
        problem's plant are held by their gains here, or by :data:`ZERO_GAINS` if they have no
        PID node (``plant_sim`` gives them u = 0).

    Returns
    -------
    exo_tuner.problems.TuningProblem
    """
    from exo_tuner.problems import make_problem

    robot, model = PROBLEM_MODEL[info.robot]
    names = problem_joints(info.robot, joint)
    hold = np.array(
        [gain_set.get(j, ZERO_GAINS) if j in info.controlled else ZERO_GAINS for j in names],
        dtype=float,
    )
    kw: dict[str, Any] = dict(
        reference=settings.reference,
        model=model,
        dt=info.dt,
        ms_max=settings.ms_max,
        hold_gains=hold,
    )
    if settings.t_final:
        kw["t_final"] = settings.t_final
    if settings.step:
        kw["step"] = settings.step
    if robot == "lle":
        kw["inductance"] = info.inductance
    if settings.reference == "gait_data":
        kw.update(gait_file=settings.gait_file, stride_time=settings.stride_time)
    prob = make_problem(robot, joint, settings.objective, **kw)
    if tuple(prob.plant.joint_names) != names:  # the contract of problem_joints
        raise ConfigError(
            "joint",
            f"= {joint!r}: problem plant joints {prob.plant.joint_names} differ from {names}",
        )
    _apply_initial_state(prob, info)
    return prob


def _apply_initial_state(prob, info: PlantInfo) -> None:
    """Start the problem where ``plant_sim`` starts (its initial positions and velocities)."""
    idx = [info.joints.index(j) for j in prob.plant.joint_names]
    q0, dq0 = info.q0[idx], info.dq0[idx]
    if not (np.any(q0) or np.any(dq0)):
        return
    prob.x0 = np.asarray(prob.plant.initial_state(q0, dq0), dtype=float)
    n = prob.r.shape[0]
    if prob.reference == "step":
        r = np.tile(q0, (n, 1))
        r[:, prob.joint_index] += prob.settings["step"]
        prob.r = r
    elif prob.reference == "exercise":
        from exo_sim.references import ExerciseReference, ShoulderExercise

        exo = ShoulderExercise(
            exercise=prob.settings["exercise"],
            form=prob.settings["form"],
            repetitions=1,
            joint=prob.joint,
        )
        ref = ExerciseReference(exo, tuple(q0), prob.plant.joint_names)
        prob.r = np.ascontiguousarray(ref.sample(prob.t)[0])
    elif prob.reference == "gait_data":  # the blend starts where the legs are
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        q_legs = np.zeros(4)
        q_legs[[0, 1] if prob.plant.joint_names[0].startswith("left") else [2, 3]] = q0
        gait = GaitDataReference(
            gait_data_curves(prob.settings["gait_file"]),
            prob.settings["stride_time"],
            q_start=tuple(q_legs),
        )
        cols = [gait.joint_names.index(j) for j in prob.plant.joint_names]
        prob.r = np.ascontiguousarray(gait.sample(prob.t)[0][:, cols])
    # gait: the reference does not depend on the start


def design_vector(prob, gains: Sequence[float] | np.ndarray) -> np.ndarray | None:
    """The design vector of ``prob`` whose gains are exactly ``gains`` (6,), or None.

    LLE: ``[Kp, Ki, Kd·N, N]`` when ``b = c = 1``; RAX-1: ``[Kp, Ki, Kd, b, c]`` when ``N`` is
    the problem's fixed N. Gains outside that form (possible for gains in use) give None.
    """
    g = np.asarray(gains, dtype=float)
    if prob.robot == "lle":
        if g[3] != 1.0 or g[4] != 1.0:
            return None
        x = np.array([g[0], g[1], g[2] * g[5], g[5]])
    else:
        if prob.n_filter is None or g[5] != prob.n_filter:
            return None
        x = g[:5].copy()
    return x if np.allclose(prob.gains(x), g, rtol=1e-12, atol=0.0) else None
