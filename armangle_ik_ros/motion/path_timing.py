"""Time a solved joint path within velocity and acceleration limits and sample it at the stream rate.

A path is (N, 7) joint points with optional time stamps. The stamped motion is the C2 cubic spline through the
points that starts and ends at rest (clamped), so every sample has a consistent position, velocity and
acceleration:

- stamps feasible (that spline stays within v_max and a_max): they are kept;
- stamps too fast: policy "retime" re-times the same geometric path with TOPP-RA (toppra), never faster than
  the stamps anywhere (path speed ds/dt <= 1, with s the stamps' own time), so only the parts that are too fast
  slow down, and the result reports the factor; policy "reject" raises PathTimingError with that factor.

A joint whose spline would swing past its limits between two points (points on or next to a limit: a solved
path riding the edge of its feasible domain) follows instead the shape-preserving cubic through its points
(PCHIP slopes: between two points it stays within their values; zero at both ends for the stamps' own timing,
PCHIP's own end slopes as TOPP-RA's geometry), C1 rather than C2; the other joints keep the C2 spline (clamped,
or not-a-knot as TOPP-RA's geometry). Samples that rounding puts an ulp past a limit are put back on it.

The samples are checked again as the wire will see them (finite differences at the stream period): TOPP-RA
enforces its constraints at grid points only, so a sampled path that exceeds a limit by a little is
stretched uniformly until it does not.
"""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .limits import JointLimits, position_limits

log = logging.getLogger(__name__)

POLICIES = ("retime", "reject")
#: TOPP-RA grid: about this many grid points per path point, bounded (cost is linear in the grid).
_GRID_PER_POINT = 2
_GRID_MIN, _GRID_MAX = 101, 4001
#: TOPP-RA plans within this fraction of the limits: its constraints hold at grid points only.
_TOPPRA_MARGIN = 0.98
#: a sample may pass a joint limit by this much (rounding), no more
_LIMIT_TOL_RAD = 1e-12
#: most samples of one timed path (~2 h at 200 Hz; q, v and a then take ~250 MB): more is a mistake (dt_s)
_MAX_SAMPLES = 1_500_000
#: uniform stretches of a sampled path that still exceeds a limit, before giving up
_STRETCHES = 8


class PathTimingError(ValueError):
    """A path that cannot be timed as asked (stamps too fast with policy "reject", limits left, ...)."""

    def __init__(self, message: str, factor: float | None = None, leaves_limits: bool = False,
                 too_long: bool = False):
        super().__init__(message)
        self.factor = factor
        #: the interpolation between the points leaves the joint limits (not a question of speed)
        self.leaves_limits = leaves_limits
        #: more samples than one path may hold (_MAX_SAMPLES; not a question of speed either)
        self.too_long = too_long


@dataclass(frozen=True)
class SampledPath:
    """A timed path sampled every dt_s: sample k is due k * dt_s after the path starts, at rest at both ends."""

    dt_s: float
    q_rad: np.ndarray            # (M, 7)
    v_rad_s: np.ndarray          # (M, 7)
    a_rad_s2: np.ndarray         # (M, 7)
    point_time_s: np.ndarray     # (N,) when the path passes each input point
    stamped_duration_s: float    # what the stamps asked for
    stamps_kept: bool
    timing: str                  # "stamps", "toppra" (retimed) or "toppra+stretch"

    @property
    def duration_s(self) -> float:
        return (len(self.q_rad) - 1) * self.dt_s

    @property
    def retime_factor(self) -> float:
        """Duration over the stamped duration (1.0 when the stamps are kept)."""
        return self.duration_s / self.stamped_duration_s if self.stamped_duration_s > 0 else 1.0

    def point_sample(self) -> np.ndarray:
        """(N,) index of the first sample at or after each input point's time."""
        return np.minimum(np.ceil(self.point_time_s / self.dt_s - 1e-9).astype(int), len(self.q_rad) - 1)


def discrete_ratios(q_rad: ArrayLike, dt_s: float, limits: JointLimits) -> tuple[float, float]:
    """Largest |dq|/(v_max dt) and |d2q|/(a_max dt^2) over joints of a sampled path (M, 7)."""
    q = np.asarray(q_rad, dtype=float)
    rv = float(np.max(np.abs(np.diff(q, axis=0)) / (limits.velocity_rad_s * dt_s))) if len(q) > 1 else 0.0
    ra = float(np.max(np.abs(np.diff(q, 2, axis=0)) / (limits.acceleration_rad_s2 * dt_s ** 2))) if len(q) > 2 else 0.0
    return rv, ra


def _stamps(time_s, n: int, default_dt_s: float | None) -> np.ndarray:
    if time_s is None:
        if default_dt_s is None or not (math.isfinite(default_dt_s) and default_dt_s > 0):
            raise ValueError(f"a path without stamps needs a finite default_dt_s > 0, got {default_dt_s}")
        return np.arange(n) * float(default_dt_s)
    t = np.asarray(time_s, dtype=float).reshape(-1)
    if t.shape != (n,) or not np.all(np.isfinite(t)):
        raise ValueError(f"time_s must be {n} finite stamps, got shape {np.shape(time_s)}")
    t = t - t[0]
    if np.any(np.diff(t) <= 0.0):
        k = int(np.argmax(np.diff(t) <= 0.0)) + 1
        raise ValueError(f"path stamps must increase strictly (point {k} is not after point {k - 1})")
    return t


def _spline(t: np.ndarray, q: np.ndarray, bc_type: str, lower_rad, upper_rad):
    """The C2 cubic spline through the points (a PPoly over t, axis 0), each joint that it would take past the
    limits between two points replaced by the shape-preserving cubic through that joint's points."""
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(t, q, axis=0, bc_type=bc_type)
    if lower_rad is None or upper_rad is None:
        return spline
    lo_rad, hi_rad = _spline_range(spline)
    points_inside = (q.min(axis=0) >= lower_rad - _LIMIT_TOL_RAD) & (q.max(axis=0) <= upper_rad + _LIMIT_TOL_RAD)
    swings = ((lo_rad < lower_rad - _LIMIT_TOL_RAD) | (hi_rad > upper_rad + _LIMIT_TOL_RAD)) & points_inside
    if not swings.any():
        return spline
    from scipy.interpolate import PPoly

    hull = _shape_preserving(t, q, at_rest=bc_type == "clamped")
    c = spline.c.copy()
    c[:, :, swings] = hull.c[:, :, swings]
    log.info("the C2 spline through the path's points would swing past the limits of joint(s) %s between points: "
             "they follow the shape-preserving (C1) cubic through their points instead",
             ", ".join(str(j + 1) for j in np.flatnonzero(swings)))
    return PPoly(c, t)


def _shape_preserving(t: np.ndarray, q: np.ndarray, at_rest: bool):
    """Cubic Hermite through the points with PCHIP's slopes (Fritsch-Carlson, scipy's PchipInterpolator), at_rest:
    zero at both ends (the stamps' own timing). Within each interval it is monotone between its two points'
    values (PCHIP's slopes satisfy the Fritsch-Carlson bounds, and a zero end slope keeps them), so it never
    leaves the points' range. As TOPP-RA's geometry the ends keep PCHIP's slopes: TOPP-RA starts and ends at
    rest itself, and a zero geometric slope at the end made it crawl there (sd ~1e-4: 79 s for a 2 s path)."""
    from scipy.interpolate import CubicHermiteSpline, PchipInterpolator

    slopes = PchipInterpolator(t, q, axis=0).derivative()(t)
    if at_rest:
        slopes[0] = 0.0
        slopes[-1] = 0.0
    return CubicHermiteSpline(t, q, slopes, axis=0)


def _spline_range(spline) -> tuple[np.ndarray, np.ndarray]:
    """(7,) lowest and highest value of a piecewise cubic over its whole interval: at the knots or where its
    derivative vanishes inside an interval (exact, not sampled)."""
    c = spline.c                                   # (4, m, 7): c0 x^3 + c1 x^2 + c2 x + c3, x in [0, h]
    h = np.diff(spline.x)[:, None]
    a, b, d = 3.0 * c[0], 2.0 * c[1], c[2]         # derivative a x^2 + b x + d
    disc = b * b - 4.0 * a * d
    root = np.sqrt(np.maximum(disc, 0.0))
    # Roots as qq / a and d / qq with qq = -(b + sign(b) root) / 2: (-b + root) / 2a cancels when |4ad| << b^2.
    qq = -0.5 * (b + np.where(b >= 0.0, root, -root))
    with np.errstate(divide="ignore", invalid="ignore"):
        quad = np.stack([qq / a, d / qq])
        lin = -d / b
    x = np.where(a != 0.0, quad, np.where(b != 0.0, lin, np.nan)[None])
    x = np.where((disc >= 0.0) & (x > 0.0) & (x < h), x, 0.0)     # outside the interval: its start instead
    vals = ((c[0] * x + c[1]) * x + c[2]) * x + c[3]
    ends = np.concatenate([c[3], [spline(spline.x[-1])]])
    return np.minimum(vals.min(axis=(0, 1)), ends.min(axis=0)), np.maximum(vals.max(axis=(0, 1)), ends.max(axis=0))


def _continuous_ratios(spline, t: np.ndarray, dt_s: float, limits: JointLimits) -> tuple[float, float]:
    # |a| of a cubic is largest at the knots; |v| at knots or where a = 0: a dense grid plus the knots covers it.
    x = np.union1d(t, np.arange(0.0, t[-1], dt_s / 4.0))
    rv = float(np.max(np.abs(spline(x, 1)) / limits.velocity_rad_s))
    ra = float(np.max(np.abs(spline(x, 2)) / limits.acceleration_rad_s2))
    return rv, ra


def _uniform_factor(rv: float, ra: float) -> float:
    """Uniform time stretch that brings velocity ratio rv and acceleration ratio ra to <= 1 (v scales with
    1/f, a with 1/f^2)."""
    return max(1.0, rv, math.sqrt(ra))


def time_path(q_rad: ArrayLike, limits: JointLimits, dt_s: float, time_s: ArrayLike | None = None,
              policy: str = "retime", default_dt_s: float | None = None, lower_rad: ArrayLike | None = None,
              upper_rad: ArrayLike | None = None) -> SampledPath:
    """Time the joint path q_rad (N >= 2, 7) and sample it every dt_s (the stream period).

    time_s: (N,) stamps (any origin) or None for default_dt_s between points. lower_rad / upper_rad: joint
    limits the interpolated samples must respect (a joint the C2 spline would swing past them between points
    follows the shape-preserving cubic instead; a sample outside them all the same raises).
    Raises PathTimingError (policy "reject" with stamps too fast, limits left) or ValueError (bad input).
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    dt_s = float(dt_s)
    if not (math.isfinite(dt_s) and dt_s > 0):
        raise ValueError(f"dt_s must be finite and > 0, got {dt_s}")
    q = np.asarray(q_rad, dtype=float)
    if q.ndim != 2 or q.shape[1] != 7 or len(q) < 2 or not np.all(np.isfinite(q)):
        raise ValueError(f"q_rad must be (N >= 2, 7) finite joint points, got shape {q.shape}")
    t = _stamps(time_s, len(q), default_dt_s)
    _grid_times(float(t[-1]), dt_s)           # too many samples already as stamped: refused before any work
    lo = hi = None
    if (lower_rad is None) != (upper_rad is None):
        raise ValueError("give both lower_rad and upper_rad, or neither (one alone would not be checked)")
    if lower_rad is not None:
        lo, hi = position_limits(lower_rad, upper_rad)
    # Clamped: zero velocity at both ends, so the path starts and ends at rest.
    spline = _spline(t, q, "clamped", lo, hi)
    rv, ra = _continuous_ratios(spline, t, dt_s, limits)
    if rv <= 1.0 and ra <= 1.0:
        path = _stretch_until_within(_Motion(spline, float(t[-1]), t, float(t[-1]), "stamps", q), dt_s, limits)
    else:
        path = _stretch_until_within(_toppra_motion(t, q, limits, lo, hi), dt_s, limits)
        what = (f"path stamps too fast: moving as stamped (from rest to rest) needs {100 * rv:.0f} % of v_max and "
                f"{100 * ra:.0f} % of a_max; within the limits it takes {path.duration_s:.3f} s, "
                f"{path.retime_factor:.3f}x the stamped {t[-1]:.3f} s")
        if policy == "reject":
            raise PathTimingError(what + "; rejected (path timing policy 'reject')", path.retime_factor)
        log.warning("%s; retimed with TOPP-RA", what)
    if lo is not None:
        out = (path.q_rad < lo - _LIMIT_TOL_RAD) | (path.q_rad > hi + _LIMIT_TOL_RAD)
        if out.any():
            k, j = np.argwhere(out)[0]
            raise PathTimingError(f"the interpolated path leaves the limits of joint {j + 1} at "
                                  f"{path.q_rad[k, j]:.6f} rad ({k * dt_s:.3f} s into the path)", leaves_limits=True)
        # Rounding (an interpolant through a point on a limit lands an ulp past it): onto the limit, so that
        # the bridge's strict limit check takes every sample.
        np.clip(path.q_rad, lo, hi, out=path.q_rad)
    return path


def _grid_times(t_end: float, dt_s: float) -> tuple[np.ndarray, float]:
    """Sample times 0, dt, ..., M*dt covering t_end, and the scale s = t_end / (M*dt) <= 1 that maps them
    onto [0, t_end] (a slow-down below one sample period, so that every step is one period long)."""
    periods = t_end / dt_s
    if not periods <= _MAX_SAMPLES:
        raise PathTimingError(f"the path would take {periods:.4g} samples of {dt_s:g} s ({t_end:.6g} s): more than "
                              f"{_MAX_SAMPLES:,}; stream it in parts or at a longer period", too_long=True)
    m = max(1, int(math.ceil(periods - 1e-9)))
    return np.arange(m + 1) * dt_s, t_end / (m * dt_s)


@dataclass(frozen=True)
class _Motion:
    """A timed path before sampling: motion(x, order) is the position (0), velocity (1) or acceleration (2) at
    times x in [0, duration_s], from rest to rest, passing point k at point_time_s[k]."""

    motion: object
    duration_s: float
    point_time_s: np.ndarray
    stamped_duration_s: float
    timing: str
    q_points: np.ndarray

    def sampled(self, dt_s: float, stretch: float = 1.0, stretches: int = 0) -> SampledPath:
        """Sampled every dt_s, `stretch` times slower (uniformly) and rounded up to whole sample periods."""
        ts, s = _grid_times(self.duration_s * stretch, dt_s)
        k = s / stretch                             # motion time per sample time (<= 1)
        x = np.minimum(ts * k, self.duration_s)
        m = self.motion
        kept = self.timing == "stamps" and stretches == 0 and bool(k > 1.0 - 1e-9)
        path = SampledPath(dt_s, np.asarray(m(x, 0), dtype=float), np.asarray(m(x, 1), dtype=float) * k,
                           np.asarray(m(x, 2), dtype=float) * k * k, self.point_time_s / k, self.stamped_duration_s,
                           stamps_kept=kept, timing=self.timing + ("+stretch" if stretches else ""))
        # Exactly the first and last points, at rest (the interpolation's own round-off aside).
        for i, q in ((0, self.q_points[0]), (-1, self.q_points[-1])):
            path.q_rad[i] = q
            path.v_rad_s[i] = 0.0
            path.a_rad_s2[i] = 0.0
        return path


def _toppra():
    """The toppra package, fully imported. Its __init__ imports toppra.algorithm itself: a submodule imported
    directly while another thread runs that __init__ (the solver process imports toppra on a warm-up thread)
    finds toppra.algorithm half-made (ImportError, "partially initialized module"); importing the package
    first waits on its import lock."""
    import toppra

    return toppra


class _PathSpeedCap:
    """TOPP-RA constraint ds/dt <= 1 on the stamps' own time s: the path never runs ahead of its stamps."""

    def __new__(cls, dof: int):
        class Cap(_toppra().constraint.LinearConstraint):
            def __init__(self):
                super().__init__()
                self.dof = dof

            def compute_constraint_params(self, path, gridpoints):
                xbound = np.zeros((len(gridpoints), 2))
                xbound[:, 1] = 1.0                       # x = (ds/dt)^2 <= 1
                return None, None, None, None, None, None, xbound

        return Cap()


class _GeometricPath:
    """A piecewise polynomial (scipy PPoly over s) as a TOPP-RA geometric path."""

    def __new__(cls, spline, s_end: float):
        class Path(_toppra().interpolator.AbstractGeometricPath):
            def __init__(self):
                self._orders = (spline, spline.derivative(1), spline.derivative(2))

            def __call__(self, path_positions, order=0):
                return self._orders[order](path_positions)

            @property
            def dof(self):
                return spline.c.shape[2]

            @property
            def path_interval(self):
                return np.array([0.0, s_end])

        return Path()


def _toppra_motion(t: np.ndarray, q: np.ndarray, limits: JointLimits, lower_rad, upper_rad) -> _Motion:
    toppra = _toppra()
    algo, constraint = toppra.algorithm, toppra.constraint

    # The geometry only (not-a-knot: no boundary condition bends it); TOPP-RA starts and ends it at rest.
    path = _GeometricPath(_spline(t, q, "not-a-knot", lower_rad, upper_rad), float(t[-1]))
    grid = np.linspace(0.0, t[-1], int(np.clip(_GRID_PER_POINT * len(t) + 1, _GRID_MIN, _GRID_MAX)))
    constraints = [constraint.JointVelocityConstraint(_TOPPRA_MARGIN * limits.velocity_rad_s),
                   constraint.JointAccelerationConstraint(_TOPPRA_MARGIN * limits.acceleration_rad_s2),
                   _PathSpeedCap(q.shape[1])]
    instance = algo.TOPPRA(constraints, path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    traj = instance.compute_trajectory(0.0, 0.0)
    if traj is None:
        raise PathTimingError("TOPP-RA found no time parameterization of the path within the limits")
    data = instance.problem_data
    sd = np.asarray(data.sd_vec, dtype=float)
    ds = np.diff(data.gridpoints)
    with np.errstate(divide="ignore"):
        seg = np.where(sd[:-1] + sd[1:] > 0, 2.0 * ds / (sd[:-1] + sd[1:]), 0.0)
    t_grid = np.concatenate([[0.0], np.cumsum(seg)])
    duration = float(traj.duration)
    point_time = np.interp(t, data.gridpoints, t_grid) * (duration / max(t_grid[-1], 1e-300))
    return _Motion(traj, duration, point_time, float(t[-1]), "toppra", q)


def _stretch_until_within(motion: _Motion, dt_s: float, limits: JointLimits) -> SampledPath:
    """Sample the motion and check the samples as finite differences; while they exceed a limit, sample the same
    motion again, uniformly slower (never interpolating between samples: that could pass a joint limit)."""
    stretch = 1.0
    path = motion.sampled(dt_s)
    for n in range(1, _STRETCHES + 1):
        rv, ra = discrete_ratios(path.q_rad, path.dt_s, limits)
        if rv <= 1.0 and ra <= 1.0:
            return path
        # At least one sample period longer: the duration is rounded up to whole periods, and where the
        # acceleration jumps (a C1 joint, TOPP-RA between its grid points) the samples' ratio moves with their phase.
        whole_periods = (len(path.q_rad) - 1) * dt_s / motion.duration_s
        stretch = max(stretch * _uniform_factor(rv, ra) * 1.001, whole_periods * (1.0 + 1e-9))
        path = motion.sampled(dt_s, stretch, n)
    rv, ra = discrete_ratios(path.q_rad, path.dt_s, limits)
    if rv > 1.0 or ra > 1.0:
        raise PathTimingError(f"sampled path exceeds the limits after retiming ({100 * rv:.1f} % of v_max, "
                              f"{100 * ra:.1f} % of a_max)")
    return path
