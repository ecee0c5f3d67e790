"""The Foxglove layout ``docs/foxglove/exo.json``, generated from the graph's names.

Foxglove layout JSON (as Foxglove exports it): ``configById`` (panel id ``Type!suffix`` →
panel config), ``layout`` (a mosaic tree: a panel id, or ``{first, second, direction,
splitPercentage}``), ``globalVariables``, ``userNodes``, ``playbackConfig``. The root is a
``Tab`` panel with one tab per robot (LLE, RAX-1):

- a ``3D`` panel drawing the robot from ``/robot_description`` (a ``foxglove.Urdf`` layer
  with ``sourceType: topic``) posed by ``/tf`` and ``/tf_static`` (derived in the bags by
  :mod:`exo_ros.bag.tf`), following the robot's root frame;
- per joint a ``Plot`` of the reference against the position (``/exo/<joint>/controller_state``
  fields ``reference`` and ``feedback``);
- one ``Plot`` of every joint's tracking error (field ``error``) and one of the input u
  (field ``output``);
- a ``StateTransitions`` panel of ``/exo/safety_state`` (RUNNING / ESTOP / RAMP_IN).

Field indices come from :data:`exo_msgs_py.convert.CONTROLLER_STATE_FIELDS` and topic
names from :mod:`exo_msgs_py.topics`, so the layout follows the message contract::

    python -m exo_ros.foxglove_layout --write docs/foxglove/exo.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from exo_msgs_py import topics
from exo_msgs_py.convert import CONTROLLER_STATE_FIELDS

__all__ = ["layout", "main"]

#: Robots with a tab, their joints and the URDF root frame the 3D view follows.
TABS: tuple[tuple[str, str, str], ...] = (("LLE", "lle", "pelvis"), ("RAX-1", "rax1", "base_link"))
COLOURS = ("#4e98e2", "#f5774d", "#61cbff", "#f7df71", "#b59eff", "#61d68c")


def _field(joint: str, name: str) -> str:
    return f"{topics.controller_state_topic(joint)}.data[{CONTROLLER_STATE_FIELDS.index(name)}]"


def _series(value: str, label: str, colour: str) -> dict[str, Any]:
    return {"value": value, "enabled": True, "timestampMethod": "receiveTime", "label": label,
            "color": colour}


def _plot(title: str, series: list[dict[str, Any]], y_label: str) -> dict[str, Any]:
    return {"title": title, "paths": series, "showXAxisLabels": True, "showYAxisLabels": True,
            "showLegend": True, "legendDisplay": "floating", "showPlotValuesInLegend": True,
            "isSynced": True, "xAxisVal": "timestamp", "yAxisLabel": y_label,
            "sidebarDimension": 240}


def _stack(ids: list[str], direction: str = "column") -> Any:
    """A mosaic tree of ``ids`` split evenly along ``direction``."""
    if len(ids) == 1:
        return ids[0]
    half = len(ids) // 2
    return {"first": _stack(ids[:half], direction), "second": _stack(ids[half:], direction),
            "direction": direction, "splitPercentage": 100.0 * half / len(ids)}


def _tab(title: str, robot: str, root: str, config: dict[str, Any]) -> dict[str, Any]:
    key = robot.replace("_", "")
    joints = topics.joint_names(robot)
    three_d = f"3D!{key}"
    config[three_d] = {
        "followTf": root,
        "followMode": "follow-pose",
        "scene": {"transforms": {"showLabel": True, "axisScale": 0.5}},
        "cameraState": {"distance": 2.5 if robot == "lle" else 4.0, "perspective": True,
                        "phi": 70.0, "thetaOffset": 60.0, "targetOffset": [0.0, 0.0, -0.4],
                        "fovy": 45.0, "near": 0.01, "far": 100.0},
        "transforms": {},
        "topics": {},
        "layers": {
            "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "label": "Grid",
                     "visible": True, "frameLocked": True, "size": 4, "divisions": 8,
                     "lineWidth": 1, "color": "#248eff80", "position": [0, 0, -1.0],
                     "rotation": [0, 0, 0], "order": 1},
            "robot": {"layerId": "foxglove.Urdf", "instanceId": "robot",
                      "label": f"{title} ({topics.ROBOT_DESCRIPTION})", "visible": True,
                      "sourceType": "topic", "topic": topics.ROBOT_DESCRIPTION,
                      "framePrefix": "", "displayMode": "visual", "order": 2},
        },
    }
    plots = []
    for j in joints:
        pid = f"Plot!{key}{j.replace('_', '')}"
        config[pid] = _plot(f"{j}: reference vs position (rad)", [
            _series(_field(j, "reference"), f"{j} reference r", COLOURS[1]),
            _series(_field(j, "feedback"), f"{j} position y", COLOURS[0]),
        ], "rad")
        plots.append(pid)
    err = f"Plot!{key}error"
    config[err] = _plot("tracking error e = r - y (rad)", [
        _series(_field(j, "error"), j, COLOURS[k % len(COLOURS)]) for k, j in enumerate(joints)
    ], "rad")
    u = f"Plot!{key}input"
    config[u] = _plot("input u (V; RAX-1 linear: u)", [
        _series(_field(j, "output"), j, COLOURS[k % len(COLOURS)]) for k, j in enumerate(joints)
    ], "V")
    safety = f"StateTransitions!{key}safety"
    config[safety] = {"paths": [{"value": f"{topics.SAFETY_STATE}.data",
                                 "timestampMethod": "receiveTime",
                                 "label": "safety state"}],
                      "isSynced": True, "showPoints": True}
    right = _stack(plots + [err, u])
    left = {"first": three_d, "second": safety, "direction": "column", "splitPercentage": 85.0}
    return {"title": title, "layout": {"first": left, "second": right, "direction": "row",
                                       "splitPercentage": 45.0}}


def layout() -> dict[str, Any]:
    """The layout as a JSON-ready dict."""
    config: dict[str, Any] = {}
    tabs = [_tab(title, robot, root, config) for title, robot, root in TABS]
    config["Tab!robots"] = {"activeTabIdx": 0, "tabs": tabs}
    return {"configById": config, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": "Tab!robots"}


def layout_text() -> str:
    """The layout file's text."""
    return json.dumps(layout(), indent=2) + "\n"


def main(argv: list[str] | None = None) -> int:
    """``python -m exo_ros.foxglove_layout [--write FILE]``: print or write the layout."""
    ap = argparse.ArgumentParser(prog="python -m exo_ros.foxglove_layout",
                                 description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path, metavar="FILE", help="write the layout to FILE")
    args = ap.parse_args(argv)
    if args.write is None:
        sys.stdout.write(layout_text())
        return 0
    args.write.parent.mkdir(parents=True, exist_ok=True)
    args.write.write_text(layout_text(), encoding="utf-8")
    print(args.write)
    return 0


if __name__ == "__main__":
    sys.exit(main())
