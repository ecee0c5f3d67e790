"""Network isolation: localhost-only DDS discovery by default (the one place it is spelled).

Every process that starts ROS participants (the nodes, the launcher, the demo, the tests and
benchmarks) applies :func:`apply_discovery_default` or reads :data:`DISCOVERY_RANGE_VAR`
from here. No ROS import: it only edits an environment mapping.
"""

from __future__ import annotations

from collections.abc import MutableMapping

#: The ROS 2 (Iron and later) discovery range variable: LOCALHOST, SUBNET, OFF, SYSTEM_DEFAULT.
DISCOVERY_RANGE_VAR = "ROS_AUTOMATIC_DISCOVERY_RANGE"
#: The deprecated predecessor of :data:`DISCOVERY_RANGE_VAR` (``1`` = localhost only).
LOCALHOST_ONLY_VAR = "ROS_LOCALHOST_ONLY"
#: Peers discovered in addition to the range (``;``-separated addresses).
STATIC_PEERS_VAR = "ROS_STATIC_PEERS"


def apply_discovery_default(env: MutableMapping[str, str]) -> bool:
    """Make DDS discovery localhost-only unless the user chose a range.

    Sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` in ``env`` (e.g. ``os.environ``, before
    ``rclpy.init``) when neither it nor the deprecated ``ROS_LOCALHOST_ONLY`` is set, so that
    another machine on the network does not discover (and cannot command) the joints by
    default. An explicit ``SUBNET``, ``OFF`` or ``SYSTEM_DEFAULT`` is kept; ``ROS_STATIC_PEERS``
    still works with ``LOCALHOST`` (see docs/safety.md).

    Returns
    -------
    bool
        True if the default was applied.
    """
    if env.get(DISCOVERY_RANGE_VAR, "").strip() or env.get(LOCALHOST_ONLY_VAR, "").strip():
        return False
    env[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    return True


def force_localhost(env: MutableMapping[str, str]) -> None:
    """Make discovery localhost-only whatever the user set (test and benchmark isolation).

    Sets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and removes ``ROS_STATIC_PEERS`` and the
    deprecated ``ROS_LOCALHOST_ONLY`` (which conflicts with the range) from ``env``.
    """
    env[DISCOVERY_RANGE_VAR] = "LOCALHOST"
    env.pop(STATIC_PEERS_VAR, None)
    env.pop(LOCALHOST_ONLY_VAR, None)
