"""Per-joint velocity, acceleration and jerk limits of a motion, validated once."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

N_JOINTS = 7


def _positive7(values, what: str) -> np.ndarray:
    arr = np.array(np.broadcast_to(np.asarray(values, dtype=float), (N_JOINTS,)))
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ValueError(f"{what} must be {N_JOINTS} finite values > 0, got {arr.tolist()}")
    arr.setflags(write=False)
    return arr


def position_limits(lower_rad: ArrayLike, upper_rad: ArrayLike) -> tuple[np.ndarray, np.ndarray]:
    """Joint position limits (7,) each, validated: finite, lower < upper for every joint (a NaN compares False
    both ways: every check against it would pass)."""
    lo = np.array(np.broadcast_to(np.asarray(lower_rad, dtype=float), (N_JOINTS,)))
    hi = np.array(np.broadcast_to(np.asarray(upper_rad, dtype=float), (N_JOINTS,)))
    bad = ~(np.isfinite(lo) & np.isfinite(hi) & (lo < hi))
    if bad.any():
        j = int(np.argmax(bad))
        raise ValueError(f"joint limits must be finite with lower_rad < upper_rad; joint {j + 1}: "
                         f"[{float(lo[j])!r}, {float(hi[j])!r}] rad")
    return lo, hi


@dataclass(frozen=True)
class JointLimits:
    """|v| <= velocity_rad_s, |a| <= acceleration_rad_s2, |jerk| <= jerk_rad_s3, per joint (7,).

    A scalar is broadcast to every joint.
    """

    velocity_rad_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    jerk_rad_s3: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "velocity_rad_s", _positive7(self.velocity_rad_s, "velocity_rad_s"))
        object.__setattr__(self, "acceleration_rad_s2", _positive7(self.acceleration_rad_s2, "acceleration_rad_s2"))
        object.__setattr__(self, "jerk_rad_s3", _positive7(self.jerk_rad_s3, "jerk_rad_s3"))

    @classmethod
    def from_arm(cls, arm: Any, velocity_rad_s: ArrayLike | None = None, acceleration_rad_s2: ArrayLike | None = None,
                 jerk_rad_s3: ArrayLike | None = None) -> JointLimits:
        """The arm's limits (ArmModel's velocity_limit_rad_s, acceleration_limit_rad_s2, jerk_limit_rad_s3), each
        replaced by an override where one is given. An override above the arm's own limit is refused: the arm
        file holds what the hardware takes, parameters may only ask for less."""
        own = (arm.velocity_limit_rad_s, arm.acceleration_limit_rad_s2, arm.jerk_limit_rad_s3)
        names = ("velocity limit", "acceleration limit", "jerk limit")
        out = []
        for name, limit, override in zip(names, own, (velocity_rad_s, acceleration_rad_s2, jerk_rad_s3),
                                         strict=True):
            limit = _positive7(limit, name)
            if override is None:
                out.append(limit)
                continue
            value = _positive7(override, name)
            above = value > limit * (1 + 1e-12)
            if above.any():
                raise ValueError(f"{name} exceeds the arm's {name} for joint(s) "
                                 f"{[int(j) + 1 for j in np.nonzero(above)[0]]}: {value.tolist()} > {limit.tolist()}")
            out.append(value)
        return cls(*out)

    def reduced(self, velocity_rad_s: ArrayLike = 0.0, acceleration_rad_s2: ArrayLike = 0.0) -> JointLimits:
        """These limits less a margin (e.g. the wire's rounding). Raises ValueError where that leaves less than
        half of a limit: the margin would not be kept (it was silently capped at half, and rounding could then
        break the limit it was taken for)."""
        v = self.velocity_rad_s - velocity_rad_s
        a = self.acceleration_rad_s2 - acceleration_rad_s2
        for name, left, full in (("velocity", v, self.velocity_rad_s), ("acceleration", a, self.acceleration_rad_s2)):
            low = left < 0.5 * full
            if low.any():
                j = int(np.argmax(low))
                raise ValueError(f"the {name} limit of joint {j + 1} ({float(full[j]):.4g}) less its margin "
                                 f"({float(full[j] - left[j]):.4g}) is below half of it")
        return JointLimits(v, a, self.jerk_rad_s3)
