"""The demo's summary and recording helpers, the plots, and the reproduce command's pieces (quick: no peers)."""
import argparse
import math

import numpy as np
import pytest

from armangle_ik_ros.kinematics import ArmModel, forward_kinematics, joints_at, solve_path
from armangle_ik_ros.paper_targets import eq54_circle, sec7_1_pose

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def iiwa():
    return ArmModel.preset("iiwa14")


@pytest.fixture(scope="module")
def short_path(iiwa):
    """The first 100 points of the 1000-point eq. 54 circle, 0.01 s apart (the demo's spacing)."""
    Ts = eq54_circle(1000)[:100]
    path = solve_path(iiwa, Ts, dt_s=0.01, keep_domains=True)
    assert path.ok, path.message
    return Ts, path


def _is_png(path):
    data = path.read_bytes()
    return data[:8] == PNG_MAGIC and len(data) > 2000


# Summary ---------------------------------------------------------------------------------------------------
def test_summary_of_short_eq54_path_has_no_configuration_change(iiwa, short_path):
    from armangle_ik_ros.demo import summarize

    Ts, path = short_path
    s = summarize(iiwa, Ts, path.q_rad, 0.01, float(path.solve_time_s.sum()))
    assert s.points == 100 and s.points_streamed == 100
    assert s.config_changes == 0
    assert s.pos_err_planned_max_m < 1e-12 and s.ang_err_planned_max_rad < 1e-12
    assert 0.0 < s.max_step_ratio <= 1.0
    assert math.isclose(s.max_joint_step_rad, path.max_joint_step_rad, rel_tol=0, abs_tol=1e-15)
    assert s.faults == [] and s.ok
    text = "\n".join(s.lines())
    assert "configuration changes  0" in text and "none (must be none)" in text


def test_summary_counts_a_configuration_flip_and_faults(iiwa, short_path):
    from armangle_ik_ros.demo import summarize

    Ts, path = short_path
    q = path.q_rad.copy()
    q[50, 1] = -q[50, 1]                       # theta2 changes sign at one point: lambda2 flips there and back
    s = summarize(iiwa, Ts, q, 0.01, 0.0)
    assert s.config_changes == 2 and not s.ok
    assert s.pos_err_planned_max_m > 1e-3      # the flipped point no longer reaches its pose
    s = summarize(iiwa, Ts, path.q_rad, 0.01, 0.0, faults=["joint 3: overcurrent"])
    assert not s.ok and "overcurrent" in "\n".join(s.lines())
    s = summarize(iiwa, Ts, path.q_rad, 0.01, 0.0, points_streamed=42)
    assert not s.ok


def test_measured_when_due_interpolates_at_the_next_command(iiwa):
    from armangle_ik_ros.demo import Recording, measured_when_due

    t_cmd = np.array([0.0, 0.01, 0.02, 0.03])
    t_js = np.linspace(-0.1, 0.2, 31)
    q_js = np.outer(t_js, np.arange(1, 8))      # joint j moves at (j + 1) rad/s: linear, so interpolation is exact
    rec = Recording(Ts=np.tile(np.eye(4), (4, 1, 1)), dt_s=0.01, q_start_rad=np.zeros(7), t_cmd_s=t_cmd,
                    q_cmd_rad=np.zeros((4, 7)), t_js_s=t_js, q_js_rad=q_js, q_planned_rad=None, solver={},
                    bridge_stats={}, bridge_state="ENABLED", bridge_faults=[], elapsed_s=0.0)
    due = np.array([0.01, 0.02, 0.03, 0.04])
    np.testing.assert_allclose(measured_when_due(rec), np.outer(due, np.arange(1, 8)), atol=1e-12)


# Plots -----------------------------------------------------------------------------------------------------
def test_plot_domain_writes_png_and_rejects_unreachable(tmp_path):
    from armangle_ik_ros.cli.plots import plot_domain

    arm = ArmModel.preset("paper_sec7_1")
    out = plot_domain(arm, sec7_1_pose(), (1, 1, 1), tmp_path / "sub" / "domain.png")
    assert _is_png(out)
    far = np.eye(4)
    far[:3, 3] = (3.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        plot_domain(arm, far, (1, 1, 1), tmp_path / "far.png")
    assert not (tmp_path / "far.png").exists()


def test_path_figures_write_pngs(tmp_path, iiwa, short_path):
    from armangle_ik_ros.cli import plots
    from armangle_ik_ros.kinematics import feasible_arm_angles, pose_error

    Ts, path = short_path
    pos, ang = pose_error(Ts, forward_kinematics(iiwa, path.q_rad))
    pos = pos.copy()
    pos[0] = 0.0                                       # exact zeros happen; the log axis has a floor for them
    t = np.arange(len(Ts)) * 0.01
    domains = [feasible_arm_angles(iiwa, T, path.config) for T in Ts]
    outs = [
        plots.plot_path_errors(pos, ang, tmp_path / "err.png", pos + 1e-3, ang + 1e-3),
        plots.plot_joints_vs_limits(iiwa, t, path.q_rad, tmp_path / "joints.png", t + 0.005, path.q_rad),
        plots.plot_psi_over_domain(domains, path.psi_rad, tmp_path / "psi.png", windowed_domains=path.domains),
        plots.plot_tracking_3d(Ts[:, :3, 3], forward_kinematics(iiwa, path.q_rad)[:, :3, 3], tmp_path / "3d.png",
                               arm=iiwa, q_key_rad=path.q_rad[::50]),
        plots.plot_error_boxes({"a": (pos, ang), "b": (np.r_[pos[:-5], [np.inf] * 5], ang * 10)},
                               tmp_path / "box.png"),
    ]
    assert all(_is_png(p) for p in outs)


def test_domain_image_marks_exactly_the_intervals():
    from armangle_ik_ros.cli.plots import domain_image

    img, grid = domain_image([[(-0.5, 0.5)], [], [(-math.pi, math.pi)]], psi_rows=181)
    np.testing.assert_array_equal(img[:, 0], np.abs(grid) <= 0.5)
    assert not img[:, 1].any() and img[:, 2].all()


# Reproduce pieces ------------------------------------------------------------------------------------------
def test_reproduce_subcommand_registers_its_options():
    from armangle_ik_ros.cli.reproduce import add_reproduce_subcommand, cmd_reproduce

    parser = argparse.ArgumentParser()
    add_reproduce_subcommand(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["reproduce", "--out", "x", "--n", "10", "--seed", "3", "--skip-peers"])
    assert (str(args.out), args.n, args.seed, args.skip_peers, args.func) == ("x", 10, 3, True, cmd_reproduce)


def test_arm_angle_of_inverts_joints_at():
    from armangle_ik_ros.cli.reproduce import arm_angle_of

    arm = ArmModel.preset("paper_sec7_1")
    T = sec7_1_pose()
    for cfg in ((1, 1, 1), (-1, 1, -1)):
        for psi in (-2.9, -0.7, 0.0, 0.4, 3.0):
            assert arm_angle_of(arm, joints_at(arm, T, psi, cfg)) == pytest.approx(psi, abs=1e-9)


def test_run_peer_reports_missing_and_failing_peers():
    from armangle_ik_ros.cli.reproduce import run_peer
    from armangle_ik_ros.peers import PeerUnavailable

    def missing():
        raise PeerUnavailable("pip install something")

    def broken():
        raise RuntimeError("worker died")

    assert run_peer("x", missing, False).why.startswith("not installed")
    assert run_peer("x", broken, False).why.startswith("failed")
    assert run_peer("x", broken, True).why.startswith("skipped")
    assert run_peer("x", lambda: 42, False).result == 42


def test_eq54_finding_counts_agree_with_what_we_solve(iiwa):
    from armangle_ik_ros.cli.reproduce import eq54_orientation_finding

    rows = [line for line in eq54_orientation_finding(iiwa) if line.startswith("| R")]
    assert len(rows) == 2
    for row in rows:
        cells = [c.strip() for c in row.strip("|").split("|")]
        beyond, solved = int(cells[2]), int(cells[3].split("/")[0])
        assert beyond + solved == 1000            # theta4 alone decides: every other point is solved
    assert int(rows[0].split("|")[3]) == 0        # the default orientation needs no theta4 beyond its limit


def test_eq55_finding_on_a_coarser_circle():
    """The Sec. 7.3 finding on the same circle with 200 points 0.05 s apart: carried in (-1, +-1, 1) only,
    on the knife edge (joints 1 and 7 on +-180 deg at the end), and proven impossible with 0.05 deg margin."""
    from armangle_ik_ros.cli.reproduce import eq55_continuity_finding
    from armangle_ik_ros.kinematics import solve_path
    from armangle_ik_ros.paper_targets import eq55_circle

    arm = ArmModel.preset("humanoid_sec7_3")
    Ts = eq55_circle(200)
    path = solve_path(arm, Ts, dt_s=0.05)
    lines, notes = eq55_continuity_finding(arm, Ts, path, dt_s=0.05)
    rows = {line.split("|")[1].strip(): line for line in lines if line.startswith("| (")}
    assert len(rows) == 8
    for cfg, row in rows.items():
        table7, tighter = (c.strip() for c in row.strip("|").split("|")[1:3])
        assert table7.startswith("carried") == (cfg in ("(-1, 1, 1)", "(-1, -1, 1)")), row
        assert tighter.startswith("none") and "(proven)" in tighter, row
    (ok, text), = notes.values()
    assert not ok and "proven impossible" in text


def test_section_7_1_without_peers(tmp_path):
    from armangle_ik_ros.cli.reproduce import section_7_1

    sec = section_7_1(tmp_path, seed=0, skip_peers=True)
    assert sec.checks["7.1 two disjoint intervals"][0]
    assert all(_is_png(p) for p in sec.figures)
    assert any("withheld in our copy" in line for line in sec.lines)
    assert any("skipped (--skip-peers)" in line for line in sec.lines)


# The whole chain, briefly: node + simulated controller on the virtual bus (ROS, via conftest's isolation) ---
def test_demo_records_a_short_path_through_the_node(iiwa, tmp_path):
    pytest.importorskip("rclpy")
    from armangle_ik_ros.demo import _Progress, measured_when_due, run_on_node, summarize

    Ts = eq54_circle(1000)[:40]
    from armangle_ik_ros.can_bridge.protocol import RAD_PER_MDEG
    from armangle_ik_ros.demo import demo_moves, write_motion_figure

    moves = demo_moves(iiwa)
    rec = run_on_node("iiwa14", Ts, 100.0, _Progress(), timeout_s=15.0, settle_s=0.3,
                      channel="armangle_test_demo", moves=moves)
    # The bus listener saw every cycle: within the reflex's limits (v, a + 1 count) on the circle and the moves.
    w = rec.wire
    assert w is not None and len(w.t_sp_s) > 200 and np.all(np.diff(w.t_sp_s) > 0)
    for seg in (w.window(-1.0, rec.t_moves_s), w.window(rec.t_moves_s, np.inf)):
        rv, ra = seg.ratios(rec.limits[0], rec.limits[1], RAD_PER_MDEG)
        assert 0.3 < rv <= 1.0 and 0.3 < ra <= 1.0, (rv, ra)
    fe = w.following_error_rad()
    assert np.nanmax(np.abs(fe)) > 1e-4                         # the servo lags ...
    assert np.nanmax(np.abs(fe[-20:])) < 1e-3                   # ... and settles at the end
    png = write_motion_figure(rec, tmp_path)
    assert png is not None and png.stat().st_size > 10_000
    assert len(rec.t_cmd_s) == 40 and rec.q_planned_rad.shape == (40, 7)
    np.testing.assert_allclose(rec.q_cmd_rad, rec.q_planned_rad, atol=1e-12)
    settled = rec.q_js_rad[rec.t_js_s < rec.t_moves_s][-1]          # before the pose-to-pose moves
    s = summarize(iiwa, Ts, rec.q_planned_rad, 0.01, 0.0, measured_when_due(rec), settled,
                  rec.bridge_faults, len(rec.t_cmd_s))
    assert s.ok, s.lines()
    assert s.pos_err_settled_m < 1e-3           # the simulated joints end up at the last point
