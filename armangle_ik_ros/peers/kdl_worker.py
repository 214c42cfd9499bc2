"""KDL ChainIkSolverPos_NR_JL worker, run by kdl.py under the SYSTEM python (Debian python3-pykdl is
built for it, not for the venv). Standard library + PyKDL only: no numpy, no package imports.

    /usr/bin/python3 kdl_worker.py IN.json OUT.json

IN: {urdf, base, tip, eps, max_iter, seeds: [[7]...], targets: [[x, y, z, r00..r22]...]}
OUT: {q: [[7]...], ret: [int...], seconds_total, kdl_python}  (time of the CartToJnt calls only)
"""
import importlib.util
import json
import os
import sys
import time


def _load_urdf_module():
    # urdf.py is stdlib-only at import time; load it by path so the package (numpy) is not needed.
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "urdf.py")
    spec = importlib.util.spec_from_file_location("_armangle_peer_urdf", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look the module up while building the class
    spec.loader.exec_module(mod)
    return mod


def _frame(kdl, R, p):
    return kdl.Frame(kdl.Rotation(R[0][0], R[0][1], R[0][2], R[1][0], R[1][1], R[1][2],
                                  R[2][0], R[2][1], R[2][2]), kdl.Vector(p[0], p[1], p[2]))


def build_chain(kdl, urdf_mod, urdf_text, base, tip):
    """KDL chain equal to the URDF: T = O_1 R_1(q_1) O_2 R_2(q_2) ... O_tip. The leading origin is a
    fixed segment, each moving joint's segment carries the fixed origins up to the next one."""
    joints = urdf_mod.parse_chain(urdf_text, base, tip)
    chain = kdl.Chain()
    lower, upper = [], []
    pending = kdl.Frame.Identity()  # fixed transforms not yet attached to a segment
    moving = None  # (name, axis) of the joint whose segment is being assembled
    for j in joints:
        F = _frame(kdl, urdf_mod.rpy_matrix(*j.rpy), j.xyz)
        pending = pending * F
        if not j.moves:
            continue
        if moving is None:
            chain.addSegment(kdl.Segment("origin", kdl.Joint("origin_fixed", kdl.Joint.Fixed), pending))
        else:
            chain.addSegment(_moving_segment(kdl, moving, pending))
        moving = (j.name, j.axis)
        pending = kdl.Frame.Identity()
        lower.append(j.lower_rad)
        upper.append(j.upper_rad)
    if moving is not None:
        chain.addSegment(_moving_segment(kdl, moving, pending))
    return chain, lower, upper


def _moving_segment(kdl, moving, f_tip):
    name, axis = moving
    if tuple(axis) == (0.0, 0.0, 1.0):
        joint = kdl.Joint(name, kdl.Joint.RotZ)
    else:
        joint = kdl.Joint(name, kdl.Vector(0, 0, 0), kdl.Vector(*axis), kdl.Joint.RotAxis)
    return kdl.Segment(name, joint, f_tip)


def main(argv):
    if len(argv) != 3:
        sys.stderr.write(__doc__)
        return 2
    import PyKDL as kdl

    with open(argv[1]) as fh:
        job = json.load(fh)
    urdf_mod = _load_urdf_module()
    chain, lower, upper = build_chain(kdl, urdf_mod, job["urdf"], job["base"], job["tip"])
    n_j = chain.getNrOfJoints()
    q_min, q_max = kdl.JntArray(n_j), kdl.JntArray(n_j)
    for i in range(n_j):
        q_min[i], q_max[i] = lower[i], upper[i]
    fk = kdl.ChainFkSolverPos_recursive(chain)
    vel = kdl.ChainIkSolverVel_pinv(chain)
    ik = kdl.ChainIkSolverPos_NR_JL(chain, q_min, q_max, fk, vel, int(job["max_iter"]), float(job["eps"]))
    frames = [_frame(kdl, [t[3:6], t[6:9], t[9:12]], t[0:3]) for t in job["targets"]]
    seeds = []
    for s in job["seeds"]:
        a = kdl.JntArray(n_j)
        for i in range(n_j):
            a[i] = s[i]
        seeds.append(a)
    outs = [kdl.JntArray(n_j) for _ in frames]
    rets = [0] * len(frames)
    t0 = time.perf_counter()
    for k in range(len(frames)):
        rets[k] = ik.CartToJnt(seeds[k], frames[k], outs[k])
    seconds = time.perf_counter() - t0
    result = {"q": [[outs[k][i] for i in range(n_j)] for k in range(len(frames))], "ret": rets,
              "seconds_total": seconds, "kdl_python": sys.version.split()[0]}
    if job.get("fk_check_q"):
        # Lets the test compare KDL's FK of our chain with ours.
        fk_out = []
        for qv in job["fk_check_q"]:
            a = kdl.JntArray(n_j)
            for i in range(n_j):
                a[i] = qv[i]
            f = kdl.Frame()
            fk.JntToCart(a, f)
            fk_out.append([[f.M[r, c] for c in range(3)] + [f.p[r]] for r in range(3)])
        result["fk"] = fk_out
    with open(argv[2], "w") as fh:
        json.dump(result, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
