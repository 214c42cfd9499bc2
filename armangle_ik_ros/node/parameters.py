"""Node parameters: one table of names, defaults and descriptions, and validation into NodeParams.

The table is the single source for the declared ROS parameters and for config/ik_node.yaml (a test
checks that the YAML names exactly these). Three defaults depend on the arm (joint names, v_max, the
simulator's start position), so `arm` is read first and the rest is declared after it.
"""
from __future__ import annotations

import dataclasses
import functools
import numbers
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..description.frames import Mounting, xyz_rpy_matrix
from ..kinematics.arm import N_JOINTS, ArmModel

if TYPE_CHECKING:
    from rclpy.node import Node

    from .joint_trajectory import TrajectoryOptions


class ParameterError(ValueError):
    """An invalid node parameter; the message names the parameter and what is allowed."""


# name -> (default, description). A default of None means "depends on the arm" (see arm_defaults).
PARAMETERS: dict[str, tuple[Any, str]] = {
    "arm": ("iiwa14", "Arm preset name (config/arms/<name>.yaml) or a path to an arm YAML file."),
    "base_frame_id": ("base_link", "Frame of targets, end_pose and the URDF's root link. Targets in another frame "
                                   "are transformed (frames.*, then TF where tf2_ros exists) or rejected."),
    "tool_frame_id": ("tool0", "URDF link of the tool point: targets and end_pose are this point's pose."),
    "base_mount.xyz_m": ([0.0, 0.0, 0.0], "Position of the arm's own base (DH frame 0) in base_frame_id, m."),
    "base_mount.rpy_rad": ([0.0, 0.0, 0.0], "Orientation of the arm's base in base_frame_id: roll, pitch, yaw, rad "
                                            "(URDF convention, R = Rz(yaw) Ry(pitch) Rx(roll))."),
    "tool.xyz_m": ([0.0, 0.0, 0.0], "Tool point in the flange frame (DH frame 7), m."),
    "tool.rpy_rad": ([0.0, 0.0, 0.0], "Tool orientation in the flange frame: roll, pitch, yaw, rad."),
    "tf_timeout_s": (0.05, "How long a target in a frame unknown to frames.* waits for its TF lookup, s "
                           "(only where tf2_ros is installed)."),
    "joint_names": (None, "Names of joints 1..7 in JointState messages; defaults to the arm file's names."),
    "solver.alpha": (0.5, "Weight of the pose-error term ||T_d - T|| of the arm-angle objective (eq. 47)."),
    "solver.beta": (0.5, "Weight of the normalized joint-limit-avoidance term ||x(psi)|| (eq. 46-47)."),
    "solver.gamma": (1.0, "Weight of the minimum-joint-change term towards the previous solution."),
    "solver.n": (8, "Subdivisions per feasible psi interval of the search (Algorithm 1); 3 .. 1000000."),
    "solver.eps": (1e-9, "Convergence tolerance of the psi search, rad; > 0."),
    "solver.preferred_config": ([0, 0, 0], "Preferred configuration (l2, l4, l6), each +1 or -1; "
                                           "[0, 0, 0] = best of all 8 (or the previous command's)."),
    "solver.separate_process": (True, "Solve in a child process, so that the solver never holds this process's "
                                      "GIL while the CAN bridge threads must keep their cycle."),
    "can.interface": ("virtual", "python-can interface: virtual (simulation), socketcan, pcan, slcan, ..."),
    "can.channel": ("mrj0", "python-can channel, e.g. mrj0 (virtual), can0 (socketcan), PCAN_USBBUS1."),
    "can.bitrate": (1_000_000, "CAN bitrate, bit/s."),
    "can.rate_hz": (200.0, "Rate at which the bridge streams position commands to the controller, Hz."),
    "can.zero_offset_rad": ([0.0] * N_JOINTS, "Per-joint encoder zero offset, rad (joints 1..7)."),
    "can.direction": ([1] * N_JOINTS, "Per-joint direction, +1 or -1 (joints 1..7)."),
    "can.v_max_rad_s": (None, "Per-joint velocity limit of the motion on the wire and of the path's per-step "
                              "windows, rad/s; defaults to the arm file's velocity limits (never above them)."),
    "can.a_max_rad_s2": (None, "Per-joint acceleration limit of the motion on the wire, rad/s^2; defaults to the "
                               "arm file's acceleration limits (never above them)."),
    "can.j_max_rad_s3": (None, "Per-joint jerk limit of point-to-point moves and stops, rad/s^3; defaults to the "
                               "arm file's jerk limits (never above them)."),
    "can.stop_timeout_s": (2.0, "disable while moving: longest wait after the controlled stop for every joint to "
                                "report standstill before DISABLE goes out anyway, s."),
    "can.send_timeout_s": (0.05, "Longest wait of one CAN send before the bridge faults ('bus error on send'), s; "
                                 "below the loop stall time (can.watchdog_ms)."),
    # 10 cycles (50 ms at 200 Hz), not 3: solver threads share the GIL with the bridge, and 3 cycles
    # (15 ms) faulted the bridge in tests while poses were being solved.
    "can.feedback_timeout_cycles": (10, "Stream cycles without feedback before the bridge faults."),
    "can.heartbeat_hz": (50.0, "Heartbeat rate to the controller, Hz."),
    "can.watchdog_ms": (100, "Controller watchdog: it disables itself after this long without commands, ms."),
    "simulator.enabled": (True, "Start the simulated MRJ controller on the same bus (default: yes)."),
    "simulator.initial_position_rad": (None, "Simulated joints' start position, rad; defaults to 0 "
                                             "clipped into the joint limits."),
    "auto_enable": (False, "Enable the controller at start (otherwise call the enable service)."),
    "enable_timeout_s": (1.0, "How long the enable service waits for the controller, s."),
    "joint_state_rate_hz": (100.0, "Rate of joint_states and end_pose from controller feedback, Hz; >= 50."),
    "joint_command_rate_hz": (100.0, "Rate at which joint_command samples the latest set-point the bridge put on "
                                     "the wire, Hz (the wire itself runs at can.rate_hz)."),
    "path_rate_hz": (100.0, "Streaming rate of a target_path whose header stamps are all zero, Hz."),
    "path_timing": ("retime", "A target_path whose stamps need more than the velocity/acceleration limits: "
                              "'retime' (slowed down where needed, with a warning giving the factor) or 'reject'."),
    "path_max_retime_factor": (10.0, "The solver's per-step velocity windows (continuity along a path) allow "
                                     "stamps up to this many times too fast; the path timing then retimes or "
                                     "rejects them. >= 1."),
    "diagnostics_rate_hz": (1.0, "Rate of the periodic /diagnostics message, Hz (also sent on every event)."),
    "quaternion_tolerance": (1e-6, "A quaternion whose norm differs from 1 by more is normalized with a "
                                   "warning."),
    "run_duration_s": (0.0, "Stop the node after this long, s; 0 = run until shut down."),
    # Joint trajectories: the joint_trajectory topic and the FollowJointTrajectory action (joint_trajectory.py).
    "trajectory.action_name": ("~/follow_joint_trajectory", "Name of the FollowJointTrajectory action server."),
    "trajectory.feedback_rate_hz": (20.0, "Rate of action feedback and of the tolerance checks, Hz; >= 10."),
    "trajectory.path_tolerance_rad": (0.1, "Default path tolerance per joint (|reference - measured| while the "
                                           "trajectory runs), rad; a goal's path_tolerance overrides it."),
    "trajectory.goal_tolerance_rad": (0.002, "Default goal tolerance per joint (|final point - measured| at the "
                                             "end), rad; a goal's goal_tolerance overrides it."),
    "trajectory.stopped_velocity_tolerance_rad_s": (0.01, "Default goal velocity tolerance (|measured velocity| "
                                                          "at the end), rad/s."),
    "trajectory.goal_time_tolerance_s": (0.5, "Default time after the last sample streamed within which the "
                                              "goal tolerances must hold, s; a goal's goal_time_tolerance "
                                              "overrides it."),
    "trajectory.start_tolerance_rad": (0.01, "A trajectory whose point at t = 0 is further than this from the "
                                             "measured joints is refused, rad."),
}

ARM_DEPENDENT = ("joint_names", "can.v_max_rad_s", "can.a_max_rad_s2", "can.j_max_rad_s3",
                 "simulator.initial_position_rad")
PATH_TIMINGS = ("retime", "reject")
MIN_JOINT_STATE_RATE_HZ = 50.0
# Ranges beyond which a value is a mistake, not a choice (refused, not clamped):
DIAGNOSTICS_RATE_RANGE_HZ = (0.2, 100.0, "diagnostic aggregators mark a status stale after ~5 s of silence")
TF_TIMEOUT_RANGE_S = (1e-3, 1.0, "a target waits this long for its transform on an executor thread")
CAN_RATE_RANGE_HZ = (1.0, 1000.0, "the stream loop is Python: above 1 kHz it cannot keep its period")
# Static frames: `frames.<name>: [x, y, z, roll, pitch, yaw]` (m, rad) is the pose of frame <name> in base_frame_id.
FRAMES_PREFIX = "frames."
# What may change while the node runs (ros2 param set): solver weights and options, rates, timeouts. Everything
# else (arm, frames, mounting, CAN, simulator) is declared read-only: changing it needs a restart.
RUNTIME_PARAMETERS = frozenset({
    "solver.alpha", "solver.beta", "solver.gamma", "solver.n", "solver.eps", "solver.preferred_config",
    "joint_state_rate_hz", "joint_command_rate_hz", "diagnostics_rate_hz", "path_rate_hz", "quaternion_tolerance",
    "enable_timeout_s", "tf_timeout_s",
})


def arm_defaults(arm: ArmModel) -> dict[str, Any]:
    """The defaults of the arm-dependent parameters, as plain lists (ROS parameter types)."""
    return {
        "joint_names": list(arm.joint_names),
        "can.v_max_rad_s": [float(v) for v in arm.velocity_limit_rad_s],
        "can.a_max_rad_s2": [float(v) for v in arm.acceleration_limit_rad_s2],
        "can.j_max_rad_s3": [float(v) for v in arm.jerk_limit_rad_s3],
        "simulator.initial_position_rad": [float(v) for v in np.clip(0.0, arm.lower_rad, arm.upper_rad)],
    }


def default_values(arm: ArmModel | None = None) -> dict[str, Any]:
    """Every parameter's default; arm-dependent ones taken from `arm` (default: the `arm` default)."""
    if arm is None:
        arm = load_arm(PARAMETERS["arm"][0])
    values = {name: default for name, (default, _) in PARAMETERS.items()}
    values.update(arm_defaults(arm))
    return values


@functools.lru_cache(maxsize=1)
def _type_templates() -> dict[str, Any]:
    # Every parameter's default, arm-dependent ones from the default arm: only their types are used.
    return default_values()


def coerce(name: str, value: Any) -> Any:
    """Match a Python value to the parameter's ROS type, as its default in PARAMETERS has it: an int for a
    double becomes a float (also inside a list of doubles), tuples and arrays become lists. Other values,
    and unknown names, pass unchanged (validation names them later)."""
    if isinstance(value, (tuple, np.ndarray)):
        value = np.asarray(value).tolist()
    template = _type_templates().get(name)
    if isinstance(template, list) and template and isinstance(value, list):
        if isinstance(template[0], float):
            return [_as_float(v) for v in value]
        return value
    return _as_float(value) if isinstance(template, float) else value


def _as_float(value: Any) -> Any:
    real = isinstance(value, (numbers.Integral, np.floating)) and not isinstance(value, (bool, np.bool_))
    return float(value) if real else value


def load_arm(spec: str) -> ArmModel:
    if not isinstance(spec, str) or not spec.strip():
        raise ParameterError("parameter 'arm' must be a preset name or a YAML path, got an empty value")
    try:
        return ArmModel.preset(spec.strip())
    except (ValueError, OSError) as exc:
        raise ParameterError(f"parameter 'arm' = {spec!r}: {exc}") from exc


@dataclass(frozen=True)
class SolverOptions:
    alpha: float
    beta: float
    gamma: float
    n: int
    eps: float
    preferred_config: tuple[int, int, int] | None

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments shared by solve() and solve_path()."""
        return {"alpha": self.alpha, "beta": self.beta, "gamma": self.gamma, "n": self.n, "eps": self.eps}


@dataclass(frozen=True)
class CanOptions:
    interface: str
    channel: str
    bitrate: int
    rate_hz: float
    zero_offset_rad: tuple[float, ...]
    direction: tuple[int, ...]
    v_max_rad_s: np.ndarray
    feedback_timeout_cycles: int
    heartbeat_hz: float
    watchdog_ms: int
    a_max_rad_s2: np.ndarray | None = None
    j_max_rad_s3: np.ndarray | None = None
    stop_timeout_s: float = 2.0
    send_timeout_s: float = 0.05


@dataclass(frozen=True)
class NodeParams:
    arm: ArmModel          # with joint_names applied
    base_frame_id: str
    tool_frame_id: str
    base_xyz_m: tuple[float, float, float]
    base_rpy_rad: tuple[float, float, float]
    tool_xyz_m: tuple[float, float, float]
    tool_rpy_rad: tuple[float, float, float]
    mounting: Mounting     # the two above as transforms: flange target <-> tool target
    frames: dict[str, np.ndarray]    # static frames: name -> pose (4x4) in base_frame_id
    tf_timeout_s: float
    solver: SolverOptions
    can: CanOptions
    start_simulator: bool
    simulator_initial_position_rad: np.ndarray
    solver_process: bool
    auto_enable: bool
    enable_timeout_s: float
    joint_state_rate_hz: float
    joint_command_rate_hz: float
    path_rate_hz: float
    diagnostics_rate_hz: float
    quaternion_tolerance: float
    run_duration_s: float
    trajectory: TrajectoryOptions
    path_timing: str = "retime"
    path_max_retime_factor: float = 10.0

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.arm.joint_names

    def robot_description(self) -> str:
        """The URDF of this arm with this base mount and tool, rooted at base_frame_id."""
        from ..description import robot_description

        return robot_description(self.arm, base_frame_id=self.base_frame_id, tool_frame_id=self.tool_frame_id,
                                 base_xyz_m=self.base_xyz_m, base_rpy_rad=self.base_rpy_rad,
                                 tool_xyz_m=self.tool_xyz_m, tool_rpy_rad=self.tool_rpy_rad)


# Validation helpers: each names the parameter in its message -----------------------------------------
def _number(values, name, *, positive=False, non_negative=False, integer=False, within=None):
    """values[name] as a checked number; within=(lo, hi, why): also lo <= v <= hi, else an error saying why."""
    v = values[name]
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ParameterError(f"parameter '{name}' must be a number, got {v!r}")
    if integer and (not float(v).is_integer()):
        raise ParameterError(f"parameter '{name}' must be an integer, got {v!r}")
    v = int(v) if integer else float(v)
    if not np.isfinite(v):
        raise ParameterError(f"parameter '{name}' must be finite, got {v!r}")
    if positive and v <= 0:
        raise ParameterError(f"parameter '{name}' must be > 0, got {v!r}")
    if non_negative and v < 0:
        raise ParameterError(f"parameter '{name}' must be >= 0, got {v!r}")
    if within is not None and not within[0] <= v <= within[1]:
        raise ParameterError(f"parameter '{name}' must be in [{within[0]:g}, {within[1]:g}] ({within[2]}), got {v!r}")
    return v


def _vector7(values, name, check: Callable[[np.ndarray], bool] | None = None, what: str = ""):
    v = values[name]
    try:
        arr = np.asarray(list(v), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter '{name}' must be a list of {N_JOINTS} numbers, got {v!r}") from exc
    if arr.shape != (N_JOINTS,):
        raise ParameterError(f"parameter '{name}' must have {N_JOINTS} entries (joints 1..7), got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"parameter '{name}' must be finite, got {arr.tolist()}")
    if check is not None and not check(arr):
        raise ParameterError(f"parameter '{name}' {what}, got {arr.tolist()}")
    return arr


def _vector3(values: dict[str, Any], name: str) -> tuple[float, float, float]:
    v = values[name]
    try:
        arr = np.asarray(list(v), dtype=float)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter '{name}' must be a list of 3 numbers, got {v!r}") from exc
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ParameterError(f"parameter '{name}' must be 3 finite numbers, got {v!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def _frames(values: dict[str, Any], base_frame_id: str, tool_frame_id: str) -> dict[str, np.ndarray]:
    frames = {}
    for name, v in values.items():
        if not name.startswith(FRAMES_PREFIX):
            continue
        frame = name[len(FRAMES_PREFIX):]
        if not frame or frame in (base_frame_id, tool_frame_id):
            raise ParameterError(f"parameter '{name}': a static frame needs a name other than the base and tool "
                                 f"frames ({base_frame_id!r}, {tool_frame_id!r})")
        try:
            arr = np.asarray(list(v), dtype=float)
        except (TypeError, ValueError) as exc:
            raise ParameterError(f"parameter '{name}' must be [x, y, z, roll, pitch, yaw] (m, rad), got {v!r}") from exc
        if arr.shape != (6,) or not np.all(np.isfinite(arr)):
            raise ParameterError(f"parameter '{name}' must be 6 finite numbers [x, y, z, roll, pitch, yaw] (m, rad), "
                                 f"got {v!r}")
        frames[frame] = xyz_rpy_matrix(arr[:3], arr[3:])
    return frames


def _string(values, name):
    v = values[name]
    if not isinstance(v, str) or not v.strip():
        raise ParameterError(f"parameter '{name}' must be a non-empty string, got {v!r}")
    return v.strip()


def _bool(values, name):
    v = values[name]
    if not isinstance(v, bool):
        raise ParameterError(f"parameter '{name}' must be true or false, got {v!r}")
    return v


def params_from_values(values: dict[str, Any], arm: ArmModel | None = None) -> NodeParams:
    """Validate raw parameter values (as read from ROS or a dict) into NodeParams.

    Missing names take their defaults; unknown names are rejected (a typo must not pass silently), except
    `frames.<name>` (static frames).
    """
    unknown = sorted(n for n in set(values) - set(PARAMETERS) if not n.startswith(FRAMES_PREFIX))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {unknown}; known: {sorted(PARAMETERS)}")
    if arm is None:
        arm = load_arm(values.get("arm", PARAMETERS["arm"][0]))
    merged = default_values(arm)
    merged.update(values)

    names = merged["joint_names"]
    if (not isinstance(names, (list, tuple)) or len(names) != N_JOINTS
            or not all(isinstance(n, str) and n for n in names) or len(set(names)) != N_JOINTS):
        raise ParameterError(f"parameter 'joint_names' must be {N_JOINTS} distinct non-empty names, got {names!r}")
    arm = dataclasses.replace(arm, joint_names=tuple(names))

    pref = merged["solver.preferred_config"]
    try:
        pref_t = tuple(int(p) for p in pref)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter 'solver.preferred_config' must be 3 integers, got {pref!r}") from exc
    if len(pref_t) != 3 or not (all(p == 0 for p in pref_t) or all(p in (-1, 1) for p in pref_t)):
        raise ParameterError("parameter 'solver.preferred_config' must be [0, 0, 0] (any) or three of +1/-1 "
                             f"(l2, l4, l6), got {list(pref)!r}")
    solver = SolverOptions(
        alpha=_number(merged, "solver.alpha", non_negative=True),
        beta=_number(merged, "solver.beta", non_negative=True),
        gamma=_number(merged, "solver.gamma", non_negative=True),
        n=_number(merged, "solver.n", positive=True, integer=True),
        eps=_number(merged, "solver.eps", positive=True),
        preferred_config=None if all(p == 0 for p in pref_t) else pref_t,
    )
    if solver.alpha + solver.beta <= 0:
        raise ParameterError("parameters 'solver.alpha' and 'solver.beta' must not both be 0")
    try:  # the solver's own checks (e.g. its minimum n), reported under the parameter names
        from ..kinematics.solver import SolveOptions

        SolveOptions(**solver.kwargs())
    except ImportError:
        pass
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"solver.* parameters rejected by the solver: {exc}") from exc

    direction = _vector7(merged, "can.direction", lambda a: bool(np.all(np.abs(a) == 1)), "must be +1 or -1 each")
    v_max = _vector7(merged, "can.v_max_rad_s", lambda a: bool(np.all(a > 0)), "must be > 0 rad/s each")
    v_max.setflags(write=False)
    limits = {}
    for name in ("can.a_max_rad_s2", "can.j_max_rad_s3"):
        limits[name] = _vector7(merged, name, lambda a: bool(np.all(a > 0)), "must be > 0 each")
        limits[name].setflags(write=False)
    own = (arm.velocity_limit_rad_s, arm.acceleration_limit_rad_s2, arm.jerk_limit_rad_s3)
    for name, value, limit in zip(("can.v_max_rad_s", "can.a_max_rad_s2", "can.j_max_rad_s3"),
                                  (v_max, limits["can.a_max_rad_s2"], limits["can.j_max_rad_s3"]), own, strict=True):
        above = value > np.asarray(limit) * (1 + 1e-12)
        if above.any():
            raise ParameterError(f"parameter '{name}' exceeds the arm file's limit for joint(s) "
                                 f"{[int(j) + 1 for j in np.nonzero(above)[0]]}: {value.tolist()} > "
                                 f"{np.asarray(limit).tolist()}")
    timing = merged["path_timing"]
    if timing not in PATH_TIMINGS:
        raise ParameterError(f"parameter 'path_timing' must be one of {list(PATH_TIMINGS)}, got {timing!r}")
    retime_max = _number(merged, "path_max_retime_factor", positive=True)
    if retime_max < 1.0:
        raise ParameterError(f"parameter 'path_max_retime_factor' must be >= 1, got {retime_max}")
    can_opts = CanOptions(
        interface=_string(merged, "can.interface"),
        channel=_string(merged, "can.channel"),
        bitrate=_number(merged, "can.bitrate", positive=True, integer=True),
        rate_hz=_number(merged, "can.rate_hz", positive=True, within=CAN_RATE_RANGE_HZ),
        zero_offset_rad=tuple(float(x) for x in _vector7(merged, "can.zero_offset_rad")),
        direction=tuple(int(d) for d in direction),
        v_max_rad_s=v_max,
        feedback_timeout_cycles=_number(merged, "can.feedback_timeout_cycles", positive=True, integer=True),
        heartbeat_hz=_number(merged, "can.heartbeat_hz", positive=True),
        watchdog_ms=_number(merged, "can.watchdog_ms", positive=True, integer=True),
        a_max_rad_s2=limits["can.a_max_rad_s2"],
        j_max_rad_s3=limits["can.j_max_rad_s3"],
        stop_timeout_s=_number(merged, "can.stop_timeout_s", positive=True),
        send_timeout_s=_number(merged, "can.send_timeout_s", positive=True),
    )

    start_sim = _bool(merged, "simulator.enabled")
    if start_sim and can_opts.interface != "virtual":
        # A simulated controller answering on a real bus would impersonate the arm.
        raise ParameterError(f"parameter 'simulator.enabled' is true but 'can.interface' is "
                             f"{can_opts.interface!r}; the simulator runs only on the virtual interface, "
                             "set simulator.enabled: false for real hardware")
    q0 = _vector7(merged, "simulator.initial_position_rad")
    if not arm.within_limits(q0):
        raise ParameterError(f"parameter 'simulator.initial_position_rad' is outside the joint limits of arm "
                             f"{arm.name!r}: {q0.tolist()}")
    js_rate = _number(merged, "joint_state_rate_hz", positive=True)
    if js_rate < MIN_JOINT_STATE_RATE_HZ:
        raise ParameterError(f"parameter 'joint_state_rate_hz' must be >= {MIN_JOINT_STATE_RATE_HZ} Hz, got {js_rate}")
    base_frame_id = _string(merged, "base_frame_id")
    tool_frame_id = _string(merged, "tool_frame_id")
    base_xyz, base_rpy = _vector3(merged, "base_mount.xyz_m"), _vector3(merged, "base_mount.rpy_rad")
    tool_xyz, tool_rpy = _vector3(merged, "tool.xyz_m"), _vector3(merged, "tool.rpy_rad")
    if tool_frame_id == base_frame_id:
        raise ParameterError(f"parameters 'base_frame_id' and 'tool_frame_id' must differ, both are {base_frame_id!r}")
    try:   # the URDF's own checks (e.g. a frame name that clashes with an arm link)
        from ..description import robot_description

        robot_description(arm, base_frame_id=base_frame_id, tool_frame_id=tool_frame_id, visuals=False)
    except ValueError as exc:
        raise ParameterError(f"parameters 'base_frame_id' / 'tool_frame_id' / 'joint_names': {exc}") from exc
    return NodeParams(
        arm=arm,
        base_frame_id=base_frame_id,
        tool_frame_id=tool_frame_id,
        base_xyz_m=base_xyz,
        base_rpy_rad=base_rpy,
        tool_xyz_m=tool_xyz,
        tool_rpy_rad=tool_rpy,
        mounting=Mounting.from_xyz_rpy(base_xyz, base_rpy, tool_xyz, tool_rpy),
        frames=_frames(merged, base_frame_id, tool_frame_id),
        tf_timeout_s=_number(merged, "tf_timeout_s", positive=True, within=TF_TIMEOUT_RANGE_S),
        solver=solver,
        can=can_opts,
        start_simulator=start_sim,
        simulator_initial_position_rad=q0,
        solver_process=_bool(merged, "solver.separate_process"),
        auto_enable=_bool(merged, "auto_enable"),
        enable_timeout_s=_number(merged, "enable_timeout_s", positive=True),
        joint_state_rate_hz=js_rate,
        joint_command_rate_hz=_number(merged, "joint_command_rate_hz", positive=True),
        path_rate_hz=_number(merged, "path_rate_hz", positive=True),
        diagnostics_rate_hz=_number(merged, "diagnostics_rate_hz", positive=True, within=DIAGNOSTICS_RATE_RANGE_HZ),
        quaternion_tolerance=_number(merged, "quaternion_tolerance", positive=True),
        run_duration_s=_number(merged, "run_duration_s", non_negative=True),
        path_timing=timing,
        path_max_retime_factor=retime_max,
        trajectory=_trajectory_options(merged),
    )


def _trajectory_options(values: dict[str, Any]) -> TrajectoryOptions:
    from .joint_trajectory import TrajectoryOptions  # here: joint_trajectory imports ParameterError from us

    return TrajectoryOptions.from_values(values)


def declare(node: Node) -> dict[str, Any]:
    """Declare every parameter on an rclpy node, with its description, read-only unless it is in
    RUNTIME_PARAMETERS; and each `frames.<name>` given in the overrides (params files, -p, the
    parameter_overrides of the node). Returns the raw values. Raises ParameterError for a value of the wrong
    type and for override names that are neither ours nor the node's own (a misspelt name must not pass)."""
    from rcl_interfaces.msg import ParameterDescriptor
    from rclpy.exceptions import InvalidParameterTypeException

    own = set(node.list_parameters([], 0).names)      # rclpy's own, e.g. use_sim_time
    # rclpy keeps the overrides addressed to this node (wildcards resolved) in _parameter_overrides; it has
    # no public accessor, and without one a misspelt name in a params file would pass silently.
    overrides = set(getattr(node, "_parameter_overrides", {}))
    unknown = sorted(n for n in overrides - set(PARAMETERS) - own
                     if not n.startswith(FRAMES_PREFIX) and not n.startswith("qos_overrides."))
    if unknown:
        raise ParameterError(f"unknown parameter(s) {unknown} (in a params file or -p); known: {sorted(PARAMETERS)} "
                             f"and {FRAMES_PREFIX}<name>")

    def declare_one(name: str, default: Any, description: str, read_only: bool, dynamic_typing: bool = False) -> Any:
        desc = ParameterDescriptor(name=name, description=description, read_only=read_only,
                                   dynamic_typing=dynamic_typing)
        try:
            return node.declare_parameter(name, default, desc).value
        except InvalidParameterTypeException as exc:
            raise ParameterError(f"parameter '{name}' has the wrong type: {exc}") from exc

    arm = load_arm(declare_one("arm", PARAMETERS["arm"][0], PARAMETERS["arm"][1], read_only=True))
    defaults = default_values(arm)
    values = {"arm": node.get_parameter("arm").value}
    for name, (_, description) in PARAMETERS.items():
        if name != "arm":
            values[name] = declare_one(name, defaults[name], description, read_only=name not in RUNTIME_PARAMETERS)
    for name in sorted(n for n in overrides if n.startswith(FRAMES_PREFIX)):
        values[name] = declare_one(name, [0.0] * 6, "Static frame: its pose [x, y, z, roll, pitch, yaw] (m, rad) in "
                                   "base_frame_id.", read_only=True, dynamic_typing=True)
    return values


def declare_and_read(node: Node) -> NodeParams:
    """declare() and validate: NodeParams, or ParameterError with a message naming the bad parameter."""
    values = declare(node)
    return params_from_values(values, arm=load_arm(values["arm"]))


def values_from_params_file(path: str | Path, node_name: str = "armangle_ik") -> dict[str, Any]:
    """The parameters a ROS 2 params file gives the node, flattened to dotted names: the `/**` section, then
    sections addressed to the node by name (`armangle_ik`, `/armangle_ik`, `/ns/armangle_ik`), later ones
    overriding. For tools that build what the node builds (the URDF) without starting it."""
    import yaml

    data = yaml.safe_load(Path(path).read_text()) or {}
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a params file maps node names to ros__parameters")
    values: dict[str, Any] = {}
    for key in sorted(data, key=lambda k: k != "/**"):
        if key == "/**" or key.strip("/").split("/")[-1] == node_name:
            section = data[key]
            if not isinstance(section, dict) or not isinstance(section.get("ros__parameters", {}), dict):
                raise ValueError(f"{path}: section {key!r} has no ros__parameters mapping")
            values.update(_flatten(section.get("ros__parameters") or {}))
    return values


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out
