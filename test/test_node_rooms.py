"""The node's rooms (issue 14): no import cycle between the worker and the solver process, one job table,
report statuses as an enum, parameter types from the table, and no side effects at import."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from armangle_ik_ros.kinematics import ArmModel, IKStatus, forward_kinematics
from armangle_ik_ros.kinematics.error_bounds import fk_position_bound_m
from armangle_ik_ros.node.parameters import PARAMETERS, coerce, default_values
from armangle_ik_ros.node.report import Report, ReportStatus

REPO = Path(__file__).resolve().parent.parent
NODE = REPO / "armangle_ik_ros" / "node"


def _relative_imports(path: Path, module_level: bool) -> set[str]:
    """Modules of armangle_ik_ros.node that `path` imports: at module level, or anywhere (inside functions)."""
    tree = ast.parse(path.read_text())
    out = set()
    for n in (tree.body if module_level else ast.walk(tree)):
        if isinstance(n, ast.ImportFrom) and n.level == 1:
            out |= {n.module} if n.module else {a.name for a in n.names}
    return out


def test_node_modules_import_no_cycle():
    names = {p.stem for p in NODE.glob("*.py")}
    graph = {p.stem: _relative_imports(p, module_level=True) & names for p in NODE.glob("*.py")}

    def reaches(start, goal, seen=()):
        return any(m == goal or (m not in seen and reaches(m, goal, (*seen, m))) for m in graph.get(start, ()))
    cycles = sorted(m for m in graph if reaches(m, m))
    assert not cycles, {m: graph[m] for m in cycles}
    # The solver child's side knows nothing of the worker, not even inside a function.
    for child_side in ("solver_process", "solver_jobs"):
        assert "path_runner" not in _relative_imports(NODE / f"{child_side}.py", module_level=False)


def test_solver_process_runs_the_one_job_table():
    from armangle_ik_ros.node import solver_jobs
    from armangle_ik_ros.node.solver_process import SOLVER_NICENESS, SolverProcess

    arm = ArmModel.preset("iiwa14")
    q = arm.mid_rad + 0.2 * arm.half_range_rad
    T = forward_kinematics(arm, q)
    proc = SolverProcess()
    try:
        remote = proc.call("pose", arm, T, q, None, {})
        # Below the node in CPU priority, so that solving and JIT never starve the bridge's stream loop.
        expected = min(os.getpriority(os.PRIO_PROCESS, 0) + SOLVER_NICENESS, 19)     # 19: nice's ceiling
        assert os.getpriority(os.PRIO_PROCESS, proc.pid) == expected
    finally:
        proc.close()
    local = solver_jobs.JOBS["pose"](arm, T, q, None, {})
    assert set(solver_jobs.JOBS) == {"pose", "path", "time_path", "warm_up"}
    assert remote["ok"] and remote["status"] == local["status"] == "OK"
    np.testing.assert_array_equal(remote["q"], local["q"])
    assert np.linalg.norm(forward_kinematics(arm, remote["q"])[:3, 3] - T[:3, 3]) <= 1e-9
    assert arm.within_limits(remote["q"])


def test_report_status_is_an_enum_that_covers_the_solver():
    for status in IKStatus:
        assert ReportStatus(status.name).name == status.name
    rep = Report("pose", False, "JOINT_LIMITS", "m")
    assert rep.status is ReportStatus.JOINT_LIMITS
    # Compares and prints as its name: logs, /diagnostics and tools keep their text.
    assert rep.status == "JOINT_LIMITS" and f"{rep.status}" == "JOINT_LIMITS" and str(rep.status) == "JOINT_LIMITS"
    assert Report("path", False, ReportStatus.CANCELLED, "m").is_warning
    assert not Report("path", False, ReportStatus.BRIDGE_REFUSED, "m").is_warning
    with pytest.raises(ValueError):
        Report("pose", False, "NO_SUCH_STATUS", "m")


def test_coerce_matches_each_parameter_to_its_default_type():
    defaults = default_values()
    for name in PARAMETERS:
        default = defaults[name]
        if isinstance(default, float):
            as_int = coerce(name, int(default)) if float(default).is_integer() else coerce(name, 2)
            assert type(as_int) is float, name
        elif isinstance(default, list) and isinstance(default[0], float):
            for given in ([1] * len(default), tuple([1] * len(default)), np.ones(len(default), dtype=int)):
                coerced = coerce(name, given)
                assert isinstance(coerced, list) and all(type(v) is float for v in coerced), (name, given)
        else:   # ints, bools, strings and their lists keep their type
            assert coerce(name, default) == default and type(coerce(name, default)) is type(default), name
    assert coerce("can.direction", (1, -1)) == [1, -1]
    assert coerce("auto_enable", True) is True                       # a bool is not an int here
    assert coerce("no_such_parameter", 3) == 3                       # validation names it later


def test_coerced_overrides_have_the_declared_ros_types():
    pytest.importorskip("rclpy")
    from rclpy.parameter import Parameter

    defaults = default_values()
    ints = {"can.v_max_rad_s": [1] * 7, "simulator.initial_position_rad": [0] * 7, "can.zero_offset_rad": [0] * 7,
            "path_rate_hz": 40, "solver.alpha": 1, "run_duration_s": 0}
    for name, value in ints.items():
        assert Parameter(name, value=coerce(name, value)).type_ == Parameter(name, value=defaults[name]).type_, name


def test_importing_the_demo_sets_no_environment():
    env = {k: v for k, v in os.environ.items() if k not in ("ROS_DOMAIN_ID", "ARMANGLE_TEST_DOMAIN_ID")}
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    code = ("import os, armangle_ik_ros.demo as d; assert 'ROS_DOMAIN_ID' not in os.environ; "
            "os.environ['ARMANGLE_TEST_DOMAIN_ID'] = '77'; d.isolate_dds(); "
            "assert os.environ['ROS_DOMAIN_ID'] == '77' and os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    # never the user's own ROS_DOMAIN_ID, where a real ik_node may listen; unset, any of 1..101
    code = ("import os, armangle_ik_ros.demo as d\n"
            "for _ in range(300):\n"
            "    os.environ['ROS_DOMAIN_ID'] = '42'; d.isolate_dds(); assert os.environ['ROS_DOMAIN_ID'] != '42'\n"
            "del os.environ['ROS_DOMAIN_ID']; d.isolate_dds(); assert 1 <= int(os.environ['ROS_DOMAIN_ID']) <= 101")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr


def test_fk_position_bound_holds_for_joint_errors_within_it():
    rng = np.random.default_rng(14)
    arm = ArmModel.preset("iiwa14")
    err_rad = 1e-5
    for _ in range(50):
        q = rng.uniform(arm.lower_rad, arm.upper_rad)
        bound = fk_position_bound_m(arm, q, err_rad)
        for _ in range(20):
            dq = err_rad * rng.choice([-1.0, 1.0], 7) * rng.uniform(0, 1, 7)
            moved = np.linalg.norm(forward_kinematics(arm, q + dq)[:3, 3] - forward_kinematics(arm, q)[:3, 3])
            assert moved <= bound * (1 + 1e-3) + 1e-15
