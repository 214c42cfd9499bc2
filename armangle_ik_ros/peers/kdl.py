"""KDL ChainIkSolverPos_NR_JL (Debian `apt-get install -y python3-pykdl`), run in a worker process
under the system python because PyKDL is packaged for it, not for the venv."""
from __future__ import annotations

import json
import os
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from . import PeerResult, PeerUnavailable, as_poses, seed_array
from .urdf import arm_to_urdf

WORKER = Path(__file__).with_name("kdl_worker.py")
DEFAULT_KDL_PYTHON = os.environ.get("ARMANGLE_KDL_PYTHON", "/usr/bin/python3")


def kdl_available(python_exe: str = DEFAULT_KDL_PYTHON, timeout_s: float = 30.0) -> bool:
    try:
        run = subprocess.run([python_exe, "-c", "import PyKDL"], capture_output=True, timeout=timeout_s)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return run.returncode == 0


def run_worker(job: dict, python_exe: str = DEFAULT_KDL_PYTHON, timeout_s: float = 600.0) -> dict:
    """Run kdl_worker.py on `job` and return its JSON answer; PeerUnavailable if PyKDL is missing."""
    if not kdl_available(python_exe):
        raise PeerUnavailable(f"KDL needs PyKDL for {python_exe}: apt-get install -y python3-pykdl "
                              "(or set ARMANGLE_KDL_PYTHON to a python that has PyKDL)")
    with tempfile.TemporaryDirectory(prefix="armangle_kdl_") as tmp:
        inp, out = Path(tmp) / "in.json", Path(tmp) / "out.json"
        inp.write_text(json.dumps(job))
        try:
            run = subprocess.run([python_exe, str(WORKER), str(inp), str(out)], capture_output=True,
                                 text=True, timeout=timeout_s)
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"KDL worker did not finish within {timeout_s} s") from exc
        if run.returncode != 0:
            raise RuntimeError(f"KDL worker failed (rc {run.returncode}): {run.stderr.strip()[-2000:]}")
        return json.loads(out.read_text())


def kdl_job(arm, Ts, eps: float, max_iter: int, seeds) -> dict:
    T = as_poses(Ts)
    targets = np.concatenate([T[:, :3, 3], T[:, :3, :3].reshape(-1, 9)], axis=1)
    return {"urdf": arm_to_urdf(arm), "base": "base_link", "tip": "tool0", "eps": float(eps),
            "max_iter": int(max_iter), "seeds": np.asarray(seeds).tolist(), "targets": targets.tolist()}


def solve_kdl(arm, Ts, eps: float = 1e-5, max_iter: int = 100, seed=None,
              python_exe: str = DEFAULT_KDL_PYTHON, timeout_s: float = 600.0,
              name: str | None = None) -> PeerResult:
    """KDL NR_JL (pseudo-inverse velocity solver, joint limits by clamping) on each pose of Ts.

    eps is KDL's tolerance on each twist component; max_iter the Newton iterations per pose (KDL's
    default is 100). Seeded at mid-limits unless `seed`. Poses it fails on get NaN rows in q.
    """
    if not (eps > 0.0) or int(max_iter) < 1:
        raise ValueError(f"eps must be > 0 and max_iter >= 1, got {eps}, {max_iter}")
    T = as_poses(Ts)
    ans = run_worker(kdl_job(arm, T, eps, max_iter, seed_array(arm, seed, len(T))), python_exe, timeout_s)
    q = np.asarray(ans["q"], dtype=float).reshape(len(T), 7)
    ok = np.asarray(ans["ret"]) >= 0  # KDL: E_NOERROR = 0, errors negative
    q[~ok] = np.nan
    return PeerResult(name or f"KDL NR_JL eps={eps:g}", q, ok, float(ans["seconds_total"]))
