"""Supervision reflexes: does each fault get detected, and how long from the fault to FAULT; and a nominal soak.

    .venv/bin/python benchmarks/bench_supervision.py [--trials 50] [--json out.json]
    .venv/bin/python benchmarks/bench_supervision.py --soak-s 600 --trials 0       # the 10-minute soak only

Everything runs as the node runs it: the simulated controller in-process on a virtual bus, the bridge at 200 Hz,
Python's GIL switch interval at the node's 0.5 ms. Timing limits: --timing node (the node's defaults:
feedback_timeout_cycles 10, watchdog 100 ms, loop supervision at the watchdog) or --timing relaxed (the test
suite's: 40 cycles, 500 ms, 100 periods), for a machine too loaded to stream at 200 Hz in Python; the reflex a
fault trial is about always runs at its default (the data age trial at the node's 10 cycles, the loop trial at
the node's watchdog). Each trial enables, brings the arm into the state the fault
needs (moving at half speed for a blocked joint), injects the fault through the simulator's fault injection
(or the bus), and takes the time from the injection (for the growing delay: from the moment the delay passes
the data age limit) to the bridge's FAULT / ESTOP stamp (CanBridge.last_fault_time_s). A trial counts as
detected only when the fault names the expected reflex; anything else is counted and shown. Then clear_fault(),
the injection is removed, and the next trial starts from the measured state.

Refusals (the reflexes that refuse a request instead of faulting a stream: watchdog echo, a glitch right after
ENABLE, set_zero while a joint moves, an E-STOP the bus will not take) run as many trials each: the time from the
request to its refusal (the exception, with the reflex's text; set_zero waits its timeout_s for a standstill that
does not come, 0.5 s here), and for the E-STOP that the bridge is in ESTOP when estop() raises.

The soak streams nominal motion (random targets, reversals at speed, the paper's eq. 54 path) for --soak-s
seconds and counts every fault, with its text: nominal tracking must give none. It also reports the largest
following error against the expected servo, the largest data age, the longest loop period and late cycles.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import threading
import time
import uuid
from collections import Counter
from pathlib import Path

import can
import numpy as np
from can.interfaces.virtual import VirtualBus

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from armangle_ik_ros.can_bridge import (
    BridgeConfig,
    BridgeError,
    BridgeState,
    CanBridge,
    EstopSendError,
    SupervisionConfig,
    open_bus,
)
from armangle_ik_ros.can_bridge.protocol import ESTOP_ID, FB_POSITION_MAX_MDEG, CommandCode
from armangle_ik_ros.kinematics.arm import ArmModel
from armangle_ik_ros.mrj_sim import MrjSimulator

DEG = math.pi / 180.0
#: The node's default CAN parameters (node/parameters.py) where they differ from BridgeConfig's.
NODE_CFG = BridgeConfig(feedback_timeout_cycles=10)
#: The test suite's timing limits (test_can_bridge.FUNCTIONAL_CFG, test_can_supervision.CFG).
RELAXED_CFG = BridgeConfig(feedback_timeout_cycles=40, watchdog_ms=500,
                           supervision=SupervisionConfig(loop_stall_periods=100))


class BlockingRecvBus(VirtualBus):
    """recv() blocks while `block` is set: a driver stuck in the kernel (loop supervision)."""

    def __init__(self, channel):
        super().__init__(channel=channel)
        self.block = threading.Event()

    def _recv_internal(self, timeout):
        while self.block.is_set():
            time.sleep(0.001)
        return super()._recv_internal(timeout)


class FailingSendBus(VirtualBus):
    """send() raises while `fail_send` is set: a full transmit buffer or bus-off (E-STOP send)."""

    def __init__(self, channel):
        super().__init__(channel=channel)
        self.fail_send = False

    def send(self, msg, timeout=None):
        if self.fail_send:
            raise can.CanOperationError("simulated: transmit buffer full / bus-off")
        super().send(msg, timeout)


class Rig:
    def __init__(self, arm, cfg, sim_kwargs=None, blocking=False, bus_cls=None, injector=True):
        self.channel = f"bench-sup-{uuid.uuid4().hex}"
        self.buses = [open_bus("virtual", self.channel)]
        self.sim = MrjSimulator(self.buses[0], arm, **(sim_kwargs or {})).start()
        bus_cls = bus_cls or (BlockingRecvBus if blocking else None)
        bus = bus_cls(self.channel) if bus_cls else open_bus("virtual", self.channel)
        self.buses.append(bus)
        # A virtual bus queues every frame for every other bus on the channel: one nobody reads grows without
        # bound (a 10-minute soak: ~1.7 million frames, and the garbage collector's pauses grew with them into
        # 100-800 ms stream stalls). Only the fault trials that send frames of their own get one.
        self.injector = open_bus("virtual", self.channel) if injector else None
        if injector:
            self.buses.append(self.injector)
        self.bridge = CanBridge(bus, arm, cfg).start()

    def close(self):
        self.bridge.close()
        self.sim.stop()
        for b in self.buses:
            b.shutdown()


def _wait(pred, timeout_s):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


def _enable(rig, timeout_s=3.0):
    b = rig.bridge
    t_end = time.monotonic() + timeout_s
    while True:
        try:
            if b.state is not BridgeState.DISABLED:
                b.clear_fault(timeout_s=1.0)
            b.enable(timeout_s=1.0)
            return
        except Exception:
            if time.monotonic() > t_end:
                raise
            time.sleep(0.05)


# Faults: each a name, the reflex it must trip, and an inject(rig, trial) that returns the fault's time ---------
def _inject_stuck(rig, k):
    """Joint 3 cruising at half its speed, then blocked."""
    b, sim = rig.bridge, rig.sim
    q = b.measured().position_rad.copy()
    q[2] = (-60 if q[2] > 0 else 60) * DEG
    b.command(q)
    _wait(lambda: b.reference() is not None and abs(b.reference().reference.velocity_rad_s[2])
          >= 0.5 * b.limits.velocity_rad_s[2], 2.0)
    t = time.monotonic()
    sim.stick_joint(3)
    return t


def _after(settle_s, act):
    """An injection: settle_s at rest, then act(rig); its time is the fault's."""
    def inject(rig, k):
        time.sleep(settle_s)
        t = time.monotonic()
        act(rig)
        return t
    return inject


DELAY_RATE_S_PER_S = 0.2


def _inject_growing_delay(rig, k):
    """Latency grows by 0.2 s per second; the fault is the moment it passes the data age limit."""
    t = _after(0.05, lambda r: r.sim.grow_delay(DELAY_RATE_S_PER_S))(rig, k)
    limit_s = rig.bridge.config.feedback_timeout_cycles * rig.bridge.period_s
    return t + limit_s / DELAY_RATE_S_PER_S


def _remote_estop(rig):
    rig.injector.send(can.Message(arbitration_id=ESTOP_ID, is_remote_frame=True, dlc=0, is_extended_id=False))


def _undo_blocked_recv(rig):
    rig.bridge.bus.block.clear()


def _data_age_cfg(cfg):
    return dataclasses.replace(cfg, feedback_timeout_cycles=NODE_CFG.feedback_timeout_cycles)


def _loop_cfg(cfg):
    return dataclasses.replace(cfg, supervision=dataclasses.replace(cfg.supervision, loop_stall_periods=None),
                               watchdog_ms=NODE_CFG.watchdog_ms)


FAULTS = [
    # name, reflex prefix, inject, rig options (cfg: the trial's config from the timing one), undo
    ("blocked joint (moving at v_max/2)", "following error", _inject_stuck, {}, None),
    ("+30 deg glitch, one sample", "jump plausibility",
     _after(0.05, lambda r: r.sim.mutate_feedback(2, position_offset_rad=30 * DEG, count=1)), {}, None),
    ("position at the int24 extreme", "position plausibility",
     _after(0.05, lambda r: r.sim.mutate_feedback(5, position_mdeg=FB_POSITION_MAX_MDEG, count=1)), {}, None),
    ("velocity 3000 deg/s, one sample", "velocity plausibility",
     _after(0.05, lambda r: r.sim.mutate_feedback(4, velocity_deg_s=3000.0, count=1)), {}, None),
    ("velocity +0.5 rad/s, steady", "velocity plausibility",
     _after(0.1, lambda r: r.sim.mutate_feedback(4, velocity_offset_rad_s=0.5)), {}, None),
    ("latency growing 0.2 s/s", "data age", _inject_growing_delay, {"cfg": _data_age_cfg}, None),
    ("second device on joint 6", "duplicate joint", _after(0.05, lambda r: r.sim.duplicate_joint(6)), {}, None),
    ("second host streaming joint 2", "second host", _after(0.05, lambda r: r.sim.second_host(joint=2)), {}, None),
    ("sequence echo +77", "sequence echo",
     _after(0.05, lambda r: r.sim.mutate_feedback(6, seq_offset=77, count=1)), {}, None),
    ("stream loop blocked in recv", "loop supervision", _after(0.05, lambda r: r.bridge.bus.block.set()),
     {"blocking": True, "cfg": _loop_cfg}, _undo_blocked_recv),
    ("remote frame on the E-STOP ID", "E-STOP frame from another node", _after(0.05, _remote_estop), {}, None),
]


def run_faults(arm, trials: int, cfg: BridgeConfig, only: str | None = None) -> list[dict]:
    out = []
    for name, reflex, inject, rig_kwargs, undo in FAULTS:
        if only and only not in name:
            continue
        trial_cfg = rig_kwargs.get("cfg", lambda c: c)(cfg)
        rig = Rig(arm, trial_cfg, blocking=rig_kwargs.get("blocking", False))
        times_ms, other, delay_ms = [], Counter(), []
        try:
            _wait(lambda rig=rig: np.all(np.isfinite(rig.bridge.measured().position_rad)), 2.0)
            for k in range(trials):
                try:
                    _enable(rig)
                except Exception as exc:  # noqa: BLE001 - count it and go on
                    other[f"enable failed: {exc}"] += 1
                    continue
                t_fault = inject(rig, k)
                faulted = _wait(lambda rig=rig: rig.bridge.state in (BridgeState.FAULT, BridgeState.ESTOP), 5.0)
                why = rig.bridge.last_fault or ""
                t_trip = rig.bridge.last_fault_time_s
                if undo is not None:
                    undo(rig)
                rig.sim.clear_injections()
                if faulted and why.startswith(reflex) and t_trip is not None:
                    times_ms.append(1000.0 * (t_trip - t_fault))
                    if inject is _inject_growing_delay:      # the injected delay when the bridge faulted
                        limit_s = trial_cfg.feedback_timeout_cycles * rig.bridge.period_s
                        delay_ms.append(1000.0 * (limit_s + DELAY_RATE_S_PER_S * (t_trip - t_fault)))
                else:
                    other[(why or "no fault within 5 s")[:90]] += 1
                if name.startswith("second host"):
                    time.sleep(rig.bridge.config.supervision.second_host_quiet_s + 0.05)
                if inject is _inject_growing_delay:
                    # Frames still in flight at the removed delay arrive after the next ENABLE with an old
                    # sequence echo (the bridge rightly faults on them): let them land first.
                    time.sleep(0.5)
        finally:
            rig.close()
        t = np.array(times_ms)
        row = {"fault": name, "reflex": reflex, "trials": trials, "detected": len(times_ms),
               "p50_ms": round(float(np.percentile(t, 50)), 1) if t.size else None,
               "p99_ms": round(float(np.percentile(t, 99)), 1) if t.size else None,
               "max_ms": round(float(t.max()), 1) if t.size else None, "other": dict(other)}
        if delay_ms:
            row["injected_delay_at_fault_ms"] = {"p50": round(float(np.percentile(delay_ms, 50)), 1),
                                                 "min": round(float(np.min(delay_ms)), 1),
                                                 "max": round(float(np.max(delay_ms)), 1)}
        out.append(row)
        print(f"{name:36s} {reflex:32s} {row['detected']:3d}/{trials:<3d} p50 {row['p50_ms']} ms  "
              f"p99 {row['p99_ms']} ms  max {row['max_ms']} ms" + (f"  other: {dict(other)}" if other else ""),
              flush=True)
    return out


# Refusals: a request the driver must refuse (or, for the E-STOP, report) -------------------------------------
def _refuse_watchdog_echo(rig):
    rig.sim.clamp_watchdog(3, 50)                 # joint 3 applies 50 ms whatever it is sent
    return lambda: rig.bridge.enable(timeout_s=1.0)


def _refuse_glitch_after_enable(rig):
    rig.sim.mutate_feedback(2, position_offset_rad=30 * DEG, count=1, after_ack=CommandCode.ENABLE)
    return lambda: rig.bridge.enable(timeout_s=1.0)


def _refuse_zero_while_moving(rig):
    rig.sim.drift_joint(6, 0.01)                  # 10 mrad/s, above standstill_rad_s
    time.sleep(0.25)
    return lambda: rig.bridge.set_zero(timeout_s=0.5)


def _estop_unsendable(rig):
    _enable(rig)

    def request():
        rig.bridge.bus.fail_send = True
        rig.bridge.estop()
    return request


def _estop_sendable_again(rig):
    rig.bridge.bus.fail_send = False


REFUSALS = [
    # name, what the refusal starts with / contains, exception, arm the fault (returns the request), rig options,
    # undo
    ("watchdog echo clamped to 50 ms", "watchdog echo", BridgeError, _refuse_watchdog_echo, {}, None),
    ("+30 deg glitch after ENABLE", "ENABLE refused: standstill", BridgeError, _refuse_glitch_after_enable, {},
     None),
    ("set_zero, joint 6 at 10 mrad/s", "set_zero refused: standstill", BridgeError, _refuse_zero_while_moving, {},
     None),
    ("E-STOP the bus will not take", "E-STOP send", EstopSendError, _estop_unsendable, {"bus_cls": FailingSendBus},
     _estop_sendable_again),
]


def run_refusals(arm, trials: int, cfg: BridgeConfig, only: str | None = None) -> list[dict]:
    """Each refusal `trials` times: the time from the request to its refusal (the exception), and that it came
    with the right reflex's text (and, for the E-STOP, that the bridge is in ESTOP)."""
    out = []
    for name, reflex, exc_type, arm_fault, rig_kwargs, undo in REFUSALS:
        if only and only not in name:
            continue
        rig = Rig(arm, cfg, bus_cls=rig_kwargs.get("bus_cls"))
        times_ms, other = [], Counter()
        try:
            _wait(lambda rig=rig: np.all(np.isfinite(rig.bridge.measured().position_rad)), 2.0)
            for _ in range(trials):
                b = rig.bridge
                try:
                    if b.state is not BridgeState.DISABLED:
                        b.clear_fault(timeout_s=1.0)
                    if b.state is not BridgeState.DISABLED:
                        b.disable()
                    request = arm_fault(rig)
                except Exception as exc:  # noqa: BLE001 - count it and go on
                    other[f"setup failed: {exc}"[:90]] += 1
                    rig.sim.clear_injections()
                    continue
                t0 = time.monotonic()
                try:
                    request()
                    why = None
                except exc_type as exc:
                    why = str(exc)
                except Exception as exc:  # noqa: BLE001 - the wrong refusal: counted
                    why = f"{type(exc).__name__}: {exc}"
                dt_ms = 1000.0 * (time.monotonic() - t0)
                if undo is not None:
                    undo(rig)
                rig.sim.clear_injections()
                ok = why is not None and reflex in why and (exc_type is not EstopSendError
                                                              or b.state is BridgeState.ESTOP)
                if ok:
                    times_ms.append(dt_ms)
                else:
                    other[(why or "not refused")[:90]] += 1
                time.sleep(0.15)                  # the idle feedback shows the undone injection
        finally:
            rig.close()
        t = np.array(times_ms)
        row = {"fault": name, "reflex": reflex, "trials": trials, "refused": len(times_ms),
               "p50_ms": round(float(np.percentile(t, 50)), 1) if t.size else None,
               "p99_ms": round(float(np.percentile(t, 99)), 1) if t.size else None,
               "max_ms": round(float(t.max()), 1) if t.size else None, "other": dict(other)}
        out.append(row)
        print(f"{name:36s} {reflex:32s} {row['refused']:3d}/{trials:<3d} p50 {row['p50_ms']} ms  "
              f"p99 {row['p99_ms']} ms  max {row['max_ms']} ms (request to refusal)"
              + (f"  other: {dict(other)}" if other else ""), flush=True)
    return out


def soak(arm, duration_s: float, cfg: BridgeConfig) -> dict:
    """Nominal motion for duration_s: moves (random targets, reversals at speed) and the eq. 54 path."""
    from armangle_ik_ros.kinematics import solve_path
    from armangle_ik_ros.motion import time_path
    from armangle_ik_ros.paper_targets import eq54_circle

    rig = Rig(arm, cfg, injector=False)
    b = rig.bridge
    faults, refused = Counter(), Counter()
    max_err = np.zeros(7)
    max_age = 0
    n_moves = n_paths = enable_retries = 0
    rng = np.random.default_rng(0)
    try:
        _wait(lambda: np.all(np.isfinite(b.measured().position_rad)), 2.0)
        _enable(rig)
        q = b.measured().position_rad.copy()
        res = solve_path(arm, eq54_circle(1000)[:400], q_start_rad=q, dt_s=0.01)
        path = time_path(res.q_rad, b.planning_limits, b.period_s, time_s=np.arange(len(res.q_rad)) * 0.01,
                         lower_rad=arm.lower_rad, upper_rad=arm.upper_rad)
        t_end = time.monotonic() + duration_s
        while time.monotonic() < t_end:
            try:
                if b.state is BridgeState.DISABLED:        # a re-enable after a fault that did not take
                    enable_retries += 1
                    _enable(rig)
                elif b.state is not BridgeState.ENABLED:
                    faults[(b.last_fault or b.state.name)[:120]] += 1
                    max_err = np.maximum(max_err, b.supervisor.following_errors_rad())
                    max_age = max(max_age, b.supervisor.max_data_age_cycles)
                    _enable(rig)
                kind = rng.integers(0, 4)
                if kind == 0:
                    pid = b.follow(path)
                    b.wait_motion_done(pid, timeout_s=30.0)
                    n_paths += 1
                elif kind == 1:                          # a reversal at speed
                    a = rng.uniform(arm.lower_rad, arm.upper_rad) * 0.6
                    b.command(a)
                    time.sleep(rng.uniform(0.2, 0.6))
                    b.command(-a)
                    n_moves += 2
                else:
                    b.command(rng.uniform(arm.lower_rad, arm.upper_rad) * 0.8)
                    n_moves += 1
                b.wait_motion_done(timeout_s=30.0)
                time.sleep(rng.uniform(0.0, 0.3))
            except Exception as exc:  # noqa: BLE001 - a refused command after a fault: counted above
                if b.state is BridgeState.ENABLED:
                    # Refused while still ENABLED (loop supervision: the loop is not alive, the monitor's FAULT
                    # is on its way): one event, counted once, not once per retry.
                    refused[f"{exc}"[:120]] += 1
                    _wait(lambda: b.state is not BridgeState.ENABLED or b.loop_alive(), 2.0)
        if b.state not in (BridgeState.ENABLED, BridgeState.DISABLED):
            faults[(b.last_fault or b.state.name)[:120]] += 1
        max_err = np.maximum(max_err, b.supervisor.following_errors_rad())
        max_age = max(max_age, b.supervisor.max_data_age_cycles)
        stats = b.stats
    finally:
        rig.close()
    return {"duration_s": duration_s, "moves": n_moves, "paths": n_paths, "cycles": stats.get("cycles", 0),
            "faults": sum(faults.values()), "fault_texts": dict(faults), "enable_retries": enable_retries,
            "refused_while_enabled": dict(refused),
            "max_following_error_deg": np.round(np.degrees(max_err), 4).tolist(),
            "max_data_age_cycles": int(max_age), "max_loop_period_ms": round(1000 * stats["max_period_s"], 1),
            "late_cycles": stats.get("late_cycles", 0)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--trials", type=int, default=50, help="trials per fault and per refusal (0: none)")
    p.add_argument("--soak-s", type=float, default=0.0, help="nominal soak duration (600 for the 10-minute soak)")
    p.add_argument("--arm", default="iiwa14")
    p.add_argument("--timing", choices=("node", "relaxed"), default="node",
                   help="timing limits of the runs (see the module docstring)")
    p.add_argument("--only", help="run only the faults and refusals whose name contains this")
    p.add_argument("--json", help="write the results here")
    args = p.parse_args(argv)
    sys.setswitchinterval(0.0005)                         # as the node (ik_node.GIL_SWITCH_INTERVAL_S)
    arm = ArmModel.preset(args.arm)
    cfg = NODE_CFG if args.timing == "node" else RELAXED_CFG
    result = {"date": time.strftime("%Y-%m-%d"), "arm": args.arm, "rate_hz": cfg.rate_hz, "timing": args.timing,
              "feedback_timeout_cycles": cfg.feedback_timeout_cycles, "watchdog_ms": cfg.watchdog_ms}
    print(f"timing {args.timing}: feedback_timeout_cycles {cfg.feedback_timeout_cycles}, watchdog {cfg.watchdog_ms} ms,"
          f" loop_stall_periods {cfg.supervision.loop_stall_periods or 'default (the watchdog)'}", flush=True)
    if args.trials > 0:
        result["faults"] = run_faults(arm, args.trials, cfg, args.only)
        result["refusals"] = run_refusals(arm, args.trials, cfg, args.only)
    if args.soak_s > 0:
        s = soak(arm, args.soak_s, cfg)
        result["soak"] = s
        print(f"soak {s['duration_s']:.0f} s at {cfg.rate_hz:.0f} Hz: {s['moves']} moves, {s['paths']} paths, "
              f"{s['cycles']} cycles, {s['faults']} faults {s['fault_texts'] or ''}; largest following error "
              f"{max(s['max_following_error_deg']):.3f} deg {s['max_following_error_deg']}, data age "
              f"{s['max_data_age_cycles']} cycles, loop period max {s['max_loop_period_ms']} ms, "
              f"{s['late_cycles']} late cycles; refused while ENABLED {s['refused_while_enabled'] or 0}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
