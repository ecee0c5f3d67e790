"""Stick figures of the LLE drawn from a bag's ``/tf`` and ``/tf_static`` alone.

Reads the bag with rosbags (not our reader), chains the recorded transforms from ``pelvis``
to every link and draws the legs in the sagittal plane (x forward, z up) at evenly spaced
times, shifted to the right with time, plus the path of each ankle. This is what a viewer
(Foxglove, RViz) draws from the same channels, without the viewer.

``docs/figures/lle_tf_gait.png`` was made from the "after" bag of::

    pip install '.[gait]'                       # gaitutils' normal gait data
    exo-demo --gait-file normal --stride-time 2
    python scripts/tf_figure.py bags/demo_lle_<time>/after -o docs/figures/lle_tf_gait.png
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def _matrix(tr) -> np.ndarray:
    from exo_sim.kinematics import quaternion_matrix

    r, t = tr.transform.rotation, tr.transform.translation
    m = np.eye(4)
    m[:3, :3] = quaternion_matrix([r.x, r.y, r.z, r.w])
    m[:3, 3] = [t.x, t.y, t.z]
    return m


def read_link_origins(bag: Path, root: str = "pelvis") -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Times (s from the first /tf) and each link's origin in ``root`` (n, 3), from the bag's
    /tf and /tf_static."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    static: dict[str, tuple[str, np.ndarray]] = {}
    times: list[int] = []
    frames: list[dict[str, tuple[str, np.ndarray]]] = []
    with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_KILTED)) as reader:
        conns = [c for c in reader.connections if c.topic in ("/tf", "/tf_static")]
        if not any(c.topic == "/tf" for c in conns):
            raise SystemExit(f"{bag}: no /tf (record with the recorder, or exo-bag add-tf)")
        for conn, t, raw in reader.messages(connections=conns):
            msg = reader.deserialize(raw, conn.msgtype)
            local = {tr.child_frame_id: (tr.header.frame_id, _matrix(tr))
                     for tr in msg.transforms}
            if conn.topic == "/tf_static":
                static.update(local)
            else:
                times.append(t)
                frames.append(local)
    origins: dict[str, list[np.ndarray]] = {}
    for local in frames:
        tree = {**static, **local}
        for link in tree:
            m, k = np.eye(4), link
            while k != root:
                parent, step = tree[k]
                m = step @ m
                k = parent
            origins.setdefault(link, []).append(m[:3, 3])
    t = (np.array(times) - times[0]) * 1e-9
    return t, {k: np.array(v) for k, v in origins.items()}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bag", type=Path)
    ap.add_argument("-o", "--output", type=Path, default=Path("lle_tf_gait.png"))
    ap.add_argument("--snapshots", type=int, default=11)
    ap.add_argument("--spacing", type=float, default=1.0, help="m per second of time")
    args = ap.parse_args(argv)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t, o = read_link_origins(args.bag)
    fig, ax = plt.subplots(figsize=(13, 4.2))
    colours = {"left": "tab:blue", "right": "tab:orange"}
    for i in np.linspace(0, len(t) - 1, args.snapshots).astype(int):
        dx = args.spacing * t[i]
        for side, c in colours.items():
            pts = np.array([o[f"{side}_thigh"][i], o[f"{side}_shank"][i], o[f"{side}_ankle"][i]])
            ax.plot(pts[:, 0] + dx, pts[:, 2], "-o", color=c, ms=3, lw=2,
                    alpha=0.9 if side == "left" else 0.6)
        ax.text(dx, 0.05, f"{t[i]:.1f} s", ha="center", fontsize=8)
    for side, c in colours.items():
        a = o[f"{side}_ankle"]
        ax.plot(a[:, 0] + args.spacing * t, a[:, 2], color=c, lw=0.8, ls=":",
                label=f"{side} ankle path")
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, forward; snapshots shifted by time)")
    ax.set_ylabel("z (m)")
    ax.set_title(f"LLE drawn from the bag's /tf and /tf_static only ({len(t)} /tf messages; "
                 "blue left leg, orange right)", fontsize=10)
    ax.set_ylim(-0.95, 0.15)
    ax.legend(loc="lower right", fontsize=8)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    args.output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.output, dpi=100)
    print(args.output)
    return 0


if __name__ == "__main__":
    sys.exit(main())
