"""Export bag topics to CSV, one file per topic, with flattened fields.

Fields are flattened to dotted column names (``header.stamp.sec``). Arrays get an index
(``data.0``), except where a message names its joints: in a message with a ``name`` or
``joint_names`` list, every array of the same length is labelled by joint
(``position.left_hip``, ``points.0.positions.left_hip``). A ``Float64MultiArray`` whose
first layout dimension carries a comma-separated label (the controller state
``t,reference,feedback,...``) gets those labels as columns (``data.reference``).
"""

from __future__ import annotations

import csv
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from exo_ros.bag.reader import Bag

NAME_FIELDS = ("name", "joint_names")


def topic_filename(topic: str) -> str:
    """``/exo/left_hip/command`` -> ``exo_left_hip_command.csv``."""
    return (topic.strip("/").replace("/", "_") or "root") + ".csv"


def _labels(msg: Any) -> list[str] | None:
    for f in NAME_FIELDS:
        names = getattr(msg, f, None)
        if isinstance(names, list) and names and all(isinstance(n, str) for n in names):
            return names
    layout = getattr(msg, "layout", None)
    if layout is not None and getattr(layout, "dim", None):
        label = layout.dim[0].label
        data = getattr(msg, "data", None)
        if "," in label and isinstance(data, list) and len(label.split(",")) == len(data):
            return label.split(",")
    return None


def flatten(msg: Any, prefix: str = "", labels: list[str] | None = None,
            out: dict[str, Any] | None = None) -> dict[str, Any]:
    """Flatten a decoded message into ``{column: value}``.

    Parameters
    ----------
    msg : decoded message
        An ``mcap_ros2`` message (fields listed in ``__slots__``).
    prefix : str
        Column prefix.
    labels : list of str, optional
        Names for arrays of matching length (inherited from the enclosing message).

    Returns
    -------
    dict
        Column name to scalar.
    """
    out = {} if out is None else out
    own = _labels(msg)
    labels = own if own is not None else labels
    for field in getattr(msg, "__slots__", ()):
        value = getattr(msg, field)
        key = f"{prefix}{field}"
        if field in NAME_FIELDS and own is not None:
            continue  # the names become column labels
        if hasattr(value, "__slots__"):
            flatten(value, key + ".", labels, out)
        elif isinstance(value, (bytes, bytearray)):
            out[key] = bytes(value).hex()
        elif isinstance(value, (list, tuple)):
            use = labels if labels is not None and len(labels) == len(value) else None
            for i, v in enumerate(value):
                sub = f"{key}.{use[i] if use else i}"
                if hasattr(v, "__slots__"):
                    flatten(v, sub + ".", labels, out)
                else:
                    out[sub] = v
        else:
            out[key] = value
    return out


def export_csv(bag: Bag, out_dir: str | Path, topics: Iterable[str] | None = None) -> list[Path]:
    """Write one CSV per topic (first column ``log_time_ns``).

    Parameters
    ----------
    bag : Bag
        Source.
    out_dir : str or pathlib.Path
        Directory for the CSV files (created).
    topics : iterable of str, optional
        Only these topics (default: all with messages).

    Returns
    -------
    list of pathlib.Path
        Written files.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict[str, Any]]] = {}
    columns: dict[str, dict[str, None]] = {}
    for raw, msg in bag.decoded(topics):
        row = {"log_time_ns": raw.log_time}
        flatten(msg, out=row)
        rows.setdefault(raw.topic, []).append(row)
        cols = columns.setdefault(raw.topic, {})
        for k in row:
            cols.setdefault(k, None)
    written = []
    for topic, topic_rows in rows.items():
        path = out_dir / topic_filename(topic)
        with open(path, "w", newline="", encoding="utf-8") as fh:
            w = csv.DictWriter(fh, fieldnames=list(columns[topic]), restval="")
            w.writeheader()
            w.writerows(topic_rows)
        written.append(path)
    return written
