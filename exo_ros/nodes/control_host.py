"""``control_host``: the graph's nodes in one process, the control path in memory.

See :mod:`exo_ros.control_host` for the cycle, the parameters and the publication queue.
"""

from __future__ import annotations

from collections.abc import Sequence


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``control_host``."""
    from exo_ros.control_host import ControlHostNode
    from exo_ros.nodes.common import run_node

    return run_node(
        ControlHostNode,
        args,
        "control_host",
        "control host: plant_sim, the pid_<joint> nodes and trajectory in one process "
        "(parameters by --ros-args --params-file, one section per node name)",
    )


if __name__ == "__main__":
    raise SystemExit(main())
