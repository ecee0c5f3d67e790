"""The tuner's settings: one :class:`SettingSpec` per parameter, validated into
:class:`TunerSettings`.

Every setting's default, description and check live in :data:`SETTINGS`; the ``tuner`` node
declares its ROS parameters from it and rejects a bad ``ros2 param set`` with
:func:`check_setting` (the field, the value and the allowed range or choices).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from exo_msgs_py.topics import ALL_JOINTS
from exo_sim.errors import ConfigError, check_choice, check_range
from exo_tuner.problems import REFERENCES  # step, exercise, gait, gait_data


def _algorithm_names() -> tuple[str, ...]:
    from exo_tuner import ALGORITHM_NAMES

    return tuple(ALGORITHM_NAMES)


def _objective_names() -> tuple[str, ...]:
    from exo_tuner.problems import OBJECTIVES

    return tuple(OBJECTIVES)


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
            raise ConfigError(
                name, f"holds {j!r}, not a joint of any robot (one of {', '.join(ALL_JOINTS)})"
            )
    if len(set(joints)) != len(joints):
        raise ConfigError(name, f"= {list(joints)} lists a joint twice")
    return joints


def _check_bool(name: str, value: Any) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(name, f"= {value!r} must be true or false")
    return value


def _check_scheduler(name: str, value: Any) -> str:
    if not isinstance(value, str):
        raise ConfigError(
            name, f"= {value!r} must be '' (in-process) or a Dask scheduler address tcp://host:port"
        )
    v = value.strip()
    if not v:
        return ""
    rest = v.split("://", 1)[1] if "://" in v else v
    host, _, port = rest.rpartition(":")
    if not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ConfigError(
            name,
            f"= {value!r} is not a Dask scheduler address: expected '' "
            "(in-process) or tcp://host:port with port in [1, 65535]",
        )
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
    "algorithm": SettingSpec(
        "pso", "optimiser: abc, pso, abbo, abbo[blend], ga, bbo, ...", _choice(_algorithm_names)
    ),
    "objective": SettingSpec(
        "iae", "cost of the tuned joint: ise, iae, itse, itae, rmse", _choice(_objective_names)
    ),
    "reference": SettingSpec(
        "step",
        "reference of the objective: step, exercise (RAX-1), gait, gait_data (LLE)",
        _choice(lambda: REFERENCES),
    ),
    "gait_file": SettingSpec(
        "",
        "gait_data: .gcd or .csv gait curves ('normal' = gaitutils' normal data)",
        _check_gait_file,
    ),
    "stride_time": SettingSpec(2.0, "gait_data: stride period, s [0.2, 60]", _float_in(0.2, 60.0)),
    "joints": SettingSpec(
        [""], "joints to tune ([''] or [] = every joint with a PID node)", _check_joints_param
    ),
    "population": SettingSpec(20, "population size [2, 1000]", _int_in(2, 1000)),
    "iterations": SettingSpec(30, "iterations [1, 100000]", _int_in(1, 100000)),
    "seed": SettingSpec(1, "random seed [0, 2147483647]", _int_in(0, 2**31 - 1)),
    "ms_max": SettingSpec(
        2.0, "largest sensitivity peak Ms allowed [1, 100]", _float_in(1.0, 100.0)
    ),
    "push": SettingSpec(True, "push the gains to the PID nodes if every check passes", _check_bool),
    "t_final": SettingSpec(
        0.0,
        "horizon of the objective, s (0 = problem default) [0.001, 600]",
        _float_in(1e-3, 600.0, zero_ok=True),
    ),
    "step": SettingSpec(
        0.0, "step size, rad (0 = problem default) [-10, 10]", _float_in(-10.0, 10.0, zero_ok=True)
    ),
    "results_dir": SettingSpec(
        "tuner_results", "folder of the summaries and params YAML", _check_str
    ),
    "service_timeout": SettingSpec(
        5.0, "timeout of every call to another node, s [0.1, 120]", _float_in(0.1, 120.0)
    ),
    "scheduler": SettingSpec(
        "",
        "Dask scheduler tcp://host:port that runs the per-joint searches ('' = in this process)",
        _check_scheduler,
    ),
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
        return {name: (list(v) if isinstance(v, tuple) else v) for name, v in self.__dict__.items()}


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
    values = {
        name: check_setting(name, params.get(name, spec.default)) for name, spec in SETTINGS.items()
    }
    return TunerSettings(**values)
