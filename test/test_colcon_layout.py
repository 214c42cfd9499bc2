"""`colcon build` of the package in a temporary workspace installs what `ros2 run` and `ros2 launch` need, the
installed `ik_node` starts (its --self-test drives the simulator end to end), and the installed launch file,
read through a stand-in for the launch API (launch is not on PyPI), names only what the install has."""
from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import types
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = "armangle_ik_ros"
PACKAGE_FILES = ("package.xml", "setup.py", "setup.cfg", "resource", PACKAGE, "config", "launch", "rviz")


def _colcon() -> str | None:
    local = Path(sys.executable).parent / "colcon"
    return str(local) if local.exists() else shutil.which("colcon")


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    colcon = _colcon()
    if colcon is None:
        pytest.skip("colcon is not installed (pip install colcon-core colcon-ros colcon-python-setup-py)")
    ws = tmp_path_factory.mktemp("colcon_ws")
    src = ws / "src" / PACKAGE
    src.mkdir(parents=True)
    ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info")
    for name in PACKAGE_FILES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, src / name, ignore=ignore)
        else:
            shutil.copy2(path, src / name)
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1")
    env.pop("PYTHONPATH", None)
    proc = subprocess.run([colcon, "build", "--event-handlers", "console_direct-"], cwd=ws, env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    install = ws / "install"
    # colcon's default layout is isolated (install/<pkg>/...); --merge-install puts it in install/.
    prefix = install / PACKAGE if (install / PACKAGE / "share").is_dir() else install
    return ws, install, prefix


def test_install_tree_has_what_ros2_run_needs(installed):
    _, install, prefix = installed
    exe = prefix / "lib" / PACKAGE / "ik_node"
    assert exe.is_file() and os.access(exe, os.X_OK)
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (prefix / "share" / PACKAGE / "package.xml").read_text() == (REPO / "package.xml").read_text()
    config = prefix / "share" / PACKAGE / "config"
    assert (config / "ik_node.yaml").read_text() == (REPO / "config" / "ik_node.yaml").read_text()
    shipped = {p.name for p in (REPO / "config" / "arms").glob("*.yaml")}
    assert {p.name for p in (config / "arms").glob("*.yaml")} == shipped
    for folder, pattern in (("launch", "*.launch.py"), ("rviz", "*.rviz")):
        shipped = {p.name for p in (REPO / folder).glob(pattern)}
        assert shipped and {p.name for p in (prefix / "share" / PACKAGE / folder).glob(pattern)} == shipped, folder
    assert (install / "setup.sh").is_file()


# A stand-in for the launch API: each action records what it was given ---------------------------------
class _Action:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context.launch_configurations[self.name]


def _standin_modules() -> dict[str, types.ModuleType]:
    names = {"launch": {"LaunchDescription"}, "launch.actions": {"DeclareLaunchArgument", "OpaqueFunction",
                                                                 "SetEnvironmentVariable"},
             "launch.substitutions": set(), "launch_ros": set(), "launch_ros.actions": {"Node"}}
    modules = {}
    for module, classes in names.items():
        m = types.ModuleType(module)
        for cls in classes:
            setattr(m, cls, type(cls, (_Action,), {}))
        modules[module] = m
    modules["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    return modules


def _described(launch_file: Path, prefix: Path, monkeypatch, **arguments):
    """Load a launch file with the stand-in, evaluate it like `ros2 launch` with these arguments, and return
    (declared argument defaults, environment it sets, the Node actions it starts)."""
    modules = _standin_modules()
    for name, module in modules.items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))     # get_package_share_directory finds the install
    spec = importlib.util.spec_from_file_location("armangle_ik_launch", launch_file)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    (entities,) = module.generate_launch_description().args
    kind = {type(e).__name__: [] for e in entities}
    for e in entities:
        kind[type(e).__name__].append(e)
    defaults = {a.args[0]: a.kwargs["default_value"] for a in kind["DeclareLaunchArgument"]}
    env = dict(e.args for e in kind["SetEnvironmentVariable"])
    context = types.SimpleNamespace(launch_configurations=dict(defaults, **arguments))
    nodes = [n for opaque in kind["OpaqueFunction"] for n in opaque.kwargs["function"](context)]
    return defaults, env, nodes


def test_launch_file_names_only_what_the_install_has(installed, monkeypatch):
    from armangle_ik_ros.node.parameters import params_from_values, values_from_params_file

    _, _, prefix = installed
    share = prefix / "share" / PACKAGE
    defaults, env, nodes = _described(share / "launch" / "armangle_ik.launch.py", prefix, monkeypatch, rviz="true")
    assert Path(defaults["params_file"]) == share / "config" / "ik_node.yaml"
    assert env == {"ROS_AUTOMATIC_DISCOVERY_RANGE": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")}
    by_exe = {n.kwargs["executable"]: n.kwargs for n in nodes}
    assert set(by_exe) == {"ik_node", "robot_state_publisher", "rviz2"}
    declared = {e.text for e in ET.parse(REPO / "package.xml").getroot().findall("exec_depend")}
    for exe, kw in by_exe.items():
        if kw["package"] == PACKAGE:        # ours: installed where `ros2 run` looks
            assert (prefix / "lib" / PACKAGE / exe).is_file(), exe
        else:                               # another package's: a declared run dependency
            assert kw["package"] in declared, kw["package"]
    (params_file,) = by_exe["ik_node"]["parameters"]
    assert Path(params_file).is_file() and Path(params_file).is_relative_to(share)
    (rsp_params,) = by_exe["robot_state_publisher"]["parameters"]
    expected = params_from_values(values_from_params_file(params_file))
    assert rsp_params["robot_description"] == expected.robot_description()
    assert ET.fromstring(rsp_params["robot_description"]).find("link").get("name") == expected.base_frame_id
    rviz_config = Path(by_exe["rviz2"]["arguments"][by_exe["rviz2"]["arguments"].index("-d") + 1])
    assert rviz_config.is_file() and rviz_config.is_relative_to(share)
    # Without rviz:=true only the node and robot_state_publisher start; a namespace reaches all of them.
    _, _, nodes = _described(share / "launch" / "armangle_ik.launch.py", prefix, monkeypatch, namespace="left_arm")
    assert sorted(n.kwargs["executable"] for n in nodes) == ["ik_node", "robot_state_publisher"]
    assert all(n.kwargs["namespace"] == "left_arm" for n in nodes)


def test_rviz_config_shows_the_arm_and_the_target():
    yaml = pytest.importorskip("yaml")
    config = yaml.safe_load((REPO / "rviz" / "armangle_ik.rviz").read_text())
    displays = {d["Class"]: d for d in config["Visualization Manager"]["Displays"]}
    model = displays["rviz_default_plugins/RobotModel"]
    assert model["Description Source"] == "Topic" and model["Description Topic"]["Value"] == "robot_description"
    assert model["Description Topic"]["Durability Policy"] == "Transient Local"
    poses = [d["Topic"]["Value"] for d in config["Visualization Manager"]["Displays"]
             if d["Class"] == "rviz_default_plugins/Pose"]
    assert sorted(poses) == ["end_pose", "target_pose"]


def test_sourced_ik_node_self_test_runs_from_the_install(installed, tmp_path):
    ws, install, prefix = installed
    exe = prefix / "lib" / PACKAGE / "ik_node"
    params = prefix / "share" / PACKAGE / "config" / "ik_node.yaml"
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.pop("ARMANGLE_IK_CONFIG", None)
    env.pop("ARMANGLE_TEST_DOMAIN_ID", None)   # the self-test draws a domain of its own, as for a user
    # The solver's optional numba kernels would compile from scratch in this fresh install (~10-20 s on a
    # busy 2-core machine); this test is about the install layout, so it uses the numpy path.
    env["ARMANGLE_IK_NO_NUMBA"] = "1"
    # Run from an unrelated folder so that the source tree cannot shadow the installed package.
    script = f'. "{install}/setup.sh" && exec "{exe}" --self-test --ros-args --params-file "{params}"'
    proc = subprocess.run(["sh", "-c", script], cwd=tmp_path, env=env, capture_output=True, text=True,
                          timeout=180)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    assert "self-test OK" in out
    assert f"package {prefix}" in out, out[-2000:]
    assert f"config {prefix / 'share' / PACKAGE / 'config'}" in out, out[-2000:]
