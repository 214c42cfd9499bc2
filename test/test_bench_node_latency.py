"""The node latency benchmark's target stream must be solvable end to end, or its rates would count rejections."""
import importlib.util
from pathlib import Path

import numpy as np

from armangle_ik_ros.kinematics import ArmModel, forward_kinematics, pose_error, solve_batch

BENCH = Path(__file__).resolve().parents[1] / "benchmarks" / "bench_node_latency.py"


def test_latency_helix_is_solvable_for_the_default_10_s_at_500_hz():
    spec = importlib.util.spec_from_file_location("bench_node_latency", BENCH)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    arm = ArmModel.preset("iiwa14")
    Ts = mod.helix(arm, 5000, 500.0)
    Q, ok = solve_batch(arm, Ts)
    assert ok.all(), np.nonzero(~ok)[0][:5]
    pos, ang = pose_error(Ts, forward_kinematics(arm, Q))
    assert pos.max() <= 1e-10 and ang.max() <= 1e-10
    assert all(arm.within_limits(q) for q in Q)
    # Distinct poses, so the benchmark's FK matcher can tell which pose each command answers.
    assert np.min(np.linalg.norm(np.diff(Ts[:, :3, 3], axis=0), axis=1)) > 1e-5
