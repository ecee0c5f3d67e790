"""Repair a bag whose recorder was killed: rebuild the MCAP summaries and ``metadata.yaml``.

A recorder killed with SIGKILL leaves its last file without summary and footer (and maybe
a half-written chunk at the end), and ``metadata.yaml`` missing or out of date. Every
complete chunk is still in the file. :func:`reindex_bag` reads each file up to its last
complete record, rewrites the files that lack a footer (a temporary file, then an atomic
rename; the original is kept as ``<file>.orig`` unless ``keep_original=False``) and writes
``metadata.yaml`` from what the files really hold.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

from mcap.records import Channel, Footer, Message, Schema
from mcap.writer import CompressionType, Writer

from exo_ros.bag.provenance import provenance
from exo_ros.bag.reader import BagReadError, _check_magic, _natural_key, iter_records
from exo_ros.bag.writer import (
    METADATA_FILE,
    FileInfo,
    TopicInfo,
    bag_metadata,
    library_string,
    write_metadata_file,
)


@dataclass
class FileReport:
    """What reindexing found in one file."""

    path: Path
    rewritten: bool
    messages: int
    info: FileInfo
    topics: dict[str, TopicInfo] = field(default_factory=dict)


def _scan_and_copy(path: Path, dest: Path | None) -> FileReport:
    """Read ``path`` up to its last complete record; copy its data to ``dest`` if given."""
    info = FileInfo(path.name)
    topics: dict[str, TopicInfo] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    writer: Writer | None = None
    fh = None
    out_schema: dict[int, int] = {}
    out_channel: dict[int, int] = {}
    footer = False
    if dest is not None:
        fh = open(dest, "wb")
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="ros2", library=library_string())
    try:
        for rec in iter_records(path, strict=False):
            if isinstance(rec, Schema):
                schemas[rec.id] = rec
                if writer is not None and rec.id not in out_schema:
                    out_schema[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
                sch = schemas.get(rec.schema_id)
                if rec.topic not in topics:
                    topics[rec.topic] = TopicInfo(
                        rec.topic, sch.name if sch else "",
                        rec.metadata.get("offered_qos_profiles", ""),
                        rec.metadata.get("topic_type_hash", ""),
                    )
                if writer is not None and rec.id not in out_channel:
                    out_channel[rec.id] = writer.register_channel(
                        rec.topic, rec.message_encoding, out_schema.get(rec.schema_id, 0),
                        dict(rec.metadata),
                    )
            elif isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is None:
                    continue
                info.add(rec.log_time)
                topics[ch.topic].message_count += 1
                if writer is not None:
                    writer.add_message(out_channel[rec.channel_id], rec.log_time, rec.data,
                                       rec.publish_time, rec.sequence)
            elif isinstance(rec, Footer):
                footer = True
        if writer is not None:
            writer.finish()
            fh.flush()
            os.fsync(fh.fileno())
    finally:
        if fh is not None:
            fh.close()
    return FileReport(path, not footer, info.message_count, info, topics)


def _old_custom_data(bag_dir: Path) -> dict[str, str]:
    """``custom_data`` of the bag's existing ``metadata.yaml`` (e.g. the writer's version)."""
    import yaml

    try:
        doc = yaml.safe_load((bag_dir / METADATA_FILE).read_text(encoding="utf-8"))
        custom = doc["rosbag2_bagfile_information"].get("custom_data") or {}
        return {str(k): str(v) for k, v in dict(custom).items()}
    except Exception:  # noqa: BLE001 - missing or unreadable: start afresh
        return {}


def has_footer(path: Path) -> bool:
    """True if the MCAP file ends with a footer and the closing magic bytes."""
    from mcap.reader import make_reader

    try:
        with open(path, "rb") as fh:
            make_reader(fh).get_summary()
        return True
    except Exception:  # noqa: BLE001 - any failure means: no usable footer
        return False


def reindex_bag(bag_dir: str | Path, keep_original: bool = True) -> list[FileReport]:
    """Rebuild the summaries of truncated files and ``metadata.yaml`` of a bag directory.

    Parameters
    ----------
    bag_dir : str or pathlib.Path
        The bag directory (its ``*.mcap`` files are taken in natural order).
    keep_original : bool
        Keep each rewritten file's original as ``<file>.orig``.

    Returns
    -------
    list of FileReport
        One per file.

    Raises
    ------
    BagReadError
        If the directory holds no MCAP files or a file is not MCAP.
    """
    bag_dir = Path(bag_dir)
    if not bag_dir.is_dir():
        raise BagReadError(f"{bag_dir}: not a bag directory")
    files = sorted(bag_dir.glob("*.mcap"), key=_natural_key)
    if not files:
        raise BagReadError(f"{bag_dir}: no .mcap files to reindex")
    reports: list[FileReport] = []
    for path in files:
        _check_magic(path)
        if has_footer(path):
            reports.append(_scan_and_copy(path, None))
            continue
        tmp = path.with_name(path.name + ".reindex.tmp")
        report = _scan_and_copy(path, tmp)
        if keep_original:
            os.replace(path, path.with_name(path.name + ".orig"))
        os.replace(tmp, path)
        report.rewritten = True
        reports.append(report)
    topics: dict[str, TopicInfo] = {}
    for r in reports:
        for name, t in r.topics.items():
            agg = topics.setdefault(name, TopicInfo(t.name, t.type, t.offered_qos_profiles,
                                                    t.type_description_hash))
            agg.message_count += t.message_count
    custom = _old_custom_data(bag_dir)
    p = provenance()
    custom["reindexed_by"] = (f"exo-bag reindex, exo-stack {p['exo_stack_version']} "
                              f"({p['exo_stack_commit']})")
    meta = bag_metadata(topics.values(), [r.info for r in reports], custom)
    write_metadata_file(bag_dir, meta)
    return reports


def describe(reports: list[FileReport]) -> str:
    """One line per file: messages kept, and whether it was rewritten."""
    lines = []
    for r in reports:
        state = "rebuilt summary" if r.rewritten else "intact"
        lines.append(f"{r.path.name}: {r.messages} messages ({state})")
    return "\n".join(lines)


__all__ = ["FileReport", "describe", "has_footer", "reindex_bag"]
