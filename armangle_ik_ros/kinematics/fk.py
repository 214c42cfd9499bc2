"""Forward kinematics of the SRS arm, standard DH (eq. 1-2), single and batched."""
from __future__ import annotations

import numpy as np

from .arm import ArmModel


def dh_transform(theta_rad, d_m: float, a_m: float, alpha_rad: float) -> np.ndarray:
    """Eq. 1 for one joint; theta may be an array (..., ) giving (..., 4, 4)."""
    theta = np.asarray(theta_rad, dtype=float)
    ct, st = np.cos(theta), np.sin(theta)
    ca, sa = np.cos(alpha_rad), np.sin(alpha_rad)
    T = np.zeros(theta.shape + (4, 4))
    T[..., 0, 0] = ct
    T[..., 0, 1] = -st * ca
    T[..., 0, 2] = st * sa
    T[..., 0, 3] = a_m * ct
    T[..., 1, 0] = st
    T[..., 1, 1] = ct * ca
    T[..., 1, 2] = -ct * sa
    T[..., 1, 3] = a_m * st
    T[..., 2, 1] = sa
    T[..., 2, 2] = ca
    T[..., 2, 3] = d_m
    T[..., 3, 3] = 1.0
    return T


def forward_kinematics(arm: ArmModel, q_rad) -> np.ndarray:
    """Eq. 2 with the tool frame T_0 = I: base -> flange pose. q (7,) -> (4,4); q (N,7) -> (N,4,4)."""
    q = np.asarray(q_rad, dtype=float)
    if q.shape[-1] != 7:
        raise ValueError(f"q_rad must end in 7 joints, got shape {q.shape}")
    d, alpha = arm.d_m, arm.alpha_rad
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    for j in range(7):
        T = T @ dh_transform(q[..., j], d[j], 0.0, alpha[j])
    return T


def joint_frames(arm: ArmModel, q_rad) -> np.ndarray:
    """Frames 0..7 of one configuration, (8, 4, 4): for plots of the arm (shoulder, elbow, wrist)."""
    q = np.asarray(q_rad, dtype=float).reshape(7)
    frames = [np.eye(4)]
    for j in range(7):
        frames.append(frames[-1] @ dh_transform(q[j], arm.d_m[j], 0.0, arm.alpha_rad[j]))
    return np.stack(frames)


def pose_error(T_desired, T_actual) -> tuple[np.ndarray, np.ndarray]:
    """Position error (m) and orientation error (rad, angle of R_d^T R) for poses (..., 4, 4)."""
    Td = np.asarray(T_desired, dtype=float)
    Ta = np.asarray(T_actual, dtype=float)
    pos = np.linalg.norm(Td[..., :3, 3] - Ta[..., :3, 3], axis=-1)
    Rerr = np.swapaxes(Td[..., :3, :3], -1, -2) @ Ta[..., :3, :3]
    # Angle from the skew part (accurate for tiny errors, where acos of the trace is not).
    skew = np.stack([Rerr[..., 2, 1] - Rerr[..., 1, 2], Rerr[..., 0, 2] - Rerr[..., 2, 0],
                     Rerr[..., 1, 0] - Rerr[..., 0, 1]], axis=-1)
    trace = Rerr[..., 0, 0] + Rerr[..., 1, 1] + Rerr[..., 2, 2]
    ang = np.arctan2(0.5 * np.linalg.norm(skew, axis=-1), 0.5 * (trace - 1.0))
    return pos, ang
