"""Derived ``/tf`` and ``/tf_static`` channels in the bags (no ROS needed).

tf2_msgs has no PyPI wheel, so no node of the graph can publish ``/tf``. The bags carry it
instead: for every recorded ``/joint_states`` message, one ``tf2_msgs/msg/TFMessage`` on
``/tf`` with the transform of every movable joint of the robot's URDF (parent link →
child link, :func:`exo_sim.kinematics.joint_transforms`), stamped with the joint state's
header stamp and logged at the joint state's log time; once, with the first joint state,
one ``TFMessage`` on ``/tf_static`` with the fixed joints. This is what
``robot_state_publisher`` would publish for the same joint states.

- The URDF is the bag's own ``/robot_description`` when one was recorded before the joint
  states (plant_sim publishes it, transient local); otherwise the packaged URDF of the
  robot whose joint names the joint state carries (:mod:`exo_ros.robot_description`).
- A joint state that cannot be parsed, lacks a URDF joint or holds a non-finite position
  gets no ``/tf`` message (the joint state itself is kept as recorded); the count of
  skipped states is in :attr:`TfDeriver.skipped`.
- The schema is the ros2msg text of ``TFMessage`` with its full dependency text, like every
  other channel: ``tf2_msgs/msg/TFMessage.msg`` (ros2/geometry2) followed by the installed
  ``geometry_msgs`` definitions (:mod:`exo_ros.bag.schema`). The CDR is written here.

The recorder wraps its :class:`~exo_ros.bag.writer.BagWriter` in :class:`TfBagWriter`
(in its writer thread, never on the take path); the forward kinematics and the CDR run
vectorised over batches of up to :data:`TF_BATCH` joint states, written when the batch is
full or the writer is idle, so a SIGKILL can lose at most that many ``/tf`` messages
(``exo-bag add-tf --force`` rebuilds them). ``exo-bag add-tf BAG`` (:func:`add_tf`)
rewrites a bag recorded before.
"""

from __future__ import annotations

import contextlib
import math
import os
import shutil
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from exo_msgs_py import topics
from exo_ros.bag.schema import SEPARATOR, schema_text
from exo_sim.errors import ConfigError
from exo_sim.kinematics import (
    KinematicTree,
    fixed_transforms,
    joint_transforms_batch,
    parse_urdf,
)

__all__ = [
    "TF_TYPE",
    "TFMESSAGE_MSG",
    "TF_QOS",
    "TF_STATIC_QOS",
    "TfBagWriter",
    "TfDeriver",
    "Transform",
    "add_tf",
    "encode_tf_message",
    "tf_schema_text",
]

TF_TYPE = "tf2_msgs/msg/TFMessage"
#: ``tf2_msgs/msg/TFMessage.msg`` of ros2/geometry2 (the whole file).
TFMESSAGE_MSG = "geometry_msgs/TransformStamped[] transforms\n"
_TRANSFORM_STAMPED = "geometry_msgs/msg/TransformStamped"
STRING_TYPE = "std_msgs/msg/String"
JOINT_STATE_TYPE = "sensor_msgs/msg/JointState"

_INFINITE = 9223372036854775807  # ns: rosbag2's "infinite" duration
#: Offered QoS recorded for ``/tf`` (tf2's ``TransformBroadcaster``: reliable, depth 100).
TF_QOS = {"history": "keep_last", "depth": 100, "reliability": "reliable",
          "durability": "volatile", "deadline": _INFINITE, "lifespan": _INFINITE,
          "liveliness": "automatic", "liveliness_lease_duration": _INFINITE,
          "avoid_ros_namespace_conventions": False}
#: Offered QoS recorded for ``/tf_static`` (``StaticTransformBroadcaster``: transient local,
#: depth 1).
TF_STATIC_QOS = dict(TF_QOS, depth=1, durability="transient_local")

#: Joint states whose ``/tf`` is derived and written together (:class:`TfBagWriter`).
TF_BATCH = 64

_ENCAP = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_NS = 1_000_000_000


def tf_schema_text() -> str:
    """ros2msg schema of ``tf2_msgs/msg/TFMessage`` with its full dependency text.

    The message's only dependency is ``geometry_msgs/TransformStamped``, so the text is the
    ``TFMessage.msg`` line, a separator, ``MSG: geometry_msgs/TransformStamped`` and the
    dependency text that :func:`exo_ros.bag.schema.schema_text` builds for that type (its
    own dependencies follow it depth first, as rosbag2 orders them).
    """
    return (f"{TFMESSAGE_MSG.rstrip(chr(10))}\n{SEPARATOR}\nMSG: geometry_msgs/TransformStamped\n"
            + schema_text(_TRANSFORM_STAMPED))


@dataclass(frozen=True)
class Transform:
    """One ``geometry_msgs/TransformStamped`` (stamp in ns, translation m, rotation xyzw)."""

    stamp_ns: int
    frame_id: str
    child_frame_id: str
    translation: tuple[float, float, float]
    rotation: tuple[float, float, float, float]


class _Cdr:
    """Little-endian XCDR1 with alignment relative to the end of the encapsulation."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAP)

    def align(self, n: int) -> None:
        self.buf += b"\x00" * ((-(len(self.buf) - 4)) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf += _U32.pack(v)

    def string(self, s: str) -> None:
        b = s.encode()
        self.u32(len(b) + 1)
        self.buf += b + b"\x00"


class TfLayout:
    """The CDR layout of a ``TFMessage`` with fixed frames: the bytes are built once, each
    message only packs the stamps and the 7 doubles of each transform into a copy."""

    def __init__(self, frames: Sequence[tuple[str, str]]) -> None:
        w = _Cdr()
        w.u32(len(frames))
        self.stamps: list[int] = []
        self.poses: list[int] = []
        for frame_id, child in frames:
            w.align(4)
            self.stamps.append(len(w.buf))
            w.buf += _STAMP.pack(0, 0)
            w.string(frame_id)
            w.string(child)
            w.align(8)
            self.poses.append(len(w.buf))
            w.buf += _POSE.pack(*(0.0,) * 7)
        self.frames = tuple(frames)
        self.template = bytes(w.buf)

    def encode_many(self, stamps_ns: np.ndarray, poses: np.ndarray) -> list[bytes]:
        """CDR of ``n`` messages at once: ``stamps_ns`` (n,) int, ``poses`` (n, frames, 7)
        finite (translation xyz, rotation xyzw per frame)."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        sec, nsec = np.divmod(stamps_ns, _NS)
        if stamps_ns.size and (sec.min() < 0 or sec.max() >= 2**31):
            raise ConfigError("stamp", "is outside [0, 2^31) s")
        n = len(stamps_ns)
        buf = np.tile(np.frombuffer(self.template, dtype=np.uint8), (n, 1))
        stamp = np.empty((n, 2), dtype="<u4")
        stamp[:, 0] = sec.astype("<i4").view("<u4")
        stamp[:, 1] = nsec
        stamp_bytes = stamp.view(np.uint8)
        pose_bytes = np.ascontiguousarray(poses, dtype="<f8").view(np.uint8).reshape(n, -1, 56)
        for k, (off_s, off_p) in enumerate(zip(self.stamps, self.poses, strict=True)):
            buf[:, off_s:off_s + 8] = stamp_bytes
            buf[:, off_p:off_p + 56] = pose_bytes[:, k]
        return [row.tobytes() for row in buf]

    def encode(self, stamp_ns: int, poses: Sequence[Sequence[float]]) -> bytes:
        """CDR with every transform stamped ``stamp_ns``; ``poses`` are 7 finite numbers
        each (translation xyz, rotation xyzw), one per frame."""
        sec, nsec = divmod(int(stamp_ns), _NS)
        if not 0 <= sec < 2**31:
            raise ConfigError("stamp", f"= {stamp_ns} ns is outside [0, 2^31) s")
        buf = bytearray(self.template)
        for off_s, off_p, pose in zip(self.stamps, self.poses, poses, strict=True):
            _STAMP.pack_into(buf, off_s, sec, nsec)
            _POSE.pack_into(buf, off_p, *pose)
        return bytes(buf)


def encode_tf_message(transforms: Sequence[Transform]) -> bytes:
    """CDR of a ``tf2_msgs/msg/TFMessage``.

    Raises
    ------
    ConfigError
        If a stamp is negative or beyond ``builtin_interfaces/Time``, or a value is not
        finite.
    """
    layout = TfLayout([(t.frame_id, t.child_frame_id) for t in transforms])
    out = bytearray(layout.template)
    for off_s, off_p, tr in zip(layout.stamps, layout.poses, transforms, strict=True):
        sec, nsec = divmod(int(tr.stamp_ns), _NS)
        if not 0 <= sec < 2**31:
            raise ConfigError("stamp", f"= {tr.stamp_ns} ns is outside [0, 2^31) s")
        values = (*tr.translation, *tr.rotation)
        if len(values) != 7 or not all(math.isfinite(v) for v in values):
            raise ConfigError(f"transform {tr.child_frame_id}", f"= {values} must be 7 finite "
                              "numbers (translation xyz, rotation xyzw)")
        _STAMP.pack_into(out, off_s, sec, nsec)
        _POSE.pack_into(out, off_p, *values)
    return bytes(out)


def _parse_string_message(data: bytes) -> str:
    """The ``data`` of a serialized ``std_msgs/String``."""
    if len(data) < 8 or data[1] != 1:
        raise ConfigError("robot_description", "is not little-endian CDR")
    (n,) = _U32.unpack_from(data, 4)
    if n == 0 or 8 + n > len(data):
        raise ConfigError("robot_description", "holds a malformed string")
    return bytes(data[8:8 + n - 1]).decode()


def _packaged_tree(names: Iterable[str]) -> KinematicTree | None:
    """The packaged URDF of the robot whose joints are all in ``names``."""
    from exo_ros.robot_description import robot_description

    have = set(names)
    for robot in ("lle", "rax1"):
        if set(topics.joint_names(robot)) <= have:
            return parse_urdf(robot_description(robot))
    return None


class TfDeriver:
    """Turn serialized joint states into serialized ``TFMessage`` (see the module doc).

    Parameters
    ----------
    urdf : str, optional
        The robot's URDF; by default the bag's ``/robot_description`` (see
        :meth:`set_description`) or the packaged URDF chosen by joint names.
    """

    def __init__(self, urdf: str | None = None) -> None:
        self.tree: KinematicTree | None = parse_urdf(urdf) if urdf else None
        self.static_sent = False
        self._layout: TfLayout | None = None
        self._layout_tree: KinematicTree | None = None
        self._codec: Any = None  # JointStateEncoder of the last parsed layout (fast match)
        self.derived = 0
        self.skipped = 0
        self.last_error = ""

    def set_description(self, data: bytes) -> None:
        """Use the URDF of a serialized ``std_msgs/String`` (a recorded
        ``/robot_description``) for the joint states that follow; a malformed one is
        ignored (``last_error``)."""
        try:
            self.tree = parse_urdf(_parse_string_message(data))
        except (ConfigError, UnicodeDecodeError) as exc:
            self.last_error = f"/robot_description not used: {exc}"

    def _parse(self, data: bytes) -> tuple[int, list[str], tuple[float, ...]]:
        """Stamp, names and positions of any JointState; remembers its layout."""
        from exo_msgs_py.fastcdr import JointStateEncoder, parse_joint_state

        js = parse_joint_state(data)
        if len(js.position) != len(js.name):
            raise ConfigError("joint_states.position",
                              f"has {len(js.position)} values for {len(js.name)} names")
        n = len(js.name)
        if len(js.velocity) in (0, n) and len(js.effort) in (0, n):
            self._codec = JointStateEncoder(js.name, bool(js.velocity), bool(js.effort))
        return js.header.stamp.sec * _NS + js.header.stamp.nanosec, js.name, js.position

    def _read(self, data: bytes) -> tuple[int, Sequence[str], Sequence[float]]:
        """Stamp, names, positions of one joint state (fast path: the previous layout)."""
        fast = self._codec.match(data) if self._codec is not None else None
        if fast is not None:  # the layout of the previous state (plant_sim's): no parse
            return fast[0], self._codec.names, fast[1]
        return self._parse(data)

    def derive(self, joint_state: bytes) -> tuple[bytes | None, bytes | None]:
        """``(tf, tf_static)`` CDR for one serialized ``sensor_msgs/JointState``.

        ``tf`` is None when the state gives no transforms (counted in ``skipped``);
        ``tf_static`` is the fixed joints' message with the first state that has ``tf``,
        else None.
        """
        return self.derive_many([joint_state])[0]

    def derive_many(self, joint_states: Sequence[bytes]) -> list[tuple[bytes | None,
                                                                       bytes | None]]:
        """:meth:`derive` of several joint states, the forward kinematics and the CDR
        vectorised over the states that share one layout (the recorder's batches)."""
        out: list[tuple[bytes | None, bytes | None]] = [(None, None)] * len(joint_states)
        groups: dict[tuple[str, ...], list[tuple[int, int, Sequence[float]]]] = {}
        for i, data in enumerate(joint_states):
            try:
                stamp_ns, names, position = self._read(data)
                if self.tree is None:
                    self.tree = _packaged_tree(names)
                    if self.tree is None:
                        raise ConfigError("joint_states.name", f"= {list(names)} matches no "
                                          "robot with a URDF (lle, rax1)")
                bad = [k for k, v in enumerate(position) if not math.isfinite(v)]
                if bad:
                    raise ConfigError(f"joint_states.position.{names[bad[0]]}",
                                      f"= {position[bad[0]]} is not finite")
                if not 0 <= stamp_ns < 2**31 * _NS:
                    raise ConfigError("joint_states.header.stamp",
                                      f"= {stamp_ns} ns is outside [0, 2^31) s")
            except ConfigError as exc:
                self.skipped += 1
                self.last_error = str(exc)
                continue
            groups.setdefault(tuple(names), []).append((i, stamp_ns, position))
        for names, rows in groups.items():
            try:
                found = joint_transforms_batch(self.tree, names, [r[2] for r in rows])
            except ConfigError as exc:  # e.g. a URDF joint the states do not carry
                self.skipped += len(rows)
                self.last_error = str(exc)
                continue
            if self._layout is None or self._layout_tree is not self.tree:
                self._layout = TfLayout([(p, c) for p, c, _, _ in found])
                self._layout_tree = self.tree
            poses = np.stack([np.concatenate([t, r], axis=1) for _, _, t, r in found], axis=1)
            stamps = np.array([r[1] for r in rows], dtype=np.int64)
            for (i, _, _), tf in zip(rows, self._layout.encode_many(stamps, poses),
                                     strict=True):
                out[i] = (tf, None)
            self.derived += len(rows)
        if not self.static_sent:
            first = next((i for i, (tf, _) in enumerate(out) if tf is not None), None)
            if first is not None:
                self.static_sent = True
                stamp_ns = self._read(joint_states[first])[0]
                fixed = [Transform(stamp_ns, p, c, t, r)
                         for p, c, t, r in fixed_transforms(self.tree)]
                if fixed:
                    out[first] = (out[first][0], encode_tf_message(fixed))
        return out


def _qos_yaml(profile: dict[str, Any]) -> str:
    from exo_ros.bag.writer import qos_profiles_yaml

    return qos_profiles_yaml([profile])


class TfBagWriter:
    """A :class:`~exo_ros.bag.writer.BagWriter` that adds the derived ``/tf`` channels.

    Same interface as the writer it wraps (``add_topic``, ``write``, ``tick``, ``flush``,
    ``close`` ...): topic ids are this object's own, in the order of ``add_topic`` calls,
    as :class:`~exo_ros.bag.threaded.QueuedBagWriter` counts them; ``/tf`` and
    ``/tf_static`` are registered on the inner writer when first needed. A graph that
    records its own ``/tf`` or ``/tf_static`` turns the derivation off (never two sources
    on one channel).

    Parameters
    ----------
    writer : BagWriter
    deriver : TfDeriver, optional
    enabled : bool
        False writes the messages only (e.g. the recorder told to leave ``/tf`` out).
    """

    def __init__(self, writer: Any, deriver: TfDeriver | None = None,
                 enabled: bool = True) -> None:
        self.writer = writer
        self.deriver = deriver or TfDeriver()
        self._ids: list[int] = []  # outer topic id -> inner topic id
        self._names: list[str] = []
        self._joint_states: int | None = None
        self._description: int | None = None
        self._tf: int | None = None
        self._tf_static: int | None = None
        self._pending: list[tuple[int, int | None, bytes]] = []
        self.enabled = enabled
        #: derived messages written, by topic (``/tf``, ``/tf_static``)
        self.derived: dict[str, int] = {topics.TF: 0, topics.TF_STATIC: 0}

    def __getattr__(self, name: str) -> Any:
        return getattr(self.writer, name)

    def add_topic(self, name: str, type_name: str, offered_qos_profiles: str = "",
                  type_description_hash: str = "", schema: str | None = None) -> int:
        """Register a topic; returns this wrapper's id for :meth:`write`."""
        if name in self._names:
            return self._names.index(name)
        inner = self.writer.add_topic(name, type_name, offered_qos_profiles,
                                      type_description_hash, schema)
        outer = len(self._ids)
        self._ids.append(inner)
        self._names.append(name)
        if name == topics.JOINT_STATES and type_name == JOINT_STATE_TYPE:
            self._joint_states = outer
        elif name == topics.ROBOT_DESCRIPTION and type_name == STRING_TYPE:
            self._description = outer
        elif name in (topics.TF, topics.TF_STATIC):
            self.enabled = False
        return outer

    def _tf_topic(self, static: bool) -> int:
        if static:
            if self._tf_static is None:
                self._tf_static = self.writer.add_topic(
                    topics.TF_STATIC, TF_TYPE, _qos_yaml(TF_STATIC_QOS), "", tf_schema_text())
            return self._tf_static
        if self._tf is None:
            self._tf = self.writer.add_topic(topics.TF, TF_TYPE, _qos_yaml(TF_QOS), "",
                                             tf_schema_text())
        return self._tf

    def write(self, topic_id: int, log_time: int, data: bytes,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Write one message. A joint state's ``/tf`` (and the first one's ``/tf_static``)
        follows with the same log and publish time once :data:`TF_BATCH` states wait, or at
        the next :meth:`tick`, :meth:`flush` or :meth:`close` (the derivation is vectorised
        over the batch: it costs the recorder's writer thread a few µs per state)."""
        self.writer.write(self._ids[topic_id], log_time, data, publish_time, sequence)
        if not self.enabled:
            return
        if topic_id == self._joint_states:
            self._pending.append((log_time, publish_time, data))
            if len(self._pending) >= TF_BATCH:
                self._write_tf()
        elif topic_id == self._description:
            self._write_tf()  # the states before it keep the URDF they were recorded with
            self.deriver.set_description(data)

    def _write_tf(self) -> None:
        pending, self._pending = self._pending, []
        if not pending:
            return
        try:
            derived = self.deriver.derive_many([d for _, _, d in pending])
        except Exception as exc:  # noqa: BLE001 - a derived channel never stops a recording
            self.deriver.skipped += len(pending)
            self.deriver.last_error = f"unexpected {exc!r}"
            return
        for (log_time, publish_time, _), (tf, static) in zip(pending, derived, strict=True):
            if static is not None:
                self.writer.write(self._tf_topic(True), log_time, static, publish_time)
                self.derived[topics.TF_STATIC] += 1
            if tf is not None:
                self.writer.write(self._tf_topic(False), log_time, tf, publish_time)
                self.derived[topics.TF] += 1

    def tick(self) -> None:
        """Write the waiting ``/tf``, then the writer's :meth:`~BagWriter.tick`."""
        self._write_tf()
        self.writer.tick()

    def flush(self) -> None:
        """Write the waiting ``/tf``, then close the open chunk."""
        self._write_tf()
        self.writer.flush()

    def close(self) -> Path:
        """Write the waiting ``/tf``, then finish the bag (see :meth:`BagWriter.close`)."""
        self._write_tf()
        return self.writer.close()

    def topic_id(self, name: str) -> int | None:
        """This wrapper's id of a registered topic, or None."""
        return self._names.index(name) if name in self._names else None


def add_tf(bag: str | Path, output: str | Path | None = None, keep_original: bool = True,
           force: bool = False) -> tuple[Path, TfDeriver]:
    """Rewrite a bag with the derived ``/tf`` and ``/tf_static`` channels.

    Every message is copied as stored (same topics, types, schemas, QoS metadata, log and
    publish times), with one ``/tf`` message after each ``/joint_states`` message.

    Parameters
    ----------
    bag : path
        Bag directory.
    output : path, optional
        Write the new bag here (a new directory). By default the bag is replaced in place:
        the new bag is written beside it, then the original moves to ``<bag>.orig`` (or is
        deleted with ``keep_original=False``) and the new one takes its name.
    force : bool
        Replace ``/tf`` / ``/tf_static`` channels that the bag already has.

    Returns
    -------
    (pathlib.Path, TfDeriver)
        The bag written and the deriver (counts of derived and skipped states).

    Raises
    ------
    BagReadError
        If the bag cannot be read, has no ``/joint_states``, or already has ``/tf``
        (without ``force``).
    """
    from exo_ros.bag.reader import Bag, BagReadError
    from exo_ros.bag.writer import BagWriter

    src = Bag(bag)
    if src.metadata is None:
        raise BagReadError(f"{src.path}: add-tf needs a bag directory with metadata.yaml")
    summary = src.summary()
    if topics.JOINT_STATES not in summary.topics:
        raise BagReadError(f"{src.path}: no {topics.JOINT_STATES} to derive /tf from")
    existing = [t for t in (topics.TF, topics.TF_STATIC) if t in summary.topics]
    if existing and not force:
        raise BagReadError(f"{src.path}: already has {', '.join(existing)} "
                           "(--force replaces it)")
    hashes = {t["topic_metadata"]["name"]: t["topic_metadata"].get("type_description_hash", "")
              for t in src.metadata.get("topics_with_message_count", [])}
    in_place = output is None
    # in place: written as <parent>/.<name>.add-tf/<name> (the files take the bag's name),
    # then swapped in
    scratch = src.path.parent / f".{src.path.name}.add-tf"
    dest = scratch / src.path.name if in_place else Path(output)
    if dest.exists() or (in_place and scratch.exists()):
        raise BagReadError(f"{scratch if in_place else dest}: exists already")
    backup = Path(f"{src.path}.orig")
    if in_place and keep_original and backup.exists():
        raise BagReadError(f"{backup}: exists already (remove it or use --no-backup)")
    custom = src.metadata.get("custom_data") or {}
    writer = TfBagWriter(BagWriter(dest, custom_data=dict(custom, tf="exo_ros.bag.tf")))
    ids: dict[str, int] = {}
    try:
        for raw in src.messages():
            if raw.topic in (topics.TF, topics.TF_STATIC):
                continue  # force: the old channels are replaced
            if raw.topic not in ids:
                info = summary.topics.get(raw.topic)
                schema = raw.schema.data.decode() if raw.schema is not None else ""
                ids[raw.topic] = writer.add_topic(
                    raw.topic, info.type if info else raw.type,
                    info.offered_qos_profiles if info else "", hashes.get(raw.topic, ""),
                    schema)
            writer.write(ids[raw.topic], raw.log_time, raw.data, raw.publish_time)
        writer.close()
    except BaseException:
        with contextlib.suppress(Exception):
            writer.close()
        shutil.rmtree(scratch if in_place else dest, ignore_errors=True)
        raise
    if not in_place:
        return dest, writer.deriver
    if keep_original:
        os.replace(src.path, backup)
    else:
        shutil.rmtree(src.path)
    os.replace(dest, src.path)
    scratch.rmdir()
    return src.path, writer.deriver
