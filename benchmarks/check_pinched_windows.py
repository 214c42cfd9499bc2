"""Check solve() on pinched windows: a window whose edges sit at a solution's own joints (issue 8, "no false
JOINT_LIMITS").

    .venv/bin/python benchmarks/check_pinched_windows.py [--n 300] [--seed 3] [--backend auto] [--no-small]

For each preset, n random q inside the limits (0.05 rad in), one of t2 / t6 set to +-10^U(-4, -1.5) (unless
--no-small), and the window q +- 0.01 (within the arm's limits) with one to three of its edges moved onto q's own
joints, so that two joints may reach their edges from opposite sides at q's arm angle, the only feasible one.
q solves T = FK(q) inside the window, so every answer must be OK; a failure is printed with the smallest largest
excess over the window that a scan of q's own configuration finds (joints_at at q's arm angle, +-1e-9 rad on a
grid and +-3000 doubles): at or below 1e-12 (LIMIT_TOL_RAD) the failure is false; above, the arithmetic has no
double of psi within the tolerance (the closed form's own floor). Exits 1 on a false failure.
"""
from __future__ import annotations

import os

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from armangle_ik_ros.kinematics import ArmModel, config_of, forward_kinematics, joints_at, solve
from armangle_ik_ros.kinematics.arm_angle import arm_angle_of, coefficients

LIMIT_TOL_RAD = 1e-12
PRESETS = ["iiwa14", "humanoid_sec7_3", "paper_sec7_1"]


def smallest_excess(arm, T, q, lo, hi) -> float:
    """The smallest largest excess over [lo, hi] on a scan of q's configuration around q's own arm angle."""
    cfg = config_of(q)
    K, _ = coefficients(arm, T[None], np.array([cfg[1]]))
    psi0 = float(arm_angle_of(K, q[None])[0])
    psi = np.concatenate([psi0 + np.linspace(-1e-9, 1e-9, 2001), psi0 + np.arange(-3000, 3001) * np.spacing(psi0)])
    Q = joints_at(arm, T, psi, cfg)
    return float(np.min(np.max(np.maximum(lo - Q, Q - hi), axis=1)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=300, help="poses per preset")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--backend", default="auto")
    ap.add_argument("--no-small", action="store_true", help="leave t2 and t6 as drawn")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    n_false = n_floor = total = 0
    for name in PRESETS:
        arm = ArmModel.preset(name)
        fails = 0
        for _ in range(args.n):
            q = rng.uniform(arm.lower_rad + 0.05, arm.upper_rad - 0.05)
            j = int(rng.choice([1, 5]))
            small = rng.choice([-1.0, 1.0]) * 10.0 ** rng.uniform(-4.0, -1.5)
            if not args.no_small:
                q[j] = small
            T = forward_kinematics(arm, q)
            lo, hi = np.maximum(q - 0.01, arm.lower_rad), np.minimum(q + 0.01, arm.upper_rad)
            for k in rng.choice(7, size=int(rng.integers(1, 4)), replace=False):
                if rng.random() < 0.5:
                    lo[k] = q[k]
                else:
                    hi[k] = q[k]
            total += 1
            r = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=args.backend)
            if r.ok:
                continue
            fails += 1
            e = smallest_excess(arm, T, q, lo, hi)
            false = e <= LIMIT_TOL_RAD
            n_false += false
            n_floor += not false
            edges = {int(k): ("lo" if lo[k] == q[k] else "hi") for k in range(7) if lo[k] == q[k] or hi[k] == q[k]}
            print(f"  {name} {'FALSE' if false else 'floor'} {r.status.name}: smallest excess {e:.1e} rad, edges "
                  f"{edges}, q = {q.tolist()}")
        print(f"{name}: {fails} of {args.n} not solved")
    print(f"seed {args.seed}, backend {args.backend}{', no small t' if args.no_small else ''}: {total} windows, "
          f"{n_false} false failures, {n_floor} at the arithmetic's floor")
    return 1 if n_false else 0


if __name__ == "__main__":
    sys.exit(main())
