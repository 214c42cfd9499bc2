"""Test configuration: keep every DDS packet on loopback and give each session its own domain."""
import os
import random
import sys

import pytest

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


# CI installs every optional peer (TRAC-IK, system PyKDL, numba, rclpy); there a skip would hide a
# missing dependency, so ARMANGLE_IK_REQUIRE_ALL=1 turns every skip into a failure.

@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    outcome = yield
    report = outcome.get_result()
    if report.skipped and os.environ.get("ARMANGLE_IK_REQUIRE_ALL") == "1":
        report.outcome = "failed"
        report.longrepr = f"skipped, but ARMANGLE_IK_REQUIRE_ALL=1 requires it to run: {report.longrepr}"
