"""solve / solve_all / solve_batch: closed-form arm-angle IK with the exact feasible domain.

One vectorized core serves all three: a "problem" is (pose, configuration, joint limits); the domains of all
problems are computed at once (feasibility.py), Algorithm 1 runs on all their arcs at once (search.py),
and every candidate is checked by forward kinematics and the limits before it may be returned.
"""
from __future__ import annotations

import enum
import math
import threading
from dataclasses import dataclass

import numpy as np

from . import _fast, coaxial
from .arm import ArmModel, real_values
from .arm_angle import (
    ALL_CONFIGS,
    _check_config,
    arm_angle_of,
    coefficients,
    config_of,
    evaluate_rows,
    joints_from_coefficients,
    wrist_geometry,
)
from .constants import (
    AXIS_TOL_M,
    CROSSING_RAD,
    ELBOW_STRAIGHT_TOL,
    END_NEAR_RAD,
    FD1,
    FD5,
    FLOAT_EPS,
    FN1,
    FN5,
    LAST_ROW_TOL,
    LIMIT_TOL_RAD,
    N_SAMPLES_MAX,
    NEAR_MISS_ELBOW_RAD,
    NEAR_SINGULAR_SIN,
    ORTHONORMAL_EXACT_TOL,
    ORTHONORMAL_TOL,
    POLISH_STEP_MAX_RAD,
    POLISH_ULPS,
    Q_PREV_MAX_ABS_RAD,
    REACH_TOL,
    REFINE_EDGE_RAD,
    REFINE_NEAR_SIN,
    REFINE_REACH_M,
    REFINE_REACH_RAD,
    ROUNDING_SLACK_EPS,
    ROUNDING_SLACK_SIN,
    SEARCH_CODES,
    SHOULDER_TOL_M,
    SINGULAR_SIN,
    STRAIGHT_SNAP_ULPS,
)
from .feasibility import (
    FeasibleDomain,
    add_isolated,
    arcs_from_mask,
    domain_from_arcs,
    elementary_arcs,
    isolated_points,
    pinched_points,
    seam_roots,
)
from .fk import forward_kinematics, pose_error
from .refine import near_miss, near_miss_polished, refine_from
from .search import (
    _objective_of,
    _within,
    band_search,
    global_search,
    interval_search,
    resolve_cut,
    resplit_singular,
    resplit_within,
)

BACKENDS = ("auto", "numba", "numpy")


class IKStatus(enum.Enum):
    OK = "OK"
    SINGULAR = "SINGULAR"            # singular pose; with ok=True a verified solution via the documented fallback
    UNREACHABLE = "UNREACHABLE"      # the wrist is out of reach of the elbow triangle
    JOINT_LIMITS = "JOINT_LIMITS"    # reachable, but no feasible arm angle in any allowed configuration
    INVALID_INPUT = "INVALID_INPUT"  # NaN/inf, a rotation that is not orthonormal, a malformed matrix or argument


class IKInputError(ValueError):
    """A call-level argument of solve_batch is malformed (the batch has no per-call IKResult to carry it)."""

    status = IKStatus.INVALID_INPUT


@dataclass
class SolveOptions:
    """Weights of the objective (eq. 47 + minimum joint change), the search and the back end.

    alpha: pose-error weight; beta: joint-limit-avoidance weight (eq. 46-47, alpha + beta = 1 in the paper);
    gamma: weight of ||(q - q_prev)/half_range|| when q_prev is given;
    search: "global" (every local minimum of every arc, the default) or "interval" (the paper's Algorithm 1,
    sampling with n, eps in rad); backend: "auto" (numba when installed and not disabled by
    ARMANGLE_IK_NO_NUMBA=1), "numba" or "numpy";
    pos_tol_m / rot_tol_rad: forward-kinematics acceptance of a solution.
    """

    alpha: float = 0.5
    beta: float = 0.5
    gamma: float = 1.0
    n: int = 8
    eps: float = 1e-9
    pos_tol_m: float = 1e-9
    rot_tol_rad: float = 1e-9
    search: str = "global"
    backend: str = "auto"

    def __post_init__(self):
        for key in ("alpha", "beta", "gamma", "eps", "pos_tol_m", "rot_tol_rad"):
            value = getattr(self, key)
            if isinstance(value, (bool, complex, np.complexfloating)) or not isinstance(value, (int, float, np.number)):
                raise ValueError(f"option {key} must be a real number, got {value!r}")
            value = float(value)
            if not math.isfinite(value) or value < 0.0:
                raise ValueError(f"option {key} must be finite and >= 0, got {value}")
            setattr(self, key, value)
        for key in ("eps", "pos_tol_m", "rot_tol_rad"):  # a zero tolerance would fail every answer's FK check
            if getattr(self, key) <= 0.0:
                raise ValueError(f"option {key} must be > 0, got {getattr(self, key)}")
        if isinstance(self.n, (bool, complex, np.complexfloating)) or not isinstance(self.n, (int, float, np.number)) \
                or not math.isfinite(self.n) or int(self.n) != self.n or not 3 <= self.n <= N_SAMPLES_MAX:
            raise ValueError(f"option n must be an integer in [3, {N_SAMPLES_MAX}], got {self.n}")
        self.n = int(self.n)
        if self.search not in SEARCH_CODES:
            raise ValueError(f"option search must be one of {sorted(SEARCH_CODES)}, got {self.search!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"option backend must be one of {BACKENDS}, got {self.backend!r}")
        # The compiled kernel's argument vector.
        self.packed = np.array([self.alpha, self.beta, self.gamma, self.n, self.eps, self.pos_tol_m,
                                self.rot_tol_rad, SEARCH_CODES[self.search]], dtype=float)


def resolve_backend(backend: str = "auto") -> str:
    """The back end a call runs on: "numba" or "numpy". Raises RuntimeError for "numba" without numba."""
    if backend == "numpy":
        return "numpy"
    if backend == "numba":
        if not _fast.AVAILABLE:
            raise RuntimeError("backend='numba' requested, but numba is not installed or ARMANGLE_IK_NO_NUMBA=1 "
                               f"disabled it ({_fast.UNAVAILABLE_WHY})")
        return "numba"
    if backend == "auto":
        return "numba" if _fast.AVAILABLE else "numpy"
    raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")


class IKResult:
    """Result of solve(). ok: q is a verified solution (FK within tolerance, within the limits).

    domain: FeasibleDomain of the returned configuration (on failure: of the preferred one);
    domains: {config: FeasibleDomain} of every configuration examined. Both are computed on first access
    (the search itself does not need them as Python objects).
    backend: "numba" or "numpy", the back end that ran; search: "global" or "interval".
    rotation_projected: the pose's rotation was within the validity check but not orthonormal to
    rounding, and was solved as its nearest rotation (SVD projection onto SO(3)); errors are against that.
    """

    __slots__ = ("ok", "status", "q", "psi", "config", "message", "objective", "position_error_m",
                 "orientation_error_rad", "backend", "search", "rotation_projected", "_domain", "_domains",
                 "_lazy")

    def __init__(self, ok: bool, status: IKStatus, q=None, psi=None, config=None, domain=None, message="",
                 objective=None, position_error_m=None, orientation_error_rad=None, domains=None, lazy=None,
                 backend=None, search=None, rotation_projected=False):
        self.ok = ok
        self.status = status
        self.q = q
        self.psi = psi
        self.config = config
        self.message = message
        self.objective = objective
        self.position_error_m = position_error_m
        self.orientation_error_rad = orientation_error_rad
        self.backend = backend
        self.search = search
        self.rotation_projected = rotation_projected
        self._domain = domain
        self._domains = domains
        self._lazy = lazy  # callable -> (domain, domains)

    def _resolve(self):
        if self._lazy is not None:
            self._domain, self._domains = self._lazy()
            self._lazy = None

    @property
    def domain(self) -> FeasibleDomain | None:
        self._resolve()
        return self._domain

    @property
    def domains(self) -> dict:
        self._resolve()
        return self._domains or {}

    def __repr__(self):
        q = None if self.q is None else np.round(self.q, 6).tolist()
        return (f"IKResult(ok={self.ok}, status={self.status.name}, q={q}, psi={self.psi}, "
                f"config={self.config}, backend={self.backend}, message={self.message!r})")


_DEFAULT_OPTIONS = None
# Validated options by their (name, value) items and the values' types: building and checking a SolveOptions
# took ~10 us here, a fifth of a solve, for every call that passes an option (e.g. search="global"). The
# types are part of the key because True and 1 hash alike but only 1 is a valid weight; keyword order is
# too (another order is another entry). -0.0 and 0.0 share an entry (only a zero objective's sign can
# differ). Never handed out, so never mutated.
_OPTIONS_CACHE: dict = {}
_OPTIONS_CACHE_MAX = 64


def _options(options) -> SolveOptions:
    global _DEFAULT_OPTIONS
    if not options:
        if _DEFAULT_OPTIONS is None:
            _DEFAULT_OPTIONS = SolveOptions()
        return _DEFAULT_OPTIONS
    try:
        key = (*options.items(), *map(type, options.values()))
        cached = _OPTIONS_CACHE.get(key)
    except Exception:  # noqa: BLE001 -- unhashable (or its hash or == raises): validated below, not cached
        key = cached = None
    if cached is not None:
        return cached
    unknown = set(options) - set(SolveOptions.__dataclass_fields__)
    if unknown:
        raise TypeError(f"unknown solver option(s): {sorted(unknown)}")
    opts = SolveOptions(**options)
    if key is not None:
        if len(_OPTIONS_CACHE) >= _OPTIONS_CACHE_MAX:
            _OPTIONS_CACHE.clear()
        _OPTIONS_CACHE[key] = opts
    return opts


def validate_poses(Ts) -> np.ndarray:
    """Boolean mask (N,) of well-formed poses: finite, orthonormal (to ORTHONORMAL_TOL) right-handed rotation,
    last row 0 0 0 1."""
    Ts = np.asarray(Ts, dtype=float)
    finite = np.all(np.isfinite(Ts), axis=(1, 2))
    Tz = np.where(finite[:, None, None], Ts, 0.0)
    orth = orthonormality_error(Tz) <= ORTHONORMAL_TOL
    right = np.linalg.det(Tz[:, :3, :3]) > 0.0
    last = np.max(np.abs(Tz[:, 3, :] - np.array([0.0, 0.0, 0.0, 1.0])), axis=1) <= LAST_ROW_TOL
    return finite & orth & right & last


def orthonormality_error(Ts) -> np.ndarray:
    """max |R^T R - I| of each pose's rotation (N,)."""
    R = np.asarray(Ts, dtype=float)[:, :3, :3]
    return np.max(np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)), axis=(1, 2))


def project_rotations(Ts) -> np.ndarray:
    """Poses with each rotation replaced by its nearest rotation matrix (polar factor U V^T of the SVD)."""
    out = np.array(Ts, dtype=float)
    U, _, Vt = np.linalg.svd(out[:, :3, :3])
    out[:, :3, :3] = U @ Vt
    return out


@dataclass
class _Problems:
    """Problems (pose, config, limits) laid out flat, with their domains."""

    pose: np.ndarray
    config: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    K: np.ndarray
    theta4: np.ndarray
    bounds: np.ndarray
    joint_ok: np.ndarray
    feasible: np.ndarray
    seams: np.ndarray
    isolated: np.ndarray  # (P, 4) isolated feasible arm angles (zero-width arcs), NaN padded


def _build_problems(arm, Ts, pose_idx, configs, lo, hi) -> _Problems:
    K, theta4 = coefficients(arm, Ts[pose_idx], configs[:, 1])
    l2, l6 = configs[:, 0].astype(float), configs[:, 2].astype(float)
    bounds, joint_ok, feasible = elementary_arcs(K, theta4, l2, l6, lo, hi)
    # The elbow joint 4 does not depend on psi (eq. 8): all or nothing.
    t4_ok = (theta4 >= lo[:, 3] - LIMIT_TOL_RAD) & (theta4 <= hi[:, 3] + LIMIT_TOL_RAD)
    joint_ok[:, :, 3] = t4_ok[:, None]
    feasible &= t4_ok[:, None]
    seams = seam_roots(K, l2, l6, lo, hi)
    isolated = np.where(t4_ok[:, None], isolated_points(K, theta4, l2, l6, lo, hi), np.nan)
    # pinch points (a single feasible arm angle that the partition's narrow pieces miss): zero-width arcs too
    # (a problem whose t4 is outside its limits counts as feasible everywhere here: nothing to search)
    pinched = pinched_points(K, theta4, l2, l6, lo, hi, bounds, feasible | ~t4_ok[:, None])
    if pinched.shape[1]:
        isolated = np.concatenate([isolated, pinched], axis=1)
    return _Problems(pose_idx, configs, lo, hi, K, theta4, bounds, joint_ok, feasible, seams, isolated)


def _solve_problems(arm, Ts, pr: _Problems, q_prev, opts: SolveOptions):
    """Search every arc of every problem; return per-problem best (psi, q, f, flags) arrays and the number of
    feasible arcs per problem."""
    P = len(pr.pose)
    ap, alo, ahi = add_isolated(*arcs_from_mask(pr.bounds, pr.feasible, pr.seams), pr.isolated)
    psi_best = np.full(P, np.nan)
    f_best = np.full(P, np.inf)
    q_best = np.full((P, 7), np.nan)
    flags_best = np.zeros(P, dtype=np.int64)
    n_arcs = np.bincount(ap, minlength=P)
    qp = None if q_prev is None else q_prev[ap]
    l2, l6 = pr.config[ap, 0].astype(float), pr.config[ap, 2].astype(float)
    mid, half = arm.mid_rad, arm.half_range_rad
    if len(ap):
        if opts.search == "interval":
            psi, f = interval_search(pr.K[ap], pr.theta4[ap], l2, l6, alo, ahi, pr.lo[ap], pr.hi[ap], mid, half,
                                     beta=opts.beta, gamma=opts.gamma, q_prev=qp, n=opts.n, eps=opts.eps)
        else:
            psi_prev = None if qp is None else arm_angle_of(pr.K[ap], qp)
            psi, f = global_search(pr.K[ap], pr.theta4[ap], l2, l6, alo, ahi, pr.lo[ap], pr.hi[ap], mid, half,
                                   beta=opts.beta, gamma=opts.gamma, q_prev=qp, psi_prev=psi_prev)
        psi_w, q, flags, total = _finalize_rows(arm, Ts, pr, ap, np.arange(len(ap)), psi, qp, opts)
        if opts.search == "global":  # (Algorithm 1 as the paper has it is left alone, as the kernel's search_arc)
            psi_w, q, flags, total = _polish_ends(arm, Ts, pr, ap, alo, ahi, psi, qp, opts, psi_w, q, flags, total)
        psi = psi_w
    else:
        psi, q, flags, total = np.empty(0), np.empty((0, 7)), np.zeros(0, dtype=np.int64), np.empty(0)
    prev_good, Tq_prev = (None, None) if q_prev is None else _prev_solves(arm, Ts, pr, q_prev, opts)
    if opts.search == "global":
        # the fallback's bands, per problem (BAND_SAMPLES): the best split there is a dip the arcs' samples do not
        # see, and the arcs need not reach into it; not where q_prev solves the pose with gamma >= beta (nothing
        # scores lower, and a band point a rounding lower would move a held singular posture)
        todo = pr.joint_ok[:, 0, 3].copy()  # (t4 within its limits: all or nothing, eq. 8)
        if q_prev is not None and opts.gamma >= opts.beta:  # (every configuration of such a pose, as the kernel)
            todo &= ~np.isin(pr.pose, pr.pose[prev_good])
        pb = np.nonzero(todo)[0]
        if len(pb):
            qpb = None if q_prev is None else q_prev[pb]
            psi_b, f_b = band_search(pr.K[pb], pr.theta4[pb], pr.config[pb, 0].astype(float),
                                     pr.config[pb, 2].astype(float), pr.lo[pb], pr.hi[pb], mid, half,
                                     beta=opts.beta, gamma=opts.gamma, q_prev=qpb)
            hit = np.isfinite(f_b)
            if np.any(hit):
                pb, psi_b = pb[hit], psi_b[hit]
                pw_b, q_b, fl_b, t_b = _finalize_rows(arm, Ts, pr, pb, np.arange(len(pb)), psi_b,
                                                      None if qpb is None else qpb[hit], opts)
                ap = np.concatenate([ap, pb])
                psi = np.concatenate([psi, pw_b])
                q = np.concatenate([q, q_b])
                flags = np.concatenate([flags, fl_b])
                total = np.concatenate([total, t_b])
    if len(ap):
        # Best arc (or band point) per problem.
        order = np.lexsort((total, ap))
        first = order[np.r_[True, ap[order][1:] != ap[order][:-1]]]
        pidx = ap[first]
        ok = np.isfinite(total[first])
        psi_best[pidx[ok]] = psi[first][ok]
        f_best[pidx[ok]] = total[first][ok]
        q_best[pidx[ok]] = q[first][ok]
        flags_best[pidx[ok]] = flags[first][ok]
    if q_prev is not None:
        _prev_candidate(arm, Ts, pr, q_prev, opts, psi_best, q_best, f_best, flags_best, prev_good, Tq_prev)
    return psi_best, q_best, f_best, flags_best, n_arcs


def _prev_solves(arm, Ts, pr, q_prev, opts) -> tuple[np.ndarray, np.ndarray]:
    """Per problem: whether q_prev solves its pose (FK within a tenth of the tolerances), lies within its limits and
    has its configuration (as the kernel's q_prev candidate), and FK(q_prev) (P, 4, 4)."""
    Tq = forward_kinematics(arm, q_prev)
    perr, aerr = pose_error(Ts[pr.pose], Tq)
    return (np.all(config_of(q_prev) == pr.config, axis=1) & _within(q_prev, pr.lo, pr.hi)
            & (perr <= 0.1 * opts.pos_tol_m) & (aerr <= 0.1 * opts.rot_tol_rad)), Tq


def _finalize_rows(arm, Ts, pr, ap, rows, psi, qp, opts):
    """Candidates psi (M,) on arcs rows (M,) (indices into ap): the joints at the very arm angle the search scored
    (wrapping first would move its last bits, and next to t2 = 0 that can leave the fallback's band) in the
    well-conditioned form, unless rounding put it a hair outside a limit; the singular split; the FK and limit
    check. Returns (psi wrapped, q (M, 7), flags, total), total = inf where the candidate does not verify."""
    mid, half = arm.mid_rad, arm.half_range_rad
    p = ap[rows]
    qp_r = None if qp is None else qp[rows]
    l2, l6 = pr.config[p, 0].astype(float), pr.config[p, 2].astype(float)
    args = (pr.K[p], pr.theta4[p], l2, l6, psi[:, None])
    psi_w = (psi + math.pi) % (2.0 * math.pi) - math.pi
    lo, hi = pr.lo[p], pr.hi[p]
    q, flags = joints_from_coefficients(*args, precise=True, return_flags=True)
    q, flags = resolve_cut(q[:, 0], lo, hi, qp_r), flags[:, 0]
    q_plain = resolve_cut(joints_from_coefficients(*args, precise=False)[:, 0], lo, hi, qp_r)
    # not at a singular point: there the plain form's acos puts t2 ~ 1e-8 off 0, and the split (which
    # finds the limits itself) moved along that error would fail the FK check
    q = np.where((_within(q, lo, hi) | (flags != 0))[:, None], q, q_plain)
    if np.any(flags):
        q = resplit_singular(q, flags, lo, hi, mid, half, opts.beta, opts.gamma, qp_r)
    inside = _within(q, lo, hi)
    # Rounding-level excess (<= LIMIT_TOL_RAD) is put back on the limit so that the returned joints
    # satisfy the limits exactly; anything larger was rejected above, never clamped.
    q = np.clip(q, lo, hi)
    f = _objective_of(q, mid, half, opts.beta, opts.gamma, qp_r)
    Td = Ts[pr.pose[p]]
    Tq = forward_kinematics(arm, q)
    perr, aerr = pose_error(Td, Tq)
    verified = inside & np.isfinite(f) & (perr <= opts.pos_tol_m) & (aerr <= opts.rot_tol_rad)
    total = np.where(verified, f + opts.alpha * np.linalg.norm(Td - Tq, axis=(1, 2)), np.inf)
    return psi_w, q, flags, total


def _ulp_unit(x: float) -> float:
    """The spacing of doubles at x (at least that at 1): the polish's step unit (as the kernel's _ulp_unit)."""
    return math.ldexp(1.0, max(math.frexp(x)[1], 1) - 53)


def _near_singular_at(K, psi):
    """|sin t2| or |sin t6| below NEAR_SINGULAR_SIN at psi (M,) for coefficients K (M, 14, 3)."""
    V = evaluate_rows(K, psi[:, None], [FN1, FD1, FN5, FD5])[:, :, 0]
    tol2 = NEAR_SINGULAR_SIN * NEAR_SINGULAR_SIN
    return (V[:, 0] ** 2 + V[:, 1] ** 2 < tol2) | (V[:, 2] ** 2 + V[:, 3] ** 2 < tol2)


def _polish_ends(arm, Ts, pr, ap, alo, ahi, psi, qp, opts, psi_w, q, flags, total):
    """Each arc's candidate psi that lies within END_NEAR_RAD of an arc end, rescored there in the well-conditioned
    form (see END_NEAR_RAD; the kernel's _end_polish, step for step): at the end and POLISH_ULPS ulps inside where
    t2 or t6 is near 0 (one ulp of psi moves the objective by up to ~1e-7 there, and the plain form the search
    scored is off by as much), and, if nothing verified (rounding put the binding joint a hair past its limit), at
    the smallest step inside that verifies; then the best split between two doubles of psi (resplit_within).
    Returns (psi_w, q, flags, total) with the polished rows replaced."""
    if not len(ap):
        return psi_w, q, flags, total
    width = ahi - alo
    near_lo = psi - alo <= ahi - psi
    e = np.where(near_lo, alo, ahi)
    todo = (width > 0.0) & (np.abs(psi - e) <= END_NEAR_RAD)
    todo &= ~np.isfinite(total) | _near_singular_at(pr.K[ap], psi)
    if not np.any(todo):
        return psi_w, q, flags, total
    psi_w, q, flags, total = psi_w.copy(), q.copy(), flags.copy(), total.copy()
    near_e = _near_singular_at(pr.K[ap], e)
    for i in np.nonzero(todo)[0].tolist():
        ei, dirn, wi = float(e[i]), 1.0 if near_lo[i] else -1.0, float(width[i])
        u = _ulp_unit(ei)

        def trial(xs, i=i):
            """_finalize_rows at arm angles xs on arc i; keeps the best that beats row i. Verified flags (M,)."""
            xs = np.asarray(xs, dtype=float)
            pw, qq, fl, t = _finalize_rows(arm, Ts, pr, ap, np.full(len(xs), i), xs, qp, opts)
            k = int(np.argmin(t))  # (the first of equal totals: the kernel keeps the first that is lower)
            if t[k] < total[i]:
                psi_w[i], q[i], flags[i], total[i] = pw[k], qq[k], fl[k], t[k]
            return np.isfinite(t)

        if near_e[i]:
            ks = [k for k in range(POLISH_ULPS) if k * u < 0.5 * wi]
            if ks:
                trial([ei + dirn * (k * u) for k in ks])
        if np.isfinite(total[i]):
            continue
        # nothing verified: the smallest step inside that does (doubling from an ulp, then bisection to an ulp)
        steps = []
        s = u
        while s <= POLISH_STEP_MAX_RAD and s < 0.5 * wi:
            steps.append(s)
            s *= 2.0
        if not steps:
            continue
        ok = np.isfinite(_finalize_rows(arm, Ts, pr, ap, np.full(len(steps), i),
                                        np.array([ei + dirn * s for s in steps]), qp, opts)[3])
        if not np.any(ok):
            continue
        j = int(np.argmax(ok))  # the first that verifies (the kernel doubles until one does)
        trial([ei + dirn * steps[j]])
        s_fail, s = (steps[j - 1] if j else 0.0), steps[j]
        while s - s_fail > u:
            m = 0.5 * (s_fail + s)
            if trial([ei + dirn * m])[0]:
                s = m
            else:
                s_fail = m
    for i in np.nonzero(todo & np.isfinite(total))[0].tolist():
        # the best split between this double of psi and the next (the answer's psi is kept)
        p = ap[i]
        qpi = None if qp is None else qp[i]
        qt = resplit_within(q[i], int(flags[i]), pr.lo[p], pr.hi[p], arm.mid_rad, arm.half_range_rad, opts.beta,
                            opts.gamma, qpi, _ulp_unit(float(e[i])))
        Td = Ts[pr.pose[p]]
        Tq = forward_kinematics(arm, qt)
        perr, aerr = pose_error(Td, Tq)
        if perr <= opts.pos_tol_m and aerr <= opts.rot_tol_rad:
            t = float(_objective_of(qt, arm.mid_rad, arm.half_range_rad, opts.beta, opts.gamma, qpi)
                      + opts.alpha * np.linalg.norm(Td - Tq))
            if t < total[i]:
                q[i], total[i] = qt, t
    return psi_w, q, flags, total


def _prev_candidate(arm, Ts, pr, q_prev, opts, psi_best, q_best, f_best, flags_best, good, Tq):
    """q_prev itself, where it solves the pose (FK within a tenth of the tolerances), lies within the
    problem's limits and has the problem's configuration (good, Tq: _prev_solves). With gamma >= beta it is then
    the global optimum (triangle inequality), and it holds the position exactly, also at t2 = 0 / t6 = 0 and at
    +-pi."""
    Td = Ts[pr.pose]
    if not np.any(good):
        return
    f = _objective_of(q_prev, arm.mid_rad, arm.half_range_rad, opts.beta, opts.gamma, q_prev)
    total = np.where(good, f + opts.alpha * np.linalg.norm(Td - Tq, axis=(1, 2)), np.inf)
    better = total < f_best
    if np.any(better):
        psi = arm_angle_of(pr.K, q_prev)
        f_best[better] = total[better]
        q_best[better] = q_prev[better]
        psi_best[better] = psi[better]
        # q_prev at t2 = 0 / t6 = 0 is that singular posture (its split kept): flagged as any answer there
        flags_best[better] = _singular_flags(q_prev)[better]


def _limits(arm, lower_rad, upper_rad):
    lo = arm.lower_rad if lower_rad is None else np.maximum(np.asarray(lower_rad, float), arm.lower_rad)
    hi = arm.upper_rad if upper_rad is None else np.minimum(np.asarray(upper_rad, float), arm.upper_rad)
    return lo, hi


def _real_array(value, what, shape=None):
    """value as a float array, or a message why it is not acceptable (what arm.real_values refuses, the shape)."""
    try:
        arr = real_values(value, what)
    except ValueError as exc:
        return None, str(exc)
    if shape is not None and arr.shape != shape:
        if arr.size == int(np.prod(shape)):
            arr = arr.reshape(shape)
        else:
            return None, f"{what} must have shape {shape}, got {arr.shape}"
    return arr, None


def _check_limits(lower_rad, upper_rad):
    """(message or None, lower, upper) for caller-supplied joint windows: the windows as the checked float
    arrays of shape (7,) (a (7, 1) or (1, 7) window is accepted as q_prev is, and must then be used in that
    shape: the raw one passed the check and then failed deep in the kernel or a broadcast)."""
    out = []
    for what, value in (("lower_rad", lower_rad), ("upper_rad", upper_rad)):
        if value is None:
            out.append(None)
            continue
        arr, why = _real_array(value, what, (7,))
        if why:
            return why, None, None
        if np.any(np.isnan(arr)):
            return f"{what} must not contain NaN, got {arr.tolist()}", None, None
        out.append(arr)
    return None, out[0], out[1]


_SINGULAR_NOTES = {
    1: "shoulder singular (theta2 = 0): only theta1 + theta3 is defined; split {how} (fallback)",
    2: "wrist singular (theta6 = 0): only theta5 + theta7 is defined; split {how} (fallback)",
}


def _notes_from_flags(flags: int, has_prev: bool) -> list:
    how = "nearest q_prev or the limits' middle, lowest objective" if has_prev else \
        "nearest the limits' middle or theta3 = 0 / theta5 = 0, lowest objective"
    return [_SINGULAR_NOTES[b].format(how=how) for b in (1, 2) if flags & b]


def _precheck(arm, T, backend):
    """(status, message, T_used, notes, singular, cos_t4) for one 4x4 float pose; status None means: search it."""
    if backend == "numba":
        code, dist, cos_t4, rho, orth = _fast.precheck_one(T, arm.geometry_m)
    else:
        valid = validate_poses(T[None])[0]
        p_sw, dist_a, cos_a = wrist_geometry(arm, T[None])
        dist, cos_t4, rho = float(dist_a[0]), float(cos_a[0]), float(np.hypot(p_sw[0, 0], p_sw[0, 1]))
        orth = float(orthonormality_error(np.where(np.isfinite(T), T, 0.0)[None])[0])
        code = 1 if not valid else 2 if dist < SHOULDER_TOL_M else 3 if abs(cos_t4) > 1.0 + REACH_TOL else 0
    if code == 1:
        return (IKStatus.INVALID_INPUT, "pose is not finite, or its rotation is not orthonormal (to "
                f"{ORTHONORMAL_TOL:g}) and right-handed, or its last row is not 0 0 0 1", T, [], False, math.nan)
    notes = []
    if orth > ORTHONORMAL_EXACT_TOL:
        # The pose solved is the projected one: its wrist decides reach, the shoulder and the straight elbow
        # (as in solve_batch; the raw rotation's approach axis moves the wrist by up to ~d_wt * 1e-6).
        T = project_rotations(T[None])[0]
        notes.append(f"rotation not orthonormal (max |R^T R - I| = {orth:.2g}): solved for its nearest rotation "
                     "(SVD projection onto SO(3))")
        p_sw, dist_a, cos_a = wrist_geometry(arm, T[None])
        dist, cos_t4, rho = float(dist_a[0]), float(cos_a[0]), float(np.hypot(p_sw[0, 0], p_sw[0, 1]))
        code = 2 if dist < SHOULDER_TOL_M else 3 if abs(cos_t4) > 1.0 + REACH_TOL else 0
    if code == 2:
        return (IKStatus.SINGULAR, "wrist at the shoulder centre: the arm-angle reference is undefined "
                "(no fallback)", T, [], True, cos_t4)
    if code == 3:
        reach = (abs(arm.d_se_m - arm.d_ew_m), arm.d_se_m + arm.d_ew_m)
        return IKStatus.UNREACHABLE, (f"wrist out of reach: |p_SW| = {dist:.6f} m, reachable "
                                      f"[{reach[0]:.6f}, {reach[1]:.6f}] m"), T, [], False, cos_t4
    singular = False
    if rho == 0.0:
        notes.append("wrist on the base z axis: reference theta1 fixed to 0 (fallback)")
        singular = True
    elif rho <= AXIS_TOL_M:
        notes.append(f"wrist {rho:.2g} m from the base z axis: arm-angle reference from atan2 of that offset")
    if abs(cos_t4) >= 1.0 - ELBOW_STRAIGHT_TOL:
        notes.append("elbow fully stretched or folded: lambda4 = +-1 coincide")
        singular = True
    return None, "", T, notes, singular, cos_t4


def _fail(status, message, backend, search):
    return IKResult(False, status, message=message, backend=backend, search=search)


def solve(arm: ArmModel, T, q_prev=None, config=None, lower_rad=None, upper_rad=None, **options) -> IKResult:
    """Inverse kinematics of one pose T (4, 4) -> IKResult.

    config=None searches all 8 configurations (with q_prev: q_prev's own first, with its neighbours across
    t2 = 0 / t4 = 0 / t6 = 0 where q_prev is within CROSSING_RAD of them (a move across 0 continues there), the others
    only if those have no solution). lower_rad/upper_rad narrow the arm's limits for this call (e.g. velocity windows).
    options: see SolveOptions (weights, search="global"|"interval", backend="auto"|"numba"|"numpy").
    Malformed input (pose, config, limits, q_prev) gives INVALID_INPUT with a message; malformed options
    raise TypeError / ValueError.
    """
    opts = _options(options)
    backend = resolve_backend(opts.backend)
    search = opts.search
    if type(T) is not np.ndarray or T.dtype != np.float64 or T.shape != (4, 4):  # (the common case skips these)
        if np.iscomplexobj(T):
            return _fail(IKStatus.INVALID_INPUT, "pose must be real, got a complex array", backend, search)
        try:
            T = np.asarray(T, dtype=float)
        except (TypeError, ValueError) as exc:
            return _fail(IKStatus.INVALID_INPUT, f"pose is not a numeric 4x4 array: {exc}", backend, search)
        if T.shape != (4, 4):
            return _fail(IKStatus.INVALID_INPUT, f"pose must be 4x4, got shape {T.shape}", backend, search)
    if config is not None:
        try:
            cfg_arr = np.array([_check_config(config)], dtype=np.int64)
        except ValueError as exc:
            return _fail(IKStatus.INVALID_INPUT, str(exc), backend, search)
    qp = None
    if q_prev is not None:
        if type(q_prev) is np.ndarray and q_prev.dtype == np.float64 and q_prev.shape == (7,):
            # the common case skips _real_array's conversions; the copy is C-contiguous and writable as the
            # kernel's compiled signature is (a strided or read-only array would compile another one)
            qp, why = q_prev.copy(), None
        else:
            qp, why = _real_array(q_prev, "q_prev", (7,))
        if why:
            return _fail(IKStatus.INVALID_INPUT, why, backend, search)
        # (over a list: numpy's isfinite + all was 3 us of a solve here)
        vals = qp.tolist()
        if not (all(map(math.isfinite, vals)) and -Q_PREV_MAX_ABS_RAD <= min(vals)
                and max(vals) <= Q_PREV_MAX_ABS_RAD):
            return _fail(IKStatus.INVALID_INPUT, f"q_prev must be 7 finite joint angles within "
                         f"+-{Q_PREV_MAX_ABS_RAD:.6g} rad, got {vals}", backend, search)
    if lower_rad is not None or upper_rad is not None:
        why, lower_rad, upper_rad = _check_limits(lower_rad, upper_rad)
        if why:
            return _fail(IKStatus.INVALID_INPUT, why, backend, search)
    status, message, T, notes, singular, cos_t4 = _precheck(arm, T, backend)
    if status is not None:
        return _fail(status, message, backend, search)
    projected = bool(notes) and notes[0].startswith("rotation not orthonormal")
    lo, hi = _limits(arm, lower_rad, upper_rad)
    if (lower_rad is not None or upper_rad is not None) and (lo > hi).any():
        bad = [int(j) + 1 for j in np.nonzero(lo > hi)[0]]
        return IKResult(False, IKStatus.JOINT_LIMITS, message=f"the requested joint windows are empty for joint(s) "
                        f"{bad} (after intersecting with the arm's limits)", backend=backend, search=search,
                        rotation_projected=projected)
    if config is not None:
        stages = [cfg_arr]
    elif qp is not None:
        stages = _first_stages(qp)
    else:
        stages = [_ALL_CONFIGS_I64]
    ctx = (notes, singular, projected, backend, search)
    run = _solve_fast if backend == "numba" else _solve_numpy
    res = run(arm, T, qp, stages, lo, hi, opts, ctx)
    cfg_req = None if config is None else tuple(int(c) for c in cfg_arr[0])
    rctx = (notes, singular, stages, backend, search, projected)  # what an answer replacing the search's needs
    slack = _rounding_slack_rad(cos_t4) if abs(cos_t4) > _SLACK_COS else 0.0  # (the common case: one comparison)
    if slack != 0.0:
        # the search again within the widened limits, its answer clipped onto the limits (_clipped): kept where it
        # verifies and comes from an earlier stage, or the same one with a lower objective. (Both: the compiled
        # search within limits 3.5e-12 .. 7e-12 wider answered 7e-4 worse at one humanoid pose, an arc end lost.)
        lo_s, hi_s = _widened(lo, hi, slack)
        wide = run(arm, T, qp, stages, lo_s, hi_s, opts, ctx)
        if wide.ok:
            clipped = _clipped(arm, T, qp, lo, hi, lo_s, hi_s, opts, wide, slack, rctx)
            if clipped is not None and (not res.ok or (_stage_of(stages, clipped.config), clipped.objective)
                                        < (_stage_of(stages, res.config), res.objective)):
                res = clipped
    if 1.0 - _STRAIGHT_SNAP <= abs(cos_t4) < 1.0:
        # the pose fixes t4 only to its rounding here: solved at t4 = 0 (+-pi) exactly too (STRAIGHT_SNAP_ULPS)
        res = _straightened(arm, T, qp, stages, lo, hi, opts, ctx, rctx, cos_t4, res)
    if search != "global":
        return res
    # the search's answer re-split first, then the refinement against that: Gauss-Newton from q_prev ends off
    # the group (t4 ~5e-6 beside a 3-5-7 group, 3e-5 worse than its best split, where it went first)
    if res.ok:
        res = _with_coaxial_split(arm, T, qp, lo, hi, opts, res, cfg_req, rctx)
    if qp is not None:
        # (also wherever the answer has a joint more than pi from q_prev's: the far side of the +-pi seam, a turn
        # the real joint cannot make for a small move; see _seam_away)
        refined = _with_refined(arm, T, qp, lo, hi, opts, cfg_req, res, rctx, _seam_away(res, qp))
        if refined is not res:
            res = _with_coaxial_split(arm, T, qp, lo, hi, opts, refined, cfg_req, rctx)
    if (res.status == IKStatus.JOINT_LIMITS and singular
            and (config is not None or lower_rad is not None or upper_rad is not None)):
        res = _coaxial_rescue(arm, T, qp, lo, hi, opts, res, cfg_req, rctx, options)
    if res.status == IKStatus.JOINT_LIMITS and cos_t4 >= math.cos(NEAR_MISS_ELBOW_RAD):  # (see NEAR_MISS_ELBOW_RAD)
        res = _near_miss_rescue(arm, T, qp, lo, hi, opts, res, cfg_req, rctx)
    return res


def _rounding_slack_rad(cos_t4: float) -> float:
    """ROUNDING_SLACK_EPS * eps / |sin t4| where that exceeds LIMIT_TOL_RAD - ROOT_WIDEN_RAD (the margin beyond the
    arcs' ends), else 0 (see ROUNDING_SLACK_EPS)."""
    c = min(abs(cos_t4), 1.0)
    sin_t4 = math.sqrt(max((1.0 - c) * (1.0 + c), 2.0 * ELBOW_STRAIGHT_TOL))  # (the straight band's edge at most)
    return ROUNDING_SLACK_EPS * FLOAT_EPS / sin_t4 if sin_t4 < ROUNDING_SLACK_SIN else 0.0


_SLACK_COS = math.sqrt(1.0 - ROUNDING_SLACK_SIN ** 2)  # |cos t4| above this: |sin t4| below ROUNDING_SLACK_SIN


_STRAIGHT_SNAP = STRAIGHT_SNAP_ULPS * FLOAT_EPS
_STRAIGHT_NOTE = ("elbow within rounding of straight or folded: solved with the wrist on the exactly straight (folded) "
                  "distance, t4 = 0 (+-pi), the pose fixing t4 only to ~sqrt(eps) there")


def _straightened(arm, T, qp, stages, lo, hi, opts, ctx, rctx, cos_t4, res):
    """res, or the answer of the search for T with its wrist moved along p_SW onto the exactly straight (folded)
    distance, a hair beyond so that cos t4 clamps to +-1, where that verifies against T itself and comes from an
    earlier stage or scores lower."""
    p_sw, dist, _ = wrist_geometry(arm, T[None])
    straight = cos_t4 > 0.0
    reach = arm.d_se_m + arm.d_ew_m if straight else abs(arm.d_se_m - arm.d_ew_m)
    if reach < SHOULDER_TOL_M:
        return res
    T_s = T.copy()
    # (8 eps beyond, so that cos t4 computes to +-1; where rounding still leaves it inside (folded, d_se ~ d_ew: the
    # shift in cos is 16 eps (d_se - d_ew)^2 / (2 d_se d_ew)) the answer is just another candidate, verified below)
    T_s[:3, 3] += (reach / float(dist[0]) * (1.0 + (8.0 if straight else -8.0) * FLOAT_EPS) - 1.0) * p_sw[0]
    run = _solve_fast if ctx[3] == "numba" else _solve_numpy
    # where the search answered, its (lambda2, lambda6) alone, stage by stage (t4 = 0 makes lambda4 = +-1 one): the
    # two poses are a few 1e-15 m apart, their objectives per configuration ~1e-8 (a search of 2 configurations, not 8)
    own = stages
    if res.ok:
        masks = [(st[:, 0] == res.config[0]) & (st[:, 2] == res.config[2]) for st in stages]
        own = [st[m] for st, m in zip(stages, masks, strict=True) if m.any()]
    alt = run(arm, T_s, qp, own, lo, hi, opts, ctx)
    # (the objective first, from the kernel's own check against T_s; then the check against T itself)
    if not alt.ok or (res.ok and (_stage_of(stages, alt.config), alt.objective)
                      >= (_stage_of(stages, res.config), res.objective)):
        return res
    got = _verified(arm, T, alt.q, qp, lo, hi, opts)
    if got is None:
        return res
    total, perr, aerr = got
    if res.ok and (_stage_of(stages, alt.config), total) >= (_stage_of(stages, res.config), res.objective):
        return res
    return _replaced(arm, T, qp, lo, hi, alt.q, total, alt.config, perr, aerr, _STRAIGHT_NOTE, False, rctx)


def _stage_of(stages, cfg) -> int:
    """The index of the first stage (of solve()'s) that holds configuration cfg."""
    return next(k for k, configs in enumerate(stages) if cfg in _row_tuples(configs))


def _widened(lo, hi, slack):
    """[lo, hi] widened by slack rad on every side short of the +-pi seam (which stays a limit)."""
    return (np.where(lo > -math.pi, np.maximum(lo - slack, -math.pi), lo),
            np.where(hi < math.pi, np.minimum(hi + slack, math.pi), hi))


def _clipped(arm, T, qp, lo, hi, lo_s, hi_s, opts, res, slack, rctx):
    """The answer res of a search within the widened limits [lo_s, hi_s], clipped onto [lo, hi] and verified
    (res itself where it is within them); None where the clipped joints miss the pose's tolerances."""
    q = np.minimum(np.maximum(res.q, lo), hi)
    if np.array_equal(q, res.q):
        return res
    got = _verified(arm, T, q, qp, lo, hi, opts)
    if got is None:
        return None
    total, perr, aerr = got
    sin_t4 = ROUNDING_SLACK_EPS * FLOAT_EPS / slack  # (_rounding_slack_rad's sine, its floor included)
    note = (f"elbow next to straight or folded (|sin t4| = {sin_t4:.2g}): the closed "
            f"form's rounding there (~eps / |sin t4|) exceeds the limit tolerance, so the search ran with the limits "
            f"{slack:.2g} rad wider and the answer was clipped onto them (by {float(np.max(np.abs(q - res.q))):.2g} "
            f"rad)")
    return _replaced(arm, T, qp, lo_s, hi_s, q, total, res.config, perr, aerr, note, False, rctx)


_NEAR_MISS_NOTE = ("a joint on its limit next to a stretched elbow, where the closed form's rounding (~1e-16 / |t4|) "
                   "put a joint past a limit at every arm angle: solved by Gauss-Newton from the arm angle nearest "
                   "the limits")


def _verified(arm, T, q, qp, lo, hi, opts):
    """(total objective, position error, orientation error) of joints q where FK(q) is pose T to the tolerances and
    q is within [lo, hi], else None."""
    Tq = forward_kinematics(arm, q)
    perr, aerr = pose_error(T, Tq)
    if perr > opts.pos_tol_m or aerr > opts.rot_tol_rad or not (np.all(q >= lo) and np.all(q <= hi)):
        return None
    return _total(arm, T, q, qp, opts, Tq), float(perr), float(aerr)


def _near_miss_rescue(arm, T, qp, lo, hi, opts, res, config, rctx):
    """A JOINT_LIMITS next to a stretched elbow: the best verified refine.near_miss answer over the configurations
    searched (the requested one), moved along the self-motion where that verifies and scores lower; else res."""
    best = None
    for row in _row_tuples(np.concatenate(rctx[2])):
        q = near_miss(arm, T, row, lo, hi)
        cfg = None if q is None else _label(q, row)
        if q is None or (config is not None and cfg != tuple(config)):
            continue
        got = _verified(arm, T, q, qp, lo, hi, opts)
        if got is not None and (best is None or got[0] < best[1][0]):
            best = (q, got, cfg)
    if best is None:
        return res
    q, got, cfg = best
    mid, half = arm.mid_rad, arm.half_range_rad
    polished = near_miss_polished(arm, T, q, lo, hi, lambda x: _objective_of(x, mid, half, opts.beta, opts.gamma, qp))
    if polished is not q and _label(polished, cfg) == cfg:
        got2 = _verified(arm, T, polished, qp, lo, hi, opts)
        if got2 is not None and got2[0] < got[0]:
            q, got = polished, got2
    total, perr, aerr = got
    return _replaced(arm, T, qp, lo, hi, q, total, cfg, perr, aerr, _NEAR_MISS_NOTE, False, rctx)


def _coaxial_rescue(arm, T, qp, lo, hi, opts, res, config, rctx, options):
    """A JOINT_LIMITS of a requested configuration or window at a stretched elbow: the pose solved without them,
    and that answer's coaxial group split within them (coaxial.best_split); res where that gives nothing. At a
    coaxial posture every solution is a split of its group (or of an image's), so the closed form's slice of the
    family, which the restricted search sees, can miss every one inside (a +-0.01 window on t3 around a solution,
    (1, 1, 1) requested where t4 = t6 = 0)."""
    free = solve(arm, T, q_prev=qp, **options)
    if not free.ok or not coaxial.may_have_group(free.q):
        return res
    everything = {(a, b) for a in (1, -1) for b in (1, -1)}
    got = _coaxial_answer(arm, T, free.q, qp, lo, hi, opts, config, everything, free.config, must_beat=False)
    if got is None:
        return res
    q, total, cfg, perr, aerr = got
    return _replaced(arm, T, qp, lo, hi, q, total, cfg, perr, aerr, _COAXIAL_NOTE, True, rctx)


def _seam_away(res, qp) -> bool:
    """res's answer has a joint more than pi from q_prev's: for a small move, the far side of the +-pi seam or a
    jump across the workspace. Domain defects next to the seam did both (a tangent joint on its extreme at a limit
    beside a seam cut: the humanoid, t2 on its limit, t3 and t5 on -pi / +pi, a 2e-6 rad move answered with t5 2 pi
    round; t1, t3, t5, t7 on +-pi with t2, t4 on limits, a 1e-5 rad move answered 5 rad away; compiled search);
    the refinement from q_prev then runs whatever the band (refine.py; it returns at once where FK(q_prev) is not
    within its reach of the pose)."""
    if not res.ok:
        return False
    return max(abs(a - b) for a, b in zip(res.q.tolist(), qp.tolist(), strict=True)) > math.pi


def _with_refined(arm, T, qp, lo, hi, opts, config, res, rctx, always=False):
    """res, or the Gauss-Newton refinement from q_prev where it runs (always: outside its band and edge gates too)
    and scores better (_refined)."""
    ref = _refined(arm, T, qp, lo, hi, opts, config, res.q if res.ok else None, always)
    if ref is None:
        return res
    q, total, cfg, perr, aerr = ref
    note = _SEAM_REFINED_NOTE if always and not _near_refine_band(qp) else _REFINED_NOTE
    return _replaced(arm, T, qp, lo, hi, q, total, cfg, perr, aerr, note, False, rctx)


_SEAM_REFINED_NOTE = ("refined from q_prev on the full forward kinematics: the arm-angle search answered with a joint "
                      "on the far side of the +-pi seam from q_prev's")


def _replaced(arm, T, qp, lo, hi, q, total, cfg, perr, aerr, note, singular_always, rctx):
    """The IKResult of an answer that replaces the search's (a refinement, a coaxial split): its singular flags'
    notes and note added to the pose's, its arm angle in configuration cfg, the domains computed on first access.
    SINGULAR where singular_always, the pose is (rctx) or the answer is at the fallback."""
    notes, singular, stages, backend, search, projected = rctx
    flags = int(_singular_flags(q))
    all_notes = list(notes) + _notes_from_flags(flags, qp is not None) + [note]
    K, _ = coefficients(arm, T[None], np.array([cfg[1]], dtype=float))
    all_cfgs = np.concatenate(stages)

    def lazy(cfg=cfg, all_cfgs=all_cfgs):
        doms = _domains_of(arm, T, all_cfgs, lo, hi)
        return doms.get(cfg), doms
    return IKResult(True, IKStatus.SINGULAR if (singular_always or singular or flags) else IKStatus.OK, q,
                    float(arm_angle_of(K, q[None])[0]), cfg, message="; ".join(dict.fromkeys(all_notes)),
                    objective=total, position_error_m=perr, orientation_error_rad=aerr, lazy=lazy, backend=backend,
                    search=search, rotation_projected=projected)


_COAXIAL_NOTE = ("joints of one coaxial group (t2, t4 / t4, t6 at 0: joints 1, 3, 5 / 3, 5, 7 on one axis line) "
                 "re-split: the pose fixes only their sum")


def _wrap_pi(x: float) -> float:
    return math.remainder(x, 2.0 * math.pi)


def _siblings(q, cfg, allowed):
    """[(q, cfg)] and q's images in the other shoulder / wrist configurations whose (lambda2, lambda6) are in allowed,
    each with its configuration: (t1 + pi, -t2, t3 + pi) and (t5 + pi, -t6, t7 + pi) give the same R03 / R47
    (spherical shoulder and wrist); none where t2 (t6) is within COAXIAL_TOL_RAD of 0 (a group's joint: the same
    family)."""
    out = [(q, cfg)]
    flips = []
    if abs(q[1]) > coaxial.COAXIAL_TOL_RAD:
        flips.append((0, 1, 2))
    if abs(q[5]) > coaxial.COAXIAL_TOL_RAD:
        flips.append((4, 5, 6))
    for n in range(1, 1 << len(flips)):
        c = q.copy()
        lam = list(cfg)
        for b, (ia, im, ib) in enumerate(flips):
            if (n >> b) & 1:
                c[ia], c[im], c[ib] = _wrap_pi(c[ia] + math.pi), -c[im], _wrap_pi(c[ib] + math.pi)
                lam[0 if ia == 0 else 2] *= -1
        if (lam[0], lam[2]) in allowed:
            out.append((c, tuple(lam)))
    return out


def _label(q, base):
    """The configuration of joints q: the sign of t2, t4, t6, or base's where that joint is exactly 0 (there it
    belongs to both, and base is the one searched: its domain holds the answer)."""
    return tuple(b if q[j] == 0.0 else (1 if q[j] > 0.0 else -1) for j, b in zip((1, 3, 5), base, strict=True))


def _coaxial_answer(arm, T, q_answer, qp, lo, hi, opts, config, allowed, base_cfg, must_beat=True):
    """(q, total, configuration, position error, orientation error) of answer q_answer's coaxial group re-split
    (coaxial.best_split), in its own configuration base_cfg and in the other (lambda2, lambda6) of allowed (each
    configuration's family is its group's splits there: the arm angle only turns the group), the best that
    verifies (FK, limits, the requested configuration) and scores better than q_answer by more than 1e-12 (or, with
    must_beat False, at all: q_answer outside lo, hi or the configuration), else None."""
    best = None
    f_best = _total(arm, T, q_answer, qp, opts) - 1e-12 if must_beat else math.inf
    for start, base in _siblings(q_answer, tuple(base_cfg), allowed):
        q = coaxial.best_split(arm, T, start, qp, lo, hi, opts.beta, opts.gamma)
        if q is None:
            continue
        cfg = _label(q, base if config is None else config)
        if config is not None and cfg != tuple(config):
            continue  # (t4 = 0 is both lambda4, and t2 = 0 (t6 = 0) both lambda2 (lambda6): not another sign)
        got = _verified(arm, T, q, qp, lo, hi, opts)
        if got is not None and got[0] < f_best:
            best, f_best = (q, got[0], cfg, got[1], got[2]), got[0]
    return best


def _allowed_pairs(configs) -> set:
    """The (lambda2, lambda6) of a stage's configurations."""
    return {(int(c[0]), int(c[2])) for c in configs}


def _stage_pairs(stages, q):
    """The (lambda2, lambda6) of the first stage that holds answer q's (either sign where t2 / t6 is within
    COAXIAL_TOL_RAD of 0; lambda4 not looked at: t4 is, in a coaxial group): the stage its search came from."""
    tol = coaxial.COAXIAL_TOL_RAD
    l2s = (1, -1) if abs(q[1]) <= tol else ((1,) if q[1] > 0.0 else (-1,))
    l6s = (1, -1) if abs(q[5]) <= tol else ((1,) if q[5] > 0.0 else (-1,))
    for st in stages:
        pairs = _allowed_pairs(st)
        if any((a, b) in pairs for a in l2s for b in l6s):
            return pairs
    return _allowed_pairs(stages[-1])


def _with_coaxial_split(arm, T, qp, lo, hi, opts, res, config, rctx):
    """res, or its coaxial group re-split (coaxial.best_split) where that verifies and scores better."""
    if not coaxial.may_have_group(res.q):  # (the common case returns here: ~0.3 us)
        return res
    if qp is not None and opts.gamma >= opts.beta and np.array_equal(res.q, qp):
        return res  # q_prev itself solves the pose: nothing scores lower (triangle inequality)
    stages = rctx[2]
    got = _coaxial_answer(arm, T, res.q, qp, lo, hi, opts, config, _stage_pairs(stages, res.q), res.config)
    if got is None:
        return res
    q, total, cfg, perr, aerr = got
    return _replaced(arm, T, qp, lo, hi, q, total, cfg, perr, aerr, _COAXIAL_NOTE, True, rctx)


_REFINED_NOTE = ("refined from q_prev on the full forward kinematics (t2 or t6 next to 0, or the elbow next to "
                 "straight, where the arm-angle closed form carries rounding past a joint limit)")


def _singular_flags(q) -> np.ndarray:
    """The fallback's flags of joints q (..., 7) (1: t2 = 0, 2: t6 = 0, to SINGULAR_SIN), as the search reports
    them for its answers."""
    q = np.asarray(q)
    sing = (np.abs(np.sin(q[..., [1, 5]])) < SINGULAR_SIN) & (np.cos(q[..., [1, 5]]) > 0.0)
    return sing[..., 0] * 1 + sing[..., 1] * 2


def _total(arm, T, q, qp, opts, Tq=None) -> float:
    """The search's total objective of joints q for pose T: objective + alpha * ||T - FK(q)||_F (qp None: without
    the q_prev term)."""
    Tq = forward_kinematics(arm, q) if Tq is None else Tq
    return float(_objective_of(q[None], arm.mid_rad, arm.half_range_rad, opts.beta, opts.gamma,
                               None if qp is None else qp[None])[0]
                 + opts.alpha * np.linalg.norm(T - Tq))


def _near_refine_band(qp) -> bool:
    return min(abs(math.sin(qp[1])), abs(math.sin(qp[3])), abs(math.sin(qp[5]))) < REFINE_NEAR_SIN


def _refined(arm, T, qp, lo, hi, opts, config, q_answer, always=False):
    """Gauss-Newton from q_prev (refine.py) for a small move next to t2 = 0 / t6 = 0 or a straight elbow: (q, total
    objective, configuration, position error, orientation error) where it verifies (FK within the tolerances,
    within [lo, hi], in config if one is asked for) and scores better than the search's answer q_answer (None:
    there is none) by more than rounding, else None. Both back ends, solve and solve_batch."""
    if not (always or _near_refine_band(qp)) or (q_answer is not None and np.array_equal(q_answer, qp)):
        return None  # (q_prev itself is the answer where it solves the pose: nothing scores better)
    if q_answer is not None and not (always or np.any(qp <= lo + REFINE_EDGE_RAD) or
                                     np.any(qp >= hi - REFINE_EDGE_RAD)):
        return None  # no joint next to a limit: the closed form's rounding costs nothing there
    perr, aerr = pose_error(T, forward_kinematics(arm, qp))
    if perr > REFINE_REACH_M or aerr > REFINE_REACH_RAD:
        return None
    mid, half = arm.mid_rad, arm.half_range_rad

    def objective(q):
        return _objective_of(q, mid, half, opts.beta, opts.gamma, qp)

    q = refine_from(arm, T, qp, lo, hi, objective)
    if q is None:
        return None
    got = _verified(arm, T, q, qp, lo, hi, opts)
    if got is None:
        return None
    cfg = tuple(int(c) for c in config_of(q))
    if config is not None and cfg != config:
        return None
    total, perr, aerr = got
    if q_answer is not None and not total < _total(arm, T, q_answer, qp, opts) - 1e-12:
        return None
    return q, total, cfg, perr, aerr


def _solve_numpy(arm, T, qp, stages, lo, hi, opts, ctx) -> IKResult:
    notes, singular, projected, backend, search = ctx
    Ts = T[None]
    domains = {}
    n_arcs_total = 0
    for configs in stages:
        P = len(configs)
        pr = _build_problems(arm, Ts, np.zeros(P, dtype=int), configs, np.tile(lo, (P, 1)), np.tile(hi, (P, 1)))
        psi, q, f, flags, n_arcs = _solve_problems(arm, Ts, pr, None if qp is None else np.tile(qp, (P, 1)), opts)
        n_arcs_total += int(n_arcs.sum())
        for i in range(P):
            cfg = tuple(int(c) for c in configs[i])
            domains[cfg] = domain_from_arcs(cfg, pr.bounds[i], pr.joint_ok[i], pr.feasible[i], pr.K[i],
                                            pr.seams[i], pr.isolated[i])
        if np.any(np.isfinite(f)):
            i = int(np.argmin(f))
            cfg = tuple(int(c) for c in configs[i])
            perr, aerr = pose_error(T, forward_kinematics(arm, q[i]))
            all_notes = list(notes) + _notes_from_flags(int(flags[i]), qp is not None)
            status = IKStatus.SINGULAR if (singular or flags[i]) else IKStatus.OK
            return IKResult(True, status, q[i].copy(), float(psi[i]), cfg, domain=domains[cfg],
                            message="; ".join(all_notes), objective=float(f[i]), position_error_m=float(perr),
                            orientation_error_rad=float(aerr), domains=domains, backend=backend, search=search,
                            rotation_projected=projected)
    preferred = tuple(int(c) for c in stages[0][0])
    return IKResult(False, IKStatus.JOINT_LIMITS, domain=domains.get(preferred), config=None,
                    message=_joint_limits_why(n_arcs_total, notes), domains=domains, backend=backend,
                    search=search, rotation_projected=projected)


def _joint_limits_why(n_arcs: int, notes) -> str:
    if n_arcs == 0:
        why = "no feasible arm angle under the joint limits in any allowed configuration"
    else:
        why = (f"{n_arcs} feasible arm-angle arc(s) exist, but no candidate passed the forward-kinematics "
               "check (numerical failure)")
    return "; ".join([why] + list(notes))


def _domains_of(arm, T, configs, lo, hi) -> dict:
    P = len(configs)
    pr = _build_problems(arm, T[None], np.zeros(P, dtype=int), configs, np.tile(lo, (P, 1)), np.tile(hi, (P, 1)))
    return {tuple(int(c) for c in configs[i]): domain_from_arcs(tuple(int(c) for c in configs[i]), pr.bounds[i],
                                                                pr.joint_ok[i], pr.feasible[i], pr.K[i],
                                                                pr.seams[i], pr.isolated[i])
            for i in range(P)}


# Stages of the configuration search, built once: all 8, or q_prev's own first (with its neighbours across t2 = 0,
# t4 = 0 and / or t6 = 0 where q_prev is within CROSSING_RAD of them) and then the others, each in ALL_CONFIGS'
# order.
_ALL_CONFIGS_I64 = np.ascontiguousarray(ALL_CONFIGS, dtype=np.int64)


def _first_stage_rows(i: int, near2: bool, near4: bool, near6: bool) -> np.ndarray:
    own = _ALL_CONFIGS_I64[i]
    return np.array([(near2 or c[0] == own[0]) and (near4 or c[1] == own[1]) and (near6 or c[2] == own[2])
                     for c in _ALL_CONFIGS_I64])


_STAGES_FROM_OWN = {(i, n2, n4, n6): [np.ascontiguousarray(_ALL_CONFIGS_I64[m]),
                                      np.ascontiguousarray(_ALL_CONFIGS_I64[~m])]
                    for i in range(8) for n2 in (False, True) for n4 in (False, True) for n6 in (False, True)
                    for m in [_first_stage_rows(i, n2, n4, n6)]}
_USE_ALL = {n: np.ones(n, dtype=bool) for n in range(1, 9)}
# the rows of those stage arrays as config tuples (a tuple of numpy ints costs ~2 us per answer)
_ROW_TUPLES = {id(a): [tuple(r) for r in a.tolist()]
               for a in [_ALL_CONFIGS_I64] + [a for st in _STAGES_FROM_OWN.values() for a in st]}


def _first_stages(qp) -> list:
    """The configuration stages for q_prev: its own (and its neighbours across a singularity it is next to), then
    the rest (see CROSSING_RAD)."""
    return _STAGES_FROM_OWN[(_config_index(qp), abs(qp[1]) < CROSSING_RAD, abs(qp[3]) < CROSSING_RAD,
                             abs(qp[5]) < CROSSING_RAD)]


def _row_tuples(configs) -> list:
    rows = _ROW_TUPLES.get(id(configs))
    return rows if rows is not None else [tuple(r) for r in configs.tolist()]
# the kernel's out_info: config index, total, psi, pos err, ang err, flags, arcs, unverified candidates,
# objective evaluations, derivative evaluations (the last two: the global search's work, for the benchmark)
N_INFO = 10


def _config_index(q) -> int:
    """Row of ALL_CONFIGS holding config_of(q) (sign of theta2, theta4, theta6; 0 counts as +1)."""
    return (4 if q[1] < 0 else 0) + (2 if q[3] < 0 else 0) + (1 if q[5] < 0 else 0)


def _solve_fast(arm, T, qp, stages, lo, hi, opts, ctx) -> IKResult:
    """solve() through the compiled kernel (same closed forms and domain as the numpy path)."""
    notes, singular, projected, backend, search = ctx
    has_prev = qp is not None
    qprev = qp if has_prev else _ZERO7
    examined = []
    n_arcs = 0
    wf, wi, wb = _work_buffers()
    for configs in stages:
        q = np.empty(7)
        out = np.zeros(N_INFO)
        _fast.solve_configs_ws(T, arm.geometry_m, lo, hi, arm.mid_rad, arm.half_range_rad, qprev, has_prev,
                               configs, arm.d_m, arm.alpha_rad, opts.packed, _USE_ALL[len(configs)], q, out, wf, wi,
                               wb)
        info = out.tolist()  # Python floats: each read of a numpy scalar costs ~0.1 us here
        examined.append(configs)
        n_arcs += int(info[6])
        if info[0] >= 0:
            cfg = _row_tuples(configs)[int(info[0])]
            flags = int(info[5])
            all_notes = list(notes) + _notes_from_flags(flags, has_prev) if flags else notes
            status = IKStatus.SINGULAR if (singular or flags) else IKStatus.OK
            all_cfgs = examined[0] if len(examined) == 1 else np.concatenate(examined)

            def lazy(cfg=cfg, all_cfgs=all_cfgs):
                doms = _domains_of(arm, T, all_cfgs, lo, hi)
                return doms[cfg], doms
            return IKResult(True, status, q, info[2], cfg, message="; ".join(all_notes) if all_notes else "",
                            objective=info[1], position_error_m=info[3], orientation_error_rad=info[4], lazy=lazy,
                            backend=backend, search=search, rotation_projected=projected)
    if n_arcs:
        # feasible arcs, but no compiled candidate verified (an arc ~1e-12 wide between joints pinned by the
        # limits: lower = upper for joints 5 and 7 of iiwa14 at one pose); the numpy search steps its arc ends
        # inside by what verifies (search.resolve_cut, _polish_ends). Rare: a failed solve with arcs only.
        why = (f"the compiled search's candidates on {n_arcs} feasible arm-angle arc(s) failed the forward-kinematics "
               "check; answered by the numpy search")
        res = _solve_numpy(arm, T, qp, stages, lo, hi, opts, (list(notes) + [why], singular, projected, backend,
                                                                search))
        if res.ok:
            return res
    all_cfgs = np.concatenate(examined)
    preferred = _row_tuples(stages[0])[0]

    def lazy_fail(all_cfgs=all_cfgs, preferred=preferred):
        doms = _domains_of(arm, T, all_cfgs, lo, hi)
        return doms.get(preferred), doms
    return IKResult(False, IKStatus.JOINT_LIMITS, message=_joint_limits_why(n_arcs, notes), lazy=lazy_fail,
                    backend=backend, search=search, rotation_projected=projected)


_ZERO7 = np.zeros(7)
_WORK = threading.local()


def _work_buffers():
    """This thread's work buffers for the compiled kernel (a solve overwrites them all; threads solve at once)."""
    work = getattr(_WORK, "buffers", None)
    if work is None:
        work = _WORK.buffers = _fast.new_work()
    return work


def solve_all(arm: ArmModel, T, **options) -> dict:
    """The best solution in each of the 8 configurations: {config: IKResult}."""
    return {tuple(int(c) for c in cfg): solve(arm, T, config=tuple(cfg), **options) for cfg in ALL_CONFIGS}


def feasible_arm_angles(arm: ArmModel, T, config, lower_rad=None, upper_rad=None) -> FeasibleDomain:
    """Closed-form feasible psi domain of pose T (4, 4) in configuration (lambda2, lambda4, lambda6).

    Raises ValueError for an invalid or unreachable pose (the domain is then undefined).
    """
    if np.iscomplexobj(T):
        raise ValueError("INVALID_INPUT: pose must be real, got a complex array")
    T = np.asarray(T, dtype=float)
    if T.shape != (4, 4):
        raise ValueError(f"INVALID_INPUT: pose must be 4x4, got shape {T.shape}")
    why, lower_rad, upper_rad = _check_limits(lower_rad, upper_rad)
    if why:
        raise ValueError(f"INVALID_INPUT: {why}")
    status, message, T, _, _, _ = _precheck(arm, T, "numpy")
    if status is not None:
        raise ValueError(f"{status.name}: {message}")
    cfg = np.array([_check_config(config)])
    lo, hi = _limits(arm, lower_rad, upper_rad)
    pr = _build_problems(arm, T[None], np.zeros(1, dtype=int), cfg, lo[None], hi[None])
    return domain_from_arcs(tuple(cfg[0]), pr.bounds[0], pr.joint_ok[0], pr.feasible[0], pr.K[0], pr.seams[0],
                            pr.isolated[0])


# Per-row status codes of solve_batch(return_status=True), in IKStatus order.
BATCH_STATUSES = (IKStatus.OK, IKStatus.SINGULAR, IKStatus.UNREACHABLE, IKStatus.JOINT_LIMITS,
                  IKStatus.INVALID_INPUT)


def solve_batch(arm: ArmModel, Ts, q_prev=None, config=None, return_status: bool = False, **options):
    """Vectorized IK of poses Ts (N, 4, 4) -> (Q (N, 7) rad, ok (N,) bool). Rows that fail are NaN.

    Same objective and search as solve(); the compiled kernel runs the poses in parallel (numba prange),
    the numpy path all poses and configurations together. config: one (l2, l4, l6) for all rows, else all 8
    (with q_prev (N, 7) or (7,): each row's own configuration first, with its neighbours across a singularity as
    in solve(), the others for the rows that fail).
    return_status=True also returns an (N,) array of IKStatus (OK, SINGULAR, UNREACHABLE, JOINT_LIMITS,
    INVALID_INPUT per row). Malformed call-level arguments (Ts not (N, 4, 4) real, config, q_prev) raise
    IKInputError (a ValueError whose status is INVALID_INPUT) with a message.
    """
    opts = _options(options)
    backend = resolve_backend(opts.backend)
    if np.iscomplexobj(Ts):
        raise IKInputError("INVALID_INPUT: Ts must be real, got a complex array")
    try:
        Ts = np.asarray(Ts, dtype=float)
    except (TypeError, ValueError) as exc:
        raise IKInputError(f"INVALID_INPUT: Ts is not a numeric array: {exc}") from exc
    if Ts.ndim != 3 or Ts.shape[1:] != (4, 4):
        raise IKInputError(f"INVALID_INPUT: Ts must be (N, 4, 4), got {Ts.shape}")
    try:
        configs = np.array([_check_config(config)], dtype=np.int64) if config is not None else _ALL_CONFIGS_I64
    except ValueError as exc:
        raise IKInputError(f"INVALID_INPUT: {exc}") from exc
    N = len(Ts)
    qp = None
    if q_prev is not None:
        arr, why = _real_array(q_prev, "q_prev")
        if why:
            raise IKInputError(f"INVALID_INPUT: {why}")
        try:
            qp = np.ascontiguousarray(np.broadcast_to(arr, (N, 7)), dtype=float)
        except ValueError as exc:
            raise IKInputError(f"INVALID_INPUT: q_prev must be (7,) or ({N}, 7), got {arr.shape}") from exc
    Q = np.full((N, 7), np.nan)
    ok = np.zeros(N, dtype=bool)
    code = np.full(N, 3, dtype=np.int64)  # JOINT_LIMITS unless something else applies
    valid = validate_poses(Ts)
    code[~valid] = 4
    Tsafe = np.where(valid[:, None, None], Ts, np.eye(4))
    orth = orthonormality_error(Tsafe)
    proj = valid & (orth > ORTHONORMAL_EXACT_TOL)
    if np.any(proj):
        Tsafe[proj] = project_rotations(Tsafe[proj])
    p_sw, dist, cos_t4 = wrist_geometry(arm, Tsafe)
    at_shoulder = valid & (dist < SHOULDER_TOL_M)
    unreachable = valid & ~at_shoulder & (np.abs(cos_t4) > 1.0 + REACH_TOL)
    code[at_shoulder] = 1
    code[unreachable] = 2
    valid &= ~at_shoulder & ~unreachable
    if qp is not None:
        with np.errstate(invalid="ignore"):
            bad_prev = valid & ~np.all(np.abs(qp) <= Q_PREV_MAX_ABS_RAD, axis=1)  # (NaN fails too)
        code[bad_prev] = 4
        valid &= ~bad_prev
    singular = (np.hypot(p_sw[:, 0], p_sw[:, 1]) == 0.0) | (np.abs(cos_t4) >= 1.0 - ELBOW_STRAIGHT_TOL)
    flags = np.zeros(N, dtype=np.int64)
    if backend == "numba" and N:
        from numba import get_num_threads  # (numba is there: the numba back end runs)

        own_first = qp is not None and config is None
        _fast.solve_batch_kernel(np.ascontiguousarray(Tsafe), valid, arm.geometry_m, arm.lower_rad.copy(),
                                 arm.upper_rad.copy(), arm.mid_rad, arm.half_range_rad,
                                 qp if qp is not None else np.zeros((N, 7)), qp is not None, configs, arm.d_m,
                                 arm.alpha_rad, opts.packed, own_first, Q, ok, flags, get_num_threads())
    elif N:
        _solve_batch_numpy(arm, Tsafe, valid, qp, config, configs, opts, Q, ok, flags)
    # (the kernel marks a row -1 where it found feasible arcs but no verified candidate: solve() answers it, below)
    arcs_unanswered = flags == -1
    flags[arcs_unanswered] = 0
    Q[~ok] = np.nan
    cfg = None if config is None else tuple(int(c) for c in configs[0])

    def coaxial_split(rows):
        # coaxial groups (t4 and t2 or t6 at 0): the group's split, as solve() (_with_coaxial_split)
        with np.errstate(invalid="ignore"):
            near0 = np.abs(Q[rows][:, [1, 3, 5]]) <= coaxial.COAXIAL_TOL_RAD  # (coaxial.may_have_group, per row)
        for i in rows[ok[rows] & near0[:, 1] & (near0[:, 0] | near0[:, 2])].tolist():
            if qp is not None and opts.gamma >= opts.beta and np.array_equal(Q[i], qp[i]):
                continue  # q_prev itself (see _with_coaxial_split)
            # the stage solve() would have answered in: all 8, the requested one, or q_prev's own first
            own = _first_stages(qp[i]) if qp is not None and config is None else [configs]
            q = _coaxial_answer(arm, Tsafe[i], Q[i], None if qp is None else qp[i], arm.lower_rad, arm.upper_rad,
                                opts, cfg, _stage_pairs(own, Q[i]), config_of(Q[i]))
            if q is not None:
                Q[i], flags[i] = q[0], int(_singular_flags(q[0]))

    if opts.search == "global" and N:
        coaxial_split(np.arange(N))  # the search's answers first, then the refinement against them (as solve())
    if qp is not None and opts.search == "global":
        # small moves next to t2 = 0 / t6 = 0: Gauss-Newton from q_prev, as solve() (the arm's own limits)
        with np.errstate(invalid="ignore"):  # (a row with a non-finite q_prev is refused, not refined)
            band = np.min(np.abs(np.sin(qp[:, [1, 3, 5]])), axis=1) < REFINE_NEAR_SIN
            away = ok & (np.max(np.abs(Q - qp), axis=1) > math.pi)  # (as _seam_away)
        if np.any(away):
            # only where q_prev is within the refinement's reach of the pose (_refined's first test, vectorized: a
            # batch with unrelated q_prev rows paid FK(q_prev) in Python for each, 2x its time)
            rows = np.nonzero(away)[0]
            perr, aerr = pose_error(Tsafe[rows], forward_kinematics(arm, qp[rows]))
            away[rows] = (perr <= REFINE_REACH_M) & (aerr <= REFINE_REACH_RAD)
        refined = []
        for i in np.nonzero(valid & (band | away))[0].tolist():
            ref = _refined(arm, Tsafe[i], qp[i], arm.lower_rad, arm.upper_rad, opts, cfg, Q[i] if ok[i] else None,
                           bool(away[i]))
            if ref is not None:
                Q[i], ok[i], flags[i] = ref[0], True, int(_singular_flags(ref[0]))
                refined.append(i)
        coaxial_split(np.array(refined, dtype=np.int64))
    # rows where solve() widens the limits for the closed form's rounding next to a straight or folded elbow
    # (_rounding_slack_rad; |sin t4| < ROUNDING_SLACK_SIN, rare) go through solve(), and, with the global search,
    # solve()'s rescues of a failed row: next to a straight elbow (_near_miss_rescue), and a requested
    # configuration at a stretched or folded one (_coaxial_rescue)
    again = (valid & (np.abs(cos_t4) > _SLACK_COS)) | (arcs_unanswered & ~ok)  # (solve()'s own test; its fallback)
    if opts.search == "global":
        again |= valid & ~ok & ((cos_t4 >= math.cos(NEAR_MISS_ELBOW_RAD)) | (singular & (config is not None)))
    for i in np.nonzero(again)[0].tolist():
        res = solve(arm, Tsafe[i], q_prev=None if qp is None else qp[i], config=cfg, **options)
        Q[i], ok[i] = (res.q, True) if res.ok else (np.nan, False)
        flags[i] = int(_singular_flags(res.q)) if res.ok else 0
    if not return_status:
        return Q, ok
    code[ok] = np.where(singular[ok] | (flags[ok] != 0), 1, 0)
    return Q, ok, np.array([BATCH_STATUSES[c] for c in code], dtype=object)


def _solve_batch_numpy(arm, Tsafe, valid, qp, config, configs, opts, Q, ok, flags_out):
    rows = np.nonzero(valid)[0]
    if config is not None:
        stage_cfgs = [configs]
    elif qp is not None:
        stage_cfgs = ["own", ALL_CONFIGS]
    else:
        stage_cfgs = [ALL_CONFIGS]
    for stage in stage_cfgs:
        rows = rows[~ok[rows]]
        if len(rows) == 0:
            break
        if isinstance(stage, str):
            # q_prev's configuration (and its neighbours across t2 = 0 / t6 = 0 where it is next to them)
            firsts = [_first_stages(qp[r])[0] for r in rows]
            pose_idx = np.repeat(rows, [len(f) for f in firsts])
            cfgs = np.concatenate(firsts)
        else:
            pose_idx = np.repeat(rows, len(stage))
            cfgs = np.tile(stage, (len(rows), 1))
        P = len(pose_idx)
        pr = _build_problems(arm, Tsafe, pose_idx, cfgs, np.tile(arm.lower_rad, (P, 1)),
                             np.tile(arm.upper_rad, (P, 1)))
        _, q, f, flags, _ = _solve_problems(arm, Tsafe, pr, None if qp is None else qp[pose_idx], opts)
        # Best problem per pose (ties: the lower configuration index, as solve()).
        order = np.lexsort((np.arange(P), f, pose_idx))
        first = order[np.r_[True, pose_idx[order][1:] != pose_idx[order][:-1]]]
        sel = first[np.isfinite(f[first])]
        Q[pose_idx[sel]] = q[sel]
        flags_out[pose_idx[sel]] = flags[sel]
        ok[pose_idx[sel]] = True


def warm_up(arm: ArmModel | None = None) -> float:
    """Compile (or load from numba's cache) the kernels before real-time use; returns seconds taken.
    A no-op without numba. Call it at start-up, before streaming begins."""
    import time

    t0 = time.perf_counter()
    if _fast.AVAILABLE:
        arm = arm or ArmModel(0.36, 0.42, 0.4, 0.126, np.full(7, -3.0), np.full(7, 3.0))
        q = np.array([0.1, 0.5, 0.2, 1.0, 0.3, 0.4, 0.5])
        T = forward_kinematics(arm, q)
        for search in SEARCH_CODES:
            solve(arm, T, search=search)
            solve(arm, T, q_prev=q, lower_rad=q - 0.1, upper_rad=q + 0.1, search=search)
            solve_batch(arm, T[None], search=search)
    return time.perf_counter() - t0
