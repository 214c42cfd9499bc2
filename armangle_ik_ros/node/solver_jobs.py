"""The solver jobs the motion worker runs: in the solver child process (solver_process.py) by default, or
in its own thread. Plain, picklable arguments and results (dicts of numbers and arrays), one table (JOBS).
"""
from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np

from ..kinematics.arm import ArmModel


def _status_name(status) -> str:
    return getattr(status, "name", str(status))


def _intervals(domain) -> list[tuple[float, float]] | None:
    if domain is None:
        return None
    try:
        return [(float(lo), float(hi)) for lo, hi in domain.intervals]
    except (AttributeError, TypeError, ValueError):
        return None


def solve_pose_job(arm: ArmModel, T: np.ndarray, q_prev: np.ndarray | None,
                   config: tuple[int, int, int] | None, options: dict) -> dict:
    """solve() of one pose: ok, status (IKStatus name), message, q, psi, config, domain, solve_time_s."""
    from ..kinematics import solve

    t0 = time.perf_counter()
    res = solve(arm, T, q_prev=q_prev, config=config, **options)
    return {"ok": bool(res.ok), "status": _status_name(res.status), "message": str(res.message),
            "q": None if res.q is None else np.asarray(res.q, dtype=float),
            "psi": None if res.psi is None else float(res.psi),
            "config": None if res.config is None else tuple(int(c) for c in res.config),
            "domain": _intervals(res.domain), "solve_time_s": time.perf_counter() - t0}


def solve_path_job(arm: ArmModel, Ts: np.ndarray, q_start: np.ndarray | None, steps: np.ndarray,
                   v_max: np.ndarray, config: tuple[int, int, int] | None, options: dict) -> dict:
    """solve_path() of a whole path; the last point's psi and domain, and the path's step statistics."""
    from ..kinematics import solve_path

    t0 = time.perf_counter()
    # q_start sets the configuration and the least change for point 0; later points are windowed.
    path = solve_path(arm, Ts, q_start_rad=q_start, dt_s=steps, v_max_rad_s=v_max, config=config,
                      keep_domains=True, **options)
    q = np.asarray(path.q_rad, dtype=float).reshape(-1, 7)
    return {"ok": bool(path.ok), "status": _status_name(path.status), "message": str(path.message), "q": q,
            "psi_last": float(path.psi_rad[-1]) if len(q) else None,
            "domain_last": _intervals(path.domains[-1]) if path.domains else None,
            "config": None if path.config is None else tuple(int(c) for c in path.config),
            "failed_index": path.failed_index, "binding": [str(b) for b in path.binding],
            "config_changes": int(path.config_changes),
            "max_joint_step_rad": float(path.max_joint_step_rad), "max_step_ratio": float(path.max_step_ratio),
            "solve_time_s": time.perf_counter() - t0}


def time_path_job(q: np.ndarray, limits: tuple[np.ndarray, np.ndarray, np.ndarray], dt_s: float,
                  stamps_s: np.ndarray, policy: str, lower_rad: np.ndarray, upper_rad: np.ndarray) -> dict:
    """motion.time_path() of a solved joint path (TOPP-RA is Python-heavy: it runs here, off the node's GIL).
    ok, message, factor (the retime factor, also when rejected), path (SampledPath, when ok), time_s."""
    from ..motion import JointLimits, PathTimingError, time_path

    t0 = time.perf_counter()
    try:
        path = time_path(q, JointLimits(*limits), dt_s, time_s=stamps_s, policy=policy, lower_rad=lower_rad,
                         upper_rad=upper_rad)
    except PathTimingError as exc:
        return {"ok": False, "message": str(exc), "factor": exc.factor, "path": None,
                "leaves_limits": exc.leaves_limits, "too_long": exc.too_long, "time_s": time.perf_counter() - t0}
    if path.stamps_kept:
        message = "stamps kept"
    else:
        message = (f"stamps too fast for the velocity/acceleration limits: retimed to {path.duration_s:.3f} s, "
                   f"{path.retime_factor:.3f}x the stamped {path.stamped_duration_s:.3f} s")
    return {"ok": True, "message": message, "factor": path.retime_factor, "path": path,
            "time_s": time.perf_counter() - t0}


def warm_up(arm: ArmModel, options: dict, timing_in_background: bool = False) -> float:
    """Solve one pose and a two-point path, so that imports and any JIT compilation (the solver's optional
    numba kernels compile on first use, seconds on a fresh install) happen before the first target.
    With timing_in_background (in the solver process), the path timing's imports follow on a thread of their
    own. Returns the seconds it took."""
    t0 = time.perf_counter()
    T = _fk_mid(arm)
    solve_pose_job(arm, T, None, None, options)
    solve_path_job(arm, np.stack([T, T]), None, np.array([0.01, 0.01]), arm.velocity_limit_rad_s, None, options)
    if timing_in_background:
        # Import the path timing (scipy, toppra and the matplotlib it pulls in: seconds on
        # a busy machine) on a thread of its own, so that poses need not wait for it and a first path finds it
        # imported (or waits on the import lock until it is).
        threading.Thread(target=_warm_up_timing, args=(arm,), name="warm-up-timing", daemon=True).start()
    return time.perf_counter() - t0


def _warm_up_timing(arm: ArmModel) -> None:
    q = np.stack([arm.mid_rad, arm.mid_rad + 0.01, arm.mid_rad + 0.02])
    limits = (arm.velocity_limit_rad_s, arm.acceleration_limit_rad_s2, arm.jerk_limit_rad_s3)
    time_path_job(q, limits, 0.005, np.array([0.0, 1.0, 2.0]), "retime", arm.lower_rad, arm.upper_rad)
    import toppra  # noqa: F401 - not at the first path that needs retiming


def _fk_mid(arm: ArmModel) -> np.ndarray:
    from ..kinematics import forward_kinematics

    return forward_kinematics(arm, arm.mid_rad + 0.3 * arm.half_range_rad * np.array([1, .5, -1, 1, .5, -.5, 1]))


#: Job name -> function; the names are what MotionWorker sends to the solver process.
JOBS: dict[str, Callable[..., object]] = {"pose": solve_pose_job, "path": solve_path_job, "time_path": time_path_job,
                                          "warm_up": warm_up}
