"""package.xml declares every run dependency by its rosdep key: each third-party module the package (and its
launch file) imports maps to a declared key, or is optional for a stated reason; nothing declared is stale."""
from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

# Top-level module -> rosdep key (rosdistro's rosdep/*.yaml, or a ROS package name).
ROSDEP_KEY = {
    "rclpy": "rclpy", "rcl_interfaces": "rcl_interfaces", "builtin_interfaces": "builtin_interfaces",
    "ament_index_python": "ament_index_python", "std_msgs": "std_msgs", "geometry_msgs": "geometry_msgs",
    "sensor_msgs": "sensor_msgs", "nav_msgs": "nav_msgs", "trajectory_msgs": "trajectory_msgs",
    "diagnostic_msgs": "diagnostic_msgs", "std_srvs": "std_srvs", "tf2_ros": "tf2_ros", "control_msgs": "control_msgs",
    "launch": "launch", "launch_ros": "launch_ros",
    "numpy": "python3-numpy", "can": "python3-can", "cantools": "python3-cantools-pip", "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib", "scipy": "python3-scipy",
}
# Run dependencies without a rosdep key: setup.py's install_requires (pip) brings them; the README says so.
NO_ROSDEP_KEY = {"ruckig": "ruckig>=", "toppra": "toppra>="}
# Imported, but not a run dependency of the node or the CLI.
OPTIONAL = {
    "numba": "optional solver accelerator (pip extra 'fast'); the numpy path runs without it",
    "pytracik": "peer solver for benchmarks and `armangle-ik reproduce` only (test requirement)",
    "eaik": "closed-form speed reference for benchmarks/bench_solvers.py only (test requirement)",
    "PyKDL": "peer solver (Debian python3-pykdl) for benchmarks only, used from the system python3",
}
# Declared, though not imported by name.
DECLARED_WITHOUT_IMPORT = {
    "python3-serial": "python-can's slcan interface (can.interface: slcan, the simulator's pty link)",
    "robot_state_publisher": "started by launch/armangle_ik.launch.py",
    "rviz2": "started by launch/armangle_ik.launch.py (rviz:=true)",
}


def _third_party_imports() -> dict[str, set[str]]:
    found: dict[str, set[str]] = {}
    files = [*(REPO / "armangle_ik_ros").rglob("*.py"), *(REPO / "launch").glob("*.py")]
    for path in files:
        for n in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in n.names] if isinstance(n, ast.Import)
                     else [n.module] if isinstance(n, ast.ImportFrom) and n.level == 0 else [])
            for name in names:
                top = name.split(".")[0]
                if top not in sys.stdlib_module_names and top != "armangle_ik_ros":
                    found.setdefault(top, set()).add(str(path.relative_to(REPO)))
    return found


def test_every_import_is_a_declared_run_dependency():
    declared = {e.text for e in ET.parse(REPO / "package.xml").getroot().findall("exec_depend")}
    imports = _third_party_imports()
    unmapped = {m: sorted(f) for m, f in imports.items()
                if m not in ROSDEP_KEY and m not in OPTIONAL and m not in NO_ROSDEP_KEY}
    assert not unmapped, f"add these imports' rosdep keys to package.xml and to ROSDEP_KEY here: {unmapped}"
    missing = {ROSDEP_KEY[m]: sorted(f) for m, f in imports.items()
               if m in ROSDEP_KEY and ROSDEP_KEY[m] not in declared}
    assert not missing, f"imported but not declared in package.xml: {missing}"
    stale = declared - {ROSDEP_KEY[m] for m in imports if m in ROSDEP_KEY} - set(DECLARED_WITHOUT_IMPORT)
    assert not stale, f"declared in package.xml but nothing needs them: {sorted(stale)}"
    assert "python3-cantools-pip" in declared       # a hard import of the CAN protocol (config/mrj_style.dbc)


def test_setup_py_requirements_match_the_pure_python_dependencies():
    setup = (REPO / "setup.py").read_text()
    for requirement in ("numpy", "python-can", "cantools", "PyYAML", *NO_ROSDEP_KEY.values()):
        assert f'"{requirement}' in setup, requirement
    readme = (REPO / "README.md").read_text()
    assert all(f'"{req}' in readme for req in NO_ROSDEP_KEY.values()), "the real-ROS section must pip-install them"
