"""`armangle-ik reproduce`: the paper's Section 7 results next to ours and the peers', in out/reproduce/report.md.

    armangle-ik reproduce [--out out/reproduce] [--n 1000] [--seed 0] [--skip-peers]

7.1  feasible psi domain of the eq. 52-53 pose (Table 5 limits), per joint and combined; Figure 12 picture;
     peers: where their solutions from random seeds fall in our domain.
7.2  eq. 54 circle on iiwa14 / 7.3 eq. 55 circle on humanoid_sec7_3: Figure 14 error statistics, joint
     continuity, configuration changes. Also the eq. 54 orientation reading (Rz vs literal roll), and for
     eq. 55 which configurations carry the circle continuously, with Table 7's limits and with a margin.
7.4  eq. 57 sphere points on paper_sec7_1: Table 10 success rates at 1e-9, Table 9 time ratios, Figure 20 box
     plots, and the reason for every point we report unsolvable (with how many of those a peer solved).
Every q is judged by OUR forward kinematics and limits, whoever computed it. Peers that are not installed
are reported as such; nothing here needs ROS.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

# The paper's numbers (quoted, not computed).
PAPER_TABLE9_S = {"proposed": 0.6133, "DLS": 9.7638, "NR": 2.1101, "CMA-ES": 13.3896}
PAPER_TABLE10_PCT = {"proposed": (91.0, 99.0), "DLS": (83.5, 84.6), "NR": (88.1, 95.1), "CMA-ES": (81.5, 81.0)}
PAPER_FIG14_POS_M = (1e-17, 1e-15)
PAPER_FIG14_ANG_RAD = (1e-16, 1e-14)
SUCCESS_TOL = 1e-9            # Table 10 threshold, m and rad
LOOSE_TOL = 1e-5              # "a peer solved it" for the completeness cross-check (generous on purpose)
# pytracik stores limits as float32 and lands up to ~6e-8 rad outside the double limits.
LIMIT_TOL_RAD = 2e-7
PATH_DT_S = 0.01              # circles streamed at 100 Hz (1000 points in 10 s)
SEC7_1_SEEDS = 200            # random seeds per peer for the Section 7.1 domain cross-check
SEC7_1_CONFIG = (1, 1, 1)


def add_reproduce_subcommand(subparsers) -> None:
    """Register `reproduce` on an argparse subparsers object; func(args) -> exit code."""
    p = subparsers.add_parser("reproduce", help="reproduce the paper's Section 7 results (report.md + PNGs)",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=Path("out/reproduce"), help="output folder (default out/reproduce)")
    p.add_argument("--n", type=int, default=1000, help="sphere points of Section 7.4 (default 1000, the paper's)")
    p.add_argument("--seed", type=int, default=0, help="random seed of the sphere points and peer seeds, >= 0")
    p.add_argument("--skip-peers", action="store_true", help="do not run TRAC-IK, KDL and DLS")
    p.set_defaults(func=cmd_reproduce)


# Helpers ------------------------------------------------------------------------------------------------
def _log(msg: str) -> None:
    print(f"[reproduce] {msg}", file=sys.stderr, flush=True)


def _table(headers, rows) -> list[str]:
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---" for _ in headers) + "|"]
    out += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return out


def _deg_intervals(intervals) -> str:
    if not intervals:
        return "empty"
    return " U ".join(f"[{math.degrees(lo):.2f}, {math.degrees(hi):.2f}]" for lo, hi in intervals)


def _e(x) -> str:
    return "-" if x is None or not np.isfinite(x) else f"{x:.2e}"


@dataclass
class Verdict:
    """Our judgement of joint vectors q (N, 7) for poses Ts: FK errors (inf where q is missing), limits."""

    pos_m: np.ndarray
    ang_rad: np.ndarray
    in_limits: np.ndarray

    def success(self, tol: float) -> np.ndarray:
        return self.in_limits & (self.pos_m <= tol) & (self.ang_rad <= tol)

    def pos_success(self, tol: float) -> np.ndarray:
        return self.in_limits & (self.pos_m < tol)

    def ang_success(self, tol: float) -> np.ndarray:
        return self.in_limits & (self.ang_rad < tol)


def judge(arm, Ts, q, limit_tol_rad: float = LIMIT_TOL_RAD) -> Verdict:
    from ..kinematics import forward_kinematics, pose_error

    q = np.asarray(q, dtype=float).reshape(-1, 7)
    n = len(q)
    finite = np.all(np.isfinite(q), axis=1)
    pos, ang = np.full(n, np.inf), np.full(n, np.inf)
    if finite.any():
        pos[finite], ang[finite] = pose_error(np.asarray(Ts)[finite], forward_kinematics(arm, q[finite]))
    inside = np.zeros(n, dtype=bool)
    inside[finite] = np.all((q[finite] >= arm.lower_rad - limit_tol_rad) &
                            (q[finite] <= arm.upper_rad + limit_tol_rad), axis=1)
    return Verdict(pos, ang, inside)


@dataclass
class PeerRun:
    name: str
    result: object = None        # PeerResult
    why: str = ""                # when result is None: "not installed: ..." / "failed: ..." / "skipped"


def run_peer(name: str, fn, skip: bool) -> PeerRun:
    """Run one peer; never raises (a missing library or a crashing worker becomes a note in the report)."""
    from ..peers import PeerUnavailable

    if skip:
        return PeerRun(name, None, "skipped (--skip-peers)")
    try:
        return PeerRun(name, fn())
    except PeerUnavailable as exc:
        return PeerRun(name, None, f"not installed ({exc})")
    except Exception as exc:  # noqa: BLE001 - the report says what went wrong instead of crashing
        return PeerRun(name, None, f"failed ({type(exc).__name__}: {exc})")


def _peer_solvers():
    """Peers with the paper's Table 8 settings where they apply (1000 iterations, eps 1e-9, DLS lambda^2 0.1)."""
    from ..peers import solve_dls, solve_kdl, solve_tracik

    return {
        "TRAC-IK": lambda arm, Ts, seed=None: solve_tracik(arm, Ts, eps=SUCCESS_TOL, timeout_s=0.005, seed=seed),
        "KDL NR_JL": lambda arm, Ts, seed=None: solve_kdl(arm, Ts, eps=SUCCESS_TOL, max_iter=1000, seed=seed),
        "DLS": lambda arm, Ts, seed=None: solve_dls(arm, Ts, damping_sq=0.1, max_iter=1000, eps=SUCCESS_TOL,
                                                    seed=seed),
    }


def arm_angle_of(arm, q_rad) -> float:
    """The arm angle psi (rad) of joints q (7,): the elbow's rotation about the shoulder-wrist axis from the
    reference plane (theta3 = 0) of the same pose and configuration. NaN with a stretched elbow."""
    from ..kinematics import config_of, forward_kinematics, joints_at
    from ..kinematics.fk import joint_frames

    q = np.asarray(q_rad, dtype=float)
    frames = joint_frames(arm, q)
    s, e, w = frames[1, :3, 3], frames[3, :3, 3], frames[5, :3, 3]
    u = (w - s) / np.linalg.norm(w - s)
    e0 = joint_frames(arm, joints_at(arm, forward_kinematics(arm, q), 0.0, config_of(q)))[3, :3, 3]
    a = (e0 - s) - np.dot(e0 - s, u) * u
    b = (e - s) - np.dot(e - s, u) * u
    if min(np.linalg.norm(a), np.linalg.norm(b)) < 1e-9:
        return float("nan")
    return float(np.arctan2(np.dot(u, np.cross(a, b)), np.dot(a, b)))


@dataclass
class Section:
    title: str
    lines: list = field(default_factory=list)
    checks: dict = field(default_factory=dict)     # name -> (passed, text); invariants, a FAIL exits 1
    notes: dict = field(default_factory=dict)      # name -> (agrees, text); paper vs ours, reported only
    figures: list = field(default_factory=list)
    detail: list = field(default_factory=list)     # long lists: report.md only, not the terminal


# 7.1 ----------------------------------------------------------------------------------------------------
def section_7_1(out: Path, seed: int, skip_peers: bool) -> Section:
    from ..kinematics import ALL_CONFIGS, ArmModel, config_of, feasible_arm_angles
    from ..kinematics.intervals import contains
    from ..paper_targets import sec7_1_pose
    from .plots import plot_domain

    sec = Section("7.1 Feasible arm-angle domain of the eq. 52-53 pose (Table 5, Figure 12)")
    arm = ArmModel.preset("paper_sec7_1")
    T = sec7_1_pose()
    dom = feasible_arm_angles(arm, T, SEC7_1_CONFIG)
    rows = []
    for j in range(7):
        lim = f"[{math.degrees(arm.lower_rad[j]):.0f}, {math.degrees(arm.upper_rad[j]):.0f}]"
        rows.append((f"theta{j + 1} in {lim} deg", "withheld in our copy", _deg_intervals(dom.per_joint[j]),
                     dom.kinds[j]))
    rows.append(("combined", "two disjoint intervals (values withheld in our copy)",
                 f"{_deg_intervals(dom.intervals)} ({len(dom.intervals)} intervals)", ""))
    sec.lines.append(f"Arm `paper_sec7_1`, pose eq. 52-53 (rotation projected onto SO(3)), configuration "
                     f"(lambda2, lambda4, lambda6) = {SEC7_1_CONFIG}; psi in degrees.")
    sec.lines.append("")
    sec.lines += _table(("joint (Table 5 limits)", "paper", "ours", "type"), rows)
    sec.checks["7.1 two disjoint intervals"] = (len(dom.intervals) == 2,
                                                f"{len(dom.intervals)} interval(s) for {SEC7_1_CONFIG}")
    others = []
    for cfg in ALL_CONFIGS:
        cfg = tuple(int(c) for c in cfg)
        d = feasible_arm_angles(arm, T, cfg)
        others.append((str(cfg), _deg_intervals(d.intervals), f"{math.degrees(d.measure_rad):.2f}"))
    sec.lines += ["", "All eight configurations (the paper discusses one):", ""]
    sec.lines += _table(("configuration", "feasible psi (deg)", "measure (deg)"), others)
    fig = plot_domain(arm, T, SEC7_1_CONFIG, out / "fig12_domain_sec7_1.png",
                      title=f"Sec. 7.1 pose, paper_sec7_1 arm, configuration {SEC7_1_CONFIG} (paper Figure 12)")
    sec.figures.append(fig)

    # Peers: numerical solvers give one point per seed; where do their solutions fall in our domain?
    rng = np.random.default_rng(seed)
    seeds = rng.uniform(arm.lower_rad, arm.upper_rad, size=(SEC7_1_SEEDS, 7))
    Ts = np.repeat(T[None], SEC7_1_SEEDS, axis=0)
    prow = []
    outside_total = 0
    for name, fn in _peer_solvers().items():
        run = run_peer(name, lambda fn=fn: fn(arm, Ts, seed=seeds), skip_peers)
        if run.result is None:
            prow.append((name, run.why, "", "", ""))
            continue
        good = judge(arm, Ts, run.result.q).success(SUCCESS_TOL)
        counts, outside, cfgs = {}, 0, set()
        for q in run.result.q[good]:
            cfg = config_of(q)
            cfgs.add(cfg)
            psi = arm_angle_of(arm, q)
            d = feasible_arm_angles(arm, T, cfg)
            hit = next((i for i, iv in enumerate(d.intervals) if contains([iv], psi, 1e-7)), None)
            if hit is None:
                outside += 1
            elif cfg == SEC7_1_CONFIG:
                counts[hit] = counts.get(hit, 0) + 1
        outside_total += outside
        per_iv = ", ".join(f"interval {i + 1}: {counts.get(i, 0)}" for i in range(len(dom.intervals)))
        prow.append((name, f"{int(good.sum())} / {SEC7_1_SEEDS}", ", ".join(str(c) for c in sorted(cfgs)) or "-",
                     per_iv, str(outside)))
    sec.lines += ["", f"Peers from {SEC7_1_SEEDS} uniform random seeds within the limits (seed {seed}): solutions "
                      f"verified at {SUCCESS_TOL:g}, their configuration, and the interval of OUR domain that their "
                      "arm angle falls in. A solution outside our domain would contradict it.", ""]
    sec.lines += _table(("peer", "solved", "configurations found", f"hits in {SEC7_1_CONFIG}", "outside our domain"),
                        prow)
    sec.checks["7.1 peer solutions inside our domain"] = (outside_total == 0,
                                                          f"{outside_total} peer solution(s) outside")
    return sec


# 7.2 / 7.3 ----------------------------------------------------------------------------------------------
def _path_stats(arm, Ts, q) -> dict:
    from ..kinematics import config_of

    v = judge(arm, Ts, q)
    good = v.success(SUCCESS_TOL)
    qg = np.asarray(q)[good]
    steps = np.abs(np.diff(qg, axis=0)) if len(qg) > 1 else np.zeros((0, 7))
    cfg = config_of(qg) if len(qg) else np.zeros((0, 3))
    pos, ang = v.pos_m[good], v.ang_rad[good]
    return {"solved": int(good.sum()), "n": len(Ts),
            "pos": (pos.min(), np.median(pos), pos.max()) if pos.size else (np.nan,) * 3,
            "ang": (ang.min(), np.median(ang), ang.max()) if ang.size else (np.nan,) * 3,
            "max_step_deg": math.degrees(steps.max()) if steps.size else float("nan"),
            "changes": int(np.sum(np.any(cfg[1:] != cfg[:-1], axis=1))) if len(cfg) > 1 else 0,
            "verdict": v}


def _tracik_sequential(arm, Ts):
    """TRAC-IK along the path, each point seeded with the previous solution (how a user would track a path)."""
    from ..peers import PeerResult, solve_tracik

    q = np.full((len(Ts), 7), np.nan)
    ok = np.zeros(len(Ts), dtype=bool)
    seed = None
    seconds = 0.0
    for i in range(len(Ts)):
        r = solve_tracik(arm, Ts[i:i + 1], eps=SUCCESS_TOL, timeout_s=0.005, seed=seed)
        seconds += r.seconds_total
        q[i], ok[i] = r.q[0], r.ok[0]
        if r.ok[0]:
            seed = r.q[0]
    return PeerResult("TRAC-IK (warm start)", q, ok, seconds)


def section_circle(key: str, out: Path, skip_peers: bool) -> Section:
    from ..kinematics import ArmModel, config_of, feasible_arm_angles, forward_kinematics, solve, solve_path
    from ..paper_targets import eq54_circle, eq55_circle
    from .plots import plot_path_errors, plot_psi_over_domain, plot_tracking_3d

    if key == "7.2":
        arm, Ts, what = ArmModel.preset("iiwa14"), eq54_circle(), "eq. 54 circle on iiwa14 (orientation Rz(-pi/2))"
    else:
        arm, Ts, what = ArmModel.preset("humanoid_sec7_3"), eq55_circle(), "eq. 55 circle on humanoid_sec7_3"
    sec = Section(f"{key} Cartesian trajectory tracking: {what} (Figure 14)")
    t0 = time.perf_counter()
    path = solve_path(arm, Ts, dt_s=PATH_DT_S, keep_domains=True)
    wall_s = time.perf_counter() - t0
    continuous = path.ok
    sec.notes[f"{key} whole circle tracked continuously within the limits"] = (
        continuous, path.message if not continuous else f"{len(Ts)} points in configuration {path.config}")
    if not continuous:
        sec.lines += _continuity_failure(arm, path) + [""]
        # Figure 14 is about accuracy: solve point by point (each from the previous solution, any
        # configuration, no velocity window) so that the error statistics still cover the whole circle.
        t0 = time.perf_counter()
        q_prev, qs, psis = None, [], []
        for T in Ts:
            r = solve(arm, T, q_prev=q_prev)
            qs.append(r.q if r.ok else np.full(7, np.nan))
            psis.append(r.psi if r.ok else np.nan)
            q_prev = r.q if r.ok else q_prev
        wall_s = time.perf_counter() - t0
        q_ours, psi_ours = np.array(qs), np.array(psis)
    else:
        q_ours, psi_ours = path.q_rad, path.psi_rad
    ours = _path_stats(arm, Ts, q_ours)
    rows = [("paper (proposed)", "1000 / 1000", f"{PAPER_FIG14_POS_M[0]:.0e} .. {PAPER_FIG14_POS_M[1]:.0e}",
             f"{PAPER_FIG14_ANG_RAD[0]:.0e} .. {PAPER_FIG14_ANG_RAD[1]:.0e}", "-", "-", "-"),
            ("ours" if continuous else "ours, point by point (the path solve stopped)",
             f"{ours['solved']} / {ours['n']}", " / ".join(_e(x) for x in ours["pos"]),
             " / ".join(_e(x) for x in ours["ang"]),
             f"{ours['max_step_deg']:.4f}"
             + (f" ({100 * path.max_step_ratio:.1f} % of v_max dt)" if continuous else ""),
             str(ours["changes"]), f"{1e3 * wall_s / len(Ts):.3f}")]
    errors = {"ours": (ours["verdict"].pos_m, ours["verdict"].ang_rad)}
    solvers = _peer_solvers()
    peers = [run_peer("TRAC-IK (warm start)", lambda: _tracik_sequential(arm, Ts), skip_peers),
             run_peer("KDL NR_JL (mid-limit seeds)", lambda: solvers["KDL NR_JL"](arm, Ts), skip_peers),
             run_peer("DLS (mid-limit seeds)", lambda: solvers["DLS"](arm, Ts), skip_peers)]
    for run in peers:
        if run.result is None:
            rows.append((run.name, run.why, "", "", "", "", ""))
            continue
        st = _path_stats(arm, Ts, run.result.q)
        rows.append((run.name, f"{st['solved']} / {st['n']}", " / ".join(_e(x) for x in st["pos"]),
                     " / ".join(_e(x) for x in st["ang"]), f"{st['max_step_deg']:.4f}", str(st["changes"]),
                     f"{1e3 * run.result.seconds_total / len(Ts):.3f}"))
    sec.lines.append(f"{len(Ts)} points, {PATH_DT_S:g} s apart (velocity windows v_max dt on every step), "
                     f"configuration {path.config if continuous else config_of(q_ours[0])}. Errors of the points "
                     f"solved at {SUCCESS_TOL:g} (min / median / max); joint step between consecutive solved points.")
    sec.lines.append("")
    sec.lines += _table(("solver", f"solved @{SUCCESS_TOL:g}", "pos err m", "orient err rad", "max joint step deg",
                         "config changes", "ms / point"), rows)
    pmax, amax = ours["pos"][2], ours["ang"][2]
    if continuous:
        sec.checks[f"{key} configuration changes 0"] = (ours["changes"] == 0 and path.config_changes == 0,
                                                        f"{ours['changes']} change(s)")
        sec.checks[f"{key} step within v_max dt"] = (path.max_step_ratio <= 1.0, f"{path.max_step_ratio:.3f}")
    sec.notes[f"{key} errors within Figure 14 upper bounds"] = (
        pmax <= PAPER_FIG14_POS_M[1] and amax <= PAPER_FIG14_ANG_RAD[1], f"max {pmax:.2e} m, {amax:.2e} rad")
    tag = key.replace(".", "_")
    pos, ang = errors["ours"]
    sec.figures.append(plot_path_errors(pos, ang, out / f"fig14_errors_{tag}.png",
                                        title=f"Sec. {key}: {what}, our error along the path (paper Figure 14)"))
    shown_cfg = path.config if continuous else config_of(q_ours[0])
    limit_domains = [feasible_arm_angles(arm, T, shown_cfg) for T in Ts]
    sec.figures.append(plot_psi_over_domain(
        limit_domains, psi_ours, out / f"psi_domain_{tag}.png", windowed_domains=path.domains if continuous else None,
        title=f"Sec. {key}: chosen arm angle over the feasible domain of configuration {shown_cfg}"))
    solved = np.all(np.isfinite(q_ours), axis=1)
    key_idx = np.nonzero(solved)[0][np.linspace(0, int(solved.sum()) - 1, 5).astype(int)]
    sec.figures.append(plot_tracking_3d(Ts[:, :3, 3], forward_kinematics(arm, q_ours[solved])[:, :3, 3],
                                        out / f"fig13_tracking_{tag}.png", arm=arm, q_key_rad=q_ours[key_idx],
                                        title=f"Sec. {key}: reference and tracked end-effector (paper Figure 13)"))
    if key == "7.2":
        sec.lines += [""] + eq54_orientation_finding(arm)
    else:
        lines, notes = eq55_continuity_finding(arm, Ts, path)
        sec.lines += [""] + lines
        sec.notes.update(notes)
    return sec


EQ55_MARGIN_DEG = 0.05     # the limit margin of the knife-edge check


def eq55_continuity_finding(arm, Ts, path, dt_s: float = PATH_DT_S) -> tuple[list[str], dict]:
    """Sec. 7.3: which configurations carry the eq. 55 circle continuously with Table 7's limits, and whether
    any does with the limits EQ55_MARGIN_DEG tighter (each "no" is proven by solve_path's
    over-approximation, or said to be unproven)."""
    from ..kinematics import ALL_CONFIGS, solve_path

    rows, carried = [], []
    margin = math.radians(EQ55_MARGIN_DEG)
    tight = arm.with_limits(arm.lower_rad + margin, arm.upper_rad - margin)
    tight_path = solve_path(tight, Ts, dt_s=dt_s)
    tight_of = {a.config: a for a in tight_path.attempts}
    for cfg in ALL_CONFIGS:
        cfg = tuple(int(c) for c in cfg)
        r = path if path.ok and path.config == cfg else solve_path(arm, Ts, dt_s=dt_s, config=cfg)
        if r.ok:
            carried.append((cfg, r))
            here = (f"carried: largest step {100 * r.max_step_ratio:.1f} % of v_max dt; last point psi = "
                    f"{math.degrees(r.psi_rad[-1]):.4f} deg, joint 1 = {math.degrees(r.q_rad[-1, 0]):.4f} deg, "
                    f"joint 7 = {math.degrees(r.q_rad[-1, 6]):.4f} deg")
        else:
            att = r.attempts[-1]
            here = (f"none: stops at point {r.failed_index} ("
                    f"{'proven' if r.proven_infeasible else 'not proven'}; {', '.join(att.binding) or '-'})")
        t = tight_of.get(cfg)
        there = ("carried" if t is not None and t.failed_index is None else
                 f"none: stops at point {t.failed_index} ({'proven' if t.proven else 'not proven'})" if t is not None
                 else "-")
        rows.append((str(cfg), here, there))
    lines = [f"Continuous tracking (one configuration, Table 7 limits, every joint within v_max dt per "
             f"{dt_s:g} s step, never through the +-180 deg cut), every configuration, and again with the "
             f"limits {EQ55_MARGIN_DEG:g} deg tighter:", ""]
    lines += _table(("configuration", "Table 7 limits", f"limits {EQ55_MARGIN_DEG:g} deg tighter"), rows)
    tight_proven = not tight_path.ok and tight_path.proven_infeasible
    lines += ["", "Our finding: the circle is carried continuously only on a knife edge. It closes where it starts, "
                  "so joints 1 and 7 each sweep their whole 360 deg range, and at the last point both sit exactly on "
                  "+-180 deg, at a single arm angle; "
                  + (f"with {EQ55_MARGIN_DEG:g} deg of margin on the limits no configuration carries it "
                     "(proven: the over-approximation of the reachable arm angles empties)." if tight_proven else
                     f"with {EQ55_MARGIN_DEG:g} deg of margin: {tight_path.message}")
              + " The paper shows valid configurations at key points and a hardware run; it does not say that "
                "the motion between them has no margin."]
    notes = {"7.3 circle carried with a margin on Table 7's limits (paper: tracked on hardware)": (
        bool(tight_path.ok), "yes" if tight_path.ok else
        f"no: with {EQ55_MARGIN_DEG:g} deg tighter limits {'proven impossible' if tight_proven else 'none found'} "
        f"in every configuration (carried with the exact limits in {', '.join(str(c) for c, _ in carried) or 'none'})")}
    return lines, notes


def _continuity_failure(arm, path) -> list[str]:
    """Why a path solve stopped: the joints of the last solved point that sit at a limit."""
    lines = [f"**Our path solve stopped at point {path.failed_index}**: {path.message}"]
    if len(path.q_rad):
        q = path.q_rad[-1]
        near = [f"joint {j + 1} at {math.degrees(q[j]):.2f} deg (limits [{math.degrees(arm.lower_rad[j]):.0f}, "
                f"{math.degrees(arm.upper_rad[j]):.0f}])" for j in range(7)
                if min(q[j] - arm.lower_rad[j], arm.upper_rad[j] - q[j]) < math.radians(1.0)]
        first = path.q_rad[0]
        travel = np.degrees(q - first)
        lines.append("")
        lines.append(f"At the last solved point: {', '.join(near) or 'no joint within 1 deg of a limit'}. "
                     "Joint travel from the first point (deg): "
                     + ", ".join(f"{j + 1}: {travel[j]:+.1f}" for j in range(7)) + ". "
                     "Every point is solvable on its own; what fails is a continuous motion in one configuration "
                     "within the limits (our path rule: no configuration change, each step within v_max dt). "
                     "The table below is therefore point by point, and its joint steps show the jumps.")
    return lines


def eq54_orientation_finding(arm) -> list[str]:
    """Eq. 54's "[-pi/2, 0, 0]" read literally as roll (Rx) versus the Rz(-pi/2) default (paper_targets.py)."""
    from ..kinematics import solve_batch
    from ..kinematics.arm_angle import wrist_geometry
    from ..kinematics.rotations import rpy_to_matrix
    from ..paper_targets import EQ54_RPY_AS_PRINTED_RAD, eq54_circle

    lines = ["Orientation of eq. 54: |theta4| depends only on the wrist distance, not on psi, so a point whose "
             "|theta4| exceeds the Table 6 limit (120 deg) has no solution at any arm angle.", ""]
    rows = []
    for label, R in (("Rz(-pi/2) (default; MATLAB eul2rotm ZYX reading)", None),
                     ("Rx(-pi/2) (literal roll reading)", rpy_to_matrix(*EQ54_RPY_AS_PRINTED_RAD))):
        Ts = eq54_circle(rotation=R)
        _, _, cos_t4 = wrist_geometry(arm, Ts)
        t4 = np.arccos(np.clip(cos_t4, -1.0, 1.0))
        over = int(np.sum(t4 > arm.upper_rad[3]))
        _, ok = solve_batch(arm, Ts)
        rows.append((label, f"{math.degrees(t4.max()):.1f}", str(over), f"{int(ok.sum())} / {len(Ts)}"))
    lines += _table(("orientation", "max |theta4| needed (deg)", "points beyond 120 deg", "points we solve"), rows)
    return lines


# 7.4 ----------------------------------------------------------------------------------------------------
def section_7_4(out: Path, n: int, seed: int, skip_peers: bool) -> Section:
    from ..kinematics import ArmModel, IKStatus, solve, solve_batch
    from ..paper_targets import eq57_sphere
    from .plots import plot_error_boxes

    sec = Section(f"7.4 Algorithm comparison: {n} eq. 57 sphere points on paper_sec7_1 (Tables 9-10, Figure 20)")
    arm = ArmModel.preset("paper_sec7_1")
    Ts = eq57_sphere(n, seed=seed)
    solve(arm, Ts[0])                                    # warm-up outside the clock
    t0 = time.perf_counter()
    singles = [solve(arm, T) for T in Ts]
    single_s = time.perf_counter() - t0
    solve_batch(arm, Ts[:2])
    t0 = time.perf_counter()
    Qb, okb = solve_batch(arm, Ts)
    batch_s = time.perf_counter() - t0
    q_ours = np.array([r.q if r.ok else np.full(7, np.nan) for r in singles])
    v_ours = judge(arm, Ts, q_ours, limit_tol_rad=0.0)
    ok_single = np.array([r.ok for r in singles])
    runs = {name: run_peer(name, lambda fn=fn: fn(arm, Ts), skip_peers) for name, fn in _peer_solvers().items()}
    verdicts = {"ours": v_ours}
    for name, run in runs.items():
        if run.result is not None:
            verdicts[name] = judge(arm, Ts, run.result.q)

    def pct(mask):
        return f"{100.0 * mask.mean():.1f}"

    # Table 10.
    paper_of = {"ours": "proposed", "KDL NR_JL": "NR", "DLS": "DLS", "TRAC-IK": None}
    rows = []
    for name in ("ours", "TRAC-IK", "KDL NR_JL", "DLS"):
        ref = paper_of[name]
        paper = f"{PAPER_TABLE10_PCT[ref][0]:.1f} / {PAPER_TABLE10_PCT[ref][1]:.1f}" if ref else "-"
        label = {"ours": "proposed / ours", "KDL NR_JL": "NR / KDL NR_JL", "DLS": "DLS / our numpy DLS",
                 "TRAC-IK": "TRAC-IK (not in the paper)"}[name]
        if name in verdicts:
            v = verdicts[name]
            ours_cell = f"{pct(v.pos_success(SUCCESS_TOL))} / {pct(v.ang_success(SUCCESS_TOL))}"
        else:
            ours_cell = runs[name].why
        rows.append((label, paper, ours_cell))
    rows.append(("CMA-ES", f"{PAPER_TABLE10_PCT['CMA-ES'][0]:.1f} / {PAPER_TABLE10_PCT['CMA-ES'][1]:.1f}",
                 "not run (no peer)"))
    sec.lines.append(f"Sphere centre [0, 0, 0.5] m, radius 0.5 m, orientation eq. 57, seed {seed}. Success = our FK "
                     f"error < {SUCCESS_TOL:g} (position in m, orientation in rad, counted separately as in "
                     f"Table 10) and within the joint limits (+{LIMIT_TOL_RAD:g} rad for the peers' float32 limits). "
                     "Peers run with Table 8's settings where they apply: 1000 iterations, eps 1e-9, DLS "
                     "lambda^2 = 0.1; TRAC-IK eps 1e-9, 5 ms per point; all seeded at mid-limits.")
    sec.lines += ["", "**Table 10, success rate % (position / orientation)**", ""]
    sec.lines += _table(("method", "paper", "this run"), rows)

    # Table 9.
    rows = []
    per1000 = 1000.0 / n
    ours_s = single_s * per1000
    timing = {"ours": ours_s}
    for name, run in runs.items():
        if run.result is not None:
            timing[name] = run.result.seconds_total * per1000
    for name, ref in (("ours", "proposed"), ("TRAC-IK", None), ("KDL NR_JL", "NR"), ("DLS", "DLS")):
        paper = (f"{PAPER_TABLE9_S[ref]:.4f} s (x{PAPER_TABLE9_S[ref] / PAPER_TABLE9_S['proposed']:.2f})"
                 if ref else "-")
        ours_cell = (f"{timing[name]:.4f} s (x{timing[name] / ours_s:.2f})" if name in timing else runs[name].why)
        rows.append((name if name != "ours" else "proposed / ours (one solve() per point)", paper, ours_cell))
    rows.append(("ours, solve_batch (all points at once)", "-",
                 f"{batch_s * per1000:.4f} s (x{batch_s / single_s:.2f})"))
    cma = PAPER_TABLE9_S["CMA-ES"]
    rows.append(("CMA-ES", f"{cma:.4f} s (x{cma / PAPER_TABLE9_S['proposed']:.2f})", "not run"))
    sec.lines += ["", "**Table 9, time per 1000 points (ratio to the proposed method / to ours)**", "",
                  "The paper's MATLAB times on an i9-14900HX and ours on this machine are not comparable in "
                  "absolute terms; compare the ratios. Solver calls only (target conversion and the KDL worker's "
                  "start excluded).", ""]
    sec.lines += _table(("method", "paper", "this run"), rows)
    agree = bool(np.array_equal(okb, ok_single))
    sec.checks["7.4 solve and solve_batch agree"] = (agree, f"{int(ok_single.sum())} vs {int(okb.sum())} solved")

    # Figure 20.
    errors = {name if name != "ours" else "ours": (v.pos_m, v.ang_rad) for name, v in verdicts.items()}
    sec.figures.append(plot_error_boxes(errors, out / "fig20_error_boxes.png",
                                        title=f"Sec. 7.4: errors on {n} sphere points (paper Figure 20)"))
    stat_rows = []
    for name, v in verdicts.items():
        f = np.isfinite(v.pos_m)
        stat_rows.append((name, f"{int(f.sum())}", " / ".join(_e(x) for x in np.percentile(v.pos_m[f], [50, 95, 100]))
                          if f.any() else "-",
                          " / ".join(_e(x) for x in np.percentile(v.ang_rad[f], [50, 95, 100])) if f.any() else "-"))
    sec.lines += ["", "**Figure 20, error distributions** (over the points each solver answered; "
                      "p50 / p95 / max)", ""]
    sec.lines += _table(("solver", "answers", "pos err m", "orient err rad"), stat_rows)

    # Our unsolvable points: why, and did any peer solve one?
    fails = [i for i, r in enumerate(singles) if not r.ok]
    reasons = {}
    for i in fails:
        reasons[singles[i].status.name] = reasons.get(singles[i].status.name, 0) + 1
    peer_any = np.zeros(n, dtype=bool)
    for name, v in verdicts.items():
        if name != "ours":
            peer_any |= v.success(LOOSE_TOL)
    solved_by_peer = [i for i in fails if peer_any[i]]
    known = all(singles[i].status in (IKStatus.UNREACHABLE, IKStatus.JOINT_LIMITS) for i in fails)
    n_peers = len(verdicts) - 1
    sec.lines += ["", f"**Points we report unsolvable: {len(fails)} of {n}** "
                      f"({', '.join(f'{k}: {v}' for k, v in sorted(reasons.items())) or 'none'}). "
                      f"Of these, solved by any of the {n_peers} peer(s) that ran (FK error <= {LOOSE_TOL:g} and "
                      f"within limits): **{len(solved_by_peer)}** (must be 0)."
                      + ("" if n_peers else " No peer ran, so this cross-check is empty.")]
    sec.checks["7.4 unsolvable points all UNREACHABLE or JOINT_LIMITS"] = (known, str(reasons))
    sec.checks["7.4 our unsolvable points solved by a peer"] = (
        not solved_by_peer, f"{len(solved_by_peer)} (indices {solved_by_peer[:10]})")
    pos_pct = 100.0 * v_ours.pos_success(SUCCESS_TOL).mean()
    ang_pct = 100.0 * v_ours.ang_success(SUCCESS_TOL).mean()
    sec.notes["7.4 Table 10 success rates (paper 91.0 / 99.0 %)"] = (
        abs(pos_pct - 91.0) <= 2.0 and abs(ang_pct - 99.0) <= 2.0, f"ours {pos_pct:.1f} / {ang_pct:.1f} %")
    if fails:
        # Which Table 5 limits make the points unsolvable: lift one joint's limits at a time.
        lift = []
        for j in range(7):
            lo, hi = np.array(arm.lower_rad), np.array(arm.upper_rad)
            lo[j], hi[j] = -math.pi, math.pi
            lift.append((f"joint {j + 1} [{math.degrees(arm.lower_rad[j]):.0f}, {math.degrees(arm.upper_rad[j]):.0f}]"
                         " -> [-180, 180]", f"{int(solve_batch(arm.with_limits(lo, hi), Ts)[1].sum())} / {n}"))
        free = arm.with_limits(np.full(7, -math.pi), np.full(7, math.pi))
        lift.append(("all joints [-180, 180]", f"{int(solve_batch(free, Ts)[1].sum())} / {n}"))
        sec.lines += ["", f"Which limits cause the failures: points we solve with Table 5's limits ({int(okb.sum())} / "
                          f"{n}) and with one joint's limits lifted at a time.", ""]
        sec.lines += _table(("limits changed", "points solved"), lift)
    detail_rows = [(str(i), " ".join(f"{x:.4f}" for x in Ts[i][:3, 3]), singles[i].status.name, singles[i].message,
                    "yes" if peer_any[i] else "no") for i in fails]
    sec.detail += [f"### 7.4 every unsolvable point (index into eq57_sphere({n}, seed={seed}))", ""]
    sec.detail += _table(("index", "position m", "status", "why", "a peer solved it"), detail_rows)
    return sec


# Report ---------------------------------------------------------------------------------------------------
def build_report(sections, out: Path, elapsed_s: float, argv_text: str) -> tuple[str, str]:
    """(full markdown for report.md, shorter text for the terminal)."""
    head = ["# Reproduction of the paper's Section 7", "",
            f"Command: `{argv_text}`; {elapsed_s:.1f} s. Figures are next to this file.", ""]
    checks = [("PASS" if ok else "FAIL", name, text) for s in sections for name, (ok, text) in s.checks.items()]
    checks += [("agrees" if ok else "DIFFERS", name, text) for s in sections for name, (ok, text) in s.notes.items()]
    summary = ["## Checks", "", "PASS/FAIL: invariants of our implementation (a FAIL makes the command exit 1); "
               "agrees/DIFFERS: our result against the paper's.", ""] + _table(("", "check", "value"), checks) + [""]
    body = []
    for s in sections:
        body += [f"## {s.title}", ""] + s.lines + [""]
        body += [f"![{p.name}]({p.name})" for p in s.figures] + [""]
    detail = [line for s in sections for line in s.detail]
    full = "\n".join(head + summary + body + detail) + "\n"
    short = "\n".join(head + summary + body + [f"(per-point details in {out / 'report.md'})"]) + "\n"
    return full, short


def cmd_reproduce(args) -> int:
    if args.n < 1:
        print("reproduce: --n must be >= 1", file=sys.stderr)
        return 2
    if args.seed < 0:   # numpy's default_rng takes no negative seed
        print(f"reproduce: --seed must be >= 0, got {args.seed}", file=sys.stderr)
        return 2
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:   # FileExistsError when --out is a file
        why = "it is a file, not a folder" if isinstance(exc, FileExistsError) else " ".join(str(exc).split())
        print(f"reproduce: --out {str(out)!r}: cannot make the output folder: {why}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    sections = []
    for label, make in (("7.1 domain", lambda: section_7_1(out, args.seed, args.skip_peers)),
                        ("7.2 eq. 54 circle", lambda: section_circle("7.2", out, args.skip_peers)),
                        ("7.3 eq. 55 circle", lambda: section_circle("7.3", out, args.skip_peers)),
                        ("7.4 sphere", lambda: section_7_4(out, args.n, args.seed, args.skip_peers))):
        _log(f"{label} ...")
        ts = time.perf_counter()
        sections.append(make())
        _log(f"{label} done in {time.perf_counter() - ts:.1f} s")
    argv_text = f"armangle-ik reproduce --out {out} --n {args.n} --seed {args.seed}" + (
        " --skip-peers" if args.skip_peers else "")
    full, short = build_report(sections, out, time.perf_counter() - t0, argv_text)
    (out / "report.md").write_text(full)
    print(short)
    print(f"wrote {out / 'report.md'} and {sum(len(s.figures) for s in sections)} figures")
    failed = [name for s in sections for name, (ok, _) in s.checks.items() if not ok]
    return 1 if failed else 0


def main(argv=None) -> int:
    """Standalone entry (python -m armangle_ik_ros.cli.reproduce) for when cli/main.py is not at hand."""
    import argparse

    parser = argparse.ArgumentParser(prog="reproduce")
    add_reproduce_subcommand(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["reproduce"] + list(sys.argv[1:] if argv is None else argv))
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
