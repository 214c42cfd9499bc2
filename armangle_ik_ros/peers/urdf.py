"""URDF of an ArmModel for the peer solvers (TRAC-IK, KDL), and a tiny URDF chain reader.

The chain reproduces the standard DH of Table 1 (a = 0):
    T = prod_i Rz(q_i) Tz(d_i) Rx(alpha_i).
URDF joint i carries the fixed part of DH row i-1 in its <origin> (T_parent_child =
Trans(xyz) Rot(rpy) Rot(axis, q)), so joint 1 sits at the base and a fixed joint to the tip carries
row 7. That is 7 revolute joints and one fixed joint, with no extra links for the solvers to walk.

This module deliberately imports only the standard library at module level: the KDL worker runs it
under the system python (which has PyKDL but not numpy). numpy is imported inside chain_fk only.
"""
from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass


def _num(value: float) -> str:
    # repr round-trips a float exactly, so the URDF FK matches the DH FK to the last bit of input.
    return repr(float(value))


def arm_to_urdf(arm, base: str = "base_link", tip: str = "tool0", effort_limit_nm: float = 100.0,
                link_prefix: str = "") -> str:
    """URDF text of `arm` (an ArmModel): base -> 7 revolute joints (arm.joint_names) -> fixed -> tip.

    Limits come from arm.lower_rad / upper_rad / velocity_limit_rad_s; effort is a placeholder the
    IK solvers ignore.
    """
    d = [float(x) for x in arm.d_m]
    alpha = [float(x) for x in arm.alpha_rad]
    lower = [float(x) for x in arm.lower_rad]
    upper = [float(x) for x in arm.upper_rad]
    vel = [float(x) for x in arm.velocity_limit_rad_s]
    links = [base] + [f"{link_prefix}link_{i}" for i in range(1, 8)] + [tip]
    if len(set(links)) != len(links):
        raise ValueError(f"base/tip names clash with the link names: {links}")
    out = ['<?xml version="1.0"?>', f'<robot name="{arm.name}">']
    out += [f'  <link name="{name}"/>' for name in links]
    for i in range(7):
        # Joint i+1 carries DH row i (the fixed Tz(d) Rx(alpha) of the previous joint); joint 1 none.
        z, r = (0.0, 0.0) if i == 0 else (d[i - 1], alpha[i - 1])
        out += [
            f'  <joint name="{arm.joint_names[i]}" type="revolute">',
            f'    <parent link="{links[i]}"/>',
            f'    <child link="{links[i + 1]}"/>',
            f'    <origin xyz="0 0 {_num(z)}" rpy="{_num(r)} 0 0"/>',
            '    <axis xyz="0 0 1"/>',
            f'    <limit lower="{_num(lower[i])}" upper="{_num(upper[i])}" '
            f'velocity="{_num(vel[i])}" effort="{_num(effort_limit_nm)}"/>',
            '  </joint>',
        ]
    out += [
        f'  <joint name="{link_prefix}flange_fixed" type="fixed">',
        f'    <parent link="{links[7]}"/>',
        f'    <child link="{tip}"/>',
        f'    <origin xyz="0 0 {_num(d[6])}" rpy="{_num(alpha[6])} 0 0"/>',
        '  </joint>',
        '</robot>',
        '',
    ]
    return "\n".join(out)


@dataclass(frozen=True)
class ChainJoint:
    """One URDF joint on the base -> tip path: T = Trans(xyz) Rot(rpy) [Rot(axis, q) if it moves]."""

    name: str
    type: str
    xyz: tuple
    rpy: tuple
    axis: tuple
    lower_rad: float
    upper_rad: float

    @property
    def moves(self) -> bool:
        return self.type in ("revolute", "continuous")


def _floats(text, n: int, what: str) -> tuple:
    parts = (text or " ".join(["0"] * n)).split()
    if len(parts) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {text!r}")
    return tuple(float(p) for p in parts)


def parse_chain(urdf_text: str, base: str, tip: str) -> list[ChainJoint]:
    """Joints from `base` to `tip` in order. Only revolute, continuous and fixed joints are accepted
    (the arm has nothing else); anything else is an error rather than silently ignored."""
    root = ET.fromstring(urdf_text)
    by_child = {}
    for j in root.findall("joint"):
        child = j.find("child").get("link")
        by_child[child] = j
    path = []
    link = tip
    while link != base:
        if link not in by_child:
            raise ValueError(f"no joint chain from {base!r} to {tip!r} (stopped at link {link!r})")
        j = by_child[link]
        path.append(j)
        link = j.find("parent").get("link")
    chain = []
    for j in reversed(path):
        jtype = j.get("type")
        if jtype not in ("revolute", "continuous", "fixed"):
            raise ValueError(f"joint {j.get('name')!r}: type {jtype!r} is not supported")
        origin = j.find("origin")
        xyz = _floats(origin.get("xyz") if origin is not None else None, 3, "origin xyz")
        rpy = _floats(origin.get("rpy") if origin is not None else None, 3, "origin rpy")
        axis_el = j.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0", 3, "axis xyz")
        norm = math.sqrt(sum(a * a for a in axis))
        if jtype != "fixed" and norm == 0.0:
            raise ValueError(f"joint {j.get('name')!r}: zero axis")
        axis = tuple(a / norm for a in axis) if norm else axis
        lim = j.find("limit")
        lo = float(lim.get("lower", "0")) if lim is not None else -math.inf
        hi = float(lim.get("upper", "0")) if lim is not None else math.inf
        if jtype == "continuous":
            lo, hi = -math.inf, math.inf
        chain.append(ChainJoint(j.get("name"), jtype, xyz, rpy, axis, lo, hi))
    return chain


def rpy_matrix(roll_rad: float, pitch_rad: float, yaw_rad: float) -> list:
    """URDF rpy: fixed-axis X then Y then Z, R = Rz(yaw) Ry(pitch) Rx(roll), as nested lists."""
    cr, sr = math.cos(roll_rad), math.sin(roll_rad)
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    return [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]


def chain_fk(chain: list[ChainJoint], q_rad):
    """FK of a parsed chain with numpy, batched: q (..., n_moving) -> (..., 4, 4). Written from the
    URDF convention alone (independent of the DH code) so that it can check arm_to_urdf."""
    import numpy as np

    q = np.asarray(q_rad, dtype=float)
    n_moving = sum(j.moves for j in chain)
    if q.shape[-1] != n_moving:
        raise ValueError(f"q_rad must end in {n_moving} joints, got shape {q.shape}")
    T = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
    k = 0
    for j in chain:
        F = np.eye(4)
        F[:3, :3] = rpy_matrix(*j.rpy)
        F[:3, 3] = j.xyz
        T = T @ F
        if j.moves:
            # Rodrigues: R = I + sin(q) K + (1 - cos(q)) K^2 for the unit axis.
            ax = np.asarray(j.axis)
            K = np.array([[0.0, -ax[2], ax[1]], [ax[2], 0.0, -ax[0]], [-ax[1], ax[0], 0.0]])
            s, c = np.sin(q[..., k]), np.cos(q[..., k])
            R = np.broadcast_to(np.eye(4), q.shape[:-1] + (4, 4)).copy()
            R[..., :3, :3] = (np.eye(3) + s[..., None, None] * K + (1.0 - c)[..., None, None] * (K @ K))
            T = T @ R
            k += 1
    return T
