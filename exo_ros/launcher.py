"""``exo-launch``: start an exo_ros node graph from a YAML graph config.

Every node runs as its own process (the console scripts ``plant_sim``, ``pid_controller``,
``trajectory``, ``tuner``, ``recorder`` installed beside this interpreter), started with
``--ros-args -r __node:=<name> --params-file ... -p name:=value``. The launcher prefixes each
line a node prints with ``[<name>]``, forwards Ctrl-C (SIGINT to every node, then SIGTERM,
then SIGKILL after timeouts), reports a node that exits on its own (name, exit code) and, by
default, shuts the whole graph down when a required node dies. Each node gets its own process
group (killed as a whole at the end) and, on Linux, a parent-death signal, so no process is
left behind even if the launcher itself is killed.

The module is split in two halves:

* pure functions, no ROS and no processes: :func:`parse_config`, :func:`load_config`,
  :func:`apply_overrides`, :func:`format_param_value`, :func:`node_command`,
  :func:`graph_commands`;
* process management: :class:`GraphRunner`, and :func:`main` (the CLI).

Graph config format (see ``exo_ros/config/*.yaml`` for the ready ones)::

    description: free text                       # optional
    global:                                      # optional: parameters given to every node
      robot: lle                                 #   lle | rax1 | rax1_linear
      rate_hz: 1000.0                            #   (0, 20000], as the nodes
      mode: lockstep                             #   lockstep | realtime
      use_sim_time: false                        #   bool
    params_file: lle_abbo_gains.yaml             # optional: --params-file for every node
    nodes:                                       # required, at least one node
      pid_left_hip:                              # node name (ROS name: [A-Za-z_][A-Za-z0-9_]*)
        executable: pid_controller               # default: the node name, if it is one
        arguments: [--executor, single]          # optional non-ROS arguments
        parameters: {joint: left_hip}            # nested mappings flatten to dotted names
        params_file: extra.yaml                  # optional, after the global one
        remappings: {/from: /to}                 # optional
        required: true                           # default true: its death stops the graph
        enabled: true                            # default true
        sigint_timeout: 20                       # optional: s to stop after SIGINT
    recorder:                                    # optional: the node `--record` adds
      parameters: {...}

Relative ``params_file`` paths are resolved against the config file's directory, then against
the bundled ``exo_ros/config`` directory.
"""

from __future__ import annotations

import argparse
import atexit
import ctypes
import ctypes.util
import math
import os
import re
import selectors
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import IO, Any

import yaml

from exo_msgs_py.topics import MODES, NODE_ROBOTS, ROBOT_JOINTS, TRAJECTORY_MODES
from exo_sim.errors import ConfigError

__all__ = [
    "CONFIG_DIR",
    "NODE_EXECUTABLES",
    "GraphConfig",
    "GraphRunner",
    "NodeSpec",
    "apply_overrides",
    "bundled_configs",
    "format_param_value",
    "graph_commands",
    "load_config",
    "main",
    "node_command",
    "parse_config",
    "resolve_config_path",
]

#: Directory of the bundled graph configs and gains params files.
CONFIG_DIR = Path(__file__).resolve().parent / "config"
#: Executables (console scripts) the launcher may start.
NODE_EXECUTABLES: tuple[str, ...] = (
    "plant_sim",
    "pid_controller",
    "trajectory",
    "tuner",
    "recorder",
    "control_host",
)
#: ``--composed``: the executables whose nodes run inside one ``control_host`` process.
HOSTED_EXECUTABLES: tuple[str, ...] = ("plant_sim", "pid_controller", "trajectory")
#: The executable (and node name) of the control host.
HOST_EXECUTABLE = "control_host"
#: The executable ``--record`` adds.
RECORDER_EXECUTABLE = "recorder"
#: Highest ``rate_hz`` a node accepts (``exo_ros.nodes.common``), checked before any start.
MAX_RATE_HZ = 20000.0
#: Node names the launcher gives ``--record``'s recorder by default.
RECORDER_NODE = "recorder"

_TOP_KEYS = ("description", "global", "params_file", "nodes", "recorder")
_NODE_KEYS = (
    "executable",
    "arguments",
    "parameters",
    "params_file",
    "remappings",
    "required",
    "enabled",
    "sigint_timeout",
)
_NAME_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_PARAM_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_TOPIC_RE = re.compile(r"^~?/?[A-Za-z_][A-Za-z0-9_/]*$")
#: Executables whose ``mode`` parameter is not the stepping mode (lockstep | realtime).
_MODE_CHOICES: dict[str, tuple[str, ...]] = {"trajectory": TRAJECTORY_MODES}
_MODE_MEANING = {"trajectory": "its reference kind"}

ParamValue = bool | int | float | str | list[bool] | list[int] | list[float] | list[str]


# --------------------------------------------------------------------------------------------
# pure half: config -> commands
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class NodeSpec:
    """One node of the graph, fully resolved.

    Attributes
    ----------
    name : str
        ROS node name (``-r __node:=name``); also the log prefix.
    executable : str
        Console script name, one of :data:`NODE_EXECUTABLES`.
    parameters : dict
        Flattened parameters (global ones merged in, the node's own override them).
    params_files : tuple of Path
        ``--params-file`` arguments, in order (later files override earlier ones).
    remappings : tuple of (str, str)
        ``-r from:=to`` arguments.
    required : bool
        If the node exits on its own, the launcher shuts the graph down.
    arguments : tuple of str
        Non-ROS command-line arguments, placed before ``--ros-args``.
    sigint_timeout : float or None
        Seconds this node may take to stop after SIGINT (None: the launcher's
        ``--sigint-timeout``); the graph waits for the largest one before SIGTERM.
    """

    name: str
    executable: str
    parameters: dict[str, ParamValue] = field(default_factory=dict)
    params_files: tuple[Path, ...] = ()
    remappings: tuple[tuple[str, str], ...] = ()
    required: bool = True
    arguments: tuple[str, ...] = ()
    sigint_timeout: float | None = None


@dataclass(frozen=True)
class GraphConfig:
    """A validated graph config.

    Attributes
    ----------
    source : Path or None
        The file the config came from (None when parsed from a mapping).
    description : str
        Free text.
    global_parameters : dict
        Flattened parameters applied to every node.
    nodes : tuple of NodeSpec
        Enabled nodes, in file order.
    recorder : NodeSpec
        The node ``--record`` adds (from the ``recorder`` section, or defaults).
    """

    source: Path | None
    description: str
    global_parameters: dict[str, ParamValue]
    nodes: tuple[NodeSpec, ...]
    recorder: NodeSpec


class _UniqueKeyLoader(yaml.SafeLoader):
    """A YAML safe loader that refuses duplicate mapping keys (e.g. a node given twice)."""


def _construct_unique_mapping(loader: _UniqueKeyLoader, node: yaml.MappingNode) -> dict:
    mapping: dict = {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        if key in mapping:
            line = key_node.start_mark.line + 1
            raise ConfigError(str(key), f"is given twice (second time on line {line})")
        mapping[key] = loader.construct_object(value_node, deep=True)
    return mapping


_UniqueKeyLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_unique_mapping
)


def bundled_configs() -> dict[str, Path]:
    """Return the bundled graph configs, by name (file stem).

    Returns
    -------
    dict of str to Path
        Every ``exo_ros/config/*.yaml`` that has a ``nodes`` section.
    """
    out: dict[str, Path] = {}
    for path in sorted(CONFIG_DIR.glob("*.yaml")):
        try:
            data = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError):
            continue
        if isinstance(data, dict) and "nodes" in data:
            out[path.stem] = path
    return out


def resolve_config_path(name_or_path: str | os.PathLike[str]) -> Path:
    """Turn a config argument into a file path.

    Parameters
    ----------
    name_or_path : str or PathLike
        A path to a YAML file, or the name of a bundled config (``lle_gait``,
        ``rax1_rotation``, ...), with or without ``.yaml``.

    Returns
    -------
    Path
        An existing file.

    Raises
    ------
    ConfigError
        If neither a file nor a bundled config has that name.
    """
    path = Path(name_or_path)
    if path.is_file():
        return path
    stem = path.name[:-5] if path.name.endswith(".yaml") else path.name
    bundled = bundled_configs()
    if str(name_or_path) in (stem, f"{stem}.yaml") and stem in bundled:
        return bundled[stem]
    raise ConfigError(
        "config",
        f"= {str(name_or_path)!r} is neither a file nor a bundled config "
        f"(bundled: {', '.join(bundled) or 'none'})",
    )


def _is_scalar(value: object) -> bool:
    return isinstance(value, bool | int | float | str)


def _check_param_value(field_name: str, value: object) -> ParamValue:
    """Validate one parameter value (ROS parameter types only)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(field_name, f"= {value} must be finite (no NaN or inf)")
    if _is_scalar(value):
        return value  # type: ignore[return-value]
    if isinstance(value, list):
        if not value:
            raise ConfigError(field_name, "= [] is an empty list (its ROS type is ambiguous)")
        if not all(_is_scalar(v) for v in value):
            raise ConfigError(field_name, f"= {value!r} must be a list of scalars")
        kinds = {
            bool if isinstance(v, bool) else (str if isinstance(v, str) else float) for v in value
        }
        if len(kinds) != 1:
            raise ConfigError(field_name, f"= {value!r} mixes types; a ROS array has one type")
        if float in kinds:
            if any(isinstance(v, float) for v in value):
                for i, v in enumerate(value):
                    if not math.isfinite(float(v)):
                        raise ConfigError(f"{field_name}[{i}]", f"= {v} must be finite")
                return [float(v) for v in value]
            return [int(v) for v in value]
        return list(value)
    raise ConfigError(
        field_name,
        f"= {value!r} has type {type(value).__name__}; allowed: bool, int, float, str, "
        "a list of one of them, or a mapping of parameters",
    )


def _flatten_parameters(field_name: str, params: object) -> dict[str, ParamValue]:
    """Flatten nested parameter mappings into dotted names, validating every value."""
    if params is None:
        return {}
    if not isinstance(params, dict):
        raise ConfigError(field_name, f"= {params!r} must be a mapping of parameter names")
    out: dict[str, ParamValue] = {}
    for key, value in params.items():
        sub = f"{field_name}.{key}"
        if not isinstance(key, str) or not _PARAM_RE.match(key):
            raise ConfigError(
                sub, "is not a valid parameter name (letters, digits, '_', dot-separated)"
            )
        if isinstance(value, dict):
            for k2, v2 in _flatten_parameters(sub, value).items():
                out[f"{key}.{k2}"] = v2
        else:
            out[key] = _check_param_value(sub, value)
    return out


def _check_known_parameters(
    field_name: str,
    params: Mapping[str, ParamValue],
    executable: str | None = None,
    inherited: Iterable[str] = (),
) -> None:
    """Range-check the parameters nodes share (robot, rate_hz, mode, use_sim_time).

    ``mode`` is the stepping mode (``lockstep`` | ``realtime``) everywhere except for the
    ``trajectory`` node, where it is the reference kind (``gait`` | ``exercise``).
    ``inherited`` names the parameters that came from the ``global`` section (for messages).
    """
    inherited = set(inherited)

    def origin(name: str) -> str:
        return " (inherited from global)" if name in inherited else ""

    if "robot" in params and params["robot"] not in NODE_ROBOTS:
        raise ConfigError(
            f"{field_name}.robot",
            f"= {params['robot']!r}{origin('robot')} is not one of {', '.join(NODE_ROBOTS)}",
        )
    if "mode" in params:
        choices = _MODE_CHOICES.get(executable or "", MODES)
        if params["mode"] not in choices:
            hint = ""
            if executable in _MODE_CHOICES:
                hint = f"; the {executable} node's mode is {_MODE_MEANING[executable]}, set it"
            raise ConfigError(
                f"{field_name}.mode",
                f"= {params['mode']!r}{origin('mode')} is not one of {', '.join(choices)}{hint}",
            )
    if "rate_hz" in params:
        rate = params["rate_hz"]
        if (isinstance(rate, bool) or not isinstance(rate, int | float)
                or not 0 < rate <= MAX_RATE_HZ):
            raise ConfigError(
                f"{field_name}.rate_hz",
                f"= {rate!r} is outside the allowed range (0, {MAX_RATE_HZ:g}]",
            )
    if "use_sim_time" in params and not isinstance(params["use_sim_time"], bool):
        raise ConfigError(
            f"{field_name}.use_sim_time", f"= {params['use_sim_time']!r} must be true or false"
        )


def _check_bool(field_name: str, value: object) -> bool:
    if not isinstance(value, bool):
        raise ConfigError(field_name, f"= {value!r} must be true or false")
    return value


def _resolve_params_file(field_name: str, value: object, base_dir: Path) -> Path:
    if not isinstance(value, str) or not value:
        raise ConfigError(field_name, f"= {value!r} must be a path to a ROS parameters YAML")
    path = Path(value).expanduser()
    candidates = [path] if path.is_absolute() else [base_dir / path, CONFIG_DIR / path]
    for candidate in candidates:
        if candidate.is_file():
            try:
                data = yaml.safe_load(candidate.read_text())
            except yaml.YAMLError as exc:
                raise ConfigError(
                    field_name, f"= {value!r}: {candidate} is not YAML: {exc}"
                ) from exc
            if not isinstance(data, dict) or not all(
                isinstance(v, dict) and "ros__parameters" in v for v in data.values()
            ):
                raise ConfigError(
                    field_name,
                    f"= {value!r}: {candidate} is not a ROS parameters file "
                    "(<node name or /**>: {ros__parameters: {...}})",
                )
            return candidate.resolve()
    tried = ", ".join(str(c) for c in candidates)
    raise ConfigError(field_name, f"= {value!r} does not exist (looked in {tried})")


def _parse_node(
    field_name: str,
    name: str,
    raw: object,
    global_params: Mapping[str, ParamValue],
    global_files: tuple[Path, ...],
    base_dir: Path,
    default_executable: str | None = None,
) -> NodeSpec | None:
    if raw is None:
        raw = {}
    if not isinstance(raw, dict):
        raise ConfigError(
            field_name, f"= {raw!r} must be a mapping with keys {', '.join(_NODE_KEYS)}"
        )
    for key in raw:
        if key not in _NODE_KEYS:
            raise ConfigError(
                f"{field_name}.{key}", f"is not a node field; allowed: {', '.join(_NODE_KEYS)}"
            )
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise ConfigError(
            field_name, "is not a valid ROS node name (letters, digits and '_', not first a digit)"
        )
    if not _check_bool(f"{field_name}.enabled", raw.get("enabled", True)):
        return None
    default = default_executable or (name if name in NODE_EXECUTABLES else None)
    executable = raw.get("executable", default)
    if executable is None:
        raise ConfigError(
            f"{field_name}.executable",
            f"is missing; allowed: {', '.join(NODE_EXECUTABLES)}",
        )
    if executable not in NODE_EXECUTABLES:
        raise ConfigError(
            f"{field_name}.executable",
            f"= {executable!r} is not one of {', '.join(NODE_EXECUTABLES)}",
        )
    own = _flatten_parameters(f"{field_name}.parameters", raw.get("parameters"))
    params = {**global_params, **own}
    _check_known_parameters(
        f"{field_name}.parameters", params, executable, inherited=set(global_params) - set(own)
    )
    if executable == "pid_controller":
        joint = params.get("joint")
        if joint is None:
            raise ConfigError(
                f"{field_name}.parameters.joint", "is missing; a pid_controller needs its joint"
            )
        robot = params.get("robot")
        if isinstance(robot, str) and robot in ROBOT_JOINTS and joint not in ROBOT_JOINTS[robot]:
            raise ConfigError(
                f"{field_name}.parameters.joint",
                f"= {joint!r} is not a joint of robot {robot!r} ({', '.join(ROBOT_JOINTS[robot])})",
            )
    files = global_files
    if "params_file" in raw:
        files = files + (
            _resolve_params_file(f"{field_name}.params_file", raw["params_file"], base_dir),
        )
    remaps_raw = raw.get("remappings") or {}
    if not isinstance(remaps_raw, dict):
        raise ConfigError(
            f"{field_name}.remappings", f"= {remaps_raw!r} must be a mapping from: to"
        )
    remaps: list[tuple[str, str]] = []
    for src, dst in remaps_raw.items():
        for what in (src, dst):
            if not isinstance(what, str) or not _TOPIC_RE.match(what):
                raise ConfigError(
                    f"{field_name}.remappings.{src}", f"= {what!r} is not a valid ROS name"
                )
        remaps.append((src, dst))
    required = _check_bool(f"{field_name}.required", raw.get("required", True))
    arguments = raw.get("arguments") or []
    if not isinstance(arguments, list) or not all(
        isinstance(a, str | int | float) and not isinstance(a, bool) for a in arguments
    ):
        raise ConfigError(f"{field_name}.arguments", f"= {arguments!r} must be a list of strings")
    if any(str(a) == "--ros-args" for a in arguments):
        raise ConfigError(
            f"{field_name}.arguments", "must not contain --ros-args (use parameters/remappings)"
        )
    sigint_timeout = raw.get("sigint_timeout")
    if sigint_timeout is not None and (
        isinstance(sigint_timeout, bool)
        or not isinstance(sigint_timeout, int | float)
        or not 0 <= sigint_timeout <= 3600
    ):
        raise ConfigError(
            f"{field_name}.sigint_timeout",
            f"= {sigint_timeout!r} is outside the allowed range [0, 3600] s",
        )
    return NodeSpec(
        sigint_timeout=None if sigint_timeout is None else float(sigint_timeout),
        arguments=tuple(str(a) for a in arguments),
        name=name,
        executable=executable,
        parameters=params,
        params_files=files,
        remappings=tuple(remaps),
        required=required,
    )


def parse_config(
    data: object, base_dir: str | os.PathLike[str] = ".", source: Path | None = None
) -> GraphConfig:
    """Validate a graph config mapping and resolve it into node specs.

    Parameters
    ----------
    data : object
        The YAML document (a mapping, see the module docstring).
    base_dir : str or PathLike
        Directory relative ``params_file`` paths are resolved against.
    source : Path, optional
        The file ``data`` came from, kept for messages.

    Returns
    -------
    GraphConfig
        The validated graph.

    Raises
    ------
    ConfigError
        Naming the offending field (``nodes.pid_left_hip.parameters.joint``, ...) and the
        allowed values.
    """
    base = Path(base_dir)
    if not isinstance(data, dict):
        raise ConfigError("config", f"must be a mapping with keys {', '.join(_TOP_KEYS)}")
    for key in data:
        if key not in _TOP_KEYS:
            raise ConfigError(str(key), f"is not a config section; allowed: {', '.join(_TOP_KEYS)}")
    description = data.get("description", "") or ""
    if not isinstance(description, str):
        raise ConfigError("description", f"= {description!r} must be text")
    global_params = _flatten_parameters("global", data.get("global"))
    _check_known_parameters("global", global_params)
    global_files: tuple[Path, ...] = ()
    if data.get("params_file") is not None:
        global_files = (_resolve_params_file("params_file", data["params_file"], base),)
    nodes_raw = data.get("nodes")
    if not isinstance(nodes_raw, dict) or not nodes_raw:
        raise ConfigError("nodes", "must be a non-empty mapping of node name to node settings")
    nodes: list[NodeSpec] = []
    for name, raw in nodes_raw.items():
        spec = _parse_node(f"nodes.{name}", name, raw, global_params, global_files, base)
        if spec is not None:
            nodes.append(spec)
    if not nodes:
        raise ConfigError("nodes", "has no enabled node")
    recorder_raw = data.get("recorder")
    recorder_name = RECORDER_NODE
    if isinstance(recorder_raw, dict) and "name" in recorder_raw:
        raise ConfigError("recorder.name", "is not supported; the recorder node is 'recorder'")
    recorder = _parse_node(
        "recorder",
        recorder_name,
        recorder_raw,
        global_params,
        global_files,
        base,
        default_executable=RECORDER_EXECUTABLE,
    )
    if recorder is None:  # enabled: false in the recorder section
        recorder = NodeSpec(name=recorder_name, executable=RECORDER_EXECUTABLE, required=False)
    if recorder.sigint_timeout is None:  # the recorder's stated stop bound, plus a margin
        from exo_ros.bag.stopping import LAUNCHER_SIGINT_S

        recorder = replace(recorder, sigint_timeout=LAUNCHER_SIGINT_S)
    if any(n.name == recorder.name for n in nodes) and recorder_raw is not None:
        raise ConfigError(
            "recorder", "is given both as a node in `nodes` and as the `recorder` section"
        )
    return GraphConfig(
        source=source,
        description=description,
        global_parameters=global_params,
        nodes=tuple(nodes),
        recorder=recorder,
    )


def apply_overrides(data: dict, overrides: Iterable[str]) -> dict:
    """Apply ``--set KEY=VALUE`` overrides to a raw config mapping (before validation).

    Parameters
    ----------
    data : dict
        The raw YAML document; modified in place and returned.
    overrides : iterable of str
        ``dotted.key=value`` strings, e.g. ``global.rate_hz=500`` or
        ``nodes.trajectory.parameters.form=ramp``. ``value`` is parsed as YAML.

    Returns
    -------
    dict
        ``data``.

    Raises
    ------
    ConfigError
        If an override is not ``KEY=VALUE`` or walks into a non-mapping.
    """
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key:
            raise ConfigError("--set", f"= {item!r} must be KEY=VALUE, e.g. global.rate_hz=500")
        try:
            value = yaml.safe_load(text) if text else ""
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set {key}", f"value {text!r} is not YAML: {exc}") from exc
        parts = key.split(".")
        node: Any = data
        for i, part in enumerate(parts[:-1]):
            nxt = node.get(part)
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                where = ".".join(parts[: i + 1])
                raise ConfigError(f"--set {key}", f"cannot set inside {where} = {nxt!r}")
            node = nxt
        node[parts[-1]] = value
    return data


def load_config(name_or_path: str | os.PathLike[str], overrides: Iterable[str] = ()) -> GraphConfig:
    """Read, override and validate a graph config file.

    Parameters
    ----------
    name_or_path : str or PathLike
        A YAML file or the name of a bundled config (see :func:`resolve_config_path`).
    overrides : iterable of str
        ``--set`` overrides (see :func:`apply_overrides`).

    Returns
    -------
    GraphConfig
        The validated graph.

    Raises
    ------
    ConfigError
        If the file is missing, is not YAML, or a field is malformed.
    """
    path = resolve_config_path(name_or_path)
    try:
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)  # noqa: S506 (safe loader)
    except yaml.YAMLError as exc:
        raise ConfigError("config", f"{path} is not valid YAML: {exc}") from exc
    if data is None:
        data = {}
    if isinstance(data, dict):
        apply_overrides(data, overrides)
    return parse_config(data, base_dir=path.resolve().parent, source=path)


def format_param_value(value: ParamValue) -> str:
    """Format a parameter value for ``-p name:=value`` (rcl parses it as YAML).

    Floats always carry a decimal point (``1000.0``, ``1.0e-05``), so they stay doubles;
    strings that YAML would read as another type are quoted.

    Parameters
    ----------
    value : bool, int, float, str or list of them

    Returns
    -------
    str
    """
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        text = repr(value)  # shortest repr that round-trips, e.g. 0.1, 1e-05, 1e+16
        mantissa, e, exponent = text.partition("e")
        if "." not in mantissa and "n" not in mantissa:  # not inf/nan (refused earlier)
            mantissa += ".0"  # YAML 1.1 needs the dot, or "1e-05" reads as a string
        return mantissa + e + exponent
    if isinstance(value, str):
        try:
            plain = yaml.safe_load(value) == value and "\n" not in value
        except yaml.YAMLError:
            plain = False
        if plain and value and not any(c in value for c in "[]{},#&*!|>'\"%@`"):
            return value
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, list):
        return "[" + ", ".join(format_param_value(v) for v in value) + "]"
    raise TypeError(f"unsupported parameter type {type(value).__name__}")


def node_command(spec: NodeSpec, bin_dir: str | os.PathLike[str] | None = None) -> list[str]:
    """Return the command line that starts one node.

    Parameters
    ----------
    spec : NodeSpec
        The node.
    bin_dir : str or PathLike, optional
        Directory of the console scripts; default: the directory of ``sys.executable``.

    Returns
    -------
    list of str
        ``[<bin_dir>/<executable>, <arguments>..., '--ros-args', '-r', '__node:=<name>',
        '--params-file', <file>..., '-p', '<name>:=<value>'..., '-r', '<from>:=<to>'...]``;
        explicit parameters come after the params files, so they win.
    """
    base = Path(bin_dir) if bin_dir is not None else Path(sys.executable).parent
    cmd = [str(base / spec.executable), *spec.arguments, "--ros-args", "-r", f"__node:={spec.name}"]
    for path in spec.params_files:
        cmd += ["--params-file", str(path)]
    for name, value in spec.parameters.items():
        cmd += ["-p", f"{name}:={format_param_value(value)}"]
    for src, dst in spec.remappings:
        cmd += ["-r", f"{src}:={dst}"]
    return cmd


def graph_commands(
    config: GraphConfig,
    bin_dir: str | os.PathLike[str] | None = None,
    *,
    record: bool = False,
) -> list[tuple[NodeSpec, list[str]]]:
    """Return ``(spec, command)`` for every node to start, in start order.

    Parameters
    ----------
    config : GraphConfig
        The validated graph.
    bin_dir : str or PathLike, optional
        See :func:`node_command`.
    record : bool
        Also start the recorder (``config.recorder``), first, so it sees every message.

    Returns
    -------
    list of (NodeSpec, list of str)
    """
    specs = list(config.nodes)
    if record and not any(s.executable == RECORDER_EXECUTABLE for s in specs):
        specs.insert(0, config.recorder)
    return [(spec, node_command(spec, bin_dir)) for spec in specs]


def composed_commands(
    config: GraphConfig,
    params_dir: str | os.PathLike[str],
    bin_dir: str | os.PathLike[str] | None = None,
    *,
    record: bool = False,
) -> list[tuple[NodeSpec, list[str]]]:
    """:func:`graph_commands` for ``--composed``: the plant, PID and trajectory nodes in one
    ``control_host`` process; every other node (tuner, recorder) its own process.

    The hosted nodes keep their names and parameters: one params file (written to
    ``params_dir``) holds a section per node with its flattened parameters (global ones
    merged in), after the config's params files, so explicit parameters still win.

    Raises
    ------
    ConfigError
        A hosted node that the host cannot run as configured (a PID node not named
        ``pid_<joint>``, a remapping, non-ROS arguments, two plants).
    """
    hosted = [s for s in config.nodes if s.executable in HOSTED_EXECUTABLES]
    others = [s for s in config.nodes if s.executable not in HOSTED_EXECUTABLES]
    if not any(s.executable == "plant_sim" for s in hosted):
        raise ConfigError("nodes", "--composed needs a plant_sim node")
    seen: set[str] = set()
    for spec in hosted:
        where = f"nodes.{spec.name}"
        if spec.executable in ("plant_sim", "trajectory"):
            if spec.executable in seen:
                raise ConfigError(where, f"--composed hosts one {spec.executable} node")
            seen.add(spec.executable)
            if spec.name != spec.executable:
                raise ConfigError(where, f"--composed needs this node named {spec.executable!r}")
        else:
            joint = spec.parameters.get("joint")
            if spec.name != f"pid_{joint}":
                raise ConfigError(
                    where, f"--composed needs a PID node named pid_<joint> (joint = {joint!r})"
                )
        if spec.remappings:
            raise ConfigError(f"{where}.remappings", "are not supported with --composed")
        if spec.arguments:
            raise ConfigError(f"{where}.arguments", "are not supported with --composed")
    files: list[Path] = []
    for spec in hosted:
        files += [f for f in spec.params_files if f not in files]
    host_params: dict[str, ParamValue] = {"wait_subscribers": 1} if record else {}
    doc = {spec.name: {"ros__parameters": dict(spec.parameters)} for spec in hosted}
    doc[HOST_EXECUTABLE] = {"ros__parameters": host_params}
    path = Path(params_dir) / "control_host_params.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    timeouts = [s.sigint_timeout for s in hosted if s.sigint_timeout is not None]
    host = NodeSpec(
        name=HOST_EXECUTABLE,
        executable=HOST_EXECUTABLE,
        params_files=(*files, path),
        required=any(s.required for s in hosted),
        sigint_timeout=max(timeouts) if timeouts else None,
    )
    base = Path(bin_dir) if bin_dir is not None else Path(sys.executable).parent
    cmd = [str(base / HOST_EXECUTABLE), "--ros-args"]  # no __node remap: it would rename all
    for f in host.params_files:
        cmd += ["--params-file", str(f)]
    specs = list(others)
    if record and not any(s.executable == RECORDER_EXECUTABLE for s in specs):
        specs.insert(0, config.recorder)
    return [(spec, node_command(spec, bin_dir)) for spec in specs] + [(host, cmd)]


# --------------------------------------------------------------------------------------------
# process half
# --------------------------------------------------------------------------------------------

_PR_SET_PDEATHSIG = 1
_libc: ctypes.CDLL | None = None
if sys.platform.startswith("linux"):
    try:
        _libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    except OSError:  # pragma: no cover - exotic libc
        _libc = None

_COLOURS = ("36", "32", "35", "33", "34", "31", "96", "92", "95", "93", "94")
_CLEAN_SHUTDOWN_CODES = {
    0,
    -signal.SIGINT,
    -signal.SIGTERM,
    128 + signal.SIGINT,
    128 + signal.SIGTERM,
}


def _child_setup(parent_pid: int) -> None:  # pragma: no cover - runs in the child
    """Runs in the child between fork and exec: die with the launcher (Linux)."""
    if _libc is not None:
        _libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if os.getppid() != parent_pid:  # the launcher died before prctl took effect
            os._exit(1)


def describe_exit(returncode: int) -> str:
    """Return a human-readable exit status: ``exit code 3`` or ``killed by SIGKILL``.

    Parameters
    ----------
    returncode : int
        ``Popen.returncode`` (negative: killed by that signal).

    Returns
    -------
    str
    """
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit code {returncode}"


class _Child:
    """One running node: its process, its output pipes and their partial lines."""

    def __init__(self, spec: NodeSpec, cmd: list[str], proc: subprocess.Popen[bytes]) -> None:
        self.spec = spec
        self.cmd = cmd
        self.proc = proc
        self.pending: dict[int, bytes] = {}
        self.open_fds: set[int] = set()
        self.reported = False

    @property
    def name(self) -> str:
        return self.spec.name


class GraphRunner:
    """Run a list of node commands as separate process groups until told to stop.

    Parameters
    ----------
    commands : sequence of (NodeSpec, list of str)
        What :func:`graph_commands` returns (any command works; the tests use tiny dummies).
    stdout, stderr : text stream, optional
        Where prefixed node output goes (child stdout to ``stdout``, child stderr to
        ``stderr``); the launcher's own messages go to ``stderr``.
    sigint_timeout : float
        Seconds to wait after SIGINT before sending SIGTERM.
    sigterm_timeout : float
        Seconds to wait after SIGTERM before sending SIGKILL.
    shutdown_on_required_exit : bool
        Shut the graph down when a required node exits on its own (default True).
    colour : bool, optional
        Colour the prefixes; default: when ``stdout`` is a terminal and NO_COLOR is unset.
    env : mapping, optional
        Environment of the children (default ``os.environ``); PYTHONUNBUFFERED=1 is added.
    """

    def __init__(
        self,
        commands: Sequence[tuple[NodeSpec, list[str]]],
        *,
        stdout: IO[str] | None = None,
        stderr: IO[str] | None = None,
        sigint_timeout: float = 5.0,
        sigterm_timeout: float = 3.0,
        shutdown_on_required_exit: bool = True,
        colour: bool | None = None,
        env: Mapping[str, str] | None = None,
    ) -> None:
        names = [spec.name for spec, _ in commands]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ConfigError("nodes", f"names must be unique; repeated: {', '.join(dupes)}")
        if sigint_timeout < 0 or sigterm_timeout < 0:
            raise ConfigError("timeouts", "must be >= 0 s")
        self.commands = list(commands)
        self.out = stdout if stdout is not None else sys.stdout
        self.err = stderr if stderr is not None else sys.stderr
        self.sigint_timeout = sigint_timeout
        self.sigterm_timeout = sigterm_timeout
        self.shutdown_on_required_exit = shutdown_on_required_exit
        if colour is None:
            colour = bool(getattr(self.out, "isatty", lambda: False)()) and not os.environ.get(
                "NO_COLOR"
            )
        self.colour = colour
        self.env = dict(os.environ if env is None else env)
        self.env["PYTHONUNBUFFERED"] = "1"
        self.children: list[_Child] = []
        self.failures: list[tuple[str, int]] = []
        self.exit_codes: dict[str, int] = {}
        self._width = max((len(n) for n in names), default=0)
        self._signals: list[int] = []
        self._stage = 0  # 0 running, 1 SIGINT sent, 2 SIGTERM sent, 3 SIGKILL sent
        self._stage_deadline = math.inf
        self._shutdown_reason = ""

    # -- output -----------------------------------------------------------------------------

    def _prefix(self, name: str, index: int) -> str:
        tag = f"[{name}]".ljust(self._width + 2)
        if self.colour:
            return f"\033[{_COLOURS[index % len(_COLOURS)]}m{tag}\033[0m "
        return f"{tag} "

    def log(self, message: str) -> None:
        """Write a launcher message, ``[exo-launch] message``, to ``stderr``."""
        self.err.write(f"[exo-launch] {message}\n")
        self.err.flush()

    def _emit(self, child: _Child, fd: int, data: bytes, final: bool = False) -> None:
        buf = child.pending.get(fd, b"") + data
        lines = buf.split(b"\n")
        child.pending[fd] = b"" if final else lines.pop()
        stream = self.out if fd == self._fd_kind(child, "stdout") else self.err
        prefix = self._prefix(child.name, self.children.index(child))
        for line in lines:
            if final and not line:
                continue
            stream.write(prefix + line.decode("utf-8", "replace").rstrip("\r") + "\n")
        stream.flush()

    @staticmethod
    def _fd_kind(child: _Child, kind: str) -> int:
        pipe = child.proc.stdout if kind == "stdout" else child.proc.stderr
        return pipe.fileno() if pipe is not None else -1

    # -- signals ----------------------------------------------------------------------------

    def _on_signal(self, signum: int, _frame: object) -> None:
        self._signals.append(signum)

    def _signal_children(self, sig: int) -> None:
        for child in self.children:
            if child.proc.poll() is None:
                try:
                    os.killpg(child.proc.pid, sig)
                except (ProcessLookupError, PermissionError):
                    pass

    def request_shutdown(self, reason: str) -> None:
        """Start the shutdown sequence (SIGINT to every node) if it is not running yet."""
        if self._stage == 0:
            self._shutdown_reason = reason
            self.log(f"shutting down ({reason}): SIGINT to every node")
            self._escalate()

    def _escalate(self) -> None:
        if self._stage >= 3:
            return
        self._stage += 1
        sig = {1: signal.SIGINT, 2: signal.SIGTERM, 3: signal.SIGKILL}[self._stage]
        if self._stage > 1:
            alive = [c.name for c in self.children if c.proc.poll() is None]
            if not alive:
                return
            self.log(f"{signal.Signals(sig).name} to {', '.join(alive)}")
        self._signal_children(sig)
        timeout = {1: self.sigint_timeout, 2: self.sigterm_timeout, 3: 2.0}[self._stage]
        if self._stage == 1:  # a node may ask for longer (e.g. a recorder finishing its bag)
            own = [
                c.spec.sigint_timeout
                for c in self.children
                if c.proc.poll() is None and c.spec.sigint_timeout is not None
            ]
            timeout = max([timeout, *own])
        self._stage_deadline = time.monotonic() + timeout

    # -- main loop --------------------------------------------------------------------------

    def _start(self, sel: selectors.BaseSelector) -> bool:
        parent = os.getpid()
        for spec, cmd in self.commands:
            try:
                proc = subprocess.Popen(
                    cmd,
                    stdin=subprocess.DEVNULL,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.PIPE,
                    env=self.env,
                    start_new_session=True,
                    preexec_fn=(lambda: _child_setup(parent)) if _libc is not None else None,
                )
            except OSError as exc:
                self.log(f"cannot start node '{spec.name}' ({shlex.join(cmd)}): {exc}")
                self.failures.append((spec.name, 127))
                return False
            child = _Child(spec, cmd, proc)
            self.children.append(child)
            for pipe in (proc.stdout, proc.stderr):
                assert pipe is not None
                os.set_blocking(pipe.fileno(), False)
                sel.register(pipe.fileno(), selectors.EVENT_READ, child)
                child.open_fds.add(pipe.fileno())
            self.log(f"started '{spec.name}' (pid {proc.pid}): {shlex.join(cmd)}")
        return True

    def _check_exits(self) -> None:
        for child in self.children:
            code = child.proc.poll()
            if code is None or child.reported:
                continue
            child.reported = True
            self.exit_codes[child.name] = code
            status = describe_exit(code)
            if self._stage == 0:
                level = "died" if code != 0 else "exited"
                self.log(f"node '{child.name}' (pid {child.proc.pid}) {level}: {status}")
                if code != 0:
                    self.failures.append((child.name, code))
                if child.spec.required and self.shutdown_on_required_exit:
                    self.request_shutdown(f"required node '{child.name}' stopped")
            elif code not in _CLEAN_SHUTDOWN_CODES:
                self.log(f"node '{child.name}' (pid {child.proc.pid}) stopped uncleanly: {status}")
            else:
                self.log(f"node '{child.name}' stopped ({status})")

    def run(self, duration: float | None = None) -> int:
        """Start every node and supervise the graph until it is shut down.

        Shutdown starts on SIGINT/SIGTERM/SIGHUP to the launcher (a second one escalates),
        after ``duration`` seconds, when a required node exits, or when every node has exited.

        Parameters
        ----------
        duration : float, optional
            Stop the graph after this many seconds.

        Returns
        -------
        int
            0 if no node failed; 1 if a node could not start or exited on its own with a
            non-zero status (or was killed by a signal) before the shutdown.
        """
        handled = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
        previous = {s: signal.getsignal(s) for s in handled}
        wake_r, wake_w = os.pipe()
        os.set_blocking(wake_r, False)
        os.set_blocking(wake_w, False)
        old_wakeup = signal.set_wakeup_fd(wake_w, warn_on_full_buffer=False)
        for s in handled:
            signal.signal(s, self._on_signal)
        sel = selectors.DefaultSelector()
        sel.register(wake_r, selectors.EVENT_READ, None)
        try:
            started = self._start(sel)
            if not started:
                self.request_shutdown("a node failed to start")
            deadline = time.monotonic() + duration if duration is not None else math.inf
            handled_signals = 0
            all_exited_since: float | None = None
            while True:
                now = time.monotonic()
                wake_at = deadline if self._stage == 0 else self._stage_deadline
                timeout = min(0.1, max(0.0, wake_at - now))
                for key, _ in sel.select(timeout):
                    if key.data is None:
                        try:
                            os.read(wake_r, 4096)
                        except BlockingIOError:
                            pass
                    else:
                        self._read_one(sel, key)
                while handled_signals < len(self._signals):
                    sig = self._signals[handled_signals]
                    handled_signals += 1
                    if self._stage == 0:
                        self.request_shutdown(f"received {signal.Signals(sig).name}")
                    else:
                        self.log(f"received {signal.Signals(sig).name} again: escalating")
                        self._escalate()
                self._check_exits()
                now = time.monotonic()
                if self._stage == 0 and now >= deadline:
                    self.request_shutdown(f"--duration {duration:g} s elapsed")
                if self._stage == 0 and all(c.reported for c in self.children):
                    self.request_shutdown("every node has exited")
                if self._stage > 0 and now >= self._stage_deadline:
                    if not any(c.proc.poll() is None for c in self.children):
                        self._stage_deadline = math.inf
                    elif self._stage < 3:
                        self._escalate()
                    else:
                        break  # SIGKILL did not reap it in time; _cleanup waits once more
                if all(c.reported for c in self.children):
                    open_fds = any(c.open_fds for c in self.children)
                    if not open_fds:
                        break
                    # A grandchild may hold a pipe open; do not wait for it forever.
                    all_exited_since = all_exited_since or now
                    if now - all_exited_since > 1.0:
                        break
        finally:
            self._cleanup(sel)
            for s, handler in previous.items():
                signal.signal(s, handler)
            signal.set_wakeup_fd(old_wakeup)
            os.close(wake_r)
            os.close(wake_w)
        if self.failures:
            names = ", ".join(f"{n} ({describe_exit(c)})" for n, c in self.failures)
            self.log(f"graph stopped with failed nodes: {names}")
            return 1
        self.log("graph stopped cleanly")
        return 0

    def _read_one(self, sel: selectors.BaseSelector, key: selectors.SelectorKey) -> None:
        child: _Child = key.data
        fd = key.fd
        try:
            data = os.read(fd, 65536)
        except BlockingIOError:
            return
        except OSError:
            data = b""
        if data:
            self._emit(child, fd, data)
        else:
            self._emit(child, fd, b"", final=True)
            sel.unregister(fd)
            child.open_fds.discard(fd)

    def _cleanup(self, sel: selectors.BaseSelector) -> None:
        """Kill whatever is left (including grandchildren in the process groups), reap, close."""
        for child in self.children:
            if child.proc.poll() is None:
                self.log(f"killing '{child.name}' (pid {child.proc.pid})")
            try:
                os.killpg(child.proc.pid, signal.SIGKILL)
            except (ProcessLookupError, PermissionError):
                pass
        for child in self.children:
            try:
                child.proc.wait(timeout=5.0)
            except subprocess.TimeoutExpired:  # pragma: no cover - unkillable (D state)
                self.log(f"'{child.name}' (pid {child.proc.pid}) did not die after SIGKILL")
            if not child.reported and child.proc.returncode is not None:
                self._check_exits()
            for fd in list(child.open_fds):
                try:
                    while data := os.read(fd, 65536):
                        self._emit(child, fd, data)
                except OSError:
                    pass
                self._emit(child, fd, b"", final=True)
                try:
                    sel.unregister(fd)
                except (KeyError, ValueError):
                    pass
                child.open_fds.discard(fd)
            for pipe in (child.proc.stdout, child.proc.stderr):
                if pipe is not None:
                    pipe.close()
        sel.close()


# --------------------------------------------------------------------------------------------
# CLI
# --------------------------------------------------------------------------------------------


def _build_parser() -> argparse.ArgumentParser:
    bundled = ", ".join(bundled_configs()) or "none found"
    parser = argparse.ArgumentParser(
        prog="exo-launch",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description=(
            "Start an exo_ros node graph from a YAML graph config: every node as its own\n"
            "process (console scripts beside this Python), logs prefixed with [node_name],\n"
            "Ctrl-C forwarded (SIGINT, then SIGTERM, then SIGKILL after timeouts; press it\n"
            "again to escalate at once), a node that dies reported with its exit code, and by\n"
            "default the graph shut down when a required node dies. No process is left behind.\n"
            "\n"
            f"Bundled configs (give the name or any path): {bundled}."
        ),
        epilog=(
            "config format: see `python -m pydoc exo_ros.launcher` or exo_ros/config/*.yaml.\n"
            "Sections: description, global (parameters for every node: robot, rate_hz, mode,\n"
            "use_sim_time, ...), params_file (ROS parameters YAML, e.g. the gains exo-tune\n"
            "writes), nodes (<name>: {executable, arguments, parameters, params_file, remappings,\n"
            "required, enabled, sigint_timeout}), recorder (the node --record adds).\n"
            "\n"
            "exit status: 0 clean; 1 a node failed to start or died before the shutdown;\n"
            "2 bad command line or malformed config.\n"
            "\n"
            "examples:\n"
            "  exo-launch lle_gait --duration 10\n"
            "  exo-launch rax1_flexion --set global.mode=realtime --set global.rate_hz=500\n"
            "  exo-launch my_graph.yaml --record --dry-run\n"
            "\n"
            "ROS isolation comes from the environment (ROS_DOMAIN_ID,\n"
            "ROS_AUTOMATIC_DISCOVERY_RANGE), which every node inherits."
        ),
    )
    parser.add_argument(
        "config", nargs="?", help="graph config: a YAML file or a bundled config name"
    )
    parser.add_argument(
        "--duration",
        type=float,
        metavar="S",
        help="stop the graph (SIGINT to every node) after S seconds (> 0)",
    )
    parser.add_argument(
        "--record",
        action="store_true",
        help="also start the recorder node (the config's `recorder` section)",
    )
    parser.add_argument(
        "--composed",
        action="store_true",
        help="run plant_sim, the pid_<joint> nodes and trajectory in one control_host "
        "process (same node names, parameters, topics; the control path in memory); "
        "other nodes (tuner, recorder) stay separate processes",
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help="validate the config, print the command of every node and exit",
    )
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config entry before validation, e.g. global.rate_hz=500 or "
        "nodes.trajectory.parameters.form=ramp (VALUE is YAML; repeatable)",
    )
    parser.add_argument(
        "--keep-going",
        action="store_true",
        help="keep the rest of the graph running when a required node dies",
    )
    parser.add_argument(
        "--sigint-timeout",
        type=float,
        default=5.0,
        metavar="S",
        help="seconds between SIGINT and SIGTERM at shutdown (default 5)",
    )
    parser.add_argument(
        "--sigterm-timeout",
        type=float,
        default=3.0,
        metavar="S",
        help="seconds between SIGTERM and SIGKILL at shutdown (default 3)",
    )
    parser.add_argument(
        "--bin-dir",
        metavar="DIR",
        help="directory of the node console scripts (default: beside this Python, "
        f"{Path(sys.executable).parent})",
    )
    parser.add_argument(
        "--list-configs", action="store_true", help="list the bundled configs and exit"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``exo-launch`` command line (see :func:`_main`).

    Output cut off by a closed pipe (``exo-launch lle_gait --dry-run | head``) ends the
    command quietly, as for any Unix filter, instead of with a traceback.
    """
    try:
        return _main(argv)
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _main(argv: Sequence[str] | None = None) -> int:
    """Run the ``exo-launch`` command line.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        The exit status (see ``exo-launch --help``).
    """
    parser = _build_parser()
    args = parser.parse_args(argv)
    if args.list_configs:
        for name, path in bundled_configs().items():
            try:
                desc = yaml.safe_load(path.read_text()).get("description", "")
            except (OSError, yaml.YAMLError, AttributeError):
                desc = ""
            print(f"{name:16s} {desc}")
        return 0
    if args.config is None:
        parser.error("the config argument is required (a YAML file or a bundled config name)")
    for opt in ("duration", "sigint_timeout", "sigterm_timeout"):
        value = getattr(args, opt)
        if value is not None and (
            not math.isfinite(value) or value < 0 or (opt == "duration" and value == 0)
        ):
            bound = "> 0" if opt == "duration" else ">= 0"
            parser.error(f"--{opt.replace('_', '-')} = {value} must be finite and {bound} s")
    try:
        config = load_config(args.config, args.overrides)
        if args.composed:
            params_dir = tempfile.mkdtemp(prefix="exo-launch-")
            atexit.register(shutil.rmtree, params_dir, True)
            commands = composed_commands(config, params_dir, args.bin_dir, record=args.record)
        else:
            commands = graph_commands(config, args.bin_dir, record=args.record)
    except ConfigError as exc:
        where = f" in {args.config}" if args.config else ""
        print(f"exo-launch: malformed config{where}: {exc}", file=sys.stderr)
        return 2
    if args.dry_run:
        if config.description:
            print(f"# {config.description}")
        for spec, cmd in commands:
            flag = "" if spec.required else " (not required)"
            print(f"# {spec.name}{flag}")
            print(shlex.join(cmd))
        if args.composed:  # the generated file goes away with the launcher: show it
            path = Path(commands[-1][1][-1])
            print(f"# {path} (written at launch):")
            for line in path.read_text().splitlines():
                print(f"#   {line}")
        return 0
    missing = [cmd[0] for _, cmd in commands if not os.access(cmd[0], os.X_OK)]
    if missing:
        print(
            f"exo-launch: executable not found: {', '.join(sorted(set(missing)))} "
            "(is exo-stack installed in this environment? see --bin-dir)",
            file=sys.stderr,
        )
        return 1
    runner = GraphRunner(
        commands,
        sigint_timeout=args.sigint_timeout,
        sigterm_timeout=args.sigterm_timeout,
        shutdown_on_required_exit=not args.keep_going,
    )
    return runner.run(duration=args.duration)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
