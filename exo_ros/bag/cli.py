"""``exo-bag``: inspect, export, evaluate and repair recorded sessions.

Commands::

    exo-bag info BAG [--json] [--fast]        duration, start/end, topics: type, count, rate
    exo-bag export BAG -o DIR [--topic T ...] one CSV per topic, flattened fields
    exo-bag metrics BAG [--json]              RMSE, IAE, ME, AE per joint; overshoot, rise,
                                              settling for a step reference
    exo-bag report BAG -o DIR [--format md|html]
    exo-bag reindex BAG                       repair a bag whose recorder was SIGKILLed
    exo-bag add-tf BAG [-o OUT]               add /tf, /tf_static derived from /joint_states

``BAG`` is a bag directory (with ``metadata.yaml``) or one ``.mcap`` file. Errors with the
input (missing, foreign, truncated, corrupt) print one ``exo-bag: error: ...`` line and
exit with status 1; usage errors exit with 2.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from exo_ros.bag.reader import Bag, BagReadError, BagSummary

EXIT_OK = 0
EXIT_ERROR = 1


def _time_text(ns: int | None) -> str:
    if ns is None:
        return "—"
    stamp = datetime.fromtimestamp(ns * 1e-9, tz=UTC).strftime("%b %d %Y %H:%M:%S.%f")
    return f"{stamp} ({ns * 1e-9:.9f})"


def _rate(t: Any, bag_duration_s: float) -> float | None:
    """Mean rate of a topic: over its own span when known, else over the bag's.

    None (undefined) when several messages share one log time, e.g. the start-up
    ``/parameter_events`` of a sim-time bag, all logged at t = 0 before the first ``/clock``.
    """
    if t.first_ns is not None and t.last_ns is not None and t.count > 1:
        span = (t.last_ns - t.first_ns) * 1e-9
        return (t.count - 1) / span if span > 0 else None
    return t.count / bag_duration_s if bag_duration_s > 0 else 0.0


def info_dict(s: BagSummary) -> dict[str, Any]:
    """Bag summary as plain data (for ``--json``)."""
    dur = s.duration_s
    return {
        "path": str(s.path),
        "files": [str(f) for f in s.files],
        "size_bytes": s.size_bytes,
        "storage": s.storage,
        "duration_s": dur,
        "start_ns": s.start_ns,
        "end_ns": s.end_ns,
        "message_count": s.message_count,
        "truncated_files": [str(f) for f in s.truncated],
        "topics": [
            {"name": t.name, "type": t.type, "count": t.count, "rate_hz": _rate(t, dur)}
            for t in sorted(s.topics.values(), key=lambda t: t.name)
        ],
    }


def info_text(s: BagSummary) -> str:
    """Human-readable summary, laid out like ``ros2 bag info``."""
    d = info_dict(s)
    lines = [
        f"Files:             {', '.join(Path(f).name for f in d['files'])}",
        f"Bag size:          {s.size_bytes / 1024:.1f} KiB",
        f"Storage id:        {s.storage}",
        f"Duration:          {d['duration_s']:.9f}s",
        f"Start:             {_time_text(s.start_ns)}",
        f"End:               {_time_text(s.end_ns)}",
        f"Messages:          {s.message_count}",
        "Topic information:",
    ]
    width = max((len(t["name"]) for t in d["topics"]), default=0)
    for t in d["topics"]:
        lines.append(f"  {t['name']:<{width}}  {t['type']:<36} count {t['count']:>9}"
                     + ("  rate          - (one log time)" if t["rate_hz"] is None
                        else f"  rate {t['rate_hz']:10.2f} Hz"))
    return "\n".join(lines)


def _jsonable(v: float) -> float | None:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def cmd_info(args: argparse.Namespace) -> int:
    s = Bag(args.bag).summary(scan=not args.fast)
    print(json.dumps(info_dict(s), indent=2) if args.json else info_text(s))
    if s.truncated:
        raise BagReadError(
            "truncated (no summary, recording interrupted): "
            + ", ".join(str(f) for f in s.truncated) + "; run 'exo-bag reindex' to repair it"
        )
    return EXIT_OK


def cmd_export(args: argparse.Namespace) -> int:
    from exo_ros.bag.export import export_csv

    files = export_csv(Bag(args.bag), args.output, args.topic or None)
    for f in files:
        print(f)
    if not files:
        print("exo-bag: no messages to export", file=sys.stderr)
    return EXIT_OK


def cmd_metrics(args: argparse.Namespace) -> int:
    from exo_ros.bag.analysis import METRIC_NAMES, load_session, session_metrics
    from exo_ros.bag.report import METRIC_HEADERS, metrics_notes, metrics_rows

    metrics = session_metrics(load_session(Bag(args.bag)))
    if args.json:
        out = {}
        for j, m in metrics.items():
            d = {k: _jsonable(v) for k, v in m.items()}
            # JSON has no infinity: name the metrics that were not reached within the record
            d["not_reached"] = [k for k, v in m.items()
                                if isinstance(v, float) and math.isinf(v)]
            out[j] = d
        print(json.dumps(out, indent=2))
        return EXIT_OK
    headers = ["joint"] + [METRIC_HEADERS[k] for k in METRIC_NAMES]
    rows = metrics_rows(metrics)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths, strict=True)))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)))
    for note in metrics_notes(metrics):
        print(note)
    return EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from exo_ros.bag.analysis import load_session, session_metrics
    from exo_ros.bag.report import write_report

    bag = Bag(args.bag)
    session = load_session(bag)
    page = write_report(session, session_metrics(session), args.output,
                        Path(args.bag).resolve().name, args.format)
    print(page)
    return EXIT_OK


def cmd_reindex(args: argparse.Namespace) -> int:
    from exo_ros.bag.reindex import describe, reindex_bag

    reports = reindex_bag(args.bag, keep_original=not args.no_backup)
    print(describe(reports))
    print(f"wrote {Path(args.bag) / 'metadata.yaml'}")
    return EXIT_OK


def cmd_add_tf(args: argparse.Namespace) -> int:
    from exo_ros.bag.tf import add_tf

    path, deriver = add_tf(args.bag, args.output, keep_original=not args.no_backup,
                           force=args.force)
    print(f"{path}: {deriver.derived} /tf messages from /joint_states"
          + (f", {deriver.skipped} joint states skipped ({deriver.last_error})"
             if deriver.skipped else ""))
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``exo-bag``."""
    ap = argparse.ArgumentParser(prog="exo-bag", description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="command", required=True)
    p = sub.add_parser("info", help="summary of a bag")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.add_argument("--fast", action="store_true",
                   help="trust the summaries (no per-topic rates over the topic's own span); "
                        "do not decompress and CRC-check every chunk")
    p.set_defaults(func=cmd_info)
    p = sub.add_parser("export", help="topics to CSV")
    p.add_argument("bag")
    p.add_argument("-o", "--output", default="csv", help="output directory (default ./csv)")
    p.add_argument("--topic", action="append", help="only this topic (repeatable)")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("metrics", help="per-joint tracking metrics")
    p.add_argument("bag")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_metrics)
    p = sub.add_parser("report", help="plots and a page with the metrics")
    p.add_argument("bag")
    p.add_argument("-o", "--output", default="report", help="output directory")
    p.add_argument("--format", choices=("md", "html"), default="md")
    p.set_defaults(func=cmd_report)
    p = sub.add_parser("reindex", help="rebuild summaries and metadata.yaml after a crash")
    p.add_argument("bag")
    p.add_argument("--no-backup", action="store_true",
                   help="do not keep the original of a rewritten file as <file>.orig")
    p.set_defaults(func=cmd_reindex)
    p = sub.add_parser(
        "add-tf", help="add /tf and /tf_static derived from /joint_states (old bags)",
        description="Rewrite a bag with a /tf channel (tf2_msgs/msg/TFMessage, one message per "
                    "/joint_states message, its stamp, the URDF's forward kinematics) and "
                    "/tf_static (the fixed joints), as the recorder writes them. The URDF is "
                    "the bag's /robot_description, else the packaged one of the robot whose "
                    "joint names the states carry. In place by default: the original moves "
                    "to BAG.orig.")
    p.add_argument("bag")
    p.add_argument("-o", "--output", default=None,
                   help="write the new bag to this new directory instead (BAG untouched)")
    p.add_argument("--no-backup", action="store_true",
                   help="in place: delete the original instead of keeping BAG.orig")
    p.add_argument("--force", action="store_true",
                   help="replace /tf and /tf_static channels the bag already has")
    p.set_defaults(func=cmd_add_tf)
    return ap


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``exo-bag``; returns the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BrokenPipeError:  # output piped into e.g. `head`: not an error of the bag
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return EXIT_OK
    except BagReadError as exc:
        print(f"exo-bag: error: {exc}", file=sys.stderr)
    except (OSError, ValueError) as exc:
        print(f"exo-bag: error: {exc.__class__.__name__}: {exc}", file=sys.stderr)
    except KeyboardInterrupt:
        print("exo-bag: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # noqa: BLE001 - never a traceback for the user
        print(f"exo-bag: error: unexpected {exc.__class__.__name__}: {exc}", file=sys.stderr)
    return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
