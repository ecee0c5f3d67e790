"""The safety mode machine (exo_sim.safety.modes): the transition table walked state by state,
the supervisor's and the controllers' machines both driven by it, and the package split
keeping every name of the former single module importable."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import exo_sim.safety as safety
from exo_sim.safety import (
    INITIAL_STATE,
    TRANSITIONS,
    ControllerMode,
    EstopStateMachine,
    SafetyEvent,
    SafetyState,
    next_state,
)

S, E = SafetyState, SafetyEvent

#: The table as docs/safety.md states it (written out here, not read from the code).
EXPECTED = {
    (S.RUNNING, E.ESTOP): S.ESTOP,
    (S.RAMP_IN, E.ESTOP): S.ESTOP,
    (S.ESTOP, E.ESTOP): S.ESTOP,
    (S.ESTOP, E.RESET): S.RAMP_IN,
    (S.RAMP_IN, E.RAMP_DONE): S.RUNNING,
}


def test_table_is_exactly_the_documented_one():
    assert dict(TRANSITIONS) == EXPECTED
    with pytest.raises(TypeError):
        TRANSITIONS[(S.RUNNING, E.RESET)] = S.RUNNING  # read-only


@pytest.mark.parametrize("state,event", list(itertools.product(S, E)))
def test_every_state_event_pair(state, event):
    """Every (state, event): the table's answer, else no transition."""
    assert next_state(state, event) == EXPECTED.get((state, event))


def _machine_in(state: SafetyState, ramp_time: float = 1.0) -> EstopStateMachine:
    """A supervisor machine brought into ``state`` through its public transitions."""
    m = EstopStateMachine(ramp_time)
    if state is not S.RUNNING:
        m.estop("test")
    if state is S.RAMP_IN:
        assert m.reset(0.0, [0.0])
    assert m.state is state
    return m


@pytest.mark.parametrize("state", list(S))
def test_supervisor_machine_walks_the_table(state):
    """From each state, each event through the machine's own method lands where the table
    says (or stays put when there is no transition)."""
    assert EstopStateMachine().state is INITIAL_STATE is S.RUNNING
    for event in E:
        m = _machine_in(state)
        if event is E.ESTOP:
            m.estop("walk")
        elif event is E.RESET:
            accepted = m.reset(10.0, [0.1])
            assert accepted == ((state, event) in EXPECTED)
        else:  # RAMP_DONE: time passes beyond the ramp
            m.update(1e6)
        want = EXPECTED.get((state, event), state)
        if event is E.RAMP_DONE and state is not S.RAMP_IN:
            want = state  # time passing is no event outside RAMP_IN
        assert m.state is want, (state, event, m.state)


def test_supervisor_input_scale_per_state():
    m = _machine_in(S.RUNNING)
    assert m.input_scale(0.0) == 1.0
    m.estop("x")
    assert m.input_scale(0.0) == 0.0
    assert m.n_estops == 1
    assert not m.estop("again") and m.n_estops == 1  # absorbed
    m.reset(2.0, [0.0])
    # ramp-in: 0 at the reset, monotone, 1 at the end, no jump anywhere
    ts = np.linspace(2.0, 3.0, 101)
    scales = [m.input_scale(t) for t in ts]
    assert scales[0] == 0.0 and scales[-1] == 1.0
    assert np.all(np.diff(scales) >= 0.0) and np.max(np.diff(scales)) < 0.02
    assert m.update(3.0) is S.RUNNING and m.ramp is None


@pytest.mark.parametrize("own", list(S))
@pytest.mark.parametrize("observed", list(S))
def test_controller_follows_the_supervisor(own, observed):
    """A controller in ``own`` seeing the supervisor in ``observed`` ends in ``observed``;
    it is activated (bumpless restart pending) exactly when it leaves ESTOP."""
    c = ControllerMode()
    if own is not S.RUNNING:
        c.follow(S.ESTOP)
    if own is S.RAMP_IN:
        c.follow(S.RAMP_IN)
        assert c.take_activation()
    assert c.state is own and not c.activation_pending
    c.follow(observed)
    assert c.state is observed
    assert c.active == (observed is not S.ESTOP)
    leaves_estop = own is S.ESTOP and observed is not S.ESTOP
    assert c.take_activation() == leaves_estop
    assert not c.take_activation()  # once


def test_controller_own_estop_then_supervisor_reset():
    c = ControllerMode()
    c.estop()
    assert not c.active
    c.follow(S.ESTOP)  # the supervisor followed our request
    assert not c.active and not c.activation_pending
    c.follow(S.RAMP_IN)
    assert c.active and c.take_activation() and c.n_activations == 1


def test_every_name_of_the_former_module_is_importable():
    """``from exo_sim.safety import X`` works for every name the single module offered."""
    former = [
        "FaultLevel", "FaultReason", "Fault", "FaultLatch", "JointSafetyLimits",
        "SafetyConfig", "clamp_to_rom", "rate_limit", "smoothstep", "LimitedReference",
        "ReferenceLimiter", "LimitMonitor", "TrackingErrorMonitor", "WatchdogStatus",
        "Watchdog", "CommandWatchdogs", "SafetyState", "EstopStateMachine", "RampIn",
        "PlantSupervisor", "ControllerGuard", "default_command_timeout",
        "default_state_timeout", "pid_loop_matrix",
        "loop_growth_rate", "plant_loop_growth_rate", "GRAPH", "DEFAULT_HARD_MARGIN",
        "DEFAULT_VELOCITY_FAULT_FACTOR", "DEFAULT_TRACKING_THRESHOLD",
        "DEFAULT_TRACKING_WINDOW", "DEFAULT_TRACKING_RELEASE", "DEFAULT_RAMP_TIME",
        "DEFAULT_COMMAND_TIMEOUT_FLOOR", "machine_running", "with_overrides",
        "_clip", "_sign", "_clamp", "_rate_limit", "_limit_one",
        "_track_one", "_ramp_blend", "_read_only",
    ]  # fmt: skip
    missing = [n for n in former if not hasattr(safety, n)]
    assert not missing
