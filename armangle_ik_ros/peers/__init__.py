"""Peer IK solvers for the side-by-side benchmark: TRAC-IK (pytracik), KDL NR_JL (system PyKDL in a
worker process), EAIK at a fixed redundancy (the closed-form speed reference) and our own numpy damped
least squares. All are optional except DLS; each raises
PeerUnavailable with an install hint when its library is missing.

Every solver takes (arm, Ts) with Ts (N, 4, 4) base -> flange poses and returns a PeerResult. `ok` is
what the solver itself claims; the benchmark re-checks every q with our forward kinematics.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class PeerUnavailable(RuntimeError):
    """The peer's library (pytracik, PyKDL, ...) is not installed or cannot be started."""


@dataclass
class PeerResult:
    name: str
    q: np.ndarray          # (N, 7) rad; NaN rows where the solver returned nothing usable
    ok: np.ndarray         # (N,) bool, as reported by the solver
    seconds_total: float   # solver calls only (target conversion and process start excluded)

    @property
    def ms_per_pose(self) -> float:
        return 1e3 * self.seconds_total / max(len(self.ok), 1)


def as_poses(Ts) -> np.ndarray:
    """Validate and return Ts as a float (N, 4, 4) array (a single (4, 4) becomes N = 1)."""
    T = np.asarray(Ts, dtype=float)
    if T.shape == (4, 4):
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"Ts must be (N, 4, 4) poses, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError("Ts contains non-finite values")
    return T


def seed_array(arm, seed, n: int) -> np.ndarray:
    """(n, 7) seeds: mid-limits when seed is None, else a (7,) seed broadcast or an (n, 7) array."""
    if seed is None:
        return np.tile(arm.mid_rad, (n, 1))
    s = np.asarray(seed, dtype=float)
    if s.shape == (7,):
        return np.tile(s, (n, 1))
    if s.shape != (n, 7):
        raise ValueError(f"seed must be (7,) or ({n}, 7), got shape {s.shape}")
    return s.copy()


from .dls import solve_dls  # noqa: E402  (after PeerResult: the submodules import it)
from .eaik import solve_eaik  # noqa: E402
from .kdl import solve_kdl  # noqa: E402
from .tracik import solve_tracik  # noqa: E402
from .urdf import arm_to_urdf  # noqa: E402

__all__ = ["PeerResult", "PeerUnavailable", "arm_to_urdf", "solve_dls", "solve_eaik", "solve_kdl", "solve_tracik"]
