"""The ``ros2 run exo_ros <name>`` layout of an installed exo-stack.

``ros2 run`` (ros2cli: ``ros2pkg.api.get_prefix_path`` and ``ros2run.api``) finds a package
with ``ament_index_python.get_package_prefix`` (the marker
``<prefix>/share/ament_index/resource_index/packages/<pkg>`` on ``AMENT_PREFIX_PATH``), walks
``<prefix>/lib/<pkg>`` for executable files (skipping dot directories) and runs the one whose
basename is the requested name, with the remaining arguments. :func:`ros2run_resolve` does
exactly that here (ros2cli itself is not installable from PyPI), and the tests run every
executable found that way, in this venv (``pip install -e``) and in a fresh non-editable
``pip install --prefix``.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import uuid
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from pathlib import Path

import pytest

PACKAGE = "exo_ros"
EXECUTABLES = ("plant_sim", "pid_controller", "trajectory", "tuner", "recorder", "control_host")
REPO = Path(__file__).resolve().parents[1]


# --- ros2run's resolution ---------------------------------------------------------------------
def ros2run_executables(package: str) -> list[str]:
    """Every executable of ``package``, found as ``ros2 pkg executables`` does.

    Raises
    ------
    ament_index_python.PackageNotFoundError
        If ``package`` is not in the ament index of ``AMENT_PREFIX_PATH``.
    """
    from ament_index_python import get_package_prefix

    base = os.path.join(get_package_prefix(package), "lib", package)
    found: list[str] = []
    for dirpath, dirnames, filenames in os.walk(base):
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for filename in sorted(filenames):
            path = os.path.join(dirpath, filename)
            if os.access(path, os.X_OK):
                found.append(path)
    return found


def ros2run_resolve(package: str, executable: str) -> str:
    """The path ``ros2 run <package> <executable>`` would run (exact basename, unique)."""
    matches = [p for p in ros2run_executables(package) if os.path.basename(p) == executable]
    assert matches, f"ros2 run would say: No executable found ({package} {executable})"
    assert len(matches) == 1, f"ros2 run would say: Multiple executables found: {matches}"
    return matches[0]


# --- this venv (editable install) ---------------------------------------------------------------
def test_package_is_in_the_ament_index() -> None:
    from ament_index_python import get_package_prefix, get_package_share_directory

    assert sys.prefix in os.environ["AMENT_PREFIX_PATH"].split(os.pathsep)  # tests/conftest.py
    prefix = Path(get_package_prefix(PACKAGE))
    assert prefix.resolve() == Path(sys.prefix).resolve()
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE
    assert marker.is_file()
    share = Path(get_package_share_directory(PACKAGE))
    root = ET.parse(share / "package.xml").getroot()
    assert root.get("format") == "3"
    assert root.findtext("name") == PACKAGE
    assert root.find("export/build_type").text == "ament_python"
    assert "rclpy" in {e.text for e in root.findall("exec_depend")}


def test_share_holds_launch_and_config_files() -> None:
    """share/exo_ros/{launch,config} equal the source files (reinstall if this fails)."""
    from ament_index_python import get_package_share_directory

    share = Path(get_package_share_directory(PACKAGE))
    for sub, pattern in (("launch", "*.launch.py"), ("config", "*.yaml")):
        sources = sorted((REPO / "exo_ros" / sub).glob(pattern))
        assert sources, f"no {pattern} in exo_ros/{sub}"
        installed = sorted((share / sub).glob(pattern))
        assert [p.name for p in installed] == [p.name for p in sources], (
            f"share/exo_ros/{sub} is stale: run `make venv` (or pip install -e '.[test]')"
        )
        for src, dst in zip(sources, installed, strict=True):
            assert dst.read_bytes() == src.read_bytes(), f"{dst} is stale: run `make venv`"


def test_ros2run_finds_exactly_the_node_executables() -> None:
    found = ros2run_executables(PACKAGE)
    assert sorted(os.path.basename(p) for p in found) == sorted(EXECUTABLES)
    for name in EXECUTABLES:
        path = Path(ros2run_resolve(PACKAGE, name))
        assert path.parent == Path(sys.prefix) / "lib" / PACKAGE
        assert path.read_text().startswith("#!/bin/sh")


@pytest.mark.parametrize("name", EXECUTABLES)
def test_console_script_on_path_is_what_the_wrapper_execs(name: str) -> None:
    on_path = shutil.which(name, path=os.environ["PATH"])
    assert on_path is not None, f"{name} is not on PATH"
    assert Path(on_path).resolve() == (Path(sys.prefix) / "bin" / name).resolve()
    wrapper = Path(ros2run_resolve(PACKAGE, name))
    target = (wrapper.parent / ".." / ".." / "bin" / name).resolve()
    assert target == Path(on_path).resolve()
    assert f'"$here/../../bin/{name}"' in wrapper.read_text()


@pytest.fixture(scope="module")
def graph_probe() -> Iterator[object]:
    """An rclpy node, on its own context, in the test session's isolated domain."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    ctx = Context()
    rclpy.init(context=ctx)
    node = Node(f"ros2run_probe_{uuid.uuid4().hex[:8]}", context=ctx)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=ctx)


def _node_names(node) -> set[str]:
    return {name for name, _ns in node.get_node_names_and_namespaces()}


NODE_ARGS = {
    "pid_controller": ["-p", "joint:=left_hip"],
    "trajectory": ["-p", "robot:=lle"],
}


def _stop(proc: subprocess.Popen) -> int:
    """SIGINT, then SIGTERM, then SIGKILL (each after a few seconds); return the exit code."""
    for sig, wait in ((signal.SIGINT, 5.0), (signal.SIGTERM, 3.0), (signal.SIGKILL, 5.0)):
        if proc.poll() is not None:
            break
        proc.send_signal(sig)
        try:
            proc.wait(timeout=wait)
        except subprocess.TimeoutExpired:
            continue
    return proc.wait()


@pytest.mark.timeout(180)
@pytest.mark.parametrize("name", EXECUTABLES)
def test_ros2run_executable_starts_the_node(name: str, graph_probe, tmp_path: Path) -> None:
    """Run what ``ros2 run exo_ros <name> --ros-args -r __node:=<unique>`` runs; see the node."""
    path = ros2run_resolve(PACKAGE, name)
    node_name = f"{name}_{uuid.uuid4().hex[:8]}"
    args = ["--ros-args", "-r", f"__node:={node_name}", *NODE_ARGS.get(name, [])]
    if name == "recorder":
        args += ["-p", f"output_dir:={tmp_path}"]
    log = tmp_path / "node.log"
    with open(log, "wb") as out:
        proc = subprocess.Popen(
            [path, *args], stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path,
            start_new_session=True,
        )  # fmt: skip
        try:
            deadline = time.monotonic() + 120.0
            seen = False
            while time.monotonic() < deadline and proc.poll() is None:
                if node_name in _node_names(graph_probe):
                    seen = True
                    break
                time.sleep(0.2)
            assert seen, (
                f"node {node_name} never appeared (exit code {proc.poll()}); log:\n"
                + log.read_text(errors="replace")[-3000:]
            )
        finally:
            _stop(proc)
            try:
                os.killpg(proc.pid, signal.SIGKILL)  # anything the node left in its group
            except ProcessLookupError:
                pass


# --- a non-editable install into a fresh prefix --------------------------------------------------
@pytest.fixture(scope="module")
def fresh_prefix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``pip install --no-deps --ignore-installed --prefix <tmp>`` of a copy of the work tree.

    The copy holds the files git tracks or would track (not ignored), as ``pip install .``
    from a clean checkout of this tree would see them.

    ``--ignore-installed`` matters: without it pip uninstalls the exo-stack of the running
    venv before installing into the other prefix.
    """
    root = tmp_path_factory.mktemp("noneditable")
    src, prefix = root / "src", root / "prefix"
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for rel in filter(None, (f.decode() for f in files)):
        if not (REPO / rel).is_file():
            continue
        dst = src / rel
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / rel, dst)
    res = subprocess.run(
        [sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed",
         "--prefix", str(prefix), str(src)],
        capture_output=True, text=True, timeout=600, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    assert (Path(sys.prefix) / "lib" / PACKAGE / "plant_sim").exists(), "venv install removed"
    return prefix


@pytest.mark.timeout(900)
def test_noneditable_install_has_the_layout(fresh_prefix: Path) -> None:
    site = fresh_prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(fresh_prefix)  # only the fresh prefix
    env["PYTHONPATH"] = str(site / "site-packages")
    code = (
        "import os, sys\n"
        f"sys.path.insert(0, {str(Path(__file__).parent)!r})\n"
        "from test_ros2run_layout import ros2run_executables\n"
        "from ament_index_python import get_package_prefix, get_package_share_directory\n"
        "print(get_package_prefix('exo_ros'))\n"
        "print(get_package_share_directory('exo_ros'))\n"
        "print(' '.join(sorted(os.path.basename(p) for p in ros2run_executables('exo_ros'))))\n"
    )
    res = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False
    )
    assert res.returncode == 0, res.stderr
    prefix, share, names = res.stdout.splitlines()
    assert Path(prefix) == fresh_prefix
    assert Path(share) == fresh_prefix / "share" / "exo_ros"
    assert names.split() == sorted(EXECUTABLES)
    assert (fresh_prefix / "share" / "exo_ros" / "package.xml").is_file()
    assert (fresh_prefix / "share" / "exo_ros" / "launch" / "exo_graph.launch.py").is_file()
    assert {p.stem for p in (fresh_prefix / "share" / "exo_ros" / "config").glob("*.yaml")} >= {
        "lle_gait", "rax1_rotation", "rax1_abduction", "rax1_flexion", "lle_abbo_gains",
    }  # fmt: skip
    for robot in ("lle", "rax1"):  # for `ros2 run robot_state_publisher ...` (issue 15)
        urdf = fresh_prefix / "share" / "exo_ros" / "urdf" / f"{robot}.urdf"
        assert urdf.read_bytes() == (REPO / "exo_ros" / "urdf" / f"{robot}.urdf").read_bytes()
    for name in EXECUTABLES:
        wrapper = fresh_prefix / "lib" / "exo_ros" / name
        assert os.access(wrapper, os.X_OK)
        assert os.access(fresh_prefix / "bin" / name, os.X_OK)


@pytest.mark.timeout(900)
def test_noneditable_wrapper_runs_its_own_prefix(fresh_prefix: Path, tmp_path: Path) -> None:
    """The wrapper execs <its prefix>/bin/<name>, from any working directory."""
    site = fresh_prefix / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}"
    env = dict(os.environ)
    env["AMENT_PREFIX_PATH"] = str(fresh_prefix)
    env["PYTHONPATH"] = str(site / "site-packages")
    res = subprocess.run(
        [str(fresh_prefix / "lib" / "exo_ros" / "plant_sim"), "--help"],
        env=env, cwd="/", capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "plant_sim" in res.stdout and "--executor" in res.stdout
    res = subprocess.run(
        [sys.executable, "-c", "import exo_ros; print(exo_ros.__file__)"],
        env=env, cwd="/", capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert Path(res.stdout.strip()).is_relative_to(site)
    # a wrapper whose console script is missing says so and exits 127
    lone = tmp_path / "lib" / "exo_ros"
    lone.mkdir(parents=True)
    shutil.copy2(fresh_prefix / "lib" / "exo_ros" / "plant_sim", lone / "plant_sim")
    res = subprocess.run([str(lone / "plant_sim")], capture_output=True, text=True, check=False)
    assert res.returncode == 127
    assert "console script" in res.stderr and "bin/plant_sim" in res.stderr
