"""Rotation helpers at the edges: roll-pitch-yaw and quaternions (x, y, z, w) to matrices and back."""
from __future__ import annotations

import numpy as np


def rpy_to_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll): fixed-axis x-y-z, the ROS/URDF convention."""
    cr, sr = np.cos(roll_rad), np.sin(roll_rad)
    cp, sp = np.cos(pitch_rad), np.sin(pitch_rad)
    cy, sy = np.cos(yaw_rad), np.sin(yaw_rad)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


def quat_to_matrix(q_xyzw) -> np.ndarray:
    """Unit quaternion (x, y, z, w) to a rotation matrix. Raises on a zero or non-finite quaternion;
    the caller decides whether a non-unit one is acceptable (see normalize_quat)."""
    return unit_quats_to_matrices(normalize_quat(q_xyzw)[None])[0]


def unit_quats_to_matrices(q_xyzw: np.ndarray) -> np.ndarray:
    """(N, 4) unit quaternions (x, y, z, w) to (N, 3, 3) rotation matrices, not checked (see quat_to_matrix)."""
    x, y, z, w = (q_xyzw[:, i] for i in range(4))
    R = np.empty((len(q_xyzw), 3, 3))
    R[:, 0, 0], R[:, 0, 1], R[:, 0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)
    R[:, 1, 0], R[:, 1, 1], R[:, 1, 2] = 2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)
    R[:, 2, 0], R[:, 2, 1], R[:, 2, 2] = 2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)
    return R


def quat_norms(q_xyzw) -> np.ndarray:
    """(N,) norms of (N, 4) finite quaternions, 0 for a zero one. Through q / max|q|: (1e300, 1e300, 0, 0)
    squared overflows to inf, and q / inf is the zero quaternion."""
    q = np.asarray(q_xyzw, dtype=float).reshape(-1, 4)
    big = np.max(np.abs(q), axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(big > 0.0, big * np.linalg.norm(q / big[:, None], axis=1), 0.0)


def normalize_quat(q_xyzw) -> np.ndarray:
    q = np.asarray(q_xyzw, dtype=float).reshape(4)
    if not np.all(np.isfinite(q)):
        raise ValueError(f"quaternion is not finite: {q.tolist()}")
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise ValueError("quaternion has zero norm")
    return q / norm


def matrix_to_quat(R) -> np.ndarray:
    """Rotation matrix to a unit quaternion (x, y, z, w) with w >= 0 (Shepperd's branch choice)."""
    R = np.asarray(R, dtype=float)
    tr = R[0, 0] + R[1, 1] + R[2, 2]
    if tr > 0.0:
        s = 2.0 * np.sqrt(tr + 1.0)
        q = [(R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s, (R[2, 1] - R[1, 2]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s, (R[0, 2] - R[2, 0]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s, (R[1, 0] - R[0, 1]) / s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return -q if q[3] < 0 else q


def pose_matrix(position_m, R) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = np.asarray(R, dtype=float)
    T[:3, 3] = np.asarray(position_m, dtype=float).reshape(3)
    return T
