"""A DDS domain of its own for the self-contained runs (the demo, `ik_node --self-test`). No rclpy here."""
from __future__ import annotations

import os
import random


def isolate_dds() -> None:
    """NETWORK RULE: DDS stays on loopback, in a domain of its own; called by the demo's main() and by
    `ik_node --self-test` before rclpy starts (not at import: tests import these modules and keep their session's
    domain). ARMANGLE_TEST_DOMAIN_ID, if set, is the domain (a developer's or CI's runs share one); else one is
    drawn, never the user's ROS_DOMAIN_ID: a real ik_node listening there would take the demo's or the
    self-test's enable and targets. Both print the domain they use."""
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ.pop("ROS_STATIC_PEERS", None)
    os.environ.pop("ROS_DISCOVERY_SERVER", None)   # a discovery server may be another machine
    users = os.environ.get("ROS_DOMAIN_ID", "")
    drawn = random.SystemRandom().choice([d for d in range(1, 102) if str(d) != users.strip()])
    os.environ["ROS_DOMAIN_ID"] = os.environ.get("ARMANGLE_TEST_DOMAIN_ID") or str(drawn)
