"""TRAC-IK through pytracik (`pip install pytracik`): the solver most ROS users reach for first."""
from __future__ import annotations

import time

import numpy as np

from . import PeerResult, PeerUnavailable, as_poses, seed_array
from .urdf import arm_to_urdf

SOLVE_TYPES = ("Speed", "Distance", "Manip1", "Manip2")


def matrix_to_quaternion_xyzw(R) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices (..., 3, 3), branch on the largest term
    (Shepperd) so that no branch divides by a small number."""
    R = np.asarray(R, dtype=float)
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    tr = m00 + m11 + m22
    cand = np.stack([tr, m00, m11, m22], axis=-1)
    k = np.argmax(cand, axis=-1)
    q = np.empty(R.shape[:-2] + (4,))
    # Each branch computes 4*q_big*q, then normalises.
    b = k == 0
    q[b] = np.stack([R[b, 2, 1] - R[b, 1, 2], R[b, 0, 2] - R[b, 2, 0], R[b, 1, 0] - R[b, 0, 1],
                     1.0 + tr[b]], axis=-1)
    b = k == 1
    q[b] = np.stack([1.0 + m00[b] - m11[b] - m22[b], R[b, 0, 1] + R[b, 1, 0], R[b, 0, 2] + R[b, 2, 0],
                     R[b, 2, 1] - R[b, 1, 2]], axis=-1)
    b = k == 2
    q[b] = np.stack([R[b, 0, 1] + R[b, 1, 0], 1.0 - m00[b] + m11[b] - m22[b], R[b, 1, 2] + R[b, 2, 1],
                     R[b, 0, 2] - R[b, 2, 0]], axis=-1)
    b = k == 3
    q[b] = np.stack([R[b, 0, 2] + R[b, 2, 0], R[b, 1, 2] + R[b, 2, 1], 1.0 - m00[b] - m11[b] + m22[b],
                     R[b, 1, 0] - R[b, 0, 1]], axis=-1)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def _import_pytracik():
    try:
        import pytracik
    except ImportError as exc:
        raise PeerUnavailable("TRAC-IK needs pytracik: pip install pytracik==0.0.3") from exc
    return pytracik


def solve_tracik(arm, Ts, eps: float = 1e-5, timeout_s: float = 0.005, seed=None,
                 solve_type: str = "Speed", name: str | None = None) -> PeerResult:
    """TRAC-IK on each pose of Ts (N, 4, 4), seeded at mid-limits unless `seed` ((7,) or (N, 7)).

    eps is TRAC-IK's own tolerance (per twist component, m and rad); timeout_s is per pose.
    Poses it fails on get NaN rows in q.
    """
    if solve_type not in SOLVE_TYPES:
        raise ValueError(f"solve_type must be one of {SOLVE_TYPES}, got {solve_type!r}")
    if not (eps > 0.0 and timeout_s > 0.0):
        raise ValueError(f"eps and timeout_s must be > 0, got {eps}, {timeout_s}")
    pytracik = _import_pytracik()
    T = as_poses(Ts)
    n = len(T)
    seeds = seed_array(arm, seed, n)
    solver = pytracik.TRAC_IK("base_link", "tool0", arm_to_urdf(arm), float(timeout_s), float(eps),
                              getattr(pytracik.SolveType, solve_type))
    if pytracik.get_num_joints(solver) != 7:
        raise PeerUnavailable("pytracik did not build a 7-joint chain from our URDF")
    # Conversion to its (x, y, z, qx, qy, qz, qw) input is glue, done before the clock starts.
    args = np.concatenate([T[:, :3, 3], matrix_to_quaternion_xyzw(T[:, :3, :3])], axis=1).tolist()
    ik = pytracik.ik
    out = [None] * n
    t0 = time.perf_counter()
    for i in range(n):
        out[i] = ik(solver, seeds[i], *args[i])
    seconds = time.perf_counter() - t0
    res = np.asarray(out, dtype=float)
    # CartToJnt returns the number of solutions found (> 0) or a negative error code.
    ok = res[:, 0] > 0
    q = res[:, 1:8].copy()
    q[~ok] = np.nan
    return PeerResult(name or f"TRAC-IK eps={eps:g}", q, ok, seconds)
