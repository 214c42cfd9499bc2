"""Paths: configuration continuity and per-step joint velocity windows (beyond the paper, Sec. 7.5).

Every point after the first keeps the previous point's configuration (lambda2, lambda4, lambda6) and is
solved with the minimum-joint-change term towards the previous solution. The velocity bound is part of
the feasible domain: each joint's window [q_prev - v_max dt, q_prev + v_max dt], intersected with its
limits, is a joint interval like any other and maps to psi through the same closed forms (Tables 2-4).
If no continuation exists the path stops there, with the point index, instead of jumping branch.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .arm import ArmModel
from .arm_angle import ALL_CONFIGS, config_of
from .solver import IKStatus, solve


@dataclass
class PathResult:
    ok: bool
    status: IKStatus
    q_rad: np.ndarray                 # (M, 7) solved prefix (M = N when ok)
    psi_rad: np.ndarray               # (M,)
    config: tuple | None
    failed_index: int | None = None
    message: str = ""
    config_changes: int = 0
    max_joint_step_rad: float = 0.0   # largest |q[k] - q[k-1]| over joints and steps
    max_step_ratio: float = 0.0       # largest |dq| / (v_max dt) over joints and steps (<= 1 when ok)
    solve_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    domains: list = field(default_factory=list)  # FeasibleDomain per solved point (velocity windows included)


def _durations(dt_s, n_points: int) -> np.ndarray:
    dt = np.broadcast_to(np.asarray(dt_s, dtype=float), (n_points,)).copy()
    if not np.all(np.isfinite(dt)) or np.any(dt[1:] <= 0.0):
        raise ValueError("dt_s must be finite and > 0 for every step")
    return dt


def solve_path(arm: ArmModel, Ts, q_start_rad=None, dt_s=0.01, v_max_rad_s=None, config=None,
               window_first: bool = False, keep_domains: bool = False, **options) -> PathResult:
    """Solve poses Ts (N, 4, 4) in sequence, in one configuration, within per-step velocity windows.

    dt_s: duration of each step (float or (N,)); dt_s[k] is the time from point k-1 to point k.
    q_start_rad: current joints; the first point is scored with the least change from it (and, with
    window_first=True, must lie within v_max * dt_s[0] of it).
    v_max_rad_s: (7,) or None for arm.velocity_limit_rad_s.
    config: force a configuration for the whole path. With None, the configurations are tried in the order
    of their objective at the first point, and the first one that carries through the whole path is kept
    (a configuration is only left for another before the motion starts, never along it). If none does,
    the result is the one that got furthest, with the index of the point where it stopped.
    """
    Ts = np.asarray(Ts, dtype=float)
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4) or len(Ts) == 0:
        raise ValueError(f"Ts must be (N, 4, 4) with N >= 1, got {Ts.shape}")
    dt = _durations(dt_s, len(Ts))
    v_max = arm.velocity_limit_rad_s if v_max_rad_s is None else np.broadcast_to(
        np.asarray(v_max_rad_s, dtype=float), (7,))
    if not np.all(np.isfinite(v_max)) or np.any(v_max <= 0.0):
        raise ValueError("v_max_rad_s must be finite and > 0 for every joint")
    q_start = None if q_start_rad is None else np.asarray(q_start_rad, dtype=float).reshape(7)
    run = lambda cfg: _run_path(arm, Ts, q_start, dt, v_max, cfg, window_first, keep_domains, options)  # noqa: E731
    if config is not None:
        return run(tuple(int(c) for c in config))
    lo = hi = None
    if q_start is not None and window_first:
        lo, hi = q_start - v_max * dt[0], q_start + v_max * dt[0]
    first = solve(arm, Ts[0], q_prev=q_start, lower_rad=lo, upper_rad=hi, **options)
    ranked = []
    for cfg in ALL_CONFIGS:
        cfg = tuple(int(c) for c in cfg)
        if cfg in first.domains and first.domains[cfg].empty:
            continue
        r = solve(arm, Ts[0], q_prev=q_start, config=cfg, lower_rad=lo, upper_rad=hi, **options)
        if r.ok:
            ranked.append((r.objective, cfg))
    if not ranked:
        return _result(False, first.status, [], [], None, 0, f"point 0: {first.message}", dt, v_max, [], [], 0.0)
    furthest = None
    for _, cfg in sorted(ranked):
        result = run(cfg)
        if result.ok:
            return result
        if furthest is None or result.failed_index > furthest.failed_index:
            furthest = result
    furthest.message += f" (all {len(ranked)} configurations feasible at point 0 were tried)"
    return furthest


def _run_path(arm, Ts, q_start, dt, v_max, config, window_first, keep_domains, options) -> PathResult:
    q_prev = q_start
    qs, psis, times, domains = [], [], [], []
    max_ratio = 0.0
    for k in range(len(Ts)):
        lo = hi = None
        if q_prev is not None and (k > 0 or window_first):
            lo = q_prev - v_max * dt[k]
            hi = q_prev + v_max * dt[k]
        t0 = time.perf_counter()
        res = solve(arm, Ts[k], q_prev=q_prev, config=config, lower_rad=lo, upper_rad=hi, **options)
        times.append(time.perf_counter() - t0)
        if not res.ok:
            why = res.message
            if res.status == IKStatus.JOINT_LIMITS and lo is not None:
                why = (f"no continuation in configuration {config} within the joint limits and the velocity "
                       f"window v_max*dt ({dt[k]:.4g} s): {res.message}")
            return _result(False, res.status, qs, psis, config, k, f"point {k}: {why}", dt, v_max,
                           times, domains, max_ratio)
        if q_prev is not None and k > 0:
            max_ratio = max(max_ratio, float(np.max(np.abs(res.q - q_prev) / (v_max * dt[k]))))
        q_prev = res.q
        qs.append(res.q)
        psis.append(res.psi)
        if keep_domains:
            domains.append(res.domain)
    return _result(True, IKStatus.OK, qs, psis, config, None, f"{len(Ts)} points solved", dt, v_max,
                   times, domains, max_ratio)


def _result(ok, status, qs, psis, config, failed, message, dt, v_max, times, domains, max_ratio):
    q = np.array(qs).reshape(-1, 7)
    steps = np.abs(np.diff(q, axis=0)) if len(q) > 1 else np.zeros((0, 7))
    cfgs = config_of(q) if len(q) else np.zeros((0, 3))
    changes = int(np.sum(np.any(cfgs[1:] != cfgs[:-1], axis=1))) if len(q) > 1 else 0
    return PathResult(ok, status, q, np.array(psis), config, failed, message, changes,
                      float(steps.max()) if steps.size else 0.0, max_ratio, np.array(times), domains)
