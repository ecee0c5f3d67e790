"""rosbag2's own rules for reading ``metadata.yaml``, transcribed for the tests.

This is a transcription of what rosbag2 (ros2/rosbag2, branch rolling, checked at commit
25304dd3) does when it reads a bag, so that the tests judge our files by the other side's
rules, not by our reading of the format:

- ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: ``convert<BagMetadata>::decode``,
  ``convert<TopicInformation>::decode``, ``convert<TopicMetadata>::decode(node, topic,
  version)``, ``convert<FileInformation>::decode``, the ``std::chrono`` converters and
  ``convert<std::unordered_map<std::string, std::string>>``;
- ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``convert<rclcpp::QoS>::decode`` (with its
  auto-detection of the integer form of versions < 9), ``convert<rmw_time_t>::decode``,
  ``convert<std::vector<rclcpp::QoS>>::decode`` (``false``, i.e. a bad conversion, unless
  the node is a sequence) and ``to_rclcpp_qos_vector`` (versions 4-8: ``""`` is no profile,
  otherwise the string is loaded as YAML and decoded as a sequence);
- ``rmw/src/qos_string_conversions.c``: the policy names.

yaml-cpp's ``as<T>()`` on a key that is absent throws (``InvalidNode``); on a node of the
wrong kind it throws ``TypedBadConversion``. Each of these is a :class:`Rosbag2DecodeError`
here, naming the key path. Scalars are checked with the Python type PyYAML gives them
(strings must be ``str``, integers ``int`` in the C++ type's range, booleans ``bool``),
which is stricter than yaml-cpp (it would also read the string ``"5"`` as an int); our
files must pass the stricter test.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import yaml

#: rmw_qos_string_conversions: names accepted by the ``*_policy_from_str`` functions, plus
#: ``unknown``, which qos.cpp's version-9 encoder itself writes for an UNKNOWN policy (e.g.
#: the history 3 of rosbag2's own Foxy-era bags).
HISTORY = ("system_default", "keep_last", "keep_all", "unknown")
RELIABILITY = ("system_default", "reliable", "best_effort", "best_available", "unknown")
DURABILITY = ("system_default", "transient_local", "volatile", "best_available", "unknown")
LIVELINESS = ("system_default", "automatic", "manual_by_topic", "best_available", "unknown")
#: RMW_QOS_POLICY_HISTORY_SYSTEM_DEFAULT .. RMW_QOS_POLICY_HISTORY_UNKNOWN (qos.cpp's test
#: for the integer form).
HISTORY_INT_RANGE = (0, 3)

_INT_RANGES = {
    "int": (-(2**31), 2**31 - 1),
    "int32": (-(2**31), 2**31 - 1),
    "uint32": (0, 2**32 - 1),
    "uint64": (0, 2**64 - 1),
}


class Rosbag2DecodeError(ValueError):
    """rosbag2 would fail to read the metadata (a yaml-cpp bad conversion or invalid node)."""


def _at(node: Any, key: str, path: str) -> Any:
    if not isinstance(node, Mapping):
        raise Rosbag2DecodeError(f"{path}: is not a map (cannot read '{key}')")
    if key not in node:
        raise Rosbag2DecodeError(f"{path}.{key}: missing (yaml-cpp InvalidNode)")
    return node[key]


def as_int(value: Any, path: str, ctype: str = "int") -> int:
    """``node.as<ctype>()``."""
    if isinstance(value, bool) or not isinstance(value, int):
        raise Rosbag2DecodeError(f"{path}: {value!r} is not an integer ({ctype})")
    lo, hi = _INT_RANGES[ctype]
    if not lo <= value <= hi:
        raise Rosbag2DecodeError(f"{path}: {value} is out of the range of {ctype}")
    return value


def as_str(value: Any, path: str) -> str:
    """``node.as<std::string>()``."""
    if not isinstance(value, str):
        raise Rosbag2DecodeError(f"{path}: {value!r} is not a string")
    return value


def as_bool(value: Any, path: str) -> bool:
    """``node.as<bool>()``."""
    if not isinstance(value, bool):
        raise Rosbag2DecodeError(f"{path}: {value!r} is not a boolean")
    return value


def as_str_list(value: Any, path: str) -> list[str]:
    """``node.as<std::vector<std::string>>()``."""
    if not isinstance(value, list):
        raise Rosbag2DecodeError(f"{path}: {value!r} is not a sequence")
    return [as_str(v, f"{path}[{i}]") for i, v in enumerate(value)]


def nanoseconds(node: Any, path: str) -> int:
    """``convert<std::chrono::nanoseconds>::decode``: ``{nanoseconds: uint64}``."""
    return as_int(_at(node, "nanoseconds", path), f"{path}.nanoseconds", "uint64")


def time_point(node: Any, path: str) -> int:
    """``convert<time_point>::decode``: ``{nanoseconds_since_epoch: uint64}``."""
    return as_int(_at(node, "nanoseconds_since_epoch", path),
                  f"{path}.nanoseconds_since_epoch", "uint64")


def rmw_time(node: Any, path: str) -> tuple[int, int]:
    """``convert<rmw_time_t>::decode``: ``{sec: uint64, nsec: uint64}``."""
    return (as_int(_at(node, "sec", path), f"{path}.sec", "uint64"),
            as_int(_at(node, "nsec", path), f"{path}.nsec", "uint64"))


def _policy(value: Any, names: tuple[str, ...], path: str) -> str:
    name = as_str(value, path)
    if name not in names:  # a name neither rmw nor rosbag2 writes: a typo of ours
        raise Rosbag2DecodeError(f"{path}: '{name}' is not one of {names}")
    return name


def qos(node: Any, path: str) -> dict[str, Any]:
    """``convert<rclcpp::QoS>::decode``; returns the profile and the form it was written in.

    The form is ``"names"`` (version 9) or ``"integers"`` (versions < 9), detected as
    rosbag2 does: the integer form when ``history`` converts to an int in [0, 3].
    """
    if not isinstance(node, Mapping):
        raise Rosbag2DecodeError(f"{path}: a QoS profile must be a map, got {node!r}")
    history = _at(node, "history", path)
    out: dict[str, Any] = {}
    if (isinstance(history, int) and not isinstance(history, bool)
            and HISTORY_INT_RANGE[0] <= history <= HISTORY_INT_RANGE[1]):
        out["form"] = "integers"
        out["history"] = history
        for key in ("reliability", "durability", "liveliness"):
            out[key] = as_int(_at(node, key, path), f"{path}.{key}")
        keep_last = history == 1
    else:
        out["form"] = "names"
        out["history"] = _policy(history, HISTORY, f"{path}.history")
        out["reliability"] = _policy(_at(node, "reliability", path), RELIABILITY,
                                     f"{path}.reliability")
        out["durability"] = _policy(_at(node, "durability", path), DURABILITY,
                                    f"{path}.durability")
        out["liveliness"] = _policy(_at(node, "liveliness", path), LIVELINESS,
                                    f"{path}.liveliness")
        keep_last = out["history"] == "keep_last"
    if keep_last:  # qos.keep_last(node["depth"].as<int>())
        out["depth"] = as_int(_at(node, "depth", path), f"{path}.depth")
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        out[key] = rmw_time(_at(node, key, path), f"{path}.{key}")
    out["avoid_ros_namespace_conventions"] = as_bool(
        _at(node, "avoid_ros_namespace_conventions", path),
        f"{path}.avoid_ros_namespace_conventions")
    return out


def qos_sequence(node: Any, path: str) -> list[dict[str, Any]]:
    """``decode_for_version<std::vector<rclcpp::QoS>>``: a bad conversion unless a sequence."""
    if not isinstance(node, list):
        raise Rosbag2DecodeError(
            f"{path}: {type(node).__name__} where a sequence of QoS maps is required "
            "(convert<std::vector<rclcpp::QoS>>::decode returns false: bad conversion)")
    return [qos(v, f"{path}[{i}]") for i, v in enumerate(node)]


def qos_string(value: Any, path: str) -> list[dict[str, Any]]:
    """``to_rclcpp_qos_vector(node.as<std::string>(), version)`` of versions 4-8.

    Also what rosbag2's MCAP plugin does with a channel's ``offered_qos_profiles``.
    """
    text = as_str(value, path)
    if not text:
        return []
    try:
        node = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise Rosbag2DecodeError(f"{path}: not YAML ({exc})") from None
    return qos_sequence(node, path)


def topic_metadata(node: Any, version: int, path: str) -> dict[str, Any]:
    """``convert<TopicMetadata>::decode(node, topic, version)``."""
    out = {
        "name": as_str(_at(node, "name", path), f"{path}.name"),
        "type": as_str(_at(node, "type", path), f"{path}.type"),
        "serialization_format": as_str(_at(node, "serialization_format", path),
                                       f"{path}.serialization_format"),
    }
    if version >= 9:
        out["offered_qos_profiles"] = qos_sequence(_at(node, "offered_qos_profiles", path),
                                                   f"{path}.offered_qos_profiles")
    elif version >= 4:
        out["offered_qos_profiles"] = qos_string(_at(node, "offered_qos_profiles", path),
                                                 f"{path}.offered_qos_profiles")
    if version >= 7:
        out["type_description_hash"] = as_str(_at(node, "type_description_hash", path),
                                              f"{path}.type_description_hash")
    return out


def file_information(node: Any, path: str) -> dict[str, Any]:
    """``convert<FileInformation>::decode``."""
    return {
        "path": as_str(_at(node, "path", path), f"{path}.path"),
        "starting_time": time_point(_at(node, "starting_time", path), f"{path}.starting_time"),
        "duration": nanoseconds(_at(node, "duration", path), f"{path}.duration"),
        "message_count": as_int(_at(node, "message_count", path), f"{path}.message_count",
                                "uint64"),
    }


def custom_data(node: Any, path: str) -> dict[str, str]:
    """``convert<std::unordered_map<std::string, std::string>>::decode`` (null: empty)."""
    if node is None:
        return {}
    if not isinstance(node, Mapping):
        raise Rosbag2DecodeError(f"{path}: {node!r} is not a map")
    return {as_str(k, f"{path} key"): as_str(v, f"{path}.{k}") for k, v in node.items()}


def bag_metadata(info: Any, path: str = "rosbag2_bagfile_information") -> dict[str, Any]:
    """``convert<rosbag2_storage::BagMetadata>::decode``: every key it reads, with its type.

    Parameters
    ----------
    info : mapping
        The ``rosbag2_bagfile_information`` node.

    Returns
    -------
    dict
        The decoded fields (``version``, ``topics_with_message_count``, ...).

    Raises
    ------
    Rosbag2DecodeError
        Where rosbag2 would throw.
    """
    version = as_int(_at(info, "version", path), f"{path}.version")
    out: dict[str, Any] = {"version": version}
    out["storage_identifier"] = as_str(_at(info, "storage_identifier", path),
                                       f"{path}.storage_identifier")
    out["duration"] = nanoseconds(_at(info, "duration", path), f"{path}.duration")
    out["starting_time"] = time_point(_at(info, "starting_time", path), f"{path}.starting_time")
    out["message_count"] = as_int(_at(info, "message_count", path), f"{path}.message_count",
                                  "uint64")
    topics = _at(info, "topics_with_message_count", path)
    if not isinstance(topics, list):  # convert<std::vector<TopicInformation>> returns false
        raise Rosbag2DecodeError(f"{path}.topics_with_message_count: not a sequence")
    out["topics_with_message_count"] = []
    for i, t in enumerate(topics):
        tp = f"{path}.topics_with_message_count[{i}]"
        out["topics_with_message_count"].append({
            "topic_metadata": topic_metadata(_at(t, "topic_metadata", tp), version,
                                             f"{tp}.topic_metadata"),
            "message_count": as_int(_at(t, "message_count", tp), f"{tp}.message_count",
                                    "uint64"),
        })
    out["relative_file_paths"] = as_str_list(_at(info, "relative_file_paths", path),
                                             f"{path}.relative_file_paths")
    if version >= 3:
        out["compression_format"] = as_str(_at(info, "compression_format", path),
                                           f"{path}.compression_format")
        out["compression_mode"] = as_str(_at(info, "compression_mode", path),
                                         f"{path}.compression_mode")
    if version >= 5:
        files = _at(info, "files", path)
        if not isinstance(files, list):
            raise Rosbag2DecodeError(f"{path}.files: not a sequence")
        out["files"] = [file_information(f, f"{path}.files[{i}]") for i, f in enumerate(files)]
    if version >= 6:
        out["custom_data"] = custom_data(_at(info, "custom_data", path), f"{path}.custom_data")
    if version >= 8:
        out["ros_distro"] = as_str(_at(info, "ros_distro", path), f"{path}.ros_distro")
    return out


def decode_metadata_text(text: str) -> dict[str, Any]:
    """Load ``metadata.yaml`` text and decode it as rosbag2's ``MetadataIo`` does."""
    doc = yaml.safe_load(text)
    return bag_metadata(_at(doc, "rosbag2_bagfile_information", "metadata.yaml"))
