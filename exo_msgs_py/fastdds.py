"""The graph's Fast DDS profile (``fastdds_profiles.xml`` beside this module), the one place
it is named.

A reliable Fast DDS writer repairs a sample lost in transport only when its periodic
heartbeat makes the reader ask for it again; the default period is 3 s, and a reliable
reader delivers each writer's samples in order, so one lost lockstep state or command held
the whole graph for up to 3 s under a bad-input flood (issue #17, docs/safety.md). The
profile shortens the writers' heartbeat period; nothing else differs from Fast DDS's
defaults, and the ROS QoS of each endpoint is still set by rmw over it.

Every node's entry point applies :func:`apply_profile_default` before ``rclpy.init``. A
user's own profiles (``FASTDDS_DEFAULT_PROFILES_FILE``, the deprecated
``FASTRTPS_DEFAULT_PROFILES_FILE``, or ``DEFAULT_FASTDDS_PROFILES.xml`` in the working
directory, which Fast DDS loads itself) are kept. No ROS import.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

#: The variable Fast DDS (3.x) reads its default XML profiles file from.
PROFILES_VAR = "FASTDDS_DEFAULT_PROFILES_FILE"
#: Its deprecated predecessor (Fast DDS 2.x, still read by 3.x).
LEGACY_PROFILES_VAR = "FASTRTPS_DEFAULT_PROFILES_FILE"
#: The file Fast DDS loads from the working directory when no variable is set.
CWD_PROFILES_FILE = "DEFAULT_FASTDDS_PROFILES.xml"
#: The graph's profile.
PROFILES_FILE = Path(__file__).with_name("fastdds_profiles.xml")


def heartbeat_period_s(path: Path = PROFILES_FILE) -> float:
    """The default writer profile's ``heartbeat_period`` in the XML file ``path``, s."""
    import xml.etree.ElementTree as ET

    ns = {"d": "http://www.eprosima.com"}
    for w in ET.parse(path).getroot().iterfind("d:profiles/d:data_writer", ns):
        if w.get("is_default_profile") == "true":
            hb = w.find("d:times/d:heartbeat_period", ns)
            if hb is not None:
                sec = int(hb.findtext("d:sec", "0", ns))
                return sec + int(hb.findtext("d:nanosec", "0", ns)) * 1e-9
    raise ValueError(f"{path}: no heartbeat_period in a default data_writer profile")


def apply_profile_default(env: MutableMapping[str, str], cwd: str | None = None) -> bool:
    """Point Fast DDS at the graph's profile unless the user has profiles of their own.

    Parameters
    ----------
    env : mutable mapping
        The environment to edit (``os.environ`` before ``rclpy.init``, or a child's).
    cwd : str, optional
        Working directory Fast DDS will run in (default: the current one).

    Returns
    -------
    bool
        True if the graph's profile was set.
    """
    if env.get(PROFILES_VAR, "").strip() or env.get(LEGACY_PROFILES_VAR, "").strip():
        return False
    if (Path(cwd or os.getcwd()) / CWD_PROFILES_FILE).is_file():
        return False
    env[PROFILES_VAR] = str(PROFILES_FILE)
    return True


__all__ = [
    "apply_profile_default",
    "CWD_PROFILES_FILE",
    "heartbeat_period_s",
    "LEGACY_PROFILES_VAR",
    "PROFILES_FILE",
    "PROFILES_VAR",
]
