"""Tests of ``exo-launch`` (exo_ros/launcher.py).

Three layers:

* pure: config parsing and validation, command construction (no processes, no ROS);
* process management with tiny dummy nodes (real processes, real signals): the dummies are
  Python scripts installed under the node executable names in a temporary ``--bin-dir``,
  so the real ``exo-launch`` CLI is exercised end to end: log prefixing, Ctrl-C forwarding,
  escalation to SIGTERM/SIGKILL, dead-node report, grandchild and parent-death cleanup;
* a real launch of the LLE graph (D's nodes over DDS, isolated by tests/conftest.py).
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_msgs_py import topics
from exo_ros import launcher
from exo_ros.launcher import (
    CONFIG_DIR,
    NodeSpec,
    apply_overrides,
    bundled_configs,
    format_param_value,
    graph_commands,
    load_config,
    node_command,
    parse_config,
)
from exo_sim.errors import ConfigError

BIN = Path(sys.executable).parent
EXO_LAUNCH = str(BIN / "exo-launch")
READY_CONFIGS = ("lle_gait", "rax1_rotation", "rax1_abduction", "rax1_flexion")


# ---------------------------------------------------------------------------------------------
# pure: bundled configs and gains files
# ---------------------------------------------------------------------------------------------


def test_every_ready_config_is_bundled_and_valid() -> None:
    configs = bundled_configs()
    assert set(READY_CONFIGS) <= set(configs)
    for name in READY_CONFIGS:
        cfg = load_config(name)
        names = [n.name for n in cfg.nodes]
        assert names[0] == "plant_sim"
        assert "trajectory" in names
        robot = cfg.global_parameters["robot"]
        joints = topics.ROBOT_JOINTS[robot]
        assert sorted(n for n in names if n.startswith("pid_")) == sorted(
            f"pid_{j}" for j in joints
        )
        for spec in cfg.nodes:
            assert spec.params_files and all(p.is_file() for p in spec.params_files)
            if spec.executable == "pid_controller":
                assert spec.name == f"pid_{spec.parameters['joint']}"


def test_lle_gait_config_content() -> None:
    cfg = load_config("lle_gait")
    assert cfg.global_parameters == {"robot": "lle", "rate_hz": 1000.0, "mode": "lockstep"}
    traj = next(n for n in cfg.nodes if n.name == "trajectory")
    assert traj.parameters["mode"] == "gait"  # node value overrides the global stepping mode
    assert traj.parameters["gait_freq"] == pytest.approx(math.pi)
    assert cfg.recorder.executable == "recorder" and not cfg.recorder.required


@pytest.mark.parametrize(
    ("name", "exercise"),
    [("rax1_rotation", "rotation"), ("rax1_abduction", "abduction"), ("rax1_flexion", "flexion")],
)
def test_rax1_exercise_configs(name: str, exercise: str) -> None:
    cfg = load_config(name)
    traj = next(n for n in cfg.nodes if n.name == "trajectory")
    assert traj.parameters["mode"] == "exercise"
    assert traj.parameters["exercise"] == exercise
    assert traj.parameters["range_deg"] == [0.0, 90.0]
    assert traj.parameters["freq_hz"] == 0.25


def _ros_params(path: Path) -> dict:
    return yaml.safe_load(path.read_text())["/**"]["ros__parameters"]


def test_lle_gains_are_table8_through_from_filtered() -> None:
    """lle_abbo_gains.yaml = paper 001 Table 8 converted by PIDGains.from_filtered, exactly."""
    from exo_sim.pid import PIDGains

    table8 = {"hip": (0.633, 3.8251, 6.9418, 38.6768), "knee": (0.3141, 1.3625, 2.7641, 68.1906)}
    params = _ros_params(CONFIG_DIR / "lle_abbo_gains.yaml")
    for joint in ("left_hip", "left_knee", "right_hip", "right_knee"):
        expected = PIDGains.from_filtered(*table8[joint.split("_")[1]]).as_array()
        got = np.array([params["gains"][joint][g] for g in ("kp", "ki", "kd", "b", "c", "n")])
        np.testing.assert_array_equal(got, expected)
    assert (params["u_min"], params["u_max"]) == (-12.0, 12.0)


def test_rax1_gains_are_abc_iae_tables_6_7() -> None:
    params = _ros_params(CONFIG_DIR / "rax1_abc_gains.yaml")
    assert params["gains"]["j1"] == {
        "kp": 10.0, "ki": 9.9485, "kd": 5.8094, "b": 0.9521, "c": 0.9198, "n": 100.0
    }  # fmt: skip
    assert params["gains"]["j2"] == {
        "kp": 7.229, "ki": 10.0, "kd": 0.5594, "b": 0.9999, "c": 0.7415, "n": 200.0
    }  # fmt: skip
    from exo_sim.pid import PIDGains

    for joint in ("j1", "j2"):  # inside the validator's bounds
        values = [params["gains"][joint][g] for g in ("kp", "ki", "kd", "b", "c", "n")]
        PIDGains.from_array(values, joint)


# ---------------------------------------------------------------------------------------------
# pure: command construction
# ---------------------------------------------------------------------------------------------


def test_node_command_layout(tmp_path: Path) -> None:
    f1, f2 = tmp_path / "a.yaml", tmp_path / "b.yaml"
    spec = NodeSpec(
        name="pid_j1",
        executable="pid_controller",
        parameters={"joint": "j1", "rate_hz": 500.0, "flag": True, "n": 3, "v": [1.0, 2.5]},
        params_files=(f1, f2),
        remappings=(("/joint_states", "/sim/joint_states"),),
        arguments=("--executor", "single"),
    )
    cmd = node_command(spec, bin_dir="/opt/x/bin")
    assert cmd == [
        "/opt/x/bin/pid_controller", "--executor", "single", "--ros-args", "-r", "__node:=pid_j1",
        "--params-file", str(f1), "--params-file", str(f2),
        "-p", "joint:=j1", "-p", "rate_hz:=500.0", "-p", "flag:=true", "-p", "n:=3",
        "-p", "v:=[1.0, 2.5]",
        "-r", "/joint_states:=/sim/joint_states",
    ]  # fmt: skip


def test_global_parameters_merged_and_node_overrides() -> None:
    cfg = parse_config(
        {
            "global": {"robot": "rax1", "rate_hz": 200, "mode": "realtime"},
            "nodes": {
                "plant_sim": {"parameters": {"rate_hz": 100.0, "initial_positions": [0.1, 0.2]}},
                "pid_j2": {"executable": "pid_controller", "parameters": {"joint": "j2"}},
            },
        }
    )
    plant, pid = cfg.nodes
    assert plant.executable == "plant_sim"  # default: the node name
    assert plant.parameters == {
        "robot": "rax1", "rate_hz": 100.0, "mode": "realtime", "initial_positions": [0.1, 0.2]
    }  # fmt: skip
    assert pid.parameters["rate_hz"] == 200 and pid.parameters["joint"] == "j2"


def test_nested_parameters_flatten_to_dotted_names() -> None:
    cfg = parse_config(
        {
            "nodes": {
                "pid_left_hip": {
                    "executable": "pid_controller",
                    "parameters": {"joint": "left_hip", "gains": {"left_hip": {"kp": 2.0}}},
                }
            }
        }
    )
    assert cfg.nodes[0].parameters == {"joint": "left_hip", "gains.left_hip.kp": 2.0}


def test_record_adds_recorder_first() -> None:
    cfg = load_config("rax1_flexion")
    plain = graph_commands(cfg, "/b")
    recorded = graph_commands(cfg, "/b", record=True)
    assert len(recorded) == len(plain) + 1
    spec, cmd = recorded[0]
    assert spec.name == "recorder" and cmd[0] == "/b/recorder"
    assert "time_source:=sim" in cmd


def _recorder_params_of(cmd: list[str], tmp_path: Path) -> dict:
    """The parameters the ``recorder`` node of ``cmd`` gets, as rclpy reads them: every
    ``--params-file`` and ``-p`` of the command line, merged in order into one file."""
    from rclpy.parameter import parameter_dict_from_yaml_file, parameter_value_to_python

    merged: dict = {}
    args = cmd[cmd.index("--ros-args") + 1:]
    for i, a in enumerate(args):
        if a == "--params-file":
            for k, v in parameter_dict_from_yaml_file(
                args[i + 1], use_wildcard=True, target_nodes=["recorder"]
            ).items():
                merged[k] = parameter_value_to_python(v.value)
        elif a == "-p":
            name, _, text = args[i + 1].partition(":=")
            f = tmp_path / "one_p.yaml"
            f.write_text(f"recorder:\n  ros__parameters:\n    {name}: {text}\n")
            (v,) = parameter_dict_from_yaml_file(str(f), target_nodes=["recorder"]).values()
            merged[name] = parameter_value_to_python(v.value)
    return merged


def test_composed_record_hosts_the_recorder(tmp_path: Path) -> None:
    """``--composed --record``: no recorder process; the host records
    (``control_host.record``) with the very parameters the standalone recorder gets, and
    waits for the recorder's stop allowance (it finishes the bag when it stops)."""
    from exo_ros.graph_commands import composed_commands

    cfg = load_config("lle_gait", ["recorder.parameters.bag_name=b1"])
    cmds = composed_commands(cfg, tmp_path, "/bin", record=True)
    assert [spec.name for spec, _ in cmds] == ["control_host"]
    host, cmd = cmds[0]
    assert "/bin/recorder" not in cmd
    files = [cmd[i + 1] for i, a in enumerate(cmd) if a == "--params-file"]
    doc = yaml.safe_load(Path(files[-1]).read_text())
    assert doc["control_host"]["ros__parameters"] == {"record": True}
    (standalone_spec, standalone), *_ = graph_commands(cfg, "/bin", record=True)
    assert standalone_spec.name == "recorder"
    params = _recorder_params_of(cmd, tmp_path)
    assert params == _recorder_params_of(standalone, tmp_path)
    assert params["output_dir"] == "bags" and params["bag_name"] == "b1"
    assert host.sigint_timeout >= cfg.recorder.sigint_timeout
    # without --record: no recorder anywhere
    plain = composed_commands(cfg, tmp_path, "/bin")
    doc = yaml.safe_load(Path(plain[-1][1][-1]).read_text())
    assert "recorder" not in doc and doc["control_host"]["ros__parameters"] == {}


def test_composed_record_refuses_what_the_host_cannot_run(tmp_path: Path) -> None:
    from exo_ros.graph_commands import composed_commands

    cfg = load_config("lle_gait", ["recorder.remappings={/a: /b}"])
    with pytest.raises(ConfigError, match="recorder.remappings"):
        composed_commands(cfg, tmp_path, record=True)
    other = tmp_path / "rec.yaml"
    other.write_text("/**: {ros__parameters: {rate_hz: 500.0}}\n")
    cfg = load_config("lle_gait", [f"recorder.params_file={other}"])
    with pytest.raises(ConfigError, match="recorder.params_file .* /\\*\\*"):
        composed_commands(cfg, tmp_path, record=True)
    own = tmp_path / "rec_own.yaml"
    own.write_text("recorder: {ros__parameters: {chunk_size_kb: 64}}\n")
    cfg = load_config("lle_gait", [f"recorder.params_file={own}"])
    (_, cmd), = composed_commands(cfg, tmp_path, record=True)
    assert str(own) in cmd


def test_overrides_set_nested_values() -> None:
    data = {"global": {"rate_hz": 1000.0}, "nodes": {"plant_sim": None}}
    apply_overrides(
        data, ["global.rate_hz=500", "nodes.plant_sim.parameters.duration=2.5", "global.x=abc"]
    )
    assert data["global"] == {"rate_hz": 500, "x": "abc"}
    assert data["nodes"]["plant_sim"] == {"parameters": {"duration": 2.5}}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        apply_overrides(data, ["global.rate_hz"])
    with pytest.raises(ConfigError, match="cannot set inside global.rate_hz"):
        apply_overrides(data, ["global.rate_hz.x=1"])


scalars = st.one_of(
    st.booleans(),
    st.integers(min_value=-(2**62), max_value=2**62),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(
        alphabet=st.characters(codec="utf-8", exclude_categories=("Cs", "Cc", "Zl", "Zp")),
        min_size=1,
        max_size=20,
    ).filter(lambda s: s.strip() == s),
)


@settings(deadline=None, max_examples=100)  # no per-example deadline on a busy machine
@given(
    value=st.one_of(
        scalars, st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=5)
    )
)
def test_format_param_value_round_trips_through_yaml(value: object) -> None:
    """rcl parses ``-p name:=value`` as YAML: the type and the value must survive."""
    text = format_param_value(value)  # type: ignore[arg-type]
    back = yaml.safe_load(text)
    assert type(back) is type(value)
    assert back == value


@pytest.mark.parametrize(
    ("value", "text"),
    [(1000.0, "1000.0"), (1e-05, "1.0e-05"), (True, "true"), ("lle", "lle"), ("true", "'true'"),
     ("10", "'10'"), ("", "''"), ("a b", "a b"), ("x: y", "'x: y'"), ([1, 2], "[1, 2]"),
     (["a", "b"], "[a, b]")],
)  # fmt: skip
def test_format_param_value_examples(value: object, text: str) -> None:
    assert format_param_value(value) == text  # type: ignore[arg-type]


#: A node that declares every parameter it is given and prints them as rcl typed them.
PARAM_PROBE = textwrap.dedent(
    """\
    import json, sys
    import rclpy
    from rclpy.node import Node
    rclpy.init(args=sys.argv)
    node = Node("probe", automatically_declare_parameters_from_overrides=True)
    out = {}
    for name, p in node.get_parameters_by_prefix("").items():
        if name != "use_sim_time":
            v = p.value
            if hasattr(v, "tolist") or isinstance(v, (list, tuple)):
                v = list(v.tolist() if hasattr(v, "tolist") else v)
            out[name] = [p.type_.name, v]
    print(json.dumps(out))
    node.destroy_node()
    rclpy.shutdown()
    """
)

#: Strings rcl would type otherwise if unquoted (its get_value: the YAML 1.1 bool words,
#: strtol base 0, strtod) and ordinary ones; and a fixed sample of numeric-looking noise.
TRICKY_STRINGS = [
    "nan", "NaN", "inf", "-inf", "Infinity", "nan(1)", ".nan", "+.inf", "1e5", "1E-3", "0x10",
    "0X1p3", "010", "-5", "+5", " 5", "5 ", "1_000", "yes", "Y", "n", "On", "OFF", "True",
    "true", "no", "null", "~", "", "info", "nano", "lle", "a b", "/tmp/x.npz", "gait",
    "x: y", "#c", "- a", "[1]", "{a: 1}", "'q'", '"q"', "0", "0.5", ".5", "5.", "e5",
]
_rng = __import__("random").Random(20261218)
TRICKY_STRINGS += sorted({"".join(_rng.choice("0123456789eExXaAnNiIfF.+- _")
                                  for _ in range(_rng.randint(1, 6))) for _ in range(300)}
                         - set(TRICKY_STRINGS))


def _probe(tmp_path: Path, args: list[str]) -> dict:
    script = tmp_path / "probe.py"
    script.write_text(PARAM_PROBE)
    res = subprocess.run([sys.executable, str(script), *args], capture_output=True, text=True,
                         timeout=120, check=False)
    assert res.returncode == 0, res.stderr[-3000:]
    return json.loads(res.stdout.strip().splitlines()[-1])


def _expected(value: object) -> list:
    kind = {bool: "BOOL", int: "INTEGER", float: "DOUBLE", str: "STRING"}
    if isinstance(value, list):
        return [kind[type(value[0])] + "_ARRAY", value]
    return [kind[type(value)], value]


@pytest.mark.parametrize("how", ["-p", "params_file"])
def test_parameters_reach_a_node_with_their_types(tmp_path: Path, how: str) -> None:
    """What the launcher renders (``-p name:=value`` of :func:`node_command`, the params
    file of ``--composed``) is what a real rclpy node reads back, type and value: a config
    string stays a string even where rcl would read it unquoted as a number or a bool."""
    from exo_ros.graph_commands import write_params_file

    values: dict[str, object] = {f"s{i}": v for i, v in enumerate(TRICKY_STRINGS)}
    values.update({
        "b_true": True, "b_false": False, "i_zero": 0, "i_neg": -3, "i_big": 2**62,
        "f_1e5": 1e5, "f_small": 1e-05, "f_1000": 1000.0, "f_neg": -0.25, "f_big": 1e16,
        "l_str": ["nan", "1e5", "lle", "yes"], "l_float": [1.0, 2.5, 1e-7], "l_int": [1, -2],
        "l_bool": [True, False],
    })  # fmt: skip
    if how == "-p":
        spec = NodeSpec(name="probe", executable="probe", parameters=values)  # type: ignore[arg-type]
        args = node_command(spec, tmp_path)[1:]
    else:
        path = write_params_file(tmp_path / "p.yaml", {"probe": values})
        args = ["--ros-args", "--params-file", str(path)]
    got = _probe(tmp_path, args)
    wrong = {k: (v, got.get(k)) for k, v in values.items() if got.get(k) != _expected(v)}
    assert not wrong, wrong


# ---------------------------------------------------------------------------------------------
# pure: validation errors name the field
# ---------------------------------------------------------------------------------------------


def _base() -> dict:
    return {
        "global": {"robot": "lle", "rate_hz": 1000.0, "mode": "lockstep"},
        "params_file": "lle_abbo_gains.yaml",
        "nodes": {
            "plant_sim": None,
            "pid_left_hip": {"executable": "pid_controller", "parameters": {"joint": "left_hip"}},
            "trajectory": {"parameters": {"mode": "gait"}},
        },
    }


BAD_CONFIGS = [
    ("nodez", lambda d: d.update(nodez={}), "nodez is not a config section"),
    ("no nodes", lambda d: d.pop("nodes"), "nodes must be a non-empty mapping"),
    ("empty nodes", lambda d: d.update(nodes={}), "nodes must be a non-empty mapping"),
    ("bad node name", lambda d: d["nodes"].update({"9pid": None}), "nodes.9pid is not a valid"),
    ("unknown executable", lambda d: d["nodes"].update(foo={"executable": "foo"}),
     "nodes.foo.executable = 'foo' is not one of plant_sim"),
    ("missing executable", lambda d: d["nodes"].update(foo={}), "nodes.foo.executable is missing"),
    ("unknown node field", lambda d: d["nodes"]["plant_sim"] is None and d["nodes"].update(
        plant_sim={"param": {}}), "nodes.plant_sim.param is not a node field"),
    ("pid without joint", lambda d: d["nodes"]["pid_left_hip"].pop("parameters"),
     "nodes.pid_left_hip.parameters.joint is missing"),
    ("joint of another robot", lambda d: d["nodes"]["pid_left_hip"]["parameters"].update(
        joint="j1"), "nodes.pid_left_hip.parameters.joint = 'j1' is not a joint of robot 'lle'"),
    ("bad robot", lambda d: d["global"].update(robot="lle2"),
     "global.robot = 'lle2' is not one of lle, rax1, rax1_linear"),
    ("negative rate", lambda d: d["global"].update(rate_hz=-5.0),
     r"global.rate_hz = -5.0 is outside the allowed range \(0, 20000\]"),
    ("rate above what the nodes accept", lambda d: d["global"].update(rate_hz=50000.0),
     r"global.rate_hz = 50000.0 is outside the allowed range \(0, 20000\]"),
    ("bool rate", lambda d: d["global"].update(rate_hz=True), "global.rate_hz = True"),
    ("bad mode", lambda d: d["global"].update(mode="fast"),
     "global.mode = 'fast' is not one of lockstep, realtime"),
    ("trajectory inherits stepping mode", lambda d: d["nodes"].update(trajectory=None),
     "nodes.trajectory.parameters.mode = 'lockstep' \\(inherited from global\\) is not one of "
     "exercise, gait"),
    ("use_sim_time not bool", lambda d: d["global"].update(use_sim_time="yes"),
     "global.use_sim_time = 'yes' must be true or false"),
    ("nan", lambda d: d["global"].update(x=float("nan")), "global.x = nan must be finite"),
    ("empty list", lambda d: d["global"].update(x=[]), "global.x = \\[\\] is an empty list"),
    ("mixed list", lambda d: d["global"].update(x=[1, "a"]), "global.x = .* mixes types"),
    ("nested list", lambda d: d["global"].update(x=[[1]]), "global.x = .* list of scalars"),
    ("bad param name", lambda d: d["global"].update({"a-b": 1}), "global.a-b is not a valid"),
    ("params file missing", lambda d: d.update(params_file="nope.yaml"),
     "params_file = 'nope.yaml' does not exist"),
    ("params file not ROS", lambda d: d.update(params_file="lle_gait.yaml"),
     "params_file = 'lle_gait.yaml': .* is not a ROS parameters file"),
    ("required not bool", lambda d: d["nodes"].update(plant_sim={"required": "no"}),
     "nodes.plant_sim.required = 'no' must be true or false"),
    ("bad remap", lambda d: d["nodes"].update(plant_sim={"remappings": {"/a": "b c"}}),
     "nodes.plant_sim.remappings./a = 'b c' is not a valid ROS name"),
    ("arguments not a list", lambda d: d["nodes"].update(plant_sim={"arguments": "-x"}),
     "nodes.plant_sim.arguments = '-x' must be a list of strings"),
    ("ros args in arguments", lambda d: d["nodes"].update(plant_sim={"arguments": ["--ros-args"]}),
     "nodes.plant_sim.arguments must not contain --ros-args"),
    ("bad sigint_timeout", lambda d: d["nodes"].update(plant_sim={"sigint_timeout": -1}),
     "nodes.plant_sim.sigint_timeout = -1 is outside the allowed range \\[0, 3600\\] s"),
    ("all disabled", lambda d: d.update(nodes={"plant_sim": {"enabled": False}}),
     "nodes has no enabled node"),
    ("not a mapping", lambda d: d.clear(), "nodes must be a non-empty mapping"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("label", "mutate", "message"), BAD_CONFIGS, ids=[b[0] for b in BAD_CONFIGS]
)
def test_malformed_config_names_the_field(label: str, mutate, message: str) -> None:
    data = _base()
    mutate(data)
    with pytest.raises(ConfigError, match=message):
        parse_config(data, base_dir=CONFIG_DIR)


def test_disabled_node_is_left_out() -> None:
    data = _base()
    data["nodes"]["trajectory"]["enabled"] = False
    assert [n.name for n in parse_config(data, CONFIG_DIR).nodes] == ["plant_sim", "pid_left_hip"]


def test_duplicate_node_in_yaml_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "dup.yaml"
    path.write_text("nodes:\n  plant_sim: {}\n  plant_sim: {}\n")
    with pytest.raises(ConfigError, match="plant_sim is given twice"):
        load_config(path)


def test_unknown_config_name_lists_bundled() -> None:
    with pytest.raises(ConfigError, match="bundled: .*lle_gait"):
        load_config("no_such_graph")


# ---------------------------------------------------------------------------------------------
# CLI without processes
# ---------------------------------------------------------------------------------------------


def _run_cli(*args: str, timeout: float = 60.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [EXO_LAUNCH, *args], capture_output=True, text=True, timeout=timeout, check=False
    )


def test_help_explains() -> None:
    res = _run_cli("--help")
    assert res.returncode == 0
    for word in ("--duration", "--record", "--dry-run", "--set", "SIGINT", "lle_gait", "exit"):
        assert word in res.stdout


def test_dry_run_prints_every_command() -> None:
    res = _run_cli("lle_gait", "--dry-run", "--record", "--set", "global.rate_hz=500")
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("#")]
    assert len(lines) == 7  # recorder, plant, 4 PID, trajectory
    assert all("--ros-args -r __node:=" in ln and "rate_hz:=500" in ln for ln in lines)
    assert any(f"{BIN}/pid_controller" in ln and "joint:=right_knee" in ln for ln in lines)


def test_dry_run_composed_record_shows_the_recorder_in_the_host() -> None:
    res = _run_cli("lle_gait", "--dry-run", "--composed", "--record")
    assert res.returncode == 0, res.stderr
    lines = [ln for ln in res.stdout.splitlines() if not ln.startswith("#")]
    assert len(lines) == 1 and lines[0].startswith(f"{BIN}/control_host --ros-args")
    assert ("# control_host: plant_sim, pid_left_hip, pid_left_knee, pid_right_hip, "
            "pid_right_knee, trajectory, recorder in one process") in res.stdout
    shown = "\n".join(ln[4:] for ln in res.stdout.splitlines() if ln.startswith("#   "))
    doc = yaml.safe_load(shown)
    assert doc["control_host"]["ros__parameters"]["record"] is True
    assert doc["recorder"]["ros__parameters"]["output_dir"] == "bags"


def test_help_describes_composed_record() -> None:
    res = _run_cli("--help")
    text = " ".join(res.stdout.split())
    assert "with --composed inside the control host" in text
    assert "--composed --record" in text


def test_malformed_config_exits_2_naming_the_field(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("global: {rate_hz: 0}\nnodes: {plant_sim: {}}\n")
    res = _run_cli(str(path))
    assert res.returncode == 2
    assert "global.rate_hz = 0 is outside the allowed range (0, 20000]" in res.stderr
    res = _run_cli(str(path), "--duration", "-1")
    assert res.returncode == 2 and "--duration" in res.stderr


def test_list_configs() -> None:
    res = _run_cli("--list-configs")
    assert res.returncode == 0
    assert [ln.split()[0] for ln in res.stdout.splitlines()] == sorted(bundled_configs())


# ---------------------------------------------------------------------------------------------
# process management with dummy nodes
# ---------------------------------------------------------------------------------------------

DUMMY = textwrap.dedent(
    """\
    #!{python}
    # Dummy node: behaves as asked by its -p parameters; reports what happens on stdout.
    import os, signal, subprocess, sys, time
    args = sys.argv[1:]
    params = {{}}
    name = "?"
    for i, a in enumerate(args):
        if a == "-p":
            k, _, v = args[i + 1].partition(":=")
            params[k] = v
        if a == "-r" and args[i + 1].startswith("__node:="):
            name = args[i + 1].split(":=")[1]
    def on_signal(sig, _frame):
        print(f"{{name}} got {{signal.Signals(sig).name}}", flush=True)
        time.sleep(float(params.get("linger", "0")))
        if params.get("ignore", "") != "true":
            sys.exit(0)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    if params.get("grandchild") == "true":
        g = subprocess.Popen(["sleep", "120"])
        print(f"grandchild pid {{g.pid}}", flush=True)
    print(f"{{name}} pid {{os.getpid()}} args {{' '.join(args)}}", flush=True)
    sys.stdout.write(f"{{name}} partial ")
    sys.stdout.flush()
    time.sleep(0.05)
    print("line", flush=True)
    print(f"{{name}} says hello on stderr", file=sys.stderr, flush=True)
    t_exit = float(params.get("exit_after", "1e9"))
    t0 = time.monotonic()
    while time.monotonic() - t0 < t_exit:
        time.sleep(0.02)
    print(f"{{name}} exiting with {{params.get('code', '0')}}", flush=True)
    sys.exit(int(params.get("code", "0")))
    """
)


@pytest.fixture()
def dummy_bin(tmp_path: Path) -> Path:
    """A --bin-dir whose node executables are the dummy node."""
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    for exe in launcher.NODE_EXECUTABLES:
        path = bin_dir / exe
        path.write_text(DUMMY.format(python=sys.executable))
        path.chmod(0o755)
    return bin_dir


def _write_config(tmp_path: Path, nodes: dict) -> Path:
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump({"global": {"robot": "rax1"}, "nodes": nodes}))
    return path


def _alive(pid: int) -> bool:
    """True if ``pid`` exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def _pids(text: str, label: str = r"[\w]+") -> list[int]:
    """Process ids the dummy nodes print as ``<label> pid <n>``."""
    return [int(m) for m in re.findall(rf"(?:{label}) pid (\d+)", text)]


class Launch:
    """``exo-launch`` in a subprocess (own session), with its output collected."""

    def __init__(self, *args: str, tmp_path: Path) -> None:
        self.out_path = tmp_path / "launch.out"
        self.err_path = tmp_path / "launch.err"
        self._out = open(self.out_path, "w")
        self._err = open(self.err_path, "w")
        self.proc = subprocess.Popen(
            [EXO_LAUNCH, *args], stdout=self._out, stderr=self._err, start_new_session=True
        )

    def text(self) -> tuple[str, str]:
        return self.out_path.read_text(), self.err_path.read_text()

    def wait_for(self, needle: str, timeout: float = 30.0, count: int = 1) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            out, err = self.text()
            if (out + err).count(needle) >= count:
                return
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        out, err = self.text()
        raise AssertionError(f"{needle!r} x{count} not seen\nstdout:\n{out}\nstderr:\n{err}")

    def wait(self, timeout: float = 30.0) -> int:
        try:
            return self.proc.wait(timeout=timeout)
        finally:
            self._out.close()
            self._err.close()

    def kill(self) -> None:
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()


@pytest.fixture()
def launch(tmp_path: Path):
    """Factory of :class:`Launch`; kills whatever is left at the end of the test."""
    started: list[Launch] = []

    def start(*args: str) -> Launch:
        lh = Launch(*args, tmp_path=tmp_path)
        started.append(lh)
        return lh

    yield start
    for lh in started:
        lh.kill()


def test_ctrl_c_is_forwarded_and_logs_are_prefixed(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(
        tmp_path,
        {
            "plant_sim": None,
            "pid_j1": {"executable": "pid_controller", "parameters": {"joint": "j1"}},
        },
    )
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin))
    lh.wait_for("says hello on stderr", count=2)
    t0 = time.monotonic()
    os.kill(lh.proc.pid, signal.SIGINT)  # what Ctrl-C in a terminal delivers to the launcher
    assert lh.wait(timeout=20) == 0
    assert time.monotonic() - t0 < 5.0
    out, err = lh.text()
    # every line carries its node's prefix, a line written in two parts stays whole
    assert "[plant_sim] plant_sim partial line" in out
    assert "[pid_j1]    pid_j1 partial line" in out
    assert "[pid_j1]    pid_j1 says hello on stderr" in err
    assert "-r __node:=pid_j1 -p robot:=rax1 -p joint:=j1" in out
    for name in ("plant_sim", "pid_j1"):
        assert re.search(rf"^\[{name}\] +{name} got SIGINT$", out, re.M)
    assert "received SIGINT" in err and "graph stopped cleanly" in err
    pids = _pids(out, "plant_sim|pid_j1")
    assert len(pids) == 2 and not any(_alive(p) for p in pids)


def test_stubborn_node_gets_sigterm_then_sigkill(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(tmp_path, {"plant_sim": {"parameters": {"ignore": True}}})
    lh = launch(
        str(cfg), "--bin-dir", str(dummy_bin), "--duration", "1.5",
        "--sigint-timeout", "0.5", "--sigterm-timeout", "0.5",
    )  # fmt: skip
    assert lh.wait(timeout=20) == 0
    out, err = lh.text()
    assert "plant_sim got SIGINT" in out and "plant_sim got SIGTERM" in out
    assert "--duration 1.5 s elapsed" in err
    assert "SIGKILL to plant_sim" in err and "killed by SIGKILL" in err
    assert not any(_alive(p) for p in _pids(out))


def test_node_sigint_timeout_extends_the_wait(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(
        tmp_path,
        {"recorder": {"sigint_timeout": 5, "parameters": {"linger": 1.5}}, "plant_sim": None},
    )
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--duration", "1", "--sigint-timeout", "0.3")
    assert lh.wait(timeout=20) == 0
    out, err = lh.text()
    assert "recorder got SIGINT" in out and "SIGTERM" not in out + err
    assert "node 'recorder' stopped (exit code 0)" in err


def test_second_ctrl_c_escalates_at_once(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(tmp_path, {"plant_sim": {"parameters": {"ignore": True}}})
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--sigint-timeout", "30")
    lh.wait_for("says hello")
    os.kill(lh.proc.pid, signal.SIGINT)
    lh.wait_for("plant_sim got SIGINT")
    t0 = time.monotonic()
    os.kill(lh.proc.pid, signal.SIGINT)
    lh.wait_for("plant_sim got SIGTERM")
    os.kill(lh.proc.pid, signal.SIGINT)
    assert lh.wait(timeout=20) == 0
    assert time.monotonic() - t0 < 10.0
    _, err = lh.text()
    assert err.count("escalating") == 2 and "killed by SIGKILL" in err


def test_dead_required_node_is_reported_and_stops_the_graph(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(
        tmp_path,
        {
            "plant_sim": None,
            "pid_j2": {
                "executable": "pid_controller",
                "parameters": {"joint": "j2", "exit_after": 0.5, "code": 3},
            },
        },
    )
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--duration", "60")
    assert lh.wait(timeout=30) == 1
    out, err = lh.text()
    assert "node 'pid_j2' (pid" in err and "died: exit code 3" in err
    assert "required node 'pid_j2' stopped" in err
    assert "plant_sim got SIGINT" in out  # the rest of the graph was shut down
    assert "graph stopped with failed nodes: pid_j2 (exit code 3)" in err
    assert not any(_alive(p) for p in _pids(out))


def test_optional_node_death_keeps_the_graph(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(
        tmp_path,
        {
            "plant_sim": None,
            "trajectory": {
                "required": False,
                "parameters": {"mode": "exercise", "exit_after": 0.2, "code": 4},
            },
        },
    )
    t0 = time.monotonic()
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--duration", "3")
    assert lh.wait(timeout=30) == 1  # a node failed, but the graph ran to the end
    assert time.monotonic() - t0 > 2.5
    out, err = lh.text()
    assert "node 'trajectory'" in err and "died: exit code 4" in err
    assert "--duration 3 s elapsed" in err and "plant_sim got SIGINT" in out


def test_keep_going_ignores_required(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(tmp_path, {"plant_sim": None, "tuner": {"parameters": {"exit_after": 0.2}}})
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--duration", "2", "--keep-going")
    assert lh.wait(timeout=30) == 0  # exit code 0 on its own is not a failure
    _, err = lh.text()
    assert "node 'tuner'" in err and "exited: exit code 0" in err
    assert "--duration 2 s elapsed" in err


def test_grandchildren_do_not_survive(tmp_path, dummy_bin, launch) -> None:
    cfg = _write_config(tmp_path, {"plant_sim": {"parameters": {"grandchild": True}}})
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin), "--duration", "1")
    assert lh.wait(timeout=30) == 0
    out, _ = lh.text()
    grandchildren = _pids(out, "grandchild")
    assert len(grandchildren) == 1, out
    grandchild = grandchildren[0]
    deadline = time.monotonic() + 5
    while _alive(grandchild) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not _alive(grandchild)


def test_nodes_die_with_a_killed_launcher(tmp_path, dummy_bin, launch) -> None:
    """SIGKILL of the launcher itself: the parent-death signal stops every node (Linux)."""
    if not sys.platform.startswith("linux"):
        pytest.skip("PR_SET_PDEATHSIG is Linux-only")
    cfg = _write_config(
        tmp_path, {"plant_sim": None, "pid_j1": {"executable": "pid_controller",
                                                  "parameters": {"joint": "j1"}}}
    )  # fmt: skip
    lh = launch(str(cfg), "--bin-dir", str(dummy_bin))
    lh.wait_for("says hello", count=2)
    pids = _pids(lh.text()[0], "plant_sim|pid_j1")
    assert len(pids) == 2
    os.kill(lh.proc.pid, signal.SIGKILL)  # the launcher only, not its process group
    lh.wait(timeout=10)
    deadline = time.monotonic() + 10
    while any(_alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not any(_alive(p) for p in pids)


def test_missing_executable_is_reported(tmp_path) -> None:
    cfg = _write_config(tmp_path, {"plant_sim": None})
    res = _run_cli(str(cfg), "--bin-dir", str(tmp_path / "nowhere"))
    assert res.returncode == 1
    assert "executable not found" in res.stderr and "plant_sim" in res.stderr


def test_runner_in_process_reports_exit_codes(tmp_path) -> None:
    """GraphRunner with arbitrary commands (the API the CLI uses), captured streams."""
    import io

    out, err = io.StringIO(), io.StringIO()
    commands = [
        (NodeSpec("a", "x"),
         [sys.executable, "-c", "import time; print('one'); print('two'); time.sleep(3)"]),
        (NodeSpec("bb", "x", required=False),
         [sys.executable, "-c", "import sys; print('oops', file=sys.stderr); sys.exit(5)"]),
    ]  # fmt: skip
    runner = launcher.GraphRunner(commands, stdout=out, stderr=err, colour=False)
    assert runner.run(duration=30) == 1
    assert out.getvalue().splitlines() == ["[a]  one", "[a]  two"]
    assert "[bb] oops" in err.getvalue()
    assert runner.exit_codes == {"a": 0, "bb": 5}
    assert runner.failures == [("bb", 5)]
    assert "required node 'a' stopped" in err.getvalue()


# ---------------------------------------------------------------------------------------------
# a real graph: D's nodes over DDS
# ---------------------------------------------------------------------------------------------


def test_launch_file_compiles_and_exo_ros_does_not_import_launch() -> None:
    """The ros2 launch file (untested here: no launch_ros wheel) is valid Python 3, and
    importing exo_ros / exo_ros.launcher never imports ``launch``."""
    import ast

    path = Path(launcher.__file__).parent / "launch" / "exo_graph.launch.py"
    tree = ast.parse(path.read_text(), filename=str(path))
    funcs = {n.name for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    res = subprocess.run(
        [sys.executable, "-c",
         "import sys, exo_ros, exo_ros.launcher; "
         "print(sorted(m for m in sys.modules if m.split('.')[0] in ('launch', 'launch_ros')))"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    assert res.stdout.strip() == "[]"


LLE_NODES = ("plant_sim", "pid_left_hip", "pid_left_knee", "pid_right_hip", "pid_right_knee",
             "trajectory")  # fmt: skip


class StateProbe:
    """Subscribes to /joint_states in this process (own rclpy context, session domain)."""

    def __init__(self) -> None:
        import threading

        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self._lock = threading.Lock()
        self._stamps: list[float] = []
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("launcher_state_probe", context=self.ctx)
        qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.node.create_subscription(JointState, "/joint_states", self._on_state, qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self) -> None:
        from rclpy.executors import ExternalShutdownException

        try:
            while self.ctx.ok():
                self.executor.spin_once(timeout_sec=0.1)
        except (ExternalShutdownException, RuntimeError):
            pass

    def _on_state(self, msg) -> None:
        with self._lock:
            self._stamps.append(msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec)

    def stamps(self) -> list[float]:
        with self._lock:
            return list(self._stamps)

    def reset(self) -> None:
        with self._lock:
            self._stamps.clear()

    def close(self) -> None:
        import rclpy

        rclpy.shutdown(context=self.ctx)
        self.thread.join(timeout=5.0)
        self.node.destroy_node()


@pytest.fixture()
def state_probe():
    """A :class:`StateProbe` for one test."""
    probe = StateProbe()
    yield probe
    probe.close()


#: What a node stopped by a signal must not print (tracebacks, the EventsExecutor's FATAL
#: line of a callback that raised, rclpy errors of publishing into a shut-down context).
UNCLEAN_STOP = re.compile(
    r"Traceback|FATAL|RCLError|KeyboardInterrupt|context is invalid|Error occurred at"
)


def _assert_clean_stop_logs(logs: str, nodes: Sequence[str]) -> None:
    """Every node's log: one clean stop line, no traceback or shutdown error."""
    bad = [line for line in logs.splitlines() if UNCLEAN_STOP.search(line)]
    assert not bad, "\n".join(bad[:40])
    for name in nodes:
        mine = [ln for ln in logs.splitlines() if ln.startswith(f"[{name}]")]
        stops = [ln for ln in mine if "stopped by SIGINT" in ln or "SIGINT during start-up" in ln]
        assert len(stops) == 1, (name, mine[-10:])


def _importing_extensions(pid: int) -> bool:
    """True once ``pid`` has loaded a compiled extension of the venv (past Python's start)."""
    try:
        with open(f"/proc/{pid}/maps") as f:
            return any("site-packages" in line and ".so" in line for line in f)
    except OSError:
        return False


@pytest.mark.timeout(360)
@pytest.mark.parametrize("delay_s", [0.0, 2.5])
def test_real_lle_graph_ctrl_c_during_start_up_is_clean(tmp_path, launch, delay_s) -> None:
    """Ctrl-C while the nodes still import rclpy/numba or build themselves: exit 0, one line.

    (A SIGINT during the imports used to print a KeyboardInterrupt traceback per node.) The
    signal goes once every node imports compiled extensions (numpy, rclpy), ``delay_s``
    later: before that the interpreter itself is starting, which no node code can cover.
    """
    lh = launch("lle_gait", "--sigint-timeout", "30", "--sigterm-timeout", "3")
    lh.wait_for("started 'trajectory'", timeout=30.0)
    pids = [int(p) for p in re.findall(r"started '\w+' \(pid (\d+)\)", lh.text()[1])]
    assert len(pids) == 6
    deadline = time.monotonic() + 60.0
    while not all(_importing_extensions(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.01)
    time.sleep(delay_s)
    os.kill(lh.proc.pid, signal.SIGINT)
    code = lh.wait(timeout=60)
    out, err = lh.text()
    logs = out + err
    assert code == 0, logs[-4000:]
    for name in LLE_NODES:
        assert f"node '{name}' stopped (exit code 0)" in err, logs[-4000:]
    assert "SIGTERM" not in err and "SIGKILL" not in err
    _assert_clean_stop_logs(logs, LLE_NODES)


@pytest.mark.timeout(360)
@pytest.mark.parametrize("executor", ["single", "events"])
def test_real_lle_graph_runs_and_stops_on_ctrl_c(
    tmp_path, launch, state_probe, executor: str
) -> None:
    """exo-launch lle_gait: D's six nodes run over DDS, then stop on a forwarded Ctrl-C.

    Run with each rclpy executor the nodes offer (``--executor``, D's nodes/common.py).
    Start-up may include numba compiling the kernels (cold cache: a minute or more on a busy
    machine), so the test watches /joint_states until the graph has stepped, then sends
    SIGINT to the launcher. The plant writes its trace at shutdown: steps in it prove
    that states, references and commands flowed through the launched graph. Every node must
    stop on the forwarded SIGINT, without escalation, and no process may remain.
    """
    trace = tmp_path / "trace.npz"
    sets = []
    for name in LLE_NODES:
        sets += ["--set", f"nodes.{name}.arguments=[--executor, {executor}]"]
    lh = launch(
        "lle_gait", *sets,
        "--set", f"nodes.plant_sim.parameters.trace_file={trace}",
        "--sigint-timeout", "15", "--sigterm-timeout", "3",
    )  # fmt: skip
    # wait until the lockstep graph has run 50 steps (states stamped t >= 0.05 s)
    deadline = time.monotonic() + 240.0
    while time.monotonic() < deadline and lh.proc.poll() is None:
        stamps = state_probe.stamps()
        if stamps and max(stamps) >= 0.05:
            break
        time.sleep(0.2)
    out, err = lh.text()
    assert state_probe.stamps() and max(state_probe.stamps()) >= 0.05, (
        f"the graph did not reach 50 steps; last stamp {max(state_probe.stamps(), default=None)}"
        f"\n{(out + err)[-4000:]}"
    )
    os.kill(lh.proc.pid, signal.SIGINT)
    code = lh.wait(timeout=60)
    out, err = lh.text()
    logs = out + err
    assert code == 0, logs[-4000:]
    assert "shutting down (received SIGINT)" in err
    for name in LLE_NODES:  # stopped by the forwarded SIGINT, without escalation
        assert f"node '{name}' stopped (exit code 0)" in err, logs[-4000:]
    assert "SIGTERM" not in err and "SIGKILL" not in err
    _assert_clean_stop_logs(logs, LLE_NODES)
    data = np.load(trace)
    assert list(data["joints"]) == ["left_hip", "left_knee", "right_hip", "right_knee"]
    assert data["q"].shape[0] >= 50 and data["q"].shape[1] == 4
    assert np.all(np.isfinite(data["q"]))
    pids = [int(p) for p in re.findall(r"started '\w+' \(pid (\d+)\)", err)]
    assert len(pids) == 6 and not any(_alive(p) for p in pids)


@pytest.mark.timeout(360)
def test_real_composed_record_bag_lands_where_the_standalone_recorder_puts_it(tmp_path) -> None:
    """``exo-launch lle_gait --composed --record`` (the bundled recorder section: output_dir
    ``bags``, default bag name): one process, recording in the host, and the bag in
    ``<cwd>/bags/exo_<YYYYmmdd_HHMMSS>`` as the standalone recorder names it
    (:func:`exo_ros.nodes.recorder.default_bag_name`), complete: every step of the run."""
    from exo_ros.bag.reader import Bag

    steps = 200
    before = time.time()
    res = subprocess.run(
        [EXO_LAUNCH, "lle_gait", "--composed", "--record",
         "--set", f"nodes.plant_sim.parameters.duration={steps / 1000.0}"],
        cwd=tmp_path, capture_output=True, text=True, timeout=300, check=False,
    )  # fmt: skip
    logs = res.stdout + res.stderr
    assert res.returncode == 0, logs[-4000:]
    assert re.findall(r"started '(\w+)'", res.stderr) == ["control_host"], logs[-4000:]
    assert "recording in this process to bags/exo_" in logs, logs[-4000:]
    (bag_dir,) = (tmp_path / "bags").iterdir()
    m = re.fullmatch(r"exo_(\d{8}_\d{6})", bag_dir.name)
    assert m, bag_dir.name
    started = time.mktime(time.strptime(m.group(1), "%Y%m%d_%H%M%S"))
    assert int(before) - 1 <= started <= time.time(), bag_dir.name
    bag = Bag(bag_dir)
    assert len(list(bag.messages([topics.JOINT_STATES]))) == steps
    assert f"bag bags/{bag_dir.name}:" in logs
