"""JointMap: model angle (rad) <-> controller offset (0.001 deg counts) and the limits on the wire, per joint.

Pure: numpy only, no bus. The bridge validates targets with it and converts each cycle's reference.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .protocol import INT32_MAX, INT32_MIN, JOINTS, MDEG_PER_RAD, N_JOINTS, RAD_PER_MDEG


class LimitError(ValueError):
    """A target outside the joint limits. Nothing was sent."""


class JointMap:
    """Model angle (rad) <-> controller offset (0.001 deg counts) and joint limits, per joint.

    controller offset = direction * (model angle - zero_offset_rad). The wire limits are the model limits
    mapped to counts and rounded inwards, so that a set-point decoded back to radians is never outside the
    model limits.
    """

    def __init__(self, arm: Any, zero_offset_rad: Sequence[float], direction: Sequence[int]) -> None:
        self.lower_rad = np.asarray(arm.lower_rad, dtype=float)
        self.upper_rad = np.asarray(arm.upper_rad, dtype=float)
        zero = np.asarray(zero_offset_rad, dtype=float).reshape(-1)
        if zero.shape != (N_JOINTS,) or not np.all(np.isfinite(zero)):
            raise ValueError(f"zero_offset_rad must be {N_JOINTS} finite angles, got {zero_offset_rad!r}")
        if np.any(np.abs(zero) > 2 * math.pi):
            raise ValueError("zero_offset_rad must lie within [-2pi, 2pi] rad")
        sign = np.asarray(direction, dtype=float).reshape(-1)
        if sign.shape != (N_JOINTS,) or not np.all(np.isin(sign, (-1.0, 1.0))):
            raise ValueError(f"direction must be {N_JOINTS} entries of +1 or -1, got {direction!r}")
        self.zero_offset_rad = zero
        self.direction = sign
        a = sign * (self.lower_rad - zero) * MDEG_PER_RAD
        b = sign * (self.upper_rad - zero) * MDEG_PER_RAD
        lo = np.ceil(np.minimum(a, b)).astype(np.int64)
        hi = np.floor(np.maximum(a, b)).astype(np.int64)
        for _ in range(3):  # float round-off at the edge: step inwards until the bound maps inside
            q_lo, q_hi = self.to_model(lo), self.to_model(hi)
            out_lo = (q_lo < self.lower_rad) | (q_lo > self.upper_rad)
            out_hi = (q_hi < self.lower_rad) | (q_hi > self.upper_rad)
            lo, hi = lo + out_lo, hi - out_hi
        if np.any(lo > hi):
            raise ValueError("joint range is narrower than one count (0.001 deg)")
        if np.any(lo < INT32_MIN) or np.any(hi > INT32_MAX):
            raise ValueError("joint range does not fit the int32 set-point")
        self.wire_lower_mdeg, self.wire_upper_mdeg = lo, hi

    def to_model(self, offset_mdeg: ArrayLike) -> np.ndarray:
        return self.zero_offset_rad + self.direction * (np.asarray(offset_mdeg, dtype=float) * RAD_PER_MDEG)

    def velocity_to_model(self, velocity_deg_s: ArrayLike) -> np.ndarray:
        return self.direction * np.deg2rad(np.asarray(velocity_deg_s, dtype=float))

    def to_counts(self, q_rad: ArrayLike) -> np.ndarray:
        """Nearest counts of a (..., 7) model angle, clipped to the wire limits (a reference inside the model
        limits moves by at most the inward rounding of the limits)."""
        counts = np.rint(self.direction * (np.asarray(q_rad, dtype=float) - self.zero_offset_rad) * MDEG_PER_RAD)
        return np.clip(counts.astype(np.int64), self.wire_lower_mdeg, self.wire_upper_mdeg)

    def validate(self, q_rad: ArrayLike) -> np.ndarray:
        """A (7,) model target as floats: a real numeric array of shape (7,) or a sequence of 7 real numbers.
        Raises ValueError for anything else (bool, complex, strings, other shapes: never converted) or a
        non-finite entry, and LimitError for a target outside the limits."""
        q = np.asarray(q_rad)
        # float() would drop an imaginary part, read "0.1" or True as numbers, and reshape would flatten
        # (7, 1) or (1, 7): each of those is a caller's mistake, not a target.
        if q.dtype.kind not in "iuf":
            raise ValueError(f"target must be {N_JOINTS} real numbers (rad), got {type(q_rad).__name__} of dtype "
                             f"{q.dtype}")
        if not isinstance(q_rad, np.ndarray) and q.shape == (N_JOINTS,) and any(
                isinstance(x, (bool, np.bool_)) for x in q_rad):   # a bool among floats: numpy made it 0.0/1.0
            raise ValueError(f"target must be {N_JOINTS} real numbers (rad), got a bool in {list(q_rad)!r}")
        if q.shape != (N_JOINTS,):
            raise ValueError(f"target must have {N_JOINTS} joint angles, shape ({N_JOINTS},), got shape {q.shape}")
        q = q.astype(float)
        finite = np.isfinite(q)
        if not finite.all():
            bad = [j for j in JOINTS if not finite[j - 1]]
            raise ValueError(f"target is not finite for joint(s) {bad}: {q.tolist()}")
        out = (q < self.lower_rad) | (q > self.upper_rad)
        if out.any():
            j = int(np.argmax(out)) + 1
            lo, hi, qj = float(self.lower_rad[j - 1]), float(self.upper_rad[j - 1]), float(q[j - 1])
            # Radians in full (1e-9 rad past a limit must not print as the limit); degrees only where they are
            # finite (math.degrees(1e308) is inf).
            deg = math.degrees(qj)
            raise LimitError(
                f"target outside the joint limits for joint(s) {[k for k in JOINTS if out[k - 1]]}; joint {j}: "
                f"{qj!r} rad" + (f" ({deg:.4f} deg)" if math.isfinite(deg) else "")
                + f" not in [{lo!r}, {hi!r}] rad ([{math.degrees(lo):.4f}, {math.degrees(hi):.4f}] deg)")
        return q

    def to_wire(self, q_rad: ArrayLike) -> np.ndarray:
        """validate() a (7,) model target and return its controller counts."""
        return self.to_counts(self.validate(q_rad))

    def wire_within_limits(self, offset_mdeg: ArrayLike) -> np.ndarray:
        m = np.asarray(offset_mdeg, dtype=np.int64)
        return (m >= self.wire_lower_mdeg) & (m <= self.wire_upper_mdeg)
