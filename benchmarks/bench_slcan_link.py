"""CanBridge and the simulator in two processes over the LAWICEL (slcan) pseudo-terminal link.

    .venv/bin/python benchmarks/bench_slcan_link.py [--rate-hz 200] [--duration-s 5] [--timeout-cycles 3]

The simulator runs as `armangle-ik-mrj-sim --slcan-link`; this process opens python-can's `slcan`
interface on the link and streams a moving target. Reports the feedback age seen by the bridge
(p50/p99/max), its longest loop period, late cycles and whether it stayed ENABLED.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from armangle_ik_ros.can_bridge import BridgeConfig, BridgeState, CanBridge, open_bus  # noqa: E402
from armangle_ik_ros.kinematics.arm import ArmModel  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--rate-hz", type=float, default=200.0)
    p.add_argument("--duration-s", type=float, default=5.0)
    p.add_argument("--timeout-cycles", type=int, default=3, help="BridgeConfig.feedback_timeout_cycles")
    p.add_argument("--arm", default="iiwa14")
    args = p.parse_args(argv)
    arm = ArmModel.preset(args.arm)
    link = Path(tempfile.mkdtemp(prefix="mrj-slcan-")) / "mrj0"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sim = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.mrj_sim.cli", "--arm", args.arm,
                            "--slcan-link", str(link), "--status-hz", "0"], cwd=REPO, env=env)
    try:
        t_end = time.monotonic() + 30.0
        while not link.is_symlink() and time.monotonic() < t_end:
            time.sleep(0.05)
        bus = open_bus("slcan", str(link), 1_000_000, sleep_after_open=0)
        cfg = BridgeConfig(rate_hz=args.rate_hz, feedback_timeout_cycles=args.timeout_cycles)
        ages_ms = []
        try:
            with CanBridge(bus, arm, cfg) as bridge:
                bridge.enable(timeout_s=3.0)
                t0 = time.monotonic()
                while time.monotonic() - t0 < args.duration_s and bridge.state is BridgeState.ENABLED:
                    t = time.monotonic() - t0
                    target = arm.mid_rad + 0.3 * arm.half_range_rad * np.sin(2 * np.pi * 0.5 * t + np.arange(7))
                    bridge.command(target)
                    ages_ms.append(1e3 * (time.monotonic() - bridge.measured().stamp_s.min()))
                    time.sleep(0.01)
                state, fault, stats = bridge.state.name, bridge.last_fault, bridge.stats
                if bridge.state is BridgeState.ENABLED:
                    bridge.disable()
        finally:
            bus.shutdown()
    finally:
        sim.terminate()
        sim.wait(10)
        if link.is_symlink():
            link.unlink()
        link.parent.rmdir()
    a = np.array(ages_ms)
    print(f"slcan link, {args.rate_hz:g} Hz, {args.duration_s:g} s, stale limit {args.timeout_cycles} cycles: "
          f"state {state}{' (' + fault + ')' if fault else ''}")
    print(f"  oldest joint feedback age: p50 {np.percentile(a, 50):.2f} ms, p99 {np.percentile(a, 99):.2f} ms, "
          f"max {a.max():.2f} ms (limit {1e3 * args.timeout_cycles / args.rate_hz:.1f} ms)")
    print(f"  loop: {stats['cycles']} cycles, longest period {1e3 * stats['max_period_s']:.2f} ms, "
          f"late cycles {stats.get('late_cycles', 0)}, feedback frames {stats['feedback_received']}")
    return 0 if state == "ENABLED" else 1


if __name__ == "__main__":
    sys.exit(main())
