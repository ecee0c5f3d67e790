"""The hardware interface: what the control loop needs from a robot, and nothing more."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class HardwareState:
    """One sample of the joints, in the robot's joint order.

    Attributes
    ----------
    stamp_ns : int
        Time of the sample, ns (the control loop's clock: sim time in lockstep, wall time in
        real time).
    position : np.ndarray
        Measured positions, rad (what a controller sees: sensor noise, quantisation).
    velocity : np.ndarray
        Velocities, rad/s.
    effort : np.ndarray
        Joint efforts, N·m (NaN where not measured).
    """

    stamp_ns: int
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray


class HardwareInterface(ABC):
    """The boundary between the control loop and a robot (ros2_control's hardware component).

    The loop calls, each cycle, :meth:`read` then (after the controllers and the safety
    filter) :meth:`write`. Units: rad, rad/s, N·m; the input ``u`` in the plant's input units
    (V for the LLE, the RAX-1 input units), positive ``u`` drives the joint towards positive
    ``q``. The joint limits are data (:attr:`limits`, ``exo_sim.plants.base.JointLimits``):
    the supervisor and the reference clamp read them from here.

    Parameters
    ----------
    joint_names : sequence of str
        Joints, in the order of every array.
    limits : sequence of JointLimits
        One per joint.
    """

    def __init__(self, joint_names: Sequence[str], limits: Sequence) -> None:
        self.joint_names = tuple(joint_names)
        self.limits = tuple(limits)
        if len(self.limits) != len(self.joint_names):
            raise ValueError(
                f"{len(self.limits)} joint limits for {len(self.joint_names)} joints"
            )
        self.active = False

    def activate(self) -> None:
        """Make the hardware accept commands (ros2_control ``on_activate``)."""
        self.active = True

    def deactivate(self) -> None:
        """Stop accepting commands; the hardware holds zero input (``on_deactivate``)."""
        self.active = False

    @abstractmethod
    def read(self, stamp_ns: int) -> HardwareState:
        """The current joint state, stamped ``stamp_ns``."""

    @abstractmethod
    def write(self, u: np.ndarray, stamp_ns: int = 0) -> None:
        """Apply the input ``u`` (one value per joint, already safety-filtered), answering
        the state stamped ``stamp_ns``."""

    def read_values(self, stamp_ns: int, effort: bool = True) -> tuple[list, list, list | None]:
        """:meth:`read` as plain float lists ``(position, velocity, effort)`` (the control
        host's per-cycle call; ``effort=False``: None, when nothing publishes it).

        Override it where the lists come cheaper than through :class:`HardwareState`."""
        st = self.read(stamp_ns)
        return (
            np.asarray(st.position, dtype=float).tolist(),
            np.asarray(st.velocity, dtype=float).tolist(),
            np.asarray(st.effort, dtype=float).tolist() if effort else None,
        )

    def supervised_state(self) -> tuple[list, list]:
        """Positions (rad) and velocities (rad/s) the safety supervisor checks, as lists:
        by default ``positions()`` and ``velocities()`` of the subclass."""
        return (
            np.asarray(self.positions(), dtype=float).tolist(),  # type: ignore[attr-defined]
            np.asarray(self.velocities(), dtype=float).tolist(),  # type: ignore[attr-defined]
        )

    def take_faults(self) -> list:
        """Faults the hardware detected since the last call (each once; the supervisor
        latches them and holds the input at zero)."""
        return []
