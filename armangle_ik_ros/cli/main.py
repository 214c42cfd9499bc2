"""armangle-ik: solve a pose, show its feasible arm-angle domain, print the URDF, send poses/paths, reproduce the paper.

Degrees appear only here, at the edge: --rpy, the printed joints and intervals.
"""
from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np


class ArgumentValueError(Exception):
    """A flag's value that parses but cannot be used (unknown arm, zero quaternion, ...): main() prints
    'error: <message>' on stderr and exits 2, as `urdf` does for its parameters."""


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())   # a YAML parser's message spans lines


def _load_arm(spec: str):
    from pathlib import Path

    from ..kinematics import ArmModel

    if Path(spec).suffix in (".yaml", ".yml") and not Path(spec).is_file():
        raise ArgumentValueError(f"--arm {spec!r}: no such file (and no preset of that name)")
    try:
        return ArmModel.preset(spec)
    except (ValueError, OSError) as exc:
        raise ArgumentValueError(f"--arm {spec!r}: {_one_line(exc)}") from exc


def _pose_args(p) -> None:
    p.add_argument("--arm", default="iiwa14", help="arm preset name or YAML path (default iiwa14)")
    p.add_argument("--xyz", nargs=3, type=float, metavar=("X", "Y", "Z"), required=True, help="position, m")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--rpy", nargs=3, type=float, metavar=("R", "P", "Y"),
                   help="roll pitch yaw in degrees, R = Rz(Y) Ry(P) Rx(R) (default 0 0 0)")
    g.add_argument("--quat", nargs=4, type=float, metavar=("QX", "QY", "QZ", "QW"),
                   help="unit quaternion (one whose norm is off 1 by more than 1e-6 is normalized with a warning, "
                        "as the node does; a zero or non-finite one is an error)")
    p.add_argument("--config", nargs=3, type=int, metavar=("L2", "L4", "L6"),
                   help="global configuration, each +1 or -1 (default: best of all 8)")


def _pose(args) -> np.ndarray:
    """The pose of --xyz and --rpy / --quat; also checks --config (each +1 or -1). ArgumentValueError (exit 2)
    for a value no pose or configuration has: a non-finite --xyz or --rpy, a --config entry other than +-1."""
    from ..kinematics.rotations import pose_matrix, quat_to_matrix, rpy_to_matrix

    for flag in ("xyz", "rpy"):
        values = getattr(args, flag)
        if values is not None and not all(map(math.isfinite, values)):
            raise ArgumentValueError(f"--{flag} is not finite: {list(values)}")
    if args.config is not None and any(c not in (-1, 1) for c in args.config):
        raise ArgumentValueError(f"--config must be three values, each +1 or -1 (lambda2 lambda4 lambda6), got "
                                 f"{list(args.config)}")
    if args.quat is not None:
        R = quat_to_matrix(_unit_quat(args.quat))
    else:
        R = rpy_to_matrix(*np.deg2rad(args.rpy or (0.0, 0.0, 0.0)))
    return pose_matrix(args.xyz, R)


def _unit_quat(q_xyzw) -> np.ndarray:
    """--quat as the node takes a target_pose quaternion (node/conversions.py, ik_node.py): a non-finite or zero
    one is refused, one whose norm is off 1 by more than quaternion_tolerance is normalized with a warning."""
    from ..kinematics.rotations import quat_norms
    from ..node.parameters import PARAMETERS

    q = np.asarray(q_xyzw, dtype=float)
    if not np.all(np.isfinite(q)):
        raise ArgumentValueError(f"--quat is not finite: {q.tolist()}")
    norm = float(quat_norms(q)[0])
    if norm < 1e-9:
        raise ArgumentValueError("--quat is zero (x = y = z = w = 0)")
    if abs(norm - 1.0) > PARAMETERS["quaternion_tolerance"][0]:
        print(f"warning: --quat has norm {norm:.9g}; normalized", file=sys.stderr)
    return q / norm


def _fmt_intervals(intervals) -> str:
    if not intervals:
        return "empty"
    return " U ".join(f"[{math.degrees(lo):.3f}, {math.degrees(hi):.3f}]" for lo, hi in intervals)


def cmd_solve(args) -> int:
    from ..kinematics import solve

    arm = _load_arm(args.arm)
    T = _pose(args)
    res = solve(arm, T, config=args.config)
    if args.json:
        out = {"ok": res.ok, "status": res.status.name, "message": res.message,
               "q_rad": None if res.q is None else res.q.tolist(),
               "q_deg": None if res.q is None else np.degrees(res.q).tolist(),
               "psi_rad": res.psi, "config": res.config,
               "position_error_m": res.position_error_m, "orientation_error_rad": res.orientation_error_rad,
               "domain": None if res.domain is None else res.domain.to_dict(),
               "joint_names": list(arm.joint_names)}
        print(json.dumps(out, indent=2))
        return 0 if res.ok else 1
    print(f"arm      {arm.name}")
    print(f"status   {res.status.name}{'  (' + res.message + ')' if res.message else ''}")
    if res.ok:
        for name, q in zip(arm.joint_names, res.q, strict=True):
            print(f"  {name:<16s} {math.degrees(q):10.4f} deg")
        print(f"psi      {math.degrees(res.psi):.4f} deg")
        print(f"config   (l2, l4, l6) = {res.config}")
        print(f"FK error {res.position_error_m:.3e} m, {res.orientation_error_rad:.3e} rad")
    if res.domain is not None:
        print(f"domain   {_fmt_intervals(res.domain.intervals)} (deg)")
    return 0 if res.ok else 1


def cmd_domain(args) -> int:
    from pathlib import Path

    from ..kinematics import ALL_CONFIGS, feasible_arm_angles, solve

    if args.plot and Path(args.plot).is_dir():
        raise ArgumentValueError(f"--plot {args.plot!r} is a directory; give the PNG file to write")
    arm = _load_arm(args.arm)
    T = _pose(args)
    try:
        configs = [tuple(args.config)] if args.config else [tuple(int(c) for c in cfg) for cfg in ALL_CONFIGS]
        domains = {cfg: feasible_arm_angles(arm, T, cfg) for cfg in configs}
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps({str(cfg): d.to_dict() for cfg, d in domains.items()}, indent=2))
    else:
        for cfg, dom in domains.items():
            print(f"config {cfg}: {_fmt_intervals(dom.intervals)}")
            for j, name in enumerate(arm.joint_names):
                print(f"    {name:<16s} {dom.kinds[j]:<18s} {_fmt_intervals(dom.per_joint[j])}")
    if args.plot:
        from .plots import plot_domain

        cfg = tuple(args.config) if args.config else None
        if cfg is None:
            res = solve(arm, T)
            cfg = res.config if res.ok else configs[0]
        try:
            path = plot_domain(arm, T, cfg, args.plot)
        except OSError as exc:
            raise ArgumentValueError(f"--plot {args.plot!r}: cannot write it: {_one_line(exc)}") from exc
        print(f"wrote {path}")
    return 0


def cmd_urdf(args) -> int:
    from ..description import robot_description
    from ..node.parameters import ParameterError, params_from_values, values_from_params_file

    try:
        values = values_from_params_file(args.params_file) if args.params_file else {}
        if args.arm is not None:
            values["arm"] = args.arm
        for flag, name, scale in (("base_xyz", "base_mount.xyz_m", 1.0), ("base_rpy", "base_mount.rpy_rad", None),
                                  ("tool_xyz", "tool.xyz_m", 1.0), ("tool_rpy", "tool.rpy_rad", None),
                                  ("base_frame", "base_frame_id", 0), ("tool_frame", "tool_frame_id", 0)):
            given = getattr(args, flag)
            if given is not None:
                values[name] = given if scale == 0 else [float(v) if scale else math.radians(v) for v in given]
        p = params_from_values(values)
    except (ParameterError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    sys.stdout.write(robot_description(p.arm, base_frame_id=p.base_frame_id, tool_frame_id=p.tool_frame_id,
                                       base_xyz_m=p.base_xyz_m, base_rpy_rad=p.base_rpy_rad,
                                       tool_xyz_m=p.tool_xyz_m, tool_rpy_rad=p.tool_rpy_rad))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="armangle-ik", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("solve", help="solve one pose and print joints, psi, configuration, status, domain")
    _pose_args(p)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_solve)
    p = sub.add_parser("domain", help="print (and plot) the feasible arm-angle domain of a pose")
    _pose_args(p)
    p.add_argument("--json", action="store_true")
    p.add_argument("--plot", metavar="PNG", help="write the paper's Fig. 9/12 style picture here")
    p.set_defaults(func=cmd_domain)
    p = sub.add_parser("urdf", help="print the arm's URDF (robot_description), with base mount and tool")
    p.add_argument("--arm", default=None, help="arm preset name or YAML path (default iiwa14, or the params file's)")
    p.add_argument("--params-file", metavar="YAML", help="take arm, frames, base mount and tool from the node's "
                   "params file (e.g. config/ik_node.yaml); the flags below override it")
    p.add_argument("--base-xyz", nargs=3, type=float, metavar=("X", "Y", "Z"),
                   help="arm base (DH frame 0) in the base frame, m")
    p.add_argument("--base-rpy", nargs=3, type=float, metavar=("R", "P", "Y"),
                   help="arm base orientation, roll pitch yaw in degrees (as --rpy)")
    p.add_argument("--tool-xyz", nargs=3, type=float, metavar=("X", "Y", "Z"), help="tool point in the flange frame, m")
    p.add_argument("--tool-rpy", nargs=3, type=float, metavar=("R", "P", "Y"),
                   help="tool orientation in the flange frame, roll pitch yaw in degrees")
    p.add_argument("--base-frame", metavar="NAME", help="root link, the node's base_frame_id (default base_link)")
    p.add_argument("--tool-frame", metavar="NAME", help="tool link, the node's tool_frame_id (default tool0)")
    p.set_defaults(func=cmd_urdf)
    try:  # the ROS tools need rclpy; the solver commands do not
        from .ros_tools import add_ros_subcommands

        add_ros_subcommands(sub)
    except ImportError as exc:
        _missing(sub, ("send-pose", "send-path"), f"needs rclpy ({exc}); pip install '.[ros]'")
    try:
        from .reproduce import add_reproduce_subcommand

        add_reproduce_subcommand(sub)
    except ImportError as exc:
        _missing(sub, ("reproduce",), f"unavailable: {exc}")
    return parser


def _missing(sub, names, why) -> None:
    for name in names:
        p = sub.add_parser(name, help=why)
        p.set_defaults(func=lambda _args, why=why: (print(f"error: {why}", file=sys.stderr), 2)[1])


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ArgumentValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
