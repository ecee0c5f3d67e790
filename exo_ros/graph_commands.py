"""Command lines of a graph: a :class:`~exo_ros.graph_config.GraphConfig` -> ``argv`` per node.

Pure functions, no processes: :func:`format_param_value` (``-p name:=value``),
:func:`node_command` (one node), :func:`graph_commands` (every node, in start order),
:func:`composed_commands` (``exo-launch --composed``: the control path in one
``control_host`` process) and :func:`write_params_file` (a ROS parameters YAML). The
processes are started by :mod:`exo_ros.process_group`.
"""

from __future__ import annotations

import os
import re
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
    RECORDER_NODE,
    GraphConfig,
    NodeSpec,
    ParamValue,
)
from exo_sim.errors import ConfigError

__all__ = [
    "composed_commands",
    "format_param_value",
    "graph_commands",
    "hosted_node_names",
    "node_command",
    "rcl_reads_as_string",
    "write_params_file",
]


#: Plain scalars that rcl reads as bools (``rcl_yaml_param_parser`` ``get_value``: exactly
#: these spellings, before it tries ``strtol`` and ``strtod``).
RCL_BOOL_WORDS = frozenset(
    "Y y yes Yes YES true True TRUE on On ON N n no No NO false False FALSE off Off OFF".split()
)
_STRTOD_WORDS = re.compile(r"(nan|inf|infinity|nan\([0-9a-z_]*\))", re.IGNORECASE)
_YAML_SPECIAL = "[]{},#&*!|>'\"%@`"


def rcl_reads_as_string(text: str) -> bool:
    """True if rcl types ``text``, given as a plain (unquoted) YAML scalar, as a string.

    rcl's parameter parser (``rcl_yaml_param_parser``, for ``-p name:=value`` and for
    ``--params-file`` alike) does not follow YAML's type rules: a plain scalar is a bool if
    it is one of :data:`RCL_BOOL_WORDS`, else an integer if ``strtol(text, 0)`` takes all of
    it, else a double if ``strtod`` does (``nan``, ``inf``, ``1e5``, ``0x1p3``, `` 5``), else a
    string. This answers conservatively (False means "quote it"): a text that starts with a
    letter is a string unless it is a bool word or one of strtod's ``nan``/``inf`` words;
    one that starts with ``/`` or ``_`` is one; anything else (a digit, a sign, a dot, a
    space, ...) is not trusted. The text must also stay itself as plain YAML (no
    indicators such as ``: `` or ``#``, not YAML's ``null``/``~``).
    """
    if not text or text in RCL_BOOL_WORDS or _STRTOD_WORDS.fullmatch(text):
        return False
    if not (text[0].isascii() and (text[0].isalpha() or text[0] in "/_")):
        return False
    if "\n" in text or any(c in text for c in _YAML_SPECIAL):
        return False
    try:
        return yaml.safe_load(text) == text
    except yaml.YAMLError:
        return False


def _quoted(text: str) -> str:
    return "'" + text.replace("'", "''") + "'"


class _ParamsDumper(yaml.SafeDumper):
    """YAML dumper of parameter files: a string rcl would not read as a string unquoted
    (:func:`rcl_reads_as_string`) is single-quoted."""


def _represent_str(dumper: yaml.SafeDumper, text: str) -> yaml.ScalarNode:
    style = None if rcl_reads_as_string(text) else "'"
    return dumper.represent_scalar("tag:yaml.org,2002:str", text, style=style)


_ParamsDumper.add_representer(str, _represent_str)


def write_params_file(path: str | os.PathLike[str],
                      params_by_node: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write a ROS parameters YAML, ``{<node>: {ros__parameters: {...}}}``.

    Every string that rcl would otherwise type as a number or a bool (``nan``, ``1e5``,
    ``yes``, ...) is quoted (:func:`rcl_reads_as_string`), so it reaches the node as a string.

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
    path.write_text(yaml.dump(doc, Dumper=_ParamsDumper, sort_keys=False))
    return path


def format_param_value(value: ParamValue, *, quote_strings: bool = False) -> str:
    """Format a parameter value for ``-p name:=value`` (rcl parses it as a YAML scalar).

    Floats always carry a decimal point (``1000.0``, ``1.0e-05``), so they stay doubles;
    a string stays a string: quoted unless rcl reads it plain as a string
    (:func:`rcl_reads_as_string`: ``lle`` stays plain, ``nan``, ``1e5``, ``yes`` or ``0x10``
    are quoted).

    Parameters
    ----------
    value : bool, int, float, str or list of them
    quote_strings : bool
        Quote every string, also those that would stay strings plain.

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
        if not quote_strings and rcl_reads_as_string(value):
            return value
        return _quoted(value)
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
    ``control_host`` process; every other node (tuner, ...) its own process.

    The hosted nodes keep their names and parameters: one params file (written to
    ``params_dir``) holds a section per node with its flattened parameters (global ones
    merged in), after the config's params files, so explicit parameters still win.

    ``record``: the recorder (``config.recorder``) is composed into the host too
    (``control_host.record: true``, its parameters in the file's ``recorder`` section, as
    the standalone recorder gets them by ``-p``): the hot-path topics reach its bag in
    memory instead of through DDS (~11 takes per step in a second process). A recorder
    given as a node of ``nodes`` stays its own process (the host then waits for it:
    ``wait_subscribers: 1``). Without ``record``, no recorder is added.

    Raises
    ------
    ConfigError
        A hosted node that the host cannot run as configured (a PID node not named
        ``pid_<joint>``, a remapping, non-ROS arguments, two plants; a recorder with
        remappings, arguments or a params file with sections for other nodes).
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
        _check_hostable(where, spec)
    files: list[Path] = []
    for spec in hosted:
        files += [f for f in spec.params_files if f not in files]
    separate_recorder = any(s.executable == RECORDER_EXECUTABLE for s in others)
    in_host = record and not separate_recorder
    by_node: dict[str, Mapping[str, Any]] = {spec.name: spec.parameters for spec in hosted}
    # the plant's process holds the safety supervisor: its parameters (in the distributed
    # graph -p reaches it) go to its own section (plant_sim refuses them in its own)
    plant = next(s for s in hosted if s.executable == "plant_sim")
    by_node[plant.name] = {k: v for k, v in plant.parameters.items()
                           if k not in topics.SUPERVISOR_PARAMETERS}
    safety = {k: v for k, v in plant.parameters.items() if k in topics.SUPERVISOR_PARAMETERS}
    if safety:
        by_node[topics.SUPERVISOR_NODE] = safety
    timeouts = [s.sigint_timeout for s in hosted if s.sigint_timeout is not None]
    host_params: dict[str, ParamValue] = {}
    if in_host:
        rec = config.recorder
        _check_hostable("recorder", rec)
        for f in rec.params_files:
            if f not in files:  # read by every node of the host: only its own section
                _check_recorder_file(f)
                files.append(f)
        host_params["record"] = True
        by_node[rec.name] = rec.parameters
        if rec.sigint_timeout is not None:  # the host finishes the bag when it stops
            timeouts.append(rec.sigint_timeout)
    elif record:  # the recorder of ``nodes``, its own process: it gets every step
        host_params["wait_subscribers"] = 1
    by_node[HOST_EXECUTABLE] = host_params
    path = write_params_file(Path(params_dir) / "control_host_params.yaml", by_node)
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
    return [(spec, node_command(spec, bin_dir)) for spec in others] + [(host, cmd)]


def hosted_node_names(params_file: str | os.PathLike[str]) -> list[str]:
    """The nodes a ``control_host`` params file written by :func:`composed_commands` has a
    section for (``control_host`` itself last), for ``exo-launch --dry-run``."""
    doc = yaml.safe_load(Path(params_file).read_text()) or {}
    return [n for n in doc if n != HOST_EXECUTABLE] + [HOST_EXECUTABLE]


def _check_hostable(where: str, spec: NodeSpec) -> None:
    """A node run inside the host has no process of its own: no remappings, no arguments."""
    if spec.remappings:
        raise ConfigError(f"{where}.remappings", "are not supported with --composed")
    if spec.arguments:
        raise ConfigError(f"{where}.arguments", "are not supported with --composed")


def _check_recorder_file(path: Path) -> None:
    """``recorder.params_file`` with ``--composed --record``: the host reads it for every
    node it hosts, so a section other than ``recorder`` would reach the control nodes."""
    doc = yaml.safe_load(path.read_text()) or {}
    other = [str(k) for k in doc if str(k).lstrip("/") != RECORDER_NODE]
    if other:
        raise ConfigError(
            "recorder.params_file",
            f"= {str(path)!r} has sections {', '.join(other)}: with --composed --record the "
            f"control host reads it for every node it hosts; allowed: only {RECORDER_NODE!r}",
        )
