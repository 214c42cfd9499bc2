"""Peer solvers (URDF export, DLS, TRAC-IK, KDL) and the benchmark's verdict logic.

TRAC-IK and KDL tests skip when pytracik / the system PyKDL are not installed.
"""
import importlib.util
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from armangle_ik_ros.kinematics import ArmModel, forward_kinematics, pose_error
from armangle_ik_ros.peers import PeerResult, PeerUnavailable, arm_to_urdf, seed_array, solve_dls
from armangle_ik_ros.peers.dls import frames_and_jacobian, rotation_log
from armangle_ik_ros.peers.kdl import kdl_available, kdl_job, run_worker, solve_kdl
from armangle_ik_ros.peers.tracik import matrix_to_quaternion_xyzw, solve_tracik
from armangle_ik_ros.peers.urdf import chain_fk, parse_chain

PRESETS = ("iiwa14", "paper_sec7_1", "humanoid_sec7_3")
REPO = Path(__file__).resolve().parents[1]


def _random_q(arm, n, seed):
    return np.random.default_rng(seed).uniform(arm.lower_rad, arm.upper_rad, size=(n, 7))


def _axis_angle_matrix(axis, angle):
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


# URDF ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("preset", PRESETS)
def test_urdf_chain_fk_equals_dh_fk(preset):
    arm = ArmModel.preset(preset)
    chain = parse_chain(arm_to_urdf(arm), "base_link", "tool0")
    q = np.vstack([_random_q(arm, 200, 1), np.zeros(7), arm.lower_rad, arm.upper_rad])
    diff = np.abs(chain_fk(chain, q) - forward_kinematics(arm, q)).max()
    assert diff < 1e-12


@pytest.mark.parametrize("preset", PRESETS)
def test_urdf_joints_and_limits_round_trip(preset):
    arm = ArmModel.preset(preset)
    chain = parse_chain(arm_to_urdf(arm), "base_link", "tool0")
    moving = [j for j in chain if j.moves]
    assert [j.name for j in moving] == list(arm.joint_names)
    assert all(j.type == "revolute" and j.axis == (0.0, 0.0, 1.0) for j in moving)
    # repr() in the URDF round-trips the doubles exactly.
    assert np.array_equal([j.lower_rad for j in moving], arm.lower_rad)
    assert np.array_equal([j.upper_rad for j in moving], arm.upper_rad)


def test_chain_fk_rejects_wrong_joint_count():
    arm = ArmModel.preset("iiwa14")
    chain = parse_chain(arm_to_urdf(arm), "base_link", "tool0")
    with pytest.raises(ValueError, match="7 joints"):
        chain_fk(chain, np.zeros(6))


def test_parse_chain_errors():
    urdf = arm_to_urdf(ArmModel.preset("iiwa14"))
    with pytest.raises(ValueError, match="no joint chain"):
        parse_chain(urdf, "base_link", "no_such_link")
    bad = urdf.replace('type="revolute"', 'type="prismatic"', 1)
    with pytest.raises(ValueError, match="prismatic"):
        parse_chain(bad, "base_link", "tool0")


def test_arm_to_urdf_rejects_clashing_names():
    with pytest.raises(ValueError, match="clash"):
        arm_to_urdf(ArmModel.preset("iiwa14"), base="link_3")


# Helpers ---------------------------------------------------------------------------------------
def test_seed_array_shapes():
    arm = ArmModel.preset("iiwa14")
    assert np.array_equal(seed_array(arm, None, 3), np.tile(arm.mid_rad, (3, 1)))
    assert seed_array(arm, np.ones(7), 2).shape == (2, 7)
    with pytest.raises(ValueError, match="seed"):
        seed_array(arm, np.ones(6), 2)


def test_quaternion_reproduces_matrix():
    rng = np.random.default_rng(3)
    Rs = [_axis_angle_matrix(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(50)]
    # The branch cases: half turns about each axis and the identity.
    Rs += [np.diag([1.0, -1, -1]), np.diag([-1.0, 1, -1]), np.diag([-1.0, -1, 1]), np.eye(3)]
    q = matrix_to_quaternion_xyzw(np.array(Rs))
    x, y, z, w = q.T
    # Standard unit-quaternion -> matrix formula, independent of the conversion under test.
    R_back = np.stack([
        np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
    ], 1)
    assert np.allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-15)
    assert np.abs(R_back - np.array(Rs)).max() < 1e-14


@pytest.mark.parametrize("angle", [0.0, 1e-10, 1e-4, 1.0, 3.0, np.pi - 1e-9, np.pi])
def test_rotation_log(angle):
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    w = rotation_log(_axis_angle_matrix(axis, angle)[None])[0]
    if angle < np.pi:
        assert np.allclose(w, angle * axis, atol=1e-9)
    else:  # at exactly pi, +axis and -axis are the same rotation
        assert min(np.abs(w - angle * axis).max(), np.abs(w + angle * axis).max()) < 1e-9


def test_jacobian_matches_finite_differences():
    arm = ArmModel.preset("iiwa14")
    q = _random_q(arm, 3, 4)
    T, J = frames_and_jacobian(arm, q)
    assert np.allclose(T, forward_kinematics(arm, q), atol=1e-15)
    h = 1e-6
    for j in range(7):
        dq = np.zeros(7)
        dq[j] = h
        Tp, Tm = forward_kinematics(arm, q + dq), forward_kinematics(arm, q - dq)
        v = (Tp[:, :3, 3] - Tm[:, :3, 3]) / (2 * h)
        w = rotation_log(Tp[:, :3, :3] @ np.swapaxes(Tm[:, :3, :3], 1, 2)) / (2 * h)
        assert np.allclose(J[:, :3, j], v, atol=1e-8)
        assert np.allclose(J[:, 3:, j], w, atol=1e-8)


# DLS -------------------------------------------------------------------------------------------
def test_dls_converges_on_fk_poses():
    # The paper's DLS arm; its mid-limit seed has the elbow bent. (iiwa14's mid-limits q = 0 is the
    # stretched, singular pose, from which constant-damping DLS needs far more than 1000 steps.)
    arm = ArmModel.preset("paper_sec7_1")
    rng = np.random.default_rng(5)
    q_true = arm.mid_rad + rng.uniform(-0.4, 0.4, size=(6, 7))
    T = forward_kinematics(arm, q_true)
    res = solve_dls(arm, T)
    assert res.ok.all()
    pos, ang = pose_error(T, forward_kinematics(arm, res.q))
    assert pos.max() <= 1e-9 and ang.max() <= 1e-9
    assert all(arm.within_limits(q) for q in res.q)
    assert res.seconds_total > 0 and res.q.shape == (6, 7)


def test_dls_reports_unreachable_and_stays_in_limits():
    arm = ArmModel.preset("iiwa14")
    T = np.eye(4)[None].copy()
    T[0, :3, 3] = [3.0, 0.0, 0.5]  # far beyond the 1.3 m reach
    res = solve_dls(arm, T, max_iter=200)
    assert not res.ok[0]
    assert arm.within_limits(res.q[0])


def test_dls_rejects_bad_parameters():
    arm = ArmModel.preset("iiwa14")
    with pytest.raises(ValueError):
        solve_dls(arm, np.eye(4), damping_sq=0.0)
    with pytest.raises(ValueError, match="poses"):
        solve_dls(arm, np.zeros((2, 3, 3)))


# TRAC-IK ---------------------------------------------------------------------------------------
def test_tracik_missing_library_raises_peer_unavailable(monkeypatch):
    monkeypatch.setitem(sys.modules, "pytracik", None)  # makes `import pytracik` raise ImportError
    with pytest.raises(PeerUnavailable, match="pip install pytracik"):
        solve_tracik(ArmModel.preset("iiwa14"), np.eye(4))


def test_tracik_solutions_verified_by_our_fk():
    pytest.importorskip("pytracik")
    arm = ArmModel.preset("iiwa14")
    T = forward_kinematics(arm, _random_q(arm, 20, 6))
    eps = 1e-5
    res = solve_tracik(arm, T, eps=eps, timeout_s=0.005)
    assert res.ok.sum() >= 10  # TRAC-IK is time-bounded, so allow misses on a loaded machine
    pos, ang = pose_error(T[res.ok], forward_kinematics(arm, res.q[res.ok]))
    # Its test is per twist component, so a norm can reach sqrt(3) eps.
    assert pos.max() <= 2 * eps and ang.max() <= 2 * eps
    # pytracik holds limits as float32: allow that rounding, nothing more.
    assert all(arm.within_limits(q, tol_rad=2e-7) for q in res.q[res.ok])
    assert np.isnan(res.q[~res.ok]).all()


def test_tracik_reports_unreachable():
    pytest.importorskip("pytracik")
    arm = ArmModel.preset("iiwa14")
    T = np.eye(4)
    T[:3, 3] = [3.0, 0.0, 0.5]
    res = solve_tracik(arm, T, timeout_s=0.002)
    assert not res.ok[0] and np.isnan(res.q[0]).all()


# KDL -------------------------------------------------------------------------------------------
def test_kdl_missing_python_raises_peer_unavailable(tmp_path):
    with pytest.raises(PeerUnavailable, match="python3-pykdl"):
        solve_kdl(ArmModel.preset("iiwa14"), np.eye(4), python_exe=str(tmp_path / "no_python"))


needs_kdl = pytest.mark.skipif(not kdl_available(), reason="system PyKDL not installed (python3-pykdl)")


@needs_kdl
def test_kdl_chain_fk_equals_dh_fk():
    arm = ArmModel.preset("paper_sec7_1")
    q = _random_q(arm, 30, 7)
    job = kdl_job(arm, forward_kinematics(arm, q[:1]), 1e-5, 1, q[:1])
    job["fk_check_q"] = q.tolist()
    ans = run_worker(job, timeout_s=60)
    T_kdl = np.asarray(ans["fk"])  # (30, 3, 4)
    assert np.abs(T_kdl - forward_kinematics(arm, q)[:, :3, :]).max() < 1e-12


@needs_kdl
def test_kdl_solutions_verified_by_our_fk():
    arm = ArmModel.preset("iiwa14")
    rng = np.random.default_rng(8)
    q_true = arm.mid_rad + rng.uniform(-0.5, 0.5, size=(10, 7))
    T = forward_kinematics(arm, q_true)
    eps = 1e-5
    res = solve_kdl(arm, T, eps=eps, max_iter=100)
    assert res.ok.sum() >= 5  # KDL is deterministic; near-seed targets are its easy case
    pos, ang = pose_error(T[res.ok], forward_kinematics(arm, res.q[res.ok]))
    assert pos.max() <= 2 * eps and ang.max() <= 2 * eps
    assert all(arm.within_limits(q, tol_rad=1e-12) for q in res.q[res.ok])
    assert res.seconds_total > 0


# Benchmark verdicts ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def bench():
    spec = importlib.util.spec_from_file_location("bench_solvers", REPO / "benchmarks" / "bench_solvers.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_benchmark_evaluate_counts_what_our_fk_sees(bench):
    arm = ArmModel.preset("iiwa14")
    q_true = _random_q(arm, 8, 9)
    T = forward_kinematics(arm, q_true)
    q = q_true.copy()
    q[1, 0] += 1e-7      # a pose error ~1e-7: passes 1e-5, fails 1e-9
    q[2] = np.nan        # no answer
    # Pose 3: an exact answer to a target that needs joint 2 beyond its limit.
    q_out = q_true[3].copy()
    q_out[1] = arm.upper_rad[1] + 0.1
    T[3] = forward_kinematics(arm, q_out)
    q[3] = q_out
    ok = np.ones(8, dtype=bool)
    ok[2] = False
    row = bench.evaluate(arm, T, PeerResult("fake", q, ok, 0.004))
    assert row["claimed_ok_pct"] == pytest.approx(100 * 7 / 8)
    assert row["success_pct@1e-05"] == pytest.approx(100 * 6 / 8)  # all but 2 (no q) and 3 (limits)
    assert row["success_pct@1e-09"] == pytest.approx(100 * 5 / 8)  # and not 1
    assert row["limit_violations"] == 1
    assert row["max_limit_excess_rad"] == pytest.approx(0.1)
    assert row["ms_per_pose"] == pytest.approx(0.5)


def test_benchmark_runs_dls_and_reports(bench):
    report = bench.run_benchmark(n=6, seed=1, solvers=["dls"])
    assert set(report["sets"]) == {"iiwa14_reachable", "paper_sec7_4"}
    row = report["sets"]["iiwa14_reachable"]["dls"]
    assert row["n"] == 6 and 0.0 <= row["success_pct@1e-09"] <= row["claimed_ok_pct"] + 1e-9
    text = bench.format_report(report)
    assert "iiwa14_reachable" in text and "dls" in text
    with pytest.raises(ValueError, match="unknown solver"):
        bench.run_benchmark(n=6, solvers=["nope"])


def test_benchmark_rounds_keep_each_solvers_fastest_run(bench, monkeypatch):
    calls = []

    def fake(arm, Ts):  # the second round is the fast one
        calls.append(len(Ts))
        seconds = 2.0 if len(calls) == 1 else 1.0
        return bench.PeerResult("fake", np.full((len(Ts), 7), np.nan), np.zeros(len(Ts), bool), seconds)

    monkeypatch.setattr(bench, "make_solvers", lambda *a, **k: {"dls": fake})
    report = bench.run_benchmark(n=4, seed=0, solvers=["dls"], rounds=2)
    assert len(calls) == 4  # 2 rounds x 2 target sets
    assert report["config"]["rounds"] == 2
    assert report["sets"]["iiwa14_reachable"]["dls"]["seconds_total"] == 1.0
    with pytest.raises(ValueError, match="rounds"):
        bench.run_benchmark(n=4, solvers=["dls"], rounds=0)


def test_benchmark_skips_unavailable_peer(bench, monkeypatch):
    monkeypatch.setitem(sys.modules, "pytracik", None)
    report = bench.run_benchmark(n=4, seed=0, solvers=["tracik_1e-5"])
    assert "pip install pytracik" in report["sets"]["iiwa14_reachable"]["tracik_1e-5"]["skipped"]


def test_benchmark_cli_writes_json(bench, tmp_path, capsys):
    import json

    out = tmp_path / "bench.json"
    assert bench.main(["--n", "4", "--solvers", "dls", "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["config"]["n"] == 4 and "dls" in data["sets"]["paper_sec7_4"]
    assert "iiwa14_reachable" in capsys.readouterr().out


# EAIK ----------------------------------------------------------------------------------------------
def test_eaik_fixed_q3_solves_poses_of_its_plane():
    """EAIK with joint 3 fixed at 0 solves, by our own FK and limits, poses made with q3 = 0."""
    pytest.importorskip("eaik")
    from armangle_ik_ros.peers import solve_eaik

    arm = ArmModel.preset("iiwa14")
    q = _random_q(arm, 30, 11)
    q[:, 2] = 0.0
    T = forward_kinematics(arm, q)
    res = solve_eaik(arm, T, q3_rad=0.0)
    assert res.ok.mean() >= 0.9
    pos, ang = pose_error(T[res.ok], forward_kinematics(arm, res.q[res.ok]))
    assert pos.max() < 1e-9 and ang.max() < 1e-9
    assert np.all(np.abs(res.q[res.ok, 2]) < 1e-12)
    assert arm.within_limits(res.q[res.ok])
