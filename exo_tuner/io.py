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

Reading gains from any ROS 2 parameters file (``pid_<joint>`` or ``/**`` sections, the gains
nested ``gains: {<joint>: {kp: ...}}`` or dotted ``gains.<joint>.kp: ...``, which ROS treats
as the same parameter) is :func:`gain_params_in_files` (flat parameter names) and
:func:`read_gains` (a gain array): the one reader of gains YAML, used by the tuner's warm-up,
the demo and the tests. No ROS import here.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, is_dataclass
from pathlib import Path

import numpy as np
import yaml

from exo_sim.errors import ConfigError
from exo_sim.pid import GAIN_NAMES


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


def ros_params_dict(
    gains_by_joint: Mapping[str, object], extra: Mapping[str, object] | None = None
) -> dict:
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


def write_ros_params(
    path, gains_by_joint: Mapping[str, object], extra: Mapping[str, object] | None = None
) -> Path:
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
        params = _flat_params((block or {}).get("ros__parameters", {}))
        try:
            g = [params[f"gains.{joint}.{name}"] for name in GAIN_NAMES]
        except KeyError as exc:
            raise ConfigError(f"{node}.ros__parameters", f"lacks {exc.args[0]}") from exc
        out[joint] = check_gains(joint, g)
    return out


def _flat_params(params: object, prefix: str = "") -> dict[str, object]:
    """``{'a.b.c': value}`` of a nested ``ros__parameters`` mapping (ROS's own naming)."""
    out: dict[str, object] = {}
    if isinstance(params, Mapping):
        for k, v in params.items():
            if isinstance(v, Mapping):
                out.update(_flat_params(v, f"{prefix}{k}."))
            else:
                out[f"{prefix}{k}"] = v
    return out


def gain_params_in_files(files: Sequence[str | Path]) -> dict[str, object]:
    """``{'gains.<joint>.<gain>': value}`` of every section of ROS 2 parameter files.

    Every section (``pid_<joint>``, ``/**``, ...) of every file is read; a later section or
    file overrides an earlier one, as when the files are given to a node in that order with
    ``--params-file``. Values are returned as written (check them with
    :func:`check_gains`).

    Raises
    ------
    OSError, yaml.YAMLError
        If a file cannot be read or parsed.
    """
    out: dict[str, object] = {}
    for f in files:
        doc = yaml.safe_load(Path(f).read_text()) or {}
        for section in doc.values() if isinstance(doc, Mapping) else ():
            if isinstance(section, Mapping):
                flat = _flat_params(section.get("ros__parameters"))
                out.update({k: v for k, v in flat.items() if k.startswith("gains.")})
    return out


def read_gains(files: Sequence[str | Path], joints: Sequence[str]) -> np.ndarray:
    """``(len(joints), 6)`` gains ``[Kp, Ki, Kd, b, c, N]`` of ``joints`` in parameter files.

    Reads :func:`gain_params_in_files` and checks each joint's gains against the PID's
    allowed ranges (:func:`check_gains`).

    Raises
    ------
    ConfigError
        Naming ``gains.<joint>.<gain>`` when a gain is missing or out of range.
    """
    flat = gain_params_in_files(files)
    rows = []
    for j in joints:
        missing = [f"gains.{j}.{g}" for g in GAIN_NAMES if f"gains.{j}.{g}" not in flat]
        if missing:
            raise ConfigError(missing[0], f"is not set in {', '.join(map(str, files))}")
        rows.append(check_gains(j, [flat[f"gains.{j}.{g}"] for g in GAIN_NAMES]))
    return np.array(rows, dtype=float).reshape(len(rows), len(GAIN_NAMES))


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
