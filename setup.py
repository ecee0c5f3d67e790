"""Build hook: make editable installs (``pip install -e .``) install the data files too.

All metadata lives in pyproject.toml. This file only exists because setuptools'
``editable_wheel`` skips ``[tool.setuptools.data-files]`` (it asks the distribution for
``has_data``, which does not exist, instead of ``has_data_files``), so an editable install
would lack the ``ros2 run`` layout: ``<prefix>/lib/exo_ros/<node>``, the ament index marker
and ``<prefix>/share/exo_ros/``. tests/test_ros2run_layout.py checks the installed layout.

It also records the git commit a (non-editable) wheel is built from in
``exo_ros/_build_commit.txt``, which :mod:`exo_ros.bag.provenance` reports in every bag.
"""

import subprocess
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py
from setuptools.command.editable_wheel import editable_wheel


class BuildPyWithCommit(build_py):
    """``build_py`` that writes the source checkout's git commit into the built package."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return  # an editable install asks git at run time
        src = Path(__file__).resolve().parent
        try:
            out = subprocess.run(["git", "-C", str(src), "rev-parse", "HEAD"],
                                 capture_output=True, text=True, timeout=10, check=False)
        except (OSError, subprocess.SubprocessError):
            return
        commit = out.stdout.strip()
        if out.returncode != 0 or not commit:
            return
        dirty = subprocess.run(["git", "-C", str(src), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               timeout=10, check=False).stdout.strip()
        target = Path(self.build_lib) / "exo_ros" / "_build_commit.txt"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_text(commit + ("-dirty" if dirty else "") + "\n", encoding="utf-8")


class EditableWheelWithData(editable_wheel):
    """``editable_wheel`` that also runs ``install_data`` into the wheel's ``.data/data``."""

    def _run_install(self, category: str) -> None:
        if category == "data":
            if self.distribution.has_data_files():
                self.run_command("install_data")
            return
        super()._run_install(category)


setup(cmdclass={"editable_wheel": EditableWheelWithData, "build_py": BuildPyWithCommit})
