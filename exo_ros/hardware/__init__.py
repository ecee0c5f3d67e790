"""The hardware-interface boundary between the control loop and a robot (docs/hardware.md).

- :class:`~exo_ros.hardware.base.HardwareInterface`: ``read()`` / ``write(u)`` /
  ``activate()`` / ``deactivate()``, the joint limits as data;
- :class:`~exo_ros.hardware.simulated.SimulatedHardware`: an ``exo_sim`` plant (RK4,
  sensor noise, encoder quantisation), what ``plant_sim`` and the control host step.

Like ros2_control's hardware components, the hardware knows nothing about controllers or
safety: the supervisor (:class:`exo_sim.safety.PlantSupervisor`) sits between the two and
filters every input before :meth:`HardwareInterface.write`.
"""

from exo_ros.hardware.base import HardwareInterface, HardwareState
from exo_ros.hardware.simulated import SensorModel, SimulatedHardware

__all__ = ["HardwareInterface", "HardwareState", "SensorModel", "SimulatedHardware"]
