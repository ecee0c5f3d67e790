"""Command lines of a graph: a :class:`~exo_ros.graph_config.GraphConfig` -> ``argv`` per node.

Pure functions, no processes: :func:`format_param_value` (``-p name:=value``),
:func:`node_command` (one node), :func:`graph_commands` (every node, in start order),
:func:`composed_commands` (``exo-launch --composed``: the control path in one
``control_host`` process) and :func:`write_params_file` (a ROS parameters YAML). The
processes are started by :mod:`exo_ros.process_group`.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from exo_msgs_py import topics
from exo_ros.graph_config import (
    HOST_EXECUTABLE,
    HOSTED_EXECUTABLES,
    RECORDER_EXECUTABLE,
    GraphConfig,
    NodeSpec,
    ParamValue,
)
from exo_sim.errors import ConfigError

__all__ = [
    "composed_commands",
    "format_param_value",
    "graph_commands",
    "node_command",
    "write_params_file",
]


def write_params_file(path: str | os.PathLike[str],
                      params_by_node: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write a ROS parameters YAML, ``{<node>: {ros__parameters: {...}}}``.

    Parameters
    ----------
    path : str or PathLike
        The file to write (replaced if it exists).
    params_by_node : mapping of str to mapping
        Parameters per node name (``/**`` for every node), in file order.

    Returns
    -------
    Path
        ``path``.
    """
    path = Path(path)
    doc = {node: {"ros__parameters": dict(p)} for node, p in params_by_node.items()}
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def format_param_value(value: ParamValue, *, quote_strings: bool = False) -> str:
    """Format a parameter value for ``-p name:=value`` (rcl parses it as YAML).

    Floats always carry a decimal point (``1000.0``, ``1.0e-05``), so they stay doubles;
    strings that YAML would read as another type are quoted.

    Parameters
    ----------
    value : bool, int, float, str or list of them
    quote_strings : bool
        Quote every string. rcl types an unquoted scalar by what ``strtol``/``strtod``
        accept, not by YAML's rules, so ``nan``, ``inf`` or ``0x10`` would become numbers;
        quoted, a string stays a string. (Off by default: ``exo-launch`` prints plain
        strings, as it always has.)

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
        if (plain and value and not quote_strings
                and not any(c in value for c in "[]{},#&*!|>'\"%@`")):
            return value
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, list):
        return "[" + ", ".join(format_param_value(v, quote_strings=quote_strings)
                               for v in value) + "]"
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
    by_node: dict[str, Mapping[str, Any]] = {spec.name: spec.parameters for spec in hosted}
    # the plant's process holds the safety supervisor: its parameters (in the distributed
    # graph -p reaches it) go to its own section (plant_sim refuses them in its own)
    plant = next(s for s in hosted if s.executable == "plant_sim")
    by_node[plant.name] = {k: v for k, v in plant.parameters.items()
                           if k not in topics.SUPERVISOR_PARAMETERS}
    safety = {k: v for k, v in plant.parameters.items() if k in topics.SUPERVISOR_PARAMETERS}
    if safety:
        by_node[topics.SUPERVISOR_NODE] = safety
    by_node[HOST_EXECUTABLE] = host_params
    path = write_params_file(Path(params_dir) / "control_host_params.yaml", by_node)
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
