"""Derived ``/tf`` in the bags: one TFMessage per joint state, decoded by rosbags and by
mcap-ros2-support, with the link poses of an independent planar forward kinematics; the
CDR equals rosbags' own serialisation; ``exo-bag add-tf`` for old bags; a recorded graph."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from exo_msgs_py import topics
from exo_msgs_py.fastcdr import JointStateEncoder
from exo_ros.bag.cli import main as exo_bag
from exo_ros.bag.reader import Bag
from exo_ros.bag.tf import (
    TF_TYPE,
    TfBagWriter,
    TfDeriver,
    Transform,
    add_tf,
    encode_tf_message,
    tf_schema_text,
)
from exo_ros.bag.writer import BagWriter, qos_profiles_yaml
from exo_sim.kinematics import quaternion_matrix
from exo_sim.plants.lle import LLELeg
from exo_sim.plants.rax1 import RAX1Nonlinear
from exo_sim.urdf import HIP_SPACING

LLE = topics.joint_names("lle")
RAX1 = topics.joint_names("rax1")
TYPESTORE = get_typestore(Stores.ROS2_KILTED)


def lle_positions(k: int) -> list[float]:
    """A walking-like pattern inside the ROM."""
    t = 1e-3 * k
    return [0.4 * np.sin(3 * t), -0.6 * (1 - np.cos(2 * t)), -0.3 * np.sin(3 * t),
            -0.4 * (1 - np.cos(5 * t))]


def write_joint_states(bag_dir: Path, n: int, joints=LLE, positions=lle_positions,
                       wrap: bool = True, description: str | None = None) -> None:
    """A bag of ``n`` joint states at 1 kHz, stamped 10 s + k ms, through the recorder's
    writer stack (TfBagWriter) or a plain BagWriter."""
    inner = BagWriter(bag_dir)
    w = TfBagWriter(inner) if wrap else inner
    qos = qos_profiles_yaml([{"history": 1, "depth": 1000, "reliability": 1, "durability": 2,
                              "deadline": 0, "lifespan": 0, "liveliness": 1,
                              "liveliness_lease_duration": 0,
                              "avoid_ros_namespace_conventions": False}])
    clock = w.add_topic("/clock", "rosgraph_msgs/msg/Clock", qos)
    if description is not None:
        from rclpy.serialization import serialize_message
        from std_msgs.msg import String

        d = w.add_topic(topics.ROBOT_DESCRIPTION, "std_msgs/msg/String", qos)
        w.write(d, 10 * 10**9, serialize_message(String(data=description)))
    js = w.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState", qos)
    enc = JointStateEncoder(joints)
    for k in range(n):
        t = 10 * 10**9 + k * 10**6
        w.write(clock, t, b"\x00\x01\x00\x00" + (t // 10**9).to_bytes(4, "little")
                + (t % 10**9).to_bytes(4, "little"))
        w.write(js, t, enc.encode(t, positions(k), [0.0] * len(joints), [0.0] * len(joints)))
    w.close()


def planar_lle_poses(q) -> dict[str, np.ndarray]:
    """Link origins (pelvis frame) from the link lengths, without the URDF."""
    leg = LLELeg()
    l1, l2 = leg.param("l1"), leg.param("l2")
    out = {}
    for i, (side, y) in enumerate((("left", HIP_SPACING / 2), ("right", -HIP_SPACING / 2))):
        q1, q2 = q[2 * i], q[2 * i + 1]
        hip = np.array([0.0, y, 0.0])
        knee = hip + l1 * np.array([np.sin(q1), 0.0, -np.cos(q1)])
        out[f"{side}_thigh"] = hip
        out[f"{side}_shank"] = knee
        out[f"{side}_ankle"] = knee + l2 * np.array([np.sin(q1 + q2), 0.0, -np.cos(q1 + q2)])
    return out


def chain(frames: dict[str, tuple[str, np.ndarray]], link: str, root: str) -> np.ndarray:
    """Pose of ``link`` in ``root`` by composing the decoded transforms."""
    m = np.eye(4)
    while link != root:
        parent, local = frames[link]
        m = local @ m
        link = parent
    return m


def as_matrix(tr) -> np.ndarray:
    m = np.eye(4)
    r = tr.transform.rotation
    t = tr.transform.translation
    m[:3, :3] = quaternion_matrix([r.x, r.y, r.z, r.w])
    m[:3, 3] = [t.x, t.y, t.z]
    return m


def test_tf_cdr_equals_rosbags_serialisation():
    """Our CDR against rosbags' own serialiser of its tf2_msgs/msg/TFMessage definition."""
    trs = [Transform(12_345_678_901, "pelvis", "left_thigh", (0.0, 0.15, 0.0),
                     (0.0, -0.2, 0.0, 0.98)),
           Transform(12_345_678_901, "left_thigh", "left_shank_x", (1.5, -2.0, 3.25),
                     (0.1, 0.2, 0.3, 0.9))]
    T = TYPESTORE.types
    ros = T["tf2_msgs/msg/TFMessage"](transforms=[
        T["geometry_msgs/msg/TransformStamped"](
            header=T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=tr.stamp_ns // 10**9,
                                                       nanosec=tr.stamp_ns % 10**9),
                frame_id=tr.frame_id),
            child_frame_id=tr.child_frame_id,
            transform=T["geometry_msgs/msg/Transform"](
                translation=T["geometry_msgs/msg/Vector3"](*tr.translation),
                rotation=T["geometry_msgs/msg/Quaternion"](*tr.rotation)))
        for tr in trs])
    assert encode_tf_message(trs) == bytes(TYPESTORE.serialize_cdr(ros, TF_TYPE))
    assert encode_tf_message([]) == bytes(
        TYPESTORE.serialize_cdr(T["tf2_msgs/msg/TFMessage"](transforms=[]), TF_TYPE))


def test_tf_schema_is_the_full_ros2msg_text():
    text = tf_schema_text()
    assert text.startswith("geometry_msgs/TransformStamped[] transforms\n" + "=" * 80
                           + "\nMSG: geometry_msgs/TransformStamped\n")
    for dep in ("std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Transform",
                "geometry_msgs/Vector3", "geometry_msgs/Quaternion"):
        assert text.count(f"MSG: {dep}\n") == 1


def _check_lle_bag(bag_dir: Path, n: int) -> None:
    # rosbags: every /tf message decodes (its CDR reader checks sizes), one per joint state
    with AnyReader([bag_dir], default_typestore=TYPESTORE) as reader:
        conns = {c.topic: c for c in reader.connections}
        assert conns[topics.TF].msgtype == TF_TYPE
        states, tfs, statics = [], [], []
        for conn, t, raw in reader.messages():
            if conn.topic in (topics.TF, topics.TF_STATIC, topics.JOINT_STATES):
                msg = reader.deserialize(raw, conn.msgtype)
                {topics.TF: tfs, topics.TF_STATIC: statics,
                 topics.JOINT_STATES: states}[conn.topic].append((t, msg))
    assert len(states) == len(tfs) == n
    assert len(statics) == 1
    static = {tr.child_frame_id: (tr.header.frame_id, as_matrix(tr))
              for tr in statics[0][1].transforms}
    assert set(static) == {"left_ankle", "right_ankle"}
    for (t_js, js), (t_tf, tf) in zip(states, tfs, strict=True):
        assert t_tf == t_js  # logged with its joint state
        frames = [(tr.header.frame_id, tr.child_frame_id) for tr in tf.transforms]
        assert frames == [("pelvis", "left_thigh"), ("left_thigh", "left_shank"),
                          ("pelvis", "right_thigh"), ("right_thigh", "right_shank")]
        for tr in tf.transforms:  # the joint state's stamp
            assert (tr.header.stamp.sec, tr.header.stamp.nanosec) == (
                js.header.stamp.sec, js.header.stamp.nanosec)
        by_child = {tr.child_frame_id: (tr.header.frame_id, as_matrix(tr))
                    for tr in tf.transforms} | static
        q = dict(zip(js.name, js.position, strict=True))
        expected = planar_lle_poses([q[j] for j in LLE])
        for link, origin in expected.items():
            np.testing.assert_allclose(chain(by_child, link, "pelvis")[:3, 3], origin,
                                       atol=1e-12)
    # mcap-ros2-support decodes every /tf message too
    files = sorted(bag_dir.glob("*.mcap"))
    count = sum(1 for f in files for m in read_ros2_messages(str(f), topics=[topics.TF])
                if len(m.ros_msg.transforms) == 4)
    assert count == n


def test_recorder_writer_stack_derives_one_tf_per_joint_state(tmp_path):
    write_joint_states(tmp_path / "bag", 300)
    _check_lle_bag(tmp_path / "bag", 300)
    summary = Bag(tmp_path / "bag").summary()
    assert summary.topics[topics.TF].count == summary.topics[topics.JOINT_STATES].count == 300


def test_bag_description_is_used_for_the_tf(tmp_path):
    """A recorded /robot_description wins over the packaged URDF (here: renamed frames)."""
    from exo_ros.robot_description import robot_description

    urdf = robot_description("rax1").replace('"link1"', '"upper_arm"')
    write_joint_states(tmp_path / "bag", 5, RAX1, lambda k: [0.1 * k, 0.2], description=urdf)
    msgs = list(read_ros2_messages(str(next((tmp_path / "bag").glob("*.mcap"))),
                                   topics=[topics.TF]))
    assert len(msgs) == 5
    frames = [(tr.header.frame_id, tr.child_frame_id) for tr in msgs[0].ros_msg.transforms]
    assert frames == [("base_link", "upper_arm"), ("upper_arm", "link2")]
    p = RAX1Nonlinear().param
    t = msgs[0].ros_msg.transforms[1].transform.translation
    assert (t.x, t.y, t.z) == (p("a1"), 0.0, p("d1"))


def test_unusable_joint_states_get_no_tf_and_are_kept():
    d = TfDeriver()
    assert d.derive(b"\x00\x01\x00\x00\x01") == (None, None)
    enc = JointStateEncoder(("a", "b"))
    assert d.derive(enc.encode(0, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])) == (None, None)
    assert d.skipped == 2 and "matches no robot" in d.last_error
    enc = JointStateEncoder(RAX1)
    nan = d.derive(enc.encode(0, [float("nan"), 0.0], [0.0, 0.0], [0.0, 0.0]))
    assert nan == (None, None) and "j1" in d.last_error
    tf, static = d.derive(enc.encode(5, [0.0, 0.5], [0.0, 0.0], [0.0, 0.0]))
    assert tf is not None and static is not None  # the static frames with the first good one


def test_exo_bag_add_tf_rewrites_an_old_bag(tmp_path, capsys):
    bag = tmp_path / "old"
    write_joint_states(bag, 200, wrap=False)
    assert topics.TF not in Bag(bag).summary().topics
    before = [(m.topic, m.log_time, m.data) for m in Bag(bag).messages()]
    assert exo_bag(["add-tf", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "200 /tf" in out
    _check_lle_bag(bag, 200)
    after = [(m.topic, m.log_time, m.data) for m in Bag(bag).messages()
             if m.topic not in (topics.TF, topics.TF_STATIC)]
    assert after == before  # every original message kept as stored
    assert (tmp_path / "old.orig" / "metadata.yaml").is_file()
    assert [p.name for p in bag.glob("*.mcap")] == ["old_0.mcap"]
    # a second run refuses (no duplicate channels) unless --force
    assert exo_bag(["add-tf", str(bag), "--no-backup"]) == 1
    assert "already has /tf" in capsys.readouterr().err
    assert exo_bag(["add-tf", str(bag), "--no-backup", "--force"]) == 0
    _check_lle_bag(bag, 200)
    # to another directory, original untouched
    dest, deriver = add_tf(tmp_path / "old.orig", tmp_path / "copy")
    assert deriver.derived == 200 and deriver.skipped == 0
    _check_lle_bag(dest, 200)
    assert topics.TF not in Bag(tmp_path / "old.orig").summary().topics


def test_add_tf_refuses_a_bag_without_joint_states(tmp_path, capsys):
    w = BagWriter(tmp_path / "b")
    w.add_topic("/chatter", "std_msgs/msg/String")
    w.close()
    assert exo_bag(["add-tf", str(tmp_path / "b")]) == 1
    assert "no /joint_states" in capsys.readouterr().err


@pytest.mark.timeout(400)
def test_recorded_lle_graph_bag_has_one_tf_per_joint_state(tmp_path):
    """The bundled LLE graph (plant_sim, 4 PID nodes, trajectory; lockstep) and the recorder,
    each in its own process over DDS."""
    from graph_helpers import NodeGroup, isolated_env

    config = Path(__file__).resolve().parents[1] / "exo_ros" / "config"
    common = {"robot": "lle", "rate_hz": 1000.0, "mode": "lockstep"}
    gains = [config / "lle_abbo_gains.yaml"]
    out = tmp_path / "bags"
    with NodeGroup(env=isolated_env(), log_dir=tmp_path / "logs") as g:
        g.start("recorder", {"output_dir": str(out), "bag_name": "g", "time_source": "sim",
                             "mode": "lockstep"})
        g.start("plant_sim", dict(common, duration=0.4, wait_log_period=30.0),
                params_files=gains)
        g.start("trajectory", dict(common, mode="gait"), params_files=gains)
        time.sleep(3.0)  # the lockstep plant re-sends step 0 until the PID nodes answer
        for j in LLE:
            g.start("pid_controller", dict(common, joint=j), name=f"pid_{j}",
                    params_files=gains)
        assert g.wait_exit("plant_sim", 240) == 0, g.logs()
        time.sleep(1.0)
        assert g["recorder"].stop(30) == 0, g.logs()
    bag = out / "g"
    s = Bag(bag).summary()
    assert s.topics[topics.ROBOT_DESCRIPTION].count == 1  # plant_sim's, transient local
    n = s.topics[topics.JOINT_STATES].count
    assert n >= 400
    assert s.topics[topics.TF].count == n
    _check_lle_bag(bag, n)


def test_add_tf_help():
    r = subprocess.run([sys.executable, "-m", "exo_ros.bag.cli", "add-tf", "--help"],
                       capture_output=True, text=True, check=True)
    assert "/tf" in r.stdout and "--force" in r.stdout


def test_derivation_can_be_turned_off(tmp_path):
    """The recorder with ``exclude_topics: [/tf]`` wraps its writer with enabled=False."""
    w = TfBagWriter(BagWriter(tmp_path / "b"), enabled=False)
    js = w.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
    enc = JointStateEncoder(RAX1)
    for k in range(3):
        w.write(js, k, enc.encode(k, [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]))
    w.close()
    s = Bag(tmp_path / "b").summary()
    assert set(s.topics) == {topics.JOINT_STATES}


def test_a_failing_derivation_never_stops_the_recording(tmp_path, monkeypatch):
    w = TfBagWriter(BagWriter(tmp_path / "b"))
    js = w.add_topic(topics.JOINT_STATES, "sensor_msgs/msg/JointState")
    enc = JointStateEncoder(RAX1)

    def boom(data):
        raise RuntimeError("bug")

    monkeypatch.setattr(w.deriver, "derive_many", boom)
    for k in range(3):
        w.write(js, k, enc.encode(k, [0.0, 0.1], [0.0, 0.0], [0.0, 0.0]))
    w.close()
    assert Bag(tmp_path / "b").summary().topics[topics.JOINT_STATES].count == 3
    assert w.deriver.skipped == 3 and "bug" in w.deriver.last_error
