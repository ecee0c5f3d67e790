"""docs/foxglove/exo.json: current, well formed, and pointing at what the bags hold."""

from __future__ import annotations

import json
import re
from pathlib import Path

from exo_msgs_py import topics
from exo_msgs_py.convert import CONTROLLER_STATE_FIELDS
from exo_ros.foxglove_layout import layout, layout_text
from exo_ros.robot_description import robot_description
from exo_sim.kinematics import parse_urdf

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "foxglove" / "exo.json"


def _leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def test_layout_file_is_current():
    assert LAYOUT.read_text() == layout_text(), (
        "docs/foxglove/exo.json is stale: python -m exo_ros.foxglove_layout --write "
        "docs/foxglove/exo.json")


def test_every_panel_of_the_mosaic_has_a_config_and_the_tabs_cover_both_robots():
    doc = json.loads(LAYOUT.read_text())
    assert set(doc) >= {"configById", "layout", "globalVariables", "playbackConfig"}
    config = doc["configById"]
    tabs = config[doc["layout"]]["tabs"]
    assert [t["title"] for t in tabs] == ["LLE", "RAX-1"]
    used = {doc["layout"]}
    for tab in tabs:
        ids = _leaves(tab["layout"])
        used.update(ids)
        assert all(i in config for i in ids)
        kinds = {i.split("!")[0] for i in ids}
        assert kinds == {"3D", "Plot", "StateTransitions"}
    assert used == set(config)


def test_plots_read_the_controller_state_fields_of_every_joint():
    doc = layout()
    pattern = re.compile(r"^/exo/(\w+)/controller_state\.data\[(\d+)\]$")
    seen: dict[str, set[str]] = {}
    for pid, cfg in doc["configById"].items():
        if not pid.startswith("Plot!"):
            continue
        for path in cfg["paths"]:
            m = pattern.match(path["value"])
            assert m, path["value"]
            seen.setdefault(m.group(1), set()).add(CONTROLLER_STATE_FIELDS[int(m.group(2))])
    for robot in ("lle", "rax1"):
        for j in topics.joint_names(robot):
            assert seen[j] == {"reference", "feedback", "error", "output"}


def test_3d_panels_draw_the_urdf_from_the_topic_and_follow_its_root():
    config = layout()["configById"]
    for pid, robot in (("3D!lle", "lle"), ("3D!rax1", "rax1")):
        layer = config[pid]["layers"]["robot"]
        assert layer["layerId"] == "foxglove.Urdf" and layer["sourceType"] == "topic"
        assert layer["topic"] == topics.ROBOT_DESCRIPTION
        assert config[pid]["followTf"] == parse_urdf(robot_description(robot)).root
    safety = [c for k, c in config.items() if k.startswith("StateTransitions!")]
    assert all(c["paths"][0]["value"] == f"{topics.SAFETY_STATE}.data" for c in safety)
