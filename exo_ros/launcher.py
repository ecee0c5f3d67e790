"""``exo-launch``: start an exo_ros node graph from a YAML graph config.

Every node runs as its own process (the console scripts ``plant_sim``, ``pid_controller``,
``trajectory``, ``tuner``, ``recorder`` installed beside this interpreter), started with
``--ros-args -r __node:=<name> --params-file ... -p name:=value``. The launcher prefixes each
line a node prints with ``[<name>]``, forwards Ctrl-C (SIGINT to every node, then SIGTERM,
then SIGKILL after timeouts), reports a node that exits on its own (name, exit code) and, by
default, shuts the whole graph down when a required node dies. Each node gets its own process
group (killed as a whole at the end) and, on Linux, a parent-death signal, so no process is
left behind even if the launcher itself is killed.

This module is only the command line. The work is done by:

* :mod:`exo_ros.graph_config`: the config schema and its validation (:func:`load_config`,
  :func:`parse_config`, :func:`apply_overrides`, :class:`NodeSpec`, :class:`GraphConfig`);
* :mod:`exo_ros.graph_commands`: the command line of every node (:func:`graph_commands`,
  :func:`composed_commands` for ``--composed``, :func:`node_command`,
  :func:`format_param_value`);
* :mod:`exo_ros.process_group`: the processes (:class:`GraphRunner`: start, log prefixes,
  the SIGINT -> SIGTERM -> SIGKILL stop sequence, the dead-node report).

Their names are re-exported here.

"""

from __future__ import annotations

import argparse
import atexit
import math
import os
import shlex
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

import yaml

from exo_ros import graph_config as _graph_config
from exo_ros.graph_commands import (
    composed_commands,
    format_param_value,
    graph_commands,
    hosted_node_names,
    node_command,
)
from exo_ros.graph_config import (
    CONFIG_DIR,
    HOST_EXECUTABLE,
    HOSTED_EXECUTABLES,
    MAX_RATE_HZ,
    NODE_EXECUTABLES,
    RECORDER_EXECUTABLE,
    RECORDER_NODE,
    GraphConfig,
    NodeSpec,
    apply_overrides,
    bundled_configs,
    load_config,
    parse_config,
    resolve_config_path,
)
from exo_ros.process_group import GraphRunner, describe_exit
from exo_sim.errors import ConfigError

# the config format, for ``python -m pydoc exo_ros.launcher`` (named in --help)
__doc__ = (__doc__ or "") + (_graph_config.__doc__ or "")[
    (_graph_config.__doc__ or "").find("Graph config format"):
]

__all__ = [
    "CONFIG_DIR",
    "HOSTED_EXECUTABLES",
    "HOST_EXECUTABLE",
    "MAX_RATE_HZ",
    "NODE_EXECUTABLES",
    "RECORDER_EXECUTABLE",
    "RECORDER_NODE",
    "GraphConfig",
    "GraphRunner",
    "NodeSpec",
    "apply_overrides",
    "bundled_configs",
    "composed_commands",
    "describe_exit",
    "format_param_value",
    "graph_commands",
    "load_config",
    "main",
    "node_command",
    "parse_config",
    "resolve_config_path",
]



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
            "  exo-launch lle_gait --composed --record --duration 10\n"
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
        help="also record every topic to a bag (the recorder node, the config's `recorder` "
        "section; bags/exo_<time>/ by default): its own process, or with --composed inside "
        "the control host",
    )
    parser.add_argument(
        "--composed",
        action="store_true",
        help="run plant_sim, the pid_<joint> nodes and trajectory in one control_host "
        "process (same node names, parameters, topics; the control path in memory); with "
        "--record the recorder too (control_host.record: the hot-path topics reach the bag "
        "in memory, the same bag as the standalone recorder's); other nodes (tuner) stay "
        "separate processes",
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
            if spec.executable == HOST_EXECUTABLE:  # which nodes run in that one process
                inside = hosted_node_names(cmd[-1])[:-1]
                flag += f": {', '.join(inside)} in one process"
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
