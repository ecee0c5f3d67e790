"""Build hook: make editable installs (``pip install -e .``) install the data files too.

All metadata lives in pyproject.toml. This file only exists because setuptools'
``editable_wheel`` skips ``[tool.setuptools.data-files]`` (it asks the distribution for
``has_data``, which does not exist, instead of ``has_data_files``), so an editable install
would lack the ``ros2 run`` layout: ``<prefix>/lib/exo_ros/<node>``, the ament index marker
and ``<prefix>/share/exo_ros/``. tests/test_ros2run_layout.py checks the installed layout.
"""

from setuptools import setup
from setuptools.command.editable_wheel import editable_wheel


class EditableWheelWithData(editable_wheel):
    """``editable_wheel`` that also runs ``install_data`` into the wheel's ``.data/data``."""

    def _run_install(self, category: str) -> None:
        if category == "data":
            if self.distribution.has_data_files():
                self.run_command("install_data")
            return
        super()._run_install(category)


setup(cmdclass={"editable_wheel": EditableWheelWithData})
