"""The rclpy nodes of the graph, each its own executable (``main(args=None)``).

- :mod:`exo_ros.nodes.plant_sim`: plant simulator (lockstep or real time).
- :mod:`exo_ros.nodes.pid_controller`: one joint's PID, one process per joint.
- :mod:`exo_ros.nodes.trajectory`: reference generator (gait or shoulder exercise).
- :mod:`exo_ros.nodes.common`: start-up, parameters, diagnostics, guarded callbacks.

The message contract is in :mod:`exo_msgs_py` (``exo_msgs_py/README.md``).
"""
