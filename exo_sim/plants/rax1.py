"""RAX-1 shoulder exoskeleton plants, ``000_…`` (docs/models.md#rax1).

Joints ``j1`` (internal/external rotation, harmonic drive 160:1) and ``j2``
(extension/flexion, 150:1).

:class:`RAX1Linear` is eq. 9 taken literally (the model the paper tuned on).
:class:`RAX1Nonlinear` is eqs. 2–8 with Table 2. Assumptions chosen here, because the paper
does not give them (also in ``docs/models.md``):

* centres of mass at mid-link, ``ac_i = a_i / 2``; slender-rod inertias
  ``I_i = m_i a_i² / 12`` about the centre of mass;
* eq. 3's inertia matrix is used as printed (with its ``d1`` offset terms);
* gravity: the j1 axis is vertical, so gravity does no work on j1 (φ1 = 0, consistent with
  eq. 9's G1 having no stiffness); for j2, ``P = m2 g ac2 (1 − cos q2)``, q2 = 0 with the
  arm hanging down, link 1's potential is constant;
* motors: torque ``τ = N Kτ i`` (gear efficiency 1), clipped to ``N × 444 mN·m`` (the
  EC-90 flat's maximum torque); back-EMF ``Kb N q̇``; rotor inertia reflected as
  ``Jm N²`` on the diagonal (rotor gyroscopic coupling neglected);
* ``Bm = 0.03`` is read as 0.03 mN·m·s/rad at the motor shaft (Table 2 prints "N.sec/m";
  0.03 N·m·s/rad would need 8 N·m at the rated 2590 rpm, 18× the motor's peak torque), and
  is reflected as ``Bm N²`` at the joint;
* supply |U| ≤ 24 V; joint speed limit = 2590 rpm / N; ROM from Table 1
  (j1 −50°…90°, j2 0°…180°);
* mechanical end stops (``end_stops=True``, the default; not in the paper): a stiff, damped
  one-sided contact ``stop_margin`` (default 0.05 rad) beyond each ROM bound, ``k_stop``
  2e5 N·m/rad, ``c_stop`` 1000 N·m·s/rad (``exo_sim._kernels_contact``). Inside the stops
  the dynamics are bit for bit those without. The tuner uses ``end_stops=False``.
  ``RAX1Linear`` (eq. 9) has no stops.
"""

from __future__ import annotations

import numpy as np

from exo_sim import _kernels as K
from exo_sim import _kernels_rax1 as KR
from exo_sim.errors import ConfigError, check_range
from exo_sim.plants.base import JointLimits, Plant, check_substeps
from exo_sim.plants.lti import LTIPlant

# eq. 9, literally
RAX1_A = np.array(
    [
        [0.0, -5.5510e-13, 0.0, 0.0],
        [1.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, -25.8600],
        [0.0, 0.0, 1.0, 0.0],
    ]
)
RAX1_B = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0], [0.0, 0.0]])
RAX1_C = np.array([[0.0, 31.66, 0.0, 0.0], [0.0, 0.0, 0.0, 6.3760]])
RAX1_U_MAX_LINEAR = 10.0

JOINT_NAMES = ("j1", "j2")
GEAR = (160.0, 150.0)
MOTOR_MAX_SPEED = 2590.0 * 2.0 * np.pi / 60.0  # rad/s at the motor
MOTOR_MAX_TORQUE = 0.444  # N·m at the motor
ROM = ((np.deg2rad(-50.0), np.deg2rad(90.0)), (0.0, np.pi))
U_MAX = 24.0

_A1, _A2, _M1, _M2 = 0.594, 1.058, 1.5, 0.5
RAX1_TABLE2 = {
    "a1": _A1,
    "a2": _A2,
    "d1": 0.2,
    "m1": _M1,
    "m2": _M2,
    "ac1": _A1 / 2.0,
    "ac2": _A2 / 2.0,
    "I1": _M1 * _A1**2 / 12.0,
    "I2": _M2 * _A2**2 / 12.0,
    "g": 9.81,
    "Kt": 70.5e-3,
    "R": 0.343,
    "L": 0.264e-3,
    "Kb": 0.023,
    "Jm": 306e-6,
    "Bm": 0.03e-3,
    "N1": GEAR[0],
    "N2": GEAR[1],
    "tau_max1": GEAR[0] * MOTOR_MAX_TORQUE,
    "tau_max2": GEAR[1] * MOTOR_MAX_TORQUE,
}
_PARAM_ORDER = (
    "a1",
    "a2",
    "d1",
    "m1",
    "m2",
    "ac1",
    "ac2",
    "I1",
    "I2",
    "g",
    "Kt",
    "R",
    "L",
    "Kb",
    "Jm",
    "Bm",
    "N1",
    "N2",
    "tau_max1",
    "tau_max2",
    "j1_stop_lo",
    "j1_stop_hi",
    "j2_stop_lo",
    "j2_stop_hi",
    "k_stop",
    "c_stop",
)
#: Mechanical end stops (not in the paper; docs/models.md): rad beyond the ROM, contact
#: stiffness N·m/rad and damping N·m·s/rad (the reflected rotor inertia, ≈ 7 kg·m², is large).
STOP_MARGIN = 0.05
K_STOP = 2.0e5
C_STOP = 1000.0
#: RK4 sub-steps per control step: L/R = 0.77 ms (electrical pole ≈ −1285 1/s with the
#: back-EMF); 3 sub-steps keep h·|λ| ≈ 0.43 at 1 kHz.
DEFAULT_SUBSTEPS = 3


def _limits(u_max: float, tau: tuple[float, float]) -> tuple[JointLimits, ...]:
    return tuple(
        JointLimits(nm, ROM[j][0], ROM[j][1], MOTOR_MAX_SPEED / GEAR[j], u_max, tau[j])
        for j, nm in enumerate(JOINT_NAMES)
    )


class RAX1Linear(LTIPlant):
    """Eq. 9: G1 = 31.66/(s² + 5.551e-13), G2 = 6.376/(s² + 25.86), |u| ≤ ``u_max``."""

    def __init__(self, u_max: float = RAX1_U_MAX_LINEAR, substeps: int = 1) -> None:
        u_max = check_range("u_max", u_max, 1e-9, 1e6)
        super().__init__(
            RAX1_A,
            RAX1_B,
            RAX1_C,
            joint_names=JOINT_NAMES,
            limits=_limits(u_max, (np.inf, np.inf)),
            substeps=substeps,
            name="rax1_linear",
        )


def rax1_params(
    end_stops: bool = True, stop_margin: float = STOP_MARGIN, **overrides: float
) -> np.ndarray:
    """Flat parameter vector (order of ``_kernels_rax1``); ``overrides`` replace values by
    name (e.g. ``Bm=0, Kt=0, Kb=0`` removes friction and motor coupling; ``k_stop``,
    ``c_stop`` the end-stop contact). The end stops sit ``stop_margin`` rad (in [0, 1])
    beyond the ROM; ``end_stops=False`` removes them (stops at ±inf, k = c = 0)."""
    margin = check_range("rax1.stop_margin", stop_margin, 0.0, 1.0)
    vals = dict(RAX1_TABLE2, k_stop=K_STOP, c_stop=C_STOP)
    settable = (*RAX1_TABLE2, "k_stop", "c_stop")
    for key, value in overrides.items():
        if key not in settable:
            raise ConfigError(f"rax1.{key}", f"is not a parameter; allowed: {', '.join(settable)}")
        lo = 1e-9 if key in ("L", "R", "N1", "N2") else 0.0
        vals[key] = check_range(f"rax1.{key}", value, lo, 1e9 if "stop" in key else 1e6)
    if end_stops:
        vals.update(
            j1_stop_lo=ROM[0][0] - margin,
            j1_stop_hi=ROM[0][1] + margin,
            j2_stop_lo=ROM[1][0] - margin,
            j2_stop_hi=ROM[1][1] + margin,
        )
    else:
        vals.update(
            j1_stop_lo=-np.inf,
            j1_stop_hi=np.inf,
            j2_stop_lo=-np.inf,
            j2_stop_hi=np.inf,
            k_stop=0.0,
            c_stop=0.0,
        )
    return np.array([vals[k] for k in _PARAM_ORDER], dtype=float)


class RAX1Nonlinear(Plant):
    """Eqs. 2–8 with EC-90 flat motors; state ``[q1, q2, dq1, dq2, i1, i2]``, input V.

    Parameters
    ----------
    substeps : RK4 sub-steps per control step (default :data:`DEFAULT_SUBSTEPS`).
    end_stops : mechanical end stops ``stop_margin`` rad beyond the ROM (default True).
    stop_margin : rad (default :data:`STOP_MARGIN`).
    **overrides : parameters to replace (see :func:`rax1_params`).
    """

    name = "rax1"
    n_states = KR.N_STATES
    kind = K.KIND_RAX1
    deriv_kernel = staticmethod(KR.rax1_deriv)
    output_kernel = staticmethod(K.positions_q2)

    def __init__(
        self,
        substeps: int | None = None,
        end_stops: bool = True,
        stop_margin: float = STOP_MARGIN,
        **overrides: float,
    ) -> None:
        self.end_stops = bool(end_stops)
        self.params = rax1_params(end_stops, stop_margin, **overrides)
        self.substeps = check_substeps(DEFAULT_SUBSTEPS if substeps is None else substeps)
        self.joint_names = JOINT_NAMES
        self.limits = _limits(U_MAX, (self.param("tau_max1"), self.param("tau_max2")))
        self.q_index = np.array([0, 1])
        self.dq_index = np.array([2, 3])
        self.i_index = np.array([4, 5])

    def param(self, key: str) -> float:
        """Value of the named parameter."""
        return float(self.params[_PARAM_ORDER.index(key)])

    def end_stop_limits(self) -> np.ndarray:
        """(2, 2) ``[[lo, hi]]`` of the j1 and j2 end stops, rad (±inf: no stops)."""
        p = self.params
        return np.array([[p[KR.P_LO1], p[KR.P_HI1]], [p[KR.P_LO2], p[KR.P_HI2]]])

    def _torque_constants(self) -> np.ndarray:
        return np.array([self.param("N1"), self.param("N2")]) * self.param("Kt")

    def efforts(self, x, u=None) -> np.ndarray:
        """(2,) joint torques ``clip(N Kτ i, ±tau_max)`` (N·m)."""
        i = np.asarray(x, dtype=float)[self.i_index]
        tau_max = np.array([self.param("tau_max1"), self.param("tau_max2")])
        return np.clip(self._torque_constants() * i, -tau_max, tau_max)

    def gravity_torque(self, q) -> np.ndarray:
        """(2,) φ(q) (N·m): ``[0, m2 g ac2 sin q2]``."""
        q = np.asarray(q, dtype=float)
        return np.array(
            [0.0, self.param("m2") * self.param("g") * self.param("ac2") * np.sin(q[1])]
        )

    def equilibrium_state(self, q) -> np.ndarray:
        """At rest at ``q`` with currents that hold gravity."""
        q = np.asarray(q, dtype=float)
        tau = self.gravity_torque(q)
        tau_max = np.array([self.param("tau_max1"), self.param("tau_max2")])
        if np.any(np.abs(tau) > tau_max):
            raise ConfigError(
                f"{self.name}.q",
                f"= {q} needs gravity torque {tau} beyond the allowed range ±{tau_max} N·m",
            )
        kt = self._torque_constants()
        if np.any((kt == 0.0) & (tau != 0.0)):
            raise ConfigError(f"{self.name}.q", f"= {q} cannot be held with Kt = 0")
        x = self.initial_state(q)
        x[self.i_index] = np.divide(tau, kt, out=np.zeros(2), where=kt != 0.0)
        return x

    def _equilibrium_input_of_state(self, x) -> np.ndarray:
        return self.param("R") * np.asarray(x)[self.i_index]

    def energy(self, x) -> float:
        """Kinetic (links + reflected rotors) + potential energy (J)."""
        return float(KR.rax1_energy(np.asarray(x, dtype=float), self.params))
