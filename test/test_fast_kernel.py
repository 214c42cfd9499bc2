"""The compiled kernel (numba) must give the numpy reference path's answers."""
import math

import numpy as np
import pytest

from armangle_ik_ros.kinematics import (ALL_CONFIGS, ArmModel, forward_kinematics, pose_error, solve,
                                        solve_batch)
from armangle_ik_ros.kinematics import _fast, solver

pytestmark = pytest.mark.skipif(not _fast.AVAILABLE, reason="numba not installed")


@pytest.fixture
def numpy_path(monkeypatch):
    def run(fn, *args, **kwargs):
        with monkeypatch.context() as m:
            m.setattr(_fast, "AVAILABLE", False)
            return fn(*args, **kwargs)
    return run


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"])
def test_single_pose_kernel_matches_numpy(name, numpy_path):
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(51)
    q = np.concatenate([rng.uniform(arm.lower_rad, arm.upper_rad, (60, 7)), rng.uniform(-math.pi, math.pi, (60, 7))])
    Ts = forward_kinematics(arm, q)
    for qi, T in zip(q, Ts):
        fast = solve(arm, T)
        ref = numpy_path(solve, arm, T)
        assert fast.ok == ref.ok and fast.status == ref.status
        if fast.ok:
            assert fast.config == ref.config
            np.testing.assert_allclose(fast.q, ref.q, atol=1e-7)
            pos, ang = pose_error(T, forward_kinematics(arm, fast.q))
            assert pos <= 1e-10 and ang <= 1e-10
            assert arm.within_limits(fast.q)
            assert fast.domain.contains(fast.psi, 1e-9)
        # with a previous solution and narrowed windows (the path solver's call)
        lo, hi = qi - 0.2, qi + 0.2
        fast = solve(arm, T, q_prev=qi, lower_rad=lo, upper_rad=hi)
        ref = numpy_path(solve, arm, T, q_prev=qi, lower_rad=lo, upper_rad=hi)
        assert fast.ok == ref.ok
        if fast.ok:
            np.testing.assert_allclose(fast.q, ref.q, atol=1e-7)


@pytest.mark.parametrize("name", ["paper_sec7_1", "iiwa14"])
def test_batch_kernel_matches_numpy(name, numpy_path):
    arm = ArmModel.preset(name)
    rng = np.random.default_rng(52)
    q = np.concatenate([rng.uniform(arm.lower_rad, arm.upper_rad, (200, 7)), rng.uniform(-math.pi, math.pi, (200, 7))])
    Ts = forward_kinematics(arm, q)
    Ts[5, 0, 0] = np.nan
    Qf, okf = solve_batch(arm, Ts)
    Qr, okr = numpy_path(solve_batch, arm, Ts)
    np.testing.assert_array_equal(okf, okr)
    np.testing.assert_allclose(Qf[okf], Qr[okr], atol=1e-7)
    assert not okf[5]
    for cfg in ALL_CONFIGS[:2]:
        Qf, okf = solve_batch(arm, Ts, config=tuple(cfg))
        Qr, okr = numpy_path(solve_batch, arm, Ts, config=tuple(cfg))
        np.testing.assert_array_equal(okf, okr)
        np.testing.assert_allclose(Qf[okf], Qr[okr], atol=1e-7)
    Qf, okf = solve_batch(arm, Ts, q_prev=q)
    Qr, okr = numpy_path(solve_batch, arm, Ts, q_prev=q)
    np.testing.assert_array_equal(okf, okr)
    np.testing.assert_allclose(Qf[okf], Qr[okr], atol=1e-7)
