"""armangle-ik-mrj-sim: run the simulated MRJ-style controller on a CAN bus.

On a real back end (socketcan/vcan, pcan, slcan) another process can talk to it. python-can's
``virtual`` interface only connects buses inside one process, so with ``virtual`` use ``--demo``:
it runs a CanBridge next to the simulator, enables, moves, prints and disables.

Without SocketCAN, ``--slcan-link PATH`` serves the simulator through a pseudo-terminal that speaks the
LAWICEL (slcan) protocol, like a USB-serial CAN adapter; PATH becomes a symlink to it. Another process
(the node, with ``can.interface: slcan``, ``can.channel: PATH``, ``simulator.enabled: false``) then talks
to the simulator through python-can's ``slcan`` interface.
"""
from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import time

import numpy as np


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="armangle-ik-mrj-sim", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arm", default="iiwa14", help="arm preset or YAML path (limits, velocity limits)")
    p.add_argument("--interface", default="virtual", help="python-can interface (virtual, socketcan, pcan, slcan)")
    p.add_argument("--channel", default="mrj0")
    p.add_argument("--bitrate", type=int, default=1_000_000)
    p.add_argument("--watchdog-ms", type=int, default=100)
    p.add_argument("--initial-deg", type=float, nargs=7, metavar="Q", help="initial joint angles, degrees")
    p.add_argument("--duration-s", type=float, default=0.0, help="stop after this long (0: until Ctrl-C)")
    p.add_argument("--status-hz", type=float, default=1.0, help="status print rate (0: quiet)")
    p.add_argument("--demo", action="store_true", help="also run a CanBridge in-process and move the arm")
    p.add_argument("--slcan-link", metavar="PATH", default=None,
                   help="serve the simulator as a LAWICEL (slcan) adapter on a pseudo-terminal; PATH becomes "
                        "a symlink to it (the simulator itself then sits on a private virtual bus)")
    p.add_argument("--rate-hz", type=float, default=200.0, help="--demo stream rate")
    p.add_argument("--feedback-timeout-cycles", type=int, default=3, help="--demo bridge staleness limit")
    p.add_argument("--loop-stall-periods", type=int, default=None,
                   help="--demo bridge loop supervision limit (default: the joint watchdog)")
    return p


def _demo(bus_args: dict, arm, rate_hz: float, timeout_cycles: int, loop_stall_periods: int | None = None) -> int:
    from ..can_bridge import BridgeConfig, CanBridge, SupervisionConfig, open_bus

    bus = open_bus(**bus_args)
    cfg = BridgeConfig(rate_hz=rate_hz, feedback_timeout_cycles=timeout_cycles,
                       supervision=SupervisionConfig(loop_stall_periods=loop_stall_periods))
    try:
        with CanBridge(bus, arm, cfg) as bridge:
            bridge.enable(timeout_s=2.0)
            rng = np.random.default_rng(1)
            for k in range(3):
                target = arm.mid_rad + rng.uniform(-0.3, 0.3, 7) * arm.half_range_rad
                bridge.command(target)
                t0 = time.monotonic()
                while time.monotonic() - t0 < 5.0:
                    err_deg = np.rad2deg(np.abs(bridge.measured().position_rad - target))
                    if np.all(err_deg < 0.01) or bridge.state.name != "ENABLED":
                        break
                    time.sleep(0.01)
                print(f"move {k + 1}: state {bridge.state.name}, max error {err_deg.max():.4f} deg after "
                      f"{time.monotonic() - t0:.2f} s")
                if bridge.state.name != "ENABLED":
                    print(f"fault: {bridge.last_fault}", file=sys.stderr)
                    return 1
            bridge.disable()
            print(f"disabled; stats {bridge.stats}")
    finally:
        bus.shutdown()
    return 0


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ..can_bridge import open_bus
    from ..kinematics.arm import ArmModel
    from .simulator import MrjSimulator

    arm = ArmModel.preset(args.arm)
    initial = None if args.initial_deg is None else np.deg2rad(args.initial_deg)
    bus_args = dict(interface=args.interface, channel=args.channel, bitrate=args.bitrate)
    gateway = None
    if args.slcan_link is not None:
        if args.demo:
            print("--slcan-link and --demo exclude each other", file=sys.stderr)
            return 2
        # The simulator and the gateway meet on a virtual bus of this process only.
        bus_args = dict(interface="virtual", channel=f"mrj-slcan-{os.getpid()}", bitrate=args.bitrate)
        from .slcan_link import SlcanPtyGateway

        gateway = SlcanPtyGateway(open_bus(**bus_args), args.slcan_link).start()
        print(f"[mrj-sim] slcan adapter on {gateway.device}, linked at {gateway.channel}", flush=True)
    elif args.interface == "virtual" and not args.demo:
        print("note: the 'virtual' interface reaches only this process; use --demo or a real interface",
              file=sys.stderr)
    bus = open_bus(**bus_args)
    sim = MrjSimulator(bus, arm, initial, watchdog_ms=args.watchdog_ms)
    sim.start()
    # SIGTERM shuts down like Ctrl-C (unlinks the pty link); SIGINT is set too, since a process started
    # in the background by a shell inherits it ignored.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, _raise_interrupt)
    try:
        if args.demo:
            return _demo(bus_args, arm, args.rate_hz, args.feedback_timeout_cycles, args.loop_stall_periods)
        t0 = time.monotonic()
        next_print = t0
        while args.duration_s <= 0 or time.monotonic() - t0 < args.duration_s:
            time.sleep(0.05)
            if args.status_hz > 0 and time.monotonic() >= next_print:
                next_print += 1.0 / args.status_hz
                q = ", ".join(f"{math.degrees(x):8.3f}" for x in sim.position_rad())
                modes = "".join(m.name[0] for m in sim.modes())
                print(f"[mrj-sim] q_deg=[{q}] modes={modes} frames_rx={sim.stats['frames_received']}", flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        sim.stop()
        if gateway is not None:
            gateway.close()
            gateway.bus.shutdown()
        bus.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
