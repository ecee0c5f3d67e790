"""``ros2 launch`` file for the exo_ros node graph (machines with a full ROS 2 install).

It reads the same YAML graph configs as ``exo-launch`` (through the pure, ROS-free
:func:`exo_ros.launcher.load_config`), so both start the same nodes with the same parameters::

    ros2 launch exo_ros exo_graph.launch.py config:=lle_gait
    ros2 launch exo_ros exo_graph.launch.py config:=rax1_flexion record:=true \
        set:="global.mode=realtime;global.rate_hz=500"

Arguments: ``config`` (a bundled config name or a path), ``record`` (also start the recorder),
``set`` (``;``-separated ``KEY=VALUE`` overrides, as ``exo-launch --set``). A required node
that exits shuts the launch down. The tested start-up path is ``exo-launch``; this file needs
``launch`` and ``launch_ros``, which the PyPI wheels used in CI do not provide.
"""

from __future__ import annotations

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction, Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from exo_ros.launcher import graph_commands, load_config


def _nodes(context: LaunchContext) -> list[Node]:
    """Turn the graph config named by the launch arguments into ``Node`` actions."""
    config_name = LaunchConfiguration("config").perform(context)
    record = LaunchConfiguration("record").perform(context).lower() in ("1", "true", "yes")
    overrides = [s for s in LaunchConfiguration("set").perform(context).split(";") if s.strip()]
    config = load_config(config_name, overrides)
    actions = []
    for spec, _cmd in graph_commands(config, record=record):
        actions.append(
            Node(
                package="exo_ros",
                executable=spec.executable,
                name=spec.name,
                output="screen",
                emulate_tty=True,
                # files first, explicit parameters last, so they win (as exo-launch does)
                parameters=[*(str(p) for p in spec.params_files), dict(spec.parameters)],
                remappings=list(spec.remappings),
                on_exit=Shutdown(reason=f"required node {spec.name} exited")
                if spec.required
                else None,
            )
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    """Return the launch description (entry point of ``ros2 launch``)."""
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "config",
                default_value="lle_gait",
                description="graph config: bundled name (lle_gait, rax1_rotation, "
                "rax1_abduction, rax1_flexion) or a YAML path",
            ),
            DeclareLaunchArgument(
                "record", default_value="false", description="also start the recorder node"
            ),
            DeclareLaunchArgument(
                "set",
                default_value="",
                description="';'-separated KEY=VALUE config overrides, e.g. global.mode=realtime",
            ),
            OpaqueFunction(function=_nodes),
        ]
    )
