"""Path benchmark: solve_path's global search against the greedy solve_path it replaced, in one run.

    .venv/bin/python benchmarks/bench_paths.py [--rounds 3] [--json out.json] [--backend auto]

Cases (1000 points, 0.01 s apart, the arms' own velocity limits):
  eq54   the paper's Sec. 7.2 circle on iiwa14            (target: global <= 2x greedy)
  eq55   the paper's Sec. 7.3 circle on humanoid_sec7_3   (target: global <= 5 s on one core)
  helix  issue 9's helix on iiwa14 (two turns, tool rotating 345 deg)
  t2=0   iiwa14 moving t1, t3 about the home posture with t2 exactly 0 at every point (every point singular)
Each solver runs --rounds times, round-robin, and is reported from its fastest round (the same rule for
both, against load bursts on a shared machine). The process is pinned to one core and numba to one
thread. Every motion is checked with forward kinematics, the limits and the windows before it counts.
The greedy baseline is the solve_path of commit 51a1f36, kept here verbatim in algorithm: the first point
by the objective, then each point solved in its velocity window from the previous one (no look-ahead),
configurations tried in the order of their objective at the first point.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time
from pathlib import Path

# Before numba and numpy start: one thread each ("one core"), and DDS (never used here) on loopback.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
for _var in ("NUMBA_NUM_THREADS", "OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armangle_ik_ros.kinematics import (  # noqa: E402
    ALL_CONFIGS,
    ArmModel,
    forward_kinematics,
    pose_error,
    solve,
    solve_path,
)
from armangle_ik_ros.paper_targets import eq54_circle, eq55_circle  # noqa: E402

DT_S = 0.01
TARGETS = {"eq54_ratio_max": 2.0, "eq55_global_s_max": 5.0}


def _rx(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def helix(n=1000):
    """Issue 9's helix: two turns, r = 0.1 m, rise 0.25 m, centre (0.5, 0, 0.35), tool R = Rx(pi) Rz(345 deg
    min(k/300, 1)), built as test_paths.py builds it (Rx(pi) with sin(pi) = 1.2e-16: the greedy baseline
    stops at point 523 on it, yet carries the helix if Rx(pi) is written exactly; it is that fragile)."""
    Ts = np.tile(np.eye(4), (n, 1, 1))
    for k in range(n):
        t = k / (n - 1)
        a = 4.0 * math.pi * t
        Ts[k, :3, 3] = (0.5 + 0.1 * math.cos(a), 0.1 * math.sin(a), 0.35 + 0.25 * t)
        Ts[k, :3, :3] = _rx(math.pi) @ _rz(math.radians(345.0) * min(k / 300.0, 1.0))
    return Ts


def held_t2_zero(n=1000):
    """Joints of a move about iiwa14's home posture with t2 exactly 0 throughout (t1 0 -> 0.5, t3 0 -> -0.3 rad)."""
    t = np.linspace(0.0, 1.0, n)[:, None]
    qa = np.array([0.0, 0.0, 0.0, 1.2, 0.2, 0.5, 0.0])
    qb = np.array([0.5, 0.0, -0.3, 1.2, 0.2, 0.5, 0.0])
    return qa + t * (qb - qa)


def greedy_solve_path(arm, Ts, dt_s=DT_S):
    """The greedy solve_path of commit 51a1f36 (no q_start): returns (ok, q (M, 7), failed index)."""
    dt = np.full(len(Ts), dt_s)
    v_max = arm.velocity_limit_rad_s
    first = solve(arm, Ts[0])
    ranked = []
    for cfg in ALL_CONFIGS:
        cfg = tuple(int(c) for c in cfg)
        if cfg in first.domains and first.domains[cfg].empty:
            continue
        r = solve(arm, Ts[0], config=cfg)
        if r.ok:
            ranked.append((r.objective, cfg))
    best = (False, np.zeros((0, 7)), 0)
    for _, cfg in sorted(ranked):
        q_prev, qs = None, []
        for k in range(len(Ts)):
            lo = hi = None
            if q_prev is not None:
                lo, hi = q_prev - v_max * dt[k], q_prev + v_max * dt[k]
            res = solve(arm, Ts[k], q_prev=q_prev, config=cfg, lower_rad=lo, upper_rad=hi)
            if not res.ok:
                break
            q_prev = res.q
            qs.append(res.q)
        if len(qs) == len(Ts):
            return True, np.array(qs), None
        if len(qs) > best[2]:
            best = (False, np.array(qs).reshape(-1, 7), len(qs))
    return best


def verify(arm, Ts, q) -> str:
    """'' for a motion (FK <= 1e-9, limits, windows), else what is wrong."""
    if len(q) != len(Ts):
        return f"{len(q)} of {len(Ts)} points"
    pos, ang = pose_error(Ts, forward_kinematics(arm, q))
    if pos.max() > 1e-9 or ang.max() > 1e-9:
        return f"FK error {pos.max():.1e} m {ang.max():.1e} rad"
    if not arm.within_limits(q):
        return "outside the limits"
    if np.any(np.abs(np.diff(q, axis=0)) > arm.velocity_limit_rad_s * DT_S):
        return "a step beyond v_max dt"
    return ""


def run_benchmark(rounds=3, backend="auto"):
    iiwa, humanoid = ArmModel.preset("iiwa14"), ArmModel.preset("humanoid_sec7_3")
    cases = {"eq54": (iiwa, eq54_circle()), "eq55": (humanoid, eq55_circle()), "helix": (iiwa, helix()),
             "t2=0": (iiwa, forward_kinematics(iiwa, held_t2_zero()))}
    # Warm-up outside the clock (numba compile or cache load, first-call caches).
    for arm, Ts in cases.values():
        solve_path(arm, Ts[:3], dt_s=DT_S, backend=backend)
        greedy_solve_path(arm, Ts[:3])
    best = {}
    results = {}
    for _ in range(rounds):
        for name, (arm, Ts) in cases.items():
            for solver in ("greedy", "global"):
                t0, c0 = time.perf_counter(), time.process_time()
                if solver == "greedy":
                    ok, q, failed = greedy_solve_path(arm, Ts)
                    extra = {}
                else:
                    r = solve_path(arm, Ts, dt_s=DT_S, backend=backend)
                    ok, q, failed = r.ok, r.q_rad, r.failed_index
                    extra = {"config": r.config, "max_step_ratio": r.max_step_ratio, "backend": r.backend,
                             "resolution_rad": r.resolution_rad}
                s, cpu = time.perf_counter() - t0, time.process_time() - c0
                key = (name, solver)
                best[key] = min(best.get(key, math.inf), s)
                best[key + ("cpu",)] = min(best.get(key + ("cpu",), math.inf), cpu)
                results[key] = {"ok": bool(ok), "failed_index": failed, "check": verify(arm, Ts, q) if ok else "-",
                                **extra}
    out = {"machine": platform.processor() or platform.machine(), "python": platform.python_version(),
           "numpy": np.__version__, "rounds": rounds, "cases": {}}
    for name in cases:
        g, n = results[(name, "greedy")], results[(name, "global")]
        out["cases"][name] = {"greedy_s": best[(name, "greedy")], "global_s": best[(name, "global")],
                              "ratio": best[(name, "global")] / best[(name, "greedy")],
                              "greedy_cpu_s": best[(name, "greedy", "cpu")],
                              "global_cpu_s": best[(name, "global", "cpu")],
                              "cpu_ratio": best[(name, "global", "cpu")] / best[(name, "greedy", "cpu")],
                              "greedy": g, "global": n}
    c54, c55 = out["cases"]["eq54"], out["cases"]["eq55"]
    out["targets"] = {
        "eq54 global <= 2x greedy (wall)": c54["ratio"] <= TARGETS["eq54_ratio_max"],
        "eq54 global <= 2x greedy (CPU)": c54["cpu_ratio"] <= TARGETS["eq54_ratio_max"],
        "eq55 global <= 5 s (wall)": c55["global_s"] <= TARGETS["eq55_global_s_max"],
        "eq55 global <= 5 s (CPU)": c55["global_cpu_s"] <= TARGETS["eq55_global_s_max"]}
    return out


def format_report(rep) -> str:
    lines = [f"solve_path, 1000 points at {DT_S:g} s; fastest of {rep['rounds']} rounds (round-robin), one core;",
             "wall-clock seconds, CPU seconds of this process in brackets (the CPU figure is the one that a shared,",
             "loaded machine does not distort)", "",
             f"{'case':6s} {'greedy':>30s} {'global':>44s} {'global/greedy':>20s}"]
    for name, c in rep["cases"].items():
        g, n = c["greedy"], c["global"]
        gs = f"{c['greedy_s']:.3f} ({c['greedy_cpu_s']:.3f}) s " + (
            "ok" if g["ok"] else f"stops at {g['failed_index']}")
        ns = f"{c['global_s']:.3f} ({c['global_cpu_s']:.3f}) s " + (
            f"ok {n['config']} {100 * n['max_step_ratio']:.0f}%" if n["ok"] else f"stops at {n['failed_index']}")
        lines.append(f"{name:6s} {gs:>30s} {ns:>44s} {c['ratio']:>8.2f}x ({c['cpu_ratio']:.2f}x)")
        for who, r in (("greedy", g), ("global", n)):
            if r["ok"] and r["check"]:
                lines.append(f"       {who}: NOT A MOTION: {r['check']}")
    lines += [""] + [f"target {k}: {'met' if v else 'MISSED'}" for k, v in rep["targets"].items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--backend", default="auto", choices=("auto", "numba", "numpy"))
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
    rep = run_benchmark(args.rounds, args.backend)
    print(format_report(rep))
    if args.json:
        args.json.write_text(json.dumps(rep, indent=2, default=str))
    bad = any(r["ok"] and r["check"] for c in rep["cases"].values() for r in (c["greedy"], c["global"]))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
