"""rosbag2-compatible MCAP bag writer (no ROS needed).

A bag is a directory holding ``metadata.yaml`` and one or more ``<name>_<i>.mcap`` files,
as written by rosbag2's MCAP storage plugin:

- profile ``ros2``; schemas ``pkg/msg/Type`` in ``ros2msg`` encoding with the full
  dependency text (:mod:`exo_ros.bag.schema`); messages in ``cdr``;
- channel metadata ``offered_qos_profiles`` (rosbag2's YAML string, as its MCAP plugin writes
  it) and ``topic_type_hash``; in ``metadata.yaml`` (version 9) ``offered_qos_profiles`` is a
  YAML sequence of QoS maps with policy names (rosbag2_storage ``yaml.hpp`` / ``qos.cpp``:
  version 9 decodes a sequence, versions 4-8 one string);
- zstd-compressed chunks, message indexes, summary with statistics and summary offsets;
- an MCAP metadata record ``rosbag2`` holding the bag's metadata (``serialized_metadata``,
  the ``rosbag2_bagfile_information`` node, as rosbag2's MCAP plugin writes and reads it);
- the project version and git commit that wrote the bag (:mod:`exo_ros.bag.provenance`) in
  ``metadata.yaml``'s ``custom_data`` and in an MCAP metadata record ``exo_stack``.

Every byte goes straight to the operating system (no user-space buffering) as soon as a
chunk is closed, so after a SIGKILL every closed chunk is on disk. A chunk is closed when
it reaches ``chunk_size`` bytes or has been open for ``chunk_interval`` seconds, whichever
comes first; that bounds what a SIGKILL can lose.
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.writer import CompressionType, Writer

from exo_ros.bag.provenance import PROVENANCE_RECORD, provenance
from exo_ros.bag.schema import SCHEMA_ENCODING, SchemaError, schema_name, schema_text

METADATA_VERSION = 9
ROS_DISTRO = "kilted"
LIBRARY = "exo_ros.bag (mcap python)"
METADATA_FILE = "metadata.yaml"
DURATION_INFINITE_NS = 9223372036854775807

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
               5: "best_available"}


def library_string() -> str:
    """The MCAP header's ``library``: this writer, with the project's version and commit.

    The header is the first record of a file, so the provenance survives a SIGKILL.
    """
    p = provenance()
    return f"{LIBRARY}; exo-stack {p['exo_stack_version']} ({p['exo_stack_commit']})"


class BagWriteError(OSError):
    """The bag cannot be written (directory exists, disk error ...)."""


class _DirectStream:
    """Unbuffered file stream: every ``write`` reaches the OS immediately."""

    def __init__(self, path: Path) -> None:
        self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self._pos = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        while view:
            n = os.write(self._fd, view)
            view = view[n:]
            self._pos += n
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        """Nothing is buffered; kept for the stream interface."""

    def close(self) -> None:
        os.close(self._fd)


def _duration(ns: int) -> dict[str, int]:
    ns = int(ns)
    if ns >= DURATION_INFINITE_NS or ns < 0:
        return {"sec": 9223372036, "nsec": 854775807}
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def qos_profile_dict(qos: Any) -> dict[str, Any]:
    """Convert an rclpy ``QoSProfile`` (or a dict of its fields) to rosbag2's v9 mapping.

    Parameters
    ----------
    qos : rclpy.qos.QoSProfile or Mapping
        The offered profile. Policies may be enums, ints or rosbag2's names; durations
        rclpy ``Duration`` objects, integer nanoseconds or ``{sec, nsec}`` maps.

    Returns
    -------
    dict
        Keys ``history, depth, reliability, durability, deadline, lifespan, liveliness,
        liveliness_lease_duration, avoid_ros_namespace_conventions`` in rosbag2's order.
    """

    def get(name: str) -> Any:
        return qos[name] if isinstance(qos, Mapping) else getattr(qos, name)

    def policy(name: str, table: dict[int, str]) -> str:
        value = get(name)
        if isinstance(value, str):
            return value
        return table.get(int(value), "unknown")

    def dur(name: str) -> dict[str, int]:
        value = get(name)
        if isinstance(value, Mapping):  # already rosbag2's {sec, nsec}
            return {"sec": int(value["sec"]), "nsec": int(value["nsec"])}
        return _duration(value if isinstance(value, int) else value.nanoseconds)

    return {
        "history": policy("history", _HISTORY),
        "depth": int(get("depth")),
        "reliability": policy("reliability", _RELIABILITY),
        "durability": policy("durability", _DURABILITY),
        "deadline": dur("deadline"),
        "lifespan": dur("lifespan"),
        "liveliness": policy("liveliness", _LIVELINESS),
        "liveliness_lease_duration": dur("liveliness_lease_duration"),
        "avoid_ros_namespace_conventions": bool(get("avoid_ros_namespace_conventions")),
    }


def qos_profiles_yaml(profiles: Iterable[Any]) -> str:
    """Serialise offered QoS profiles as rosbag2 does (a YAML list in one string).

    Parameters
    ----------
    profiles : iterable
        rclpy ``QoSProfile`` objects or mappings accepted by :func:`qos_profile_dict`.

    Returns
    -------
    str
        YAML text without a trailing newline; ``""`` for no profiles.
    """
    items = [qos_profile_dict(p) for p in profiles]
    if not items:
        return ""
    return yaml.safe_dump(items, sort_keys=False, default_flow_style=False).rstrip("\n")


def _policy_name(value: Any, table: dict[int, str], field: str) -> str:
    """A policy as rosbag2 v9 names it; integers are the rmw enum values of versions < 9."""
    if isinstance(value, str):
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"offered_qos_profiles: {field} = {value!r} is not a policy")
    return table.get(value, "unknown")


def qos_profiles_list(text: str) -> list[dict[str, Any]]:
    """Turn a channel's ``offered_qos_profiles`` string into the version-9 sequence.

    Parameters
    ----------
    text : str
        rosbag2's YAML string (the MCAP channel metadata): a list of QoS maps, with policy
        names (version 9) or the rmw enum integers (versions 4-8); ``""`` for none.

    Returns
    -------
    list of dict
        The QoS maps of :func:`qos_profile_dict`, policies as names (what ``metadata.yaml``
        version 9 holds under ``offered_qos_profiles``).

    Raises
    ------
    ValueError
        If the text is not a YAML list of QoS maps.
    """
    if not text or not text.strip():
        return []
    try:
        items = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ValueError(f"offered_qos_profiles is not YAML: {exc}") from None
    if items is None:
        return []
    if not isinstance(items, list) or not all(isinstance(i, Mapping) for i in items):
        raise ValueError("offered_qos_profiles is not a YAML list of QoS maps")
    out = []
    for item in items:
        q = dict(item)
        for name, table in (("history", _HISTORY), ("reliability", _RELIABILITY),
                            ("durability", _DURABILITY), ("liveliness", _LIVELINESS)):
            q[name] = _policy_name(q.get(name), table, name)
        for name in ("deadline", "lifespan", "liveliness_lease_duration"):
            d = q.get(name)
            if not isinstance(d, Mapping) or "sec" not in d or "nsec" not in d:
                raise ValueError(f"offered_qos_profiles: {name} = {d!r} is not {{sec, nsec}}")
            q[name] = {"sec": int(d["sec"]), "nsec": int(d["nsec"])}
        out.append(qos_profile_dict(q))
    return out


@dataclass
class TopicInfo:
    """One recorded topic."""

    name: str
    type: str
    offered_qos_profiles: str = ""
    type_description_hash: str = ""
    message_count: int = 0


@dataclass
class FileInfo:
    """One MCAP file of the bag, as listed in ``metadata.yaml``."""

    path: str
    start_ns: int | None = None
    end_ns: int | None = None
    message_count: int = 0

    def add(self, t: int) -> None:
        """Account for one message at log time ``t``."""
        self.message_count += 1
        if self.start_ns is None or t < self.start_ns:
            self.start_ns = t
        if self.end_ns is None or t > self.end_ns:
            self.end_ns = t


@dataclass
class _Open:
    writer: Writer
    stream: _DirectStream
    info: FileInfo
    channels: dict[int, int] = field(default_factory=dict)  # topic id -> channel id
    opened_at: float = 0.0


def bag_metadata(
    topics: Iterable[TopicInfo], files: Iterable[FileInfo], custom_data: Mapping | None = None
) -> dict[str, Any]:
    """Build the ``rosbag2_bagfile_information`` mapping of ``metadata.yaml`` (version 9).

    Parameters
    ----------
    topics : iterable of TopicInfo
        Topics with their message counts.
    files : iterable of FileInfo
        Files in order.
    custom_data : mapping, optional
        Free-form string pairs.

    Returns
    -------
    dict
        ``{"rosbag2_bagfile_information": {...}}`` ready for :func:`yaml.safe_dump`.
    """
    files = list(files)
    topics = list(topics)
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    end = max(ends) if ends else start
    info = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "duration": {"nanoseconds": end - start},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": sum(f.message_count for f in files),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.name,
                    "type": t.type,
                    "serialization_format": "cdr",
                    "offered_qos_profiles": qos_profiles_list(t.offered_qos_profiles),
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": t.message_count,
            }
            for t in topics
        ],
        "compression_format": "",
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": f.start_ns or 0},
                "duration": {"nanoseconds": (f.end_ns or 0) - (f.start_ns or 0)},
                "message_count": f.message_count,
            }
            for f in files
        ],
        "custom_data": {str(k): str(v) for k, v in (custom_data or {}).items()},
        "ros_distro": ROS_DISTRO,
    }
    return {"rosbag2_bagfile_information": info}


def dump_metadata(metadata: Mapping[str, Any]) -> str:
    """Serialise a metadata mapping to YAML text in rosbag2's key order."""
    return yaml.safe_dump(dict(metadata), sort_keys=False, default_flow_style=False,
                          allow_unicode=True, width=100)


def write_metadata_file(bag_dir: Path, metadata: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temporary file, fsync, rename).

    Parameters
    ----------
    bag_dir : pathlib.Path
        Bag directory.
    metadata : mapping
        Output of :func:`bag_metadata`.

    Returns
    -------
    pathlib.Path
        Path of the written file.
    """
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix(".yaml.tmp")
    with open(tmp, "w", encoding="utf-8") as fh:
        fh.write(dump_metadata(metadata))
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    return path


class BagWriter:
    """Write a rosbag2-compatible MCAP bag directory.

    Parameters
    ----------
    bag_dir : str or pathlib.Path
        Directory to create. It must not exist yet, or be empty.
    chunk_size : int
        Uncompressed chunk size at which a chunk is closed, bytes.
    chunk_interval : float
        Longest time a chunk stays open, s (bounds the loss on SIGKILL).
    split_size : int, optional
        Start a new file when the current one reaches this many bytes.
    split_duration : float, optional
        Start a new file when the current one spans this many seconds of log time.
    compression : {'zstd', 'none'}
        Chunk compression.

    Notes
    -----
    Not thread-safe: call from one thread (see :class:`exo_ros.bag.threaded.QueuedBagWriter`).
    """

    def __init__(
        self,
        bag_dir: str | Path,
        *,
        chunk_size: int = 1 << 20,
        chunk_interval: float = 1.0,
        split_size: int | None = None,
        split_duration: float | None = None,
        compression: str = "zstd",
        custom_data: Mapping[str, str] | None = None,
    ) -> None:
        self.bag_dir = Path(bag_dir)
        if self.bag_dir.exists() and any(self.bag_dir.iterdir()):
            raise BagWriteError(f"bag directory '{self.bag_dir}' already exists and is not empty")
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self.name = self.bag_dir.name
        self.chunk_size = int(chunk_size)
        self.chunk_interval = float(chunk_interval)
        self.split_size = int(split_size) if split_size else None
        self.split_duration_ns = int(split_duration * 1e9) if split_duration else None
        if compression not in ("zstd", "none"):
            raise ValueError(f"compression = {compression!r} is not one of ('zstd', 'none')")
        self._compression = CompressionType.ZSTD if compression == "zstd" else CompressionType.NONE
        self.custom_data = {**provenance(), **dict(custom_data or {})}
        self.topics: list[TopicInfo] = []
        self._topic_ids: dict[str, int] = {}
        self._schemas: dict[int, str] = {}
        self.files: list[FileInfo] = []
        self._open: _Open | None = None
        self._last_chunk = time.monotonic()
        self._closed = False

    # -- topics ---------------------------------------------------------------------------
    def add_topic(
        self, name: str, type_name: str, offered_qos_profiles: str = "",
        type_description_hash: str = "", schema: str | None = None,
    ) -> int:
        """Register a topic and return its id for :meth:`write`.

        Parameters
        ----------
        name : str
            Topic name.
        type_name : str
            ``pkg/msg/Type``.
        offered_qos_profiles : str
            rosbag2 QoS YAML string (:func:`qos_profiles_yaml`).
        type_description_hash : str
            ``RIHS01_...`` hash, if known.
        schema : str, optional
            ros2msg text; built from the installed ``.msg`` files when omitted. When the
            type is not installed, the schema is left empty (the data are still recorded).

        Returns
        -------
        int
            Topic id.
        """
        if name in self._topic_ids:
            return self._topic_ids[name]
        if schema is None:
            try:
                schema = schema_text(type_name)
            except SchemaError:
                schema = ""
        topic = TopicInfo(name, type_name, offered_qos_profiles, type_description_hash)
        topic_id = len(self.topics)
        self.topics.append(topic)
        self._topic_ids[name] = topic_id
        self._schemas[topic_id] = schema
        if self._open is not None:
            self._register(self._open, topic_id)
        return topic_id

    def topic_id(self, name: str) -> int | None:
        """Return the id of a registered topic, or ``None``."""
        return self._topic_ids.get(name)

    # -- files ----------------------------------------------------------------------------
    def _register(self, f: _Open, topic_id: int) -> None:
        topic = self.topics[topic_id]
        text = self._schemas[topic_id]
        schema_id = f.writer.register_schema(
            name=schema_name(topic.type) if "/" in topic.type else topic.type,
            encoding=SCHEMA_ENCODING if text else "",
            data=text.encode("utf-8"),
        )
        meta = {"offered_qos_profiles": topic.offered_qos_profiles}
        if topic.type_description_hash:
            meta["topic_type_hash"] = topic.type_description_hash
        f.channels[topic_id] = f.writer.register_channel(
            topic=topic.name, message_encoding="cdr", schema_id=schema_id, metadata=meta
        )

    def _open_file(self) -> _Open:
        rel = f"{self.name}_{len(self.files)}.mcap"
        try:
            stream = _DirectStream(self.bag_dir / rel)
        except OSError as exc:
            raise BagWriteError(f"cannot create '{self.bag_dir / rel}': {exc}") from exc
        writer = Writer(stream, chunk_size=self.chunk_size, compression=self._compression)
        writer.start(profile="ros2", library=library_string())
        info = FileInfo(rel)
        self.files.append(info)
        f = _Open(writer, stream, info, opened_at=time.monotonic())
        for topic_id in range(len(self.topics)):
            self._register(f, topic_id)
        self._open = f
        self._last_chunk = time.monotonic()
        return f

    def _finish_file(self) -> None:
        f = self._open
        if f is None:
            return
        self._open = None
        try:
            # rosbag2's MCAP plugin decodes this text with convert<BagMetadata>::decode on
            # its root node: the bagfile information itself, not wrapped in a
            # ``rosbag2_bagfile_information`` key as in metadata.yaml
            info = self.metadata()["rosbag2_bagfile_information"]
            f.writer.add_metadata("rosbag2", {"serialized_metadata": dump_metadata(info),
                                              "ROS_DISTRO": ROS_DISTRO})
            f.writer.add_metadata(PROVENANCE_RECORD, provenance())
            f.writer.finish()
        finally:
            f.stream.close()

    def _needs_split(self, f: _Open, log_time: int) -> bool:
        if f.info.message_count == 0:
            return False
        if self.split_size is not None and f.stream.tell() >= self.split_size:
            return True
        if self.split_duration_ns is not None and f.info.start_ns is not None:
            return log_time - f.info.start_ns >= self.split_duration_ns
        return False

    # -- messages -------------------------------------------------------------------------
    def write(self, topic_id: int, log_time: int, data: bytes,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialised (CDR) message.

        Parameters
        ----------
        topic_id : int
            From :meth:`add_topic`.
        log_time : int
            Receive (or sim) time, ns.
        data : bytes
            CDR payload.
        publish_time : int, optional
            Send time, ns (defaults to ``log_time``).
        sequence : int
            Publisher sequence number, if known.
        """
        f = self._open or self._open_file()
        if self._needs_split(f, log_time):
            self._finish_file()
            self.write_metadata()
            f = self._open_file()
        f.writer.add_message(
            f.channels[topic_id], log_time, data,
            log_time if publish_time is None else publish_time, sequence,
        )
        f.info.add(log_time)
        self.topics[topic_id].message_count += 1

    def tick(self) -> None:
        """Close the open chunk if it has been open longer than ``chunk_interval``."""
        now = time.monotonic()
        if self._open is not None and now - self._last_chunk >= self.chunk_interval:
            self._open.writer.flush()
            self._last_chunk = now

    def flush(self) -> None:
        """Close the open chunk now, so that everything written so far is on disk."""
        if self._open is not None:
            self._open.writer.flush()
        self._last_chunk = time.monotonic()

    # -- metadata -------------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """Return the bag's current ``metadata.yaml`` mapping."""
        return bag_metadata(self.topics, self.files, self.custom_data)

    def write_metadata(self) -> Path:
        """Write ``metadata.yaml`` for the bag as it stands."""
        return write_metadata_file(self.bag_dir, self.metadata())

    def close(self) -> Path:
        """Finish the open file (summary, statistics) and write ``metadata.yaml``.

        Returns
        -------
        pathlib.Path
            The bag directory.
        """
        if self._closed:
            return self.bag_dir
        self._closed = True
        if self._open is None and not self.files:
            self._open_file()  # an empty bag still gets a valid file
        self._finish_file()
        self.write_metadata()
        return self.bag_dir

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
