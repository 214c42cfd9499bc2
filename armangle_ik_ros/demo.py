"""`make demo`: the whole chain on one machine, pose -> solver -> CAN -> simulated controller -> JointState.

    python -m armangle_ik_ros.demo [--points 1000] [--rate-hz 100] [--out out/demo]

Starts the armangle_ik node with the simulated MRJ-style controller on a python-can `virtual` bus, enables
it through its `enable` service, publishes the paper's eq. 54 circle (Sec. 7.2, iiwa14) as a nav_msgs/Path
on `target_path`, records `joint_states` (measured), `joint_target`, `planned_trajectory` and
`/diagnostics`, then writes the figures to out/demo/ and prints a summary. Exit status 0 only if every point
was streamed with 0 configuration changes and the bridge reported no fault.
"""
from __future__ import annotations

import argparse
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .kinematics import ArmModel, config_of, feasible_arm_angles, forward_kinematics, pose_error, solve_path
from .node.dds import isolate_dds
from .paper_targets import eq54_circle

DEFAULT_OUT = Path("out/demo")
FIGURES = ("errors.png", "joints.png", "psi_domain.png", "tracking_3d.png", "motion.png")
# The node's defaults (3 stream cycles = 15 ms without feedback, 100 ms controller watchdog) trip on a busy
# 2-core machine while the node solves the 1000-point path on its worker thread: the GIL holds the bridge and
# simulator threads back for longer than that. The demo allows 100 ms and 500 ms (flags to change them).
DEMO_FEEDBACK_TIMEOUT_CYCLES = 20
DEMO_WATCHDOG_MS = 500
# A first run on a fresh clone compiles the numba kernels in the node's solver warm-up: 75 s of CPU for the pose
# kernels and 45 s for the path kernels, over 2 min of wall time on a busy 2-core machine.
DEMO_WARM_UP_TIMEOUT_S = 900.0


# Summary (pure numpy: the test calls it without ROS) -----------------------------------------------------
@dataclass
class DemoSummary:
    points: int
    points_streamed: int
    solve_time_s: float                          # whole path, as the node reported it
    pos_err_planned_max_m: float
    ang_err_planned_max_rad: float
    max_joint_step_rad: float                    # between consecutive path points
    max_step_ratio: float                        # max |dq_j| / (v_max_j dt), <= 1 by construction
    config_changes: int
    faults: list = field(default_factory=list)   # bridge faults (empty = none)
    pos_err_measured_max_m: float | None = None  # simulated joints, when each point is due (they lag)
    ang_err_measured_max_rad: float | None = None
    pos_err_settled_m: float | None = None       # last point, after the joints settled
    ang_err_settled_rad: float | None = None
    notes: list = field(default_factory=list)

    @property
    def solve_time_per_point_s(self) -> float:
        return self.solve_time_s / max(self.points, 1)

    @property
    def ok(self) -> bool:
        return self.points_streamed == self.points and self.config_changes == 0 and not self.faults

    def lines(self) -> list[str]:
        out = [f"points                 {self.points} ({self.points_streamed} streamed)",
               f"solve time             {1e3 * self.solve_time_per_point_s:.3f} ms per point "
               f"({self.solve_time_s:.2f} s for the path)",
               f"largest error planned  {self.pos_err_planned_max_m:.3e} m, {self.ang_err_planned_max_rad:.3e} rad"]
        if self.pos_err_measured_max_m is not None:
            out.append(f"largest error measured {self.pos_err_measured_max_m:.3e} m, "
                       f"{self.ang_err_measured_max_rad:.3e} rad (simulated joints lag the command)")
        if self.pos_err_settled_m is not None:
            out.append(f"settled at last point  {self.pos_err_settled_m:.3e} m, {self.ang_err_settled_rad:.3e} rad "
                       "(0.001 deg wire resolution)")
        out += [f"largest joint step     {math.degrees(self.max_joint_step_rad):.4f} deg "
                f"({100 * self.max_step_ratio:.1f} % of v_max*dt)",
                f"configuration changes  {self.config_changes} (must be 0)",
                f"bridge faults          {'; '.join(self.faults) if self.faults else 'none'} (must be none)"]
        out += [f"note: {n}" for n in self.notes]
        out.append(f"result                 {'OK' if self.ok else 'FAILED'}")
        return out


def summarize(arm: ArmModel, Ts, q_planned_rad, dt_s, solve_time_s: float, q_measured_due_rad=None,
              q_settled_rad=None, faults=(), points_streamed=None, v_max_rad_s=None) -> DemoSummary:
    """Numbers of the demo from what was planned (N, 7) and measured; computed here, not taken from the node.

    dt_s: duration of each step (float or (N,)); q_measured_due_rad: measured joints when each point was due
    (N, 7); q_settled_rad: measured joints after the motion ended (7,).
    """
    Ts = np.asarray(Ts, dtype=float)
    q = np.asarray(q_planned_rad, dtype=float).reshape(-1, 7)
    n = len(Ts)
    if len(q) != n:
        raise ValueError(f"{len(q)} planned joint vectors for {n} poses")
    pos, ang = pose_error(Ts, forward_kinematics(arm, q))
    dt = np.broadcast_to(np.asarray(dt_s, dtype=float), (n,))
    v_max = arm.velocity_limit_rad_s if v_max_rad_s is None else np.asarray(v_max_rad_s, dtype=float)
    steps = np.abs(np.diff(q, axis=0))
    cfg = config_of(q)
    s = DemoSummary(
        points=n, points_streamed=n if points_streamed is None else int(points_streamed),
        solve_time_s=float(solve_time_s), pos_err_planned_max_m=float(pos.max()),
        ang_err_planned_max_rad=float(ang.max()),
        max_joint_step_rad=float(steps.max()) if steps.size else 0.0,
        max_step_ratio=float((steps / (v_max * dt[1:, None])).max()) if steps.size else 0.0,
        config_changes=int(np.sum(np.any(cfg[1:] != cfg[:-1], axis=1))), faults=list(faults))
    if q_measured_due_rad is not None:
        pm, am = pose_error(Ts, forward_kinematics(arm, np.asarray(q_measured_due_rad, dtype=float)))
        s.pos_err_measured_max_m, s.ang_err_measured_max_rad = float(np.nanmax(pm)), float(np.nanmax(am))
    if q_settled_rad is not None:
        ps, as_ = pose_error(Ts[-1], forward_kinematics(arm, np.asarray(q_settled_rad, dtype=float)))
        s.pos_err_settled_m, s.ang_err_settled_rad = float(ps), float(as_)
    if not arm.within_limits(q) and n:
        s.notes.append("planned joints outside the limits")
    return s


def demo_path(n_points: int = 1000) -> np.ndarray:
    """The eq. 54 circle (Sec. 7.2) with the default Rz(-pi/2) orientation (see paper_targets.py)."""
    return eq54_circle(n_points)


def demo_moves(arm: ArmModel) -> list[np.ndarray]:
    """Pose-to-pose targets after the circle: two moves, then a third target sent while the second moves
    (a retarget mid-motion that reverses joints). Poses of known reachable joint vectors."""
    d = np.array([1.0, 0.5, -1.0, 1.0, 0.5, -0.5, 1.0])
    return [forward_kinematics(arm, arm.mid_rad + f * arm.half_range_rad * d) for f in (0.25, -0.2, 0.3)]


# What went over the CAN bus (a passive listener on the virtual bus) --------------------------------------
@dataclass
class WireLog:
    """Set-points (one row per stream cycle) and feedback decoded from the frames, model radians."""

    period_s: float
    t_sp_s: np.ndarray                      # (K,) bus time of each cycle's joint-1 frame
    q_sp_rad: np.ndarray                    # (K, 7)
    t_fb_s: list                            # per joint: (M_j,) feedback times
    q_fb_rad: list                          # per joint: (M_j,) measured positions

    def window(self, t0: float, t1: float) -> WireLog:
        keep = (self.t_sp_s >= t0) & (self.t_sp_s <= t1)
        fb = [(t >= t0) & (t <= t1) for t in self.t_fb_s]
        return WireLog(self.period_s, self.t_sp_s[keep], self.q_sp_rad[keep],
                       [t[k] for t, k in zip(self.t_fb_s, fb, strict=True)],
                       [q[k] for q, k in zip(self.q_fb_rad, fb, strict=True)])

    def ratios(self, v_max_rad_s, a_max_rad_s2, rounding_rad: float = 0.0) -> tuple[float, float]:
        """Largest |dq|/(v_max dt + rounding) and |d2q|/(a_max dt^2 + rounding) over joints and cycles."""
        q, dt = self.q_sp_rad, self.period_s
        if len(q) < 3:
            return 0.0, 0.0
        return (float(np.max(np.abs(np.diff(q, axis=0)) / (np.asarray(v_max_rad_s) * dt + rounding_rad))),
                float(np.max(np.abs(np.diff(q, 2, axis=0)) / (np.asarray(a_max_rad_s2) * dt * dt + rounding_rad))))

    def following_error_rad(self) -> np.ndarray:
        """(K, 7) set-point minus measured (feedback interpolated at each cycle's time)."""
        meas = np.stack([np.interp(self.t_sp_s, t, q) if len(t) else np.full(len(self.t_sp_s), np.nan)
                         for t, q in zip(self.t_fb_s, self.q_fb_rad, strict=True)], axis=1)
        return self.q_sp_rad - meas


def decode_wire(msgs, joint_map, period_s: float, t0: float = 0.0) -> WireLog:
    """Decode recorded frames (python-can Messages, bus order) into a WireLog; times relative to t0."""
    from .can_bridge import MrjCodec, ProtocolError
    from .can_bridge.protocol import Feedback, Setpoint

    codec = MrjCodec()
    rows, times, cur, seq = [], [], {}, None
    t_fb, q_fb = [[] for _ in range(7)], [[] for _ in range(7)]
    for m in msgs:
        try:
            f = codec.decode(m)
        except ProtocolError:
            continue
        if isinstance(f, Setpoint):
            if seq is not None and f.seq != seq:
                if len(cur) == 7:
                    rows.append([cur[j] for j in range(1, 8)])
                cur = {}
            if f.joint == 1:
                times.append(m.timestamp - t0)
            seq = f.seq
            cur[f.joint] = f.offset_mdeg
        elif isinstance(f, Feedback):
            t_fb[f.joint - 1].append(m.timestamp - t0)
            q_fb[f.joint - 1].append(joint_map.to_model(np.full(7, f.position_mdeg))[f.joint - 1])
    if len(cur) == 7:
        rows.append([cur[j] for j in range(1, 8)])
    k = min(len(rows), len(times))
    counts = np.array(rows[:k], dtype=np.int64).reshape(-1, 7)
    return WireLog(period_s, np.array(times[:k]), joint_map.to_model(counts),
                   [np.array(t) for t in t_fb], [np.array(q) for q in q_fb])


# Recording from the node ---------------------------------------------------------------------------------
@dataclass
class Recording:
    Ts: np.ndarray
    dt_s: float
    q_start_rad: np.ndarray                 # measured before the path was sent
    t_cmd_s: np.ndarray                     # (K,) joint_target stamps, relative to the first command
    q_cmd_rad: np.ndarray                   # (K, 7)
    t_js_s: np.ndarray                      # (M,) joint_states stamps, same origin
    q_js_rad: np.ndarray                    # (M, 7)
    q_planned_rad: np.ndarray | None        # planned_trajectory (N, 7)
    solver: dict                            # last /diagnostics values of the solver status
    bridge_stats: dict
    bridge_state: str
    bridge_faults: list
    elapsed_s: float
    wire: WireLog | None = None             # the CAN frames (set-points, feedback), same time origin
    t_moves_s: float | None = None          # when the pose-to-pose moves after the path began
    limits: tuple | None = None             # the bridge's (v_max, a_max, j_max), rad/s^...


class _Progress:
    """One status line, rewritten in place on a terminal and printed every 10 % otherwise."""

    def __init__(self, stream=sys.stdout):
        self.stream = stream
        self.tty = stream.isatty()
        self.t0 = time.monotonic()
        self._last_decile = -1

    def say(self, text: str) -> None:
        if self.tty:
            self.stream.write("\r\033[K")
        self.stream.write(f"[demo {time.monotonic() - self.t0:5.1f} s] {text}\n")
        self.stream.flush()

    def bar(self, label: str, k: int, n: int) -> None:
        frac = k / max(n, 1)
        if self.tty:
            filled = int(30 * frac)
            self.stream.write(f"\r\033[K[demo {time.monotonic() - self.t0:5.1f} s] {label} "
                              f"[{'#' * filled}{'.' * (30 - filled)}] {k}/{n}")
            self.stream.flush()
        elif int(10 * frac) > self._last_decile:
            self._last_decile = int(10 * frac)
            self.say(f"{label} {k}/{n}")

    def end_bar(self) -> None:
        if self.tty:
            self.stream.write("\n")
            self.stream.flush()
        self._last_decile = -1


def _stamp_s(stamp) -> float:
    return float(stamp.sec) + 1e-9 * float(stamp.nanosec)


def run_on_node(arm_name: str, Ts, rate_hz: float, progress: _Progress, timeout_s: float = 40.0,
                settle_s: float = 0.5, channel: str | None = None,
                feedback_timeout_cycles: int = DEMO_FEEDBACK_TIMEOUT_CYCLES,
                watchdog_ms: int = DEMO_WATCHDOG_MS, moves=(),
                warm_up_timeout_s: float = DEMO_WARM_UP_TIMEOUT_S) -> Recording:
    """Start the node (simulator on a virtual bus), enable it, send Ts as a Path and record until every point
    has been commanded (or the node reports a failure, or timeout_s); then send each pose of `moves` as a
    target_pose (the last one while the one before still moves). A listener on the bus records the frames.
    The path is sent once the node's solver has warmed up (up to warm_up_timeout_s: a first run compiles the
    numba kernels). Raises RuntimeError on a refusal."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as PathMsg
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger
    from trajectory_msgs.msg import JointTrajectory

    from .node import conversions as conv
    from .node.diagnostics import BRIDGE_NAME, SOLVER_NAME
    from .node.ik_node import RunningNode

    n = len(Ts)
    params = {"arm": arm_name, "simulator.enabled": True, "can.interface": "virtual",
              "can.channel": channel or f"armangle_demo_{os.getpid()}",
              "can.feedback_timeout_cycles": int(feedback_timeout_cycles), "can.watchdog_ms": int(watchdog_ms),
              "path_rate_hz": float(rate_hz)}
    owns_init = not rclpy.ok()
    if owns_init:
        rclpy.init()
    running = None
    helper = None
    from .can_bridge import open_bus

    wire_bus = open_bus("virtual", params["can.channel"])     # a passive listener, like a bus logger
    try:
        progress.say(f"starting node armangle_ik (arm {arm_name}, simulated controller on virtual CAN "
                     f"{params['can.channel']}, ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}, discovery "
                     f"{os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET (default)')})")
        running = RunningNode(params)
        node = running.node
        helper = rclpy.create_node("armangle_demo_recorder")
        js, cmd, traj, diag = [], [], [], {}

        def on_diag(msg):
            for st in msg.status:
                diag[st.name] = {kv.key: kv.value for kv in st.values}

        helper.create_subscription(JointState, "joint_states",
                                   lambda m: js.append((_stamp_s(m.header.stamp), tuple(m.position))), 200)
        helper.create_subscription(JointState, "joint_target",      # the IK answers, as handed to the bridge
                                   lambda m: cmd.append((_stamp_s(m.header.stamp), tuple(m.position))), n + 10)
        helper.create_subscription(JointTrajectory, "planned_trajectory", traj.append, 2)
        helper.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 50)
        pub = helper.create_publisher(PathMsg, "target_path", 1)
        pose_pub = helper.create_publisher(PoseStamped, "target_pose", 1)
        enable = helper.create_client(Trigger, "enable")

        def spin_until(cond, limit_s: float) -> bool:
            deadline = time.monotonic() + limit_s
            while time.monotonic() < deadline:
                if cond():
                    return True
                rclpy.spin_once(helper, timeout_sec=0.02)
            return cond()

        if not spin_until(lambda: len(js) > 0 and enable.service_is_ready(), 10.0):
            raise RuntimeError("no joint_states from the node, or its enable service is not up, within 10 s")
        # Enable once the solver has warmed up (imports, JIT): on a small machine the warm-up's CPU load beside
        # an enabled stream only adds to the risk of a feedback timeout, and the path waits for it anyway.
        if not node.worker.ready.is_set():
            progress.say("waiting for the solver's warm-up (a first run compiles the numba kernels: a few minutes "
                         "on a 2-core machine, cached for the runs after it)")
        if not spin_until(node.worker.ready.is_set, warm_up_timeout_s):
            raise RuntimeError(f"the node's solver did not finish its warm-up within {warm_up_timeout_s:g} s "
                               f"(--warm-up-timeout-s)")
        if node.worker.warm_up_s is None:
            raise RuntimeError("the node's solver warm-up failed (its /diagnostics and log say why)")
        progress.say(f"solver ready (warm-up {node.worker.warm_up_s:.1f} s)")
        future = enable.call_async(Trigger.Request())
        spin_until(future.done, 5.0)
        if not future.done() or not future.result().success:
            raise RuntimeError(f"enable failed: {future.result().message if future.done() else 'no answer'}")
        progress.say(f"enable: {future.result().message}")
        q_start = np.array(js[-1][1])
        if not spin_until(lambda: pub.get_subscription_count() > 0, 5.0):
            raise RuntimeError("the node does not subscribe target_path")

        msg = PathMsg()
        msg.header.frame_id = node.params.base_frame_id
        msg.header.stamp = helper.get_clock().now().to_msg()
        t_first = _stamp_s(msg.header.stamp)
        for k, T in enumerate(Ts):
            ps = PoseStamped()
            ps.header.frame_id = node.params.base_frame_id
            conv.seconds_to_duration(t_first + k / rate_hz, ps.header.stamp)   # 1/rate_hz apart
            conv.matrix_to_pose(T, ps.pose)
            msg.poses.append(ps)
        t_sent = time.monotonic()
        pub.publish(msg)
        progress.say(f"published the eq. 54 circle: {n} poses on target_path, {rate_hz:g} Hz; the node solves it")

        def failed():
            st = diag.get(SOLVER_NAME, {})
            return st.get("target") == "path" and st.get("status") not in ("OK", "SINGULAR", "")

        def planned():
            return bool(traj) or failed()

        spin_until(planned, timeout_s)
        if failed() or not traj:
            st = diag.get(SOLVER_NAME, {})
            raise RuntimeError(f"the node did not plan the path: status {st.get('status', 'none')}, "
                               f"bridge {node.bridge.state.name}, last fault {node.bridge.last_fault}")
        progress.say(f"planned_trajectory received ({len(traj[-1].points)} points) after "
                     f"{time.monotonic() - t_sent:.1f} s; streaming to the controller")
        deadline = time.monotonic() + timeout_s
        while len(cmd) < n and time.monotonic() < deadline and not failed():
            rclpy.spin_once(helper, timeout_sec=0.02)
            progress.bar("streaming", len(cmd), n)
        progress.end_bar()
        n_js_end = len(js)
        spin_until(lambda: len(js) > n_js_end + settle_s * 50, 2.0 * settle_s + 1.0)   # let the joints settle
        n_path_cmd = len(cmd)
        solver_diag = dict(diag.get(SOLVER_NAME, {}))    # the path's, before the moves' reports replace it
        t_moves = time.time() if moves else None
        for k, T in enumerate(moves):
            ps = PoseStamped()
            ps.header.frame_id = node.params.base_frame_id
            ps.header.stamp = helper.get_clock().now().to_msg()
            conv.matrix_to_pose(T, ps.pose)
            before = len(cmd)
            pose_pub.publish(ps)
            spin_until(lambda before=before: len(cmd) > before, 5.0)
            if k == len(moves) - 2 and len(moves) > 1:
                spin_until(lambda: False, 0.3)       # the next target arrives while this move runs
                continue
            node.bridge.wait_motion_done(timeout_s=5.0)
            spin_until(lambda: False, 0.3)           # the servos settle
        if moves:
            progress.say(f"pose-to-pose: {len(moves)} target_pose moves (the last one sent mid-motion)")
        cmd = cmd[:n_path_cmd]
        t0 = cmd[0][0] if cmd else t_first
        q_planned, _ = conv.trajectory_to_arrays(traj[-1])
        bridge = node.bridge
        faults = [bridge.last_fault] if bridge.last_fault else []
        stats = dict(bridge.stats)
        if stats.get("faults"):
            faults.append(f"{stats['faults']} fault(s) counted by the bridge")
        bridge_diag = diag.get(BRIDGE_NAME, {})
        if bridge_diag.get("last_fault"):
            faults.append(f"/diagnostics: {bridge_diag['last_fault']}")
        lim = bridge.limits
        jmap, period_s = bridge.map, bridge.period_s
        rec = Recording(
            t_moves_s=None if t_moves is None else t_moves - t0,
            limits=(lim.velocity_rad_s, lim.acceleration_rad_s2, lim.jerk_rad_s3),
            Ts=np.asarray(Ts), dt_s=1.0 / rate_hz, q_start_rad=q_start,
            t_cmd_s=np.array([c[0] for c in cmd]) - t0, q_cmd_rad=np.array([c[1] for c in cmd]).reshape(-1, 7),
            t_js_s=np.array([j[0] for j in js]) - t0, q_js_rad=np.array([j[1] for j in js]).reshape(-1, 7),
            q_planned_rad=q_planned, solver=solver_diag, bridge_stats=stats,
            bridge_state=bridge.state.name, bridge_faults=sorted(set(faults)), elapsed_s=time.monotonic() - t_sent)
    finally:
        if helper is not None:
            helper.destroy_node()
        if running is not None:
            running.stop()                      # disables the controller and closes the buses
        if owns_init and rclpy.ok():
            rclpy.shutdown()
        # Drained only now, with the node stopped: tens of thousands of frames take the GIL for a while, and
        # would starve a running bridge into a feedback timeout.
        frames = []
        while (m := wire_bus.recv(timeout=0)) is not None:
            frames.append(m)
        wire_bus.shutdown()
    rec.wire = decode_wire(frames, jmap, period_s, t0)
    return rec


def measured_when_due(rec: Recording) -> np.ndarray:
    """Measured joints (N, 7) at the moment each point was due: when the next point was commanded (the last
    one dt later), linearly interpolated between joint_states samples."""
    due = np.append(rec.t_cmd_s[1:], rec.t_cmd_s[-1] + rec.dt_s)
    order = np.argsort(rec.t_js_s)
    t, q = rec.t_js_s[order], rec.q_js_rad[order]
    return np.stack([np.interp(due, t, q[:, j]) for j in range(7)], axis=1)


# Figures ------------------------------------------------------------------------------------------------
def write_motion_figure(rec: Recording, out_dir) -> Path | None:
    """Wire set-points (position, velocity, acceleration against the limits) and the measured joints (servo
    lag), for the circle and for the pose-to-pose moves."""
    from .cli import plots

    if rec.wire is None or rec.limits is None or len(rec.wire.t_sp_s) < 3:
        return None
    w = rec.wire
    t_end = float(w.t_sp_s[-1])
    split = rec.t_moves_s if rec.t_moves_s is not None else t_end
    segments = [("eq. 54 circle (approach, path)", w.window(-0.5, split))]
    if rec.t_moves_s is not None:
        segments.append(("pose-to-pose moves (last: retarget mid-motion)", w.window(split, t_end)))
    return plots.plot_wire_motion(segments, rec.limits[0], rec.limits[1], Path(out_dir) / FIGURES[4],
                                  title="On the wire: set-points against the limits, and the measured joints")


def write_figures(arm, Ts, q_planned, psi_rad, limit_domains, out_dir, t_planned_s, q_measured_due=None,
                  t_js_s=None, q_js_rad=None, windowed_domains=None) -> list[Path]:
    from .cli import plots

    out_dir = Path(out_dir)
    pos, ang = pose_error(Ts, forward_kinematics(arm, q_planned))
    pm = am = None
    if q_measured_due is not None:
        pm, am = pose_error(Ts, forward_kinematics(arm, q_measured_due))
    paths = [plots.plot_path_errors(pos, ang, out_dir / FIGURES[0], pm, am,
                                    title="Eq. 54 circle on iiwa14: end-effector error (paper Figure 14)")]
    paths.append(plots.plot_joints_vs_limits(arm, t_planned_s, q_planned, out_dir / FIGURES[1], t_js_s, q_js_rad,
                                             title="Eq. 54 circle on iiwa14: joints against their limits"))
    paths.append(plots.plot_psi_over_domain(
        limit_domains, psi_rad, out_dir / FIGURES[2], windowed_domains=windowed_domains,
        title="Arm angle chosen at each point over the feasible psi domain (paper Figure 12 along the path)"))
    key = np.linspace(0, len(q_planned) - 1, 5).astype(int)
    paths.append(plots.plot_tracking_3d(
        Ts[:, :3, 3], forward_kinematics(arm, q_planned)[:, :3, 3], out_dir / FIGURES[3], arm=arm,
        q_key_rad=q_planned[key],
        measured_m=None if q_measured_due is None else forward_kinematics(arm, q_measured_due)[:, :3, 3],
        title="Eq. 54 circle: reference and tracked end-effector (paper Figure 13)"))
    return paths


# Main ---------------------------------------------------------------------------------------------------
def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m armangle_ik_ros.demo", description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=1000, help="points of the eq. 54 circle (default 1000)")
    ap.add_argument("--rate-hz", type=float, default=100.0, help="path point rate, Hz (default 100)")
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help="figure folder (default out/demo)")
    ap.add_argument("--timeout-s", type=float, default=40.0, help="limit for planning and for streaming, s")
    ap.add_argument("--warm-up-timeout-s", type=float, default=DEMO_WARM_UP_TIMEOUT_S,
                    help="limit for the solver's warm-up before the path is sent, s (a first run compiles the "
                         "numba kernels; default %(default)s)")
    ap.add_argument("--feedback-timeout-cycles", type=int, default=DEMO_FEEDBACK_TIMEOUT_CYCLES,
                    help="node parameter can.feedback_timeout_cycles (default %(default)s; the node's own is 3)")
    ap.add_argument("--watchdog-ms", type=int, default=DEMO_WATCHDOG_MS,
                    help="node parameter can.watchdog_ms (default %(default)s; the node's own is 100)")
    ap.add_argument("--offline", action="store_true",
                    help="solver only (no node, no CAN), e.g. where rclpy is not installed")
    args = ap.parse_args(argv)
    if args.points < 2 or not args.rate_hz > 0:
        ap.error("--points must be >= 2 and --rate-hz > 0")
    isolate_dds()
    progress = _Progress()
    arm_name = "iiwa14"
    arm = ArmModel.preset(arm_name)
    Ts = demo_path(args.points)
    dt = 1.0 / args.rate_hz
    offline = args.offline
    if not offline:
        import importlib.util

        if importlib.util.find_spec("rclpy") is None:
            progress.say("rclpy is not installed: running the solver-only demo (no node, no CAN)")
            offline = True

    rec = None
    if offline:
        q_start = np.clip(np.zeros(7), arm.lower_rad, arm.upper_rad)
    else:
        try:
            rec = run_on_node(arm_name, Ts, args.rate_hz, progress, timeout_s=args.timeout_s, moves=demo_moves(arm),
                              feedback_timeout_cycles=args.feedback_timeout_cycles, watchdog_ms=args.watchdog_ms,
                              warm_up_timeout_s=args.warm_up_timeout_s)
        except RuntimeError as exc:
            progress.say(f"FAILED: {exc}")
            return 1
        q_start = rec.q_start_rad

    # The node reports psi only for the last point; the same solve here gives every point's psi and domain.
    progress.say("solving the same path here for the arm angle and feasible domain of every point")
    path = solve_path(arm, Ts, q_start_rad=q_start, dt_s=dt, keep_domains=True)
    if not path.ok:
        progress.say(f"FAILED: {path.message}")
        return 1
    limit_domains = [feasible_arm_angles(arm, T, path.config) for T in Ts]
    notes = []
    if rec is None:
        q_planned, solve_s, streamed = path.q_rad, float(path.solve_time_s.sum()), len(Ts)
        q_due = t_js = q_js = q_settled = None
        faults = []
        notes.append("offline: solver only, no node and no CAN")
    else:
        q_planned = rec.q_planned_rad
        if q_planned.shape != path.q_rad.shape:
            progress.say(f"FAILED: the node planned {len(q_planned)} of {len(Ts)} points")
            return 1
        diff = float(np.max(np.abs(q_planned - path.q_rad)))
        notes.append(f"the node's planned_trajectory and the local solve differ by {diff:.2e} rad at most")
        streamed = len(rec.t_cmd_s)
        if streamed and float(np.max(np.abs(rec.q_cmd_rad - q_planned[:streamed]))) > 1e-12:
            notes.append("joint_target differs from planned_trajectory")
        solve_s = float(rec.solver.get("solve_time_s") or "nan")
        q_due = measured_when_due(rec) if streamed == len(Ts) else None
        # The idle second before the first command, not the start-up; up to the pose-to-pose moves.
        shown = (rec.t_js_s >= -1.0) & (rec.t_js_s < (np.inf if rec.t_moves_s is None else rec.t_moves_s))
        t_js, q_js = rec.t_js_s[shown], rec.q_js_rad[shown]
        q_settled = q_js[-1]
        faults = rec.bridge_faults
        notes.append(f"solve time in the node is wall time beside the simulator and bridge threads; the same "
                     f"solve alone here: {1e3 * float(path.solve_time_s.mean()):.3f} ms per point")
        if rec.wire is not None and rec.limits is not None:
            split = rec.t_moves_s if rec.t_moves_s is not None else np.inf
            for what, w in (("circle", rec.wire.window(-1.0, split)), ("moves", rec.wire.window(split, np.inf))):
                from .can_bridge.protocol import RAD_PER_MDEG

                rv, ra = w.ratios(rec.limits[0], rec.limits[1], RAD_PER_MDEG)
                if len(w.t_sp_s) > 2:
                    fe = np.nanmax(np.abs(w.following_error_rad()))
                    notes.append(f"wire, {what}: {len(w.t_sp_s)} cycles, largest |dq| {100 * rv:.1f} % and |d2q| "
                                 f"{100 * ra:.1f} % of the reflex's v_max*dt and a_max*dt^2 (+1 count); largest "
                                 f"following error (servo lag) {math.degrees(fe):.3f} deg")
        notes.append(f"bridge {rec.bridge_state}, {rec.bridge_stats.get('frames_sent', 0)} frames sent, "
                     f"{rec.bridge_stats.get('frames_received', 0)} received, {len(rec.t_js_s)} joint_states")
    summary = summarize(arm, Ts, q_planned, dt, solve_s, q_due, q_settled, faults, streamed)
    summary.notes += notes
    if rec is not None and streamed == len(Ts):
        t_planned = np.append(rec.t_cmd_s[1:], rec.t_cmd_s[-1] + dt)      # when each point is due
    else:
        t_planned = np.arange(1, len(Ts) + 1) * dt
    progress.say(f"writing figures to {args.out}/")
    paths = write_figures(arm, Ts, q_planned, path.psi_rad, limit_domains, args.out, t_planned, q_due, t_js, q_js,
                          windowed_domains=path.domains)
    if rec is not None:
        motion_png = write_motion_figure(rec, args.out)
        if motion_png is not None:
            paths.append(motion_png)
    for p in paths:
        progress.say(f"wrote {p}")
    print()
    print(f"armangle_ik demo: eq. 54 circle (Sec. 7.2) on {arm_name}, configuration {path.config}")
    for line in summary.lines():
        print("  " + line)
    print(f"  total time             {time.monotonic() - progress.t0:.1f} s")
    return 0 if summary.ok else 1


if __name__ == "__main__":
    sys.exit(main())
