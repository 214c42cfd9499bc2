"""The singular fallback's band, on both back ends: where |sin t2| (|sin t6|) < SINGULAR_SIN around a point where t2
(t6) touches 0, every split of t1 + t3 (t5 + t7) solves the pose to ~1e-10 m, and the best split scores lower than
the plain closed form beside it; with the other pair next to its own singularity (|sin t| ~ 1e-9) its joints sweep
across that ~1e-10 rad wide band, so the best arm angle inside it is a dip of up to ~1e-1 that no bound of the
search's monotone pieces sees. Each answer is checked by forward kinematics and the limits, and its objective
against an independent scan of the band: a fine psi grid around the touching point (located by zooming in on the
least |t2| / |t6| of joints_at), each flagged sample re-split by the closed-form minimizer of the split's
quadratic (without q_prev the objective is beta ||x||, and the split changes two of its terms only)."""
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from armangle_ik_ros.kinematics import ALL_CONFIGS, ArmModel, forward_kinematics, joints_at, pose_error, solve

PRESETS = ["paper_sec7_1", "iiwa14", "humanoid_sec7_3"]
ARMS = {name: ArmModel.preset(name) for name in PRESETS}
BETA = 0.5
OBJ_TOL = 1e-9
SINGULAR_SIN = 1e-10  # the fallback's threshold (constants.SINGULAR_SIN), restated: the scan must not import it
BAND_HALF_RAD = 2e-9  # the scan's reach around the touching point (bands are ~1e-10 / sqrt(amplitude) wide)


def objective(arm, Q):
    return BETA * np.linalg.norm((Q - arm.mid_rad) / arm.half_range_rad, axis=-1)


def touching_point(arm, T, cfg, j):
    """The arm angle where joint j (1: t2, 5: t6) of configuration cfg comes nearest 0, by zooming in on the least
    |q_j| of joints_at (a V shape around a touching point); None if it stays above 1e-6 there."""
    lo, hi = -math.pi, math.pi
    psi = np.linspace(lo, hi, 20001)
    for _ in range(6):
        t = np.abs(joints_at(arm, T, psi, cfg)[:, j])
        k = int(np.argmin(t))
        w = psi[1] - psi[0]
        psi = np.linspace(psi[k] - 2 * w, psi[k] + 2 * w, 2001)
    x = float(psi[1000])
    return x if abs(joints_at(arm, T, np.array([x]), cfg)[0, j]) < 1e-6 else None


def best_split(arm, q, ia, ib, lo, hi):
    """In place: the split of q[ia] + q[ib] (mod 2 pi) within [lo, hi] minimizing x_a^2 + x_b^2 (closed form of the
    quadratic, clipped); False where no split of the sum is within the limits."""
    m, h = arm.mid_rad, arm.half_range_rad
    best = None
    for k in (-1, 0, 1):
        total = q[ia] + q[ib] + 2.0 * math.pi * k
        s_lo, s_hi = max(lo[ia], total - hi[ib]), min(hi[ia], total - lo[ib])
        if s_lo > s_hi:
            continue
        s = (m[ia] * h[ib] ** 2 + (total - m[ib]) * h[ia] ** 2) / (h[ia] ** 2 + h[ib] ** 2)
        s = min(max(s, s_lo), s_hi)
        v = ((s - m[ia]) / h[ia]) ** 2 + ((total - s - m[ib]) / h[ib]) ** 2
        if best is None or v < best[0]:
            best = (v, s, total - s)
    if best is None:
        return False
    q[ia], q[ib] = best[1], best[2]
    return True


def band_scan(arm, T, lo=None, hi=None) -> float:
    """The least objective over a fine grid around every touching point of t2 / t6 in all 8 configurations, each
    flagged sample with its best split (FK-checked), and the plain samples as they are, within [lo, hi] (default:
    the arm's limits)."""
    lo = arm.lower_rad if lo is None else np.asarray(lo, dtype=float)
    hi = arm.upper_rad if hi is None else np.asarray(hi, dtype=float)
    best = np.inf
    for cfg in (tuple(int(c) for c in row) for row in ALL_CONFIGS):
        for j in (1, 5):
            x0 = touching_point(arm, T, cfg, j)
            if x0 is None:
                continue
            Q = joints_at(arm, T, x0 + np.linspace(-BAND_HALF_RAD, BAND_HALF_RAD, 8001), cfg)
            keep = np.ones(len(Q), dtype=bool)
            for jj, (a, b) in ((1, (0, 2)), (5, (4, 6))):
                flagged = (np.abs(np.sin(Q[:, jj])) < SINGULAR_SIN) & (np.cos(Q[:, jj]) > 0.0)
                for r in np.nonzero(flagged)[0]:
                    keep[r] &= best_split(arm, Q[r], a, b, lo, hi)
            keep &= np.all((Q >= lo) & (Q <= hi), axis=1)
            Q = Q[keep]
            if not len(Q):
                continue
            pos, ang = pose_error(T, forward_kinematics(arm, Q))
            Q = Q[(pos <= 1e-9) & (ang <= 1e-9)]
            if len(Q):
                best = min(best, float(np.min(objective(arm, Q))))
    return best


def check_band_answer(arm, q0, backend, lo=None, hi=None):
    q0 = np.asarray(q0, dtype=float)
    T = forward_kinematics(arm, q0)
    res = solve(arm, T, lower_rad=lo, upper_rad=hi, backend=backend)
    assert res.ok, res
    pos, ang = pose_error(T, forward_kinematics(arm, res.q))
    assert pos <= 1e-9 and ang <= 1e-9, (pos, ang)
    L = arm.lower_rad if lo is None else np.maximum(lo, arm.lower_rad)
    H = arm.upper_rad if hi is None else np.minimum(hi, arm.upper_rad)
    assert np.all(res.q >= L) and np.all(res.q <= H)
    got = float(objective(arm, res.q))
    assert abs(got - res.objective) <= 1e-9
    known = float(objective(arm, q0)) if np.all((q0 >= L) & (q0 <= H)) else np.inf
    ref = min(band_scan(arm, T, L, H), known)
    assert got <= ref + OBJ_TOL, (list(q0), got, ref)
    return got, ref


@pytest.mark.parametrize("name, q0", [
    # an adversarial probe's poses (t2 or t6 exactly 0, the other pair's t ~1e-9, joints on limits): answered 8e-2,
    # 1.5e-3, 3.7e-3, 4.4e-3 and 1.4e-3 worse than the band's best split (compiled; numpy on the last)
    ("paper_sec7_1", [-1.5707963267948966, 0.0, 2.0943951023931953, 1.610329512412903, 2.356194490192345,
                      -1.8892571212580042e-08, -0.1438440765991258]),
    ("paper_sec7_1", [-0.7197125945600633, 0.0, 0.6546826882930672, 0.32187291671062457, 0.7010510299349062,
                      4.179507064836963e-09, 1.5542173790446037]),
    ("iiwa14", [-0.7327091065805438, 0.0, -2.557462674494288, 2.0943951023931953, 1.9828240540978674,
                1.274457349946597e-09, 1.1860902189135292]),
    ("iiwa14", [2.434371620461998, -1.64043898396608e-09, -2.9670597283903604, 0.44886213732195834,
                -2.9670597283903604, 0.0, -3.0543261909900767]),
    ("humanoid_sec7_3", [2.5775699510774093, -1.64043898396608e-09, -3.141592653589793, 0.48626731543212154,
                         -3.141592653589793, 0.0, -3.141592653589793]),
    # a code review's: the band lies in a gap between two arcs (the arcs are cut with the fallback's own split),
    # which a search of the arcs' parts of it never reached (6e-2 and 1e-4 worse, both back ends)
    ("paper_sec7_1", [1.2096636058339802, 1.7050286323290476e-10, 2.0943951023931953, 1.426900906466875,
                      -1.1099929068907146, 0.0, 0.6904843266753442]),
    ("iiwa14", [-0.18696438392388126, 0.0, -2.9670597283903604, 1.3907362306895892, -2.9670597283903604,
                -7.814214623586154e-10, 3.0543261909900767]),
])
def test_the_best_split_inside_the_band_is_found(name, q0, backend):
    check_band_answer(ARMS[name], q0, backend)


def test_a_window_whose_only_solutions_are_in_the_band_is_solved(backend):
    """A code review's: with the window q0 +- 0.01, the plain form's t5 has no feasible arm angle (no arcs), while
    the band's best split is feasible (q0 itself is): both back ends said JOINT_LIMITS."""
    arm = ARMS["iiwa14"]
    q0 = np.array([-2.2041087865754103, -6.213178248452556e-07, 2.9670597283903604, -1.974222865139759,
                   2.9670597283903604, 0.0, -3.0543261909900767])
    check_band_answer(arm, q0, backend, lo=np.clip(q0 - 0.01, arm.lower_rad, arm.upper_rad),
                      hi=np.clip(q0 + 0.01, arm.lower_rad, arm.upper_rad))


@st.composite
def band_pose(draw):
    """t2 or t6 exactly 0, the other pair's t at 1e-9.5 .. 1e-7.5 (either sign), one to three other joints on a
    limit (not t4 on a limit at 0: a stretched elbow)."""
    name = draw(st.sampled_from(PRESETS))
    arm = ARMS[name]
    q = np.array([draw(st.floats(float(lo), float(hi))) for lo, hi in zip(arm.lower_rad, arm.upper_rad,
                                                                        strict=True)])
    j0 = draw(st.sampled_from([1, 5]))
    q[j0] = 0.0
    q[6 - j0] = draw(st.sampled_from([1.0, -1.0])) * 10.0 ** draw(st.floats(-9.5, -7.5))
    for j in draw(st.lists(st.sampled_from([0, 2, 3, 4, 6]), min_size=1, max_size=3, unique=True)):
        lim = float(arm.upper_rad[j] if draw(st.booleans()) else arm.lower_rad[j])
        if j != 3 or abs(lim) >= 1e-2:
            q[j] = lim
    return name, q


@settings(max_examples=16, deadline=None, derandomize=True, phases=[Phase.explicit, Phase.generate],
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=band_pose())
def test_band_answers_are_never_worse_than_the_band_scan(case, backend):
    name, q0 = case
    check_band_answer(ARMS[name], q0, backend)
