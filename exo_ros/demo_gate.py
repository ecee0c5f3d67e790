"""Start a node process now, run it later: ``python -m exo_ros.demo_gate GATE MODULE ARGS...``.

Used by ``exo-demo`` (:mod:`exo_ros.demo`) to release the PID nodes of a session only once
the recorder listens, without paying their start-up (imports, numba kernels: ~10 s on a
loaded machine) at that moment: this process imports ``MODULE`` (an ``exo_ros.nodes``
module), builds the robot's plant once (loads the compiled kernels), waits until the file
``GATE`` exists, then runs ``MODULE.main()`` with ``sys.argv = [MODULE's name, *ARGS]``.
It is the process the launcher started (same pid, process group, parent-death signal), so
its signals reach the node. SIGINT/SIGTERM while waiting exit 0 at once.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import time
from collections.abc import Sequence

_ALLOWED = ("exo_ros.nodes.",)


def _robot_from_args(args: Sequence[str]) -> str | None:
    """``robot`` from ``-p robot:=...`` (None if not given)."""
    for i, a in enumerate(args[:-1]):
        if a == "-p" and args[i + 1].startswith("robot:="):
            return args[i + 1].split(":=", 1)[1].strip("'\"")
    return None


def main(argv: Sequence[str] | None = None) -> int:
    """Pre-import, wait for the gate file, run the node; return its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if len(argv) < 2 or argv[0] in ("-h", "--help"):
        print(__doc__, file=sys.stderr)
        return 2
    gate, module_name, args = argv[0], argv[1], argv[2:]
    if not module_name.startswith(_ALLOWED):
        print(f"demo_gate: {module_name!r} is not an exo_ros.nodes module", file=sys.stderr)
        return 2

    def stop(_signum: int, _frame: object) -> None:
        raise SystemExit(0)

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    module = importlib.import_module(module_name)
    robot = _robot_from_args(args)
    if robot:
        try:
            from exo_ros.nodes.common import make_plant

            make_plant(robot)
        except Exception:  # noqa: BLE001 - only a warm-up; the node reports real errors
            pass
    while not os.path.exists(gate):
        time.sleep(0.02)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.argv = [module_name.rsplit(".", 1)[-1], *args]
    return int(module.main() or 0)


if __name__ == "__main__":
    sys.exit(main())
