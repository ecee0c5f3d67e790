"""Simulated hardware: an ``exo_sim`` plant behind the :class:`HardwareInterface`."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from exo_ros.hardware.base import HardwareInterface, HardwareState
from exo_sim.errors import check_range


class SensorModel:
    """Position sensor: additive Gaussian noise (seeded) then encoder quantisation.

    Parameters
    ----------
    n : int
        Number of joints.
    noise_std : float
        rad, >= 0.
    seed : int
        Noise seed.
    resolution : float
        Quantisation step, rad (0 = off).
    """

    def __init__(self, n: int, noise_std: float = 0.0, seed: int = 0, resolution: float = 0.0):
        self.n = n
        self.noise_std = float(check_range("noise_std", noise_std, 0.0, 1.0))
        self.resolution = float(check_range("encoder_resolution", resolution, 0.0, 1.0))
        self.rng = np.random.default_rng(int(seed))
        #: True when the sensor returns the true positions unchanged (no noise, no encoder)
        self.exact = self.noise_std == 0.0 and self.resolution == 0.0

    def measure(self, q: np.ndarray) -> np.ndarray:
        """Return the measured positions for true positions ``q``."""
        y = q
        if self.noise_std > 0.0:
            y = y + self.rng.normal(0.0, self.noise_std, self.n)
        if self.resolution > 0.0:
            y = np.round(y / self.resolution) * self.resolution
        return y


class SimulatedHardware(HardwareInterface):
    """An ``exo_sim`` plant integrated one control period per :meth:`write` (ZOH input).

    Parameters
    ----------
    plant : exo_sim.plants.base.Plant
        The model (its joint names and limits are the hardware's).
    x0 : array_like
        Initial plant state.
    dt : float
        Control period, s.
    sensor : SensorModel, optional
        Position sensor (default: exact).
    step : callable, optional
        ``step(x, u, dt) -> x`` (default ``plant.step``; ``plant.stepper()`` is the fast,
        bit-identical one ``plant_sim`` uses).
    """

    def __init__(
        self,
        plant: Any,
        x0,
        dt: float,
        sensor: SensorModel | None = None,
        step: Callable[[Any, Any, float], Any] | None = None,
    ) -> None:
        super().__init__(plant.joint_names, plant.limits)
        self.plant = plant
        self.x = np.asarray(x0, dtype=float)
        self.dt = float(dt)
        self.sensor = sensor or SensorModel(len(self.joint_names))
        self.step = step or plant.step
        self.u = np.zeros(len(self.joint_names))  # last applied input (efforts)
        self._of = None  # the state (object) the cached values below belong to
        # plants whose positions are state entries (their output kernel copies x[q_index]:
        # exo_sim._kernels.positions_lle / positions_q2); others go through the kernel
        from exo_sim import _kernels as K

        direct = getattr(plant, "output_kernel", None) in (K.positions_lle, K.positions_q2)
        self._q_index = [int(i) for i in plant.q_index] if direct else None
        self._dq_index = [int(i) for i in plant.dq_index] if direct else None
        self._q = self._dq = self._ql = self._dql = None
        self.last_q = self.positions()  # true positions of the last read (array or list)

    def _values(self) -> None:
        """Positions and velocities of the current state, computed once per state (a new
        state array after every :meth:`write`, or when ``x`` is assigned)."""
        x = self.x
        if self._of is not x:
            if self._q_index is not None:  # positions are state entries: no kernel call
                xl = x.tolist()
                self._ql = [xl[i] for i in self._q_index]
                self._dql = [xl[i] for i in self._dq_index]
                self._q = self._dq = None  # the arrays, on demand
            else:
                q = self.plant.positions(x)
                self._ql, self._dql = q.tolist(), self.plant.velocities(x).tolist()
                self._q, self._dq = q, None
            self._of = x

    def _q_array(self) -> np.ndarray:
        self._values()
        if self._q is None:
            self._q = np.array(self._ql, dtype=float)
        return self._q

    def _dq_array(self) -> np.ndarray:
        self._values()
        if self._dq is None:
            self._dq = np.array(self._dql, dtype=float)
        return self._dq

    # the true state (the simulator knows it; the supervisor of plant_sim checks it)
    def positions(self) -> np.ndarray:
        """True joint positions, rad (a copy)."""
        return self._q_array().copy()

    def velocities(self) -> np.ndarray:
        """True joint velocities, rad/s (a copy)."""
        return self._dq_array().copy()

    def supervised_state(self) -> tuple[list, list]:
        """True positions (rad) and velocities (rad/s) as lists (do not modify them)."""
        self._values()
        return self._ql, self._dql

    def read(self, stamp_ns: int) -> HardwareState:
        """Measured positions (sensor model), true velocities, efforts of the last input."""
        q = self._q_array()
        self.last_q = q
        return HardwareState(
            int(stamp_ns),
            self.sensor.measure(q),
            self._dq_array().copy(),
            self.plant.efforts(self.x, self.u),
        )

    def read_values(self, stamp_ns: int, effort: bool = True) -> tuple[list, list, list | None]:
        """:meth:`read` as float lists (the same numbers); ``effort=False``: None.

        :attr:`last_q` is then the list of the true positions (do not modify it)."""
        self._values()
        ql = self._ql
        self.last_q = ql
        sensor = self.sensor
        y = ql if sensor.exact else sensor.measure(self._q_array()).tolist()
        tau = self.plant.efforts(self.x, self.u).tolist() if effort else None
        return y, self._dql, tau

    def take_faults(self) -> list:
        """Faults of the hardware itself: none (the supervisor checks the state)."""
        return []

    def write(self, u: np.ndarray, stamp_ns: int = 0) -> None:
        """Integrate one period with input ``u`` (zero while not active)."""
        if not self.active:
            u = np.zeros(len(self.joint_names))
        elif type(u) is not np.ndarray:
            u = np.array(u, dtype=float)
        self.x = self.step(self.x, u, self.dt)
        self.u = u
