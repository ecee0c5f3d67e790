"""References: gait eqs. 41–44, step, and the RAX-1 shoulder exercises."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from exo_sim.errors import ConfigError
from exo_sim.references import (
    FORMS,
    GAIT_JOINTS,
    ExerciseReference,
    GaitReference,
    ShoulderExercise,
    StepReference,
    gait_reference,
    reference_array,
    step_reference,
)
from exo_sim.rom import EXERCISES, exercise_rom

# --------------------------------------------------------------------------- gait


def _eqs_41_44(t, f):
    """Direct transcription of 001_… eqs. 41–44."""
    lh = np.maximum(-0.17 * np.sin(f * t + np.pi), 0.35 * np.sin(f * t))
    lk = np.minimum(0, 0.7 * np.sin(f * t + np.pi))
    rh = np.maximum(-0.17 * np.sin(f * t), 0.35 * np.sin(f * t + np.pi))
    rk = np.minimum(0, 0.7 * np.sin(f * t))
    return np.stack([lh, lk, rh, rk], axis=-1)


@pytest.mark.parametrize("f", [np.pi, 1.0, 2 * np.pi, 0.37])
def test_gait_positions_equal_eqs_41_44(f):
    t = np.linspace(0.0, 20.0, 20001)
    pos, vel = gait_reference(t, f)
    assert pos.shape == vel.shape == (t.size, 4)
    np.testing.assert_allclose(pos, _eqs_41_44(t, f), rtol=0, atol=1e-15)


def test_gait_default_frequency_is_pi_and_order_of_joints():
    t = np.linspace(0.0, 4.0, 401)
    np.testing.assert_array_equal(gait_reference(t)[0], _eqs_41_44(t, np.pi))
    ref = GaitReference()
    assert ref.joint_names == GAIT_JOINTS == ("left_hip", "left_knee", "right_hip", "right_knee")
    # knees never extend past 0, hips swing between -0.17 and 0.35 rad
    pos = ref.sample(t)[0]
    assert np.all(pos[:, [1, 3]] <= 0.0)
    assert pos[:, [0, 2]].min() >= -0.17 - 1e-12 and pos[:, [0, 2]].max() <= 0.35 + 1e-12


@pytest.mark.parametrize("f", [np.pi, 2.0])
def test_gait_velocity_matches_finite_differences(f):
    t = np.linspace(0.01, 10.0, 7919)
    h = 1e-6
    _, vel = gait_reference(t, f)
    fd = (_eqs_41_44(t + h, f) - _eqs_41_44(t - h, f)) / (2 * h)
    # away from the kinks (sin(f t) = 0), the analytic derivative equals the FD one
    smooth = np.abs(np.sin(f * t)) > 1e-4
    np.testing.assert_allclose(vel[smooth], fd[smooth], atol=1e-6)


def test_gait_scalar_sample_equals_vector_sample():
    t = np.linspace(0.0, 3.0, 31)
    pv, vv = gait_reference(t)
    for k, tk in enumerate(t):
        ps, vs = gait_reference(tk)
        assert ps.shape == (4,)
        np.testing.assert_array_equal(ps, pv[k])
        np.testing.assert_array_equal(vs, vv[k])


@pytest.mark.parametrize("f", [0.0, -1.0, np.nan, 1e3])
def test_gait_bad_frequency_raises(f):
    with pytest.raises(ConfigError, match="^f "):
        gait_reference(0.0, f)


# --------------------------------------------------------------------------- step


def test_step_reference_switches_at_t_step():
    t = np.array([0.0, 0.5, 0.999, 1.0, 2.0])
    r = step_reference(t, 0.2, 0.7, t_step=1.0)
    np.testing.assert_array_equal(r, [0.2, 0.2, 0.2, 0.7, 0.7])
    rj = step_reference(t, [0.0, 1.0], [0.5, -1.0], t_step=1.0)
    assert rj.shape == (5, 2)
    np.testing.assert_array_equal(rj[:, 1], [1, 1, 1, -1, -1])


def test_step_reference_object_and_grid():
    ref = StepReference(("left_hip", "left_knee"), (0.0, 0.0), (0.5, -0.5))
    t, pos, vel = reference_array(ref, 1e-3, 100)
    assert pos.shape == vel.shape == (100, 2) and t[1] == pytest.approx(1e-3)
    np.testing.assert_array_equal(pos[0], [0.5, -0.5])  # step at t = 0
    assert not vel.any()
    with pytest.raises(ConfigError, match="y1"):
        StepReference(("a", "b"), (0.0, 0.0), (1.0,))


# --------------------------------------------------------------------------- shoulder exercises


@st.composite
def exercise_cases(draw):
    exercise = draw(st.sampled_from(EXERCISES))
    form = draw(st.sampled_from(FORMS))
    rom = exercise_rom(exercise)
    lo_d = draw(st.floats(rom.q_min_deg, rom.q_max_deg - 1.0))
    hi_d = draw(st.floats(lo_d + 1.0, rom.q_max_deg))
    freq = draw(st.floats(0.05, 2.0))
    q_start = draw(st.floats(rom.q_min, rom.q_max))
    a = np.deg2rad(hi_d - lo_d)
    need = (2.0 if form == "ramp" else np.pi) * a * freq
    v_max = need * draw(st.floats(1.0, 4.0))
    reps = draw(st.one_of(st.none(), st.integers(1, 3)))
    return exercise, form, (lo_d, hi_d), freq, q_start, v_max, reps


@settings(max_examples=80, deadline=None)
@given(exercise_cases())
def test_exercise_never_leaves_rom_no_jump_and_respects_v_max(case):
    exercise, form, rng, freq, q_start, v_max, reps = case
    assume(v_max <= 20.0)
    ex = ShoulderExercise(exercise, form, rng, freq, reps, v_max)
    rom = exercise_rom(exercise)
    t_end = ex.blend_time(q_start) + 3.0 / freq
    t, dt = np.linspace(-0.1, t_end, 40_001, retstep=True)
    pos, vel = ex.sample(t, q_start)
    assert np.all(pos >= rom.q_min) and np.all(pos <= rom.q_max)
    assert np.all(np.isfinite(vel))
    # starts at q_start without a jump
    p0, v0 = ex.sample(0.0, q_start)
    assert p0 == pytest.approx(q_start, abs=1e-12)
    if form != "ramp" or ex.blend_time(q_start) > 0.0:  # a ramp starting at lo starts moving
        assert v0 == pytest.approx(0.0, abs=1e-12)
    p_eps, _ = ex.sample(1e-6, q_start)
    assert abs(p_eps - q_start) <= v_max * 1e-6 * (1 + 1e-9) + 1e-12
    # velocity limit, analytic and finite-difference
    assert np.max(np.abs(vel)) <= v_max * (1 + 1e-9)
    assert np.max(np.abs(np.diff(pos)) / dt) <= v_max * (1 + 1e-9)
    # the cycle spans the requested range once blended in
    lo, hi = np.deg2rad(rng)
    after = t >= ex.blend_time(q_start)
    assert pos[after].min() == pytest.approx(lo, abs=v_max * dt)
    assert pos[after].max() >= hi - v_max * dt


@settings(max_examples=40, deadline=None)
@given(exercise_cases())
def test_exercise_velocity_is_derivative_of_position(case):
    exercise, form, rng, freq, q_start, v_max, reps = case
    assume(v_max <= 20.0)
    ex = ShoulderExercise(exercise, form, rng, freq, reps, v_max)
    t = np.linspace(0.0, ex.blend_time(q_start) + 2.0 / freq, 3001)
    h = 1e-7
    pos, vel = ex.sample(t, q_start)
    fd = (ex.sample(t + h, q_start)[0] - ex.sample(t - h, q_start)[0]) / (2 * h)
    # the ramp's corners are the only places where the velocity jumps
    ok = np.abs(fd - vel) <= 1e-4 * max(v_max, 1.0)
    assert ok.mean() > 0.99


@pytest.mark.parametrize("exercise", EXERCISES)
@pytest.mark.parametrize("shift", [(-5.0, 0.0), (0.0, 5.0)])
def test_range_outside_rom_raises_naming_field_and_rom(exercise, shift):
    rom = exercise_rom(exercise)
    rng = (rom.q_min_deg + shift[0], rom.q_max_deg + shift[1])
    with pytest.raises(ConfigError) as err:
        ShoulderExercise(exercise, "ramp", rng, freq_hz=0.01)
    msg = str(err.value)
    assert err.value.field == "range_deg"
    assert msg.startswith("range_deg")
    assert f"[{rom.q_min_deg:g}, {rom.q_max_deg:g}] deg" in msg
    assert exercise in msg


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"exercise": "elbow"}, "exercise"),
        ({"form": "square"}, "form"),
        ({"range_deg": (90.0, 10.0)}, "range_deg"),
        ({"range_deg": (10.0,)}, "range_deg"),
        ({"freq_hz": 0.0}, "freq_hz"),
        ({"freq_hz": np.inf}, "freq_hz"),
        ({"repetitions": 0}, "repetitions"),
        ({"repetitions": 1.5}, "repetitions"),
        ({"v_max": -1.0}, "v_max"),
        ({"v_max": 0.5}, "v_max"),  # below the 1.23 rad/s the default sine needs
        ({"joint": "j3"}, "joint"),
    ],
)
def test_bad_exercise_settings_raise_naming_field(kwargs, field):
    with pytest.raises(ConfigError) as err:
        ShoulderExercise(**kwargs)
    assert err.value.field == field


def test_q_start_outside_rom_raises():
    ex = ShoulderExercise("rotation", "sine")
    with pytest.raises(ConfigError, match=r"q_start .*rotation range of motion \[-50, 90\] deg"):
        ex.sample(0.0, np.deg2rad(-60.0))


def test_default_joints_and_paper_session():
    assert ShoulderExercise("rotation").joint == "j1"
    assert ShoulderExercise("abduction").joint == "j2"
    assert ShoulderExercise("flexion").joint == "j2"
    ex = ShoulderExercise()  # abduction, sine, 0..90 deg, 0.25 Hz
    assert ex.period == pytest.approx(4.0)
    t = np.arange(0.0, 8.0, 1e-3)
    pos = ex.sample(t, 0.0)[0]
    assert np.rad2deg(pos.max()) == pytest.approx(90.0, abs=1e-3)
    assert pos[2000] == pytest.approx(np.pi / 2, abs=1e-9)  # peak at half a period


def test_pulse_is_rate_limited_and_holds():
    ex = ShoulderExercise("flexion", "pulse", (0.0, 90.0), 0.25, v_max=np.deg2rad(120.0))
    t = np.arange(0.0, 4.0, 1e-4)
    pos, vel = ex.sample(t, 0.0)
    assert np.max(np.abs(vel)) == pytest.approx(ex.v_max, rel=1e-6)  # edges at v_max
    assert np.max(np.abs(np.diff(pos))) <= ex.v_max * 1e-4 * (1 + 1e-9)
    hold = np.isclose(pos, np.pi / 2, atol=1e-12)
    assert 0.1 < hold.mean() < 0.5  # flat top for part of the first half-cycle


def test_repetitions_end_at_lower_bound():
    ex = ShoulderExercise("abduction", "ramp", (10.0, 60.0), 0.5, repetitions=2)
    q0 = np.deg2rad(30.0)
    t_end = ex.duration(q0)
    assert t_end == pytest.approx(ex.blend_time(q0) + 4.0)
    pos, vel = ex.sample(np.array([t_end + 1e-9, t_end + 5.0]), q0)
    np.testing.assert_allclose(pos, np.deg2rad(10.0))
    assert not vel.any()
    assert ShoulderExercise().duration(0.0) == np.inf


def test_exercise_reference_scalar_equals_vector_and_holds_other_joint():
    ex = ShoulderExercise("rotation", "pulse", (-30.0, 60.0), 0.2, v_max=1.5)
    ref = ExerciseReference(ex, q_start=(0.1, 0.4))
    assert ref.index == 0
    t = np.linspace(0.0, 6.0, 61)
    pv, vv = ref.sample(t)
    assert pv.shape == (61, 2)
    np.testing.assert_array_equal(pv[:, 1], 0.4)
    assert not vv[:, 1].any()
    for k, tk in enumerate(t):
        ps, vs = ref.sample(tk)
        np.testing.assert_array_equal(ps, pv[k])
        np.testing.assert_array_equal(vs, vv[k])
    with pytest.raises(ConfigError, match="q_start"):
        ExerciseReference(ex, q_start=(2.0, 0.0))  # j1 at 115 deg: outside rotation ROM
    with pytest.raises(ConfigError, match="exercise.joint"):
        ExerciseReference(ShoulderExercise("flexion"), (0.0,), joint_names=("j1",))


def test_q_start_within_noise_of_rom_limit_is_clipped_not_rejected():
    ex = ShoulderExercise("abduction", "sine")
    pos, _ = ex.sample(np.linspace(0.0, 5.0, 501), -1e-7)  # encoder noise below 0 deg
    assert pos.min() >= 0.0
    assert pos[0] == 0.0
