"""Lower-limb exoskeleton (LLE) plants of ``001_…`` Table 2 (docs/models.md#lle).

Assumptions chosen here (see also ``docs/models.md``):

* Inductance: default ``inductance='mH'`` (L = 1.372 mH, docs/models.md#lle-inductance);
  ``inductance='H'`` is the literal Table 2 value 1.372 H.
* RK4 sub-steps per control period: 4 for L = 1.372 mH (the electrical time constant
  L/R = 0.37 ms is shorter than the 1 ms control period; h = 0.25 ms gives h·R/L = 0.67).
  Against ``solve_ivp`` (DOP853, rtol 1e-12) the paper's closed loop stays within 2e-6 rad
  (3 sub-steps: 4e-5 rad, 2: 2e-4 rad, 1: 2e-2 rad). 1 sub-step for L = 1.372 H.
* Range of motion (anatomical, not in the paper): hip −0.5…2.0 rad (≈ −29°…115°, extension
  negative), knee −2.0…0.1 rad (≈ −115°…6°, flexion negative as in eqs. 41–44). The knee
  step used for tuning is therefore −0.5 rad (flexion); the model is odd-symmetric in
  (q, i, U), so it has exactly the metrics of the +0.5 rad step.
* Speed limit 6 rad/s (not in the paper, a plant-node safety figure).
* Mechanical end stops (``end_stops=True``, the default): a stiff, damped one-sided contact
  ``stop_margin`` (default 0.05 rad) beyond each ROM bound, stiffness ``k_stop`` (default
  2e4 N·m/rad) and damping ``c_stop`` (default 15 N·m·s/rad); ``exo_sim._kernels_contact``.
  Inside the stops the dynamics are bit for bit those without. The tuner builds its plants
  with ``end_stops=False`` (``exo_tuner.problems``).
"""

from __future__ import annotations

import numpy as np

from exo_sim import _kernels as K
from exo_sim import _kernels_lle as KL
from exo_sim.errors import ConfigError, check_choice, check_range
from exo_sim.plants.base import JointLimits, Plant, check_substeps

#: Table 2 values, one leg (L is the default of docs/models.md#lle-inductance, 1.372 mH).
LLE_TABLE2 = {
    "m1": 0.387,
    "m2": 0.4,
    "l1": 0.41,
    "l2": 0.43,
    "d1": 0.2,
    "d2": 0.21,
    "I1": 0.0055,
    "I2": 0.0064,
    "Km": 1.92,
    "R": 3.7,
    "L": 1.372e-3,
    "Kc": 0.016,
    "Kg": 8.0,
    "B": 0.035,
    "tau_max": 9.6,
    "g": 9.81,
}
_PARAM_ORDER = (
    "m1",
    "m2",
    "l1",
    "l2",
    "d1",
    "d2",
    "I1",
    "I2",
    "Km",
    "R",
    "L",
    "Kc",
    "Kg",
    "B",
    "tau_max",
    "g",
    "hip_stop_lo",
    "hip_stop_hi",
    "knee_stop_lo",
    "knee_stop_hi",
    "k_stop",
    "c_stop",
)
INDUCTANCE = {"mH": 1.372e-3, "H": 1.372}
DEFAULT_SUBSTEPS = {"mH": 4, "H": 1}
U_MAX = 12.0
V_MAX = 6.0
HIP_ROM = (-0.5, 2.0)
KNEE_ROM = (-2.0, 0.1)
#: Mechanical end stops (not in the paper; docs/models.md): rad beyond the ROM, contact
#: stiffness N·m/rad and damping N·m·s/rad.
STOP_MARGIN = 0.05
K_STOP = 2.0e4
C_STOP = 15.0


def lle_params(
    inductance: str = "mH",
    end_stops: bool = True,
    stop_margin: float = STOP_MARGIN,
    **overrides: float,
) -> np.ndarray:
    """Flat parameter vector of one leg (order of ``exo_sim._kernels_lle``).

    ``overrides`` replace Table 2 values by name (e.g. ``B=0, Km=0, Kc=0`` to remove friction
    and motor coupling), and ``k_stop`` / ``c_stop`` the end-stop contact. Values must be
    finite and ≥ 0 (L, R > 0). The end stops sit ``stop_margin`` rad (in [0, 1]) beyond the
    ROM; ``end_stops=False`` removes them (stops at ±inf, k = c = 0).
    """
    check_choice("inductance", inductance, INDUCTANCE)
    margin = check_range("lle.stop_margin", stop_margin, 0.0, 1.0)
    vals = dict(LLE_TABLE2, L=INDUCTANCE[inductance], k_stop=K_STOP, c_stop=C_STOP)
    settable = (*LLE_TABLE2, "k_stop", "c_stop")
    for key, value in overrides.items():
        if key not in settable:
            raise ConfigError(f"lle.{key}", f"is not a parameter; allowed: {', '.join(settable)}")
        lo = 1e-9 if key in ("L", "R") else 0.0
        vals[key] = check_range(f"lle.{key}", value, lo, 1e9 if "stop" in key else 1e6)
    if end_stops:
        vals.update(
            hip_stop_lo=HIP_ROM[0] - margin,
            hip_stop_hi=HIP_ROM[1] + margin,
            knee_stop_lo=KNEE_ROM[0] - margin,
            knee_stop_hi=KNEE_ROM[1] + margin,
        )
    else:
        vals.update(
            hip_stop_lo=-np.inf,
            hip_stop_hi=np.inf,
            knee_stop_lo=-np.inf,
            knee_stop_hi=np.inf,
            k_stop=0.0,
            c_stop=0.0,
        )
    return np.array([vals[k] for k in _PARAM_ORDER], dtype=float)


def _efforts(plant: Plant, x, n_legs: int) -> np.ndarray:
    """Joint torques of ``n_legs`` legs in state ``x`` (one jitted call)."""
    x = np.ascontiguousarray(x, dtype=float)
    if x.shape != (plant.n_states,):
        raise ConfigError(f"{plant.name}.x", f"has shape {x.shape}, expected ({plant.n_states},)")
    out = np.empty(2 * n_legs)
    KL.lle_efforts(x, plant.params, n_legs, out)
    return out


class LLELeg(Plant):
    """One LLE leg: joints ``(<side>_hip, <side>_knee)``.

    State ``[q1, q2, dq1, dq2, i1, i2]`` (rad, rad/s, A), input motor voltages (V), |U| ≤ 12.

    Parameters
    ----------
    side : 'left' or 'right'.
    inductance : 'mH' (default, 1.372 mH) or 'H' (literal 1.372 H).
    substeps : RK4 sub-steps per control step; default 4 ('mH') or 1 ('H').
    end_stops : mechanical end stops ``stop_margin`` rad beyond the ROM (default True).
    stop_margin : rad (default :data:`STOP_MARGIN`).
    **overrides : Table 2 parameters, ``k_stop``, ``c_stop`` to replace (:func:`lle_params`).
    """

    name = "lle_leg"
    n_states = KL.N_STATES
    kind = K.KIND_LLE_LEG
    output_kernel = staticmethod(K.positions_q2)
    deriv_kernel = staticmethod(KL.lle_leg_deriv)

    def __init__(
        self,
        side: str = "left",
        inductance: str = "mH",
        substeps: int | None = None,
        end_stops: bool = True,
        stop_margin: float = STOP_MARGIN,
        **overrides: float,
    ) -> None:
        self.side = check_choice("side", side, ("left", "right"))
        self.inductance = check_choice("inductance", inductance, INDUCTANCE)
        self.end_stops = bool(end_stops)
        self.params = lle_params(inductance, end_stops, stop_margin, **overrides)
        self.substeps = check_substeps(
            DEFAULT_SUBSTEPS[inductance] if substeps is None else substeps
        )
        self.joint_names = (f"{side}_hip", f"{side}_knee")
        tau = float(self.params[KL.P_TAU_MAX])
        self.limits = (
            JointLimits(self.joint_names[0], *HIP_ROM, V_MAX, U_MAX, tau),
            JointLimits(self.joint_names[1], *KNEE_ROM, V_MAX, U_MAX, tau),
        )
        self.q_index = np.array([0, 1])
        self.dq_index = np.array([2, 3])
        self.i_index = np.array([4, 5])

    def param(self, key: str) -> float:
        """Value of the named Table 2 parameter."""
        return float(self.params[_PARAM_ORDER.index(key)])

    def end_stop_limits(self) -> np.ndarray:
        """(2, 2) ``[[lo, hi]]`` of the hip and knee end stops, rad (±inf: no stops)."""
        p = self.params
        return np.array([[p[KL.P_LO1], p[KL.P_HI1]], [p[KL.P_LO2], p[KL.P_HI2]]])

    def gravity_torque(self, q) -> np.ndarray:
        """(2,) G(q) of the leg (N·m)."""
        q1, q2 = np.asarray(q, dtype=float)
        p = {k: self.param(k) for k in ("m1", "m2", "l1", "d1", "d2", "g")}
        g2 = p["m2"] * p["d2"] * p["g"] * np.sin(q1 + q2)
        g1 = (p["m1"] * p["d1"] + p["m2"] * p["l1"]) * p["g"] * np.sin(q1) + g2
        return np.array([g1, g2])

    def efforts(self, x, u=None) -> np.ndarray:
        """(2,) joint torques ``clip(Kg·Km·i, ±tau_max)`` (N·m)."""
        return _efforts(self, x, 1)

    def equilibrium_state(self, q) -> np.ndarray:
        """At rest at ``q`` with currents that hold gravity."""
        q = np.asarray(q, dtype=float)
        tau = self.gravity_torque(q)
        tau_max = self.param("tau_max")
        if np.any(np.abs(tau) > tau_max):
            raise ConfigError(
                f"{self.name}.q",
                f"= {q} needs gravity torque {tau} beyond "
                f"the allowed range [-{tau_max}, {tau_max}] N·m",
            )
        kt = self.param("Kg") * self.param("Km")
        if kt == 0.0:
            if np.any(tau != 0.0):
                raise ConfigError(f"{self.name}.q", f"= {q} cannot be held with Km·Kg = 0")
            i = np.zeros(2)
        else:
            i = tau / kt
        x = self.initial_state(q)
        x[self.i_index] = i
        return x

    def _equilibrium_input_of_state(self, x) -> np.ndarray:
        return self.param("R") * x[self.i_index]

    def energy(self, x) -> float:
        """Kinetic + potential energy of the two links (J); zero potential at hip height."""
        return float(KL.lle_leg_energy(np.asarray(x, dtype=float), self.params))


class LLE(Plant):
    """Both legs, joints ``left_hip, left_knee, right_hip, right_knee``.

    State ``[left leg state (6), right leg state (6)]``; two independent leg kernels.
    Same parameters as :class:`LLELeg` (applied to both legs).
    """

    name = "lle"
    n_states = 2 * KL.N_STATES
    kind = K.KIND_LLE
    output_kernel = staticmethod(K.positions_lle)
    deriv_kernel = staticmethod(KL.lle_deriv)

    def __init__(
        self,
        inductance: str = "mH",
        substeps: int | None = None,
        end_stops: bool = True,
        stop_margin: float = STOP_MARGIN,
        **overrides: float,
    ) -> None:
        self.legs = (
            LLELeg("left", inductance, substeps, end_stops, stop_margin, **overrides),
            LLELeg("right", inductance, substeps, end_stops, stop_margin, **overrides),
        )
        self.inductance = inductance
        self.end_stops = bool(end_stops)
        self.substeps = self.legs[0].substeps
        self.params = np.concatenate([leg.params for leg in self.legs])
        self.joint_names = self.legs[0].joint_names + self.legs[1].joint_names
        self.limits = self.legs[0].limits + self.legs[1].limits
        self.q_index = np.array([0, 1, 6, 7])
        self.dq_index = np.array([2, 3, 8, 9])
        self.i_index = np.array([4, 5, 10, 11])

    def end_stop_limits(self) -> np.ndarray:
        """(4, 2) ``[[lo, hi]]`` of every joint's end stops, rad (±inf: no stops)."""
        return np.concatenate([leg.end_stop_limits() for leg in self.legs])

    def _split(self, x) -> tuple[np.ndarray, np.ndarray]:
        x = np.asarray(x, dtype=float)
        return x[:6], x[6:]

    def efforts(self, x, u=None) -> np.ndarray:
        """(4,) joint torques of both legs (N·m), see :meth:`LLELeg.efforts`."""
        return _efforts(self, x, 2)

    def equilibrium_state(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        return np.concatenate(
            [self.legs[0].equilibrium_state(q[:2]), self.legs[1].equilibrium_state(q[2:])]
        )

    def _equilibrium_input_of_state(self, x) -> np.ndarray:
        return self.legs[0].param("R") * np.asarray(x)[self.i_index]

    def energy(self, x) -> float:
        a, b = self._split(x)
        return self.legs[0].energy(a) + self.legs[1].energy(b)
