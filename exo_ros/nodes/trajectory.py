"""``trajectory``: publishes the joint reference on ``/exo/reference``.

A thin ROS layer over :mod:`exo_sim.references` (the same functions the offline simulation
samples): the LLE gait of ``001_…`` eqs. 41–44, an LLE gait from measured gait data
(:mod:`exo_sim.references.gait_data`) or a RAX-1 shoulder exercise.

The node is driven by ``/joint_states``: the first state gives ``q_start`` (the exercise
starts from the joint's current position) and the time origin; each state stamped t_k is
answered with the reference for t_{k+1} (pipelined one step ahead, the reference for t_0 is
sent with the first state). Time is therefore the sim time of the plant in lockstep
(``use_sim_time``) and the plant's stamps in real time. The reference at step k is
``reference.sample(k · dt)`` with ``dt = 1 / rate_hz``, as in
:func:`exo_sim.references.reference_array`.

Parameters
----------
robot : str
    ``lle`` | ``rax1`` | ``rax1_linear``.
rate_hz : float
    Control rate, must equal the plant's (default 1000).
mode : str
    ``gait`` (LLE; default for ``lle``), ``gait_data`` (LLE, measured gait from
    ``gait_file``) or ``exercise`` (RAX-1; default otherwise).
exercise, form : str
    ``abduction`` | ``rotation`` | ``flexion``; ``ramp`` | ``sine`` | ``pulse``.
range_deg : float[2]
    ``[lo, hi]`` deg, inside the exercise ROM (else the node exits 2 with the reason).
freq_hz : float
    Exercise frequency (default 0.25 Hz).
repetitions : int
    Number of cycles, 0 = forever.
v_max : float
    Exercise velocity limit, rad/s.
exercise_joint : str
    RAX-1 joint of the exercise ('' = default: rotation on j1, abduction/flexion on j2).
gait_freq : float
    Gait angular frequency f, rad/s (default π: stride period 2 s).
gait_file : str
    ``gait_data``: a ``.gcd`` (Vicon normal data) or ``.csv`` file with hip and knee flexion
    over the gait cycle; ``normal`` = the normal data of the optional ``gaitutils`` package.
stride_time : float
    ``gait_data``: stride period, s (default 2). The reference starts from the first joint
    state's positions (a blend) and is clamped to the ROM; a stride too short for the speed
    limit, a missing curve, NaN or a non-monotonic cycle stop the node (exit 2) naming it.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence

import numpy as np
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

from exo_msgs_py import convert, fastcdr, qos, topics
from exo_msgs_py.inputs import INPUT_DEPTH, MAX_STAMP_LEAD_S, from_the_future
from exo_msgs_py.validation import DroppedMessage, DropReason, Verdict, check_joint_state, require
from exo_ros.nodes.common import EXIT_CONFIG, ExoNode, run_node
from exo_sim.errors import ConfigError
from exo_sim.references import (
    DEFAULT_V_MAX,
    FORMS,
    ExerciseReference,
    GaitReference,
    ShoulderExercise,
)
from exo_sim.references.gait_data import GaitDataReference, gait_data_curves
from exo_sim.rom import EXERCISES

#: A first state stamped within this of the wall clock starts a wall-clock (real-time)
#: schedule; lockstep stamps are sim time from 0 (1970), never near it.
WALL_SCHEDULE_NS = 60_000_000_000

TRAJECTORY_MODES = topics.TRAJECTORY_MODES
#: The joints ``exercise_joint`` may name (RAX-1's; '' = the exercise's own joint).
EXERCISE_JOINTS = topics.joint_names("rax1")
#: Steps sampled at once by :class:`ReferenceBlock`.
BLOCK_STEPS = 1000
#: The ``/joint_states`` subscription: best effort, keep-last the input depth
#: (exo_msgs_py.inputs: a lost state never holds the next one).
INPUT_QOS = QoSProfile(
    history=qos.DATA_QOS.history,
    depth=INPUT_DEPTH,
    reliability=ReliabilityPolicy.BEST_EFFORT,
    durability=qos.DATA_QOS.durability,
)


class ReferenceBlock:
    """``reference.sample`` on the control grid, evaluated ``BLOCK_STEPS`` steps at a time.

    Step ``k`` is ``reference.sample(t)`` at ``t = float(k) * dt``, the grid of
    :func:`exo_sim.references.reference_array` (whose times are ``arange(n) * dt``), so a
    block holds exactly the offline reference; one vectorised call per block replaces a
    scalar call (tens of µs of numpy overhead) per step.

    Parameters
    ----------
    reference
        Anything with ``sample(t) -> (pos, vel)`` vectorised over ``t`` (arrays (n, joints)).
    dt : float
        Control period, s.
    """

    def __init__(self, reference, dt: float, size: int = BLOCK_STEPS) -> None:
        self.reference, self.dt, self.size = reference, float(dt), int(size)
        self.k0 = -1
        self.pos: list[list[float]] = []
        self.vel: list[list[float]] = []

    def at(self, k: int) -> tuple[list[float], list[float]]:
        """Positions and velocities of step ``k`` (>= 0)."""
        i = k - self.k0
        if self.k0 < 0 or not 0 <= i < self.size:
            self.k0 = k - k % self.size
            t = np.arange(self.k0, self.k0 + self.size, dtype=float) * self.dt
            pos, vel = self.reference.sample(t)
            self.pos = np.asarray(pos, dtype=float).tolist()
            self.vel = np.asarray(vel, dtype=float).tolist()
            i = k - self.k0
        return self.pos[i], self.vel[i]


class TrajectoryNode(ExoNode):
    """The reference generator node (see the module docstring for the parameters)."""

    def __init__(self, *, hosted: bool = False, **kw) -> None:
        super().__init__(topics.TRAJECTORY_NODE, hosted=hosted, **kw)
        self.robot = self.param_choice("robot", "lle", topics.NODE_ROBOTS, "robot model")
        self.joints = topics.joint_names(self.robot)
        self.known = frozenset(self.joints)
        self.rate_hz = self.param_rate()
        self.dt = 1.0 / self.rate_hz
        self.dt_ns = convert.dt_ns_of_rate(self.rate_hz)
        default_mode = "gait" if self.robot == "lle" else "exercise"
        self.mode = self.param_choice("mode", default_mode, TRAJECTORY_MODES, "reference kind")
        # every choice is checked whatever the mode (a typo must not wait for another mode)
        exercise = self.param_choice("exercise", "abduction", EXERCISES, "shoulder exercise")
        form = self.param_choice("form", "sine", FORMS, "exercise waveform")
        range_deg = self.param("range_deg", [0.0, 90.0], "[lo, hi] deg inside the ROM")
        freq_hz = self.param("freq_hz", 0.25, "exercise frequency, Hz")
        reps = self.param("repetitions", 0, "exercise cycles, 0 = forever")
        v_max = self.param("v_max", DEFAULT_V_MAX, "exercise velocity limit, rad/s")
        ex_joint = self.param_choice(
            "exercise_joint", "", ("", *EXERCISE_JOINTS), "RAX-1 joint ('' = exercise default)"
        )
        gait_freq = self.param("gait_freq", float(np.pi), "gait angular frequency, rad/s")
        gait_file = self.param("gait_file", "", "gait_data: .gcd or .csv file ('normal' = "
                               "gaitutils' normal data)")
        stride_time = self.param("stride_time", 2.0, "gait_data: stride period, s")

        self.exercise: ShoulderExercise | None = None
        self.gait: GaitReference | None = None
        self.gait_data: GaitDataReference | None = None
        if self.mode == "gait_data":
            if self.robot != "lle":
                raise ConfigError("mode", f"= 'gait_data' needs robot 'lle', got {self.robot!r}")
            # checked now (file, curves, stride vs speed limit); rebuilt at the first state
            self.gait_data = GaitDataReference(gait_data_curves(gait_file), float(stride_time))
        elif self.mode == "gait":
            if self.robot != "lle":
                raise ConfigError("mode", f"= 'gait' needs robot 'lle', got {self.robot!r}")
            self.gait = GaitReference(f=float(gait_freq))
        else:
            if self.robot == "lle":
                raise ConfigError("mode", "= 'exercise' needs robot 'rax1' or 'rax1_linear'")
            self.exercise = ShoulderExercise(
                exercise=exercise,
                form=form,
                range_deg=tuple(float(v) for v in range_deg),
                freq_hz=float(freq_hz),
                repetitions=None if int(reps) == 0 else int(reps),
                v_max=float(v_max),
                joint=ex_joint or None,
            )
        self.reference = self.gait  # exercise: built on the first state (needs q_start)
        self.t0_ns: int | None = None
        self.q_start: np.ndarray | None = None
        self.last_state_k = -1
        #: the states' stamps are the wall clock's (real time), not sim time (lockstep)
        self.wall_schedule = False
        self.published_upto = -1
        self.n_published = 0
        self.encoder = fastcdr.ReferenceEncoder(self.joints)
        self.block = ReferenceBlock(self.reference, self.dt) if self.reference else None
        self.joint_states_codec = fastcdr.JointStateEncoder(self.joints)
        self.lead_steps = int(MAX_STAMP_LEAD_S * self.rate_hz)
        self.pub = self.create_publisher(JointTrajectory, topics.REFERENCE, qos.DATA_QOS)
        if not hosted:  # hosted: the control host hands each state over in memory
            self.raw_subscription(
                JointState,
                topics.JOINT_STATES,
                self.fast_state,
                fastcdr.parse_joint_state,
                self.validate_state,
                self.take_state,
                INPUT_QOS,
                period_ns=self.dt_ns,
                content_filter=self.joint_states_codec.content_filter(),
            )
        self.start_diagnostics(self.make_status)
        what = (
            f"gait f = {gait_freq:g} rad/s"
            if self.gait
            else f"gait data {self.gait_data.curves.source}, stride "
            f"{self.gait_data.stride_time:g} s"
            if self.gait_data
            else f"{self.exercise.exercise} {self.exercise.form} {self.exercise.range_deg} deg "
            f"at {self.exercise.freq_hz:g} Hz on {self.exercise.joint}"
        )
        self.get_logger().info(f"{self.robot}: {what}, {self.rate_hz:g} Hz")

    # -- message hook ------------------------------------------------------------------------
    def fast_state(self, b: bytes) -> tuple[int, tuple[float, ...]] | None:
        """``(stamp_ns, positions)`` of a state in the plant's exact layout, else None."""
        m = self.joint_states_codec.match(b)
        return None if m is None else (m[0], m[1])

    def validate_state(self, msg: JointState) -> tuple[int, np.ndarray] | None:
        """Return ``(stamp_ns, positions)`` in robot joint order, or raise to drop."""
        require(topics.JOINT_STATES, check_joint_state(msg, self.known, self.joints))
        t_ns, q, _, _ = convert.joint_state_to_arrays(msg, self.joints)
        return t_ns, q

    def take_state(self, value: tuple[int, np.ndarray]) -> None:
        """A state from ``/joint_states``: check its stamp, then :meth:`on_state`.

        A state stamped ahead of the wall clock (``exo_msgs_py.inputs.from_the_future``) is
        a ``wrong_stamp`` (dropped); after the first state, so is a state earlier than the
        last one answered, or more than ``exo_msgs_py.inputs.MAX_STAMP_LEAD_S`` ahead of it.
        """
        if from_the_future(value[0]):
            raise DroppedMessage(topics.JOINT_STATES, Verdict(
                False, DropReason.WRONG_STAMP,
                f"state stamp {value[0]} ns is ahead of the wall clock by more than "
                f"{MAX_STAMP_LEAD_S:g} s"))
        if self.t0_ns is None:  # the first state tells the schedule: wall clock or sim time
            self.wall_schedule = abs(time.time_ns() - value[0]) <= WALL_SCHEDULE_NS
        if self.t0_ns is not None and self.last_state_k >= 0:
            k = (value[0] - self.t0_ns + self.dt_ns // 2) // self.dt_ns
            # real time: no lead check (the wall-clock check bounds it; a restarted plant's
            # stamps are later by the restart's gap and must be taken)
            ahead = not self.wall_schedule and k - self.last_state_k > self.lead_steps
            if k < self.last_state_k or ahead:
                raise DroppedMessage(topics.JOINT_STATES, Verdict(
                    False, DropReason.WRONG_STAMP,
                    f"state stamp {value[0]} ns is step {k}, the last state answered is step "
                    f"{self.last_state_k} (allowed: up to {MAX_STAMP_LEAD_S:g} s ahead)"))
        self.on_state(value)
        self.new_input_cycle()  # one step: the next one's input budget

    def on_state(self, value: tuple[int, np.ndarray]) -> None:
        """Answer state t_k with the reference for t_{k+1} (and t_k if not yet sent)."""
        t_ns, q = value
        if self.t0_ns is None:
            self.t0_ns = t_ns
            self.q_start = np.array(q, dtype=float)
            if self.exercise is not None:
                try:
                    self.reference = ExerciseReference(
                        self.exercise, tuple(self.q_start.tolist()), self.joints
                    )
                except ConfigError as exc:
                    self.get_logger().error(f"cannot start the exercise: {exc}")
                    self.finish(EXIT_CONFIG)
                    return
                self.block = ReferenceBlock(self.reference, self.dt)
            elif self.gait_data is not None:  # start from where the legs are
                try:
                    self.reference = dataclasses.replace(
                        self.gait_data, q_start=tuple(self.q_start.tolist()))
                except ConfigError as exc:
                    self.get_logger().error(f"cannot start the gait: {exc}")
                    self.finish(EXIT_CONFIG)
                    return
                self.block = ReferenceBlock(self.reference, self.dt)
        k = (t_ns - self.t0_ns + self.dt_ns // 2) // self.dt_ns
        if k < 0:
            return
        first = k if k <= self.last_state_k else max(k, self.published_upto + 1)
        for kk in range(first, k + 2):
            self.publish(kk)
        self.last_state_k = max(self.last_state_k, k)

    def reference_at(self, t_ns: int) -> list[float] | None:
        """Positions (rad) of the reference stamped ``t_ns`` (a state already answered by
        :meth:`on_state`), or None before the first state / after a failed start."""
        if self.t0_ns is None or self.block is None or self.done.done():
            return None
        k = (t_ns - self.t0_ns + self.dt_ns // 2) // self.dt_ns
        return self.block.at(k)[0] if k >= 0 else None

    def host_reference(self, t_ns: int, q) -> list[float] | None:
        """Hosted: :meth:`on_state` then :meth:`reference_at` for the state stamped ``t_ns``
        with positions ``q``, in one call (the control host's per-cycle call).

        The next step of a running reference takes the short path (publish step k + 1,
        return step k); anything else (the first state, a repeated or skipped stamp) the
        two calls themselves.
        """
        t0 = self.t0_ns
        if t0 is not None:
            k = (t_ns - t0 + self.dt_ns // 2) // self.dt_ns
            if k == self.last_state_k + 1 and k == self.published_upto and not self.done.done():
                r = self.block.at(k)[0]  # before k + 1 (which may start the next block)
                self.publish(k + 1)
                self.last_state_k = k
                return r
        self.on_state((t_ns, q))
        return self.reference_at(t_ns)

    #: False: the reference is not published, so not even encoded (the control host's
    #: ``publish:=false``); the distributed node always publishes.
    publish_hot = True

    def publish(self, k: int) -> None:
        """Publish the reference of step ``k`` (stamp t0 + k·dt_ns, value at t = k·dt)."""
        pos, vel = self.block.at(k)
        if self.publish_hot:
            self.pub.publish(self.encoder.encode(self.t0_ns + k * self.dt_ns, pos, vel))
        self.published_upto = max(self.published_upto, k)
        self.n_published += 1

    def make_status(self):
        """Diagnostics: mode, references published, q_start."""
        values = {
            "mode": self.mode,
            "references_published": self.n_published,
            "last_step": self.published_upto,
            "q_start": "" if self.q_start is None else np.array2string(self.q_start),
            "dropped_messages": sum(self.dropped.values()),
        }
        waiting = self.t0_ns is None
        return [
            self.status(
                convert.LEVEL_OK,
                f"waiting for {topics.JOINT_STATES}" if waiting else "publishing",
                values,
            )
        ]


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``trajectory``."""
    return run_node(TrajectoryNode, args, "trajectory", "reference trajectory node")


if __name__ == "__main__":
    raise SystemExit(main())
