"""The node in a process of its own for the FollowJointTrajectory tests, with the simulator's fault injection
on its standard input (the simulator is a peer on the node's virtual bus, so it lives in this process).

    python test/trajectory_node_host.py '{"auto_enable": true, ...}'
    stdin:  slow JOINT FACTOR | fault JOINT | recover | timing retime|reject | stall HOLD_MS EVERY_MS | quit
    stdout: READY, then OK/ERR per command

`timing` sets the worker's path_timing policy, as a node started with that (read-only) parameter has it: one
node serves both cases. `stall` makes the process busy, as a loaded machine does: a thread holds the GIL for
HOLD_MS every EVERY_MS (a C call made with the GIL held), so the CAN bridge's stream loop runs late;
`stall 0 0` (or `recover`) ends it.
"""
from __future__ import annotations

import ctypes
import json
import sys
import threading
import time
import traceback

from armangle_ik_ros.node.ik_node import RunningNode
from armangle_ik_ros.node.parameters import PATH_TIMINGS


class Stall:
    """A thread that holds the GIL for hold_ms every every_ms: libc usleep through ctypes.PyDLL, which keeps it."""

    def __init__(self) -> None:
        self._usleep = ctypes.PyDLL(None).usleep
        self._stop: threading.Event | None = None

    def set(self, hold_ms: float, every_ms: float) -> None:
        if self._stop is not None:
            self._stop.set()
            self._stop = None
        if hold_ms <= 0:
            return
        if not 0 < hold_ms < every_ms:
            raise ValueError("stall needs 0 < HOLD_MS < EVERY_MS")
        stop = self._stop = threading.Event()

        def run() -> None:
            while not stop.is_set():
                self._usleep(int(hold_ms * 1000))
                time.sleep((every_ms - hold_ms) / 1000.0)

        threading.Thread(target=run, name="stall", daemon=True).start()


def main() -> int:
    params = json.loads(sys.argv[1]) if len(sys.argv) > 1 else {}
    running = RunningNode(params)
    node, sim = running.node, running.node.simulator
    stall = Stall()
    print("READY", flush=True)
    try:
        for line in sys.stdin:
            words = line.split()
            if not words:
                continue
            try:
                if words[0] == "quit":
                    break
                if words[0] == "slow":
                    sim.slow_joint(int(words[1]), float(words[2]))
                elif words[0] == "stall":
                    stall.set(float(words[1]), float(words[2]))
                elif words[0] == "fault":
                    sim.inject_error(int(words[1]))
                elif words[0] == "timing":
                    if words[1] not in PATH_TIMINGS:
                        raise ValueError(f"timing must be one of {PATH_TIMINGS}")
                    node.worker.path_timing = words[1]
                elif words[0] == "recover":
                    stall.set(0, 0)
                    sim.clear_injections()
                    if node.bridge.state.name != "ENABLED":
                        node.worker.cancel()
                        node.bridge.clear_fault()
                        node.bridge.enable(timeout_s=5.0)
                else:
                    raise ValueError(f"unknown command {words[0]!r}")
                print(f"OK {node.bridge.state.name}", flush=True)
            except Exception:  # noqa: BLE001 - tell the test, keep serving
                print("ERR " + traceback.format_exc().replace("\n", " | "), flush=True)
    finally:
        stall.set(0, 0)
        running.stop()
    return 0


if __name__ == "__main__":
    sys.exit(main())
