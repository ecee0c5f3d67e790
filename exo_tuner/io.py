"""Results to JSON, gains to a ROS 2 parameters YAML file the PID nodes load.

The YAML layout (one block per joint, MATLAB-form gains ``[Kp, Ki, Kd, b, c, N]`` of
``docs/architecture.md``)::

    pid_left_hip:
      ros__parameters:
        gains.left_hip.kp: 0.633
        gains.left_hip.ki: 3.8251
        gains.left_hip.kd: 0.1795
        gains.left_hip.b: 1.0
        gains.left_hip.c: 1.0
        gains.left_hip.n: 38.6768

:func:`ros_params_dict` builds that mapping (reusable by the ROS tuning service),
:func:`write_ros_params` writes it, :func:`read_ros_params` reads it back.
No ROS import here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np
import yaml

from exo_sim.errors import ConfigError

GAIN_NAMES = ("kp", "ki", "kd", "b", "c", "n")


def check_gains(joint: str, gains) -> np.ndarray:
    """Return ``gains`` as a (6,) array ``[Kp, Ki, Kd, b, c, N]`` after validation against
    the PID's allowed ranges (:func:`exo_sim.pid.validate_gains`, the same check the PID
    nodes apply).

    Raises
    ------
    ConfigError
        Naming ``gains.<joint>.<name>``, the value and the allowed range.
    """
    from exo_sim.pid import validate_gains

    return np.asarray(validate_gains(gains, joint), dtype=float).copy()


def gains_to_params(joint: str, gains) -> dict[str, float]:
    """``{'gains.<joint>.kp': ..., ...}`` for one joint."""
    g = check_gains(joint, gains)
    return {f"gains.{joint}.{name}": float(v) for name, v in zip(GAIN_NAMES, g, strict=True)}


def ros_params_dict(gains_by_joint: Mapping[str, object],
                    extra: Mapping[str, object] | None = None) -> dict:
    """ROS 2 parameters mapping ``{pid_<joint>: {ros__parameters: {...}}}``.

    Parameters
    ----------
    gains_by_joint : mapping
        Joint name to its (6,) MATLAB-form gains.
    extra : mapping, optional
        Further parameters put in every joint's block (e.g. ``{'u_max': 12.0}``).
    """
    if not gains_by_joint:
        raise ConfigError("gains_by_joint", "is empty, expected at least one joint")
    out = {}
    for joint, gains in gains_by_joint.items():
        params = gains_to_params(joint, gains)
        if extra:
            params.update({k: _plain(v) for k, v in extra.items()})
        out[f"pid_{joint}"] = {"ros__parameters": params}
    return out


def write_ros_params(path, gains_by_joint: Mapping[str, object],
                     extra: Mapping[str, object] | None = None) -> Path:
    """Write :func:`ros_params_dict` to ``path`` as YAML; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    text = yaml.safe_dump(ros_params_dict(gains_by_joint, extra), sort_keys=False)
    path.write_text(text)
    return path


def read_ros_params(path) -> dict[str, np.ndarray]:
    """Read the gains of every ``pid_<joint>`` block of a parameters YAML file."""
    data = yaml.safe_load(Path(path).read_text()) or {}
    out = {}
    for node, block in data.items():
        if not (isinstance(node, str) and node.startswith("pid_")):
            continue
        joint = node[4:]
        params = (block or {}).get("ros__parameters", {})
        try:
            g = [params[f"gains.{joint}.{name}"] for name in GAIN_NAMES]
        except KeyError as exc:
            raise ConfigError(f"{node}.ros__parameters", f"lacks {exc.args[0]}") from exc
        out[joint] = check_gains(joint, g)
    return out


def _plain(obj):
    """Convert numpy types, dataclasses and non-finite floats to JSON-safe values."""
    if is_dataclass(obj) and not isinstance(obj, type):
        return _plain(asdict(obj))
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, (np.integer, int)):
        return int(obj)
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else None  # JSON has no inf/NaN: null
    return obj


def to_jsonable(obj):
    """JSON-safe copy of ``obj`` (numpy arrays to lists, inf/NaN to ``null``)."""
    return _plain(obj)


def write_json(path, obj) -> Path:
    """Write ``obj`` (dataclasses, numpy arrays allowed) as JSON; return the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(_plain(obj), indent=2, allow_nan=False))
    return path
