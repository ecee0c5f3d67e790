"""Start a node process now, run it later: ``python -m exo_ros.demo_gate GATE MODULE ARGS...``.

Used by ``exo-demo`` (:mod:`exo_ros.demo`) to release the PID nodes of a session only once
the recorder listens, without paying their start-up (imports, numba kernels: ~10 s on a
loaded machine) at that moment: this process imports ``MODULE`` (an ``exo_ros.nodes``
module), loads the robot's plant and PID kernels once (:func:`warm_node_kernels`), waits
until the file ``GATE`` exists, then runs ``MODULE.main()`` with
``sys.argv = [MODULE's name, *ARGS]``. It is the process the launcher started (same pid,
process group, parent-death signal), so its signals reach the node. SIGINT/SIGTERM while
waiting exit 0 at once, and so does a SIGINT that reaches the node before it has set up
its own handling.

``python -m exo_ros.demo_gate --warm-tuner ROBOT ALGORITHM REFERENCE JOINT RATE_HZ
GAINS_FILE...`` instead runs :func:`warm_tuner_kernels` and exits: ``exo-demo`` runs it in
the background during the first session so that the numba kernels of the tuning (compiled
on the first run in a clone, about a minute on a loaded 2-core machine) are in the on-disk
cache when the tuner node needs them.
"""

from __future__ import annotations

import importlib
import os
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

_ALLOWED = ("exo_ros.nodes.",)


def _robot_from_args(args: Sequence[str]) -> str | None:
    """``robot`` from ``-p robot:=...`` (None if not given)."""
    for i, a in enumerate(args[:-1]):
        if a == "-p" and args[i + 1].startswith("robot:="):
            return args[i + 1].split(":=", 1)[1].strip("'\"")
    return None


def warm_node_kernels(robot: str) -> None:
    """Load (compile, on a cold numba cache) the kernels plant_sim and the PID nodes use.

    One plant step of ``robot`` with the state's positions and efforts (what plant_sim
    publishes), one PID step, one gain change and the PID node's loop-growth check: the
    same cached kernels the nodes call, so a node started afterwards loads them from the
    cache instead of compiling them itself (five processes compiling the same kernels at
    once on two cores).
    """
    import numpy as np

    from exo_ros.nodes.common import make_plant, plant_stepper
    from exo_sim.pid import PIDController
    from exo_sim.safety import plant_loop_growth_rate

    plant = make_plant(robot)
    x0, u0 = np.asarray(plant.initial_state(), dtype=float), np.zeros(plant.n_joints)
    plant.step(x0, u0, 1e-3)
    plant_stepper(plant)(x0, u0, 1e-3)  # plant_sim's jitted step (compiled per process)
    plant.positions(x0)  # /joint_states: position
    plant.efforts(x0, u0)  # /joint_states: effort
    gains = np.array([1.0, 0.0, 0.0, 1.0, 1.0, 100.0])
    pid = PIDController(gains, 1e-3)
    pid.step_u(0.0, 0.0)
    pid.set_gains([2.0, 0.0, 0.0, 1.0, 1.0, 100.0])  # a pushed gain change (bumpless)
    # the PID node's loop-growth check (first diagnostics tick, every gain change): the
    # plant linearised by complex step, i.e. the plant kernels on complex arrays
    q0 = [min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits]
    plant_loop_growth_rate(plant, 0, gains, 1e-3, q0)


def gains_in_files(files: Sequence[str | Path]) -> dict[str, Any]:
    """``{'gains.<joint>.<gain>': value}`` from ROS 2 parameter files (later files win):
    :func:`exo_tuner.io.gain_params_in_files`, the one reader of gains YAML."""
    from exo_tuner.io import gain_params_in_files

    return gain_params_in_files(files)


def warm_tuner_kernels(robot: str, algorithm: str, reference: str, joint: str,
                       rate_hz: float, gains_files: Sequence[str | Path]) -> int:
    """One tiny tuning (population 4, one iteration, 50 ms) of the tuner's own code path.

    :func:`exo_tuner.service.run_tuning` with the demo's algorithm, reference and the
    gains in use, so every kernel signature the tuner node will need is compiled into the
    numba cache. Returns the number of evaluations.
    """
    from exo_tuner import service as ts

    info = ts.plant_info_from_params({"robot": robot, "rate_hz": float(rate_hz)})
    flat = gains_in_files(gains_files)
    gains = {j: ts.gains_from_params(j, flat) for j in info.controlled}
    with tempfile.TemporaryDirectory() as d:
        settings = ts.settings_from_params({
            "algorithm": algorithm, "objective": "iae", "reference": reference,
            "joints": [joint], "population": 4, "iterations": 1, "t_final": 0.05,
            "push": False, "results_dir": d})
        return ts.run_tuning(settings, info, [joint], gains).nfev


def _warm_tuner_main(args: Sequence[str]) -> int:
    if len(args) < 6:
        print("usage: python -m exo_ros.demo_gate --warm-tuner ROBOT ALGORITHM REFERENCE "
              "JOINT RATE_HZ GAINS_FILE...", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    robot, algorithm, reference, joint, rate = args[:5]
    n = warm_tuner_kernels(robot, algorithm, reference, joint, float(rate), args[5:])
    print(f"[warm-up] tuner kernels ready in {time.monotonic() - t0:.1f} s ({n} evaluations)",
          flush=True)
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Pre-import, wait for the gate file, run the node; return its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["--warm-tuner"]:
        return _warm_tuner_main(argv[1:])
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
            warm_node_kernels(robot)
        except Exception:  # noqa: BLE001 - only a warm-up; the node reports real errors
            pass
    while not os.path.exists(gate):
        time.sleep(0.02)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sys.argv = [module_name.rsplit(".", 1)[-1], *args]
    try:
        return int(module.main() or 0)
    except KeyboardInterrupt:
        # SIGINT (the graph stopping) before the node installed its own handling: a stop,
        # as for every node stopped by a signal, without a traceback in the log
        return 0


if __name__ == "__main__":
    sys.exit(main())
