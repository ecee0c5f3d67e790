"""PID tuning problems: one joint of a robot, a reference, an objective, bounds.

:func:`make_problem` builds a :class:`TuningProblem` whose :meth:`~TuningProblem.objective`
maps a population ``X (n, D)`` to costs ``(n,)`` with **one** call of the shared batched,
cost-only closed loop (:func:`exo_sim.closed_loop.simulate_costs`).

Design vectors (docs/models.md#lle-pid, #rax1-pid):

* RAX-1 ``j1``/``j2``: the 2-DOF PID of ``000_…`` eq. 11, ``x = [Kp, Ki, Kd, b, c]``, N fixed
  (100 for j1, 200 for j2), bounds of ``000_…`` Table 5. Linear model (eq. 9, as the paper)
  by default; ``model='nonlinear'`` for eqs. 2–8.
* LLE ``<side>_hip``/``<side>_knee``: the filtered PID of ``001_…`` eq. 12,
  ``x = [Kp, Ki, Kd, N]``, converted by :meth:`exo_sim.pid.PIDGains.from_filtered` (the only
  place of that conversion). The nonlinear leg; the leg's other joint is held at its
  reference by ``hold_gains`` (default: its ``001_…`` Table 8 gains). Bounds in
  ``docs/tuning.md``.

Costs: ``ise``, ``iae``, ``itse``, ``itae``, ``rmse`` of the tuned joint over the run. A
candidate whose simulation diverges costs ``inf``. With ``ms_max``, a candidate whose
linearised loop is unstable or has ``Ms > ms_max`` also costs ``inf`` (a hard constraint),
so none of them can be reported as the best.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, cast

import numpy as np

from exo_msgs_py.topics import ROBOT_JOINTS
from exo_sim.errors import ConfigError, check_choice, check_range

if TYPE_CHECKING:
    from exo_sim.plants.base import Plant
    from exo_sim.references.gait_data import GaitDataReference

ROBOTS = ("lle", "rax1")
OBJECTIVES = ("ise", "iae", "itse", "itae", "rmse")
REFERENCES = ("step", "exercise", "gait", "gait_data")
RAX1_JOINTS = ROBOT_JOINTS["rax1"]
LLE_JOINTS = ROBOT_JOINTS["lle"]

#: 000_ Table 5 bounds of [Kp, Ki, Kd, b, c] and fixed N.
RAX1_BOUNDS = {
    "j1": np.array([[0.01, 10.0], [0.01, 10.0], [0.01, 10.0], [0.01, 1.0], [0.01, 1.0]]),
    "j2": np.array([[0.01, 20.0], [0.01, 20.0], [0.01, 20.0], [0.01, 1.0], [0.01, 1.0]]),
}
RAX1_N = {"j1": 100.0, "j2": 200.0}
#: Bounds of the eq. 12 design vector [Kp, Ki, Kd, N] (justified in docs/tuning.md).
LLE_BOUNDS = np.array([[0.0, 100.0], [0.0, 100.0], [0.0, 100.0], [1.0, 1000.0]])
#: 001_ Table 8, eq. 12 form (Kp, Ki, Kd, N): held gains of the joint not being tuned.
LLE_TABLE8 = {"hip": (0.633, 3.8251, 6.9418, 38.6768), "knee": (0.3141, 1.3625, 2.7641, 68.1906)}
#: 000_ Tables 6-7, ABC-PID with IAE, [Kp, Ki, Kd, b, c]: held gains of the other RAX-1 joint.
RAX1_ABC_IAE = {
    "j1": (10.0, 9.9485, 5.8094, 0.9521, 0.9198),
    "j2": (7.229, 10.0, 0.5594, 0.9999, 0.7415),
}
DEFAULTS = {"lle": dict(step=0.5, t_final=3.0), "rax1": dict(step=1.0, t_final=2.0)}


def structural_channel(A, b, c) -> np.ndarray:
    """Indices of the states both reachable from the input ``b`` and reaching the output
    ``c`` in the non-zero pattern of ``A``: :func:`exo_sim.robustness.structural_channel`."""
    from exo_sim.robustness import structural_channel as channel

    return channel(A, b, c)


def lle_gains(x) -> np.ndarray:
    """MATLAB-form gains ``[Kp, Ki, Kd', 1, 1, N]`` of an eq. 12 vector ``[Kp, Ki, Kd, N]``."""
    from exo_sim.pid import PIDGains

    return PIDGains.from_filtered(*(float(v) for v in x)).as_array()


def rax1_gains(x, n_filter: float) -> np.ndarray:
    """``[Kp, Ki, Kd, b, c, N]`` of a RAX-1 vector ``[Kp, Ki, Kd, b, c]``."""
    return np.append(np.asarray(x, dtype=float), n_filter)


@dataclass
class TuningProblem:
    """One joint to tune. Build it with :func:`make_problem`.

    Attributes
    ----------
    robot, joint, objective_name, reference : str
    plant : exo_sim Plant
    variables : tuple of str
        Names of the design vector entries.
    bounds : ndarray (D, 2)
    hold_gains : ndarray (n_joints, 6)
        MATLAB-form gains of every joint; the tuned joint's row is replaced by the candidate.
    r : ndarray (n_steps, n_joints)
        Reference positions.
    dt : float
    x0 : ndarray
        Initial plant state.
    ms_max : float or None
    n_filter : float or None
        Fixed N (RAX-1).
    """

    robot: str
    joint: str
    objective_name: str
    reference: str
    plant: Plant
    variables: tuple[str, ...]
    bounds: np.ndarray
    hold_gains: np.ndarray
    r: np.ndarray
    dt: float
    x0: np.ndarray
    ms_max: float | None = None
    n_filter: float | None = None
    settings: dict = field(default_factory=dict)
    _lin: tuple | None = field(default=None, repr=False, compare=False)

    @property
    def joint_index(self) -> int:
        return self.plant.joint_names.index(self.joint)

    @property
    def t(self) -> np.ndarray:
        return np.arange(self.r.shape[0]) * self.dt

    def gains(self, x) -> np.ndarray:
        """MATLAB-form gains ``[Kp, Ki, Kd, b, c, N]`` of one design vector."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != len(self.variables):
            raise ConfigError(
                "x",
                f"has {x.size} values, expected {len(self.variables)} "
                f"({', '.join(self.variables)})",
            )
        return lle_gains(x) if self.robot == "lle" else rax1_gains(x, cast(float, self.n_filter))

    def gains_batch(self, X) -> np.ndarray:
        """(n, n_joints, 6) gains for the closed loop: held gains plus each candidate."""
        X = np.atleast_2d(np.asarray(X, dtype=float))
        G = np.repeat(self.hold_gains[None], X.shape[0], axis=0)
        G[:, self.joint_index, :] = [self.gains(x) for x in X]
        return G

    def costs(self, X):
        """:class:`exo_sim.closed_loop.ClosedLoopCosts` of a population (one batched run)."""
        from exo_sim.closed_loop import simulate_costs

        return simulate_costs(self.plant, self.gains_batch(X), self.r, self.dt, self.x0)

    @property
    def operating_point(self) -> np.ndarray:
        """Joint positions the loop is linearised about: the final reference of a step, the
        initial position of a trajectory."""
        if self.reference == "step":
            return np.asarray(self.r[-1], dtype=float)
        return np.asarray(self.plant.positions(self.x0), dtype=float)

    def _linear(self):
        """``exo_sim.robustness.linearise_at`` the operating point (cached)."""
        from exo_sim import robustness

        if self._lin is None:
            self._lin = robustness.linearise_at(self.plant, self.operating_point)
        return self._lin

    def growth_rate(self, x) -> float:
        """Growth rate (1/s, < 0 stable) of the tuned joint's loop linearised at
        :attr:`operating_point`, the other joints closed by their held gains: the largest
        real part of its eigenvalues (:func:`exo_sim.robustness.growth_rate`, the loop whose
        Ms :meth:`sensitivity_peaks` gives)."""
        from exo_sim import robustness

        return float(
            robustness.growth_rate(
                self.plant, self.gains_batch(x)[0], linear=self._linear(), joint=self.joint
            )
        )

    def is_stable(self, x) -> bool:
        """Whether the tuned joint's linearised loop of candidate ``x`` is stable
        (:func:`exo_sim.robustness.closed_loop_stable`; the ``verify`` hook). Ms is finite
        exactly where this holds."""
        from exo_sim import robustness

        return bool(
            robustness.closed_loop_stable(
                self.plant, self.gains_batch(x)[0], linear=self._linear(), joint=self.joint
            )
        )

    def sensitivity_peaks(self, X) -> np.ndarray:
        """Ms of each candidate (:func:`exo_sim.robustness.sensitivity_peak`): the tuned
        joint's loop linearised at :attr:`operating_point`, opened at its input, the other
        joints closed by their held gains; ``inf`` where that loop is unstable."""
        from exo_sim import robustness

        G = self.gains_batch(np.atleast_2d(np.asarray(X, dtype=float)))
        return np.asarray(
            robustness.sensitivity_peak(self.plant, self.joint, G, linear=self._linear()),
            dtype=float,
        )

    def objective(self, X) -> np.ndarray:
        """Costs ``(n,)`` of a population ``(n, D)``; ``inf`` where unstable or infeasible.

        Identical rows (frequent once a population has converged, or with candidates
        clipped onto a bound) are simulated once.
        """
        X = np.atleast_2d(np.asarray(X, dtype=float))
        U, inv = np.unique(X, axis=0, return_inverse=True)
        if U.shape[0] < X.shape[0]:
            return self._objective(U)[inv.reshape(-1)]
        return self._objective(X)

    __call__ = objective

    def _objective(self, X) -> np.ndarray:
        c = self.costs(X)
        cost = np.array(getattr(c, self.objective_name)[:, self.joint_index], dtype=float)
        cost[np.asarray(c.unstable, dtype=bool)] = np.inf
        if self.ms_max is not None:
            ok = np.isfinite(cost)
            if ok.any():
                ms = np.full(cost.shape, np.inf)
                ms[ok] = self.sensitivity_peaks(X[ok])
                cost[~(ms <= self.ms_max)] = np.inf
        return cost

    def simulate(self, x, *, t_final: float | None = None):
        """Full time series (:class:`exo_sim.closed_loop.ClosedLoopResult`) of one candidate."""
        from exo_sim.closed_loop import simulate

        r = self.r
        if t_final is not None:
            n = int(round(t_final / self.dt))
            r = np.vstack([r, np.repeat(r[-1:], max(n - r.shape[0], 0), axis=0)])[:n]
        return simulate(self.plant, self.gains_batch(x), r, self.dt, self.x0)

    def metrics(self, x, *, disturbance: bool = True, ms: bool = True) -> dict[str, float]:
        """The papers' metrics of one candidate on the tuned joint.

        ``cost`` (the objective), ``ise``, ``iae``, ``itse``, ``itae``, ``rmse``, ``me``,
        ``ae``, ``overshoot`` (%), ``rise_time``, ``settling_time`` (s), ``u_peak``,
        ``unstable``; for steps ``disturbance_overshoot`` (%: peak deviation after a step
        load of 10 % of the input limit at the plant input, in the direction of the step
        (so that a step and its mirror give the same figure), applied once the step has had
        ``t_final`` to settle, over the step size); ``ms`` when ``ms`` is True (needs
        :mod:`exo_sim.robustness`).
        """
        from exo_sim.closed_loop import simulate_costs

        j = self.joint_index
        c = self.costs(x)
        out = {
            k: float(np.asarray(v)[0, j]) if np.ndim(v) == 2 else bool(np.asarray(v)[0])
            for k, v in c.as_dict().items()
        }
        out["cost"] = float(self.objective(np.atleast_2d(x))[0])
        out["growth_rate"] = self.growth_rate(x)
        if disturbance and self.reference == "step":
            n = self.r.shape[0]
            r2 = np.vstack([self.r, np.repeat(self.r[-1:], n, axis=0)])
            d = np.zeros_like(r2)
            step = self.r[-1, j] - self.plant.positions(self.x0)[j]
            d[n:, j] = np.sign(step) * 0.1 * self.plant.limits[j].u_max
            c2 = simulate_costs(
                self.plant, self.gains_batch(x), r2, self.dt, self.x0, disturbance=d
            )
            size = abs(step)
            out["disturbance_overshoot"] = float(100.0 * c2.disturbance_peak[0, j] / size)
        if ms:
            out["ms"] = float(self.sensitivity_peaks(np.atleast_2d(x))[0])
        return out

    def describe(self) -> dict:
        """JSON-friendly description of the problem."""
        return dict(
            robot=self.robot,
            joint=self.joint,
            objective=self.objective_name,
            reference=self.reference,
            variables=list(self.variables),
            bounds=self.bounds.tolist(),
            dt=self.dt,
            t_final=self.r.shape[0] * self.dt,
            ms_max=self.ms_max,
            n_filter=self.n_filter,
            hold_gains=self.hold_gains.tolist(),
            plant=self.plant.name,
            joint_names=list(self.plant.joint_names),
            **self.settings,
        )


def _lle_joint(joint: str) -> str:
    if joint in ("hip", "knee"):
        joint = f"left_{joint}"
    return check_choice("joint", joint, LLE_JOINTS)


def make_problem(
    robot: str,
    joint: str,
    objective: str = "iae",
    *,
    reference: str = "step",
    model: str | None = None,
    bounds=None,
    ms_max: float | None = None,
    dt: float = 1e-3,
    t_final: float | None = None,
    step: float | None = None,
    hold_gains=None,
    inductance: str = "mH",
    exercise: str | None = None,
    form: str = "sine",
    gait_file: str | None = None,
    stride_time: float = 2.0,
) -> TuningProblem:
    """Build a tuning problem.

    Parameters
    ----------
    robot : {'lle', 'rax1'}
    joint : str
        ``j1``/``j2`` (RAX-1); ``left_hip``, ``left_knee``, ``right_hip``, ``right_knee``
        (or ``hip``/``knee`` for the left leg) for the LLE.
    objective : {'ise', 'iae', 'itse', 'itae', 'rmse'}
    reference : {'step', 'exercise', 'gait'}
        ``step``: a step of ``step`` rad from rest (LLE hip +0.5 rad, knee −0.5 rad into
        flexion; RAX-1 1 rad) over ``t_final``
        (LLE 3 s, RAX-1 2 s). ``exercise`` (RAX-1): one repetition of ``000_…`` §5.3's
        0°…90° 0.25 Hz session (``exercise`` default rotation on j1, abduction on j2).
        ``gait`` (LLE): eqs. 41–44 on both joints of the leg, one 2 s stride by default.
        ``gait_data`` (LLE): measured gait curves from ``gait_file``
        (:class:`exo_sim.references.gait_data.GaitDataReference`, from rest at q = 0),
        by default over the start blend and one stride.
    model : str, optional
        RAX-1: ``'linear'`` (default, eq. 9) or ``'nonlinear'``; LLE: ``'nonlinear'``.
    bounds : array (D, 2), optional
        Replaces the default bounds.
    ms_max : float, optional
        Constraint ``Ms <= ms_max`` on the linearised loop.
    dt : float
        Control period, s (1 kHz).
    hold_gains : array (n_joints, 6), optional
        MATLAB-form gains of the joints not tuned.
    inductance : {'mH', 'H'}
        LLE armature inductance reading (docs/models.md#lle-inductance).
    form : {'ramp', 'sine', 'pulse'}
        Exercise form.
    gait_file : str, optional
        ``gait_data``: ``.gcd`` / ``.csv`` file, or ``'normal'`` (gaitutils' normal data).
    stride_time : float
        ``gait_data``: stride period, s.

    Returns
    -------
    TuningProblem
    """
    from exo_sim.plants import make_plant

    robot = check_choice("robot", robot, ROBOTS)
    objective = check_choice("objective", objective, OBJECTIVES)
    reference = check_choice("reference", reference, REFERENCES)
    dt = float(check_range("dt", dt, 1e-5, 0.1))
    gait_data: GaitDataReference | None = None
    if reference == "gait_data":
        if robot != "lle":
            raise ConfigError(
                "reference", "= 'gait_data' is an LLE gait; RAX-1 takes one of step, exercise"
            )
        from exo_sim.references.gait_data import GaitDataReference, gait_data_curves

        gait_data = GaitDataReference(gait_data_curves(gait_file or ""), stride_time)
        if t_final is None:
            t_final = gait_data.blend_time + gait_data.stride_time
    t_final = DEFAULTS[robot]["t_final"] if t_final is None else t_final
    t_final = float(check_range("t_final", t_final, 10 * dt, 600.0))
    if ms_max is not None:
        ms_max = float(check_range("ms_max", ms_max, 1.0, 100.0))
    settings: dict = {}
    if robot == "lle":
        joint = _lle_joint(joint)
        model = check_choice("model", model or "nonlinear", ("nonlinear",))
        if reference == "exercise":
            raise ConfigError(
                "reference",
                "= 'exercise' is a RAX-1 shoulder exercise; the LLE "
                "takes one of step, gait, gait_data",
            )
        side, kind = joint.split("_")
        # no end stops: they act only beyond the ROM, where a tuning run has already failed,
        # and would change the costs of such candidates (docs/models.md)
        plant = make_plant("lle_leg", side=side, inductance=inductance, end_stops=False)
        default_bounds = LLE_BOUNDS
        variables: tuple[str, ...] = ("kp", "ki", "kd", "n")
        hold = np.array([lle_gains(LLE_TABLE8[k]) for k in ("hip", "knee")])
        n_filter = None
        settings["inductance"] = inductance
    else:
        joint = check_choice("joint", joint, RAX1_JOINTS)
        model = check_choice("model", model or "linear", ("linear", "nonlinear"))
        if reference == "gait":
            raise ConfigError(
                "reference", "= 'gait' is the LLE gait; RAX-1 takes one of step, exercise"
            )
        plant = (
            make_plant("rax1_linear") if model == "linear" else make_plant("rax1", end_stops=False)
        )  # as the LLE's (docs/models.md)
        default_bounds = RAX1_BOUNDS[joint]
        variables = ("kp", "ki", "kd", "b", "c")
        hold = np.array([rax1_gains(RAX1_ABC_IAE[k], RAX1_N[k]) for k in RAX1_JOINTS])
        n_filter = RAX1_N[joint]
    settings["model"] = model
    if hold_gains is not None:
        hold = np.array(hold_gains, dtype=float)
        if hold.shape != (plant.n_joints, 6):
            raise ConfigError(
                "hold_gains", f"has shape {hold.shape}, expected ({plant.n_joints}, 6)"
            )
    j = plant.joint_names.index(joint)
    if bounds is None:
        b = default_bounds.copy()
    else:
        b = np.asarray(bounds, dtype=float)
        if b.shape != default_bounds.shape:
            raise ConfigError(
                "bounds",
                f"has shape {b.shape}, expected {default_bounds.shape} "
                f"for ({', '.join(variables)})",
            )
        for i, name in enumerate(variables):
            if not (np.isfinite(b[i]).all() and 0.0 <= b[i, 0] < b[i, 1]):
                raise ConfigError(
                    f"bounds.{name}",
                    f"= {tuple(b[i])} must satisfy 0 <= low < high (gains are >= 0, eq. 26)",
                )
        if robot == "lle" and b[3, 0] <= 0:
            raise ConfigError("bounds.n", f"= {tuple(b[3])} must have low > 0 (N > 0)")
    x0 = plant.initial_state()
    q0 = np.asarray(plant.positions(x0), dtype=float)
    n = int(round(t_final / dt))
    t = np.arange(n) * dt
    if reference == "step":
        if step is None:  # the LLE knee steps into flexion, inside its ROM (docs/models.md)
            knee = robot == "lle" and joint.endswith("knee")
            step = -DEFAULTS[robot]["step"] if knee else DEFAULTS[robot]["step"]
        size = step
        size = float(check_range("step", size, -10.0, 10.0))
        if size == 0:
            raise ConfigError("step", "= 0.0 must be non-zero")
        r = np.tile(q0, (n, 1))
        r[:, j] += size
        settings["step"] = size
    elif reference == "gait":
        from exo_sim.references import gait_reference

        pos, _ = gait_reference(t)
        cols = [LLE_JOINTS.index(name) for name in plant.joint_names]
        r = np.ascontiguousarray(pos[:, cols])
    elif reference == "gait_data":
        gait_data = cast("GaitDataReference", gait_data)  # set above for this reference
        pos, _ = gait_data.sample(t)
        cols = [LLE_JOINTS.index(name) for name in plant.joint_names]
        r = np.ascontiguousarray(pos[:, cols])
        settings.update(gait_file=gait_data.curves.source, stride_time=gait_data.stride_time)
    else:
        from exo_sim.references import ExerciseReference, ShoulderExercise

        ex = exercise or ("rotation" if joint == "j1" else "abduction")
        exo = ShoulderExercise(exercise=ex, form=form, repetitions=1, joint=joint)
        ref = ExerciseReference(exo, tuple(q0), plant.joint_names)
        r = np.ascontiguousarray(ref.sample(t)[0])
        settings.update(exercise=ex, form=form)
    return TuningProblem(
        robot=robot,
        joint=joint,
        objective_name=objective,
        reference=reference,
        plant=plant,
        variables=variables,
        bounds=b,
        hold_gains=hold,
        r=r,
        dt=dt,
        x0=x0,
        ms_max=ms_max,
        n_filter=n_filter,
        settings=settings,
    )
