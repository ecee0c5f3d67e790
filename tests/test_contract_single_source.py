"""Each fact of the contract is written once; every other module imports it.

The facts and their one home:

- the gain names ``("kp", "ki", "kd", "b", "c", "n")``: ``exo_sim.pid.GAIN_NAMES``
  (``exo_msgs_py.topics`` re-exports it by import);
- the joints per robot and of every robot, the robots of the nodes:
  ``exo_msgs_py.topics.ROBOT_JOINTS``, ``ALL_JOINTS``, ``NODE_ROBOTS``;
- the stepping and trajectory modes: ``exo_msgs_py.topics.MODES``, ``TRAJECTORY_MODES``;
- the rate bound 20 kHz: ``exo_msgs_py.topics.RATE_HZ_MAX``;
- the discovery variable ``ROS_AUTOMATIC_DISCOVERY_RANGE``: ``exo_msgs_py.network``.

Above the contract (exo_tuner, exo_ros, the tools) every fact is checked; in exo_sim, the
layer below the contract that cannot import it, only the gain names, the rate bound and the
discovery variable are (its plants and references name their own joints, and its CLI lists
its own robots).

The code (not the tests, which check our values against their own spelling of the outside
rules; not docstrings and comments, which may quote a fact) is read with ``ast``, so a copy
is found however it is formatted. Each finding names the file and the line.
"""

from __future__ import annotations

import ast
from collections.abc import Iterator
from pathlib import Path

from exo_msgs_py import network, topics
from exo_sim import pid

ROOT = Path(__file__).resolve().parents[1]
#: The code scanned: the packages, the tools, and the test helpers (not the test modules).
SCANNED = ("exo_sim", "exo_tuner", "exo_msgs_py", "exo_ros", "scripts", "bench")
#: Where the joints, robots and modes are not checked (below the contract).
MODEL_LAYER = ("exo_sim/",)
HELPERS = ("tests/conftest.py", "tests/graph_helpers.py")

#: Sequences of names that are a fact of the contract -> the one file allowed to spell them.
GAINS: dict[tuple[str, ...], str] = {tuple(pid.GAIN_NAMES): "exo_sim/pid.py"}
SEQUENCES: dict[tuple[str, ...], str] = {
    **GAINS,
    tuple(topics.ALL_JOINTS): "exo_msgs_py/topics.py",
    tuple(topics.MODES): "exo_msgs_py/topics.py",
    tuple(topics.TRAJECTORY_MODES): "exo_msgs_py/topics.py",
    tuple(topics.NODE_ROBOTS): "exo_msgs_py/topics.py",
    **{tuple(js): "exo_msgs_py/topics.py" for r, js in topics.ROBOT_JOINTS.items()
       if len(js) > 2},  # ("j1", "j2") is too short to tell a copy from a use
}


def code_files() -> list[Path]:
    files = [p for sub in SCANNED for p in sorted((ROOT / sub).rglob("*.py"))]
    return files + [ROOT / h for h in HELPERS]


def _docstrings(tree: ast.AST) -> set[int]:
    """ids of the docstring constants of ``tree`` (module, classes, functions)."""
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                out.add(id(body[0].value))
    return out


def _strings(node: ast.AST) -> tuple[str, ...] | None:
    """The string elements of a tuple/list/set literal, or None if any is not a string."""
    if not isinstance(node, (ast.Tuple, ast.List, ast.Set)):
        return None
    out = []
    for e in node.elts:
        if not (isinstance(e, ast.Constant) and isinstance(e.value, str)):
            return None
        out.append(e.value)
    return tuple(out)


def _is_rate_bound(value: object) -> bool:
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and float(value) == topics.RATE_HZ_MAX)


def findings(path: Path) -> Iterator[str]:
    rel = path.relative_to(ROOT).as_posix()
    source = path.read_text(encoding="utf-8")
    tree = ast.parse(source, rel)
    docs = _docstrings(tree)
    lines = source.splitlines()
    facts = GAINS if rel.startswith(MODEL_LAYER) else SEQUENCES
    for node in ast.walk(tree):
        seq = _strings(node)
        if seq is not None and seq in facts and rel != facts[seq]:
            yield f"{rel}:{node.lineno}: {seq} (import it from {facts[seq]})"
        if rel != "exo_msgs_py/topics.py":
            if isinstance(node, ast.Constant) and _is_rate_bound(node.value):
                line = lines[node.lineno - 1].lower()
                if any(w in line for w in ("rate_hz", "rate-hz", "max_rate")):
                    yield f"{rel}:{node.lineno}: {node.value!r} as a rate bound " \
                          "(topics.RATE_HZ_MAX)"
            if (isinstance(node, ast.Constant) and isinstance(node.value, str)
                    and id(node) not in docs and f"{topics.RATE_HZ_MAX:g}]" in node.value):
                yield f"{rel}:{node.lineno}: the range text {node.value!r} " \
                      "(format topics.RATE_HZ_MAX)"
        if rel != "exo_msgs_py/network.py":
            var = network.DISCOVERY_RANGE_VAR
            if isinstance(node, ast.Constant) and node.value == var:
                yield f"{rel}:{node.lineno}: {var!r} (network.DISCOVERY_RANGE_VAR, " \
                      "apply_discovery_default or force_localhost)"
            if isinstance(node, ast.keyword) and node.arg == var:
                yield f"{rel}:{node.lineno}: {var}= (network.force_localhost)"


def test_the_scan_finds_copies() -> None:
    """The scanner itself: every kind of copy in a sample is reported, a use is not."""
    sample = ROOT / "tests" / "fixtures" / "_contract_copies_sample.py"
    sample.write_text(
        'G = ("kp", "ki", "kd", "b", "c", "n")\n'
        'M = ["lockstep", "realtime"]\n'
        'J = ("lle", "rax1", "rax1_linear")\n'
        'MAX_RATE_HZ = 20000.0\n'
        'E = "rate is outside (0, 20000]"\n'
        'import os\nos.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"\n'
        'dict(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")\n'
        'def f():\n    """Range (0, 20000]; ROS_AUTOMATIC_DISCOVERY_RANGE."""\n'
        'queue = 20000\n'
        'ok = rate >= 20000  # a publication rate, not the bound\n'
        'J2 = ("j1", "j2")\n'
    )
    try:
        found = list(findings(sample))
    finally:
        sample.unlink()
    assert [f.split(":")[1] for f in found] == ["1", "2", "3", "4", "5", "7", "8"], found


def test_each_contract_fact_is_defined_once() -> None:
    assert topics.GAIN_NAMES is pid.GAIN_NAMES  # re-exported, not copied
    stray = [f for path in code_files() for f in findings(path)]
    assert stray == [], "copies of contract facts:\n" + "\n".join(stray)
