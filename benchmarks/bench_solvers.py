"""Side-by-side IK benchmark: ours (closed-form arm angle, single and batched, global search and the paper's
Algorithm 1) vs TRAC-IK, KDL NR_JL, EAIK at a fixed redundancy (the closed-form speed reference) and a
numpy DLS, in one run on the same targets. Every returned q is re-checked with OUR forward
kinematics and joint limits; the solvers' own `ok` claims are reported separately.

    .venv/bin/python benchmarks/bench_solvers.py [--n 1000] [--seed 0] [--json out.json]

Target sets: (a) iiwa14_reachable: FK of uniform random in-limit q (all reachable by construction);
(b) paper_sec7_4: eq. 57 sphere targets on arm paper_sec7_1 (some may be unreachable).
Peers that are not installed are reported as skipped (see benchmarks/README.md).
"""
from __future__ import annotations

import os

# Policy: nothing in this process may start DDS off loopback, even though no ROS is used here.
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import argparse
import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armangle_ik_ros.kinematics import ArmModel, forward_kinematics, pose_error
from armangle_ik_ros.paper_targets import eq57_sphere
from armangle_ik_ros.peers import PeerResult, PeerUnavailable, solve_dls, solve_eaik, solve_kdl, solve_tracik

TOLERANCES = (1e-5, 1e-9)  # the peers' own eps, and the paper's Table 10 threshold
REFERENCE = "tracik_1e-5"
CLOSED_FORM_REFERENCE = "eaik_q3_0"
# Issue 8: median single solve <= 25 us and >= 10x TRAC-IK (eps 1e-5); batch >= 150,000 poses/s (2 cores).
TARGETS = {"reachable_success_pct": 100.0, "single_speedup_vs_tracik": 10.0, "batch_poses_per_s": 150_000.0,
           "single_median_us": 25.0}
ALL_SOLVERS = ("ours_single", "ours_batch", "ours_single_interval", "ours_batch_interval", "eaik_q3_0",
               "tracik_1e-5", "tracik_1e-9", "kdl_nr_jl", "dls")


def _import_ours():
    try:
        from armangle_ik_ros.kinematics import solve, solve_batch
    except ImportError as exc:
        raise PeerUnavailable(f"our solver is not importable yet: {exc}") from exc
    return solve, solve_batch


def solve_ours_single(arm, Ts, search: str = "global") -> PeerResult:
    solve, _ = _import_ours()
    solve(arm, Ts[0], search=search)  # warm-up outside the clock (first-call caches); peers' setup is excluded
    n = len(Ts)
    q = np.full((n, 7), np.nan)
    ok = np.zeros(n, dtype=bool)
    per_call = np.empty(n)
    results = [None] * n
    clock = time.perf_counter
    t0 = clock()
    for i in range(n):
        t = clock()
        results[i] = solve(arm, Ts[i], search=search)
        per_call[i] = clock() - t
    seconds = clock() - t0
    for i, res in enumerate(results):
        ok[i] = bool(res.ok)
        if res.q is not None:
            q[i] = res.q
    q[~ok] = np.nan
    res = PeerResult(f"ours single-pose ({search})", q, ok, seconds)
    res.median_us = float(1e6 * np.median(per_call))
    return res


def solve_ours_batch(arm, Ts, search: str = "global") -> PeerResult:
    _, solve_batch = _import_ours()
    solve_batch(arm, Ts[:2], search=search)  # warm-up outside the clock
    t0 = time.perf_counter()
    Q, ok = solve_batch(arm, Ts, search=search)
    seconds = time.perf_counter() - t0
    q = np.array(Q, dtype=float)
    ok = np.asarray(ok, dtype=bool)
    q[~ok] = np.nan
    return PeerResult(f"ours batched ({search})", q, ok, seconds)


def time_breakdown(arm, Ts) -> dict:
    """Where a single solve's time goes: solve() as a whole against the compiled kernel called directly on
    the same poses (the difference is solve()'s own Python: validation, options, IKResult), and the
    kernel's work per pose (feasible arcs, objective and derivative evaluations of the global search)."""
    from armangle_ik_ros.kinematics import _fast, solve
    from armangle_ik_ros.kinematics.solver import _ALL_CONFIGS_I64, N_INFO, SolveOptions

    if not _fast.AVAILABLE:
        return {"skipped": "numba not installed"}
    opts = SolveOptions()
    lo, hi = arm.lower_rad.copy(), arm.upper_rad.copy()
    use = np.ones(8, dtype=bool)
    zero = np.zeros(7)
    q = np.empty(7)
    info = np.zeros(N_INFO)
    work = np.zeros((len(Ts), 3))
    wf, wi, wb = _fast.new_work()  # kept between calls, as solve() keeps one set per thread

    def kernel(T):
        info[:] = 0.0
        _fast.solve_configs_ws(T, arm.geometry_m, lo, hi, arm.mid_rad, arm.half_range_rad, zero, False,
                               _ALL_CONFIGS_I64, arm.d_m, arm.alpha_rad, opts.packed, use, q, info, wf, wi, wb)

    kernel(Ts[0])
    solve(arm, Ts[0])
    best = {}
    for name, fn in (("kernel", kernel), ("solve", lambda T: solve(arm, T))):
        times = np.empty(len(Ts))
        for i, T in enumerate(Ts):
            t = time.perf_counter()
            fn(T)
            times[i] = time.perf_counter() - t
            if name == "kernel":
                work[i] = info[[6, 8, 9]]
        best[name] = float(1e6 * np.median(times))
    # Python of solve() on a pose it rejects at once (invalid): its fixed cost without any kernel.
    bad = np.full((4, 4), np.nan)
    t = time.perf_counter()
    for _ in range(len(Ts)):
        solve(arm, bad)
    best["solve_rejecting_invalid"] = float(1e6 * (time.perf_counter() - t) / len(Ts))
    return {"median_us_solve": best["solve"], "median_us_kernel": best["kernel"],
            "python_overhead_us": best["solve"] - best["kernel"],
            "solve_invalid_pose_us": best["solve_rejecting_invalid"],
            "arcs_per_pose": float(work[:, 0].mean()), "objective_evals_per_pose": float(work[:, 1].mean()),
            "derivative_evals_per_pose": float(work[:, 2].mean())}


def make_solvers(tracik_timeout_s: float = 0.005, kdl_max_iter: int = 100) -> dict:
    return {
        "ours_single": solve_ours_single,
        "ours_batch": solve_ours_batch,
        "ours_single_interval": lambda arm, Ts: solve_ours_single(arm, Ts, search="interval"),
        "ours_batch_interval": lambda arm, Ts: solve_ours_batch(arm, Ts, search="interval"),
        "eaik_q3_0": lambda arm, Ts: solve_eaik(arm, Ts, q3_rad=0.0),
        "tracik_1e-5": lambda arm, Ts: solve_tracik(arm, Ts, eps=1e-5, timeout_s=tracik_timeout_s),
        "tracik_1e-9": lambda arm, Ts: solve_tracik(arm, Ts, eps=1e-9, timeout_s=tracik_timeout_s),
        "kdl_nr_jl": lambda arm, Ts: solve_kdl(arm, Ts, eps=1e-5, max_iter=kdl_max_iter),
        "dls": lambda arm, Ts: solve_dls(arm, Ts, damping_sq=0.1, max_iter=1000, eps=1e-9),
    }


def target_sets(n: int, seed: int) -> dict:
    iiwa = ArmModel.preset("iiwa14")
    rng = np.random.default_rng(seed)
    q = rng.uniform(iiwa.lower_rad, iiwa.upper_rad, size=(n, 7))
    return {
        "iiwa14_reachable": (iiwa, forward_kinematics(iiwa, q)),
        "paper_sec7_4": (ArmModel.preset("paper_sec7_1"), eq57_sphere(n, seed=seed)),
    }


def _percentiles(x: np.ndarray) -> dict | None:
    if x.size == 0:
        return None
    p50, p95, p99 = np.percentile(x, [50, 95, 99])
    return {"p50": float(p50), "p95": float(p95), "p99": float(p99), "max": float(x.max())}


# pytracik keeps joint limits as float32 and clamps to them, landing up to ~6e-8 rad outside the
# double limits; a 2e-7 rad allowance (the float32 spacing near pi) keeps that from counting as a miss.
DEFAULT_LIMIT_TOL_RAD = 2e-7


def success_masks(arm, Ts, res: PeerResult, limit_tol_rad: float = DEFAULT_LIMIT_TOL_RAD) -> dict:
    """Per-pose verdicts {tol: (N,) bool}: OUR FK error <= tol (m and rad) and within limits."""
    m = _verdict(arm, Ts, res, limit_tol_rad)
    return {tol: m["in_lim"] & (m["pos"] <= tol) & (m["ang"] <= tol) for tol in TOLERANCES}


def _verdict(arm, Ts, res, limit_tol_rad):
    n = len(Ts)
    finite = np.all(np.isfinite(res.q), axis=1)
    pos = np.full(n, np.inf)
    ang = np.full(n, np.inf)
    if finite.any():
        pos[finite], ang[finite] = pose_error(Ts[finite], forward_kinematics(arm, res.q[finite]))
    over = np.full(n, np.inf)
    over[finite] = np.maximum(arm.lower_rad - res.q[finite], res.q[finite] - arm.upper_rad).max(axis=1)
    return {"finite": finite, "pos": pos, "ang": ang, "over": over, "in_lim": finite & (over <= limit_tol_rad)}


def evaluate(arm, Ts, res: PeerResult, limit_tol_rad: float = DEFAULT_LIMIT_TOL_RAD) -> dict:
    """Our verdict on a solver's answers: FK error with our FK, limits, per-tolerance success."""
    n = len(Ts)
    m = _verdict(arm, Ts, res, limit_tol_rad)
    finite, pos, ang, in_lim = m["finite"], m["pos"], m["ang"], m["in_lim"]
    claimed = np.asarray(res.ok, dtype=bool) & finite
    out = {
        "name": res.name,
        "n": n,
        "claimed_ok_pct": float(100.0 * claimed.mean()),
        "limit_violations": int((claimed & ~in_lim).sum()),
        "max_limit_excess_rad": float(max(m["over"][claimed].max(), 0.0)) if claimed.any() else None,
        "seconds_total": res.seconds_total,
        "ms_per_pose": res.ms_per_pose,
        "median_us": getattr(res, "median_us", None),
        "poses_per_s": n / res.seconds_total if res.seconds_total > 0 else float("inf"),
        # Error statistics over the poses the solver claims to have solved.
        "pos_err_m": _percentiles(pos[claimed]),
        "ang_err_rad": _percentiles(ang[claimed]),
    }
    for tol in TOLERANCES:
        good = in_lim & (pos <= tol) & (ang <= tol)
        out[f"success_pct@{tol:g}"] = float(100.0 * good.mean())
    return out


def run_benchmark(n: int = 1000, seed: int = 0, solvers=None, tracik_timeout_s: float = 0.005,
                  kdl_max_iter: int = 100, limit_tol_rad: float = DEFAULT_LIMIT_TOL_RAD,
                  progress=None, rounds: int = 1) -> dict:
    """Run `solvers` (names from ALL_SOLVERS, default all) on both target sets; return every number.

    rounds: every solver runs that many times, round-robin, and each is reported from its fastest round
    (the same rule for all), so that a burst of load on a shared machine does not land on one solver only.

    Result: {"config", "environment", "sets": {set: {solver: metrics | {"skipped": why}}},
             "comparison": {set: {...ratios...}}, "targets": {...pass/fail...}}.
    """
    if n < 2:
        raise ValueError(f"n must be >= 2, got {n}")
    if rounds < 1:
        raise ValueError(f"rounds must be >= 1, got {rounds}")
    registry = make_solvers(tracik_timeout_s, kdl_max_iter)
    names = list(ALL_SOLVERS if solvers is None else solvers)
    unknown = [s for s in names if s not in registry]
    if unknown:
        raise ValueError(f"unknown solver(s) {unknown}; known: {list(registry)}")
    report = {
        "config": {"n": n, "seed": seed, "solvers": names, "tracik_timeout_s": tracik_timeout_s,
                   "kdl_max_iter": kdl_max_iter, "limit_tol_rad": limit_tol_rad,
                   "tolerances": list(TOLERANCES), "rounds": rounds},
        "environment": _environment(),
        "sets": {},
        "comparison": {},
    }
    for set_name, (arm, Ts) in target_sets(n, seed).items():
        rows, masks, fastest = {}, {}, {}
        for r in range(rounds):
            for name in names:
                if name in rows and "skipped" in rows[name]:
                    continue
                if progress:
                    progress(f"{set_name}: {name} (round {r + 1}/{rounds}) ...")
                try:
                    res = registry[name](arm, Ts)
                except PeerUnavailable as exc:
                    rows[name] = {"skipped": str(exc)}
                    continue
                if name not in fastest or res.seconds_total < fastest[name].seconds_total:
                    fastest[name] = res
        for name, res in fastest.items():
            rows[name] = evaluate(arm, Ts, res, limit_tol_rad)
            masks[name] = success_masks(arm, Ts, res, limit_tol_rad)
        rows = {name: rows[name] for name in names if name in rows}
        report["sets"][set_name] = rows
        report["comparison"][set_name] = _compare(rows)
        if "ours_single" in names:
            report["comparison"][set_name]["time_breakdown"] = time_breakdown(arm, Ts)
        report["comparison"][set_name]["peer_solved_ours_not"] = _peer_wins(masks)
    report["targets"] = _targets(report)
    return report


def _ok(row) -> bool:
    return row is not None and "skipped" not in row


def _compare(rows: dict) -> dict:
    ref = rows.get(REFERENCE)
    out = {}
    if _ok(rows.get("ours_single")) and _ok(ref):
        out["ours_single_ms_ratio_vs_tracik"] = rows["ours_single"]["ms_per_pose"] / ref["ms_per_pose"]
        out["ours_single_speedup_vs_tracik"] = ref["ms_per_pose"] / rows["ours_single"]["ms_per_pose"]
    if _ok(rows.get("ours_batch")):
        out["ours_batch_poses_per_s"] = rows["ours_batch"]["poses_per_s"]
        if _ok(ref):
            out["ours_batch_speedup_vs_tracik"] = ref["ms_per_pose"] / rows["ours_batch"]["ms_per_pose"]
    for name, row in rows.items():
        if _ok(row) and _ok(ref) and name != REFERENCE:
            out.setdefault("ms_ratio_vs_tracik", {})[name] = row["ms_per_pose"] / ref["ms_per_pose"]
    eaik = rows.get(CLOSED_FORM_REFERENCE)
    if _ok(eaik):
        for name in ("ours_single", "ours_batch", "ours_single_interval", "ours_batch_interval"):
            if _ok(rows.get(name)):
                out.setdefault("ms_ratio_vs_eaik", {})[name] = rows[name]["ms_per_pose"] / eaik["ms_per_pose"]
    return out


def _peer_wins(masks: dict) -> dict:
    """Poses a peer solved (verified at the loose tolerance) that ours did not: a cross-check of
    our solver's completeness. Indices are into the target set (first 20 kept)."""
    ours = [masks[k][TOLERANCES[0]] for k in ("ours_batch", "ours_single") if k in masks]
    if not ours:
        return {}
    ours_any = np.logical_or.reduce(ours)
    out = {}
    for name, m in masks.items():
        if name.startswith("ours"):
            continue
        idx = np.nonzero(m[TOLERANCES[0]] & ~ours_any)[0]
        out[name] = {"count": int(idx.size), "indices": idx[:20].tolist()}
    return out


def _target(value, target) -> dict:
    return {"value": float(value), "target": float(target), "pass": bool(value >= target)}


def _targets(report: dict) -> dict:
    rows = report["sets"].get("iiwa14_reachable", {})
    comp = report["comparison"].get("iiwa14_reachable", {})
    strict = f"success_pct@{TOLERANCES[-1]:g}"
    t = {}
    for name in ("ours_single", "ours_batch"):
        if _ok(rows.get(name)):
            t[f"{name}_reachable_{strict}"] = _target(rows[name][strict], TARGETS["reachable_success_pct"])
    if _ok(rows.get("ours_single")) and rows["ours_single"].get("median_us") is not None:
        value = rows["ours_single"]["median_us"]
        t["ours_single_median_us"] = {"value": value, "target": TARGETS["single_median_us"],
                                      "pass": bool(value <= TARGETS["single_median_us"])}
    if "ours_single_speedup_vs_tracik" in comp:
        t["ours_single_speedup_vs_tracik"] = _target(comp["ours_single_speedup_vs_tracik"],
                                                     TARGETS["single_speedup_vs_tracik"])
    if "ours_batch_poses_per_s" in comp:
        t["ours_batch_poses_per_s"] = _target(comp["ours_batch_poses_per_s"], TARGETS["batch_poses_per_s"])
    return t


def _environment() -> dict:
    from importlib import metadata

    env = {"python": platform.python_version(), "machine": platform.machine(),
           "processor": platform.processor() or "unknown", "cpu_count": os.cpu_count(),
           "numpy": np.__version__}
    for dist in ("pytracik", "eaik", "numba"):
        try:
            env[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            env[dist] = None
    try:
        with open("/proc/cpuinfo") as fh:
            model = next((ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name")), None)
        env["cpu_model"] = model
    except OSError:
        pass
    return env


def _fmt(x, spec=".2e") -> str:
    return "-" if x is None else format(x, spec)


def format_report(report: dict) -> str:
    lines = []
    cfg = report["config"]
    env = report["environment"]
    lines.append(f"n={cfg['n']} seed={cfg['seed']} rounds={cfg.get('rounds', 1)} (fastest kept)  "
                 f"python {env['python']}  numpy {env['numpy']}  "
                 f"pytracik {env.get('pytracik')}  cpu {env.get('cpu_model')}")
    tols = cfg["tolerances"]
    for set_name, rows in report["sets"].items():
        lines.append("")
        lines.append(f"== {set_name} ==")
        head = (f"{'solver':<22}{'claimed%':>9}" + "".join(f"{'ok%@' + format(t, 'g'):>10}" for t in tols)
                + f"{'lim!':>5}{'ms/pose':>9}{'poses/s':>10}  pos err m p50/p95/p99/max"
                + "                 ang err rad p50/p95/p99/max")
        lines.append(head)
        for name, row in rows.items():
            if not _ok(row):
                lines.append(f"{name:<22}skipped: {row['skipped']}")
                continue
            pe, ae = row["pos_err_m"], row["ang_err_rad"]

            def perc(d):
                return "/".join(_fmt(d[k], ".1e") for k in ("p50", "p95", "p99", "max")) if d else "-"
            lines.append(f"{name:<22}{row['claimed_ok_pct']:>9.1f}"
                         + "".join(f"{row[f'success_pct@{t:g}']:>10.1f}" for t in tols)
                         + f"{row['limit_violations']:>5d}{row['ms_per_pose']:>9.4f}{row['poses_per_s']:>10.0f}"
                         + f"  {perc(pe):<37}{perc(ae)}")
        comp = report["comparison"].get(set_name, {})
        if "ours_single_ms_ratio_vs_tracik" in comp:
            lines.append(f"ours single ms/pose / TRAC-IK 1e-5 ms/pose = {comp['ours_single_ms_ratio_vs_tracik']:.3f}"
                         f"  (speed-up {comp['ours_single_speedup_vs_tracik']:.2f}x)")
        if "ours_batch_poses_per_s" in comp:
            lines.append(f"ours batched: {comp['ours_batch_poses_per_s']:.0f} poses/s")
        if rows.get("ours_single", {}).get("median_us") is not None:
            lines.append(f"ours single median {rows['ours_single']['median_us']:.1f} us per solve")
        for name, ratio in comp.get("ms_ratio_vs_eaik", {}).items():
            lines.append(f"{name} ms/pose / EAIK fixed-q3 ms/pose = {ratio:.2f}")
        tb = comp.get("time_breakdown")
        if tb and "skipped" not in tb:
            lines.append(f"where the time goes (medians): solve() {tb['median_us_solve']:.1f} us = kernel "
                         f"{tb['median_us_kernel']:.1f} us + Python {tb['python_overhead_us']:.1f} us (solve() "
                         f"rejecting an invalid pose: {tb['solve_invalid_pose_us']:.1f} us); per pose "
                         f"{tb['arcs_per_pose']:.1f} feasible arcs, {tb['objective_evals_per_pose']:.1f} objective "
                         f"and {tb['derivative_evals_per_pose']:.1f} derivative evaluations")
        wins = {k: v["count"] for k, v in comp.get("peer_solved_ours_not", {}).items() if v["count"]}
        if comp.get("peer_solved_ours_not"):
            lines.append(f"poses a peer solved (ok@{tols[0]:g}) but ours did not: {wins or 'none'}")
    if report["targets"]:
        lines.append("")
        lines.append("targets:")
        for key, t in report["targets"].items():
            lines.append(f"  {key}: {t['value']:.4g} (target {t['target']:g}) {'PASS' if t['pass'] else 'FAIL'}")
    lines.append("")
    lines.append("claimed% = solver's own ok flag; ok%@tol = OUR FK error <= tol (m and rad) and within "
                 f"limits (+{cfg['limit_tol_rad']:g} rad); lim! = claimed solutions outside limits; "
                 "errors are over claimed poses.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=1000, help="poses per target set (default 1000)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--solvers", nargs="+", choices=ALL_SOLVERS, default=None)
    ap.add_argument("--tracik-timeout-s", type=float, default=0.005)
    ap.add_argument("--kdl-max-iter", type=int, default=100)
    ap.add_argument("--limit-tol-rad", type=float, default=DEFAULT_LIMIT_TOL_RAD,
                    help="joint-limit allowance in the success check (default %(default)g)")
    ap.add_argument("--rounds", type=int, default=3,
                    help="round-robin runs per solver, each reported from its fastest (default %(default)d)")
    ap.add_argument("--json", type=Path, default=None, help="write every number to this JSON file")
    args = ap.parse_args(argv)
    report = run_benchmark(args.n, args.seed, args.solvers, args.tracik_timeout_s, args.kdl_max_iter,
                           args.limit_tol_rad, progress=lambda msg: print(msg, file=sys.stderr, flush=True),
                           rounds=args.rounds)
    print(format_report(report))
    if args.json:
        args.json.write_text(json.dumps(report, indent=2))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
