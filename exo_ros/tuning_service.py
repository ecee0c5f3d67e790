"""Pure logic of the ``tuner`` node (no ROS import): settings, problems, checks, push, summary.

The node (:mod:`exo_ros.nodes.tuner`) only moves values between ROS and these functions:

1. :func:`settings_from_params` validates the node's parameters into :class:`TunerSettings`.
2. :func:`plant_info_from_params` turns the parameters read from the running ``plant_sim``
   (robot, rate, initial state, controlled joints) into :class:`PlantInfo`;
   :func:`check_joints` checks the joints to tune against it.
3. :func:`run_tuning` builds one :class:`exo_tuner.problems.TuningProblem` per joint on that
   model and rate (:func:`build_problem`), runs :func:`exo_tuner.tune` with a progress and
   cancel callback, and evaluates the new gains and the gains in use on the same objective.
4. :func:`pre_push_checks` decides whether the gains may be pushed (stable on the linearised
   loop, ``Ms <= ms_max``, better than the gains in use).
5. :func:`push_all_or_nothing` pushes with a caller-supplied setter and restores the nodes
   already changed if one rejects or does not answer.
6. :func:`build_summary` / :func:`save_results` give the JSON summary and the params YAML.

See ``docs/tuning-service.md``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from uuid import uuid4

import numpy as np

from exo_sim.errors import ConfigError, check_choice, check_range
from exo_tuner.problems import REFERENCES  # step, exercise, gait, gait_data

#: Gain vector layout (``docs/architecture.md``).
GAIN_NAMES: tuple[str, ...] = ("kp", "ki", "kd", "b", "c", "n")
#: Gains of a joint without a PID node (``plant_sim`` applies u = 0 to it): output 0.
ZERO_GAINS = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 100.0])
#: ``plant_sim`` robot -> (``make_problem`` robot, model).
PROBLEM_MODEL: dict[str, tuple[str, str | None]] = {
    "lle": ("lle", None),
    "rax1": ("rax1", "nonlinear"),
    "rax1_linear": ("rax1", "linear"),
}
#: Joints of every robot ``plant_sim`` accepts, in plant order.
ROBOT_JOINTS: dict[str, tuple[str, ...]] = {
    "lle": ("left_hip", "left_knee", "right_hip", "right_knee"),
    "rax1": ("j1", "j2"),
    "rax1_linear": ("j1", "j2"),
}
ALL_JOINTS: tuple[str, ...] = ("left_hip", "left_knee", "right_hip", "right_knee", "j1", "j2")
#: Parameters read from ``plant_sim`` (unset ones come back as None).
PLANT_PARAMS: tuple[str, ...] = ("robot", "rate_hz", "mode", "initial_positions",
                                 "initial_velocities", "controlled_joints", "inductance")


def _algorithm_names() -> tuple[str, ...]:
    from exo_tuner import ALGORITHM_NAMES

    return tuple(ALGORITHM_NAMES)


def _objective_names() -> tuple[str, ...]:
    from exo_tuner.problems import OBJECTIVES

    return tuple(OBJECTIVES)


#: Robots a tuner can meet (``plant_sim``'s ``robot``), warmed when the plant is unknown.
WARM_ROBOTS: tuple[str, ...] = ("lle", "rax1", "rax1_linear")
#: Stable gains to warm the kernels with (values do not matter to numba, stability to the
#: checks that the first call runs too): the bundled gains files.
_WARM_GAINS_FILES = {"lle": "lle_abbo_gains.yaml", "rax1": "rax1_abc_gains.yaml",
                     "rax1_linear": "rax1_abc_gains.yaml"}


def _warm_gains(robot: str, joints: Sequence[str]) -> dict[str, np.ndarray]:
    import yaml

    path = Path(__file__).resolve().parent / "config" / _WARM_GAINS_FILES.get(robot, "")
    flat: dict[str, Any] = {}
    try:
        doc = yaml.safe_load(path.read_text()) or {}
        for section in doc.values():
            for j, g in ((section or {}).get("ros__parameters", {}).get("gains") or {}).items():
                flat.update({f"gains.{j}.{k}": v for k, v in g.items()})
    except (OSError, AttributeError, ValueError):
        pass
    out = {}
    for j in joints:
        try:
            out[j] = gains_from_params(j, flat)
        except ConfigError:
            out[j] = np.array([1.0, 0.0, 0.0, 1.0, 1.0, 100.0])
    return out


def warm_up(plant_values: Mapping[str, Any] | None = None,
            settings_values: Mapping[str, Any] | None = None) -> list[str]:
    """Compile (or load from the numba cache) exactly what the first tuning call runs.

    One tiny :func:`run_tuning` (population 4, one iteration, 50 ms horizon, no push) of
    the tuner's own code path: the batched closed loop of the plant ``plant_values``
    describes (``plant_sim``'s :data:`PLANT_PARAMS`: robot, rate, inductance, ...; when
    None, every robot of :data:`WARM_ROBOTS` at 1 kHz) with the settings
    ``settings_values`` (the node's; algorithm, objective, reference, joints), then the
    final checks (Ms, the step evaluation). Returns the robots warmed.
    """
    import tempfile

    import exo_tuner  # noqa: F401
    from exo_sim import robustness  # noqa: F401
    from exo_tuner import problems  # noqa: F401

    plants = ([dict(plant_values)] if plant_values else
              [{"robot": r, "rate_hz": 1000.0} for r in WARM_ROBOTS])
    warmed = []
    with tempfile.TemporaryDirectory() as d:
        tiny = {"population": 4, "iterations": 1, "t_final": 0.05, "push": False,
                "results_dir": d}
        for values in plants:
            info = plant_info_from_params(values)
            gains = _warm_gains(info.robot, info.controlled)
            for base in (dict(settings_values or {}), {}):  # the node's settings, else defaults
                raw = {k: spec.default for k, spec in SETTINGS.items()}
                raw.update({k: v for k, v in base.items() if k in SETTINGS})
                raw.update(tiny)
                try:
                    settings = settings_from_params(raw)
                    joints = check_joints(settings, info)
                    run_tuning(settings, info, joints, gains)
                except ConfigError:
                    continue  # e.g. reference 'exercise' set, plant an LLE: the defaults
                warmed.append(info.robot)
                break
    return warmed


# --------------------------------------------------------------------------- settings
@dataclass(frozen=True)
class SettingSpec:
    """One tuner parameter: default, description, validator ``value -> value``."""

    default: Any
    description: str
    check: Callable[[str, Any], Any]


def _int_in(lo: int, hi: int) -> Callable[[str, Any], int]:
    def check(name: str, value: Any) -> int:
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
            raise ConfigError(name, f"= {value!r} must be an integer in [{lo}, {hi}]")
        if not lo <= int(value) <= hi:
            raise ConfigError(name, f"= {value} is outside the allowed range [{lo}, {hi}]")
        return int(value)

    return check


def _float_in(lo: float, hi: float, zero_ok: bool = False) -> Callable[[str, Any], float]:
    def check(name: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
            raise ConfigError(name, f"= {value!r} must be a number in [{lo:g}, {hi:g}]")
        if zero_ok and float(value) == 0.0:
            return 0.0
        return float(check_range(name, float(value), lo, hi))

    return check


def _choice(choices: Callable[[], Sequence[str]]) -> Callable[[str, Any], str]:
    def check(name: str, value: Any) -> str:
        return check_choice(name, value, choices())

    return check


def _check_joints_param(name: str, value: Any) -> tuple[str, ...]:
    if isinstance(value, str) or not isinstance(value, (list, tuple)):
        raise ConfigError(name, f"= {value!r} must be a list of joint names")
    joints = tuple(str(j) for j in value)
    for j in joints:
        if j not in ALL_JOINTS:
            raise ConfigError(name, f"holds {j!r}, not a joint of any robot "
                              f"(one of {', '.join(ALL_JOINTS)})")
    if len(set(joints)) != len(joints):
        raise ConfigError(name, f"= {list(joints)} lists a joint twice")
    return joints


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(name, f"= {value!r} must be true or false")
    return value


def _check_scheduler(name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(name, f"= {value!r} must be '' (in-process) or a Dask scheduler "
                          "address tcp://host:port")
    v = value.strip()
    if not v:
        return ""
    rest = v.split("://", 1)[1] if "://" in v else v
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(name, f"= {value!r} is not a Dask scheduler address: expected '' "
                          "(in-process) or tcp://host:port with port in [1, 65535]")
    return v if "://" in v else f"tcp://{v}"


def _check_str(name: str, value: Any) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ConfigError(name, f"= {value!r} must be a non-empty path")
    return value


def _check_gait_file(name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(name, f"= {value!r} must be a path (or '' when unused)")
    return value


#: Every tuner parameter (name -> spec). Ranges are the allowed ranges quoted in errors.
SETTINGS: dict[str, SettingSpec] = {
    "algorithm": SettingSpec("pso", "optimiser: abc, pso, abbo, abbo[blend], ga, bbo, ...",
                             _choice(_algorithm_names)),
    "objective": SettingSpec("iae", "cost of the tuned joint: ise, iae, itse, itae, rmse",
                             _choice(_objective_names)),
    "reference": SettingSpec("step", "reference of the objective: step, exercise (RAX-1), "
                             "gait, gait_data (LLE)", _choice(lambda: REFERENCES)),
    "gait_file": SettingSpec("", "gait_data: .gcd or .csv gait curves ('normal' = gaitutils' "
                             "normal data)", _check_gait_file),
    "stride_time": SettingSpec(2.0, "gait_data: stride period, s [0.2, 60]",
                               _float_in(0.2, 60.0)),
    "joints": SettingSpec([""], "joints to tune ([''] or [] = every joint with a PID node)",
                          _check_joints_param),
    "population": SettingSpec(20, "population size [2, 1000]", _int_in(2, 1000)),
    "iterations": SettingSpec(30, "iterations [1, 100000]", _int_in(1, 100000)),
    "seed": SettingSpec(1, "random seed [0, 2147483647]", _int_in(0, 2**31 - 1)),
    "ms_max": SettingSpec(2.0, "largest sensitivity peak Ms allowed [1, 100]",
                          _float_in(1.0, 100.0)),
    "push": SettingSpec(True, "push the gains to the PID nodes if every check passes",
                        _check_bool),
    "t_final": SettingSpec(0.0, "horizon of the objective, s (0 = problem default) [0.001, 600]",
                           _float_in(1e-3, 600.0, zero_ok=True)),
    "step": SettingSpec(0.0, "step size, rad (0 = problem default) [-10, 10]",
                        _float_in(-10.0, 10.0, zero_ok=True)),
    "results_dir": SettingSpec("tuner_results", "folder of the summaries and params YAML",
                               _check_str),
    "service_timeout": SettingSpec(5.0, "timeout of every call to another node, s [0.1, 120]",
                                   _float_in(0.1, 120.0)),
    "scheduler": SettingSpec("", "Dask scheduler tcp://host:port that runs the per-joint "
                             "searches ('' = in this process)", _check_scheduler),
}


@dataclass(frozen=True)
class TunerSettings:
    """Validated tuner settings (see :data:`SETTINGS` for meaning and ranges)."""

    algorithm: str
    objective: str
    reference: str
    gait_file: str
    stride_time: float
    joints: tuple[str, ...]
    population: int
    iterations: int
    seed: int
    ms_max: float
    push: bool
    t_final: float
    step: float
    results_dir: str
    service_timeout: float
    scheduler: str = ""

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return {name: (list(v) if isinstance(v, tuple) else v)
                for name, v in self.__dict__.items()}


def check_setting(name: str, value: Any) -> Any:
    """Validate one tuner parameter; return the normalised value.

    Raises
    ------
    ConfigError
        Naming the parameter, the value and the allowed range or choices.
    """
    if name not in SETTINGS:
        raise ConfigError(name, f"is not a tuner setting (one of {', '.join(SETTINGS)})")
    if name == "joints" and isinstance(value, (list, tuple)):
        value = [j for j in value if j != ""]
    return SETTINGS[name].check(name, value)


def settings_from_params(params: Mapping[str, Any]) -> TunerSettings:
    """Build :class:`TunerSettings` from the node's parameter values (missing = default)."""
    values = {name: check_setting(name, params.get(name, spec.default))
              for name, spec in SETTINGS.items()}
    return TunerSettings(**values)


# --------------------------------------------------------------------------- plant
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
        return dict(robot=self.robot, rate_hz=self.rate_hz, mode=self.mode,
                    joints=list(self.joints), controlled=list(self.controlled),
                    initial_positions=self.q0.tolist(), initial_velocities=self.dq0.tolist(),
                    inductance=self.inductance)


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
    rate = float(check_range("plant_sim.rate_hz", float(rate), 1.0, 20000.0))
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
    return PlantInfo(robot=robot, rate_hz=rate, mode=str(values.get("mode") or "lockstep"),
                     joints=joints, controlled=controlled, q0=vec("initial_positions"),
                     dq0=vec("initial_velocities"), inductance=str(inductance))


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
            raise ConfigError("joints", f"holds {j!r}, not a joint of the running robot "
                              f"{info.robot!r} (one of {', '.join(info.joints)})")
        if j not in info.controlled:
            raise ConfigError("joints", f"holds {j!r}, which plant_sim does not control "
                              f"(controlled_joints = {list(info.controlled)})")
    if settings.reference in ("gait", "gait_data") and info.robot != "lle":
        raise ConfigError("reference", f"= {settings.reference!r} needs the LLE; plant_sim runs "
                          f"{info.robot!r} (use step or exercise)")
    if settings.reference == "exercise" and info.robot == "lle":
        raise ConfigError("reference", "= 'exercise' is a RAX-1 shoulder exercise; plant_sim "
                          "runs 'lle' (use step, gait or gait_data)")
    return tuple(joints)


def problem_joints(robot: str, joint: str) -> tuple[str, ...]:
    """Joints of the plant of the tuning problem of ``joint`` (the LLE leg, or j1, j2)."""
    if robot == "lle":
        side = joint.split("_")[0]
        return (f"{side}_hip", f"{side}_knee")
    return ROBOT_JOINTS[robot]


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


def pid_configs_for(prob, configs: Mapping[str, Mapping[str, Any]] | None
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
        cfg = PIDConfig(float(values["u_min"]), float(values["u_max"]),
                        str(values["anti_windup"]), float(values["tt"]))
        if cfg != default:
            warnings.append(f"pid_{j} runs u in [{cfg.u_min:g}, {cfg.u_max:g}], "
                            f"{cfg.anti_windup}: the search used [{default.u_min:g}, "
                            f"{default.u_max:g}], clamping (the predicted costs use the node's)")
        out.append(cfg)
    return out, warnings


def gains_to_params(joint: str, gains: Sequence[float]) -> dict[str, float]:
    """``{'gains.<joint>.kp': ..., ...}`` of (6,) gains."""
    return {f"gains.{joint}.{g}": float(v) for g, v in zip(GAIN_NAMES, gains, strict=True)}


def gains_dict(gains: Sequence[float]) -> dict[str, float]:
    """``{'kp': ..., ..., 'n': ...}``."""
    return {g: float(v) for g, v in zip(GAIN_NAMES, gains, strict=True)}


# --------------------------------------------------------------------------- problems
def build_problem(settings: TunerSettings, info: PlantInfo, joint: str,
                  gain_set: Mapping[str, np.ndarray]):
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
    hold = np.array([gain_set.get(j, ZERO_GAINS) if j in info.controlled else ZERO_GAINS
                     for j in names], dtype=float)
    kw: dict[str, Any] = dict(reference=settings.reference, model=model, dt=info.dt,
                              ms_max=settings.ms_max, hold_gains=hold)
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
        raise ConfigError("joint", f"= {joint!r}: problem plant joints "
                          f"{prob.plant.joint_names} differ from {names}")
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

        exo = ShoulderExercise(exercise=prob.settings["exercise"], form=prob.settings["form"],
                               repetitions=1, joint=prob.joint)
        ref = ExerciseReference(exo, tuple(q0), prob.plant.joint_names)
        prob.r = np.ascontiguousarray(ref.sample(prob.t)[0])
    elif prob.reference == "gait_data":  # the blend starts where the legs are
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        q_legs = np.zeros(4)
        q_legs[[0, 1] if prob.plant.joint_names[0].startswith("left") else [2, 3]] = q0
        ref = GaitDataReference(gait_data_curves(prob.settings["gait_file"]),
                                prob.settings["stride_time"], q_start=tuple(q_legs))
        cols = [ref.joint_names.index(j) for j in prob.plant.joint_names]
        prob.r = np.ascontiguousarray(ref.sample(prob.t)[0][:, cols])
    # gait: the reference does not depend on the start


def design_vector(prob, gains: Sequence[float]) -> np.ndarray | None:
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


def evaluate_gains(prob, gains_all: np.ndarray, pid_config=None,
                   x: np.ndarray | None = None) -> dict[str, Any]:
    """Metrics of a full gain set ``(n_joints, 6)`` on ``prob``'s tuned joint.

    ``cost`` is the objective (the tracking cost alone, no Ms constraint), then ``ise``,
    ``iae``, ``itse``, ``itae``, ``rmse``, ``me``, ``ae``, ``overshoot``, ``rise_time``,
    ``settling_time`` (``None`` unless the reference is a step, with the reason in
    ``step_metrics``), ``u_peak``, ``unstable`` (the simulation diverged). ``pid_config``:
    the controllers' limits (:func:`exo_sim.closed_loop.simulate_costs`; default ± u_max).

    Linearised loop at the problem's operating point (``operating_point``):

    * ``stable`` and ``ms`` (the pre-push checks): :func:`exo_sim.robustness.closed_loop_stable`
      (every controlled joint of the problem's plant closed by ``gains_all``; a joint held by
      zero gains has no controller and stays open) and
      :func:`exo_sim.robustness.sensitivity_peak` (the tuned joint's loop with the other
      joints closed) — the contract's one implementation. If that module is missing, the
      problem's own values below are used instead (``robustness`` says which).
    * ``ms_search``, ``growth_rate``: the problem's
      :meth:`~exo_tuner.problems.TuningProblem.sensitivity_peaks` and
      :meth:`~exo_tuner.problems.TuningProblem.growth_rate` (the same functions of
      :mod:`exo_sim.robustness`, with the other joints at the problem's held gains, which
      differ from ``gains_all`` once another joint has been tuned), when the tuned joint's
      design vector ``x`` is given.
    """
    from exo_sim.closed_loop import simulate_costs

    G = np.asarray(gains_all, dtype=float)
    c = simulate_costs(prob.plant, G[None], prob.r, prob.dt, prob.x0, pid_config=pid_config)
    j = prob.joint_index
    out: dict[str, Any] = {}
    for k, v in c.as_dict().items():
        v = np.asarray(v)
        out[k] = bool(v[0]) if v.ndim == 1 else float(v[0, j])
    out["cost"] = out[prob.objective_name] if not out["unstable"] else math.inf
    # overshoot, rise and settling time are defined for a step only (exo_sim.metrics)
    from exo_sim.metrics import step_instant, step_metrics_reason

    reason = step_metrics_reason(prob.r[:, j])
    if reason is None and step_instant(prob.r[:, j]) != 0:
        reason = "the step is not at t = 0 (the cost kernel measures from t = 0)"
    if reason is not None:
        out.update(overshoot=None, rise_time=None, settling_time=None,
                   step_metrics=f"not applicable: {reason}")
    else:
        out["step_metrics"] = "step"
    out.update(stable=None, ms=None, ms_search=None, growth_rate=None)
    notes = []
    if x is not None:
        if not np.allclose(prob.gains(x), G[j], rtol=1e-12, atol=0.0):
            raise ConfigError("x", f"= {np.asarray(x).tolist()} does not give the gains of "
                              f"{prob.joint} in gains_all")
        try:
            out["growth_rate"] = float(prob.growth_rate(x))
            out["ms_search"] = float(prob.sensitivity_peaks(np.atleast_2d(x))[0])
        except Exception as exc:  # noqa: BLE001 - reported
            notes.append(f"search loop: {type(exc).__name__}: {exc}")
    q0 = np.asarray(prob.operating_point, dtype=float)
    try:
        from exo_sim import robustness
    except ImportError:
        robustness = None
    if robustness is not None:
        try:
            out["stable"] = bool(robustness.closed_loop_stable(prob.plant, G, q0))
            out["ms"] = float(robustness.sensitivity_peak(prob.plant, prob.joint, G, q0))
            out["robustness"] = "exo_sim.robustness (the controlled joints closed)"
        except Exception as exc:  # noqa: BLE001 - reported, and the checks then fail
            notes.append(f"exo_sim.robustness: {type(exc).__name__}: {exc}")
    elif out["growth_rate"] is not None:
        out["stable"] = bool(out["growth_rate"] < 0.0)
        out["ms"] = out["ms_search"]
        out["robustness"] = "the problem's own values (exo_sim.robustness not available)"
    else:
        notes.append("no linearised-loop metrics: exo_sim.robustness not available and the "
                     "gains are not of the problem's form")
    if notes:
        out["linearised"] = "; ".join(notes)
    return out


def constrained_objective(prob, ms_max: float, joints_checked: Sequence[str]):
    """``prob``'s objective with the pre-push robustness checks as a hard constraint.

    A candidate costs ``inf`` unless the loop linearised at ``prob.operating_point`` with
    the candidate and the held gains is stable and ``Ms <= ms_max`` for every joint of
    ``joints_checked`` (the tuned joint and the joints of the same plant tuned before it),
    computed by :mod:`exo_sim.robustness` exactly as :func:`pre_push_checks` will. Returns
    None if :mod:`exo_sim.robustness` is missing (then the problem's own ``ms_max``
    constraint is used).
    """
    try:
        from exo_sim import robustness
    except ImportError:
        return None
    q0 = np.asarray(prob.operating_point, dtype=float)
    checked = [j for j in joints_checked if j in prob.plant.joint_names]

    def objective(X) -> np.ndarray:
        X = np.atleast_2d(np.asarray(X, dtype=float))
        cost = np.array(prob.objective(X), dtype=float)
        ok = np.flatnonzero(np.isfinite(cost))
        if ok.size:
            G = prob.gains_batch(X[ok])
            worst = np.zeros(ok.size)
            for j in checked:  # inf where the linearised closed loop is unstable
                ms = np.atleast_1d(robustness.sensitivity_peak(prob.plant, j, G, q0))
                worst = np.maximum(worst, ms)
            cost[ok[~(worst <= ms_max)]] = np.inf
        return cost

    return objective


# --------------------------------------------------------------------------- tuning
@dataclass
class JointResult:
    """Outcome of one joint: tuned gains, optimiser result, metrics new and in use."""

    joint: str
    gains: np.ndarray | None
    gains_in_use: np.ndarray
    x: np.ndarray | None = None
    nfev: int = 0
    nit: int = 0
    wall_time: float = 0.0
    message: str = ""
    success: bool = False
    metrics: dict[str, Any] = field(default_factory=dict)
    metrics_in_use: dict[str, Any] = field(default_factory=dict)


@dataclass
class TuningOutcome:
    """Outcome of :func:`run_tuning`."""

    joints: dict[str, JointResult]
    cancelled: bool
    wall_time: float
    problems: dict[str, dict] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def nfev(self) -> int:
        """Evaluations over every joint."""
        return sum(r.nfev for r in self.joints.values())

    def new_gain_set(self, in_use: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Gains in use with the tuned joints replaced by their new gains."""
        out = {k: np.asarray(v, dtype=float) for k, v in in_use.items()}
        for j, r in self.joints.items():
            if r.gains is not None:
                out[j] = r.gains
        return out


ProgressFn = Callable[[dict[str, Any]], None]


def search_joint(settings: TunerSettings, info: PlantInfo, joint: str,
                 current: Mapping[str, np.ndarray], tuned_before: Sequence[str],
                 callback: Callable | None = None) -> tuple[Any, dict]:
    """The search of one joint: its problem held at ``current``, the hard constraint of
    :func:`constrained_objective` over ``tuned_before`` and ``joint``; returns
    ``(OptimiseResult with gains, problem description)``. A plain function of its
    arguments, so that it runs the same in this process or on a Dask worker."""
    import exo_tuner

    prob = build_problem(settings, info, joint, current)
    desc = prob.describe()
    constrained = constrained_objective(prob, settings.ms_max, [*tuned_before, joint])
    if constrained is None:
        res = exo_tuner.tune(prob, settings.algorithm, iterations=settings.iterations,
                             population=settings.population, seed=settings.seed,
                             callback=callback)
    else:
        prob.ms_max = None  # the constraint is in `constrained`
        res = exo_tuner.minimise(constrained, prob.bounds, settings.algorithm,
                                 iterations=settings.iterations,
                                 population=settings.population, seed=settings.seed,
                                 callback=callback)
        res.gains = prob.gains(res.x)
    return res, desc


def _search_after(settings: TunerSettings, info: PlantInfo, joint: str,
                  gains_in_use: Mapping[str, np.ndarray], before: list) -> tuple[Any, dict]:
    """:func:`search_joint` after the joints of the same plant tuned before it (``before``:
    their ``(joint, (result, description))``, Dask futures resolved by the scheduler)."""
    current = {k: np.asarray(v, dtype=float) for k, v in gains_in_use.items()}
    tuned = []
    for j, (res, _desc) in before:
        if res.success:
            current[j] = np.asarray(res.gains, dtype=float)
            tuned.append(j)
    return search_joint(settings, info, joint, current, tuned)


def run_tuning(settings: TunerSettings, info: PlantInfo, joints: Sequence[str],
               gains_in_use: Mapping[str, np.ndarray], *,
               on_progress: ProgressFn | None = None,
               should_stop: Callable[[], bool] | None = None,
               pid_params: Mapping[str, Mapping[str, Any]] | None = None) -> TuningOutcome:
    """Tune ``joints`` one after the other, then evaluate the final gain set.

    Each joint's problem holds the other joints at the gains in use, or at the new gains of a
    joint tuned before it. The search's hard constraint is :func:`constrained_objective`
    (stable, ``Ms <= ms_max`` for this joint and the joints of its plant tuned before it),
    so that the final gain set passes the same checks before the push. ``on_progress``
    receives a dict after every iteration (``joint``, ``joint_index``, ``n_joints``,
    ``iteration``, ``iterations``, ``best_cost``, ``evaluations`` (this run, all joints),
    ``elapsed`` (s since the start)).
    ``should_stop`` is polled after every iteration; ``True`` stops the run (``cancelled``).
    ``pid_params``: ``{joint: {u_min, u_max, anti_windup, tt}}`` read from the PID nodes; the
    final evaluation simulates those limits (see :func:`pid_configs_for`).

    With ``settings.scheduler`` set, the searches run on that Dask cluster instead
    (:func:`run_searches_remote`: the same results; progress once per joint and every
    second); the final evaluation stays here.
    """
    t0 = time.monotonic()
    current = {k: np.asarray(v, dtype=float) for k, v in gains_in_use.items()}
    results: dict[str, JointResult] = {}
    problems: dict[str, dict] = {}
    done_nfev = 0
    cancelled = False
    stop = should_stop or (lambda: False)
    remote = None
    if settings.scheduler and not stop():
        remote = run_searches_remote(settings, info, joints, gains_in_use,
                                     on_progress=on_progress, should_stop=stop, t0=t0)
        cancelled = remote is None
    for ji, joint in enumerate(joints):
        if cancelled or stop():
            cancelled = True
            break

        def callback(it, _joint=joint, _ji=ji, _base=done_nfev) -> bool:
            if on_progress is not None:
                on_progress(dict(state="running", joint=_joint, joint_index=_ji,
                                 n_joints=len(joints), iteration=int(it.iteration),
                                 iterations=settings.iterations, best_cost=float(it.cost),
                                 evaluations=int(_base + it.nfev),
                                 elapsed=time.monotonic() - t0))
            return bool(stop())

        tuned_before = [j for j in joints[:ji] if results.get(j) and results[j].gains is not None]
        if remote is not None:
            res, problems[joint] = remote[joint]
        else:
            res, problems[joint] = search_joint(settings, info, joint, current, tuned_before,
                                                callback)
        done_nfev += int(res.nfev)
        jr = JointResult(joint=joint, gains=None, gains_in_use=current[joint].copy(),
                         nfev=int(res.nfev), nit=int(res.nit), wall_time=float(res.wall_time),
                         message=str(res.message), success=bool(res.success))
        results[joint] = jr
        if res.message == "stopped by the callback" and stop():
            cancelled = True
            break
        if res.success:
            jr.x = np.asarray(res.x, dtype=float)
            jr.gains = np.asarray(res.gains, dtype=float)
            current[joint] = jr.gains
    warnings: list[str] = []
    if not cancelled:
        for joint, jr in results.items():
            prob = build_problem(settings, info, joint, current)
            names = prob.plant.joint_names
            new = prob.hold_gains.copy()
            old = np.array([gains_in_use.get(j, ZERO_GAINS) if j in info.controlled
                            else ZERO_GAINS for j in names], dtype=float)
            cfgs, warn = pid_configs_for(prob, pid_params)
            warnings += [w for w in warn if w not in warnings]
            if jr.gains is not None:
                jr.metrics = evaluate_gains(prob, new, cfgs, jr.x)
            jr.metrics_in_use = evaluate_gains(prob, old, cfgs,
                                               design_vector(prob, jr.gains_in_use))
    return TuningOutcome(joints=results, cancelled=cancelled,
                         wall_time=time.monotonic() - t0, problems=problems,
                         warnings=warnings)


def run_searches_remote(settings: TunerSettings, info: PlantInfo, joints: Sequence[str],
                        gains_in_use: Mapping[str, np.ndarray], *,
                        on_progress: ProgressFn | None = None,
                        should_stop: Callable[[], bool] | None = None,
                        t0: float | None = None, poll_s: float = 1.0
                        ) -> dict[str, tuple[Any, dict]] | None:
    """Run the search of every joint on the Dask cluster of ``settings.scheduler``.

    A joint's search depends on the joints of the same plant before it (their new gains are
    held, and its constraint checks them), so those form a chain of Dask tasks; joints of
    different plants (the LLE's two legs) run side by side. Each search is
    :func:`search_joint` with the same arguments as in-process, so the gains are the same.
    ``on_progress`` gets a message when a joint finishes and every ``poll_s`` seconds;
    ``should_stop`` is polled as often and cancels the searches not finished (returns None).

    Raises
    ------
    ConfigError
        ``scheduler`` unreachable (within ``service_timeout``), or a search failed on the
        cluster (its error).
    """
    from exo_tuner.sweep import DaskExecutor

    stop = should_stop or (lambda: False)
    t0 = time.monotonic() if t0 is None else t0
    ex = DaskExecutor(scheduler=settings.scheduler, dashboard=False,
                      timeout=max(settings.service_timeout, 5.0))
    try:
        try:
            ex.start()
        except (OSError, TimeoutError) as exc:
            raise ConfigError("scheduler", f"= {settings.scheduler!r}: no Dask scheduler "
                              f"with workers answers ({exc})") from exc
        client = ex.client
        futures: dict[str, Any] = {}
        for joint in joints:
            plant = problem_joints(info.robot, joint)
            before = [(j, futures[j]) for j in joints[:joints.index(joint)] if j in plant]
            futures[joint] = client.submit(_search_after, settings, info, joint,
                                           dict(gains_in_use), before, pure=False,
                                           key=f"exo-tuner-{joint}-{uuid4().hex[:8]}")
        out: dict[str, tuple[Any, dict]] = {}
        while len(out) < len(futures):
            if stop():
                for f in futures.values():
                    f.cancel()
                return None
            for ji, (joint, f) in enumerate(futures.items()):
                if joint in out or not f.done():
                    continue
                try:
                    out[joint] = f.result()
                except Exception as exc:  # noqa: BLE001 - reported as the call's error
                    raise ConfigError("scheduler", f"= {settings.scheduler!r}: the search of "
                                      f"{joint} failed on the cluster: "
                                      f"{type(exc).__name__}: {exc}") from exc
                res = out[joint][0]
                if on_progress is not None:
                    on_progress(dict(state="running", joint=joint, joint_index=ji,
                                     n_joints=len(joints), iteration=int(res.nit),
                                     iterations=settings.iterations,
                                     best_cost=float(res.cost),
                                     evaluations=sum(int(r.nfev) for r, _ in out.values()),
                                     elapsed=time.monotonic() - t0,
                                     scheduler=settings.scheduler))
            if len(out) < len(futures):
                if on_progress is not None:
                    on_progress(dict(state="running", joints_done=len(out),
                                     n_joints=len(joints), iterations=settings.iterations,
                                     elapsed=time.monotonic() - t0,
                                     scheduler=settings.scheduler))
                _wait_any([f for j, f in futures.items() if j not in out], poll_s)
        return out
    finally:
        ex.close()


def _wait_any(futures: list, timeout: float) -> None:
    from distributed import wait

    try:
        wait(futures, timeout=timeout, return_when="FIRST_COMPLETED")
    except TimeoutError:
        pass


# --------------------------------------------------------------------------- checks
@dataclass(frozen=True)
class Check:
    """One pre-push check of one joint."""

    check: str          # 'found', 'stable', 'ms', 'better'
    joint: str
    passed: bool
    detail: str

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(check=self.check, joint=self.joint, passed=self.passed, detail=self.detail)


def pre_push_checks(outcome: TuningOutcome, ms_max: float, objective: str) -> list[Check]:
    """The checks that must all pass before any push, for every tuned joint.

    * ``found``: the optimiser found gains with a finite cost;
    * ``stable``: the closed loop with the new gains is stable on the linearised model;
    * ``ms``: ``Ms <= ms_max`` on that loop;
    * ``better``: the new gains' cost is lower than the gains in use on the same objective.
    """
    out: list[Check] = []
    for joint, r in outcome.joints.items():
        if r.gains is None:
            out.append(Check("found", joint, False, f"no gains with a finite {objective} "
                             f"({r.message})"))
            continue
        out.append(Check("found", joint, True, f"{r.nit} iterations, {r.nfev} evaluations"))
        m, old = r.metrics, r.metrics_in_use
        stable = m.get("stable")
        if stable is None:
            out.append(Check("stable", joint, False, "cannot verify the linearised loop: "
                             + str(m.get("linearised", "no result"))))
        else:
            ok = bool(stable) and not m.get("unstable", False)
            out.append(Check("stable", joint, ok,
                             f"closed loop {'stable' if stable else 'UNSTABLE'} on the "
                             f"linearised model ({m.get('robustness')})"
                             + ("" if not m.get("unstable") else
                                "; the nonlinear simulation diverged")))
        ms = m.get("ms")
        if ms is None or not math.isfinite(ms):
            out.append(Check("ms", joint, False, f"Ms = {ms} (needs a finite Ms <= {ms_max:g})"))
        else:
            out.append(Check("ms", joint, ms <= ms_max,
                             f"Ms = {ms:.4g} {'<=' if ms <= ms_max else '>'} ms_max = "
                             f"{ms_max:g}"))
        new_c, old_c = m.get("cost", math.inf), old.get("cost", math.inf)
        better = math.isfinite(new_c) and new_c < old_c
        out.append(Check("better", joint, better,
                         f"{objective} new = {new_c:.6g} {'<' if better else '>='} in use = "
                         f"{old_c:.6g}"))
    return out


def failed_checks(checks: Sequence[Check]) -> list[Check]:
    """The checks that failed."""
    return [c for c in checks if not c.passed]


# --------------------------------------------------------------------------- push
@dataclass(frozen=True)
class PushTarget:
    """One PID node to push to: new and previous parameter values."""

    node: str
    joint: str
    new: dict[str, float]
    old: dict[str, float]


@dataclass
class PushReport:
    """What :func:`push_all_or_nothing` did."""

    ok: bool = False
    changed: list[str] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)
    restored: list[str] = field(default_factory=list)
    restore_failed: dict[str, str] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        """JSON-friendly copy."""
        return dict(attempted=True, ok=self.ok, changed=list(self.changed),
                    failed=dict(self.failed), restored=list(self.restored),
                    restore_failed=dict(self.restore_failed))

    def describe(self) -> str:
        """One sentence for the response."""
        if self.ok:
            return f"pushed to {', '.join(self.changed)}"
        parts = [f"push failed at {n}: {why}" for n, why in self.failed.items()]
        if self.restored:
            parts.append(f"restored the previous gains on {', '.join(self.restored)}")
        if self.restore_failed:
            parts.append("could NOT restore " + ", ".join(
                f"{n} ({why})" for n, why in self.restore_failed.items()))
        if not self.restored and not self.restore_failed:
            parts.append("no node was changed")
        return "; ".join(parts)


#: ``setter(node, params) -> (accepted, reason)``; raises ``TimeoutError`` if no answer.
Setter = Callable[[str, dict[str, float]], tuple[bool, str]]


def _safe_set(setter: Setter, node: str, params: dict[str, float]) -> tuple[bool, str]:
    """``setter(node, params)``; a timeout or any other error counts as a failure."""
    try:
        return setter(node, params)
    except TimeoutError as exc:
        return False, f"no answer ({exc})"
    except Exception as exc:  # noqa: BLE001 - a failed call must still trigger the restore
        return False, f"{type(exc).__name__}: {exc}"


def push_all_or_nothing(targets: Sequence[PushTarget], setter: Setter) -> PushReport:
    """Push every target in order; on the first rejection or timeout restore the others.

    The node that failed is restored too (a node may have applied some parameters of the
    request, or answered too late), then every node already changed, in reverse order.
    """
    report = PushReport()
    failed: PushTarget | None = None
    for t in targets:
        ok, reason = _safe_set(setter, t.node, t.new)
        if not ok:
            failed = t
            report.failed[t.node] = reason or "rejected"
            break
        report.changed.append(t.node)
    if failed is None:
        report.ok = True
        return report
    changed = [t for t in targets if t.node in report.changed]
    for t in [failed, *reversed(changed)]:
        ok, reason = _safe_set(setter, t.node, t.old)
        if t is failed:
            continue  # best effort: it was never reported as changed
        if ok:
            report.restored.append(t.node)
        else:
            report.restore_failed[t.node] = reason or "rejected"
    return report


# --------------------------------------------------------------------------- summary
def jsonable(v: Any) -> Any:
    """JSON-safe copy of ``v``: numpy scalars/arrays to Python, inf/NaN to ``None``."""
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if math.isfinite(f) else None
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, dict):
        return {k: jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, np.ndarray):
        return jsonable(v.tolist())
    return v


def build_summary(status: str, message: str, *, settings: TunerSettings | None = None,
                  info: PlantInfo | None = None, outcome: TuningOutcome | None = None,
                  checks: Sequence[Check] = (), push: PushReport | None = None,
                  extra: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The JSON summary of a tune call (the Trigger response's ``message``).

    ``status``: ``pushed``, ``tuned`` (push false), ``checks_failed``, ``push_failed``,
    ``cancelled``, ``refused``, ``error``. Non-finite numbers become ``null``.
    """
    out: dict[str, Any] = {"status": status, "message": message}
    if settings is not None:
        out.update(algorithm=settings.algorithm, objective=settings.objective,
                   reference=settings.reference, settings=settings.as_dict())
    if info is not None:
        out["plant"] = info.as_dict()
    if outcome is not None:
        joints = {}
        for j, r in outcome.joints.items():
            joints[j] = dict(
                gains=None if r.gains is None else gains_dict(r.gains),
                gains_in_use=gains_dict(r.gains_in_use),
                cost=r.metrics.get("cost"), cost_in_use=r.metrics_in_use.get("cost"),
                ms=r.metrics.get("ms"), ms_in_use=r.metrics_in_use.get("ms"),
                ms_search=r.metrics.get("ms_search"),
                metrics=r.metrics, metrics_in_use=r.metrics_in_use, evaluations=r.nfev,
                iterations=r.nit, wall_time=r.wall_time, optimiser_message=r.message)
        out["joints"] = joints
        costs = [r.metrics.get("cost") for r in outcome.joints.values()]
        out["cost"] = (float(sum(costs)) if costs and all(c is not None for c in costs)
                       else None)
        out["evaluations"] = outcome.nfev
        out["wall_time"] = outcome.wall_time
        out["problems"] = outcome.problems
        out["warnings"] = list(outcome.warnings)
    out["checks"] = [c.as_dict() for c in checks]
    out["push"] = push.as_dict() if push is not None else dict(attempted=False)
    if extra:
        out.update(extra)
    return jsonable(out)


def save_results(results_dir: str | Path, summary: Mapping[str, Any],
                 gains: Mapping[str, np.ndarray] | None) -> dict[str, str]:
    """Write ``summary.json`` and (if ``gains``) ``gains.yaml`` to a fresh run folder.

    The YAML is :func:`exo_tuner.io.write_ros_params` (``pid_<joint>: ros__parameters``),
    loadable with ``--params-file`` by the PID nodes. Returns ``{'dir', 'summary',
    'params'}`` paths.
    """
    from exo_tuner.io import write_json, write_ros_params

    base = Path(results_dir)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run = base / stamp
    k = 1
    while run.exists():
        k += 1
        run = base / f"{stamp}-{k}"
    run.mkdir(parents=True)
    paths = {"dir": str(run.resolve()), "summary": str((run / "summary.json").resolve())}
    if gains:
        paths["params"] = str(write_ros_params(run / "gains.yaml", dict(gains)).resolve())
    write_json(run / "summary.json", {**summary, "results": paths})
    return paths
