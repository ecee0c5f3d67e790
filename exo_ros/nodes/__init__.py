"""The rclpy nodes of the graph, each its own executable (``main(args=None)``).

- :mod:`exo_ros.nodes.plant_sim`: plant simulator (lockstep or real time).
- :mod:`exo_ros.nodes.pid_controller`: one joint's PID, one process per joint.
- :mod:`exo_ros.nodes.trajectory`: reference generator (gait or shoulder exercise).
- :mod:`exo_ros.nodes.common`: start-up, parameters, diagnostics, guarded callbacks.

The message contract is in :mod:`exo_msgs_py` (``exo_msgs_py/README.md``).
"""

import os as _os
import signal as _signal
import sys as _sys

#: The node executables (console scripts and ``ros/lib/exo_ros/<name>``).
NODE_EXECUTABLES = frozenset({"plant_sim", "pid_controller", "trajectory", "tuner", "recorder"})


#: ``signal`` = the stop signal received (None: none yet); ``spinning``: the node runs, a
#: signal only ends the spin (rclpy's own handler shuts the context down), nothing raises.
STOP: dict = {"signal": None, "spinning": False}


def _on_stop_signal(signum: int, _frame) -> None:
    first = STOP["signal"] is None
    STOP["signal"] = signum
    if STOP["spinning"]:
        return  # no KeyboardInterrupt inside a callback: the executor sees the shutdown
    # start-up (imports, numba compiling, the node's construction): nothing to save yet,
    # and an exception raised here could land inside numba/llvmlite callbacks (which only
    # print it): leave at once, exit 0
    if first:
        prog = _os.path.basename(_sys.argv[0]) if _sys.argv else "node"
        try:  # os.write, not print: a signal handler takes no lock (print's buffer has one)
            _os.write(2, f"[{prog}] {_signal.Signals(signum).name} during start-up: "
                         "stopping\n".encode())
        except Exception:  # noqa: BLE001 - exiting anyway
            pass
    _os._exit(0)


def install_stop_handlers() -> bool:
    """Handle SIGINT/SIGTERM with :func:`_on_stop_signal` (main thread only).

    Must run before ``rclpy.init``: rclpy's handler chains to the Python one it finds.
    """
    try:
        for s in (_signal.SIGINT, _signal.SIGTERM):
            _signal.signal(s, _on_stop_signal)
    except ValueError:  # not the main thread
        return False
    return True


def stop_signal_name() -> str | None:
    """``'SIGINT'``/``'SIGTERM'`` once one was received, else None."""
    s = STOP["signal"]
    return None if s is None else _signal.Signals(s).name


def is_node_process() -> bool:
    """True when this process runs a node executable (or ``python -m exo_ros.nodes.X``)."""
    if not _sys.argv:
        return False
    name = _os.path.basename(_sys.argv[0])
    return name.removesuffix(".py") in NODE_EXECUTABLES


# a node process: a Ctrl-C while it still imports (rclpy, numba: seconds) ends it cleanly
if is_node_process():
    install_stop_handlers()
