"""Paths: one configuration, joint limits and per-step velocity windows, searched globally (beyond the
paper, Sec. 7.5: configuration continuity, varying orientation, velocity limits).

solve_path(arm, Ts, ...) looks for a motion: arm angles psi_0 .. psi_{N-1} in one configuration
(lambda2, lambda4, lambda6) such that every q_k = q_k(psi_k) is within the joint limits (the +-pi cut of
the tangent-type joints is a limit: a joint never turns through it) and every joint changes by at most
v_max dt_k from point k-1 to point k. It searches the whole (point, psi) plane of each configuration:

- forward, a Viterbi recursion over a layered graph of candidate arm angles per point (path_graph.py):
  a uniform psi grid, plus the exact ends of each point's feasible domain and of the velocity windows of
  the reachable set's frontier (closed forms, Tables 2-4 with the window as the joint interval), plus,
  where the grid loses the reachable set, the exact windows of every reachable candidate; an edge is a
  step checked on the joints themselves;
- backward, the best path by the objective: the sum over the points of beta ||x|| (eq. 46-47, distance
  to the limits) and over the steps of gamma * mean_j (dq_j / (v_max_j min(dt, STEP_COST_DT_CAP_S)))^2
  (smoothness: 1 for a step at full speed on every joint at 20 Hz or faster; for slower stamps a joint step
  keeps its cost rather than fade with dt); then the same on two finer tubes around that path (1/8 and 1/64 of the
  grid step), which smooths out the grid's quantization and is never worse.

Guarantee. Every returned motion is verified: forward kinematics, limits, windows (a step is at most
v_max dt - 1e-12 rad, joint by joint) and the configuration. Completeness, up to the grid: with
h = 2 pi / 4096 (1.5 mrad, GRID_LEVELS[-1]), if a motion exists that stays a motion when each of its arm
angles is moved anywhere within h/2 (every such arm angle feasible, every step between such arm angles of
consecutive points within the windows), solve_path finds one; coarser grids (GRID_LEVELS) are tried first.
Motions along the edge of what is reachable (a joint at its limit, a step at v_max dt, a single admissible
arm angle) are followed by the exact candidates rather than by the grid: that is how the knife-edge eq. 55
circle (a single arm angle at its last point) and windows 0.05 % above a motion are carried.
Failure. Each configuration that the search cannot carry is run through an over-approximation on the
grid's cells (exact joint ranges per cell, cells split at the +-pi cut, windows widened by the ranges):
where a layer of it is empty, no motion of that configuration gets further (proven=True, at any grid).
Otherwise the failure says "none found at grid h, not proven". The binding joints (limit or window) are
those whose constraint, left out alone, lets the search pass the point; where no single one does, those
that block every step.

Start: with q_start_rad and window_first=True point 0 lies within v_max dt_s[0] of q_start_rad; with
q_start_rad alone point 0 is free but scored with gamma ||(q_0 - q_start) / half range||.
"""
from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from . import path_graph
from .arm import ArmModel, real_values
from .arm_angle import ALL_CONFIGS, coefficients, config_of, joints_from_coefficients, split_pair, wrist_geometry
from .constants import Q_PREV_MAX_ABS_RAD
from .feasibility import touch_roots
from .fk import forward_kinematics, pose_error
from .solver import IKStatus, SolveOptions, feasible_arm_angles, solve

# Grid sizes (arm angles per point) tried in turn, coarse to fine; the last sets the resolution.
GRID_LEVELS = (128, 512, 4096)
# Frontier candidates whose exact windows are computed per point, at most (evenly chosen when more).
MAX_FRONTIER = 16
# Reachable candidates whose exact windows are computed where the grid loses the reachable set, at most.
MAX_RESCUE = 512
# Refinement passes after the grid: (spacing as a fraction of the grid step, candidates on each side).
REFINE = ((1.0 / 8.0, 6), (1.0 / 64.0, 6))
# Points per block of grid joints evaluated at once (memory: block x M x 7 doubles).
BLOCK_POINTS = 64
# The step cost is scaled by v_max * min(dt, this): with steps slower than this the cost of a joint step no longer
# fades with dt (scaled by the whole window, a path stamped 1 s apart swung the elbow 0.89 rad between poses whose
# own joints step 0.016 rad: the configuration objective alone chose each point).
STEP_COST_DT_CAP_S = 0.05
_JOINT = ("joint 1", "joint 2", "joint 3", "joint 4", "joint 5", "joint 6", "joint 7")


@dataclass
class PathAttempt:
    """What the search found in one configuration.

    failed_index: first point the search reached no candidate of (None: it carried the path);
    proven: True when the over-approximation shows that no motion of this configuration carries the path,
    with proof_index the first point that none reaches (>= failed_index; equal when the search's stop is
    exact), False when none was found at resolution_rad but one is not excluded; binding: the joints
    whose limit or window blocks at failed_index (each one, left out alone, lets the search pass it; or,
    where none does alone, those that block every step).
    """

    config: tuple
    failed_index: int | None
    proven: bool
    resolution_rad: float
    binding: list = field(default_factory=list)
    message: str = ""
    prefix: tuple | None = field(default=None, repr=False, compare=False)  # (psi, q) up to failed_index - 1
    proof_index: int | None = None
    #: no arm angle of this configuration is within the joint limits at failed_index (windows aside)
    domain_empty: bool = False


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
    solve_time_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # wall time spent per point
    domains: Sequence = field(default_factory=list)  # FeasibleDomain per solved point (velocity windows included),
    #                                                  with keep_domains; computed when read
    # Why, when it fails (and what was tried when it succeeds):
    attempts: list = field(default_factory=list)     # PathAttempt per configuration tried, in order
    binding: list = field(default_factory=list)      # the failure's binding joints, limits, windows
    proven_infeasible: bool = False   # the over-approximation shows that no motion reaches failed_index
    resolution_rad: float = float("nan")             # grid step of the last search
    backend: str = ""                 # "numba" or "numpy"
    #: points whose rotation was not orthonormal to rounding (within the validity check): solved for their
    #: nearest rotation (SVD projection), as solve() does; errors are against that
    rotations_projected: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))

    @property
    def configs_tried(self) -> list:
        return [a.config for a in self.attempts]


class _WindowedDomains(Sequence):
    """FeasibleDomain of each solved point under the limits and its velocity window, computed on access."""

    def __init__(self, arm, Ts, q, config, q_start, window_first, w):
        self._args = (arm, Ts, q, config, q_start, window_first, w)
        self._cache = {}

    def __len__(self):
        return len(self._args[2])

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        n = len(self)
        k = k + n if k < 0 else k
        if not 0 <= k < n:
            raise IndexError(k)
        if k not in self._cache:
            arm, Ts, q, config, q_start, window_first, w = self._args
            prev = q[k - 1] if k > 0 else (q_start if window_first else None)
            lo = hi = None
            if prev is not None:
                lo, hi = prev - w[k], prev + w[k]
            self._cache[k] = feasible_arm_angles(arm, Ts[k], config, lower_rad=lo, upper_rad=hi)
        return self._cache[k]


def _durations(dt_s, n_points: int) -> np.ndarray:
    arr = real_values(dt_s, "dt_s")
    if arr.ndim > 1 or (arr.ndim == 1 and arr.shape != (n_points,)):
        raise ValueError(f"dt_s must be one duration or {n_points} (one per point), got shape {arr.shape}")
    dt = np.broadcast_to(arr, (n_points,)).copy()
    # dt_s[0] (from q_start to point 0) is only used with window_first, and may be 0 otherwise; never negative.
    if not np.all(np.isfinite(dt)) or np.any(dt[1:] <= 0.0) or dt[0] < 0.0:
        raise ValueError("dt_s must be finite and > 0 for every step (dt_s[0] >= 0)")
    return dt


def _kernels(backend: str):
    """The kernel module and its name: the compiled twin when numba is there (and not refused)."""
    from . import _path_fast

    if backend not in ("auto", "numba", "numpy"):
        raise ValueError(f"backend must be 'auto', 'numba' or 'numpy', got {backend!r}")
    if backend == "numba" and not _path_fast.AVAILABLE:
        raise RuntimeError("backend='numba' requested, but numba is not installed or ARMANGLE_IK_NO_NUMBA=1")
    if backend != "numpy" and _path_fast.AVAILABLE:
        return _path_fast, "numba"
    return path_graph, "numpy"


def solve_path(arm: ArmModel, Ts, q_start_rad=None, dt_s=0.01, v_max_rad_s=None, config=None,
               window_first: bool = False, keep_domains: bool = False, **options) -> PathResult:
    """Solve poses Ts (N, 4, 4) as one continuous motion: one configuration, joint limits, velocity windows.

    dt_s: duration of each step (float or (N,)); dt_s[k] is the time from point k-1 to point k.
    q_start_rad: current joints; point 0 is scored with the least change from it and, with
    window_first=True, must lie within v_max * dt_s[0] of it.
    v_max_rad_s: (7,) or None for arm.velocity_limit_rad_s.
    config: force a configuration for the whole path. With None, the configurations are tried in the order
    of their objective at point 0 and the first that carries the whole path is kept (a configuration is
    never left along the path). If none does, the result is the one that got furthest, with the point
    where it stopped, and `attempts` says why for every configuration.
    options: the solver's options (SolveOptions: beta, gamma weigh the path objective; pos_tol_m and
    rot_tol_rad the forward-kinematics check) and backend ("auto", "numba", "numpy").
    Search, guarantee and failure analysis: see the module docstring.
    """
    t_start = time.perf_counter()
    options = dict(options)
    backend = options.pop("backend", "auto")
    solve_options = dict(options)
    if "backend" in SolveOptions.__dataclass_fields__:
        solve_options["backend"] = backend
    opts = SolveOptions(**solve_options)
    kern, backend_name = _kernels(backend)
    if backend_name == "numba":
        _warm_up_numba()
    if np.iscomplexobj(Ts):
        raise ValueError("Ts must be real poses, got a complex array")
    Ts = np.asarray(Ts, dtype=float)
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4) or len(Ts) == 0:
        raise ValueError(f"Ts must be (N, 4, 4) with N >= 1, got {Ts.shape}")
    Ts, projected = _project_rounded_rotations(Ts)
    N = len(Ts)
    dt = _durations(dt_s, N)
    if v_max_rad_s is None:
        v_max = arm.velocity_limit_rad_s
    else:
        v_arr = real_values(v_max_rad_s, "v_max_rad_s")
        if v_arr.ndim > 1 or (v_arr.ndim == 1 and v_arr.shape != (7,)):
            raise ValueError(f"v_max_rad_s must be one value or 7 (one per joint), got shape {v_arr.shape}")
        v_max = np.broadcast_to(v_arr, (7,))
    if not np.all(np.isfinite(v_max)) or np.any(v_max <= 0.0):
        raise ValueError("v_max_rad_s must be finite and > 0 for every joint")
    q_start = None if q_start_rad is None else real_values(q_start_rad, "q_start_rad")
    if q_start is not None and (q_start.shape != (7,) or not np.all(np.abs(q_start) <= Q_PREV_MAX_ABS_RAD)):
        raise ValueError(f"q_start_rad must be 7 finite joint angles within +-{Q_PREV_MAX_ABS_RAD:.6g} rad, got "
                         f"shape {q_start.shape}: {q_start.tolist()}")
    if window_first and q_start is None:
        window_first = False
    if window_first and not (np.isfinite(dt[0]) and dt[0] > 0.0):
        raise ValueError("dt_s[0] must be finite and > 0 with window_first")
    cfgs = [tuple(int(c) for c in r) for r in ALL_CONFIGS]
    if config is not None:
        from .arm_angle import _check_config  # solve()'s own check (bool, 1.9, NaN: refused)

        try:
            cfgs = [_check_config(config)]
        except ValueError as exc:
            raise ValueError(f"config must be three values (lambda2, lambda4, lambda6), each +1 or -1, got "
                             f"{config!r}") from exc

    w = v_max[None, :] * dt[:, None]                   # (N, 7) the full windows
    ctx = _Context(arm, Ts, w, q_start, window_first, opts, kern, solve_options, np.asarray(v_max, dtype=float))
    result = ctx.run(cfgs)
    result.backend = backend_name
    if projected.size:
        result.rotations_projected = projected
        result.message += (f"; {_points_text(projected.size)} ({_index_text(projected)}) had a rotation within the "
                           f"validity check but not orthonormal to rounding: solved for its nearest rotation (SVD "
                           f"projection onto SO(3)), as solve() does")
    if keep_domains and len(result.q_rad) and result.config is not None:    # the solved prefix on failure
        result.domains = _WindowedDomains(arm, Ts, result.q_rad, result.config, q_start, window_first, w)
    total = time.perf_counter() - t_start
    spent = ctx.layer_time_s[:max(len(result.q_rad), 1)]
    rest = max(total - float(spent.sum()), 0.0)
    result.solve_time_s = spent + rest / len(spent)
    return result


def _project_rounded_rotations(Ts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Poses whose rotation passes the validity check (ORTHONORMAL_TOL) but is not orthonormal to rounding
    (float32 data) replaced by their nearest rotation, as solve() does: the 1e-9 FK check of the motion found
    would otherwise refuse it. Returns the poses (a copy when any changed) and the indices projected."""
    from .constants import ORTHONORMAL_EXACT_TOL
    from .solver import orthonormality_error, project_rotations, validate_poses

    valid = validate_poses(Ts)
    orth = orthonormality_error(np.where(valid[:, None, None], Ts, np.eye(4)))
    proj = np.flatnonzero(valid & (orth > ORTHONORMAL_EXACT_TOL))
    if proj.size:
        Ts = Ts.copy()
        Ts[proj] = project_rotations(Ts[proj])
    return Ts, proj


def _points_text(n: int) -> str:
    return f"{n} point" + ("s" if n != 1 else "")


def _index_text(idx: np.ndarray) -> str:
    shown = ", ".join(str(int(i)) for i in idx[:5])
    return shown + (f", ... ({idx.size} in all)" if idx.size > 5 else "")


_WARM = {"done": False}


def _warm_up_numba() -> None:
    """The first compiled solve_path of a process runs one path that succeeds and one that fails, so that
    every kernel is compiled (or loaded from numba's cache) then, not in the middle of a later failure
    analysis (the node's warm-up solves one easy path; its first failing path must not wait for a JIT)."""
    if _WARM["done"]:
        return
    _WARM["done"] = True
    arm = ArmModel(0.36, 0.42, 0.4, 0.126, np.full(7, -3.0), np.full(7, 3.0))
    q = np.array([0.1, 0.5, 0.2, 1.0, 0.3, 0.4, 0.5])
    T = forward_kinematics(arm, np.stack([q, q, q + 0.5]))
    solve_path(arm, T[:2], dt_s=0.01)                      # a motion
    solve_path(arm, T[1:], dt_s=0.01, config=(1, 1, 1))   # too far for one step: the failure analysis


class _Context:
    """One solve_path call: the poses, windows and options, and the per-configuration searches."""

    def __init__(self, arm, Ts, w, q_start, window_first, opts, kern, solve_options, v_max):
        self.arm, self.Ts, self.w_full, self.q_start, self.window_first = arm, Ts, w, q_start, window_first
        self.v_max = v_max                               # (7,) rad/s, for the step cost's scale
        self.w = w - path_graph.WINDOW_MARGIN_RAD        # the search's windows (strictly inside v_max dt)
        self.opts, self.kern, self.solve_options = opts, kern, solve_options
        # Writable copies: the compiled kernels specialize on read-only arrays (twice the compile time).
        self.lo, self.hi = arm.lower_rad.copy(), arm.upper_rad.copy()
        self.mid, self.half = arm.mid_rad.copy(), arm.half_range_rad.copy()
        N = len(Ts)
        self.layer_time_s = np.zeros(N)
        # Points that no arm angle can serve (invalid, out of reach, wrist at the shoulder): the search
        # runs up to the first one.
        from .solver import validate_poses

        valid = validate_poses(Ts)
        Tsafe = np.where(valid[:, None, None], Ts, np.eye(4))
        _, dist, cos_t4 = wrist_geometry(arm, Tsafe)
        valid &= (dist >= 1e-9) & (np.abs(cos_t4) <= 1.0 + 1e-12)
        bad = np.nonzero(~valid)[0]
        self.n = int(bad[0]) if bad.size else N
        self._branches = {}
        self._first = {}          # (config, grid size) -> point 0's layer, from the ranking

    def branch(self, l4, first_only=False):
        """Coefficients, theta4 and step bands of the searchable points for one elbow branch (of point 0
        alone with first_only, all that ranking the configurations needs)."""
        key = (l4, first_only)
        if key not in self._branches:
            n = 1 if first_only else self.n
            K, t4 = coefficients(self.arm, self.Ts[:n], np.full(n, float(l4)))
            self._branches[key] = (np.ascontiguousarray(K), t4, path_graph.step_bands(K, self.w_full[:n]))
        return self._branches[key]

    # -------------------------------------------------------------------------------------------------
    def run(self, cfgs) -> PathResult:
        if self.n == 0:
            return self._bad_pose_result(0, [], None)
        # Rank the configurations by their best objective at point 0 (as the single-pose solver would).
        ranked, attempts = [], []
        for cfg in cfgs:
            s = _Search(self, cfg, GRID_LEVELS[0], first_only=True)
            layer = s.first_layer()
            self._first[(cfg, GRID_LEVELS[0])] = layer
            if np.isfinite(layer[3]).any():
                ranked.append((float(np.min(layer[3])), cfg))
            else:
                full = _Search(self, cfg, GRID_LEVELS[0])        # the analysis needs every point
                full.layers, full.dead_at = [layer], 0
                attempts.append(full.analyse())
        ranked = [cfg for _, cfg in sorted(ranked)]
        open_cfgs = list(ranked)
        last = {}
        for M in GRID_LEVELS:
            failed = []
            for cfg in open_cfgs:
                s = _Search(self, cfg, M)
                found = s.forward()
                if found is not None:
                    earlier = [last[c] for c in ranked if c in last and c != cfg]
                    return self._success(cfg, found, M, attempts + earlier + [f.unanalysed() for f in failed])
                s.compact()
                failed.append(s)
            # No configuration carries the path at this grid: try to prove it, and refine the rest.
            open_cfgs = []
            for s in failed:
                att = s.analyse()
                last[s.cfg] = att
                if not att.proven:
                    open_cfgs.append(s.cfg)
            if not open_cfgs:
                break
        attempts = attempts + [last[c] for c in ranked]
        return self._failure(attempts)

    # -------------------------------------------------------------------------------------------------
    def _success(self, cfg, found, M, attempts) -> PathResult:
        psi, q = found
        q, ok, why = self._verify(q, cfg)
        if not ok:  # a defect, never silent: the search's own check and the verification disagree
            raise RuntimeError(f"solve_path: the motion found in configuration {cfg} fails verification: {why}")
        steps = np.abs(np.diff(q, axis=0)) if len(q) > 1 else np.zeros((0, 7))
        ratio = float(np.max(steps / self.w_full[1:self.n])) if steps.size else 0.0
        if self.window_first:
            ratio = max(ratio, float(np.max(np.abs(q[0] - self.q_start) / self.w_full[0])))
        res = PathResult(True, IKStatus.OK, q, psi, cfg, None, "", 0,
                         float(steps.max()) if steps.size else 0.0, ratio,
                         attempts=attempts + [PathAttempt(cfg, None, False, 2 * math.pi / M)],
                         resolution_rad=2 * math.pi / M)
        if self.n < len(self.Ts):
            # A motion through every point up to a pose that no arm angle can serve.
            bad = self._bad_pose_result(self.n, res.attempts, (psi, q, cfg))
            return bad
        res.message = (f"{_points_text(self.n)} solved in configuration {cfg} (largest step {100 * ratio:.1f} % of "
                       f"v_max*dt, grid {2 * math.pi / M:.2g} rad)")
        return res

    def _verify(self, q, cfg):
        """Forward kinematics, limits (rounding put back on the limit) and windows of a motion."""
        n = len(q)
        inside = np.all((q >= self.lo - path_graph.TOL_RAD) & (q <= self.hi + path_graph.TOL_RAD))
        if not inside:
            return q, False, "a joint outside its limits"
        q = np.clip(q, self.lo, self.hi)
        if n > 1 and np.any(np.abs(np.diff(q, axis=0)) > self.w_full[1:n]):
            return q, False, "a step beyond v_max*dt"
        if self.window_first and np.any(np.abs(q[0] - self.q_start) > self.w_full[0]):
            return q, False, "point 0 beyond v_max*dt of q_start"
        pos, ang = pose_error(self.Ts[:n], forward_kinematics(self.arm, q))
        if pos.max() > self.opts.pos_tol_m or ang.max() > self.opts.rot_tol_rad:
            return q, False, f"forward kinematics error {pos.max():.2e} m, {ang.max():.2e} rad"
        if np.any(config_of(q) != np.array(cfg)[None, :]) and not _on_zero(q, cfg):
            return q, False, "a joint changed the configuration's sign"
        return q, True, ""

    def _bad_pose_result(self, k, attempts, prefix) -> PathResult:
        res = solve(self.arm, self.Ts[k], **self.solve_options)
        status = res.status if not res.ok else IKStatus.INVALID_INPUT
        q = np.zeros((0, 7)) if prefix is None else prefix[1]
        psi = np.zeros(0) if prefix is None else prefix[0]
        cfg = None if prefix is None else prefix[2]
        msg = f"point {k}: {res.message}"
        if prefix is not None:
            msg += f" (points 0..{k - 1} solved as one motion in configuration {cfg})"
        return _finish(PathResult(False, status, q, psi, cfg, k, msg, attempts=attempts), self)

    def _failure(self, attempts) -> PathResult:
        # The configuration that got furthest (ties: those not proven impossible first, then those where the point
        # is within the limits, so that the message names what blocks the motion there, then the ranking order).
        best = max(attempts, key=lambda a: (a.failed_index, not a.proven, not a.domain_empty))
        q, best_psi = np.zeros((0, 7)), np.zeros(0)
        if best.prefix is not None:
            best_psi, q = best.prefix
            q = np.clip(q, self.lo, self.hi)
        tried = "; ".join(f"{a.config}: {_attempt_text(a)}" for a in attempts)
        all_proven = all(a.proven for a in attempts)
        head = (f"point {best.failed_index}: no continuous motion in one configuration within the joint limits and "
                f"the velocity windows v_max*dt carries the path (proven for every configuration)" if all_proven else
                f"point {best.failed_index}: no continuous motion found that reaches this point")
        msg = f"{head} ({best.message}); configurations tried ({len(attempts)}): {tried}"
        res = PathResult(False, IKStatus.JOINT_LIMITS, q, best_psi, best.config, best.failed_index, msg,
                         attempts=attempts, binding=list(best.binding), proven_infeasible=all_proven,
                         resolution_rad=best.resolution_rad)
        return _finish(res, self)


def _on_zero(q, cfg):
    """A sign mismatch only where the joint is exactly 0 (config_of counts 0 as +1; both signs hold)."""
    sign = np.where(q[:, [1, 3, 5]] >= 0.0, 1, -1)
    bad = sign != np.array(cfg)[None, :]
    return bool(np.all(np.abs(q[:, [1, 3, 5]][bad]) <= path_graph.TOL_RAD))


def _attempt_text(a: PathAttempt) -> str:
    if a.failed_index is None:
        return "carries the path"
    how = "proven" if a.proven else f"none found at grid {a.resolution_rad:.2g} rad, not proven"
    return f"stops at point {a.failed_index} ({how})"


def _finish(res: PathResult, ctx: _Context) -> PathResult:
    q = res.q_rad
    steps = np.abs(np.diff(q, axis=0)) if len(q) > 1 else np.zeros((0, 7))
    res.max_joint_step_rad = float(steps.max()) if steps.size else 0.0
    res.max_step_ratio = float(np.max(steps / ctx.w_full[1:len(q)])) if steps.size else 0.0
    cfgs = config_of(q) if len(q) else np.zeros((0, 3))
    res.config_changes = int(np.sum(np.any(cfgs[1:] != cfgs[:-1], axis=1))) if len(q) > 1 else 0
    return res


class _Search:
    """The layered search of one configuration at one grid size."""

    def __init__(self, ctx: _Context, cfg, M, first_only=False):
        self.ctx, self.cfg, self.M = ctx, cfg, M
        self.l2, self.l4, self.l6 = (float(c) for c in cfg)
        self.K, self.t4, self.band = ctx.branch(int(cfg[1]), first_only)
        self.grid = -math.pi + 2.0 * math.pi * np.arange(M) / M
        self.h = 2.0 * math.pi / M
        self.layers = []          # per point: (psi, q, kind, C, bp)
        self.dead_at = None
        self._dblock = (-1, None, None, None)
        self._block = (-1, None)
        # Step cost gamma * mean over joints of (dq / (v_max min(dt, STEP_COST_DT_CAP_S)))^2: 1 for a step at full
        # speed on every joint (at 20 Hz or faster).
        # Entry 0 is never used (point 0 is scored from q_start by start_costs) and its window is 0 when dt_s[0]
        # is: left 0 rather than inf (a divide-by-zero warning on every such path).
        w_full = ctx.w_full[:len(self.K)]
        self.inv_scale = np.zeros_like(w_full)
        self.inv_scale[1:] = 1.0 / (np.minimum(w_full[1:], ctx.v_max * STEP_COST_DT_CAP_S) * math.sqrt(7.0))
        self.start_mode = 0 if ctx.q_start is None else (2 if ctx.window_first else 1)
        self.q_start = ctx.q_start if ctx.q_start is not None else np.zeros(7)

    # Candidates ------------------------------------------------------------------------------------
    def _grid_q(self, k):
        """Joints of the grid at point k (NaN outside the point's feasible domain), a block at a time."""
        b0, Q = self._block
        if b0 < 0 or not b0 <= k < b0 + len(Q):
            b0, b1 = self._block_of(k)
            mask = self._domain_block(b0)[3]
            Q = self.ctx.kern.grid_joints(self.K[b0:b1], self.t4[b0:b1], self.l2, self.l6, self.grid, mask)
            self._block = (b0, Q)
        return Q[k - b0]

    def _block_of(self, k):
        """Point 0 alone (the ranking needs only it), then blocks of BLOCK_POINTS."""
        if k == 0:
            return 0, 1
        b0 = 1 + ((k - 1) // BLOCK_POINTS) * BLOCK_POINTS
        return b0, min(b0 + BLOCK_POINTS, self.ctx.n)

    def _domain_block(self, b0):
        if self._dblock[0] != b0:
            ctx = self.ctx
            b0, b1 = self._block_of(b0)
            n = b1 - b0
            rows, psi = ctx.kern.window_candidates(self.K[b0:b1], self.t4[b0:b1], self.l2, self.l6,
                                                   np.tile(ctx.lo, (n, 1)), np.tile(ctx.hi, (n, 1)),
                                                   np.tile(ctx.mid, (n, 1)))
            m = len(rows) // 3
            mask = path_graph.domain_mask(self.grid, rows[:m], psi[:m], psi[m:2 * m], n)
            order = np.argsort(rows, kind="stable")
            cuts = np.searchsorted(rows[order], np.arange(n + 1))
            self._dblock = (b0, psi[order], cuts, mask)
        return self._dblock

    def _domain_candidates(self, k):
        """Exact ends and middles of point k's feasible domain (limits only)."""
        b0, psi, cuts, _ = self._domain_block(self._block_of(k)[0])
        return psi[cuts[k - b0]:cuts[k - b0 + 1]]

    def _windows(self, k, q_parents):
        """Exact window candidates of point k for parent joints q_parents (P, 7) at point k - 1 (or q_start)."""
        ctx = self.ctx
        psi_ref = np.zeros(len(q_parents))
        return path_graph._parent_windows(self.K[k], self.t4[k], self.l2, self.l6, psi_ref, q_parents, ctx.lo,
                                          ctx.hi, ctx.w[k], math.pi)

    def _layer(self, k, extra_psi, with_grid=True, kinds=None):
        """Candidates of point k: (psi sorted, q, kind, node cost); kinds: of the extra arm angles."""
        ctx = self.ctx
        extra_psi = np.asarray(extra_psi, dtype=float)
        kinds = np.full(len(extra_psi), path_graph.DOMAIN) if kinds is None else kinds
        q_extra = (ctx.kern.layer_joints(self.K[k], self.t4[k], self.l2, self.l6, extra_psi) if len(extra_psi)
                   else np.zeros((0, 7)))
        psi = np.concatenate([self.grid, extra_psi]) if with_grid else extra_psi
        q = np.concatenate([self._grid_q(k), q_extra]) if with_grid else q_extra
        kind = np.concatenate([np.full(len(self.grid) if with_grid else 0, path_graph.GRID), kinds])
        return path_graph.sorted_layer(self.K[k], self.t4[k], self.l2, self.l6, psi, q, kind, ctx.lo, ctx.hi,
                                       ctx.mid, ctx.half, ctx.opts.beta)

    def first_layer(self):
        ctx = self.ctx
        extra = [self._domain_candidates(0)]
        if ctx.window_first:
            extra.append(self._windows(0, ctx.q_start[None]))
        kinds = np.concatenate([np.full(len(extra[0]), path_graph.DOMAIN),
                                np.full(len(extra[1]) if len(extra) > 1 else 0, path_graph.WINDOW)])
        psi, q, kind, base = self._layer(0, np.concatenate(extra), kinds=kinds)
        C = path_graph.start_costs(q, base, self.q_start, self.start_mode, ctx.opts.gamma, ctx.half, ctx.w[0])
        return psi, q, kind, C, np.full(len(psi), -1, dtype=np.int64)

    # Forward / backward -----------------------------------------------------------------------------
    def forward(self):
        """Run the layers; returns (psi (n,), q (n, 7)) of the best motion, or None (dead_at set)."""
        ctx = self.ctx
        kern = ctx.kern
        t0 = time.perf_counter()
        layer = ctx._first.get((self.cfg, self.M)) or self.first_layer()
        ctx.layer_time_s[0] += time.perf_counter() - t0
        self.layers = [layer]
        if not np.isfinite(layer[3]).any():
            self.dead_at = 0
            return None
        beta, gamma = ctx.opts.beta, ctx.opts.gamma
        lo, hi, mid, half, w, grid = ctx.lo, ctx.hi, ctx.mid, ctx.half, ctx.w, self.grid
        K, t4, band, inv_scale, times = self.K, self.t4, self.band, self.inv_scale, ctx.layer_time_s
        psi_p, q_p, kind_p, C_p, _ = layer
        singular = self._singular_points()
        for b0 in range(1, ctx.n, BLOCK_POINTS):
            b1 = min(b0 + BLOCK_POINTS, ctx.n)
            self._grid_q(b0)
            Qg = self._block[1]
            _, dom_psi, cuts, _ = self._domain_block(b0)
            # A point with an exactly singular arm angle is a block of its own: its layer gains the singular
            # candidates (_singular_layer) before the next point is stepped from it.
            marks = sorted({b0, b1} | {k for k in singular if b0 <= k < b1} | {k + 1 for k in singular if b0 <= k < b1})
            for s0, s1 in zip(marks[:-1], marks[1:], strict=True):
                t_block = time.perf_counter()
                flat = kern.coarse_block(K[s0:s1], t4[s0:s1], self.l2, self.l6, grid, Qg[s0 - b0:s1 - b0], dom_psi,
                                         cuts[s0 - b0:s1 - b0 + 1], psi_p, q_p, C_p, kind_p, lo, hi, mid, half, beta,
                                         gamma, w[s0:s1], band[s0:s1], inv_scale[s0:s1], MAX_FRONTIER, MAX_RESCUE)
                psi_f, q_f, kind_f, C_f, bp_f, starts, dead = flat
                for i in range(len(starts) - 1):
                    sl = slice(starts[i], starts[i + 1])
                    self.layers.append((psi_f[sl], q_f[sl], kind_f[sl], C_f[sl], bp_f[sl]))
                if s0 in singular and len(starts) == 2:
                    self.layers[-1] = self._singular_layer(s0, singular[s0], self.layers[-1], (psi_p, q_p, C_p))
                    dead = -1 if np.isfinite(self.layers[-1][3]).any() else 0
                times[s0:s0 + len(starts) - 1] += (time.perf_counter() - t_block) / (len(starts) - 1)
                if dead >= 0:
                    self.dead_at = s0 + int(dead)
                    return None
                psi_p, q_p, kind_p, C_p, _ = self.layers[-1]
        psi_path, q_path = self._backtrack(len(self.layers) - 1)
        self.layers = []
        for step, half_width in REFINE:
            t0 = time.perf_counter()
            offsets = self.h * step * np.arange(-half_width, half_width + 1)
            offsets = offsets[offsets != 0.0]
            psi_path, q_path = kern.tube_pass(self.K, self.t4, self.l2, self.l6, psi_path, q_path, offsets, ctx.lo,
                                              ctx.hi, ctx.mid, ctx.half, beta, gamma, ctx.w[:ctx.n], self.band,
                                              self.inv_scale, self.q_start, self.start_mode)
            ctx.layer_time_s[:ctx.n] += (time.perf_counter() - t0) / ctx.n
        return psi_path, q_path

    def _singular_points(self):
        """{point: [(psi, joints, flags)]}: the arm angles where a point is exactly singular (t2 = 0 or t6 = 0
        at a touching point, the fallback's flags), with the fallback's joints there."""
        if not hasattr(self, "_singular"):
            K = self.K[:self.ctx.n]
            x = touch_roots(K)
            self._singular = {}
            for k in np.nonzero(np.any(np.isfinite(x), axis=1))[0].tolist():
                xs = x[k][np.isfinite(x[k])]
                q, flags = joints_from_coefficients(K[k:k + 1], self.t4[k:k + 1], np.array([self.l2]),
                                                    np.array([self.l6]), xs[None], return_flags=True)
                got = [(float(xs[i]), q[0, i], int(flags[0, i])) for i in range(len(xs)) if flags[0, i]]
                if got:
                    self._singular[k] = got
        return self._singular

    def _singular_layer(self, k, points, layer, prev):
        """Point k's layer with its singular candidates added (and relaxed). At an exactly singular arm angle
        only t1 + t3 (t5 + t7) is defined; the fallback's split (t3 = 0) is one name among a continuum, and a
        motion that passes through the singular posture (t2 reaching 0 along the path) continues with the
        split nearest its neighbours. So each singular arm angle becomes one candidate per reachable parent
        within the band, split nearest that parent's joints (the window-weighted split, moved into the
        limits along the sum if it left them)."""
        ctx = self.ctx
        psi_p, q_p, C_p = prev
        reach = np.nonzero(np.isfinite(C_p))[0]
        if not len(reach):
            return layer
        reach = reach if len(reach) <= MAX_RESCUE else reach[np.linspace(0, len(reach) - 1, MAX_RESCUE).astype(int)]
        w, lo, hi = ctx.w[k], ctx.lo, ctx.hi
        more_psi, more_q = [], []
        for x, q0, flags in points:
            near = reach[np.abs(path_graph.wrap(psi_p[reach] - x)) <= self.band[k]]
            if not len(near):
                continue
            q = np.repeat(q0[None], len(near), axis=0)
            for ia, ib, bit in ((0, 2, 1), (4, 6, 2)):
                if not flags & bit:
                    continue
                a, b = split_pair(q0[ia] + q0[ib], q_p[near, ia], q_p[near, ib], w[ia], w[ib])
                tot = a + b
                a_lo = np.maximum(lo[ia], tot - hi[ib])
                a_hi = np.minimum(hi[ia], tot - lo[ib])
                a = np.where(a_lo <= a_hi, np.clip(a, a_lo, a_hi), a)
                q[:, ia], q[:, ib] = a, tot - a
            more_psi.append(np.full(len(near), x))
            more_q.append(q)
        if not more_psi:
            return layer
        # the back end's own layer functions: with t2 (t6) at 0 on every point each layer gains up to MAX_RESCUE
        # candidates, relaxed against as many parents (numpy's relax there: 20 ms a point, 7 s for 300 points)
        kern = ctx.kern
        psi2, q2, kind2, base2 = kern.sorted_layer(self.K[k], self.t4[k], self.l2, self.l6,
                                                   np.concatenate(more_psi), np.concatenate(more_q),
                                                   np.full(sum(map(len, more_psi)), path_graph.SINGULAR),
                                                   lo, hi, ctx.mid, ctx.half, ctx.opts.beta)
        C2, bp2 = kern.relax(psi_p, q_p, C_p, psi2, q2, base2, w, float(self.band[k]), self.inv_scale[k],
                             ctx.opts.gamma)
        if kern is path_graph:
            return path_graph._merge(layer, (psi2, q2, kind2, C2, bp2))
        return kern._merge(*layer, psi2, q2, kind2, C2, bp2)

    def _backtrack(self, k_last):
        psi_path = np.empty(k_last + 1)
        q_path = np.empty((k_last + 1, 7))
        i = int(np.argmin(self.layers[k_last][3]))
        for k in range(k_last, -1, -1):
            psi, q, _, _, bp = self.layers[k]
            psi_path[k], q_path[k] = psi[i], q[i]
            i = int(bp[i])
        return psi_path, q_path

    def compact(self):
        """After a failure keep what the analysis needs: the best prefix and the last two layers."""
        k = self.dead_at
        self.prefix = self._backtrack(k - 1) if k else None
        keep = {k - 1, k} if k else {0}
        self.layers = [layer if i in keep else None for i, layer in enumerate(self.layers)]
        self._block = (-1, None)
        self._dblock = (-1, None, None, None)

    # Failure analysis -------------------------------------------------------------------------------
    def analyse(self) -> PathAttempt:
        """Why the search stops at dead_at: the proof attempt (over-approximation) and the binding joints."""
        k = self.dead_at
        proven, k_over = self._over_approximation()
        binding = self._binding(k)
        if proven and k_over <= k:
            why = f"no arm angle reachable from the start is left there (proof on cells of {self.h:.2g} rad)"
        elif proven:
            why = f"none found past point {k - 1}; proven: none reaches point {k_over} (cells of {self.h:.2g} rad)"
        else:
            why = (f"none found at grid {self.h:.2g} rad; not proven impossible (the over-approximation on cells "
                   f"of {self.h:.2g} rad reaches the end)")
        if k == 0 and self.ctx.window_first:
            why += "; point 0 must lie within v_max*dt_s[0] of q_start"
        if binding:
            why += "; binding: " + ", ".join(binding)
        return PathAttempt(self.cfg, k, bool(proven), self.h, binding, why, getattr(self, "prefix", None),
                           k_over if proven else None, domain_empty=len(self._domain_candidates(k)) == 0)

    def unanalysed(self) -> PathAttempt:
        return PathAttempt(self.cfg, self.dead_at, False, self.h, [],
                           f"none found at grid {self.h:.2g} rad (not analysed: another configuration carries "
                           "the path)", None)

    def _over_approximation(self):
        """Run the cell over-approximation from point 0; returns (proven, index where it dies or None)."""
        ctx = self.ctx
        kern = ctx.kern
        prev = None
        for b0 in range(0, ctx.n, BLOCK_POINTS):
            b1 = min(b0 + BLOCK_POINTS, ctx.n)
            Qg = kern.grid_joints(self.K[b0:b1], self.t4[b0:b1], self.l2, self.l6, self.grid,
                                  np.ones((b1 - b0, self.M), dtype=bool))
            for k in range(b0, b1):
                a, b, qmin, qmax = kern.layer_cells(self.K[k], self.t4[k], self.l2, self.l6, self.grid, Qg[k - b0],
                                                    ctx.lo, ctx.hi)
                if k == 0:
                    box_lo = box_hi = None
                    if ctx.window_first:
                        box_lo, box_hi = ctx.q_start - ctx.w_full[0], ctx.q_start + ctx.w_full[0]
                    reach = path_graph.cells_feasible(qmin, qmax, ctx.lo, ctx.hi, box_lo, box_hi)
                else:
                    feas = path_graph.cells_feasible(qmin, qmax, ctx.lo, ctx.hi)
                    reach = kern.cells_step(prev[0], prev[1], prev[2], prev[3], prev[4], a, b, feas, qmin, qmax,
                                            ctx.w_full[k], float(self.band[k]))
                if not reach.any():
                    return True, k
                prev = (a, b, reach, qmin, qmax)
        return False, None

    def _binding(self, k):
        """Joints whose constraint (limit, window), left out alone, lets the search reach point k."""
        ctx = self.ctx
        if k == 0:
            extra = [self._domain_candidates(0)]
            if ctx.window_first:
                extra.append(self._windows(0, ctx.q_start[None]))
            q = self._unmasked_joints(0, np.concatenate([self.grid, *extra]))
            lim = (q >= ctx.lo - path_graph.TOL_RAD) & (q <= ctx.hi + path_graph.TOL_RAD)
            win = (np.abs(q - ctx.q_start) <= ctx.w[0] + path_graph.TOL_RAD if ctx.window_first
                   else np.ones_like(lim))
            out = []
            for j in range(7):
                keep = np.arange(7) != j
                if np.any(np.all(lim[:, keep], axis=1) & np.all(win, axis=1)):
                    out.append(self._name_limit(j, q[np.all(lim[:, keep], axis=1) & np.all(win, axis=1)]))
                if ctx.window_first and np.any(np.all(lim, axis=1) & np.all(win[:, keep], axis=1)):
                    out.append(f"{_JOINT[j]} window around q_start (v_max*dt = "
                               f"{math.degrees(ctx.w_full[0, j]):.3g} deg)")
            return out or [("no single joint: several limits and windows together" if ctx.window_first else
                            "no single joint: several limits together")]
        psi_p, q_p, _, C_p, _ = self.layers[k - 1]
        reach = np.nonzero(np.isfinite(C_p))[0]
        if reach.size == 0:
            return []
        sub = reach if len(reach) <= MAX_RESCUE else reach[np.linspace(0, len(reach) - 1, MAX_RESCUE).astype(int)]
        extra = np.concatenate([self._domain_candidates(k), self._windows(k, q_p[sub])])
        psi, q, _, _ = self._layer(k, extra)
        out = []
        for j in range(7):
            keep = np.ones(7, dtype=bool)
            keep[j] = False
            lim_ok = np.all(((q >= ctx.lo - 1e-12) & (q <= ctx.hi + 1e-12))[:, keep], axis=1)
            base_no_limit = np.where(lim_ok, 0.0, np.inf)
            w_no = ctx.w[k].copy()
            w_no[j] = np.inf
            base_all = path_graph.node_costs(q, ctx.lo, ctx.hi, ctx.mid, ctx.half, 0.0)
            c_limit, _ = path_graph.relax(psi_p, q_p, C_p, psi, q, base_no_limit, ctx.w[k], float(self.band[k]),
                                          self.inv_scale[k], 0.0)
            c_window, bp_window = path_graph.relax(psi_p, q_p, C_p, psi, q, base_all, w_no, float(self.band[k]),
                                                   self.inv_scale[k], 0.0)
            names = []
            if np.isfinite(c_limit).any():
                names.append(self._name_limit(j, q[np.isfinite(c_limit)]))
            got = np.isfinite(c_window)
            if got.any():
                jump = np.abs(q[got, j] - q_p[bp_window[got], j])
                if np.all(jump > math.pi):
                    names.append(f"{_JOINT[j]} at the +-180 deg cut (it would have to turn through it)")
                else:
                    names.append(f"{_JOINT[j]} window (v_max*dt = {math.degrees(ctx.w_full[k, j]):.3g} deg)")
            if not names:
                c_both, _ = path_graph.relax(psi_p, q_p, C_p, psi, q, base_no_limit, w_no, float(self.band[k]),
                                             self.inv_scale[k], 0.0)
                if np.isfinite(c_both).any():
                    names.append(f"{_JOINT[j]} limit and window together")
            out += names
        if not out:
            out = self._always_exceeded(psi_p[reach], q_p[reach], psi, q, k)
        return out

    def _unmasked_joints(self, k, psi):
        """Joints of point k at arm angles psi, where they exist (rows out of reach dropped). A layer's grid
        joints are NaN outside the point's domain: read as limits, every joint would look outside them."""
        q = self.ctx.kern.layer_joints(self.K[k], self.t4[k], self.l2, self.l6, np.asarray(psi, dtype=float))
        return q[~np.isnan(q).any(axis=1)]

    def _always_exceeded(self, psi_p, q_p, psi, q, k):
        """Where no single joint unblocks point k: the joints whose window every step exceeds (with the
        least excess), and the joints outside their limits at every candidate."""
        ctx = self.ctx
        inside = (q >= ctx.lo - path_graph.TOL_RAD) & (q <= ctx.hi + path_graph.TOL_RAD)
        q_all = self._unmasked_joints(k, psi)
        inside_all = (q_all >= ctx.lo - path_graph.TOL_RAD) & (q_all <= ctx.hi + path_graph.TOL_RAD)
        out = [f"{_JOINT[j]} outside its limits at every arm angle" for j in range(7)
               if len(q_all) and not inside_all[:, j].any()]
        feas = np.nonzero(np.all(inside, axis=1))[0]
        if not len(feas) and not out:
            out = ["no arm angle within all the joint limits at once (the limits together, windows aside)"]
        pick = lambda idx: idx if len(idx) <= 512 else idx[np.linspace(0, len(idx) - 1, 512).astype(int)]  # noqa: E731
        c, p = pick(feas), pick(np.arange(len(psi_p)))
        if len(c) and len(p):
            near = np.abs(path_graph.wrap(psi[c][:, None] - psi_p[p][None, :])) <= self.band[k]
            excess = np.abs(q[c][:, None, :] - q_p[p][None, :, :]) - ctx.w[k]
            excess = np.where(near[:, :, None], excess, np.inf)
            least = excess.reshape(-1, 7).min(axis=0)
            out += [f"{_JOINT[j]} window, exceeded by every step (by >= {math.degrees(least[j]):.3g} deg over "
                    f"v_max*dt = {math.degrees(ctx.w_full[k, j]):.3g} deg)"
                    for j in range(7) if np.isfinite(least[j]) and least[j] > path_graph.TOL_RAD]
        return out or ["no single joint: several limits and windows together"]

    def _name_limit(self, j, q_unblocked):
        ctx = self.ctx
        above = np.any(q_unblocked[:, j] > ctx.hi[j] + 1e-12)
        below = np.any(q_unblocked[:, j] < ctx.lo[j] - 1e-12)
        side = []
        if above:
            side.append(f"upper limit {math.degrees(ctx.hi[j]):.4g} deg")
        if below:
            side.append(f"lower limit {math.degrees(ctx.lo[j]):.4g} deg")
        return f"{_JOINT[j]} " + (" and ".join(side) if side else "limit")
