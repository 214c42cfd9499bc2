"""Damped least squares IK baseline (paper Table 8: lambda^2 = 0.1, 1000 iterations, eps = 1e-9),
written from the textbook update  dq = J^T (J J^T + lambda^2 I)^-1 e  with the geometric Jacobian
and e = [p_d - p ; log(R_d R^T)] in the base frame. Joint limits: each step is clipped to the limits.

Pure numpy, vectorised over the poses (all poses iterate together; converged ones are frozen), so
its time per pose is a batch figure, not a single-call latency.
"""
from __future__ import annotations

import time

import numpy as np

from ..kinematics.fk import dh_transform
from . import PeerResult, as_poses, seed_array


def rotation_log(R) -> np.ndarray:
    """Rotation vectors (axis * angle, angle in [0, pi]) of rotation matrices (..., 3, 3)."""
    R = np.asarray(R, dtype=float)
    skew = np.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    s2 = np.linalg.norm(skew, axis=-1)  # 2 sin(angle)
    c2 = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2] - 1.0  # 2 cos(angle)
    angle = np.arctan2(s2, c2)
    # angle / (2 sin angle) -> 1/2 as angle -> 0; use the series there to avoid 0/0.
    small = s2 < 1e-8
    scale = np.where(small, 0.5 + angle**2 / 12.0, angle / np.where(small, 1.0, s2))
    w = scale[..., None] * skew
    # Near pi the skew part vanishes: take the axis from the symmetric part, R + I = 2 a a^T.
    near_pi = (c2 < 0.0) & (s2 < 1e-6)
    if np.any(near_pi):
        B = 0.5 * (R[near_pi] + np.eye(3))
        k = np.argmax(np.diagonal(B, axis1=-2, axis2=-1), axis=-1)
        col = B[np.arange(len(B)), :, k]
        axis = col / np.linalg.norm(col, axis=-1, keepdims=True)
        # Sign of the axis from whatever skew part is left.
        sign = np.where(np.einsum("ij,ij->i", axis, skew[near_pi]) < 0.0, -1.0, 1.0)
        w[near_pi] = (sign * angle[near_pi])[:, None] * axis
    return w


def frames_and_jacobian(arm, q):
    """Flange pose (N, 4, 4) and geometric Jacobian (N, 6, 7) [linear; angular] in the base frame."""
    n = len(q)
    T = np.broadcast_to(np.eye(4), (n, 4, 4)).copy()
    z = np.empty((n, 7, 3))
    o = np.empty((n, 7, 3))
    d, alpha = arm.d_m, arm.alpha_rad
    for j in range(7):
        z[:, j], o[:, j] = T[:, :3, 2], T[:, :3, 3]  # joint j+1 turns about z of frame j
        T = T @ dh_transform(q[:, j], d[j], 0.0, alpha[j])
    p = T[:, None, :3, 3]
    J = np.empty((n, 6, 7))
    J[:, :3] = np.swapaxes(np.cross(z, p - o), 1, 2)
    J[:, 3:] = np.swapaxes(z, 1, 2)
    return T, J


def pose_residual(T_desired, T):
    """e (N, 6) = [p_d - p ; log(R_d R^T)], position and orientation error norms."""
    e_p = T_desired[:, :3, 3] - T[:, :3, 3]
    e_w = rotation_log(T_desired[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2))
    return np.concatenate([e_p, e_w], axis=1), np.linalg.norm(e_p, axis=1), np.linalg.norm(e_w, axis=1)


def solve_dls(arm, Ts, damping_sq: float = 0.1, max_iter: int = 1000, eps: float = 1e-9, seed=None,
              name: str | None = None) -> PeerResult:
    """DLS on every pose of Ts (N, 4, 4). ok: position error <= eps (m) and orientation error <= eps
    (rad) within max_iter iterations. Seeded at mid-limits unless `seed` ((7,) or (N, 7))."""
    if not (damping_sq > 0.0 and eps > 0.0) or int(max_iter) < 1:
        raise ValueError(f"need damping_sq > 0, eps > 0, max_iter >= 1; got {damping_sq}, {eps}, {max_iter}")
    Td = as_poses(Ts)
    n = len(Td)
    q = np.clip(seed_array(arm, seed, n), arm.lower_rad, arm.upper_rad)
    ok = np.zeros(n, dtype=bool)
    active = np.arange(n)
    damp = damping_sq * np.eye(6)
    t0 = time.perf_counter()
    for _ in range(int(max_iter) + 1):
        T, J = frames_and_jacobian(arm, q[active])
        e, pos_err, ang_err = pose_residual(Td[active], T)
        done = (pos_err <= eps) & (ang_err <= eps)
        ok[active[done]] = True
        keep = ~done
        active, J, e = active[keep], J[keep], e[keep]
        if len(active) == 0 or _ == int(max_iter):
            break
        y = np.linalg.solve(J @ np.swapaxes(J, 1, 2) + damp, e[..., None])
        dq = (np.swapaxes(J, 1, 2) @ y)[..., 0]
        q[active] = np.clip(q[active] + dq, arm.lower_rad, arm.upper_rad)
    seconds = time.perf_counter() - t0
    return PeerResult(name or f"DLS lambda^2={damping_sq:g}", q, ok, seconds)
