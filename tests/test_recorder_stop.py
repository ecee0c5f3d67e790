"""The recorder's stop: bounded, and the bag always finished (real processes over DDS).

Runs one cycle of each kind of ``bench/stress_recorder_stop.py`` (the 200-cycle stress
loop): start recorder → traffic → a signal during discovery, a burst, a split, after the
traffic, twice, SIGTERM, and during traffic that never goes quiet. Each cycle must exit 0
with a complete bag whose counts agree everywhere (and equal what was sent when the
signal comes after the traffic), and the recorder must be gone before the launcher would
SIGTERM it (``exo_ros.bag.stopping.LAUNCHER_SIGINT_S``).
"""

from __future__ import annotations

import importlib.util
import os
import random
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def _stress():
    spec = importlib.util.spec_from_file_location(
        "stress_recorder_stop", REPO / "bench" / "stress_recorder_stop.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


STRESS = _stress()


@pytest.mark.parametrize("mode", STRESS.MODES)
def test_stop_cycle_ends_with_a_complete_bag_and_exit_0(mode, tmp_path):
    domain = int(os.environ["ROS_DOMAIN_ID"])
    cyc = STRESS.run_cycle(0, mode, random.Random(f"{mode}-1"), tmp_path, domain)
    assert cyc.ok, f"{mode}: {cyc.problems}\n{cyc.log}"
    assert cyc.exit_code == 0


def test_no_signal_handler_in_the_project_takes_a_lock():
    """Signal handlers that must not block: none sets an Event or takes a lock."""
    import ast

    offenders = []
    paths = [p for pkg in ("exo_ros", "exo_sim", "exo_tuner", "exo_msgs_py")
             for p in (REPO / pkg).rglob("*.py")]
    for path in paths:
        tree = ast.parse(path.read_text(), str(path))
        handlers = {
            a.id if isinstance(a, ast.Name) else getattr(a, "attr", None)
            for node in ast.walk(tree)
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "signal"
            and len(node.args) == 2
            for a in [node.args[1]]
        }
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef) and fn.name in handlers:
                for call in ast.walk(fn):
                    if isinstance(call, ast.Call):
                        name = getattr(call.func, "attr", getattr(call.func, "id", ""))
                        if name in ("set", "acquire", "wait", "print", "flush", "info",
                                    "warning", "error", "put", "notify"):
                            offenders.append(f"{path.relative_to(REPO)}:{call.lineno} "
                                             f"{fn.name} calls {name}()")
    assert not offenders, offenders


def test_the_launcher_leaves_the_recorder_its_stop_allowance():
    from exo_ros.bag.stopping import EXIT_BOUND_S, LAUNCHER_SIGINT_S
    from exo_ros.launcher import bundled_configs, load_config

    assert LAUNCHER_SIGINT_S > EXIT_BOUND_S
    for name in bundled_configs():
        assert load_config(name).recorder.sigint_timeout == LAUNCHER_SIGINT_S, name
