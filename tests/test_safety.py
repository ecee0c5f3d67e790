"""Unit tests of the safety core (exo_sim.safety): no ROS."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from exo_msgs_py.network import apply_discovery_default
from exo_sim.errors import ConfigError
from exo_sim.safety import (
    CommandWatchdogs,
    ControllerGuard,
    EstopStateMachine,
    Fault,
    FaultLatch,
    FaultLevel,
    FaultReason,
    JointSafetyLimits,
    LimitMonitor,
    PlantSupervisor,
    RampIn,
    ReferenceLimiter,
    SafetyConfig,
    SafetyState,
    TrackingErrorMonitor,
    Watchdog,
    WatchdogStatus,
    clamp_to_rom,
    default_command_timeout,
    loop_growth_rate,
    pid_loop_matrix,
    rate_limit,
    smoothstep,
)

J1 = JointSafetyLimits(
    "j1",
    q_min=-0.8727,
    q_max=1.5708,
    v_max=2.0,
    soft_margin=0.05,
    v_fault=4.0,
    tracking_threshold=0.2,
    tracking_window=0.5,
)
J2 = JointSafetyLimits(
    "j2",
    q_min=0.0,
    q_max=math.pi,
    v_max=1.0,
    soft_margin=0.1,
    v_fault=3.0,
    tracking_threshold=0.3,
    tracking_window=0.25,
)
LIMITS = (J1, J2)


# --- limits and config ---------------------------------------------------------------------
def test_limits_reject_bad_config_naming_field_and_range():
    with pytest.raises(ConfigError, match=r"safety\.x\.soft_margin = 0\.6 .*\[0, "):
        JointSafetyLimits("x", -0.5, 0.5, 1.0, soft_margin=0.6)
    with pytest.raises(ConfigError, match=r"safety\.x\.v_max"):
        JointSafetyLimits("x", -0.5, 0.5, -1.0)
    with pytest.raises(ConfigError, match=r"safety\.x\.q_max"):
        JointSafetyLimits("x", 0.5, 0.5, 1.0)
    with pytest.raises(ConfigError, match=r"safety\.x\.tracking_threshold"):
        JointSafetyLimits("x", -1, 1, 1.0, tracking_threshold=float("nan"))
    with pytest.raises(ConfigError, match=r"safety\.command_timeout"):
        SafetyConfig(command_timeout=0.0)


def test_from_joint_limits_duck_typed_and_nested_bands():
    class JL:
        name, q_min, q_max, v_max = "knee", -1.5, 0.1, 5.0

    lim = JointSafetyLimits.from_joint_limits(JL(), soft_margin=0.02, hard_margin=0.05)
    assert lim.soft_min == pytest.approx(-1.48) and lim.soft_max == pytest.approx(0.08)
    assert lim.hard_min == pytest.approx(-1.55) and lim.hard_max == pytest.approx(0.15)
    assert lim.v_fault == pytest.approx(10.0)  # default factor 2
    default = JointSafetyLimits.from_joint_limits(JL())
    assert default.soft_min == JL.q_min and default.hard_max == pytest.approx(0.25)


def test_hard_margin_is_a_tolerance_beyond_the_rom():
    lim = JointSafetyLimits("k", -1.0, 0.1, 5.0, hard_margin=0.05)
    mon = LimitMonitor([lim])
    assert mon.check(0.0, [0.14]) == []  # beyond the ROM but inside the tolerance
    (f,) = mon.check(0.0, [0.16])
    assert f.key == ("k", "hard_limit") and f.limit == pytest.approx(0.15)


def test_default_command_timeout_is_a_few_periods_with_floor():
    assert default_command_timeout(100.0) == pytest.approx(0.05)  # 5 periods
    assert default_command_timeout(500.0) == pytest.approx(0.04)  # floor
    assert default_command_timeout(1000.0) == pytest.approx(0.04)  # floor
    assert default_command_timeout(1000.0) < 0.05  # inside the 50 ms requirement
    cfg = SafetyConfig.for_rate(50.0)
    assert cfg.command_timeout == pytest.approx(0.1)


# --- reference limiter ---------------------------------------------------------------------
def test_clamp_and_rate_limit_functions():
    out, mask = clamp_to_rom(np.array([-2.0, 0.5, np.nan, 9.0]), np.full(4, -1.0), np.full(4, 1.0))
    np.testing.assert_allclose(out, [-1.0, 0.5, 0.0, 1.0])
    np.testing.assert_array_equal(mask, [True, False, True, True])
    out, lim = rate_limit(np.array([1.0, 0.0005]), np.zeros(2), 0.001, np.array([2.0, 2.0]))
    np.testing.assert_allclose(out, [0.002, 0.0005])
    np.testing.assert_array_equal(lim, [True, False])


@settings(max_examples=200, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.floats(-1e3, 1e3), st.sampled_from([math.nan, math.inf, -math.inf])),
            st.one_of(st.floats(-1e3, 1e3), st.sampled_from([math.nan, math.inf, -math.inf])),
            st.floats(1e-4, 0.05),
        ),
        min_size=1,
        max_size=60,
    ),
    st.floats(-5.0, 5.0),
)
def test_limited_reference_never_leaves_rom_nor_exceeds_v_max(samples, q0):
    lim = ReferenceLimiter(LIMITS)
    t = 0.0
    lim.reset([q0, q0], t)
    prev = np.clip([q0, q0], lim.lo, lim.hi)
    for p1, p2, dt in samples:
        t += dt
        out = lim.apply(t, [p1, p2], [p1, p2])
        assert np.all(out.pos >= lim.lo) and np.all(out.pos <= lim.hi)
        assert np.all(np.isfinite(out.pos)) and np.all(np.isfinite(out.vel))
        assert np.all(np.abs(out.vel) <= lim.v_max + 1e-12)
        # from a start inside the soft ROM, the step never exceeds v_max * dt
        assert np.all(np.abs(out.pos - prev) <= lim.v_max * dt + 1e-9)
        prev = out.pos


def test_limiter_clamps_out_of_rom_reference_and_flags_it():
    lim = ReferenceLimiter(LIMITS)
    out = lim.apply(0.0, [5.0, -1.0], [1.0, -1.0])
    np.testing.assert_allclose(out.pos, [J1.q_max - 0.05, 0.1])
    np.testing.assert_array_equal(out.clamped, [True, True])
    np.testing.assert_allclose(out.vel, [0.0, 0.0])  # no velocity pointing out of the ROM
    assert lim.n_clamped == 2


def test_limiter_rate_limit_uses_elapsed_time_not_samples():
    a, b = ReferenceLimiter(LIMITS), ReferenceLimiter(LIMITS)
    a.reset([0.0, 1.0], 0.0)
    b.reset([0.0, 1.0], 0.0)
    for k in range(1, 101):  # 100 samples at 1 kHz
        ra = a.apply(k * 0.001, [1.0, 2.0])
    for k in range(1, 11):  # 10 samples at 100 Hz, same elapsed time
        rb = b.apply(k * 0.01, [1.0, 2.0])
    np.testing.assert_allclose(ra.pos, [0.2, 1.1])  # v_max * 0.1 s
    np.testing.assert_allclose(rb.pos, ra.pos)
    # a repeated stamp allows no motion
    again = a.apply(0.1, [1.0, 2.0])
    np.testing.assert_allclose(again.pos, ra.pos)


# --- monitors ------------------------------------------------------------------------------
def test_limit_monitor_hard_limit_and_velocity():
    mon = LimitMonitor(LIMITS)
    assert mon.check(0.0, [0.0, 1.0], [0.0, 0.0]) == []
    # inside the hard ROM but outside the soft one: not a fault (soft ROM is for references)
    assert mon.check(0.0, [J1.q_max - 0.01, 0.05], [0.0, 0.0]) == []
    faults = mon.check(1.5, [1.7, -0.01], [4.5, 0.0])
    keys = {f.key for f in faults}
    assert keys == {("j1", "hard_limit"), ("j2", "hard_limit"), ("j1", "velocity_limit")}
    f = next(f for f in faults if f.key == ("j1", "hard_limit"))
    assert f.value == pytest.approx(1.7) and f.limit == pytest.approx(J1.q_max)
    assert f.level is FaultLevel.ERROR and f.t == 1.5
    nf = mon.check(0.0, [np.nan, 1.0], [0.0, np.inf])
    assert {f.key for f in nf} == {("j1", "non_finite"), ("j2", "non_finite")}


def test_tracking_monitor_window_in_elapsed_time():
    mon = TrackingErrorMonitor(["j1"], 0.2, 0.5)
    faults_at = None
    t = 0.0
    while t < 2.0:
        f = mon.update(t, [0.3])
        if f and faults_at is None:
            faults_at = t
            assert f[0].key == ("j1", "tracking_error") and f[0].value == pytest.approx(0.3)
        t = round(t + 0.01, 10)
    assert faults_at == pytest.approx(0.51)  # first sample *longer* than the 0.5 s window
    # same exceedance sampled at an irregular rate trips after the same elapsed time
    mon2 = TrackingErrorMonitor(["j1"], 0.2, 0.5)
    times = [0.0, 0.001, 0.3, 0.49, 0.505, 0.9]
    tripped = [t for t in times if mon2.update(t, [-0.25])]
    assert tripped[0] == 0.505


def test_tracking_monitor_resets_when_error_drops_and_is_per_joint():
    mon = TrackingErrorMonitor.from_limits(LIMITS)  # j1: 0.2 rad/0.5 s, j2: 0.3 rad/0.25 s
    for k in range(40):  # 0.4 s above, then below, then above again: never 0.5 s straight
        assert mon.update(k * 0.01, [0.25, 0.0]) == []
    assert mon.update(0.41, [0.1, 0.0]) == []
    for k in range(42, 80):
        assert mon.update(k * 0.01, [0.25, 0.0]) == []
    # j2 with its shorter window and larger threshold
    out = []
    for k in range(80, 120):
        out += mon.update(k * 0.01, [0.0, 0.35])
    assert {f.joint for f in out} == {"j2"}
    assert min(f.t for f in out) == pytest.approx(1.06)
    # NaN errors count as above the threshold
    mon.reset()
    assert mon.update(0.0, [np.nan, 0.0]) == []
    assert [f.joint for f in mon.update(0.6, [np.nan, 0.0])] == ["j1"]


def test_tracking_monitor_release_catches_a_growing_oscillation():
    # |e| = a(t)|sin(2 pi 2 t)|, a growing: dips below the threshold at every zero crossing
    ts = np.arange(0.0, 3.0, 0.001)
    e = 0.3 * np.exp(ts) * np.sin(2 * np.pi * 2.0 * ts)
    strict = TrackingErrorMonitor(["j"], 0.4, 0.5)
    held = TrackingErrorMonitor(["j"], 0.4, 0.5, release=0.3)
    strict_trips = [t for t, ei in zip(ts, e, strict=True) if strict.update(t, [ei])]
    held_trips = [t for t, ei in zip(ts, e, strict=True) if held.update(t, [ei])]
    assert strict_trips == []  # each lobe lasts < 0.25 s
    first_above = ts[np.argmax(np.abs(e) > 0.4)]
    assert held_trips and held_trips[0] == pytest.approx(first_above + 0.5, abs=0.002)


# --- fault latch ---------------------------------------------------------------------------
def test_fault_latch_reports_each_fault_once_until_reset():
    latch = FaultLatch()
    mon = LimitMonitor(LIMITS)
    reported = []
    for k in range(1000):  # the condition persists for 1000 cycles
        latch.extend(mon.check(k * 0.001, [2.0, 1.0], [0.0, 0.0]))
        reported += latch.take_new()
    assert [f.key for f in reported] == [("j1", "hard_limit")]
    assert reported[0].t == 0.0  # the first occurrence is kept
    assert latch.is_latched("j1", FaultReason.HARD_LIMIT) and latch.level is FaultLevel.ERROR
    # a different fault is new
    assert latch.raise_fault(Fault("j2", FaultReason.VELOCITY_LIMIT, t=2.0))
    assert [f.key for f in latch.take_new()] == [("j2", "velocity_limit")]
    cleared = latch.clear()
    assert len(cleared) == 2 and len(latch) == 0 and latch.level is FaultLevel.OK
    # after the reset the same fault is reported again
    latch.extend(mon.check(5.0, [2.0, 1.0]))
    assert [f.key for f in latch.take_new()] == [("j1", "hard_limit")]


def test_fault_message_names_joint_reason_value_limit():
    f = Fault("left_knee", FaultReason.HARD_LIMIT, t=1.25, value=0.3, limit=0.1)
    msg = f.message()
    for part in ("left_knee", "hard_limit", "0.3", "0.1", "1.2500"):
        assert part in msg


# --- watchdogs -----------------------------------------------------------------------------
def test_watchdog_measures_elapsed_time():
    dog = Watchdog(0.01)
    assert dog.status(0.0) is WatchdogStatus.WAITING and not dog.ok(0.0)
    dog.feed(1.0)
    assert dog.ok(1.0099)
    assert dog.status(1.0101) is WatchdogStatus.EXPIRED
    assert dog.age(1.0101) == pytest.approx(0.0101)
    # many checks without a feed do not change the age: only the clock does
    for _ in range(10000):
        dog.status(1.005)
    assert dog.ok(1.005)
    assert dog.age(0.5) == 0.0  # clock ran backwards


def test_command_watchdogs_gate_stale_joint_to_zero():
    dogs = CommandWatchdogs(["j1", "j2"], 0.01)
    u, faults = dogs.gate(0.0, [3.0, 4.0])
    np.testing.assert_allclose(u, [0.0, 0.0])  # never commanded: zero, but not a fault
    assert faults == []
    dogs.feed("j1", 0.0)
    dogs.feed("j2", 0.0)
    u, faults = dogs.gate(0.005, [3.0, 4.0])
    np.testing.assert_allclose(u, [3.0, 4.0])
    dogs.feed("j1", 0.010)
    u, faults = dogs.gate(0.0150, [3.0, 4.0])
    np.testing.assert_allclose(u, [3.0, 0.0])
    assert [f.key for f in faults] == [("j2", "command_timeout")]
    assert faults[0].value == pytest.approx(0.015) and faults[0].limit == 0.01


# --- e-stop machine and ramp ---------------------------------------------------------------
def test_smoothstep_and_ramp_in_without_jump():
    assert smoothstep(-1) == 0.0 and smoothstep(0.5) == 0.5 and smoothstep(2) == 1.0
    q0 = np.array([0.3, -0.2])
    ramp = RampIn(10.0, q0, 1.0)
    np.testing.assert_allclose(ramp.blend(10.0, [1.0, 1.0]), q0)  # starts at q0 exactly
    ts = np.arange(10.0, 11.5, 0.001)
    r = np.array([[0.5 + 0.3 * np.sin(t), 0.1] for t in ts])
    out = np.array([ramp.blend(t, ri) for t, ri in zip(ts, r, strict=True)])
    steps = np.abs(np.diff(out, axis=0))
    assert steps.max() < 0.002  # ~1.5 * |r - q0| / T * dt at most: no jump
    np.testing.assert_allclose(out[ts >= 11.0], r[ts >= 11.0])  # then follows r exactly


def test_estop_state_machine_transitions():
    m = EstopStateMachine(ramp_time=0.5)
    assert m.state is SafetyState.RUNNING and m.input_scale(0.0) == 1.0
    assert not m.reset(0.0, [0.0])  # reset while running: nothing to do
    assert m.estop("test") and not m.estop("again")
    assert m.state is SafetyState.ESTOP and m.input_scale(1.0) == 0.0
    assert m.update(100.0) is SafetyState.ESTOP  # stays until reset
    assert m.reset(2.0, [0.1])
    assert m.state is SafetyState.RAMP_IN
    assert m.input_scale(2.0) == 0.0 and 0.0 < m.input_scale(2.25) < 1.0
    assert m.update(2.4) is SafetyState.RAMP_IN
    assert m.update(2.5) is SafetyState.RUNNING and m.input_scale(2.6) == 1.0
    assert (m.n_estops, m.n_resets) == (1, 1)


# --- plant supervisor ----------------------------------------------------------------------
def test_plant_supervisor_command_timeout_zeroes_input_and_latches():
    sup = PlantSupervisor(
        LIMITS, SafetyConfig(command_timeout=0.01, ramp_time=0.2, command_arm_delay=0.0)
    )
    q, dq = [0.0, 1.0], [0.0, 0.0]
    for k in range(20):  # both PID nodes alive for 20 ms
        t = k * 0.001
        sup.on_command("j1", t)
        sup.on_command("j2", t)
        u = sup.filter_input(t, q, dq, [1.0, 2.0])
        np.testing.assert_allclose(u, [1.0, 2.0])
    t_dead = 0.019
    first_zero = None
    for k in range(20, 60):  # j2's node dies: only j1 commands
        t = k * 0.001
        sup.on_command("j1", t)
        u = sup.filter_input(t, q, dq, [1.0, 2.0])
        if first_zero is None and u[1] == 0.0:
            first_zero = t
    assert first_zero is not None and first_zero - t_dead <= 0.0111
    np.testing.assert_allclose(u, [1.0, 0.0])  # only the dead joint, at once
    assert sup.state is SafetyState.RUNNING
    for k in range(60, 400):  # still no command: after command_estop_after the graph stops
        t = k * 0.001
        sup.on_command("j1", t)
        u = sup.filter_input(t, q, dq, [1.0, 2.0])
        if sup.state is SafetyState.ESTOP:
            break
    assert sup.state is SafetyState.ESTOP and t - t_dead == pytest.approx(0.26, abs=0.0015)
    np.testing.assert_allclose(u, [0.0, 0.0])  # ERROR latched -> whole graph safe
    new = sup.latch.take_new()
    assert [f.key for f in new] == [("j2", "command_timeout")]
    assert sup.latch.take_new() == []  # reported once
    kv = dict(sup.diagnostic_values(0.3))
    assert kv["safety_state"] == "ESTOP" and kv["faults_latched"] == "1"
    assert float(kv["j2.command_age_s"]) == pytest.approx(0.281, abs=1e-9)


def test_plant_supervisor_estop_reset_ramp_in_without_jump():
    sup = PlantSupervisor(
        LIMITS, SafetyConfig(command_timeout=0.01, ramp_time=0.1), watchdogs=False
    )
    q = [0.2, 1.0]
    u_cmd = np.array([5.0, -3.0])
    assert np.allclose(sup.filter_input(0.0, q, [0, 0], u_cmd), u_cmd)
    ok, msg = sup.estop()
    assert ok and "ESTOP" in msg
    us = [sup.filter_input(0.001 * k, q, [0, 0], u_cmd) for k in range(1, 100)]
    assert np.all(np.array(us) == 0.0)  # zero input held
    assert sup.latch.is_latched("all", FaultReason.ESTOP)
    ok, msg = sup.reset(0.1, q)
    assert ok and sup.state is SafetyState.RAMP_IN and len(sup.latch) == 0
    ramp = np.array([sup.filter_input(0.1 + 0.001 * k, q, [0, 0], u_cmd) for k in range(150)])
    assert np.all(ramp[0] == 0.0)  # the input starts from zero: no jump
    assert np.abs(np.diff(ramp, axis=0)).max() <= 1.5 * np.abs(u_cmd).max() * 0.001 / 0.1 + 1e-12
    np.testing.assert_allclose(ramp[-1], u_cmd)
    assert sup.state is SafetyState.RUNNING


def test_plant_supervisor_reset_refused_outside_hard_limits_or_when_running():
    sup = PlantSupervisor(LIMITS, watchdogs=False)
    ok, msg = sup.reset(0.0, [0.0, 1.0])
    assert not ok and "RUNNING" in msg
    sup.filter_input(0.0, [2.0, 1.0], [0.0, 0.0], [1.0, 1.0])  # hard limit -> ESTOP
    assert sup.state is SafetyState.ESTOP
    ok, msg = sup.reset(0.1, [2.0, 1.0])
    assert not ok and "j1" in msg and "hard_limit" in msg
    assert sup.state is SafetyState.ESTOP
    ok, _ = sup.reset(0.2, [1.0, 1.0])
    assert ok


def test_plant_supervisor_non_finite_command_is_zeroed():
    sup = PlantSupervisor(LIMITS, watchdogs=False)
    u = sup.filter_input(0.0, [0.0, 1.0], [0.0, 0.0], [np.nan, np.inf])
    np.testing.assert_array_equal(u, [0.0, 0.0])


# --- controller guard ----------------------------------------------------------------------
def test_controller_guard_stale_state_and_reference_limit():
    g = ControllerGuard(J1, SafetyConfig(state_timeout=0.01, ramp_time=0.2))
    assert not g.state_fresh(0.0)  # no state yet: do not command
    assert g.latch.take_new() == []
    g.on_state(1.0)
    assert g.state_fresh(1.005)
    assert not g.state_fresh(1.02)
    assert not g.state_fresh(1.03)
    new = g.latch.take_new()
    assert [f.key for f in new] == [("j1", "state_stale")] and g.n_stale == 2
    assert new[0].level is FaultLevel.WARN
    g.on_state(1.04)  # states are back; the warning stays latched, reported once
    assert g.state_fresh(1.041) and len(g.latch) == 1
    assert not g.state_fresh(1.07) and g.latch.take_new() == [] and g.n_stale == 3
    r, v, clamped = g.limit_reference(0.0, 3.0, 1.0)
    assert clamped and r == pytest.approx(J1.soft_max) and v == 0.0


def test_controller_guard_ramp_after_reset_starts_at_measured_position():
    g = ControllerGuard(J1, SafetyConfig(ramp_time=0.2))
    g.limit_reference(0.0, 1.0)
    g.start_ramp(5.0, 0.1)
    rs = [g.limit_reference(5.0 + 0.001 * k, 1.0)[0] for k in range(800)]
    assert rs[0] == pytest.approx(0.1)
    assert np.abs(np.diff(rs)).max() <= J1.v_max * 0.001 + 1e-12  # rate-limited, no jump
    assert rs[-1] == pytest.approx(1.0)


def test_controller_guard_tracking_fault_reported_once():
    g = ControllerGuard(J1)
    new = []
    for k in range(2000):
        new += g.check_tracking(k * 0.001, 0.5)
    assert [f.key for f in new] == [("j1", "tracking_error")]
    assert new[0].t == pytest.approx(0.501)


# --- network isolation ---------------------------------------------------------------------
def test_discovery_default_localhost_only_unless_chosen():
    env: dict[str, str] = {}
    assert apply_discovery_default(env) and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"}
    assert not apply_discovery_default(env) and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
    env = {"ROS_LOCALHOST_ONLY": "1"}  # deprecated variable respected, not combined
    assert not apply_discovery_default(env) and "ROS_AUTOMATIC_DISCOVERY_RANGE" not in env
    env = {"ROS_STATIC_PEERS": "192.168.0.7"}  # static peers work with LOCALHOST
    assert apply_discovery_default(env) and env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"


# --- stability of a gain set ---------------------------------------------------------------
def _ss(num, den):
    from scipy.signal import tf2ss

    A, B, C, _ = tf2ss(num, den)
    return A, B, C


def test_loop_growth_rate_matches_the_ultimate_gain_of_a_third_order_lag():
    # 1/(s+1)^3 under P control: continuous ultimate gain Ku = 8 (phase -180 deg at sqrt 3)
    A, B, C = _ss([1.0], [1.0, 3.0, 3.0, 1.0])
    rates = {
        kp: loop_growth_rate(A, B, C, 0, [kp, 0, 0, 1, 1, 100], 0.001)
        for kp in (4.0, 7.9, 8.1, 12.0)
    }
    assert rates[4.0] < rates[7.9] < 0.0 < rates[8.1] < rates[12.0]


def test_loop_growth_rate_of_the_rax1_linear_model():
    # eq. 9 (docs/models.md#rax1-linear), the paper's ABC gains are stable, pure I on the double
    # integrator is violently unstable, P alone on it is (slightly, discretely) unstable
    a1, b1, c1 = _ss([31.66], [1.0, 0.0, 5.551e-13])
    a2, b2, c2 = _ss([6.376], [1.0, 0.0, 25.86])
    g1 = [10.0, 9.9485, 5.8094, 0.9521, 0.9198, 100.0]
    g2 = [7.229, 10.0, 0.5594, 0.9999, 0.7415, 200.0]
    assert loop_growth_rate(a1, b1, c1, 0, g1, 0.001) < -0.5
    assert loop_growth_rate(a2, b2, c2, 0, g2, 0.001) < -0.5
    assert loop_growth_rate(a1, b1, c1, 0, [0.0, 1e4, 0.0, 1, 1, 100], 0.001) > 10.0
    assert 0.0 < loop_growth_rate(a1, b1, c1, 0, [10.0, 0, 0, 1, 1, 100], 0.001) < 0.5


def test_pid_loop_matrix_reproduces_the_pid_kernel_step_by_step():
    # simulate z_{k+1} = M z_k and the exo_sim.pid kernel on the ZOH-discretised plant
    from scipy.linalg import expm

    from exo_sim.pid import PIDConfig, PIDController

    A, B, C = _ss([6.376], [1.0, 0.0, 25.86])
    g = [7.229, 10.0, 0.5594, 0.9999, 0.7415, 200.0]
    dt = 0.001
    M = pid_loop_matrix(A, B, C, 0, g, dt)
    n = A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n], aug[:n, n:] = A, B
    e = expm(aug * dt)
    ctrl = PIDController(g, dt, PIDConfig(-1e9, 1e9, "none", 0.0), "j2")
    x = np.array([0.0, 0.3])  # displaced plant, controller at rest at y = 0 (I = D = 0)
    ctrl.reset(0.0)
    z = np.concatenate([x, [0.0, 0.0, 0.0]])
    for _ in range(200):
        u = ctrl.step(0.0, float((C @ x)[0])).u
        x = e[:n, :n] @ x + e[:n, n:].ravel() * u
        z = M @ z
        np.testing.assert_allclose(z[:n], x, rtol=1e-9, atol=1e-12)


def test_limiter_passes_a_feasible_reference_bit_exactly():
    # the node graph must equal the offline simulation when no limit is active
    lim = ReferenceLimiter(LIMITS)
    t = np.arange(0.0, 2.0, 0.001)
    r = np.stack([0.3 + 0.2 * np.sin(t), 1.0 + 0.1 * np.cos(3 * t)], axis=1)
    out = np.array([lim.apply(ti, ri).pos for ti, ri in zip(t, r, strict=True)])
    assert np.array_equal(out, r)
    assert lim.n_clamped == 0 and lim.n_rate_limited == 0


def test_controller_guard_uses_the_joint_tracking_release():
    lim = JointSafetyLimits(
        "j", -1.0, 1.0, 2.0, tracking_threshold=0.1, tracking_window=0.2, tracking_release=0.25
    )
    g = ControllerGuard(lim)
    assert g.tracking.release.tolist() == [0.25]
    # a growing oscillation at 3 Hz: every lobe shorter than the window, caught anyway
    ts = np.arange(0.0, 3.0, 0.004)
    new = []
    for t in ts:
        new += g.check_tracking(t, 0.05 * np.exp(t) * np.sin(2 * np.pi * 3.0 * t))
    assert [f.key for f in new] == [("j", "tracking_error")]
    assert new[0].t < 1.5
    assert new[0].value > new[0].limit == 0.1  # the peak |e| of the exceedance is reported


def test_command_watchdog_arms_after_a_delay_but_always_zeroes_a_stale_input():
    sup = PlantSupervisor(LIMITS, SafetyConfig(command_timeout=0.01, command_arm_delay=0.5))
    q, dq = [0.0, 1.0], [0.0, 0.0]
    t = 0.0
    sup.on_command("j1", 0.0)
    sup.on_command("j2", 0.0)
    u = sup.filter_input(0.05, q, dq, [1.0, 2.0])  # start-up gap of 50 ms on both joints
    np.testing.assert_array_equal(u, [0.0, 0.0])  # zero input ...
    assert len(sup.latch) == 0 and sup.state is SafetyState.RUNNING  # ... but no fault
    for k in range(51, 700):  # then steady commands: armed after 0.5 s
        t = k * 0.001
        sup.on_command("j1", t)
        if t < 0.6:
            sup.on_command("j2", t)
        sup.filter_input(t, q, dq, [1.0, 2.0])
    (f,) = sup.latch.take_new()
    assert f.key == ("j2", "command_timeout") and 0.6 < f.t <= 0.6111
    assert sup.state is SafetyState.RUNNING  # ESTOP only after command_estop_after more


# --- the scalar per-step paths equal the previous numpy implementation bit for bit ---------
# ``_Np*`` below is a frozen copy of the numpy laws of exo_sim/safety.py at commit a74e81b
# (the implementation before the scalar fast path): the oracle. ControllerGuard's per-step
# calls (limit_reference, check_tracking) and the array paths (ReferenceLimiter.apply,
# TrackingErrorMonitor.update, RampIn.blend, clamp_to_rom, rate_limit) must give the same
# bits, the same faults and the same counters for any sequence of calls.
def _np_clamp_to_rom(pos, lo, hi):
    pos = np.asarray(pos, dtype=float)
    bad = ~np.isfinite(pos)
    safe = np.where(bad, np.clip(0.0, lo, hi), pos)
    out = np.clip(safe, lo, hi)
    return out, bad | (out != safe)


def _np_rate_limit(target, previous, dt, v_max):
    step = np.asarray(v_max, dtype=float) * max(float(dt), 0.0)
    target = np.asarray(target, dtype=float)
    delta = target - previous
    limited = np.abs(delta) > step
    return np.where(limited, previous + np.clip(delta, -step, step), target), limited


class _NpLimiter:
    def __init__(self, limits):
        self.lo = np.array([lim.soft_min for lim in limits])
        self.hi = np.array([lim.soft_max for lim in limits])
        self.v_max = np.array([lim.v_max for lim in limits])
        self._prev = None
        self._t_prev = None
        self.n_clamped = 0
        self.n_rate_limited = 0

    def reset(self, q=None, t=None):
        if q is None:
            self._prev, self._t_prev = None, None
            return
        self._prev = _np_clamp_to_rom(
            np.asarray(q, dtype=float).reshape(self.lo.shape), self.lo, self.hi
        )[0]
        self._t_prev = t

    def apply(self, t, pos, vel=None):
        pos = np.asarray(pos, dtype=float).reshape(self.lo.shape)
        vel = np.zeros_like(pos) if vel is None else np.asarray(vel, dtype=float).reshape(pos.shape)
        vel = np.where(np.isfinite(vel), vel, 0.0)
        rate = np.zeros(pos.shape, dtype=bool)
        target = pos
        if self._prev is not None:
            safe_target = np.where(np.isfinite(target), target, self._prev)
            if self._t_prev is None:
                target = safe_target
            else:
                target, rate = _np_rate_limit(
                    safe_target, self._prev, float(t) - self._t_prev, self.v_max
                )
        out, clamped = _np_clamp_to_rom(target, self.lo, self.hi)
        vel = np.clip(vel, -self.v_max, self.v_max)
        vel = np.where((out >= self.hi) & (vel > 0) | (out <= self.lo) & (vel < 0), 0.0, vel)
        if self._prev is not None:
            vel = np.where(rate & ~clamped, np.sign(out - self._prev) * self.v_max, vel)
        clamped = clamped | ~np.isfinite(pos)
        self._prev, self._t_prev = out, float(t)
        self.n_clamped += int(np.count_nonzero(clamped))
        self.n_rate_limited += int(np.count_nonzero(rate))
        return out, vel, clamped, rate


class _NpTracking:
    def __init__(self, limits):
        n = len(limits)
        self.names = tuple(lim.name for lim in limits)
        self.thresholds = np.array([lim.tracking_threshold for lim in limits], dtype=float)
        self.windows = np.array([lim.tracking_window for lim in limits], dtype=float)
        self.release = np.array([lim.tracking_release for lim in limits], dtype=float)
        self.since = np.full(n, np.nan)
        self.last_above = np.full(n, np.nan)
        self.peak = np.zeros(n)
        self._t_last = -math.inf

    def reset(self):
        self.since[:] = np.nan
        self.last_above[:] = np.nan
        self.peak[:] = 0.0
        self._t_last = -math.inf

    def update(self, t, e):
        t = float(t)
        if t < self._t_last:
            self.reset()
        self._t_last = t
        e = np.asarray(e, dtype=float).reshape(self.thresholds.shape)
        mag = np.where(np.isfinite(e), np.abs(e), np.inf)
        above = mag > self.thresholds
        self.last_above = np.where(above, t, self.last_above)
        with np.errstate(invalid="ignore"):
            lasting = above | (t - self.last_above <= self.release) & (self.release > 0)
        self.since = np.where(lasting, np.where(np.isnan(self.since), t, self.since), np.nan)
        self.peak = np.where(lasting, np.maximum(self.peak, mag), 0.0)
        faults = []
        for i in np.flatnonzero(lasting & (t - self.since > self.windows)):
            faults.append(
                Fault(
                    self.names[i],
                    FaultReason.TRACKING_ERROR,
                    t=t,
                    value=float(self.peak[i]),
                    limit=float(self.thresholds[i]),
                    detail=f"for more than {self.windows[i]:g} s",
                )
            )
        return faults


class _NpRamp:
    def __init__(self, t0, q0, duration):
        self.t0 = float(t0)
        self.q0 = np.asarray(q0, dtype=float).copy()
        self.duration = float(duration)

    def scale(self, t):
        if self.duration <= 0.0:
            return 1.0 if t >= self.t0 else 0.0
        return smoothstep((float(t) - self.t0) / self.duration)

    def done(self, t):
        return float(t) >= self.t0 + self.duration

    def blend(self, t, r):
        s = self.scale(t)
        return self.q0 + s * (np.asarray(r, dtype=float) - self.q0)


class _NpGuard:
    """ControllerGuard.limit_reference / check_tracking / start_ramp at a74e81b."""

    def __init__(self, limits, config):
        self.config = config
        self.limiter = _NpLimiter([limits])
        self.tracking = _NpTracking([limits])
        self.latch = FaultLatch()
        self.ramp = None

    def limit_reference(self, t, r, v=0.0):
        requested = float(r)
        if self.ramp is not None:
            requested = float(self.ramp.blend(t, [r])[0])
            if self.ramp.done(t):
                self.ramp = None
        pos, vel, clamped, _ = self.limiter.apply(t, [requested], [v])
        return float(pos[0]), float(vel[0]), bool(clamped[0])

    def check_tracking(self, t, e):
        return self.latch.extend(self.tracking.update(t, [e]))

    def start_ramp(self, t, y):
        self.ramp = _NpRamp(t, [y], self.config.ramp_time)
        self.limiter.reset([y], t)
        self.tracking.reset()
        self.latch.clear()


def _bits(x) -> bytes:
    """The 8 bytes of a float (so 0.0 != -0.0 and NaN == NaN of the same payload)."""
    import struct

    return struct.pack("<d", float(x))


def _same_array(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def _fault_bits(f: Fault) -> tuple:
    return (f.joint, f.reason, f.level, f.detail, _bits(f.t), _bits(f.value), _bits(f.limit))


_SPECIAL = [math.nan, math.inf, -math.inf, 0.0, -0.0, 5e-324, -5e-324, 1e308, -1e308]
_F = st.one_of(
    st.floats(-3.0, 3.0),
    st.sampled_from(_SPECIAL),
    st.floats(allow_nan=True, allow_infinity=True),
)
_DT = st.one_of(
    st.sampled_from([0.001, 0.001, 0.0, -0.0, -0.001, 1e-9, 0.5, 0.125, 0.25]),
    st.floats(-0.05, 0.2),
)


@st.composite
def _joint_limits(draw, name="j"):
    q_min = draw(st.one_of(st.floats(-3.0, 3.0), st.sampled_from([0.0, -0.0])))
    width = draw(st.floats(1e-3, 5.0))
    frac = draw(st.one_of(st.just(0.0), st.floats(0.0, 0.999)))
    return JointSafetyLimits(
        name,
        q_min,
        q_min + width,
        draw(st.one_of(st.floats(1e-3, 100.0), st.sampled_from([1e6, 2.0]))),
        soft_margin=frac * 0.5 * width * 0.999,
        # dyadic windows and releases with dyadic time steps hit the boundaries exactly
        tracking_threshold=draw(st.one_of(st.floats(1e-6, 2.0), st.just(0.5))),
        tracking_window=draw(st.one_of(st.floats(0.0, 0.2), st.sampled_from([0.0, 0.25, 0.5]))),
        tracking_release=draw(st.one_of(st.floats(0.0, 0.1), st.sampled_from([0.0, 0.25, 0.5]))),
    )


def _value(kind: int, x: float, lim: JointSafetyLimits) -> float:
    """A request ``x`` or, for kind > 0, a value at or next to a soft bound."""
    if kind == 0:
        return x
    b = lim.soft_min if kind % 2 else lim.soft_max
    return [b, math.nextafter(b, math.inf), math.nextafter(b, -math.inf)][kind // 2 % 3]


_OP = st.one_of(
    st.tuples(st.just("ref"), _DT, st.integers(0, 6), _F, _F),
    st.tuples(st.just("ref"), _DT, st.just(0), st.floats(-3.0, 3.0), st.just(0.0)),
    st.tuples(st.just("track"), _DT, _F),
    st.tuples(st.just("track"), _DT, st.floats(-1.0, 1.0)),
    st.tuples(st.just("track_at"), _DT, st.integers(0, 5)),  # |e| at/next to the threshold
    st.tuples(st.just("ramp"), _DT, _F),
    st.tuples(st.just("lim_reset"), _DT, _F, st.booleans()),
    st.tuples(st.just("t"), st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 100.0])),
)


@settings(max_examples=400, deadline=None)
@given(
    _joint_limits(),
    st.one_of(st.floats(0.0, 0.3), st.just(0.0)),
    st.lists(_OP, min_size=1, max_size=120),
)
def test_controller_guard_per_step_calls_equal_the_numpy_implementation_bit_for_bit(
    lim, ramp_time, ops
):
    cfg = SafetyConfig(ramp_time=ramp_time)
    new, old = ControllerGuard(lim, cfg), _NpGuard(lim, cfg)
    t = 0.0
    for op in ops:
        kind = op[0]
        if kind == "t":  # a clock jump (or a non-finite time) for the next calls
            t = op[1]
            continue
        t_op = t + op[1] if math.isfinite(t) else op[1]
        if math.isfinite(t_op):
            t = t_op
        if kind == "ref":
            r = _value(op[2], op[3], lim)
            a, b = new.limit_reference(t_op, r, op[4]), old.limit_reference(t_op, r, op[4])
            assert [type(x) for x in a] == [float, float, bool]
            assert (_bits(a[0]), _bits(a[1]), a[2]) == (_bits(b[0]), _bits(b[1]), b[2])
        elif kind in ("track", "track_at"):
            e = op[2]
            if kind == "track_at":
                thr = lim.tracking_threshold
                e = [thr, math.nextafter(thr, 0.0), math.nextafter(thr, 9.0)][op[2] % 3]
                e = -e if op[2] > 2 else e
            fa, fb = new.check_tracking(t_op, e), old.check_tracking(t_op, e)
            assert [_fault_bits(f) for f in fa] == [_fault_bits(f) for f in fb]
        elif kind == "ramp":
            new.start_ramp(t_op, op[2])
            old.start_ramp(t_op, op[2])
        else:  # what the node does at its first step: limiter.reset([y], t - dt)
            ts = t_op if op[3] else None
            new.limiter.reset([op[2]], ts)
            old.limiter.reset([op[2]], ts)
        assert (new.limiter.n_clamped, new.limiter.n_rate_limited) == (
            old.limiter.n_clamped,
            old.limiter.n_rate_limited,
        )
        assert [_fault_bits(f) for f in new.latch.active] == [
            _fault_bits(f) for f in old.latch.active
        ]
        assert (new.ramp is None) == (old.ramp is None)
    assert _same_array(new.tracking.since, old.tracking.since)
    assert _same_array(new.tracking.last_above, old.tracking.last_above)
    assert _same_array(new.tracking.peak, old.tracking.peak)


@pytest.mark.filterwarnings("ignore:.*encountered:RuntimeWarning")  # numpy on inf/NaN input
@settings(max_examples=250, deadline=None)
@given(
    st.lists(_joint_limits(), min_size=1, max_size=4),
    st.lists(
        st.tuples(
            _DT,
            st.lists(_F, min_size=4, max_size=4),
            st.lists(_F, min_size=4, max_size=4),
            st.integers(0, 9),
        ),
        min_size=1,
        max_size=60,
    ),
)
def test_array_paths_equal_the_numpy_implementation_bit_for_bit(limits, samples):
    names = [f"j{i}" for i in range(len(limits))]
    limits = [replace(lim, name=n) for lim, n in zip(limits, names, strict=True)]
    n = len(limits)
    lim_new, lim_old = ReferenceLimiter(limits), _NpLimiter(limits)
    mon_new, mon_old = TrackingErrorMonitor.from_limits(limits), _NpTracking(limits)
    t = 0.0
    for dt, p, v, action in samples:
        t += dt
        p, v = p[:n], v[:n]
        if action == 0:
            lim_new.reset(p, t)
            lim_old.reset(p, t)
        elif action == 1:
            lim_new.reset(p)
            lim_old.reset(p)
        a = lim_new.apply(t, p, None if action == 2 else v)
        b = lim_old.apply(t, p, None if action == 2 else v)
        for x, y in zip((a.pos, a.vel, a.clamped, a.rate_limited), b, strict=True):
            assert _same_array(x, y)
        assert (lim_new.n_clamped, lim_new.n_rate_limited) == (
            lim_old.n_clamped,
            lim_old.n_rate_limited,
        )
        fa, fb = mon_new.update(t, v), mon_old.update(t, v)
        assert [_fault_bits(f) for f in fa] == [_fault_bits(f) for f in fb]
        for name in ("since", "last_above", "peak"):
            assert _same_array(getattr(mon_new, name), getattr(mon_old, name))
        lo, hi = np.array(p), np.array(p) + np.abs(np.array(v))
        if np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)):
            for x, y in zip(clamp_to_rom(v, lo, hi), _np_clamp_to_rom(v, lo, hi), strict=True):
                assert _same_array(x, y)
        vm = np.abs(np.nan_to_num(np.array(v), nan=1.0)) + 1e-3
        target = np.nan_to_num(np.array(p), nan=0.0, posinf=1e3, neginf=-1e3)
        x, y = rate_limit(target, lo * 0.0, dt, vm), _np_rate_limit(target, lo * 0.0, dt, vm)
        assert _same_array(x[0], y[0]) and _same_array(x[1], y[1])
        ramp_new, ramp_old = RampIn(0.0, v, 0.5), _NpRamp(0.0, v, 0.5)
        assert _same_array(ramp_new.blend(t, p), ramp_old.blend(t, p))


_EDGE = [-math.inf, -1.0, -5e-324, -0.0, 0.0, 5e-324, 1.0, math.inf, math.nan]


@pytest.mark.parametrize("n", [1, 2, 3, 4, 7, 16, 33])
def test_scalar_clip_and_sign_equal_numpy_on_every_edge_value(n):
    from exo_sim.safety import _clip, _sign

    for x in _EDGE:
        assert _bits(_sign(x)) == _bits(np.sign(np.full(n, x))[n - 1])
        for lo in _EDGE:
            for hi in _EDGE:
                if not lo <= hi:  # the laws only clip with lo <= hi (both NaN-free)
                    continue
                want = np.clip(np.full(n, x), np.full(n, lo), np.full(n, hi))[n - 1]
                assert _bits(_clip(x, lo, hi)) == _bits(want), (x, lo, hi)


def test_scalar_paths_need_one_joint_and_settings_are_read_only():
    with pytest.raises(ValueError, match="one-joint"):
        ReferenceLimiter(LIMITS).apply_scalar(0.0, 0.0)
    with pytest.raises(ValueError, match="one-joint"):
        TrackingErrorMonitor.from_limits(LIMITS).update_scalar(0.0, 0.0)
    with pytest.raises(ValueError, match="one-joint"):
        RampIn(0.0, [0.0, 1.0], 1.0).blend_scalar(0.5, 0.0)
    lim = ReferenceLimiter(LIMITS)
    mon = TrackingErrorMonitor.from_limits(LIMITS)
    for a in (lim.lo, lim.hi, lim.v_max, mon.thresholds, mon.windows, mon.release):
        with pytest.raises(ValueError, match="read-only"):
            a[0] = 1.0
