"""Mechanical end stops of the nonlinear plants (issue 17 §1), tested with physics invariants.

The contact law is ``exo_sim._kernels_contact`` (a one-sided spring-damper beyond each stop,
docs/models.md). Invariants checked here:

* inside the stops the dynamics are bit for bit those of the plant without stops (single
  steps and the batched closed loop the tuner runs);
* a joint driven into a stop at full input stays within a bounded penetration, inside the
  hard band (ROM ± 0.15 rad), and comes to rest at the stop;
* the contact spring is conservative (energy converges as the step shrinks) and the damper
  only dissipates: link energy plus spring energy never increases, the energy lost equals
  the damper's work, and the rebound is slower than the impact;
* the tuner's plants have no stops.
"""

from __future__ import annotations

import numpy as np
import pytest

from exo_sim.closed_loop import simulate
from exo_sim.plants import make_plant
from exo_sim.plants.lle import LLELeg
from exo_sim.plants.rax1 import RAX1Nonlinear
from exo_sim.safety import DEFAULT_HARD_MARGIN

ROBOTS = ("lle", "lle_leg", "rax1")
#: documented bound (docs/models.md) of the penetration beyond a stop at full input
MAX_PENETRATION = 0.05


def inside_state(plant, rng):
    """A state at rest somewhere in the middle half of every joint's ROM."""
    q = [rng.uniform(0.75 * lim.q_min + 0.25 * lim.q_max, 0.25 * lim.q_min + 0.75 * lim.q_max)
         for lim in plant.limits]
    return plant.initial_state(q)


@pytest.mark.parametrize("robot", ROBOTS)
def test_no_effect_inside_the_stops_bit_for_bit(robot):
    on, off = make_plant(robot), make_plant(robot, end_stops=False)
    assert np.all(np.isfinite(on.end_stop_limits()))
    assert np.all(np.isinf(off.end_stop_limits()))
    rng = np.random.default_rng(11)
    lo, hi = on.end_stop_limits().T
    for _ in range(3):
        x_on = x_off = inside_state(on, rng)
        for _ in range(300):  # small random inputs: the joints stay inside the stops
            u = 0.05 * rng.standard_normal(on.n_joints) * on.u_max
            x_on, x_off = on.step(x_on, u, 1e-3), off.step(x_off, u, 1e-3)
            assert np.array_equal(x_on, x_off)
            assert np.array_equal(on.deriv(x_on, u), off.deriv(x_off, u))
        q = on.positions(x_on)
        assert np.all((q > lo) & (q < hi))
    # the batched closed-loop kernel (the tuner's path): PD steps inside the ROM
    n = on.n_joints
    gains = np.tile([2.0 if robot != "rax1" else 60.0, 0.0, 0.2 if robot != "rax1" else 20.0,
                     1.0, 1.0, 100.0], (n, 1))
    mid = np.array([0.5 * (lim.q_min + lim.q_max) for lim in on.limits])
    r = np.tile(mid, (1500, 1))
    a, b = simulate(on, gains, r, 1e-3), simulate(off, gains, r, 1e-3)
    assert np.array_equal(a.q, b.q) and np.array_equal(a.u, b.u)
    assert np.all((a.q > lo) & (a.q < hi))


@pytest.mark.parametrize("robot", ["lle_leg", "rax1"])
@pytest.mark.parametrize("rate", [1000.0, 500.0])
def test_a_joint_driven_into_its_stop_stays_within_the_penetration_bound(robot, rate):
    """Full input for 4 s from rest at 0: the joint crosses its ROM, hits the stop at speed
    (up to 30 rad/s for the LLE knee) and is held there."""
    plant = make_plant(robot)
    dt = 1.0 / rate
    for j, lim in enumerate(plant.limits):
        lo, hi = plant.end_stop_limits()[j]
        assert lo == lim.q_min - 0.05 and hi == lim.q_max + 0.05
        for sign in (1.0, -1.0):
            u = np.zeros(plant.n_joints)
            u[j] = sign * lim.u_max
            x = plant.initial_state()
            q_hist = []
            for _ in range(int(4.0 / dt)):
                x = plant.step(x, u, dt)
                q_hist.append(x[j])
            q_hist = np.array(q_hist)
            stop = hi if sign > 0 else lo
            pen = np.max(sign * (q_hist - stop))
            assert 0.0 < pen <= MAX_PENETRATION, (plant.limits[j].name, sign, pen)
            assert np.all(q_hist <= lim.q_max + DEFAULT_HARD_MARGIN)
            assert np.all(q_hist >= lim.q_min - DEFAULT_HARD_MARGIN)
            # at rest against the stop: the spring holds motor torque (+ gravity)
            assert abs(plant.velocities(x)[j]) < 1e-3
            assert 0.0 < sign * (x[j] - stop) < 2e-3


def _throw(plant, q0, dq0, dt, seconds):
    """Energies and states of a free run (no input) from ``q0``, ``dq0``."""
    x = plant.initial_state(q0, dq0)
    es, xs = [plant.energy(x)], [x]
    for _ in range(int(round(seconds / dt))):
        x = plant.step(x, np.zeros(plant.n_joints), dt)
        es.append(plant.energy(x))
        xs.append(x)
    return np.array(es), np.array(xs)


# friction and the motors off: the links and the stops alone
FREE = {"lle_leg": dict(B=0.0, Km=0.0, Kc=0.0), "rax1": dict(Bm=0.0, Kt=0.0, Kb=0.0)}
THROW = {"lle_leg": ([1.8, -0.5], [6.0, 0.0]), "rax1": ([1.5, 1.0], [2.0, 0.0])}
CLASS = {"lle_leg": LLELeg, "rax1": RAX1Nonlinear}


@pytest.mark.parametrize("robot", ["lle_leg", "rax1"])
def test_the_stop_spring_is_conservative(robot):
    """c_stop = 0: link + spring energy is conserved, up to an integration error that
    shrinks with the step (the contact onset is a kink RK4 does not resolve)."""
    plant = CLASS[robot](c_stop=0.0, **FREE[robot])
    q0, dq0 = THROW[robot]
    errors = []
    for dt in (1e-3, 2.5e-4, 6.25e-5):
        es, xs = _throw(plant, q0, dq0, dt, 0.6)
        assert np.max(xs[:, 0]) > plant.end_stop_limits()[0, 1]  # it did hit the stop
        errors.append(np.abs(es - es[0]).max() / abs(es[0]))
    assert errors[-1] < 2e-4 and errors[0] > errors[1] > errors[2], errors


# the work is summed from samples at the step boundaries: the LLE knee's fast contact
# (≈ 1900 rad/s, hit at 19 rad/s) needs the finer step (1e-4 s: 10 % short, 2e-5 s: 2 %)
@pytest.mark.parametrize(("robot", "dt"), [("lle_leg", 2e-5), ("rax1", 1e-4)])
def test_the_stop_damper_only_dissipates_and_its_work_is_the_energy_lost(robot, dt):
    plant = CLASS[robot](**FREE[robot])
    q0, dq0 = THROW[robot]
    es, xs = _throw(plant, q0, dq0, dt, 0.6)
    lo, hi = plant.end_stop_limits().T
    contact = np.any((xs[:, :2] > hi) | (xs[:, :2] < lo), axis=1)  # either joint
    assert contact.any() and not contact.all()
    de = np.diff(es)
    assert np.all(de <= 1e-9)  # never gains energy
    # outside contact (both ends of a step free) the energy stays (no friction, no motor)
    free = ~contact[:-1] & ~contact[1:]
    assert np.abs(de[free]).max() < 1e-6 * abs(es[0])
    lost = es[0] - es[-1]
    assert lost > 0.05 * abs(es[0])
    # the damper's work: |(F - k δ) δ̇| with F = max(k δ + c δ̇, 0) (δ̇ = ±q̇), every stop
    k, c = plant.param("k_stop"), plant.param("c_stop")
    q, dq = xs[:, :2], xs[:, 2:4]
    d_hi, d_lo = np.maximum(q - hi, 0.0), np.maximum(lo - q, 0.0)
    f_hi = np.where(q > hi, np.maximum(k * d_hi + c * dq, 0.0), 0.0)
    f_lo = np.where(q < lo, np.maximum(k * d_lo - c * dq, 0.0), 0.0)
    rate = ((f_hi - k * d_hi) * dq - (f_lo - k * d_lo) * dq).sum(axis=1)
    work = np.sum(0.5 * (rate[1:] + rate[:-1])) * dt
    assert work == pytest.approx(lost, rel=0.03)
    q, dq = q[:, 0], dq[:, 0]
    contact = (q > hi[0]) | (q < lo[0])
    # a slower rebound than impact: the first exit speed below the entry speed
    k_in = np.argmax(contact)
    k_out = k_in + np.argmax(~contact[k_in:])
    assert abs(dq[k_out]) < abs(dq[k_in])


@pytest.mark.parametrize(("robot", "bound"), [("lle_leg", 1e-3), ("rax1", 1e-6)])
def test_contact_integration_agrees_with_solve_ivp(robot, bound):
    """Bounces at the default sub-steps and 1 kHz: each control interval against DOP853
    (rtol 1e-10) from the same state (the double pendulum would amplify a global error).

    The onset of contact is a kink inside a sub-step that RK4 does not resolve: measured
    local errors 4e-4 rad (LLE, h = 0.25 ms, the knee's contact mode ≈ 1900 rad/s) and
    1e-10 rad (RAX-1, whose reflected rotor inertia makes the contact slow), docs/models.md.
    """
    from scipy.integrate import solve_ivp

    plant = CLASS[robot](**FREE[robot])
    q0, dq0 = THROW[robot]
    lo, hi = plant.end_stop_limits().T
    x = plant.initial_state(q0, dq0)
    u = np.zeros(2)
    worst, contacts = 0.0, 0
    for _ in range(300):
        sol = solve_ivp(lambda _t, z: plant.deriv(z, u), (0.0, 1e-3), x, method="DOP853",
                        rtol=1e-10, atol=1e-12, max_step=2e-5)
        x = plant.step(x, u, 1e-3)
        worst = max(worst, np.abs(x[:2] - sol.y[:2, -1]).max())
        contacts += bool(np.any((x[:2] > hi) | (x[:2] < lo)))
    assert contacts > 5
    assert worst < bound, worst


def test_the_tuners_plants_have_no_end_stops():
    from exo_tuner.problems import make_problem

    for robot, joint, model in (("lle", "hip", None), ("lle", "knee", None),
                                ("rax1", "j1", "nonlinear"), ("rax1", "j2", "nonlinear")):
        prob = make_problem(robot, joint, model=model)
        assert np.all(np.isinf(prob.plant.end_stop_limits())), robot
