"""EAIK (`pip install eaik`): compiled closed-form IK by subproblem decomposition, here with the redundancy
fixed (joint 3 held at q3_rad, the paper's theta3 = 0 reference plane by default). It returns all 8
branches of that one redundancy value, with no joint limits and no optimization: the speed reference for
what one closed-form evaluation of every branch costs. Of its branches we keep the first within the limits."""
from __future__ import annotations

import time

import numpy as np

from . import PeerResult, PeerUnavailable, as_poses


def _import_eaik():
    try:
        from eaik.IK_DH import DhRobot
    except ImportError as exc:
        raise PeerUnavailable("EAIK needs eaik: pip install eaik==1.2.2") from exc
    return DhRobot


def solve_eaik(arm, Ts, q3_rad: float = 0.0, name: str | None = None) -> PeerResult:
    """EAIK on each pose of Ts (N, 4, 4) with joint 3 fixed at q3_rad (DH of Table 1: alpha, a = 0, d)."""
    DhRobot = _import_eaik()
    T = as_poses(Ts)
    robot = DhRobot(np.asarray(arm.alpha_rad, dtype=float), np.zeros(7), np.asarray(arm.d_m, dtype=float),
                    fixed_axes=[(2, float(q3_rad))])
    n = len(T)
    out = [None] * n
    ik = robot.IK
    t0 = time.perf_counter()
    for i in range(n):
        out[i] = ik(T[i])
    seconds = time.perf_counter() - t0
    q = np.full((n, 7), np.nan)
    ok = np.zeros(n, dtype=bool)
    for i, sol in enumerate(out):
        if sol.num_solutions() == 0:
            continue
        Q = np.asarray(sol.Q, dtype=float).reshape(-1, 7)
        exact = ~np.asarray(sol.is_LS, dtype=bool).reshape(-1)
        inside = exact & np.all((Q >= arm.lower_rad) & (Q <= arm.upper_rad), axis=1)
        if inside.any():
            q[i] = Q[np.argmax(inside)]
            ok[i] = True
    return PeerResult(name or f"EAIK fixed q3={q3_rad:g}", q, ok, seconds)
