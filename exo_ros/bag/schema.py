"""ros2msg schema text with full dependency text, built from installed ``.msg`` files.

rosbag2's MCAP storage plugin stores, for each message type, the ``.msg`` text of the type
followed by the text of every type it depends on (recursively), each one introduced by a
line of 80 ``=`` characters and a ``MSG: pkg/Type`` line. This module builds the same text
from the ``.msg`` files found through the ament index (``AMENT_PREFIX_PATH``), falling back
to ``<sys.prefix>/share`` where the index is not set.
"""

from __future__ import annotations

import os
import re
import sys
from functools import cache
from pathlib import Path

SEPARATOR = "=" * 80
SCHEMA_ENCODING = "ros2msg"

PRIMITIVES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16", "uint16",
        "int32", "uint32", "int64", "uint64", "string", "wstring",
    }
)
_BOUND = re.compile(r"<=\d+$")
_ARRAY = re.compile(r"\[[^\]]*\]$")


class SchemaError(LookupError):
    """A message type or its ``.msg`` file cannot be found or parsed."""


def split_type(type_name: str) -> tuple[str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into ``(pkg, Type)``.

    Parameters
    ----------
    type_name : str
        ROS 2 type name, e.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    tuple of str
        Package and message name.
    """
    parts = type_name.strip("/").split("/")
    if len(parts) == 3 and parts[1] == "msg":
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise SchemaError(f"'{type_name}' is not a message type name of the form pkg/msg/Type")


def _share_dirs() -> list[Path]:
    prefixes = [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(sys.prefix)
    out: list[Path] = []
    for p in prefixes:
        d = Path(p) / "share"
        if d.is_dir() and d not in out:
            out.append(d)
    return out


@cache
def find_msg_file(pkg: str, name: str) -> Path:
    """Locate the installed ``.msg`` file of ``pkg/msg/name``.

    Parameters
    ----------
    pkg, name : str
        Package and message name.

    Returns
    -------
    pathlib.Path
        Path of the ``.msg`` file.

    Raises
    ------
    SchemaError
        If no installed package provides the file.
    """
    try:  # the ament index is authoritative where it is available
        from ament_index_python.packages import get_package_share_directory

        candidate = Path(get_package_share_directory(pkg)) / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    except Exception:  # noqa: BLE001 - package not in the index: fall back to share dirs
        pass
    for share in _share_dirs():
        candidate = share / pkg / "msg" / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise SchemaError(f"no installed .msg file for {pkg}/msg/{name} (is AMENT_PREFIX_PATH set?)")


def field_types(text: str, pkg: str) -> list[str]:
    """Return the complex (non-primitive) field types referenced by ``.msg`` text.

    Parameters
    ----------
    text : str
        ``.msg`` file text.
    pkg : str
        Package of the message, used for types given without a package.

    Returns
    -------
    list of str
        Referenced types as ``pkg/Type``, in order of first use, without duplicates.
    """
    deps: list[str] = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        ftype = line.split()[0]  # constants ("TYPE NAME=value") are primitive: skipped below
        ftype = _ARRAY.sub("", ftype)
        ftype = _BOUND.sub("", ftype)
        if ftype in PRIMITIVES:
            continue
        if ftype == "Header":
            ftype = "std_msgs/Header"
        elif "/" not in ftype:
            ftype = f"{pkg}/{ftype}"
        else:
            ftype = "/".join(split_type(ftype))
        if ftype not in deps:
            deps.append(ftype)
    return deps


@cache
def msg_text(pkg: str, name: str) -> str:
    """Return the text of an installed ``.msg`` file (cached)."""
    return find_msg_file(pkg, name).read_text(encoding="utf-8")


@cache
def schema_text(type_name: str) -> str:
    """Build the ros2msg schema text of a type, with full dependency text.

    Parameters
    ----------
    type_name : str
        ROS 2 type name, e.g. ``sensor_msgs/msg/JointState``.

    Returns
    -------
    str
        The type's ``.msg`` text, then for each dependency (depth first, each once)
        a separator line of 80 ``=``, ``MSG: pkg/Type`` and its text.

    Raises
    ------
    SchemaError
        If the type or one of its dependencies is not installed.
    """
    pkg, name = split_type(type_name)
    root = msg_text(pkg, name)
    parts = [root.rstrip("\n")]
    seen: set[str] = {f"{pkg}/{name}"}
    stack = list(reversed(field_types(root, pkg)))
    while stack:
        dep = stack.pop()
        if dep in seen:
            continue
        seen.add(dep)
        dpkg, dname = split_type(dep)
        text = msg_text(dpkg, dname)
        parts.append(f"{SEPARATOR}\nMSG: {dep}\n{text.rstrip(chr(10))}")
        stack.extend(reversed([d for d in field_types(text, dpkg) if d not in seen]))
    return "\n".join(parts) + "\n"


def schema_name(type_name: str) -> str:
    """Return the MCAP schema name rosbag2 uses (``pkg/msg/Type``)."""
    pkg, name = split_type(type_name)
    return f"{pkg}/msg/{name}"
