"""The active safe stop (``exo_sim.safe_stop``, issue 17 §1): the plant input in ESTOP.

A joint moving at its velocity limit, at its ROM bound, outward, must come to rest within
the hard margin beyond the ROM, on every simulated plant. ``short`` (zero input: the
voltage-driven motor models then short their windings) brakes the LLE and the RAX-1
nonlinear plant; eq. 9 has no motor, so only the ``damping`` law stops it. The end stops
(docs/models.md) bound what braking alone cannot (the LLE hip, limited to 9.6 N·m).
"""

from __future__ import annotations

import numpy as np
import pytest

from exo_sim.errors import ConfigError
from exo_sim.plants import make_plant
from exo_sim.safe_stop import SAFE_STOP_MODES, SafeStop, braking_loop_radius, damping_input
from exo_sim.safety import DEFAULT_HARD_MARGIN


def test_damping_law_opposes_the_velocity_and_saturates_at_the_supply():
    u = damping_input([2.0, -0.001, 0.0, -50.0], [3.0, 3.0, 3.0, 1.0], [12.0, 12.0, 12.0, 24.0])
    assert u == [-6.0, 0.003, 0.0, 24.0]
    assert damping_input([100.0], [1.0], [10.0]) == [-10.0]
    stop = SafeStop("short", (0.0, 0.0), (12.0, 12.0))
    assert np.array_equal(stop.input([5.0, -5.0]), [0.0, 0.0])
    with pytest.raises(ConfigError, match="safety.safe_stop"):
        SafeStop("coast", (0.0,), (1.0,))
    with pytest.raises(ConfigError, match="safety.safe_stop"):
        SafeStop.for_plant(make_plant("lle"), 1e-3, "brake")


@pytest.mark.parametrize("robot", ["lle", "rax1", "rax1_linear"])
@pytest.mark.parametrize("rate", [1000.0, 500.0, 250.0])
def test_the_sampled_braking_loop_is_stable(robot, rate):
    plant = make_plant(robot)
    stop = SafeStop.for_plant(plant, 1.0 / rate, "damping")
    assert all(k > 0.0 for k in stop.gains)
    mid = [0.5 * (lim.q_min + lim.q_max) for lim in plant.limits]
    for q in (mid, [min(max(0.0, lim.q_min), lim.q_max) for lim in plant.limits]):
        assert braking_loop_radius(plant, stop.gains, 1.0 / rate, q) < 1.0
    # how hard it brakes: the stopping tests below (a heavily damped leg creeps under
    # gravity, so the spectral radius is no measure of it)


def brake_from_the_bound(plant, stop: SafeStop, j: int, sign: float, dt: float,
                         seconds: float = 3.0) -> tuple[float, float, float]:
    """Joint ``j`` at its ROM bound moving outward at ``v_max`` (the others at rest nearest
    0), the safe stop applied every period from the measured velocities. Returns the
    overshoot beyond the ROM (rad), and the final position and velocity."""
    lim = plant.limits[j]
    q = np.array([min(max(0.0, lim_.q_min), lim_.q_max) for lim_ in plant.limits])
    q[j] = lim.q_max if sign > 0 else lim.q_min
    dq = np.zeros(plant.n_joints)
    dq[j] = sign * lim.v_max
    x = plant.initial_state(q, dq)
    over = 0.0
    for _ in range(int(round(seconds / dt))):
        x = plant.step(x, stop.input(plant.velocities(x)), dt)
        over = max(over, sign * (plant.positions(x)[j] - q[j]))
    return over, float(plant.positions(x)[j]), float(plant.velocities(x)[j])


CASES = [("lle", "damping"), ("lle", "short"), ("rax1", "damping"), ("rax1", "short"),
         ("rax1_linear", "damping")]


@pytest.mark.parametrize(("robot", "mode"), CASES)
@pytest.mark.parametrize("rate", [1000.0, 250.0])
def test_a_joint_at_its_velocity_limit_stops_within_the_hard_margin(robot, mode, rate):
    plant = make_plant(robot)
    stop = SafeStop.for_plant(plant, 1.0 / rate, mode)
    for j, lim in enumerate(plant.limits):
        for sign in (1.0, -1.0):
            over, q_end, v_end = brake_from_the_bound(plant, stop, j, sign, 1.0 / rate)
            assert 0.0 < over <= DEFAULT_HARD_MARGIN, (lim.name, sign, over)
            assert lim.q_min - DEFAULT_HARD_MARGIN <= q_end <= lim.q_max + DEFAULT_HARD_MARGIN
            # braked: slow. Not always at rest: a damped joint with gravity (or the eq. 9
            # spring) creeps on towards its own rest, overdamped, inside the ROM
            assert abs(v_end) < 0.25 * lim.v_max, (lim.name, sign, v_end)


def test_without_a_motor_short_coasts_and_only_the_damping_law_stops_eq9():
    plant = make_plant("rax1_linear")
    short = SafeStop.for_plant(plant, 1e-3, "short")
    over, _, v_end = brake_from_the_bound(plant, short, 0, 1.0, 1e-3, seconds=1.0)
    assert over > 1.0 and v_end == pytest.approx(plant.limits[0].v_max)  # j1 coasts on
    damp = SafeStop.for_plant(plant, 1e-3, "damping")
    over, _, v_end = brake_from_the_bound(plant, damp, 0, 1.0, 1e-3, seconds=1.0)
    assert over < 0.01 and abs(v_end) < 1e-3


@pytest.mark.parametrize("robot", ["lle", "rax1"])
def test_braking_alone_without_end_stops(robot):
    """Without the end stops the damping law still brakes harder than the short circuit on
    every joint, but the LLE hip (9.6 N·m torque limit) and the RAX-1 (71 N·m on ≈ 7 kg·m²)
    need more than the 0.15 rad margin: the hard stops are part of the guarantee."""
    plant = make_plant(robot, end_stops=False)
    damp = SafeStop.for_plant(plant, 1e-3, "damping")
    short = SafeStop.for_plant(plant, 1e-3, "short")
    beyond = []
    for j, lim in enumerate(plant.limits):
        for sign in (1.0, -1.0):
            o_damp = brake_from_the_bound(plant, damp, j, sign, 1e-3)[0]
            o_short = brake_from_the_bound(plant, short, j, sign, 1e-3)[0]
            assert o_damp < o_short, (lim.name, sign, o_damp, o_short)
            beyond.append(o_damp > DEFAULT_HARD_MARGIN)
    assert any(beyond)


def test_modes_are_the_documented_ones():
    assert SAFE_STOP_MODES == ("short", "damping")
