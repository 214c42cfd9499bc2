"""What the node says about each target: Report (for the log and /diagnostics) and its ReportStatus.

No rclpy here: the motion worker fills reports, ik_node logs them, diagnostics.py formats them.
"""
from __future__ import annotations

import enum
from dataclasses import dataclass


class ReportStatus(str, enum.Enum):
    """Outcome of one target. The first five are the solver's IKStatus names (a test keeps them in step);
    the rest are the node's own. A str enum, so that it compares equal to its name and prints as it."""

    OK = "OK"
    SINGULAR = "SINGULAR"
    UNREACHABLE = "UNREACHABLE"
    JOINT_LIMITS = "JOINT_LIMITS"
    INVALID_INPUT = "INVALID_INPUT"      # from the solver, or a target message the node rejected
    BRIDGE_REFUSED = "BRIDGE_REFUSED"    # solved, but the CAN bridge refused the command (state, limits)
    CANCELLED = "CANCELLED"              # a path cut short by a newer target, disable, estop or shutdown
    PATH_TOO_FAST = "PATH_TOO_FAST"      # path stamps beyond the velocity/acceleration limits, path_timing 'reject',
    #                                      or so fast that only the solver's velocity windows block the path
    INTERNAL_ERROR = "INTERNAL_ERROR"    # an exception in the worker or the solver process

    def __str__(self) -> str:
        return self.value

    def __format__(self, spec: str) -> str:
        return format(self.value, spec)

    @property
    def is_warning(self) -> bool:
        """The host's own decision, not a failure: logged and diagnosed as a warning."""
        return self is ReportStatus.CANCELLED


@dataclass
class Report:
    """Outcome of one target, for logs and /diagnostics."""

    kind: str                      # "pose", "path", "input" (rejected message) or "solver" (warm-up)
    ok: bool
    status: ReportStatus
    message: str
    psi_rad: float | None = None
    domain_rad: list[tuple[float, float]] | None = None
    config: tuple[int, int, int] | None = None
    solve_time_s: float | None = None
    failed_index: int | None = None
    n_points: int | None = None
    config_changes: int | None = None
    max_joint_step_rad: float | None = None      # along the path (point i-1 -> i), largest over joints
    max_step_ratio: float | None = None          # max |dq_j| / (v_max_j dt_i) along the path; <= 1 by design
    latency_s: float | None = None               # target received -> bridge.command returned
    retime_factor: float | None = None           # path duration / stamped duration (1.0: stamps kept)
    stream_stretch: str = ""                     # StreamPace's text once streamed: '' unless the stream ran late
    seq: int = 0                                 # numbered by the node as reports arrive

    def __post_init__(self) -> None:
        self.status = ReportStatus(self.status)  # a name is accepted, an unknown one is a ValueError

    @property
    def is_warning(self) -> bool:
        return not self.ok and self.status.is_warning


def points_text(n: int) -> str:
    """'1 point', 'n points': the reports' count of a path's or a trajectory's points."""
    return f"{n} point" + ("" if n == 1 else "s")
