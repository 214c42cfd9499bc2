"""ROS messages <-> numpy: poses, paths, joint states and trajectories. No node state here.

Input checks raise InputError (a ValueError) with a message fit for the log and /diagnostics.
"""
from __future__ import annotations

import functools
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..kinematics.rotations import pose_matrix, quat_norms, quat_to_matrix, unit_quats_to_matrices

if TYPE_CHECKING:   # message types for the annotations only: this module imports no ROS package itself
    from builtin_interfaces.msg import Duration, Time
    from geometry_msgs.msg import Pose, Transform
    from nav_msgs.msg import Path
    from sensor_msgs.msg import JointState
    from trajectory_msgs.msg import JointTrajectory


class InputError(ValueError):
    """A target the node refuses (wrong frame, NaN, zero quaternion, bad stamps)."""


@dataclass(frozen=True)
class PoseInput:
    T: np.ndarray            # (4, 4) base -> flange
    quat_norm: float         # norm of the quaternion as received (1 for a unit one)


def pose_to_matrix(pose: Pose) -> PoseInput:
    """geometry_msgs/Pose -> 4x4. Rejects NaN/inf and a zero quaternion; normalizes a non-unit one
    (the caller warns when quat_norm is off by more than the tolerance)."""
    p = np.array([pose.position.x, pose.position.y, pose.position.z], dtype=float)
    q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w], dtype=float)
    if not np.all(np.isfinite(p)):
        raise InputError(f"position is not finite: {p.tolist()}")
    if not np.all(np.isfinite(q)):
        raise InputError(f"orientation quaternion is not finite: {q.tolist()}")
    norm = float(quat_norms(q)[0])
    if norm < 1e-9:
        raise InputError("orientation quaternion is zero (x = y = z = w = 0)")
    return PoseInput(pose_matrix(p, quat_to_matrix(q / norm)), norm)


def check_frame(frame_id: str, base_frame_id: str) -> None:
    if frame_id != base_frame_id:
        raise InputError(f"frame_id {frame_id!r} differs from the base frame {base_frame_id!r}; "
                         "transform the target into the base frame first")


def _base_frame_only(frame_id: str, base_frame_id: str) -> None:
    check_frame(frame_id, base_frame_id)


def stamp_to_ns(stamp: Time) -> int:
    # Integer nanoseconds: a float of seconds since 1970 keeps only ~0.2 us.
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


@dataclass(frozen=True)
class PathInput:
    Ts: np.ndarray           # (N, 4, 4)
    step_s: np.ndarray       # (N,) time from point i-1 to point i; step_s[0] = 1/rate_hz (nominal)
    uses_stamps: bool
    max_quat_norm_error: float


def path_to_arrays(path: Path, base_frame_id: str, rate_hz: float,
                   frame_pose: Callable[[str], np.ndarray | None] | None = None) -> PathInput:
    """nav_msgs/Path -> poses in the base frame and per-step durations.

    Frames: each pose's frame_id, or the path's where it is empty (common practice for nav_msgs/Path). Without
    frame_pose only base_frame_id is accepted; with it, frame_pose(frame_id) gives that frame's pose in the
    base frame (None for the base frame itself) or raises InputError.
    Timing: if every pose stamp is zero, points are spaced 1/rate_hz; otherwise the stamps must be
    strictly increasing and set the spacing (only differences matter, so any clock works).
    """
    if len(path.poses) == 0:
        raise InputError("path has no poses")
    if frame_pose is None:
        check_frame(path.header.frame_id, base_frame_id)
        frame_pose = functools.partial(_base_frame_only, base_frame_id=base_frame_id)
    # Vectorized (a 1000-pose Path took ~40 ms pose by pose, holding the GIL the stream thread needs); the first
    # bad point is then converted alone, so that its error is the single-pose one.
    poses = path.poses
    vals = np.array([(ps.pose.position.x, ps.pose.position.y, ps.pose.position.z, ps.pose.orientation.x,
                      ps.pose.orientation.y, ps.pose.orientation.z, ps.pose.orientation.w) for ps in poses],
                    dtype=float)
    stamps = np.array([stamp_to_ns(ps.header.stamp) for ps in poses], dtype=np.int64)
    frame_ids = [ps.header.frame_id or path.header.frame_id for ps in poses]
    frames: dict[str, np.ndarray | None] = {}
    first_bad_frame = (len(poses), None)
    for i, frame_id in enumerate(frame_ids):
        if frame_id not in frames:
            try:
                frames[frame_id] = frame_pose(frame_id)
            except InputError as exc:
                first_bad_frame = (i, exc)
                break
    q = vals[:, 3:]
    norm = quat_norms(q)
    bad = ~np.all(np.isfinite(vals), axis=1) | ~(norm >= 1e-9)
    first_bad_pose = int(np.argmax(bad)) if bad.any() else len(poses)
    if first_bad_frame[0] <= first_bad_pose and first_bad_frame[1] is not None:
        raise InputError(f"path point {first_bad_frame[0]}: {first_bad_frame[1]}") from first_bad_frame[1]
    if first_bad_pose < len(poses):
        try:
            pose_to_matrix(poses[first_bad_pose].pose)
        except InputError as exc:
            raise InputError(f"path point {first_bad_pose}: {exc}") from exc
        raise AssertionError("a pose refused here was accepted alone")    # the two checks are one rule
    unit = q / norm[:, None]
    unit = unit / np.linalg.norm(unit, axis=1)[:, None]       # as quat_to_matrix normalizes again
    Ts = np.zeros((len(poses), 4, 4))
    Ts[:, :3, :3] = unit_quats_to_matrices(unit)
    Ts[:, :3, 3] = vals[:, :3]
    Ts[:, 3, 3] = 1.0
    frame_arr = np.array(frame_ids, dtype=object)
    for frame_id, F in frames.items():
        if F is not None:
            idx = np.flatnonzero(frame_arr == frame_id)
            Ts[idx] = F @ Ts[idx]
    max_err = float(np.max(np.abs(norm - 1.0)))
    if np.all(stamps == 0):
        step = np.full(len(stamps), 1.0 / rate_hz)
        uses = False
    else:
        if np.any(stamps == 0):
            raise InputError("path mixes zero and non-zero stamps; stamp every point or none")
        diffs = np.diff(stamps)
        if np.any(diffs <= 0):
            bad = int(np.nonzero(diffs <= 0)[0][0]) + 1
            raise InputError(f"path stamps must be strictly increasing; point {bad} is not after point {bad - 1}")
        step = np.concatenate([[1.0 / rate_hz], diffs * 1e-9])
        uses = True
    return PathInput(Ts, step, uses, max_err)


def fill_joint_state(msg: JointState, names: Sequence[str], stamp: Time, position_rad: Sequence[float],
                     velocity_rad_s: Sequence[float] | None = None) -> JointState:
    """Fill a sensor_msgs/JointState in place (joint order 1..7) and return it."""
    msg.header.stamp = stamp
    msg.name = list(names)
    msg.position = [float(x) for x in position_rad]
    msg.velocity = [] if velocity_rad_s is None else [float(x) for x in velocity_rad_s]
    msg.effort = []
    return msg


def seconds_to_duration(t_s: float, duration_msg: Duration) -> Duration:
    ns = int(round(t_s * 1e9))      # round once, then split, so 2.9999999999 s -> 3 s 0 ns
    duration_msg.sec, duration_msg.nanosec = divmod(ns, 1_000_000_000)
    return duration_msg


def fill_joint_trajectory(msg: JointTrajectory, names: Sequence[str], stamp: Time, frame_id: str,
                          q_rad: np.ndarray, time_from_start_s: np.ndarray) -> JointTrajectory:
    """Fill a trajectory_msgs/JointTrajectory: one point per row of q_rad (M, 7)."""
    from builtin_interfaces.msg import Duration
    from trajectory_msgs.msg import JointTrajectoryPoint

    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.joint_names = list(names)
    points = []
    for q, t in zip(np.asarray(q_rad, dtype=float), np.asarray(time_from_start_s, dtype=float), strict=True):
        pt = JointTrajectoryPoint()
        pt.positions = [float(x) for x in q]
        pt.time_from_start = seconds_to_duration(float(t), Duration())
        points.append(pt)
    msg.points = points
    return msg


def trajectory_to_arrays(msg: JointTrajectory) -> tuple[np.ndarray, np.ndarray]:
    """JointTrajectory -> (q_rad (M, 7), time_from_start_s (M,)), for tests and tools."""
    q = np.array([list(p.positions) for p in msg.points], dtype=float).reshape(-1, len(msg.joint_names))
    t = np.array([p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec for p in msg.points])
    return q, t


def transform_to_matrix(transform: Transform) -> np.ndarray:
    """geometry_msgs/Transform (a TF lookup's) -> 4x4."""
    t, r = transform.translation, transform.rotation
    return pose_matrix([t.x, t.y, t.z], quat_to_matrix([r.x, r.y, r.z, r.w]))


def matrix_to_pose(T: np.ndarray, pose_msg: Pose) -> Pose:
    """4x4 -> geometry_msgs/Pose (for the CLI tools and tests)."""
    from ..kinematics.rotations import matrix_to_quat

    T = np.asarray(T, dtype=float)
    pose_msg.position.x, pose_msg.position.y, pose_msg.position.z = (float(v) for v in T[:3, 3])
    x, y, z, w = (float(v) for v in matrix_to_quat(T[:3, :3]))
    pose_msg.orientation.x, pose_msg.orientation.y, pose_msg.orientation.z, pose_msg.orientation.w = x, y, z, w
    return pose_msg


def path_message(Ts: np.ndarray, frame_id: str, stamp: Time, rate_hz: float) -> Path:
    """nav_msgs/Path of poses Ts (N, 4, 4); pose stamps start at `stamp` and step 1/rate_hz, all zero when
    rate_hz = 0 (the node then streams at its path_rate_hz). Integer nanoseconds, no float drift."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path

    if not np.isfinite(rate_hz) or rate_hz < 0:
        raise ValueError(f"rate_hz must be >= 0, got {rate_hz}")
    msg = Path()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    t0_ns = stamp_to_ns(stamp)
    poses = []
    for i, T in enumerate(np.asarray(Ts, dtype=float)):
        ps = PoseStamped()
        ps.header.frame_id = frame_id
        if rate_hz > 0:
            t_ns = t0_ns + int(round(i * 1e9 / rate_hz))
            ps.header.stamp = Time(sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)
        matrix_to_pose(T, ps.pose)
        poses.append(ps)
    msg.poses = poses
    return msg
