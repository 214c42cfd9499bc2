"""Arm-angle parameterization (Sections 3-4): the theta3 = 0 reference plane, the coefficient matrices
A, B, C of eq. 17 and 25, and the joints as closed-form functions of psi (eq. 8, 21-23, 29-31).

Everything is batched over a leading axis P of "problems" (a pose with a fixed lambda4), so that one pose
and a thousand poses run the same code.

Derivation notes (checked against forward kinematics in test_kinematics.py):
- With Table 1, R03 = Rz(t1) Ry(t2) Rz(t3) Rx(-pi/2) and R47 = Rz(t5) Ry(t6) Rz(t7), i.e. ZYZ Euler
  angles; eq. 18-20 and 26-28 are the ZYZ extraction from the entries of these matrices.
- |p_SW|^2 = d_SE^2 + d_EW^2 + 2 d_SE d_EW cos(t4), so eq. 8 is t4 = lambda4 * acos(c4) after wrapping.
- Reference plane (theta3 = 0): p_SW = Rz(t1) Ry(t2) [d_EW sin t4, 0, d_SE + d_EW cos t4]^T, which gives
  t1 and t2 directly and avoids eq. 12's division by sin(t4) (the stretched-elbow singularity).
"""
from __future__ import annotations

import numpy as np

from .arm import ArmModel

# The row layout and the tolerances live in constants.py (both back ends read them); re-exported here.
from .constants import (  # noqa: F401
    AXIS_TOL_M,
    CS2,
    CS6,
    FD1,
    FD3,
    FD5,
    FD7,
    FN1,
    FN3,
    FN5,
    FN7,
    N_ROWS,
    REACH_TOL,
    SD13,
    SD57,
    SHOULDER_TOL_M,
    SINGULAR_SIN,
    SN13,
    SN57,
)


def _skew(u):
    """[u x] for u (..., 3)."""
    z = np.zeros(u.shape[:-1])
    return np.stack([
        np.stack([z, -u[..., 2], u[..., 1]], -1),
        np.stack([u[..., 2], z, -u[..., 0]], -1),
        np.stack([-u[..., 1], u[..., 0], z], -1),
    ], -2)


def _rz(t):
    c, s = np.cos(t), np.sin(t)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.stack([np.stack([c, -s, z], -1), np.stack([s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _ry(t):
    c, s = np.cos(t), np.sin(t)
    z, o = np.zeros_like(t), np.ones_like(t)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


_RX_MINUS_HALF_PI = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
_RX_PLUS_HALF_PI = _RX_MINUS_HALF_PI.T


def wrist_geometry(arm: ArmModel, T) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Eq. 5-8 for poses T (N, 4, 4): returns p_SW (N, 3), |p_SW| (N,), cos(t4) unclipped (N,)."""
    T = np.asarray(T, dtype=float)
    p_w = T[:, :3, 3] - arm.d_wt_m * T[:, :3, 2]                      # eq. 6
    p_sw = p_w - np.array([0.0, 0.0, arm.d_bs_m])                      # eq. 7
    dist = np.linalg.norm(p_sw, axis=1)
    cos_t4 = (dist ** 2 - arm.d_se_m ** 2 - arm.d_ew_m ** 2) / (2.0 * arm.d_se_m * arm.d_ew_m)
    return p_sw, dist, cos_t4


def coefficients(arm: ArmModel, T, lambda4) -> tuple[np.ndarray, np.ndarray]:
    """Coefficient tensor for poses T (P, 4, 4) and elbow branches lambda4 (P,).

    Returns (K (P, 14, 3), theta4 (P,)). Rows of K give, as a sin(psi) + b cos(psi) + c:
    numerator/denominator of the tangent-type joints 1, 3, 5, 7 (eq. 18, 20, 26, 28), the cosine of
    the cosine-type joints 2 and 6 (eq. 19, 27), and numerator/denominator of t1 + t3 and t5 + t7
    (well conditioned where t2 or t6 is near 0, where t1, t3 or t5, t7 alone are not).
    Poses must be reachable (callers check wrist_geometry first); cos(t4) is clipped to [-1, 1].
    """
    T = np.asarray(T, dtype=float)
    lambda4 = np.asarray(lambda4, dtype=float)
    p_sw, dist, cos_t4 = wrist_geometry(arm, T)
    theta4 = lambda4 * np.arccos(np.clip(cos_t4, -1.0, 1.0))           # eq. 8
    # Reference plane theta3 = 0 (eq. 11-15, derived in closed form, see module notes).
    vx = arm.d_ew_m * np.sin(theta4)
    vz = arm.d_se_m + arm.d_ew_m * np.cos(theta4)
    rho = np.hypot(p_sw[:, 0], p_sw[:, 1])
    # atan2 is exact for any rho > 0, however small: a reference t1 = 0 near the axis would tilt the
    # reference plane off the wrist by up to rho (a position error of up to 2 rho in the answer).
    t1_ref = np.where(rho > 0.0, np.arctan2(p_sw[:, 1], p_sw[:, 0]), 0.0)
    t2_ref = np.arctan2(rho, p_sw[:, 2]) - np.arctan2(vx, vz)
    R03_ref = _rz(t1_ref) @ _ry(t2_ref) @ _RX_MINUS_HALF_PI
    u = p_sw / np.maximum(dist, SHOULDER_TOL_M)[:, None]
    U = _skew(u)
    As = U @ R03_ref                                                   # eq. 17
    Bs = -(U @ U) @ R03_ref
    Cs = (u[:, :, None] * u[:, None, :]) @ R03_ref
    R34 = _rz(theta4) @ _RX_PLUS_HALF_PI
    R07 = T[:, :3, :3]
    R34t = np.swapaxes(R34, 1, 2)
    Aw = R34t @ np.swapaxes(As, 1, 2) @ R07                            # eq. 25
    Bw = R34t @ np.swapaxes(Bs, 1, 2) @ R07
    Cw = R34t @ np.swapaxes(Cs, 1, 2) @ R07
    S = np.stack([As, Bs, Cs], axis=-1)  # (P, 3, 3, 3): entry (i, j) -> (a, b, c)
    W = np.stack([Aw, Bw, Cw], axis=-1)
    K = np.empty((T.shape[0], N_ROWS, 3))
    K[:, FN1] = -S[:, 1, 1]            # eq. 18: sin t1 ~ -r22
    K[:, FD1] = -S[:, 0, 1]            #         cos t1 ~ -r12
    K[:, CS2] = -S[:, 2, 1]            # eq. 19
    K[:, FN3] = S[:, 2, 2]             # eq. 20: sin t3 ~ r33
    K[:, FD3] = -S[:, 2, 0]            #         cos t3 ~ -r31
    # (1 + cos t2) * (sin, cos)(t1 + t3) from M = R03 Rx(pi/2) = Rz Ry Rz: (M21 - M12, M11 + M22)
    K[:, SN13] = S[:, 1, 0] - S[:, 0, 2]
    K[:, SD13] = S[:, 0, 0] + S[:, 1, 2]
    K[:, FN5] = W[:, 1, 2]             # eq. 26
    K[:, FD5] = W[:, 0, 2]
    K[:, CS6] = W[:, 2, 2]             # eq. 27
    K[:, FN7] = W[:, 2, 1]             # eq. 28
    K[:, FD7] = -W[:, 2, 0]
    K[:, SN57] = W[:, 1, 0] - W[:, 0, 1]
    K[:, SD57] = W[:, 0, 0] + W[:, 1, 1]
    return K, theta4


def evaluate_rows(K, psi, rows=None) -> np.ndarray:
    """Rows of K at arm angles psi (P, M) -> (P, R, M)."""
    Kr = K if rows is None else K[:, rows]
    return (Kr[:, :, 0, None] * np.sin(psi)[:, None, :] + Kr[:, :, 1, None] * np.cos(psi)[:, None, :]
            + Kr[:, :, 2, None])


def _wrap(angle):
    return (angle + np.pi) % (2.0 * np.pi) - np.pi


def joints_from_coefficients(K, theta4, lambda2, lambda6, psi, precise=True,
                             return_flags=False) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """Joint angles (P, M, 7) at psi (P, M) for configurations lambda2, lambda6 (P,) (eq. 21-23, 29-31).

    precise=True recomputes t1 from the well-conditioned t1 + t3 (and t7 from t5 + t7) where cos t2 > 0
    (cos t6 > 0): near t2 = 0 the atan2 of eq. 21 divides rounding noise by sin t2.
    return_flags=True also returns the singular-fallback flags (P, M): 1 shoulder, 2 wrist (as the kernel's
    joints_one).
    """
    V = evaluate_rows(K, psi)
    l2 = np.asarray(lambda2, dtype=float)[:, None]
    l6 = np.asarray(lambda6, dtype=float)[:, None]
    c2 = np.clip(V[:, CS2], -1.0, 1.0)
    c6 = np.clip(V[:, CS6], -1.0, 1.0)
    t1 = np.arctan2(l2 * V[:, FN1], l2 * V[:, FD1])
    t3 = np.arctan2(l2 * V[:, FN3], l2 * V[:, FD3])
    t5 = np.arctan2(l6 * V[:, FN5], l6 * V[:, FD5])
    t7 = np.arctan2(l6 * V[:, FN7], l6 * V[:, FD7])
    s2 = np.hypot(V[:, FN1], V[:, FD1])  # |sin t2|
    s6 = np.hypot(V[:, FN5], V[:, FD5])  # |sin t6|
    if precise:
        s13 = np.arctan2(V[:, SN13], V[:, SD13])
        s57 = np.arctan2(V[:, SN57], V[:, SD57])
        t1 = np.where(c2 > 0.0, _wrap(s13 - t3), t1)
        t7 = np.where(c6 > 0.0, _wrap(s57 - t5), t7)
        # acos loses half the digits near 0; |sin t2| = hypot of eq. 18's terms does not.
        t2 = l2 * np.arctan2(s2, V[:, CS2])
        t6 = l6 * np.arctan2(s6, V[:, CS6])
    else:
        t2 = l2 * np.arccos(c2)
        t6 = l6 * np.arccos(c6)
    # Fallback at the shoulder (wrist) singularity t2 = 0 (t6 = 0): axes 1 and 3 (5 and 7) align and
    # eq. 21/23 (29/31) are 0/0; only t1 + t3 (t5 + t7) is defined. Put it all on t1 (t7), t3 = 0 (t5 = 0).
    sing2 = (s2 < SINGULAR_SIN) & (c2 > 0.0)
    sing6 = (s6 < SINGULAR_SIN) & (c6 > 0.0)
    if np.any(sing2):
        t3 = np.where(sing2, 0.0, t3)
        t1 = np.where(sing2, np.arctan2(V[:, SN13], V[:, SD13]), t1)
    if np.any(sing6):
        t5 = np.where(sing6, 0.0, t5)
        t7 = np.where(sing6, np.arctan2(V[:, SN57], V[:, SD57]), t7)
    q = np.stack([t1, t2, t3, np.broadcast_to(np.asarray(theta4)[:, None], t1.shape), t5, t6, t7], axis=-1)
    if return_flags:
        return q, sing2.astype(np.int64) | (2 * sing6.astype(np.int64))
    return q


def arm_angle_of(K, q_rad) -> np.ndarray:
    """The arm angle (P,) whose elbow is nearest that of joints q_rad (P, 7), for coefficients K (P, 14, 3).

    The upper arm's direction is e(psi) = (FD1, FN1, CS2)(psi) = (cos t1 sin t2, sin t1 sin t2, cos t2),
    the same for both lambda2; e(psi) . e_q = A sin psi + B cos psi + C is largest at atan2(A, B). Exact
    (to rounding) when q_rad solves the pose: then q_rad's own arm angle, in closed form.
    """
    q = np.asarray(q_rad, dtype=float)
    s2 = np.sin(q[:, 1])
    e = np.stack([np.cos(q[:, 0]) * s2, np.sin(q[:, 0]) * s2, np.cos(q[:, 1])], axis=-1)
    rows = K[:, [FD1, FN1, CS2], :]
    a = np.einsum("pi,pi->p", rows[:, :, 0], e)
    b = np.einsum("pi,pi->p", rows[:, :, 1], e)
    return np.arctan2(a, b)


def split_pair(total_rad, ref_a_rad, ref_b_rad, half_a, half_b) -> tuple[np.ndarray, np.ndarray]:
    """Split t_a + t_b = total (mod 2 pi) nearest a reference (ref_a, ref_b) in the normalized metric:
    minimizes ((t_a - ref_a)/half_a)^2 + ((t_b - ref_b)/half_b)^2. Used where only the sum is defined
    (t2 = 0 or t6 = 0). Both results wrapped to [-pi, pi]."""
    delta = _wrap(np.asarray(total_rad, dtype=float) - ref_a_rad - ref_b_rad)
    wa = half_a * half_a / (half_a * half_a + half_b * half_b)
    return _wrap(ref_a_rad + wa * delta), _wrap(ref_b_rad + (1.0 - wa) * delta)


def joints_at(arm: ArmModel, T, psi, config) -> np.ndarray:
    """The seven joints (rad) for pose T (4, 4), arm angle psi (rad, scalar or (M,)) and a global
    configuration config = (lambda2, lambda4, lambda6), each +-1. Eq. 5-31.

    Raises ValueError if the wrist is out of reach, or for a pose or arm angle that is not finite (they gave NaN
    joints silently). The joints are returned whether or not they lie within the arm's limits (see
    feasible_arm_angles for that).
    """
    T = np.asarray(T, dtype=float).reshape(1, 4, 4)
    if not np.all(np.isfinite(T)):
        raise ValueError("the pose T must be finite")
    if not np.all(np.isfinite(np.asarray(psi, dtype=float))):
        raise ValueError(f"psi must be finite arm angles (rad), got {psi!r}")
    l2, l4, l6 = _check_config(config)
    _, _, cos_t4 = wrist_geometry(arm, T)
    if abs(cos_t4[0]) > 1.0 + REACH_TOL:
        raise ValueError(f"wrist out of reach (cos theta4 = {cos_t4[0]:.6g})")
    K, theta4 = coefficients(arm, T, np.array([l4]))
    psi_arr = np.atleast_1d(np.asarray(psi, dtype=float))
    q = joints_from_coefficients(K, theta4, np.array([l2]), np.array([l6]), psi_arr[None, :])[0]
    return q[0] if np.ndim(psi) == 0 else q


def _check_config(config) -> tuple[int, int, int]:
    """(lambda2, lambda4, lambda6) as ints; each must be exactly +1 or -1 (1.9 is an error, not 1)."""
    try:
        values = list(config)
    except TypeError as exc:
        raise ValueError(f"config must be three values (lambda2, lambda4, lambda6), got {config!r}") from exc
    if len(values) != 3:
        raise ValueError(f"config must be three values (lambda2, lambda4, lambda6), got {config!r}")
    out = []
    for v in values:
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)) \
                or v not in (-1, 1):
            raise ValueError(f"each lambda must be exactly +1 or -1, got {config!r}")
        out.append(int(v))
    return out[0], out[1], out[2]


def config_of(q_rad) -> tuple[int, int, int] | np.ndarray:
    """Eq. 3: (lambda2, lambda4, lambda6) of joint vectors (..., 7)."""
    q = np.asarray(q_rad, dtype=float)
    return tuple(int(v) for v in np.where(q[..., [1, 3, 5]] >= 0.0, 1, -1)) if q.ndim == 1 else \
        np.where(q[..., [1, 3, 5]] >= 0.0, 1, -1)


# All eight global configurations, in a fixed order.
ALL_CONFIGS = np.array([(l2, l4, l6) for l2 in (1, -1) for l4 in (1, -1) for l6 in (1, -1)])
