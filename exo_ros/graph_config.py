"""The graph config of ``exo-launch``: schema, validation, and the resolved node specs.

Pure functions, no ROS and no processes: :func:`parse_config`, :func:`load_config`,
:func:`apply_overrides`, :func:`bundled_configs`, :func:`resolve_config_path`. The command
lines built from a :class:`GraphConfig` are in :mod:`exo_ros.graph_commands`; the processes
that run them in :mod:`exo_ros.process_group`; the CLI in :mod:`exo_ros.launcher`.

The parameters nodes share are checked before any node starts, against the very constants
each node checks them against at start-up (the node modules take them from the contract,
:mod:`exo_msgs_py.topics`): ``robot`` in ``NODE_ROBOTS`` (every node), ``rate_hz`` in
``(0, RATE_HZ_MAX]`` (:meth:`exo_ros.nodes.common.ExoNode.param_rate`), the stepping ``mode``
in ``MODES`` (plant_sim, pid_controller, ...), the ``trajectory`` node's ``mode`` in
``TRAJECTORY_MODES``, a ``pid_controller``'s ``joint`` in ``joint_names(robot)``. The node
modules are not imported here: they import rclpy, which would cost ``exo-launch --dry-run``
seconds. The executables are those of :data:`exo_ros.nodes.NODE_EXECUTABLES`.

About 650 lines, over the project's 600: the schema is one set of rules (sections, node
fields, parameter values, params files), each with its error message naming the field and
the allowed values; split, the rules a config author reads together would be scattered.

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

import math
import os
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

from exo_msgs_py.topics import MODES, NODE_ROBOTS, RATE_HZ_MAX, ROBOT_JOINTS, TRAJECTORY_MODES
from exo_ros import nodes as _nodes
from exo_sim.errors import ConfigError

__all__ = [
    "CONFIG_DIR",
    "HOSTED_EXECUTABLES",
    "HOST_EXECUTABLE",
    "MAX_RATE_HZ",
    "NODE_EXECUTABLES",
    "RECORDER_EXECUTABLE",
    "RECORDER_NODE",
    "GraphConfig",
    "NodeSpec",
    "ParamValue",
    "apply_overrides",
    "bundled_configs",
    "load_config",
    "parse_config",
    "resolve_config_path",
]

#: Directory of the bundled graph configs and gains params files.
CONFIG_DIR = Path(__file__).resolve().parent / "config"
#: Display order of the executables in messages (the data flow, then the host); only an
#: order: which executables exist is :data:`exo_ros.nodes.NODE_EXECUTABLES`.
_DISPLAY_ORDER = ("plant_sim", "pid_controller", "trajectory", "tuner", "recorder")
#: Executables (console scripts) the launcher may start (:data:`exo_ros.nodes.NODE_EXECUTABLES`).
NODE_EXECUTABLES: tuple[str, ...] = tuple(
    sorted(
        _nodes.NODE_EXECUTABLES,
        key=lambda n: (_DISPLAY_ORDER.index(n) if n in _DISPLAY_ORDER else len(_DISPLAY_ORDER), n),
    )
)
#: ``--composed``: the executables whose nodes run inside one ``control_host`` process.
HOSTED_EXECUTABLES: tuple[str, ...] = ("plant_sim", "pid_controller", "trajectory")
#: The executable (and node name) of the control host.
HOST_EXECUTABLE = "control_host"
#: The executable ``--record`` adds.
RECORDER_EXECUTABLE = "recorder"
#: Highest ``rate_hz`` a node accepts (:data:`exo_msgs_py.topics.RATE_HZ_MAX`), checked before
#: any start.
MAX_RATE_HZ = RATE_HZ_MAX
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
        data = yaml.load(path.read_text(), Loader=_UniqueKeyLoader)  # a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise ConfigError("config", f"{path} is not valid YAML: {exc}") from exc
    if data is None:
        data = {}
    if isinstance(data, dict):
        apply_overrides(data, overrides)
    return parse_config(data, base_dir=path.resolve().parent, source=path)


