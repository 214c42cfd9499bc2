"""ArmModel: the SRS arm of the paper's Table 1 (standard DH), its joint limits and names."""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

N_JOINTS = 7
DEFAULT_JOINT_NAMES = tuple(f"joint_{i}" for i in range(1, N_JOINTS + 1))
#: Defaults where an arm file gives no acceleration / jerk limits: v_max is reached in this time from rest...
DEFAULT_ACCEL_TIME_S = 0.25
#: ... and a_max in this time (jerk = a_max / DEFAULT_JERK_TIME_S).
DEFAULT_JERK_TIME_S = 0.05


def real_values(values, what: str) -> np.ndarray:
    """values as a float array; ValueError naming `what` for what is not real numbers (complex: its imaginary part
    would be dropped with only a warning; bool: True taken as 1; strings; a ragged nesting)."""
    try:
        raw = np.asarray(values)
    except ValueError as exc:  # a ragged nesting ("inhomogeneous shape"): numpy's message names no argument
        raise ValueError(f"{what} is not a numeric array: {exc}") from exc
    if raw.dtype.kind not in "iuf":
        raise ValueError(f"{what} must be real numbers, got {raw.dtype} values")
    return raw.astype(float)


def _vec7(values, what: str) -> np.ndarray:
    arr = real_values(values, what).reshape(-1)
    if arr.shape != (N_JOINTS,):
        raise ValueError(f"{what} must have {N_JOINTS} entries, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} must be finite, got {arr.tolist()}")
    return arr


@dataclass(frozen=True)
class ArmModel:
    """A 7-joint SRS arm, DH of Table 1: d = (d_bs, 0, d_se, 0, d_ew, 0, d_wt), a = 0,
    alpha = (-pi/2, pi/2, -pi/2, pi/2, -pi/2, pi/2, 0).

    Lengths in metres, limits in radians, velocity limits in rad/s, acceleration limits in rad/s^2, jerk
    limits in rad/s^3. Joint order is 1..7. The closed forms return every joint in [-pi, pi], so limits
    must lie in [-pi, pi]. Without acceleration / jerk limits the defaults reach v_max in
    DEFAULT_ACCEL_TIME_S and a_max in DEFAULT_JERK_TIME_S.
    """

    d_bs_m: float
    d_se_m: float
    d_ew_m: float
    d_wt_m: float
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    joint_names: tuple = DEFAULT_JOINT_NAMES
    velocity_limit_rad_s: np.ndarray = field(default=None)
    name: str = "arm"
    acceleration_limit_rad_s2: np.ndarray = field(default=None)
    jerk_limit_rad_s3: np.ndarray = field(default=None)

    def __post_init__(self):
        for key in ("d_bs_m", "d_se_m", "d_ew_m", "d_wt_m"):
            raw = getattr(self, key)
            if isinstance(raw, (bool, np.bool_, complex, np.complexfloating, str)):
                raise ValueError(f"{key} must be a length in m, got {raw!r}")
            value = float(raw)
            if not np.isfinite(value) or value < 0.0:
                raise ValueError(f"{key} must be a finite length >= 0 m, got {value}")
            object.__setattr__(self, key, value)
        if self.d_se_m <= 0.0 or self.d_ew_m <= 0.0:
            raise ValueError("d_se_m and d_ew_m (upper arm and forearm) must be > 0 m")
        lower = _vec7(self.lower_rad, "lower_rad")
        upper = _vec7(self.upper_rad, "upper_rad")
        if np.any(lower > upper):
            bad = [int(i) + 1 for i in np.nonzero(lower > upper)[0]]
            raise ValueError(f"lower limit above upper limit for joint(s) {bad}")
        tol = 1e-12
        if np.any(lower < -np.pi - tol) or np.any(upper > np.pi + tol):
            raise ValueError("joint limits must lie within [-pi, pi] rad (the closed forms are atan2/acos)")
        lower.setflags(write=False)
        upper.setflags(write=False)
        object.__setattr__(self, "lower_rad", np.clip(lower, -np.pi, np.pi))
        object.__setattr__(self, "upper_rad", np.clip(upper, -np.pi, np.pi))
        if isinstance(self.joint_names, str):      # "abcdefg" would become seven one-letter names
            raise ValueError(f"joint_names must be {N_JOINTS} names, got the string {self.joint_names!r}")
        names = tuple(str(n) for n in self.joint_names)
        if len(names) != N_JOINTS or len(set(names)) != N_JOINTS:
            raise ValueError(f"joint_names must be {N_JOINTS} distinct names, got {names}")
        object.__setattr__(self, "joint_names", names)
        vel = self.velocity_limit_rad_s
        vel = np.full(N_JOINTS, np.pi / 2) if vel is None else _vec7(vel, "velocity_limit_rad_s")
        if np.any(vel <= 0.0):
            raise ValueError("velocity_limit_rad_s must be > 0 for every joint")
        vel.setflags(write=False)
        object.__setattr__(self, "velocity_limit_rad_s", vel)
        acc = self.acceleration_limit_rad_s2
        acc = vel / DEFAULT_ACCEL_TIME_S if acc is None else _vec7(acc, "acceleration_limit_rad_s2")
        jerk = self.jerk_limit_rad_s3
        jerk = acc / DEFAULT_JERK_TIME_S if jerk is None else _vec7(jerk, "jerk_limit_rad_s3")
        for key, arr in (("acceleration_limit_rad_s2", acc), ("jerk_limit_rad_s3", jerk)):
            if np.any(arr <= 0.0):
                raise ValueError(f"{key} must be > 0 for every joint")
            arr = np.array(arr, dtype=float)
            arr.setflags(write=False)
            object.__setattr__(self, key, arr)
        # Derived arrays, computed once (the solver reads them on every call).
        h = np.pi / 2
        derived = {
            "_d_m": np.array([self.d_bs_m, 0.0, self.d_se_m, 0.0, self.d_ew_m, 0.0, self.d_wt_m]),
            "_alpha_rad": np.array([-h, h, -h, h, -h, h, 0.0]),
            "_mid_rad": 0.5 * (self.upper_rad + self.lower_rad),
            # A joint with equal limits would divide by zero in eq. 46; give it a tiny range instead.
            "_half_range_rad": np.maximum(0.5 * (self.upper_rad - self.lower_rad), 1e-12),
            "_geometry_m": np.array([self.d_bs_m, self.d_se_m, self.d_ew_m, self.d_wt_m]),
        }
        # (left writable: numba compiles separate kernels for read-only arrays)
        for key, value in derived.items():
            object.__setattr__(self, key, value)

    # Derived DH columns (Table 1) ------------------------------------------------------------
    @property
    def d_m(self) -> np.ndarray:
        return self._d_m

    @property
    def alpha_rad(self) -> np.ndarray:
        return self._alpha_rad

    @property
    def mid_rad(self) -> np.ndarray:
        return self._mid_rad

    @property
    def half_range_rad(self) -> np.ndarray:
        return self._half_range_rad

    @property
    def geometry_m(self) -> np.ndarray:
        """(d_bs, d_se, d_ew, d_wt) in metres."""
        return self._geometry_m

    def within_limits(self, q_rad, tol_rad: float = 0.0) -> bool:
        q = np.asarray(q_rad, dtype=float)
        return bool(np.all(np.isfinite(q)) and np.all(q >= self.lower_rad - tol_rad)
                    and np.all(q <= self.upper_rad + tol_rad))

    # YAML ------------------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, name: str | None = None) -> ArmModel:
        try:
            links = data["links_m"]
            lower = np.deg2rad(data["lower_deg"]) if "lower_deg" in data else data["lower_rad"]
            upper = np.deg2rad(data["upper_deg"]) if "upper_deg" in data else data["upper_rad"]
        except KeyError as exc:
            raise ValueError(f"arm description lacks key {exc}; needs links_m and lower_/upper_deg") from exc
        vel = None
        if "velocity_limit_deg_s" in data:
            vel = np.deg2rad(data["velocity_limit_deg_s"])
        elif "velocity_limit_rad_s" in data:
            vel = data["velocity_limit_rad_s"]
        acc = _limit(data, "acceleration_limit", "s2")
        jerk = _limit(data, "jerk_limit", "s3")
        return cls(
            float(links["d_bs"]), float(links["d_se"]), float(links["d_ew"]), float(links["d_wt"]),
            lower, upper,
            joint_names=tuple(data.get("joint_names", DEFAULT_JOINT_NAMES)),
            velocity_limit_rad_s=vel,
            name=str(data.get("name", name or "arm")),
            acceleration_limit_rad_s2=acc,
            jerk_limit_rad_s3=jerk,
        )

    @classmethod
    def from_yaml(cls, path: str | Path) -> ArmModel:
        import yaml

        path = Path(path)
        with path.open() as fh:
            try:
                data = yaml.safe_load(fh)
            except yaml.YAMLError as exc:   # a ValueError, as every other bad arm file is
                raise ValueError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from exc
        if not isinstance(data, dict):
            raise ValueError(f"{path}: expected a mapping at top level")
        return cls.from_dict(data, name=path.stem)

    @classmethod
    def preset(cls, name: str) -> ArmModel:
        """Load config/arms/<name>.yaml (or a path to a YAML file)."""
        candidate = Path(name)
        if candidate.suffix in (".yaml", ".yml") and candidate.is_file():
            return cls.from_yaml(candidate)
        from ..config_paths import config_dir

        arms = config_dir() / "arms"
        path = arms / f"{name}.yaml"
        if not path.is_file():
            known = sorted(p.stem for p in arms.glob("*.yaml"))
            raise ValueError(f"unknown arm preset {name!r}; known presets: {known}")
        return cls.from_yaml(path)

    def with_limits(self, lower_rad: Sequence[float], upper_rad: Sequence[float]) -> ArmModel:
        return ArmModel(self.d_bs_m, self.d_se_m, self.d_ew_m, self.d_wt_m, lower_rad, upper_rad,
                        self.joint_names, self.velocity_limit_rad_s, self.name,
                        self.acceleration_limit_rad_s2, self.jerk_limit_rad_s3)


def _limit(data: dict, key: str, per: str):
    """`<key>_deg_<per>` (converted) or `<key>_rad_<per>` from an arm description, else None."""
    if f"{key}_deg_{per}" in data:
        return np.deg2rad(data[f"{key}_deg_{per}"])
    return data.get(f"{key}_rad_{per}")


def preset_names() -> list[str]:
    from ..config_paths import config_dir

    return sorted(p.stem for p in (config_dir() / "arms").glob("*.yaml"))
