"""Plants: the LLE leg/legs, RAX-1 (linear, nonlinear) and a generic LTI plant.

``make_plant(name, **kw)`` builds one from its name: ``lle``, ``lle_leg``, ``rax1``,
``rax1_linear`` (``lti`` needs matrices, build :class:`LTIPlant` directly).
"""

from __future__ import annotations

from exo_sim.errors import check_choice
from exo_sim.plants.base import JointLimits, Plant
from exo_sim.plants.lle import LLE, LLELeg

__all__ = ["JointLimits", "Plant", "LLE", "LLELeg", "make_plant", "PLANT_NAMES"]

PLANT_NAMES = ("lle", "lle_leg", "rax1", "rax1_linear")


def make_plant(name: str, **kw) -> Plant:
    """Plant from its name (``PLANT_NAMES``); keyword arguments go to the constructor."""
    check_choice("robot", name, PLANT_NAMES)
    if name == "lle":
        return LLE(**kw)
    if name == "lle_leg":
        return LLELeg(**kw)
    from exo_sim.plants import rax1

    return rax1.RAX1Nonlinear(**kw) if name == "rax1" else rax1.RAX1Linear(**kw)
