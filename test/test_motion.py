"""The motion layer on its own (pure): Ruckig moves, retargets and stops; TOPP-RA path timing."""
import logging
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.motion import (
    JointLimits,
    Mode,
    MotionError,
    MotionGenerator,
    PathTimingError,
    discrete_ratios,
    time_path,
)

ARM = ArmModel.preset("iiwa14")
LIM = JointLimits.from_arm(ARM)
DT = 0.005
TOL = 1e-9  # relative slack for float round-off in the finite differences
# Jerk by third differences: ~1e-12 rad of rounding in Ruckig's sampled positions, times up to 8 (the stencil's
# weights 1, 3, 3, 1), over dt^3 = 1.25e-7 s^3 is up to ~6e-5 rad/s^3, ~6e-7 of j_max (hypothesis found
# 1.00000023 x j_max on a retarget: rounding, not jerk). A real defect overshoots by far more than 1e-5.
JERK_TOL = 1e-5


def generator():
    return MotionGenerator(LIM, DT, ARM.lower_rad, ARM.upper_rad)


def run(gen, max_cycles=5000, at=None):
    """Step until at rest; `at` maps a cycle number to a callable run before that cycle. Returns (K, 7)."""
    out = [gen.reference().position_rad]
    for k in range(1, max_cycles):
        if at and k in at:
            at[k](gen)
        out.append(gen.step().position_rad)
        if gen.at_rest and not (at and any(c > k for c in at)):
            break
    return np.array(out)


def assert_within(q, jerk=True):
    """Finite differences of a reference sampled every DT: v, a (and jerk) within the limits, every cycle."""
    v = np.abs(np.diff(q, axis=0)) / DT
    a = np.abs(np.diff(q, 2, axis=0)) / DT**2
    assert np.all(v <= LIM.velocity_rad_s * (1 + TOL)), (v / LIM.velocity_rad_s).max(axis=0)
    assert np.all(a <= LIM.acceleration_rad_s2 * (1 + TOL) + 1e-9), (a / LIM.acceleration_rad_s2).max(axis=0)
    if jerk:
        j = np.abs(np.diff(q, 3, axis=0)) / DT**3
        assert np.all(j <= LIM.jerk_rad_s3 * (1 + JERK_TOL)), (j / LIM.jerk_rad_s3).max(axis=0)


def test_limits_from_arm_and_overrides():
    assert np.allclose(LIM.acceleration_rad_s2, np.deg2rad([340, 340, 400, 300, 520, 540, 540]))
    low = JointLimits.from_arm(ARM, acceleration_rad_s2=1.0)
    assert np.all(low.acceleration_rad_s2 == 1.0) and np.array_equal(low.jerk_rad_s3, LIM.jerk_rad_s3)
    with pytest.raises(ValueError, match="exceeds the arm's jerk limit for joint"):
        JointLimits.from_arm(ARM, jerk_rad_s3=1e6)
    with pytest.raises(ValueError):
        JointLimits(1.0, 0.0, 1.0)
    assert np.allclose(LIM.reduced(0.0, 1.0).acceleration_rad_s2, LIM.acceleration_rad_s2 - 1.0)
    with pytest.raises(ValueError, match="acceleration limit of joint 1 .* below half of it"):
        LIM.reduced(0.0, 3.0)                   # more than half of 5.9 rad/s^2: not capped, refused


def test_step_target_from_rest_is_synchronized_and_within_limits():
    gen = generator()
    q0 = ARM.mid_rad.copy()
    gen.reset(q0)
    target = q0 + np.deg2rad([20, -30, 40, 50, -25, 35, 10])
    duration = gen.move_to(target)
    q = run(gen)
    assert_within(q)
    assert np.array_equal(q[-1], target) and gen.mode is Mode.HOLD
    moving = np.abs(np.diff(q, axis=0)) > 1e-12
    first = moving.argmax(axis=0)
    last = len(moving) - 1 - moving[::-1].argmax(axis=0)
    assert first.max() - first.min() <= 1 and last.max() - last.min() <= 1   # start and arrive together
    assert len(q) - 1 == round(duration / DT)
    # Jerk-limited from rest: the first step is tiny, not v_max*dt.
    assert np.all(np.abs(q[1] - q[0]) < 0.01 * LIM.velocity_rad_s * DT)


def test_retarget_mid_motion_reversal_is_continuous():
    gen = generator()
    gen.reset(ARM.mid_rad)
    a = ARM.mid_rad + np.deg2rad([40, 30, -40, 30, 50, -40, 60])
    b = ARM.mid_rad - np.deg2rad([40, 30, -40, 30, 50, -40, 60])
    gen.move_to(a)
    q = run(gen, at={60: lambda g: g.move_to(b)})
    assert_within(q)
    assert np.allclose(q[-1], b, atol=0) and gen.at_rest
    v = np.diff(q, axis=0) / DT
    assert np.all(np.sign(v[58]) == np.sign(a - ARM.mid_rad))      # it was moving towards a ...
    assert np.all(np.sign(v[-5]) == np.sign(b - ARM.mid_rad))      # ... and turned round


@settings(max_examples=25, deadline=None)
@given(st.lists(st.tuples(st.integers(1, 80), st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7)),
                min_size=1, max_size=6))
def test_random_retargets_stay_within_limits_and_joint_range(changes):
    gen = generator()
    gen.reset(ARM.mid_rad)
    at, k = {}, 1
    for gap, frac in changes:
        target = ARM.lower_rad + np.array(frac) * (ARM.upper_rad - ARM.lower_rad)

        def retarget(g, target=target):
            try:
                g.move_to(target)
            except MotionError:          # braking would leave the range: refused, the motion goes on
                pass
        at[k] = retarget
        k += gap
    q = run(gen, max_cycles=20_000, at=at)
    assert_within(q)
    assert np.all(q >= ARM.lower_rad - 1e-12) and np.all(q <= ARM.upper_rad + 1e-12)
    assert gen.at_rest


def test_target_outside_limits_refused_nothing_changes():
    gen = generator()
    gen.reset(ARM.mid_rad)
    gen.move_to(ARM.mid_rad + 0.2)
    gen.step()
    before = gen.reference()
    bad = ARM.mid_rad.copy()
    bad[3] = ARM.upper_rad[3] + 1e-3
    with pytest.raises(MotionError, match="joint 4"):
        gen.move_to(bad)
    assert gen.mode is Mode.MOVE and np.array_equal(gen.reference().position_rad, before.position_rad)


def test_controlled_stop_from_full_speed():
    gen = generator()
    gen.reset(ARM.lower_rad + 0.1)
    gen.move_to(ARM.upper_rad - 0.1)
    stop_duration = {}
    q = run(gen, at={120: lambda g: stop_duration.setdefault("s", g.stop())})
    assert_within(q)
    v = np.abs(np.diff(q, axis=0)) / DT
    assert v[118].max() > 0.9 * LIM.velocity_rad_s.min()            # it was at speed
    assert gen.at_rest and len(q) - 120 == round(stop_duration["s"] / DT)
    assert stop_duration["s"] < 1.0                                    # stopped, not went on to the target
    assert np.all(q[-1] < ARM.upper_rad - 0.5)


def _move_onto_limit():
    """A generator moving joint 4 from 0 onto its upper limit; the move's cycle count."""
    gen = generator()
    gen.reset(np.zeros(7))
    target = np.zeros(7)
    target[3] = ARM.upper_rad[3]
    return gen, target, round(gen.move_to(target) / DT)


def assert_inside(q):
    assert np.all(q >= ARM.lower_rad - 1e-12) and np.all(q <= ARM.upper_rad + 1e-12), \
        np.degrees(q.max(axis=0) - ARM.upper_rad)


def test_a_late_stop_of_a_move_onto_a_limit_stays_within_it():
    """The joints' synchronized brake, its duration rounded up to whole cycles, brakes softer than the move
    itself: stopped in the move's last ~0.3 s it carried joint 4 up to 0.1 deg past the limit it was moving
    onto, and the wire (clipped at the limit) faulted the arm (57 of the last 66 cycles). The stop now finds a
    brake within the limit, within a_max and j_max."""
    _, target, n = _move_onto_limit()
    for k in range(n - 80, n, 2):
        gen, _, _ = _move_onto_limit()
        q = run(gen, at={k: lambda g: g.stop()})
        assert_inside(q)
        assert_within(q)
        assert gen.at_rest and q[-1][3] <= ARM.upper_rad[3]


def _fast_path():
    q = np.zeros((3, 7))
    q[:, 4] = [0.0, -1.4, -2.8]                    # joint 5, stamped far too fast: TOPP-RA at its limits
    return time_path(q, LIM, DT, time_s=[0.0, 0.2, 0.4], lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)


def test_stopping_a_path_that_accelerates_near_v_max_stays_below_v_max(caplog):
    """A timed path is not jerk-limited: stopped where it still accelerates hard near v_max, a brake within
    j_max first takes the acceleration away and passes v_max meanwhile (+0.18 rad/s: the wire step reflex
    faulted the arm, 2 of 308 samples). The stop raises its jerk as far as it must instead."""
    with caplog.at_level(logging.WARNING):
        path = _fast_path()
    for k in range(1, len(path.q_rad) - 1):
        gen = generator()
        gen.reset(np.zeros(7))
        gen.follow(path)
        q = run(gen, at={k: lambda g: g.stop()})
        assert_inside(q)
        assert_within(q, jerk=False)
        assert gen.at_rest


def test_a_stop_that_fits_no_brake_lets_the_motion_end_at_rest(monkeypatch):
    """No brake within the limits (here: the escalation turned off): the move in progress goes on to its target
    on the limit, retrying the stop each cycle; an approach ends at the path's first point and holds there, it
    does not stream the path."""
    import armangle_ik_ros.motion.generator as generator_module

    monkeypatch.setattr(generator_module, "STOP_JERK_SCALES", ())
    gen, target, n = _move_onto_limit()
    stopped = {}
    q = run(gen, at={n - 20: lambda g: stopped.setdefault("s", g.stop())})
    assert_inside(q)
    assert_within(q)
    assert stopped["s"] == pytest.approx(20 * DT, abs=1.5 * DT)     # the move's remaining time: it goes on
    assert gen.at_rest and np.allclose(q[-1], target, atol=1e-3)    # at its end, or where a retried brake fit
    # an approach onto the limit, stopped late: holds at the path's first point
    start = np.zeros(7)
    start[3] = ARM.upper_rad[3]
    path = time_path(np.vstack([start, start - 0.1]), LIM, DT, time_s=[0.0, 1.0], lower_rad=ARM.lower_rad,
                     upper_rad=ARM.upper_rad)
    gen = generator()
    gen.reset(np.zeros(7))
    gen.follow(path)
    q = run(gen, at={n - 20: lambda g: g.stop()})
    assert_inside(q)
    assert gen.at_rest and np.allclose(q[-1], start, atol=1e-3)      # the path (down 0.1 rad) never streamed



@pytest.mark.parametrize("field, value", [("v_rad_s", np.nan), ("a_rad_s2", np.inf), ("v_rad_s", "short")])
def test_follow_refuses_a_path_whose_velocities_or_accelerations_are_not_finite(field, value):
    """follow() checked a path's positions only: NaN velocities streamed, and the next stop (disable) or retarget
    raised RuckigError from the stream's own state (disable() failed, the path kept streaming)."""
    import dataclasses

    q, t = eased_path(n=5, duration_s=1.0)
    path = time_path(q, LIM, DT, time_s=t)
    x = np.array(getattr(path, field))
    x = x[:-1] if value == "short" else np.where(np.arange(len(x))[:, None] == len(x) // 2, value, x)
    gen = generator()
    gen.reset(q[0])
    with pytest.raises(MotionError, match=f"path {field} must be finite"):
        gen.follow(dataclasses.replace(path, **{field: x}))
    assert gen.mode is Mode.HOLD

# Path timing ------------------------------------------------------------------------------------------
def eased_path(n=201, duration_s=4.0, amplitude_deg=(30, 20, -20, 10, 40, -30, 20)):
    s = np.linspace(0.0, 1.0, n)
    ease = 0.5 - 0.5 * np.cos(np.pi * s)                          # starts and ends at rest
    return ARM.mid_rad + np.outer(ease, np.deg2rad(amplitude_deg)), s * duration_s


def test_feasible_stamps_are_kept():
    q, t = eased_path()
    path = time_path(q, LIM, DT, time_s=t + 7.0)                   # any origin
    assert path.stamps_kept and path.timing == "stamps" and path.retime_factor == pytest.approx(1.0)
    assert np.allclose(path.point_time_s, t)
    k = path.point_sample()
    assert np.allclose(path.q_rad[k], q, atol=1e-12)               # passes every point when stamped
    assert_within(path.q_rad, jerk=False)


@pytest.mark.parametrize("speedup", [1.0, 8.0])
def test_too_fast_stamps_are_retimed_slower_with_a_warning(caplog, speedup):
    # speedup 1: a path that starts at speed (the stamps ask for an instant start); 8: far too fast everywhere.
    n = 400
    s = np.linspace(0.0, 1.0, n)
    q = ARM.mid_rad + np.outer(np.sin(2 * np.pi * s), np.deg2rad([30, 20, -25, 20, 40, -30, 30]))
    t = s * 4.0 / speedup
    with caplog.at_level(logging.WARNING, logger="armangle_ik_ros.motion.path_timing"):
        path = time_path(q, LIM, DT, time_s=t)
    assert not path.stamps_kept and path.retime_factor > 1.0
    assert "too fast" in caplog.text and f"{path.retime_factor:.3f}x" in caplog.text
    assert_within(path.q_rad, jerk=False)
    rv, ra = discrete_ratios(path.q_rad, DT, LIM)
    assert max(rv, ra) > 0.9                                       # time-optimal, not needlessly slow
    # Never faster than the stamps anywhere: each step between points takes at least its stamped time.
    assert np.all(np.diff(path.point_time_s) >= np.diff(t) * (1 - 1e-6))
    # Same geometry: every input point is passed (to the interpolation's accuracy).
    k = np.round(path.point_time_s / DT).astype(int)
    assert np.max(np.abs(path.q_rad[k] - q)) < 0.01
    with pytest.raises(PathTimingError, match="rejected") as err:
        time_path(q, LIM, DT, time_s=t, policy="reject")
    assert err.value.factor == pytest.approx(path.retime_factor)


def test_path_streams_after_an_approach_without_held_samples():
    q, t = eased_path(duration_s=3.0)
    path = time_path(q, LIM, DT, time_s=t)
    gen = generator()
    gen.reset(ARM.mid_rad - 0.2)                                   # not at the path's start
    pid = gen.follow(path)
    assert gen.mode is Mode.APPROACH
    refs = [gen.step()]
    while not gen.at_rest:
        refs.append(gen.step())
    streamed = np.array([r.position_rad for r in refs if r.mode is Mode.PATH or r.path_sample is not None])
    assert all(r.path_id == pid for r in refs[:-1])
    qs = np.array([r.position_rad for r in refs])
    assert_within(qs, jerk=False)
    assert np.array_equal(qs[-1], q[-1])
    in_path = [r.path_sample for r in refs if r.path_sample is not None]
    assert in_path == list(range(len(path.q_rad) - 1))             # one fresh sample per cycle (the last: HOLD)
    moved = np.abs(np.diff(streamed, axis=0)).max(axis=1)
    assert np.all(moved > 0)                                       # never a repeated set-point while moving


def test_path_rejected_when_not_timed_or_wrong_period():
    q, t = eased_path()
    gen = generator()
    gen.reset(q[0])
    path = time_path(q, LIM, DT, time_s=t)
    with pytest.raises(MotionError, match="sampled every"):
        MotionGenerator(LIM, 0.01, ARM.lower_rad, ARM.upper_rad).follow(path)
    fast = type(path)(DT, path.q_rad[::8], path.v_rad_s[::8], path.a_rad_s2[::8], path.point_time_s,
                      path.stamped_duration_s, False, "test")
    with pytest.raises(MotionError, match="exceed the limits"):
        gen.follow(fast)
    assert gen.mode is Mode.HOLD


def test_path_that_starts_or_ends_moving_is_refused_nothing_changes():
    # Halves of a timed path: every step inside is within v_max / a_max, but the stream holds still before the
    # first sample and after the last, and the step onto / off a moving half is far beyond a_max.
    q, t = eased_path()
    path = time_path(q, LIM, DT, time_s=t)
    gen = generator()
    gen.reset(path.q_rad[0])
    half = len(path.q_rad) // 2
    for part in (slice(0, half), slice(half, None)):
        cut = type(path)(DT, path.q_rad[part], path.v_rad_s[part], path.a_rad_s2[part], path.point_time_s,
                         path.stamped_duration_s, True, "test")
        rv, ra = discrete_ratios(cut.q_rad, DT, LIM)
        assert rv <= 1.0 and ra <= 1.0                              # the samples alone pass
        held = np.vstack([cut.q_rad[:1], cut.q_rad, cut.q_rad[-1:]])
        assert discrete_ratios(held, DT, LIM)[1] > 1.0              # as streamed, they do not
        before = gen.reference()
        with pytest.raises(MotionError, match="exceed the limits"):
            gen.follow(cut)
        after = gen.reference()
        assert after.mode is Mode.HOLD and after.path_id is None
        assert np.array_equal(after.position_rad, before.position_rad)
    assert gen.follow(path) == 1                                    # the whole path, at rest at both ends


@pytest.mark.parametrize("bad", [None, "path", np.zeros((10, 7))])
def test_follow_needs_a_sampled_path(bad):
    gen = generator()
    gen.reset(ARM.mid_rad)
    with pytest.raises(TypeError, match="SampledPath"):
        gen.follow(bad)
    assert gen.mode is Mode.HOLD


def test_generator_refuses_bad_limits_and_period():
    for dt in (0.0, -DT, math.nan, math.inf):
        with pytest.raises(ValueError, match="dt_s"):
            MotionGenerator(LIM, dt, ARM.lower_rad, ARM.upper_rad)
    nan_upper = ARM.upper_rad.copy()
    nan_upper[2] = math.nan
    swapped_lower = ARM.lower_rad.copy()
    swapped_lower[5] = ARM.upper_rad[5] + 0.1
    inf_lower = ARM.lower_rad.copy()
    inf_lower[0] = -math.inf
    for lower, upper, joint in ((ARM.lower_rad, nan_upper, 3), (swapped_lower, ARM.upper_rad, 6),
                                (inf_lower, ARM.upper_rad, 1), (ARM.upper_rad, ARM.upper_rad, 1)):
        with pytest.raises(ValueError, match=f"joint {joint}:"):
            MotionGenerator(LIM, DT, lower, upper)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_target_is_a_motion_error_nothing_changes(bad):
    gen = generator()
    gen.reset(ARM.mid_rad)
    target = ARM.mid_rad.copy()
    target[1] = bad
    with pytest.raises(MotionError, match="finite"):
        gen.move_to(target)
    assert gen.mode is Mode.HOLD and np.array_equal(gen.reference().position_rad, ARM.mid_rad)


@pytest.mark.parametrize("shape", [(6,), (8,), (7, 1), (1, 7)])
def test_a_target_of_the_wrong_shape_is_a_motion_error(shape):
    """Six angles gave numpy's "cannot reshape array of size 6"; a (7, 1) column was flattened and planned."""
    gen = generator()
    gen.reset(ARM.mid_rad)
    with pytest.raises(MotionError, match=r"7 joint angles \(rad\), got shape"):
        gen.move_to(np.resize(ARM.mid_rad, shape))
    assert gen.mode is Mode.HOLD


@pytest.mark.parametrize("bad", [(6,), (8,), (7, 1), "nan"])
def test_a_reset_position_of_the_wrong_shape_or_not_finite_is_a_motion_error(bad):
    """Six angles gave numpy's "cannot reshape array of size 6 into shape (7,)"; a (7, 1) column was flattened."""
    gen = generator()
    gen.reset(ARM.mid_rad)
    q = np.full(7, math.nan) if bad == "nan" else np.resize(ARM.lower_rad + 0.1, bad)
    with pytest.raises(MotionError, match="finite" if bad == "nan" else r"7 joint angles \(rad\), got shape"):
        gen.reset(q)
    assert gen.mode is Mode.HOLD and np.array_equal(gen.reference().position_rad, ARM.mid_rad)


def test_released_generator_refuses_to_plan():
    q, t = eased_path()
    path = time_path(q, LIM, DT, time_s=t)
    gen = generator()
    gen.reset(path.q_rad[0])
    gen.release()
    with pytest.raises(MotionError, match="released"):
        gen.move_to(ARM.mid_rad + 0.1)
    with pytest.raises(MotionError, match="released"):
        gen.follow(path)                                            # at its start: would need no plan
    assert gen.stop() == 0.0
    assert gen.step().mode is Mode.HOLD


def test_sampled_path_leaving_joint_limits_is_refused():
    q, t = eased_path()
    lower = np.minimum(ARM.lower_rad, q.min(axis=0))
    upper = q.max(axis=0) - np.deg2rad(0.5)     # points beyond the "limits"
    with pytest.raises(PathTimingError, match="leaves the limits") as err:
        time_path(q, LIM, DT, time_s=t, lower_rad=lower, upper_rad=upper)
    assert err.value.leaves_limits          # the node reports it as JOINT_LIMITS, not PATH_TOO_FAST


def _riding_a_limit(n, seed, joint, upper):
    """A solved path as the solver gives one on the edge of its feasible domain: joint `joint` follows a smooth
    swing that the limit cuts off (points on the limit for a while), the other joints a smooth swing inside."""
    rng = np.random.default_rng(seed)
    s = np.linspace(0.0, 1.0, n)
    q = ARM.mid_rad + np.outer(np.sin(np.pi * s), rng.uniform(-0.3, 0.3, 7))
    limit = ARM.upper_rad[joint] if upper else ARM.lower_rad[joint]
    swing = limit - (1.0 if upper else -1.0) * rng.uniform(0.2, 0.6) * np.cos(np.pi * s * rng.uniform(1.0, 3.0))
    q[:, joint] = np.minimum(swing, limit) if upper else np.maximum(swing, limit)
    return q, limit


def _c2_leaves(q, t):
    """Whether the clamped C2 spline through the points (what the motion layer interpolated before) passes the
    joint limits between them: from a dense scan, independent of the motion layer's exact range."""
    from scipy.interpolate import CubicSpline

    x = np.linspace(t[0], t[-1], 200 * len(t))
    qs = CubicSpline(t, q, axis=0, bc_type="clamped")(x)
    return bool(np.any(qs > ARM.upper_rad + 1e-9) or np.any(qs < ARM.lower_rad - 1e-9))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), joint=st.integers(0, 6), upper=st.booleans(),
       step_s=st.sampled_from([0.01, 0.025, 0.15]))
def test_a_joint_riding_its_limit_is_timed_within_it(seed, joint, upper, step_s):
    """Points on a joint limit: the C2 spline would swing past it between them (the path was refused as
    JOINT_LIMITS); that joint now follows the shape-preserving cubic, which stays within its points. Stamps
    kept (0.15 s apart, on the sample grid) or too fast and retimed (TOPP-RA, stretched where its samples
    exceed)."""
    from hypothesis import assume

    n = 40
    q, limit = _riding_a_limit(n, seed, joint, upper)
    t = np.arange(n) * step_s
    assume(_c2_leaves(q, t))
    path = time_path(q, LIM, DT, time_s=t, lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)
    # Strictly within (the bridge's check has no tolerance: an ulp past a limit was refused there).
    assert np.all(path.q_rad <= ARM.upper_rad) and np.all(path.q_rad >= ARM.lower_rad)
    assert_within(path.q_rad, jerk=False)
    # The points' range per joint holds every sample of the shape-preserving joint.
    assert path.q_rad[:, joint].max() <= q[:, joint].max() + 1e-12
    assert path.q_rad[:, joint].min() >= q[:, joint].min() - 1e-12
    np.testing.assert_array_equal(path.q_rad[[0, -1]], q[[0, -1]])
    assert not path.v_rad_s[[0, -1]].any()
    if path.stamps_kept:                                       # passes every point at its stamp
        assert np.allclose(path.q_rad[path.point_sample()], q, atol=1e-12)
    else:
        k = np.round(path.point_time_s / DT).astype(int)
        assert np.max(np.abs(path.q_rad[k] - q)) < 0.02


@pytest.mark.parametrize("seed", range(6))
def test_retiming_a_limit_riding_path_is_not_a_crawl(seed):
    """TOPP-RA on the shape-preserving geometry: with zero geometric slopes at the ends it crawled into the last
    point (a 2 s path took 79 s, then 164 s stretched, and the duration depended on the stamps' scale). Now the
    retimed duration is within a few times that of the C2 geometry (which leaves the limits: timed without
    them) and about the same for stamps 0.01 and 0.025 s apart."""
    q, _ = _riding_a_limit(40, seed, seed % 7, seed % 2 == 0)
    durations = []
    for step_s in (0.01, 0.025):
        t = np.arange(40) * step_s
        path = time_path(q, LIM, DT, time_s=t, lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)
        assert not path.stamps_kept
        c2 = time_path(q, LIM, DT, time_s=t)
        assert path.duration_s <= 4.0 * c2.duration_s, (path.duration_s, c2.duration_s)
        durations.append(path.duration_s)
    assert max(durations) <= 1.6 * min(durations), durations


def test_a_path_on_a_limit_is_sampled_strictly_within_it():
    """Points on a limit: the interpolant lands an ulp past it at some samples (seed 4: 4.4e-16 rad), and the
    bridge, whose limit check has no tolerance, refused the path time_path had accepted. Rounding is put back
    onto the limit."""
    q, _ = _riding_a_limit(40, 4, 4, True)
    path = time_path(q, LIM, DT, time_s=np.arange(40) * 0.15, lower_rad=ARM.lower_rad, upper_rad=ARM.upper_rad)
    assert np.all(path.q_rad <= ARM.upper_rad) and np.all(path.q_rad >= ARM.lower_rad)
    assert np.any(path.q_rad[:, 4] == ARM.upper_rad[4])                      # it does ride the limit


def test_toppra_imported_on_another_thread_meanwhile_is_no_error():
    """The node's solver process imports toppra on a warm-up thread; a first path that needs TOPP-RA right then
    imported toppra.algorithm directly and got ImportError ("partially initialized module": toppra's __init__
    imports it too), an INTERNAL_ERROR for the demo's circle. A fresh interpreter, both at once."""
    import subprocess
    import sys

    script = (
        "import threading, numpy as np\n"
        "from armangle_ik_ros.motion import JointLimits, time_path\n"
        "from armangle_ik_ros.kinematics.arm import ArmModel\n"
        "arm = ArmModel.preset('iiwa14')\n"
        "q = arm.mid_rad + np.outer(np.linspace(0, 1, 10), np.full(7, 0.5))\n"
        "th = threading.Thread(target=lambda: __import__('toppra'))\n"
        "th.start()\n"
        "p = time_path(q, JointLimits.from_arm(arm), 0.005, time_s=np.arange(10) * 0.001)\n"
        "th.join()\n"
        "print('timed by', p.timing)\n")
    for _ in range(2):
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
        assert out.returncode == 0 and "timed by toppra" in out.stdout, out.stderr[-2000:]


def test_spline_range_is_exact_where_the_cubic_term_is_tiny():
    """The stationary point of 1e-17 x^3 - x^2 + x on [0, 1] is at ~0.5 (maximum 0.25): the textbook root
    (-b + sqrt(b^2 - 4ad)) / 2a cancels to nothing there (it gave 1e-17)."""
    from scipy.interpolate import PPoly

    from armangle_ik_ros.motion.path_timing import _spline_range

    for c0, c1, c2 in ((1e-17, -1.0, 1.0), (1e-13, -10.0, 5.0)):
        coef = np.zeros((4, 1, 7))
        coef[:, 0, :] = np.array([c0, c1, c2, 0.0])[:, None]
        pp = PPoly(coef, np.array([0.0, 1.0]))
        lo, hi = _spline_range(pp)
        x = np.linspace(0.0, 1.0, 1_000_001)
        np.testing.assert_allclose(hi, pp(x).max(axis=0), rtol=0, atol=1e-12)
        np.testing.assert_allclose(lo, pp(x).min(axis=0), rtol=0, atol=1e-12)


def test_spline_range_is_exact():
    """_spline_range (the stationary points of each cubic piece) against a dense scan of random splines."""
    from scipy.interpolate import CubicSpline

    from armangle_ik_ros.motion.path_timing import _spline_range

    rng = np.random.default_rng(7)
    for _ in range(20):
        t = np.cumsum(rng.uniform(0.05, 1.0, 12))
        sp = CubicSpline(t, rng.normal(size=(12, 7)), axis=0, bc_type="clamped")
        lo, hi = _spline_range(sp)
        qs = sp(np.linspace(t[0], t[-1], 200_000))
        assert np.all(lo <= qs.min(axis=0) + 1e-12) and np.all(hi >= qs.max(axis=0) - 1e-12)
        assert np.allclose(lo, qs.min(axis=0), atol=1e-6) and np.allclose(hi, qs.max(axis=0), atol=1e-6)


def test_bad_limits_and_periods_are_refused_not_ignored():
    """One limit alone was silently not checked, a NaN limit turned its check off, an infinite dt_s gave a path
    of infinite duration, a tiny one filled memory: each is refused, saying what."""
    q, t = eased_path()
    lo, hi = ARM.lower_rad, ARM.upper_rad
    with pytest.raises(ValueError, match="both lower_rad and upper_rad"):
        time_path(q, LIM, DT, time_s=t, lower_rad=q.max(axis=0))
    with pytest.raises(ValueError, match="finite"):
        time_path(q, LIM, DT, time_s=t, lower_rad=lo, upper_rad=np.where(np.arange(7) == 1, np.nan, hi))
    with pytest.raises(ValueError, match=r"lower_rad < upper_rad; joint 3:"):
        time_path(q, LIM, DT, time_s=t, lower_rad=lo, upper_rad=np.where(np.arange(7) == 2, lo, hi))
    for dt in (math.inf, math.nan, 0.0, -DT):
        with pytest.raises(ValueError, match="dt_s must be finite and > 0"):
            time_path(q, LIM, dt, time_s=t)
    with pytest.raises(ValueError, match="default_dt_s"):
        time_path(q, LIM, DT, default_dt_s=math.inf)
    with pytest.raises(PathTimingError, match="samples") as err:
        time_path(q, LIM, 1e-9, time_s=t)
    assert err.value.too_long and not err.value.leaves_limits       # the node: INVALID_INPUT, not too fast
    path = time_path(q, LIM, DT, time_s=t, lower_rad=lo, upper_rad=hi)       # the same path, well asked
    assert path.stamps_kept


def test_stamps_must_increase():
    q, t = eased_path(n=5)
    t[3] = t[2]
    with pytest.raises(ValueError, match="increase strictly"):
        time_path(q, LIM, DT, time_s=t)
    assert math.isclose(time_path(q, LIM, DT, default_dt_s=1.0).point_time_s[-1], 4.0)
