"""Warm-up: compile (or load from the numba cache) what the first tuning call runs."""

from __future__ import annotations

import importlib.util
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from exo_msgs_py.topics import NODE_ROBOTS
from exo_sim.errors import ConfigError
from exo_tuner.io import gain_params_in_files
from exo_tuner.service.problem import check_joints, gains_from_params, plant_info_from_params
from exo_tuner.service.run import run_tuning
from exo_tuner.service.settings import SETTINGS, settings_from_params

#: Robots a tuner can meet (``plant_sim``'s ``robot``), warmed when the plant is unknown.
WARM_ROBOTS: tuple[str, ...] = NODE_ROBOTS
#: Stable gains to warm the kernels with (values do not matter to numba, stability to the
#: checks that the first call runs too): the bundled gains files.
_WARM_GAINS_FILES = {
    "lle": "lle_abbo_gains.yaml",
    "rax1": "rax1_abc_gains.yaml",
    "rax1_linear": "rax1_abc_gains.yaml",
}


def bundled_config_dir() -> Path:
    """The folder of the bundled gains files (``exo_ros/config``), found without importing
    ``exo_ros`` (this package has no ROS import): a data file, read as such."""
    spec = importlib.util.find_spec("exo_ros")
    if spec is None or spec.origin is None:
        return Path(__file__).resolve().parents[2] / "exo_ros" / "config"
    return Path(spec.origin).resolve().parent / "config"


def warm_gains(
    robot: str, joints: Sequence[str], config_dir: Path | None = None
) -> dict[str, np.ndarray]:
    """Gains of ``joints`` from the bundled gains file of ``robot`` (a joint without
    readable gains: ``[1, 0, 0, 1, 1, 100]``)."""
    import yaml

    path = (config_dir or bundled_config_dir()) / _WARM_GAINS_FILES.get(robot, "")
    try:
        flat = gain_params_in_files([path])
    except (OSError, ValueError, yaml.YAMLError):
        flat = {}
    out = {}
    for j in joints:
        try:
            out[j] = gains_from_params(j, flat)
        except ConfigError:
            out[j] = np.array([1.0, 0.0, 0.0, 1.0, 1.0, 100.0])
    return out


def warm_up(
    plant_values: Mapping[str, Any] | None = None, settings_values: Mapping[str, Any] | None = None
) -> list[str]:
    """Compile (or load from the numba cache) exactly what the first tuning call runs.

    One tiny :func:`run_tuning` (population 4, one iteration, 50 ms horizon, no push) of
    the tuner's own code path: the batched closed loop of the plant ``plant_values``
    describes (``plant_sim``'s :data:`~exo_tuner.service.problem.PLANT_PARAMS`: robot,
    rate, inductance, ...; when None, every robot of :data:`WARM_ROBOTS` at 1 kHz) with the settings
    ``settings_values`` (the node's; algorithm, objective, reference, joints), then the
    final checks (Ms, the step evaluation). Returns the robots warmed.
    """
    import exo_tuner  # noqa: F401
    from exo_sim import robustness  # noqa: F401
    from exo_tuner import problems  # noqa: F401

    plants = (
        [dict(plant_values)]
        if plant_values
        else [{"robot": r, "rate_hz": 1000.0} for r in WARM_ROBOTS]
    )
    warmed = []
    with tempfile.TemporaryDirectory() as d:
        tiny = {"population": 4, "iterations": 1, "t_final": 0.05, "push": False, "results_dir": d}
        for values in plants:
            info = plant_info_from_params(values)
            gains = warm_gains(info.robot, info.controlled)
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
