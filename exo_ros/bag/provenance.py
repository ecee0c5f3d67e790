"""Which version and commit of the project wrote a bag.

:func:`provenance` gives ``{"exo_stack_version": ..., "exo_stack_commit": ...}``; the bag
writer puts both in ``metadata.yaml``'s ``custom_data`` and in the MCAP metadata record
``exo_stack`` of every file.

- The version is the installed distribution's (``exo-stack``, from pyproject.toml).
- The commit is, in this order: that of the git work tree the package is imported from
  (a source checkout or an editable install), with ``-dirty`` appended when tracked files
  differ from it; the commit recorded at build time in ``exo_ros/_build_commit.txt``
  (setup.py writes it when a wheel is built from a git checkout); else ``unknown``.
"""

from __future__ import annotations

import subprocess
from functools import cache
from importlib import metadata
from pathlib import Path

DISTRIBUTION = "exo-stack"
PROVENANCE_RECORD = "exo_stack"
UNKNOWN = "unknown"
BUILD_COMMIT_FILE = Path(__file__).resolve().parents[1] / "_build_commit.txt"
_SOURCE_ROOT = Path(__file__).resolve().parents[2]


def project_version() -> str:
    """The installed version of the project, or ``unknown`` when it is not installed."""
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return UNKNOWN


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", "-C", str(_SOURCE_ROOT), *args], capture_output=True,
                             text=True, timeout=5.0, check=False)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _source_commit() -> str | None:
    """The commit of the work tree this package is imported from, if it is one."""
    if not (_SOURCE_ROOT / "pyproject.toml").is_file():
        return None
    top = _git("rev-parse", "--show-toplevel")
    if top is None or Path(top).resolve() != _SOURCE_ROOT:
        return None
    head = _git("rev-parse", "HEAD")
    if not head:
        return None
    dirty = _git("status", "--porcelain", "--untracked-files=no")
    return f"{head}-dirty" if dirty else head


def project_commit() -> str:
    """The git commit of the code that runs (see the module docstring)."""
    commit = _source_commit()
    if commit:
        return commit
    try:
        text = BUILD_COMMIT_FILE.read_text(encoding="utf-8").strip()
    except OSError:
        text = ""
    return text or UNKNOWN


@cache
def provenance() -> dict[str, str]:
    """``{"exo_stack_version": ..., "exo_stack_commit": ...}`` (computed once per process)."""
    return {"exo_stack_version": project_version(), "exo_stack_commit": project_commit()}


__all__ = ["PROVENANCE_RECORD", "project_commit", "project_version", "provenance"]
