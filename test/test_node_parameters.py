"""Node parameters: defaults, config/ik_node.yaml, rejection of bad values with the parameter's name."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from armangle_ik_ros.config_paths import config_dir
from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.node.parameters import (
    ARM_DEPENDENT,
    PARAMETERS,
    ParameterError,
    default_values,
    params_from_values,
)

YAML_PATH = config_dir() / "ik_node.yaml"


def test_yaml_lists_every_arm_independent_parameter_with_its_default():
    from armangle_ik_ros.node.parameters import values_from_params_file

    assert list(yaml.safe_load(YAML_PATH.read_text())) == ["/**"]     # matches the node under any name
    values = values_from_params_file(YAML_PATH)
    assert set(values) == set(PARAMETERS) - set(ARM_DEPENDENT)
    defaults = default_values()
    for name, value in values.items():
        assert value == defaults[name], name


def test_defaults_follow_the_arm_file():
    for preset in ("iiwa14", "humanoid_sec7_3", "paper_sec7_1"):
        arm = ArmModel.preset(preset)
        p = params_from_values({"arm": preset})
        assert p.joint_names == arm.joint_names
        np.testing.assert_array_equal(p.can.v_max_rad_s, arm.velocity_limit_rad_s)
        assert arm.within_limits(p.simulator_initial_position_rad)
        assert p.start_simulator and p.can.interface == "virtual"


def test_overrides_are_applied():
    p = params_from_values({"solver.preferred_config": [1, -1, 1], "can.direction": [1, -1, 1, 1, 1, 1, -1],
                            "joint_names": [f"j{i}" for i in range(7)], "path_rate_hz": 40.0,
                            "can.send_timeout_s": 0.08})
    assert p.solver.preferred_config == (1, -1, 1)
    assert p.can.direction == (1, -1, 1, 1, 1, 1, -1)
    assert p.arm.joint_names == tuple(f"j{i}" for i in range(7))
    assert p.path_rate_hz == 40.0
    assert p.can.send_timeout_s == 0.08
    assert params_from_values({}).solver.preferred_config is None


BAD = [
    ("arm", "no_such_arm"),
    ("solver.n", 0),
    ("solver.eps", 0.0),
    ("solver.alpha", -1.0),
    ("solver.preferred_config", [1, 0, 1]),
    ("can.direction", [1, 1, 2, 1, 1, 1, 1]),
    ("can.v_max_rad_s", [1.0, 1.0, 0.0, 1.0, 1.0, 1.0, 1.0]),
    ("can.zero_offset_rad", [0.0, math.nan, 0.0, 0.0, 0.0, 0.0, 0.0]),
    ("can.zero_offset_rad", [0.0] * 6),
    ("can.bitrate", -1),
    ("can.rate_hz", 0.0),
    ("can.rate_hz", 5000.0),
    ("diagnostics_rate_hz", 1e-9),
    ("tf_timeout_s", 1e9),
    ("can.send_timeout_s", 0.0),
    ("can.interface", ""),
    ("joint_names", ["a", "a", "b", "c", "d", "e", "f"]),
    ("joint_state_rate_hz", 10.0),
    ("path_rate_hz", -5.0),
    ("run_duration_s", -1.0),
    ("simulator.initial_position_rad", [4.0, 0, 0, 0, 0, 0, 0]),
    ("base_frame_id", ""),
    ("auto_enable", "yes"),
]


@pytest.mark.parametrize("name,value", BAD, ids=[f"{n}={v!r}" for n, v in BAD])
def test_bad_value_is_rejected_naming_the_parameter(name, value):
    with pytest.raises(ParameterError) as info:
        params_from_values({name: value})
    assert f"'{name}'" in str(info.value)


def test_simulator_refuses_a_real_bus():
    with pytest.raises(ParameterError, match="simulator.enabled"):
        params_from_values({"can.interface": "socketcan", "can.channel": "can0"})
    assert params_from_values({"can.interface": "socketcan", "can.channel": "can0",
                               "simulator.enabled": False}).start_simulator is False


def test_unknown_parameter_is_rejected():
    with pytest.raises(ParameterError, match="solver.alhpa"):
        params_from_values({"solver.alhpa": 0.3})


# Through rclpy: declaration with descriptions and the --params-file route ----------------------------
def test_declared_parameters_match_table_and_params_file(tmp_path):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node

    from armangle_ik_ros.node.parameters import declare_and_read

    override = tmp_path / "override.yaml"
    override.write_text("/**:\n  ros__parameters:\n    path_rate_hz: 25.0\n"
                        "    solver:\n      preferred_config: [-1, 1, -1]\n")
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = Node("armangle_ik", context=context,
                    cli_args=["--ros-args", "--params-file", str(YAML_PATH), "--params-file", str(override)])
        try:
            p = declare_and_read(node)
            assert p.path_rate_hz == 25.0 and p.solver.preferred_config == (-1, 1, -1)
            assert p.can.channel == "mrj0" and p.solver.eps == 1e-9
            for name in PARAMETERS:
                assert node.describe_parameter(name).description == PARAMETERS[name][1]
        finally:
            node.destroy_node()
        bad = Node("armangle_ik", context=context, cli_args=["--ros-args", "-p", "solver.alpha:=high"])
        try:
            with pytest.raises(ParameterError, match="solver.alpha"):
                declare_and_read(bad)
        finally:
            bad.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_ik_node_refuses_bad_parameters_at_start():
    """The executable exits with status 2 and names the parameter, before touching any bus."""
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    for args, expect in ((["-p", "can.direction:=[1,1,1,1,1,1,0]"], "'can.direction'"),
                         (["-p", "arm:=no_such_arm"], "'arm'"),
                         (["-p", "solver.alhpa:=0.3"], "solver.alhpa")):
        proc = subprocess.run([sys.executable, "-m", "armangle_ik_ros.node.ik_node", "--ros-args", *args],
                              cwd=repo, capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, proc.stdout + proc.stderr
        assert "invalid parameter" in proc.stderr and expect in proc.stderr, proc.stderr


def test_frames_mounting_and_tool_parameters():
    p = params_from_values({"frames.world": [0.0, 0.0, -0.8, 0.0, 0.0, 1.0], "base_mount.xyz_m": [0.0, 0.0, 0.8],
                            "tool.rpy_rad": [0.0, 0.0, 0.5]})
    assert set(p.frames) == {"world"} and p.frames["world"][2, 3] == -0.8
    assert p.mounting.base_T[2, 3] == 0.8 and not p.mounting.is_identity
    assert params_from_values({}).mounting.is_identity and params_from_values({}).frames == {}
    for name, value, match in (("frames.world", [0.0] * 5, "frames.world"),
                               ("frames.world", [0.0, 0.0, 0.0, 0.0, math.inf, 0.0], "frames.world"),
                               ("frames.base_link", [0.0] * 6, "frames.base_link"),
                               ("base_mount.xyz_m", [0.0, 0.0], "base_mount.xyz_m"),
                               ("tool.rpy_rad", ["a", 0, 0], "tool.rpy_rad"),
                               ("tool_frame_id", "base_link", "tool_frame_id"),
                               ("tool_frame_id", "link_3", "tool_frame_id")):
        with pytest.raises(ParameterError, match=match):
            params_from_values({name: value})


def test_values_from_params_file_merges_wildcard_and_node_sections(tmp_path):
    from armangle_ik_ros.node.parameters import values_from_params_file

    f = tmp_path / "p.yaml"
    f.write_text("/**:\n  ros__parameters:\n    arm: paper_sec7_1\n    tool: {xyz_m: [0.0, 0.0, 0.1]}\n"
                 "/robot/armangle_ik:\n  ros__parameters:\n    arm: humanoid_sec7_3\n"
                 "other_node:\n  ros__parameters:\n    arm: iiwa14\n")
    assert values_from_params_file(f) == {"arm": "humanoid_sec7_3", "tool.xyz_m": [0.0, 0.0, 0.1]}
    assert values_from_params_file(f, node_name="other_node") == {"arm": "iiwa14", "tool.xyz_m": [0.0, 0.0, 0.1]}


def test_unknown_names_in_a_params_file_are_an_error_at_start(tmp_path):
    rclpy = pytest.importorskip("rclpy")
    from rclpy.node import Node

    from armangle_ik_ros.node.parameters import declare_and_read

    f = tmp_path / "typo.yaml"
    f.write_text("/**:\n  ros__parameters:\n    solver:\n      alhpa: 0.3\n    joint_state_rate: 80.0\n"
                 "    frames:\n      world: [0, 0, 1, 0, 0, 0]\n")
    context = rclpy.context.Context()
    rclpy.init(context=context)
    try:
        node = Node("armangle_ik", namespace="/robot", context=context,
                    cli_args=["--ros-args", "--params-file", str(f)])
        try:
            with pytest.raises(ParameterError) as info:
                declare_and_read(node)
            assert "solver.alhpa" in str(info.value) and "joint_state_rate" in str(info.value)
            assert "frames.world" not in str(info.value).split(";")[0]
        finally:
            node.destroy_node()
        # The static frame itself is fine (integers accepted for it), read-only like everything but the runtime set.
        good = tmp_path / "frames.yaml"
        good.write_text("/**:\n  ros__parameters:\n    frames:\n      world: [0, 0, 1, 0, 0, 0]\n")
        node = Node("armangle_ik", context=context, cli_args=["--ros-args", "--params-file", str(good)])
        try:
            p = declare_and_read(node)
            assert p.frames["world"][2, 3] == 1.0
            assert node.describe_parameter("frames.world").read_only
            assert node.describe_parameter("arm").read_only and node.describe_parameter("can.channel").read_only
            assert not node.describe_parameter("solver.alpha").read_only
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
