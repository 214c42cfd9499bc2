"""Tables and thresholds that both solver back ends read (numpy reference and compiled kernel): one place.

The kernel (numba) reads these module globals as compile-time constants (frozen into its cached machine code:
_fast.guard_cache flushes that cache when they change), the numpy modules import them.
"""
from __future__ import annotations

import numpy as np

# ---- coefficient rows ---------------------------------------------------------------------------------
# Row layout of the coefficient tensor K (14, 3): value(psi) = K[r] @ [sin psi, cos psi, 1].
FN1, FD1, CS2, FN3, FD3, SN13, SD13, FN5, FD5, CS6, FN7, FD7, SN57, SD57 = range(14)
N_ROWS = 14

# joint index -> (numerator row, denominator row) of the tangent-type joints 1, 3, 5, 7 (eq. 33, Tables 3-4)
TANGENT_ROWS = np.array([[0, FN1, FD1], [2, FN3, FD3], [4, FN5, FD5], [6, FN7, FD7]], dtype=np.int64)
# joint index -> cosine row of the cosine-type joints 2, 6 (eq. 32, Table 2)
COSINE_ROWS = np.array([[1, CS2], [5, CS6]], dtype=np.int64)
# At the singular fallback joints 1 and 7 follow t1 + t3 and t5 + t7: (joint, numerator row, denominator row).
SUM_ROWS = np.array([[0, SN13, SD13], [6, SN57, SD57]], dtype=np.int64)
# Tangent-type joints (an atan2 of two sinusoids): the ones with an atan2 cut at +-pi.
TANGENT_JOINTS = np.array([True, False, True, False, True, False, True])

# ---- input validation ---------------------------------------------------------------------------------
ORTHONORMAL_TOL = 1e-6        # max |R^T R - I| of a pose that is accepted at all
ORTHONORMAL_EXACT_TOL = 1e-12  # beyond this (and within ORTHONORMAL_TOL) the rotation is projected onto SO(3)
LAST_ROW_TOL = 1e-9            # max |last row - (0 0 0 1)|
# max |q_prev| (and solve_path's q_start_rad): limits lie within [-pi, pi], so a joint beyond two half turns is no
# arm's state; a huge one (1e154 and up) would square to inf in the objective and read as a numerical failure
Q_PREV_MAX_ABS_RAD = 2.0 * np.pi
# Most samples per feasible arc of search="interval" (option n): the kernel's sample index is a 64-bit int, and
# beyond this a solve takes seconds per arc with no gain (the paper's Algorithm 1 uses n ~ 10)
N_SAMPLES_MAX = 1_000_000

# ---- closed forms -------------------------------------------------------------------------------------
REACH_TOL = 1e-12        # |cos t4| may exceed 1 by this much (rounding) before the wrist is unreachable
AXIS_TOL_M = 1e-9        # wrist this close to the base z axis: noted (the reference plane is then ill-conditioned)
ELBOW_STRAIGHT_TOL = 1e-12  # |cos t4| this close to 1: elbow stretched or folded, lambda4 = +-1 coincide
SHOULDER_TOL_M = 1e-9    # wrist this close to the shoulder: u_SW undefined, no fallback
SINGULAR_SIN = 1e-10     # |sin t2| or |sin t6| below this: axes 1, 3 (or 5, 7) aligned, use the fallback
ROOT_TOL = 1e-14         # a sinusoid a sin + b cos + c with hypot(a, b) below this has no roots (constant)

# ---- domains and search -------------------------------------------------------------------------------
ZERO_WIDTH_RAD = 1e-13   # a piece of the partition narrower than this takes its neighbours' verdict
# A joint whose extreme over psi comes this close to a limit (|x| <= 1 + this in the root's asin(x)) gets a
# double root there: rounding can put a tangency just beyond the limit (no root) while the joint is within
# LIMIT_TOL_RAD of it at one arm angle, the only feasible one; the partition then has a bound there.
TANGENCY_TOL = 1e-9
# A joint this close to a limit counts as on it: a joint that sits exactly on a limit for a whole range
# of psi (e.g. cos t6 = 0 identically) must not flicker in and out with the last bit of rounding.
LIMIT_TOL_RAD = 1e-12
# The partition's roots (the arcs' ends) are where a joint reaches its limit widened by this (short of the +-pi
# seam): an arc end then carries its binding joint a quarter of LIMIT_TOL_RAD past the limit, which the answer's
# clip onto the limits takes (a tool move of <= this x reach), 7.5e-13 short of the tolerance for the closed form's
# rounding (ROUNDING_SLACK_SIN counts that margin). Where that joint is nearly flat in psi the closed form's
# rounding (~5e-14 in cos t6) moved the exact root by up to ~1e-7 rad of psi to the wrong side, and the answer at
# the arc end scored 9e-9 worse than the pose's own joints (paper_sec7_1, t6 on its limit, |dt6/dpsi| ~3e-7).
ROOT_WIDEN_RAD = 0.25 * LIMIT_TOL_RAD
FULL_CIRCLE_TOL = 1e-12  # an arc this close to 2 pi long is the whole circle (no ends)
CUT_TOL_RAD = 1e-9       # a tangent joint this close to +-pi is at its atan2 cut
# The other sign of a joint at the cut is taken (clamped onto the limit) if it lies at most this far beyond a
# limit at +-pi: an arc end where the seam and another joint's limit root coincide is rounded ~1e-12 off the
# seam, and its other sign (the one next to q_prev) ~1e-12 beyond -pi. Clamping moves FK by < 2e-10 m.
SEAM_FLIP_TOL_RAD = 1e-10
# Limits within this of +-pi allow both +pi and -pi: such a joint would pass the +-pi seam (a 360 degree
# turn of the real joint), so arcs are split where it reaches +-pi.
SEAM_TOL_RAD = 1e-9
# Where cos t2 (cos t6) reaches +-1 at an extreme of its sinusoid, t2 (t6) touches 0 or +-pi: joints 1 and 3
# (5 and 7) jump by pi there inside one configuration (only their sum or difference is continuous). An
# extreme within this of +-1 (|sin t| <= 1.4e-6) is such a touching point: a partition bound and an arc cut.
TOUCH_TOL = 1e-12
# An isolated feasible arm angle (an exactly singular touching point whose neighbours are infeasible, see
# feasibility.isolated_points) this near an arc is that arc's end (the limit roots there agree to ~1e-13).
ISOLATED_GAP_RAD = 1e-9
# A pinch: two joints reaching limits from opposite sides at one arm angle (a window edge at a joint's value)
# leave that single arm angle feasible. Next to t2 = 0 / t6 = 0 (or a stretched elbow) the two roots are rounded
# ~1e-12 rad apart in either order while the joints turn at ~1 / |sin t| per rad of psi, so the narrow piece
# between them, judged at its midpoint, is outside by more than LIMIT_TOL_RAD (random windows with edges at a
# solution's joints: 2 % came back JOINT_LIMITS). A piece narrower than PINCH_PIECE_RAD that is infeasible, with
# infeasible wide neighbours, is searched over itself and PINCH_REACH_RAD on each side (golden section of the
# largest excess over the limits, precise form, PINCH_ITERS steps: to below an ulp of psi); an arm angle within
# LIMIT_TOL_RAD of every limit there is an isolated arc. A piece whose midpoint is beyond a limit by more than
# PINCH_SKIP_RAD is not searched (no joint turns that far within the reach short of the fallback's band).
PINCH_PIECE_RAD = 1e-8
PINCH_REACH_RAD = 1e-8
PINCH_ITERS = 60
PINCH_SKIP_RAD = 1e-2

# End polish (both back ends): the search scores the plain closed form, whose t1, t2 (t5, t6) are off by
# ~1e-16 / |sin t2| (|sin t6|) next to t2 = 0 (t6 = 0), where joints 1, 3 (5, 7) also swing at ~1 / |sin t| per rad
# of psi, so that one ulp of psi moves the objective by up to ~1e-7 (at |sin t| ~ 1e-9). A candidate within
# END_NEAR_RAD of an arc end is therefore rescored in the well-conditioned form at that end and the first
# POLISH_ULPS ulps inside it when |sin t2| or |sin t6| is below NEAR_SINGULAR_SIN there, and, when nothing verified
# (a joint a hair past its limit), at the smallest step inside, up to POLISH_STEP_MAX_RAD, that verifies (doubling,
# then bisection to an ulp); then the split of t1 + t3 (t5 + t7) is tuned within the joint change of one ulp of psi
# (search.resplit_within), which reaches a limit that falls between two doubles of psi.
END_NEAR_RAD = 1e-9
NEAR_SINGULAR_SIN = 1e-5
POLISH_ULPS = 8
POLISH_STEP_MAX_RAD = 1e-9

# The fallback's band: where |sin t2| (|sin t6|) < SINGULAR_SIN around the cos t2 (cos t6) maximum, every split of
# t1 + t3 (t5 + t7) solves the pose, so the objective there is the best split's (resplit_singular), not the plain
# form's: a dip ~SINGULAR_SIN rad wide that no bound of the monotone pieces sees, and where the other pair is next
# to its own singularity its joints sweep by ~SINGULAR_SIN / |sin t| across it (t6 ~ 1e-9 beside t2 = 0 with joints
# on limits: answers up to 8e-2 worse than a scan of the band), and the domain's arcs, cut with the fallback's own
# split, need not reach into it. Each configuration's band is searched (both back ends): BAND_SAMPLES + 1 equally
# spaced arm angles, then, where the other pair is next to its own singularity (|sin t| < NEAR_SINGULAR_SIN) or a
# neighbour of the best sample is infeasible, BAND_ITERS golden-section steps between the best one's neighbours
# (to ~1e-7 of the band: below an ulp of psi for a ~2e-10 rad band at |psi| >~ 0.25); where no sample is feasible,
# the least-excess point (PINCH_ITERS, unless every sample is PINCH_SKIP_RAD beyond a limit) if within
# LIMIT_TOL_RAD. A maximum whose cos value is farther than BAND_TOUCH_TOL from 1 has no band.
BAND_SAMPLES = 8
BAND_ITERS = 30
BAND_TOUCH_TOL = 1e-9

# Small moves next to t2 = 0 / t6 = 0 or a straight (folded) elbow (refine.py): with q_prev within REFINE_NEAR_SIN (|sin
# t2|, |sin t4| or |sin t6|) of that singularity and the target within REFINE_REACH_M / REFINE_REACH_RAD of FK(q_prev),
# solve() also runs Gauss-Newton on the full FK from q_prev and takes its answer where it verifies and scores better.
# The band holds q_prev one issue-8 move (1e-3 rad) away from |sin t| ~ 1e-6, where the closed form's split of t1 + t3
# (t5 + t7) carries ~1e-10 rad of rounding and a joint on a limit falls off it (next to a straight elbow every joint
# carries ~1e-16 / |t4|: 12 of 600 moves with joints on limits there answered 2e-5 .. 4.2 rad away, q_prev's
# configuration JOINT_LIMITS or its sliver's edge); the reach, such a move's pose. It runs only where the search failed
# or a joint of q_prev lies within REFINE_EDGE_RAD of a limit or window edge (or beyond it): the rounding costs a
# solution only where a joint sits on a limit, and near the home pose (t2 = t6 = 0, joints mid-range) every solve would
# otherwise pay ~6 ms for nothing.
REFINE_NEAR_SIN = 2e-3
REFINE_REACH_M = 1e-2
REFINE_REACH_RAD = 1e-2
REFINE_EDGE_RAD = 2e-3

# q_prev within this of t2 = 0, t4 = 0 or t6 = 0: its configuration's neighbour across that singularity (lambda2,
# lambda4 or lambda6 flipped, where the same motion continues once the joint passes 0: the elbow through straight
# for t4) is searched with it in the first stage, so that a small move across 0 stays continuous (the moves
# are <= 1e-3 rad; at the zero posture, all three next to 0, the first stage is all 8). Not near +-pi: flipping
# lambda2 there would pass the +-pi seam.
CROSSING_RAD = 1e-3

# Next to a stretched elbow the closed form's joints carry ~1e-16 / |t4| of rounding (1.2e-12 rad at t4 = 2.5e-4),
# past LIMIT_TOL_RAD: where a joint's extreme over psi sits on its limit (or two joints pinch one arm angle between
# their limits) every arm angle came out beyond a limit by 1e-12 .. 1e-9, and FK(q) of q within the limits came
# back JOINT_LIMITS (1.3 % of such poses with joints on limits and |t4| < 1e-2, without q_prev). solve() then looks,
# where its search found nothing and the elbow is within NEAR_MISS_ELBOW_RAD of straight, for the arm angle of least
# excess over the limits (a NEAR_MISS_GRID grid per configuration, its NEAR_MISS_STARTS lowest local minima zoomed
# in on, refine.near_miss) and, where that is within NEAR_MISS_RAD, runs Gauss-Newton from its joints onto the pose with
# the joints held within the limits (refine.near_miss); the answer is verified as any other.
NEAR_MISS_ELBOW_RAD = 1e-2
NEAR_MISS_GRID = 1024
NEAR_MISS_STARTS = 4
NEAR_MISS_ZOOM = 33
NEAR_MISS_ZOOMS = 12
NEAR_MISS_RAD = 1e-8
NEAR_MISS_SPAN_RAD = 1e-2  # then the best objective along the self-motion within this (refine.near_miss_polished)

# The same rounding where the search does find arm angles: a joint on its limit at its extreme over psi (or two
# pinching one arm angle) hid that arm angle from the exact domain, and solve() answered elsewhere, worse than the
# pose's own joints by up to 2.9e-2 (paper_sec7_1, |t4| 1e-6 .. 1e-4). Where ROUNDING_SLACK_EPS * eps / |sin t4|
# exceeds the margin that LIMIT_TOL_RAD leaves beyond the arcs' ends (less ROOT_WIDEN_RAD: 7.5e-13; |sin t4| below
# ROUNDING_SLACK_SIN, ~1.2e-3; ~8.9e-4 with the whole LIMIT_TOL_RAD before the widened roots) the search runs a
# second time with every limit short of the +-pi seam widened by that much; its answer, clipped onto the limits and
# verified with FK as any other (a clip of w rad moves the tool by at most w times the reach: <= ~7e-10 m here, the
# tolerance 1e-9), is kept where it scores lower (solver._clipped; solve_batch's rows in that band go through solve()).
ROUNDING_SLACK_EPS = 4.0
FLOAT_EPS = float(np.finfo(float).eps)  # (2.22e-16: one source for solver and constants)
ROUNDING_SLACK_SIN = ROUNDING_SLACK_EPS * FLOAT_EPS / (LIMIT_TOL_RAD - ROOT_WIDEN_RAD)

# Within this many eps of a straight (folded) elbow, 1 - |cos t4| is the rounding of |p_SW|^2 and t4 = acos(.) is
# anything up to ~sqrt(2 * this * eps) ~ 1.7e-7 rad: a pose with t4 = 0 exactly came back with t4 = 3.9e-8 and 1.8e-8
# worse than its own joints (paper_sec7_1, t4 on its limit 0). There solve() also solves the pose with the wrist put
# on the exactly straight (folded) distance (a move of a few 1e-15 m), verified against the pose itself, and keeps the
# better answer (solver._straightened).
STRAIGHT_SNAP_ULPS = 64.0

# Search codes (SolveOptions.search), as the kernel reads them from the packed options.
SEARCH_CODES = {"global": 0, "interval": 1}
