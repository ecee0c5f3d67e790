"""Read rosbag2 MCAP bags (ours and rosbag2's, split over several files).

A bag is a directory with ``metadata.yaml`` and ``*.mcap`` files, a directory of ``*.mcap``
files without metadata, or a single ``.mcap`` file. Messages are read in file order; they
decode with ``mcap-ros2-support``'s :class:`~mcap_ros2.decoder.DecoderFactory` from the
schema text stored in the file, so types need not be installed.

Every problem with the input (missing, foreign, truncated, corrupt) raises
:class:`BagReadError` with a message that names the file and what is wrong.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from mcap.reader import make_reader
from mcap.records import Channel, Footer, Message, Schema
from mcap.stream_reader import StreamReader

MCAP_MAGIC = b"\x89MCAP0\r\n"


class BagReadError(ValueError):
    """A bag or one of its files cannot be read; the message says why."""


@dataclass
class TopicSummary:
    """What a bag holds for one topic."""

    name: str
    type: str
    count: int = 0
    first_ns: int | None = None
    last_ns: int | None = None
    offered_qos_profiles: str = ""


@dataclass
class BagSummary:
    """Summary of a bag, like ``ros2 bag info``."""

    path: Path
    files: list[Path]
    size_bytes: int
    message_count: int
    start_ns: int | None
    end_ns: int | None
    topics: dict[str, TopicSummary] = field(default_factory=dict)
    storage: str = "mcap"
    truncated: list[Path] = field(default_factory=list)

    @property
    def duration_s(self) -> float:
        """Span of log times, s."""
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) * 1e-9


@dataclass
class RawMessage:
    """One message as stored: topic, type, times (ns) and CDR bytes."""

    topic: str
    type: str
    log_time: int
    publish_time: int
    data: bytes
    schema: Schema | None


def _natural_key(p: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", p.name)]


def load_metadata(path: Path) -> dict[str, Any]:
    """Load and check a rosbag2 ``metadata.yaml``.

    Parameters
    ----------
    path : pathlib.Path
        The file.

    Returns
    -------
    dict
        The ``rosbag2_bagfile_information`` mapping.

    Raises
    ------
    BagReadError
        If the file is not rosbag2 metadata or its storage is not MCAP.
    """
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagReadError(
            f"{path}: cannot parse metadata.yaml ({exc.__class__.__name__})"
        ) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("rosbag2_bagfile_information"), dict):
        raise BagReadError(f"{path}: not rosbag2 metadata (no 'rosbag2_bagfile_information')")
    info = doc["rosbag2_bagfile_information"]
    for key in ("version", "storage_identifier", "relative_file_paths"):
        if key not in info:
            raise BagReadError(f"{path}: rosbag2 metadata lacks the key '{key}'")
    if info["storage_identifier"] != "mcap":
        raise BagReadError(
            f"{path}: storage '{info['storage_identifier']}' is not supported (only mcap)"
        )
    return info


def _check_magic(path: Path) -> None:
    try:
        with open(path, "rb") as fh:
            head = fh.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagReadError(f"{path}: cannot open ({exc.strerror})") from exc
    if head != MCAP_MAGIC:
        raise BagReadError(f"{path}: not an MCAP file (bad magic bytes)")


def iter_records(path: Path, strict: bool = True) -> Iterator[Any]:
    """Yield the records of an MCAP file in order, chunks expanded.

    Parameters
    ----------
    path : pathlib.Path
        MCAP file.
    strict : bool
        If True a file without its footer (truncated, e.g. by SIGKILL) raises
        :class:`BagReadError`; if False reading stops quietly at the last complete record.

    Yields
    ------
    mcap record
        Header, Schema, Channel, Message, Metadata, ... records.
    """
    _check_magic(path)
    with open(path, "rb") as fh:
        reader = StreamReader(fh, validate_crcs=True, record_size_limit=1 << 31)
        saw_footer = False
        try:
            for record in reader.records:
                if isinstance(record, Footer):
                    saw_footer = True
                yield record
        except Exception as exc:  # noqa: BLE001 - every parse failure is a bad file
            if saw_footer:
                return
            at = fh.tell()
            if _is_truncation(exc):
                if strict:
                    raise BagReadError(
                        f"{path}: truncated at byte {at} (no summary/footer; the recording "
                        "was interrupted). Run 'exo-bag reindex' on the bag to repair it."
                    ) from None
                return
            if strict:
                raise BagReadError(f"{path}: corrupt near byte {at}: {_describe(exc)}") from None
            return


def _is_truncation(exc: BaseException) -> bool:
    name = exc.__class__.__name__
    return name in ("EndOfFile", "EOFError") or isinstance(exc, struct.error) and (
        "unpack requires" in str(exc)
    )


def _describe(exc: BaseException) -> str:
    text = str(exc).strip() or exc.__class__.__name__
    return f"{exc.__class__.__name__}: {text}"[:200]


class Bag:
    """A bag on disk.

    Parameters
    ----------
    path : str or pathlib.Path
        Bag directory, or one ``.mcap`` file.

    Raises
    ------
    BagReadError
        If the path is missing or holds no MCAP bag.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.metadata: dict[str, Any] | None = None
        if not self.path.exists():
            raise BagReadError(f"{self.path}: no such file or directory")
        if self.path.is_file():
            if self.path.name == "metadata.yaml":
                self.path = self.path.parent
            else:
                self.files = [self.path]
                _check_magic(self.path)
                return
        meta_path = self.path / "metadata.yaml"
        if meta_path.is_file():
            self.metadata = load_metadata(meta_path)
            rel = self.metadata.get("relative_file_paths") or []
            self.files = [self.path / r for r in rel]
            missing = [str(f) for f in self.files if not f.is_file()]
            if missing:
                raise BagReadError(f"{self.path}: files listed in metadata.yaml are missing: "
                                   + ", ".join(missing))
        else:
            self.files = sorted(self.path.glob("*.mcap"), key=_natural_key)
        if not self.files:
            raise BagReadError(f"{self.path}: not a bag (no metadata.yaml and no .mcap files)")
        for f in self.files:
            _check_magic(f)

    # -- summary --------------------------------------------------------------------------
    def summary(self, scan: bool = False) -> BagSummary:
        """Summarise the bag from the files' summary sections (scanning where missing).

        Parameters
        ----------
        scan : bool
            Read every message instead (chunks decompressed and CRC-checked): gives each
            topic's first and last time, and raises :class:`BagReadError` on corruption.
            A truncated file is still summarised up to its last complete chunk and listed
            in ``truncated``.

        Returns
        -------
        BagSummary
            Topics with type, count (and with ``scan``, first and last time); start, end,
            size.
        """
        out = BagSummary(self.path, list(self.files), sum(f.stat().st_size for f in self.files),
                         0, None, None)
        spans: list[tuple[int, int]] = []
        for f in self.files:
            if scan:
                topics, truncated = self._scan_topics(f, strict=True)
                span = _span(topics)
            else:
                topics, span, truncated = self._file_topics(f)
            if truncated:
                out.truncated.append(f)
            if span is not None:
                spans.append(span)
            for name, t in topics.items():
                agg = out.topics.setdefault(
                    name, TopicSummary(name, t.type, offered_qos_profiles=t.offered_qos_profiles)
                )
                agg.count += t.count
                if t.first_ns is not None:
                    agg.first_ns = t.first_ns if agg.first_ns is None else min(agg.first_ns,
                                                                                t.first_ns)
                    agg.last_ns = t.last_ns if agg.last_ns is None else max(agg.last_ns,
                                                                            t.last_ns)
        out.message_count = sum(t.count for t in out.topics.values())
        out.start_ns = min(s[0] for s in spans) if spans else None
        out.end_ns = max(s[1] for s in spans) if spans else None
        return out

    def _file_topics(
        self, path: Path
    ) -> tuple[dict[str, TopicSummary], tuple[int, int] | None, bool]:
        try:
            with open(path, "rb") as fh:
                summary = make_reader(fh).get_summary()
        except Exception:  # noqa: BLE001 - no usable summary: scan the file instead
            summary = None
        if summary is not None and summary.statistics is not None:
            topics: dict[str, TopicSummary] = {}
            counts = summary.statistics.channel_message_counts
            for cid, ch in summary.channels.items():
                sch = summary.schemas.get(ch.schema_id)
                t = topics.setdefault(ch.topic, TopicSummary(
                    ch.topic, sch.name if sch else "",
                    offered_qos_profiles=ch.metadata.get("offered_qos_profiles", "")))
                t.count += counts.get(cid, 0)
            st = summary.statistics
            span = (st.message_start_time, st.message_end_time) if st.message_count else None
            return topics, span, False
        topics, _ = self._scan_topics(path, strict=False)
        return topics, _span(topics), True

    def _scan_topics(self, path: Path, strict: bool) -> tuple[dict[str, TopicSummary], bool]:
        """Per-topic counts and times by reading every record; (topics, truncated).

        With ``strict``, corruption raises; truncation is reported, not raised.
        """
        topics: dict[str, TopicSummary] = {}
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        truncated = False
        records = iter_records(path, strict=strict)
        while True:
            try:
                rec = next(records)
            except StopIteration:
                break
            except BagReadError as exc:
                if "truncated" not in str(exc):
                    raise
                truncated = True
                break
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                sch = schemas.get(rec.schema_id)
                topics.setdefault(rec.topic, TopicSummary(
                    rec.topic, sch.name if sch else "",
                    offered_qos_profiles=rec.metadata.get("offered_qos_profiles", "")))
            elif isinstance(rec, Message) and rec.channel_id in channels:
                t = topics[channels[rec.channel_id].topic]
                t.count += 1
                t.first_ns = rec.log_time if t.first_ns is None else min(t.first_ns, rec.log_time)
                t.last_ns = rec.log_time if t.last_ns is None else max(t.last_ns, rec.log_time)
        return topics, truncated

    def verify(self) -> int:
        """Read every record of every file (chunks decompressed, CRCs checked).

        Returns
        -------
        int
            Number of messages.

        Raises
        ------
        BagReadError
            At the first truncated or corrupt place.
        """
        return sum(1 for _ in self.messages())

    # -- messages -------------------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None,
                 strict: bool = True) -> Iterator[RawMessage]:
        """Yield the stored messages, file by file in file order.

        Parameters
        ----------
        topics : iterable of str, optional
            Only these topics.
        strict : bool
            Raise on a truncated file (default) instead of stopping at its last chunk.

        Yields
        ------
        RawMessage
        """
        wanted = set(topics) if topics is not None else None
        for path in self.files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, tuple[Channel, Schema | None]] = {}
            for rec in iter_records(path, strict=strict):
                if isinstance(rec, Message):
                    entry = channels.get(rec.channel_id)
                    if entry is None:
                        raise BagReadError(f"{path}: message on unknown channel {rec.channel_id}")
                    ch, sch = entry
                    if wanted is None or ch.topic in wanted:
                        yield RawMessage(ch.topic, sch.name if sch else "", rec.log_time,
                                         rec.publish_time, rec.data, sch)
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Channel):
                    channels[rec.id] = (rec, schemas.get(rec.schema_id))

    def decoded(self, topics: Iterable[str] | None = None,
                strict: bool = True) -> Iterator[tuple[RawMessage, Any]]:
        """Yield ``(raw, message)`` with each message decoded from its stored schema.

        Raises
        ------
        BagReadError
            If a schema is missing or a message does not decode.
        """
        decoder = MessageDecoder()
        for raw in self.messages(topics, strict=strict):
            yield raw, decoder.decode(raw)


def _span(topics: dict[str, TopicSummary]) -> tuple[int, int] | None:
    firsts = [t.first_ns for t in topics.values() if t.first_ns is not None]
    lasts = [t.last_ns for t in topics.values() if t.last_ns is not None]
    return (min(firsts), max(lasts)) if firsts else None


class MessageDecoder:
    """Decode CDR messages with ``mcap-ros2-support``, one decoder per schema."""

    def __init__(self) -> None:
        from mcap_ros2.decoder import DecoderFactory

        self._factory = DecoderFactory()
        self._cache: dict[tuple[str, bytes], Any] = {}

    def decode(self, raw: RawMessage) -> Any:
        """Decode one message.

        Raises
        ------
        BagReadError
            If the schema is missing or the data do not match it.
        """
        sch = raw.schema
        if sch is None or not sch.data:
            raise BagReadError(f"{raw.topic}: no schema for type '{raw.type}', cannot decode")
        key = (sch.name, sch.data)
        fn = self._cache.get(key)
        if fn is None:
            try:
                fn = self._factory.decoder_for("cdr", sch)
            except Exception as exc:  # noqa: BLE001 - third-party parser errors vary
                raise BagReadError(f"{raw.topic}: bad schema for '{sch.name}': "
                                   f"{_describe(exc)}") from None
            if fn is None:
                raise BagReadError(f"{raw.topic}: schema encoding '{sch.encoding}' unsupported")
            self._cache[key] = fn
        try:
            return fn(raw.data)
        except Exception as exc:  # noqa: BLE001
            raise BagReadError(f"{raw.topic}: message at {raw.log_time} ns does not decode as "
                               f"'{sch.name}': {_describe(exc)}") from None
