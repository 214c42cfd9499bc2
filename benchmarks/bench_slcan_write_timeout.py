"""How often python-can's slcan send() reports a write timeout for a frame that went out, by send timeout and
by what else runs in the sending process.

    .venv/bin/python benchmarks/bench_slcan_write_timeout.py [--sends 200] [--timeouts-s ...] [--gc-objects N]

The simulator runs as `armangle-ik-mrj-sim --slcan-link` in another process and reads every byte at once, so
the pty never fills: every error counted here is pyserial's, not the link's. pyserial (serialposix
Serial.write) checks its timer after os.write() and select(), each of which hands the GIL back, so a thread
that waits for the GIL past the timeout gets "Write timeout" for data already written. Loads:

* `idle`: nothing else.
* `spin`: one CPU-bound Python thread, at Python's default 5 ms switch interval.
* `gc`: one thread running full garbage collections over --gc-objects objects (each holds the GIL, as the
  node's start-up collection did for ~60 ms while the bridge sent heartbeats: the CI failure of stop 19).

This is why BridgeConfig.send_timeout_s is 50 ms (below the 100 ms loop stall time), not 10. How often a load
hits the microseconds in which os.write() has released the GIL depends on the host: the counts vary by run.
"""
from __future__ import annotations

import argparse
import gc
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from armangle_ik_ros.can_bridge import BridgeConfig, open_bus  # noqa: E402


def count_send_errors(bus: can.BusABC, n_sends: int, timeout_s: float, load: str, gc_objects: int,
                      period_s: float = 0.005) -> tuple[int, float]:
    """Send n_sends frames at period_s under `load`; return (how many raised, longest GIL hold of the load, ms)."""
    stop = threading.Event()
    holds_ms = [0.0]

    def spin():
        x = 0
        while not stop.is_set():
            x += 1

    def collect():
        heap = [[i] for i in range(gc_objects)]   # tracked containers: every full collection walks them
        while not stop.is_set():
            t0 = time.perf_counter()
            gc.collect()
            holds_ms.append(1e3 * (time.perf_counter() - t0))
            time.sleep(0.02)
        del heap

    threads = []
    if load == "spin":
        threads.append(threading.Thread(target=spin, daemon=True))
    elif load == "gc":
        threads.append(threading.Thread(target=collect, daemon=True))
    switch_s = sys.getswitchinterval()
    sys.setswitchinterval(0.005)          # Python's default, whatever the caller set
    for t in threads:
        t.start()
    time.sleep(0.1)
    errors = 0
    msg = can.Message(arbitration_id=0x7F0, is_extended_id=False, data=bytes(8))   # no MRJ id: ignored there
    try:
        for _ in range(n_sends):
            try:
                bus.send(msg, timeout=timeout_s)
            except can.CanError:
                errors += 1
            time.sleep(period_s)
    finally:
        stop.set()
        for t in threads:
            t.join()
        sys.setswitchinterval(switch_s)
    return errors, max(holds_ms)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--sends", type=int, default=200)
    p.add_argument("--loads", nargs="+", default=["idle", "spin", "gc"], choices=["idle", "spin", "gc"])
    p.add_argument("--gc-objects", type=int, default=1_000_000)
    p.add_argument("--timeouts-s", type=float, nargs="+",
                   default=[0.01, 0.02, 0.05, BridgeConfig().send_timeout_s])
    args = p.parse_args(argv)
    link = Path(tempfile.mkdtemp(prefix="mrj-slcan-")) / "mrj0"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    sim = subprocess.Popen([sys.executable, "-m", "armangle_ik_ros.mrj_sim.cli", "--slcan-link", str(link),
                            "--status-hz", "0"], cwd=REPO, env=env, stdout=subprocess.DEVNULL)
    try:
        t_end = time.monotonic() + 30.0
        while not link.is_symlink() and time.monotonic() < t_end:
            time.sleep(0.05)
        bus = open_bus("slcan", str(link), 1_000_000, sleep_after_open=0)
        try:
            print(f"python-can slcan send() errors out of {args.sends} (the link is drained by the other process); "
                  f"bridge default send_timeout_s = {BridgeConfig().send_timeout_s}")
            print("load | " + " | ".join(f"{1e3 * t:g} ms" for t in args.timeouts_s) + " | longest GIL hold (gc)")
            for load in args.loads:
                row = [count_send_errors(bus, args.sends, t, load, args.gc_objects) for t in args.timeouts_s]
                hold = max(h for _, h in row)
                print(f"{load} | " + " | ".join(f"{e}" for e, _ in row) + (f" | {hold:.0f} ms" if load == "gc" else
                                                                           " |"), flush=True)
        finally:
            bus.shutdown()
    finally:
        sim.terminate()
        sim.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
