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
        self.last_q = self.plant.positions(self.x)  # true positions of the last read

    # the true state (the simulator knows it; the supervisor of plant_sim checks it)
    def positions(self) -> np.ndarray:
        """True joint positions, rad."""
        return self.plant.positions(self.x)

    def velocities(self) -> np.ndarray:
        """True joint velocities, rad/s."""
        return self.plant.velocities(self.x)

    def read(self, stamp_ns: int) -> HardwareState:
        """Measured positions (sensor model), true velocities, efforts of the last input."""
        q = self.plant.positions(self.x)
        self.last_q = q
        return HardwareState(
            int(stamp_ns),
            self.sensor.measure(q),
            self.plant.velocities(self.x),
            self.plant.efforts(self.x, self.u),
        )

    def take_faults(self) -> list:
        """Faults of the hardware itself: none (the supervisor checks the state)."""
        return []

    def write(self, u: np.ndarray, stamp_ns: int = 0) -> None:
        """Integrate one period with input ``u`` (zero while not active)."""
        if not self.active:
            u = np.zeros(len(self.joint_names))
        self.x = self.step(self.x, u, self.dt)
        self.u = u
