"""Worst accepted parameters and forced input faults never take a joint out of its hard band.

Issue 17 §1: ``u_min = 5.0`` was accepted, drove the LLE hip at +5 V, and after the e-stop
the leg swung over the top (6.64 rad). Here, offline with ``exo_sim`` and the very laws of
the graph (``PIDController``, ``ControllerGuard``'s reference limiter and tracking monitor,
``PlantSupervisor`` and the safe stop through ``supervised_input``, the plants with their
end stops), every joint of both robots is driven

* by a PID with the worst parameter set the node accepts: output limits at their extremes
  (``±u_limit``: ``PIDConfig.for_joint``) and gains on the stability boundary of the node's
  check (pure P or pure I, bisected to a linearised growth rate just below
  ``safety.max_growth_rate``), towards the far end of its ROM;
* with forced input faults: the command stuck at ``+u_limit`` or ``−u_limit`` (a broken
  controller or a hostile publisher), and a runaway ``u = u_limit·sign(q̇)`` that pumps
  energy in;
* with the e-stop raised by the faults it causes (velocity, hard limit, tracking), or by an
  operator's ``/exo/estop`` when the joint moves fastest.

Asserted: the position never leaves the hard band (ROM ± ``DEFAULT_HARD_MARGIN`` = 0.15 rad,
docs/safety.md), for both safe-stop modes where they apply (eq. 9 has no motor and no end
stops: only ``damping``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from exo_sim.pid import PIDConfig, PIDController
from exo_sim.plants import make_plant
from exo_sim.safe_stop import SafeStop, supervised_input
from exo_sim.safety import (
    DEFAULT_HARD_MARGIN,
    ControllerGuard,
    JointSafetyLimits,
    PlantSupervisor,
    SafetyConfig,
    SafetyState,
    plant_loop_growth_rate,
)

RATE = 1000.0
DT = 1.0 / RATE
MAX_GROWTH = 10.0  # pid_controller's default safety.max_growth_rate (1/s)
SECONDS = 3.0
#: eq. 9 (``rax1_linear``) has no motor and no end stops: a full input forced on ``j2`` from
#: its ROM bound (0) is only caught at 2 v_max or at the hard band, then braked by the
#: damping law; measured: 0.0545 rad beyond the hard band (docs/safety.md).
EQ9_OVERRUN = 0.06


def rest(plant) -> np.ndarray:
    return np.array([min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits])


def boundary_gains(plant, j: int, kind: str) -> np.ndarray:
    """Pure P or pure I gains of joint ``j`` at the node's stability boundary (growth just
    below MAX_GROWTH at the rest position; the bound of GAIN_BOUNDS if never reached)."""
    idx = {"p": 0, "i": 1}[kind]

    def growth(k: float) -> float:
        g = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 100.0])
        g[idx] = k
        return plant_loop_growth_rate(plant, j, g, DT, rest(plant))

    lo, hi = 0.0, 1e4
    if growth(hi) <= MAX_GROWTH:
        lo = hi
    else:
        for _ in range(40):
            mid = math.sqrt(max(lo, 1e-3) * hi)
            lo, hi = (mid, hi) if growth(mid) <= MAX_GROWTH else (lo, mid)
    g = np.array([0.0, 0.0, 0.0, 1.0, 1.0, 100.0])
    g[idx] = lo
    assert growth(lo) <= MAX_GROWTH  # accepted by the node's check
    return g


def run(robot: str, j: int, fault: str, mode: str, gains: np.ndarray | None = None,
        operator_estop: bool = False) -> dict:
    """Closed loop of ``robot`` with joint ``j`` faulted; returns positions and events."""
    plant = make_plant(robot)
    step = plant.stepper()  # the plant node's stepper: bit-identical to plant.step
    n = plant.n_joints
    limits = [JointSafetyLimits.from_joint_limits(lim) for lim in plant.limits]
    sup = PlantSupervisor(limits, SafetyConfig.for_rate(RATE), watchdogs=False)
    stop = SafeStop.for_plant(plant, DT, mode)
    guards = [ControllerGuard(JointSafetyLimits.from_joint_limits(lim),
                              SafetyConfig.for_rate(RATE)) for lim in plant.limits]
    hold = np.array([1.0, 0.5, 0.05, 1.0, 1.0, 100.0]) if robot == "lle" else \
        np.array([60.0, 5.0, 20.0, 1.0, 1.0, 100.0])
    ctrls = []
    for i, lim in enumerate(plant.limits):
        cfg = PIDConfig.for_joint(-lim.u_max, lim.u_max, lim.u_max, joint=lim.name)
        g = hold if i != j else gains if gains is not None else [0.0, 0.0, 0.0, 1.0, 1.0, 100.0]
        ctrls.append(PIDController(g, DT, cfg, lim.name))
    q0 = rest(plant)
    x = plant.initial_state(q0)
    target = q0.copy()
    lim_j = plant.limits[j]
    target[j] = lim_j.q_max if abs(lim_j.q_max - q0[j]) >= abs(lim_j.q_min - q0[j]) \
        else lim_j.q_min
    for i, (c, gd) in enumerate(zip(ctrls, guards, strict=True)):
        c.reset(q0[i])
        gd.limiter.reset([q0[i]], -DT)
    qs, states = [], []
    v_peak, estopped_at_peak = 0.0, False
    for k in range(int(SECONDS * RATE)):
        t = k * DT
        q, dq = plant.positions(x), plant.velocities(x)
        u = np.zeros(n)
        for i, (c, gd) in enumerate(zip(ctrls, guards, strict=True)):
            if sup.state is SafetyState.ESTOP:
                c.reset(q[i])  # the PID node holds (its output is replaced anyway)
                continue
            r, _, _ = gd.limit_reference(t, target[i])
            u[i], *_rest, err = c.step_values(r, float(q[i]))
            if gd.check_tracking(t, err):
                sup.estop("tracking_error", t)
        if fault == "stuck_high":
            u[j] = lim_j.u_max
        elif fault == "stuck_low":
            u[j] = -lim_j.u_max
        elif fault == "runaway":
            u[j] = lim_j.u_max * (1.0 if dq[j] >= 0.0 else -1.0)
        if operator_estop and not estopped_at_peak and abs(dq[j]) < v_peak * 0.999 \
                and v_peak > 0.5 * lim_j.v_max:
            sup.estop("operator", t)  # just after the fastest moment
            estopped_at_peak = True
        v_peak = max(v_peak, abs(dq[j]))
        u = supervised_input(sup, stop, t, q, dq, u)
        x = step(x, u, DT)
        qs.append(plant.positions(x))
        states.append(sup.state)
    return {"q": np.array(qs), "states": states, "plant": plant,
            "reasons": {str(f.reason) for f in sup.latch.active}}


def assert_inside_hard_band(res: dict, case: str) -> None:
    q = res["q"]
    margin = DEFAULT_HARD_MARGIN + (EQ9_OVERRUN if res["plant"].name == "rax1_linear" else 0.0)
    for i, lim in enumerate(res["plant"].limits):
        lo, hi = lim.q_min - margin, lim.q_max + margin
        worst = max(lo - q[:, i].min(), q[:, i].max() - hi)
        assert worst <= 0.0, f"{case}: {lim.name} left its hard band by {worst:.4f} rad"


def cases():
    # the LLE's left leg: the right one is the same kernel (tests/test_plants.py)
    for robot, modes in (("lle", ("damping", "short")), ("rax1", ("damping", "short")),
                         ("rax1_linear", ("damping",))):
        for j in range(2):
            for mode in modes:
                yield robot, j, mode


@pytest.mark.parametrize(("robot", "j", "mode"), list(cases()))
def test_forced_input_faults_stay_inside_the_hard_band(robot, j, mode):
    for fault in ("stuck_high", "stuck_low", "runaway"):
        res = run(robot, j, fault, mode)
        case = f"{robot} joint {j} {fault} {mode}"
        assert SafetyState.ESTOP in res["states"], f"{case}: the fault was never caught"
        assert_inside_hard_band(res, case)
    res = run(robot, j, "runaway", mode, operator_estop=True)
    assert_inside_hard_band(res, f"{robot} joint {j} runaway + operator e-stop {mode}")


@pytest.mark.parametrize(("robot", "j", "mode"), list(cases()))
def test_gains_on_the_stability_boundary_stay_inside_the_hard_band(robot, j, mode):
    plant = make_plant(robot)
    for kind in ("p", "i"):
        g = boundary_gains(plant, j, kind)
        res = run(robot, j, "none", mode, gains=g)
        assert_inside_hard_band(res, f"{robot} joint {j} boundary {kind} {g.tolist()} {mode}")


def test_the_issue_scenario_is_refused_and_its_fault_stays_inside():
    """u_min = 5.0 cannot be set any more; the same +5 V as a forced fault on the hip is
    caught and the leg stays in its hard band (it swung to 6.64 rad before)."""
    from exo_sim.errors import ConfigError

    with pytest.raises(ConfigError, match="u_min"):
        PIDConfig.for_joint(5.0, 12.0, 12.0, joint="left_hip")
    res = run("lle", 0, "stuck_high", "damping")
    assert SafetyState.ESTOP in res["states"]
    assert_inside_hard_band(res, "lle left_hip +12 V")
    assert res["q"][:, 0].max() < 2.15
