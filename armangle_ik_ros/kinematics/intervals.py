"""Interval sets on the arm-angle circle [-pi, pi]: runs of elementary arcs, wrap-around, set algebra.

Two representations are used:
- intervals: sorted, disjoint (lo, hi) with -pi <= lo <= hi <= pi (what users see; an interval that wraps
  through +-pi shows as two pieces, [-pi, b] and [a, pi]);
- arcs: connected pieces of the circle as (lo, hi) with lo in [-pi, pi) and hi possibly above pi (what the
  search walks along, so a wrapped interval is one arc, not two).
"""
from __future__ import annotations

import math

import numpy as np

TWO_PI = 2.0 * math.pi
FULL_CIRCLE = [(-math.pi, math.pi)]


def runs_from_mask(bounds, mask) -> list[tuple[float, float]]:
    """Merge elementary arcs [bounds[k], bounds[k+1]] flagged in mask (K,) into intervals in [-pi, pi]."""
    out: list[tuple[float, float]] = []
    start = None
    for k, flag in enumerate(mask):
        if flag and start is None:
            start = float(bounds[k])
        elif not flag and start is not None:
            out.append((start, float(bounds[k])))
            start = None
    if start is not None:
        out.append((start, float(bounds[len(mask)])))
    return out


def to_arcs(intervals) -> list[tuple[float, float]]:
    """Join the pieces that touch at +-pi into one arc (hi may then exceed pi)."""
    ivs = [tuple(map(float, iv)) for iv in intervals]
    if len(ivs) >= 2 and ivs[0][0] <= -math.pi + 1e-15 and ivs[-1][1] >= math.pi - 1e-15:
        first, last = ivs[0], ivs[-1]
        return [(last[0], first[1] + TWO_PI)] + ivs[1:-1]
    return ivs


def normalize(intervals, tol: float = 0.0) -> list[tuple[float, float]]:
    """Sort, drop empty pieces, merge overlapping/touching ones (within tol)."""
    ivs = sorted((float(a), float(b)) for a, b in intervals if b >= a)
    out: list[tuple[float, float]] = []
    for a, b in ivs:
        if out and a <= out[-1][1] + tol:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return out


def from_arc(lo: float, hi: float) -> list[tuple[float, float]]:
    """An arc of any placement as intervals within [-pi, pi] (split at +-pi when it wraps)."""
    if hi - lo >= TWO_PI:
        return list(FULL_CIRCLE)
    lo_w = (lo + math.pi) % TWO_PI - math.pi
    hi_w = lo_w + (hi - lo)
    if hi_w <= math.pi:
        return [(lo_w, hi_w)]
    return [(-math.pi, hi_w - TWO_PI), (lo_w, math.pi)]


def intersect(a, b) -> list[tuple[float, float]]:
    out = []
    for a0, a1 in a:
        for b0, b1 in b:
            lo, hi = max(a0, b0), min(a1, b1)
            if lo <= hi:
                out.append((lo, hi))
    return normalize(out)


def union(a, b) -> list[tuple[float, float]]:
    return normalize(list(a) + list(b))


def contains(intervals, psi, tol: float = 0.0) -> bool:
    psi = (float(psi) + math.pi) % TWO_PI - math.pi if not -math.pi <= psi <= math.pi else float(psi)
    return any(lo - tol <= psi <= hi + tol for lo, hi in intervals)


def measure(intervals) -> float:
    return float(sum(hi - lo for lo, hi in intervals))


def contains_array(intervals, psi) -> np.ndarray:
    """Vectorized membership of psi (M,) in [-pi, pi]."""
    psi = np.asarray(psi, dtype=float)
    inside = np.zeros(psi.shape, dtype=bool)
    for lo, hi in intervals:
        inside |= (psi >= lo) & (psi <= hi)
    return inside
