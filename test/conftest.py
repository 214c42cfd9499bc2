"""Test configuration: keep every DDS packet on loopback and give each session its own domain."""
import gc
import os
import random
import sys

import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (CI's included): a red run is then a change's, not a new
# draw's. HYPOTHESIS_PROFILE=explore draws fresh ones on each run, to hunt for counterexamples; one it finds goes
# into the test as an @example.
settings.register_profile("repeatable", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "repeatable"))

# The bridge, the simulator and the test run as threads of one process, as in the node, so the tests use the
# node's GIL switch interval (ik_node.GIL_SWITCH_INTERVAL_S, 0.5 ms): with Python's default 5 ms, every time the
# stream thread re-takes the GIL behind a busy thread it can wait 5 ms, and a loaded machine turns that into
# stream stalls of hundreds of ms.
sys.setswitchinterval(min(sys.getswitchinterval(), 0.0005))

# NETWORK RULE: must be set before rclpy initializes anywhere in the test session.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.pop("ROS_STATIC_PEERS", None)
if "ARMANGLE_TEST_DOMAIN_ID" not in os.environ:
    # Distinct per test session (0..101 are the valid Fast DDS domain ids on Linux defaults).
    os.environ["ARMANGLE_TEST_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 101))
os.environ["ROS_DOMAIN_ID"] = os.environ["ARMANGLE_TEST_DOMAIN_ID"]


# The first solve in a fresh checkout JIT-compiles the numba kernels inside the test process and leaves ~420,000
# long-lived objects; a full garbage collection of them then takes ~70-110 ms with the GIL held (measured
# 2026-12-15), longer than the bridge's 100 ms watchdog and loop supervision, so a streaming test right after a
# compile could fault on a collector pause (a fresh-clone CI run did: "reports fault+watchdog"). Before each test
# the objects alive so far are moved out of the collector's reach (gc.freeze, O(1)); the node's bridge process
# never compiles (its solver runs in a separate process).
@pytest.fixture(autouse=True)
def _freeze_long_lived_objects():
    gc.freeze()
    yield


# CI installs every optional peer (TRAC-IK, system PyKDL, numba, rclpy); there a skip would hide a
# missing dependency, so ARMANGLE_IK_REQUIRE_ALL=1 turns every skip into a failure.

@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("ARMANGLE_IK_REQUIRE_ALL") == "1":
        report.outcome = "failed"
        report.longrepr = f"skipped, but ARMANGLE_IK_REQUIRE_ALL=1 requires it to run: {report.longrepr}"


@pytest.fixture(scope="session")
def control_msgs_env():
    """control_msgs' FollowJointTrajectory importable in this process and in the processes it starts: apt's
    on a ROS machine, else the stand-in that tools/build_control_msgs.py builds (once; cached in
    build/control_msgs/). Returns the environment for child processes."""
    import importlib.util
    import sys
    from pathlib import Path

    # Loaded by path: tools/ on sys.path would make tools/control_msgs/ a namespace package named control_msgs.
    spec = importlib.util.spec_from_file_location(
        "build_control_msgs", Path(__file__).resolve().parent.parent / "tools" / "build_control_msgs.py")
    build = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = build
    spec.loader.exec_module(build)
    if build.system_package_available():
        return dict(os.environ)
    try:
        paths = build.ensure_built()
    except build.BuildError as exc:
        pytest.skip(f"control_msgs is not installed and could not be built: {exc}")
    build.activate(paths)
    return paths.env()


# ---- the solver's two back ends -------------------------------------------------------------------------
# The solver behaviour suite runs on both: the compiled kernel (numba) and the numpy reference, chosen
# explicitly with solve(..., backend=...) (nothing is monkeypatched). Without numba the "numba" cases skip
# (and fail under ARMANGLE_IK_REQUIRE_ALL=1, as in CI).
SOLVER_BACKENDS = ("numba", "numpy")


@pytest.fixture(params=SOLVER_BACKENDS)
def backend(request):
    from armangle_ik_ros.kinematics import _fast

    if request.param == "numba" and not _fast.AVAILABLE:
        pytest.skip(f"numba back end unavailable: {_fast.UNAVAILABLE_WHY}")
    return request.param
