"""The layers: exo_sim and exo_tuner have no ROS (no rclpy, no ROS message package, no
exo_ros); exo_sim does not import the layers above it; exo_tuner reads the contract's names
from exo_msgs_py.topics only (pure Python), never the ROS-typed modules.

Checked twice: on the source (every import statement, also those inside functions) and by
importing every module of exo_tuner in a fresh interpreter and listing what got loaded.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: Top-level packages that need ROS 2 (rclpy, its message wheels, our ROS layer).
ROS_PACKAGES = {
    "rclpy", "rcl_interfaces", "std_msgs", "std_srvs", "sensor_msgs", "trajectory_msgs",
    "diagnostic_msgs", "geometry_msgs", "rosgraph_msgs", "builtin_interfaces",
    "lifecycle_msgs", "ament_index_python", "rosidl_runtime_py", "exo_ros",
}  # fmt: skip
#: exo_msgs_py modules without a ROS import (the others build messages or QoS profiles).
PURE_CONTRACT = {"exo_msgs_py", "exo_msgs_py.topics", "exo_msgs_py.network",
                 "exo_msgs_py.fastcdr"}  # fmt: skip


def imports_of(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every import in ``path`` (absolute names; relative ones are
    inside the package and skipped)."""
    out = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.lineno, node.module))
            if node.module == "exo_msgs_py":  # from exo_msgs_py import topics, convert
                out += [(node.lineno, f"exo_msgs_py.{a.name}") for a in node.names]
    return out


def offending_imports(package: str, allowed_contract: set[str]) -> list[str]:
    bad = []
    for path in sorted((ROOT / package).rglob("*.py")):
        for line, mod in imports_of(path):
            top = mod.split(".")[0]
            if top in ROS_PACKAGES or (top == "exo_msgs_py" and mod not in allowed_contract):
                bad.append(f"{path.relative_to(ROOT)}:{line}: {mod}")
    return bad


def test_exo_sim_imports_no_ros_and_no_layer_above() -> None:
    assert offending_imports("exo_sim", allowed_contract=set()) == []
    exo_tuner = [f"{p.relative_to(ROOT)}:{line}: {m}"
                 for p in sorted((ROOT / "exo_sim").rglob("*.py"))
                 for line, m in imports_of(p) if m.split(".")[0] == "exo_tuner"]
    assert exo_tuner == []


def test_exo_tuner_imports_no_ros() -> None:
    assert offending_imports("exo_tuner", allowed_contract=PURE_CONTRACT) == []


def test_the_pure_contract_modules_import_no_ros() -> None:
    bad = [f"{m}: {imp}" for m in sorted(PURE_CONTRACT - {"exo_msgs_py"})
           for _, imp in imports_of(ROOT / (m.replace(".", "/") + ".py"))
           if imp.split(".")[0] in ROS_PACKAGES]
    assert bad == []


_IMPORT_ALL = """
import importlib, pkgutil, sys
import exo_tuner
names = [m.name for m in pkgutil.walk_packages(exo_tuner.__path__, "exo_tuner.")]
for name in names:
    importlib.import_module(name)
loaded = sorted(m for m in sys.modules if m.split(".")[0] in set(sys.argv[1:]))
print(len(names), loaded)
"""


@pytest.mark.timeout(300)
def test_importing_every_exo_tuner_module_loads_no_ros() -> None:
    res = subprocess.run([sys.executable, "-c", _IMPORT_ALL, *sorted(ROS_PACKAGES)],
                         capture_output=True, text=True, timeout=280, cwd=ROOT)
    assert res.returncode == 0, res.stderr[-3000:]
    n, loaded = res.stdout.strip().split(" ", 1)
    assert int(n) > 20  # every subpackage was walked (service, sweep, optimisers)
    assert loaded == "[]"


def test_nothing_imports_the_former_tuning_service() -> None:
    """``exo_ros.tuning_service`` moved to ``exo_tuner.service``: no module imports it."""
    hits = []
    for sub in ("exo_sim", "exo_tuner", "exo_msgs_py", "exo_ros", "tests", "bench", "scripts"):
        for path in sorted((ROOT / sub).rglob("*.py")):
            hits += [f"{path.relative_to(ROOT)}:{line}" for line, m in imports_of(path)
                     if m == "exo_ros.tuning_service"]
            text = path.read_text(encoding="utf-8")
            if "from exo_ros import tuning_service" in text and path != Path(__file__):
                hits.append(str(path.relative_to(ROOT)))
    assert hits == []
    assert not (ROOT / "exo_ros" / "tuning_service.py").exists()
