#!/usr/bin/env python3
"""Pinocchio reference data ("oracle") for trocar's Rust robot model.

Usage:
    python pinocchio_oracle.py --urdf F --tip FRAME --samples N --seed S \
        --elbow-link LINK --out out.json

Conventions (what the Rust side has to match):
  * Fixed base, root = URDF root link, gravity (0, 0, -9.81) in the world frame.
  * Only the serial chain root -> tip frame is exported.  Moving joints that are
    not ancestors of the tip frame are locked at their neutral configuration
    (pin.buildReducedModel), i.e. their subtrees become rigid parts of the body
    they hang off.  Links on fixed joints (with mass) are merged into the body of
    the nearest moving ancestor joint, as Pinocchio's URDF parser does.
  * Joint values are in base -> tip order.  A `continuous` joint has nq = 2 in
    Pinocchio (cos t, sin t); the JSON always carries the angle t.
  * "joint_frames": world pose of each moving joint's frame *after* the joint
    motion (= the URDF child-link frame of that joint, Pinocchio data.oMi).
  * Jacobians / accelerations are LOCAL_WORLD_ALIGNED (origin at the tip frame,
    axes of the world), rows [linear; angular].
  * "jdot_qdot_tip": classical acceleration [p_ddot; omega_dot] of the tip with
    qdd = 0 (LWA), checked against getFrameJacobianTimeVariation(LWA) @ qd.
  * External forces: forces exerted *on* the robot by the environment.  Each is
    a pure force f (world axes) at a point given in a link frame.  For Pinocchio
    it is converted into a spatial force in the local frame of the joint that
    carries that link: f_j = R^T f, n_j = (R^T (p_w - o_j)) x f_j.
    tau = M qdd + h - sum_k J_k(p_k)^T f_k  (linear Jacobian at the point).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np
import pinocchio as pin

LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def chain_joint_ids(model: pin.Model, frame_id: int) -> list[int]:
    """Joint ids from base to the tip frame's parent joint (universe excluded)."""
    ids = []
    j = model.frames[frame_id].parentJoint
    while j != 0:
        ids.append(j)
        j = model.parents[j]
    return ids[::-1]


def load_chain_model(urdf: str, tip: str):
    full = pin.buildModelFromUrdf(urdf)
    if not full.existFrame(tip):
        sys.exit(f"tip frame {tip!r} not found in {urdf}")
    chain = set(chain_joint_ids(full, full.getFrameId(tip)))
    lock = [j for j in range(1, full.njoints) if j not in chain]
    if lock:
        model = pin.buildReducedModel(full, lock, pin.neutral(full))
        print(f"note: locked {len(lock)} off-chain joint(s) at neutral: "
              f"{[full.names[j] for j in lock]}", file=sys.stderr)
    else:
        model = full
    fid = model.getFrameId(tip)
    ids = chain_joint_ids(model, fid)
    assert len(ids) == model.njoints - 1, "reduced model must be the chain only"
    return model, fid, ids


class ChainMap:
    """Maps between the chain's n joint 'angles' and Pinocchio q / v vectors."""

    def __init__(self, model: pin.Model, ids: list[int]):
        self.model = model
        self.ids = ids
        self.n = len(ids)
        self.idx_q, self.idx_v, self.nq, self.unbounded = [], [], [], []
        for j in ids:
            jm = model.joints[j]
            assert jm.nv == 1, f"joint {model.names[j]} has nv={jm.nv}, expected 1"
            assert jm.nq in (1, 2)
            self.idx_q.append(jm.idx_q)
            self.idx_v.append(jm.idx_v)
            self.nq.append(jm.nq)
            self.unbounded.append(jm.nq == 2)
        self.vperm = np.array(self.idx_v)  # chain column k -> Pinocchio v index
        assert model.nv == self.n
        assert model.nq == self.n + sum(self.unbounded)
        if not any(self.unbounded):
            assert model.nq == model.nv == self.n

    def q_from_angles(self, th):
        q = np.zeros(self.model.nq)
        for k in range(self.n):
            i = self.idx_q[k]
            if self.unbounded[k]:
                q[i], q[i + 1] = math.cos(th[k]), math.sin(th[k])
            else:
                q[i] = th[k]
        return q

    def angles_from_q(self, q):
        th = np.zeros(self.n)
        for k in range(self.n):
            i = self.idx_q[k]
            th[k] = math.atan2(q[i + 1], q[i]) if self.unbounded[k] else q[i]
        return th

    def v_from_chain(self, x):
        v = np.zeros(self.model.nv)
        v[self.vperm] = x
        return v

    def vec_to_chain(self, v):
        return np.asarray(v)[self.vperm]

    def mat_to_chain(self, m):  # n x n in v indices
        return np.asarray(m)[np.ix_(self.vperm, self.vperm)]

    def cols_to_chain(self, m):  # 6 x nv
        return np.asarray(m)[:, self.vperm]


def point_force_to_joint_frame(data, joint_id, p_world, f_world):
    """Pure force f at world point p -> spatial force in joint frame (about its origin)."""
    oMi = data.oMi[joint_id]
    R, o = oMi.rotation, oMi.translation
    f_j = R.T @ f_world
    r_j = R.T @ (p_world - o)
    return pin.Force(f_j, np.cross(r_j, f_j))


def symmetrise_upper(M):
    return np.triu(M) + np.triu(M, 1).T


def tolist(a):
    return np.asarray(a, dtype=float).tolist()


def self_check(model, cmap, q, v, fid, sample, ext, tol, fd_h=1e-6):
    """Consistency checks on one sample; raises AssertionError on failure."""
    data = pin.Data(model)
    n = cmap.n
    # Mdot - 2C skew-symmetric (Mdot by central finite differences along v)
    qp = pin.integrate(model, q, v * fd_h)
    qm = pin.integrate(model, q, -v * fd_h)
    Mp = symmetrise_upper(pin.crba(model, data, qp).copy())
    Mm = symmetrise_upper(pin.crba(model, data, qm).copy())
    Mdot = (Mp - Mm) / (2 * fd_h)
    C = pin.computeCoriolisMatrix(model, data, q, v).copy()
    N = Mdot - 2 * C
    skew_err = np.abs(N + N.T).max()
    scale = max(1.0, np.abs(Mdot).max())
    assert skew_err < 1e-5 * scale, f"Mdot-2C not skew: {skew_err}"
    # Mdot = C + C^T (same property, sharper)
    assert np.abs(Mdot - C - C.T).max() < 1e-5 * scale
    # C qd == nle - g
    assert np.allclose(cmap.mat_to_chain(C) @ cmap.vec_to_chain(v),
                       sample["coriolis_qd"], atol=1e-9, rtol=1e-9)
    # ABA / RNEA round trip (with and without external forces)
    qdd = np.array(sample["aba"])
    tau = np.array(sample["tau"])
    fext = ext
    tau_back = pin.rnea(model, data, q, v, cmap.v_from_chain(qdd), fext)
    assert np.allclose(cmap.vec_to_chain(tau_back), tau, atol=1e-8), "aba/rnea(fext) mismatch"
    # external forces as J^T f: M qdd + h - sum J_p^T f = tau
    M = np.array(sample["mass"])
    h = np.array(sample["nle"])
    jt = np.zeros(n)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    for e in sample["ext_forces"]:
        lf = model.getFrameId(e["link"])
        p_w = data.oMf[lf].act(np.array(e["point_local"]))
        J = pin.getFrameJacobian(model, data, lf, LWA)  # at frame origin, world axes
        Jv = J[:3] - pin.skew(p_w - data.oMf[lf].translation) @ J[3:]  # linear vel at p
        jt += cmap.cols_to_chain(Jv).T @ np.array(e["force_world"])
    assert np.allclose(M @ qdd + h - jt, tau, atol=1e-8), "J^T f check failed"
    # Jdot qd (LWA) vs classical acceleration, and vs finite difference of J
    pin.computeJointJacobiansTimeVariation(model, data, q, v)
    pin.updateFramePlacements(model, data)
    dJ = pin.getFrameJacobianTimeVariation(model, data, fid, LWA)
    assert np.allclose(cmap.cols_to_chain(dJ) @ cmap.vec_to_chain(v),
                       sample["jdot_qdot_tip"], atol=1e-9), "Jdot v != classical acc"
    Jp = pin.computeFrameJacobian(model, data, qp, fid, LWA).copy()
    Jm = pin.computeFrameJacobian(model, data, qm, fid, LWA).copy()
    Jdot_fd = (Jp - Jm) / (2 * fd_h)
    assert np.allclose(cmap.cols_to_chain(Jdot_fd) @ cmap.vec_to_chain(v),
                       sample["jdot_qdot_tip"], atol=1e-5), "Jdot v finite difference mismatch"
    return skew_err


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--urdf", required=True)
    ap.add_argument("--tip", required=True, help="tip frame (URDF link name)")
    ap.add_argument("--samples", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--elbow-link", required=True, help="link receiving the first external force")
    ap.add_argument("--out", required=True)
    ap.add_argument("--qdd-max", type=float, default=5.0)
    ap.add_argument("--force-max", type=float, default=20.0)
    ap.add_argument("--point-max", type=float, default=0.05)
    ap.add_argument("--no-check", action="store_true", help="skip the self-checks")
    args = ap.parse_args()

    model, fid, ids = load_chain_model(args.urdf, args.tip)
    if not model.existFrame(args.elbow_link):
        sys.exit(f"elbow link {args.elbow_link!r} not found")
    elbow_fid = model.getFrameId(args.elbow_link)
    cmap = ChainMap(model, ids)
    n = cmap.n
    data = pin.Data(model)
    rng = np.random.default_rng(args.seed)

    # limits in chain order
    lo, hi = np.zeros(n), np.zeros(n)
    for k in range(n):
        if cmap.unbounded[k]:
            lo[k], hi[k] = -math.pi, math.pi
        else:
            lo[k] = model.lowerPositionLimit[cmap.idx_q[k]]
            hi[k] = model.upperPositionLimit[cmap.idx_q[k]]
            assert np.isfinite(lo[k]) and np.isfinite(hi[k]) and lo[k] < hi[k]
    vel = cmap.vec_to_chain(model.upperVelocityLimit)
    eff = cmap.vec_to_chain(model.upperEffortLimit)
    assert np.all(vel > 0) and np.all(eff > 0), "velocity/effort limits missing"

    samples = []
    max_skew = 0.0
    for s in range(args.samples):
        th = rng.uniform(lo, hi)
        qd = rng.uniform(-vel, vel)
        qdd = rng.uniform(-args.qdd_max, args.qdd_max, n)
        tau = rng.uniform(-0.5 * eff, 0.5 * eff)
        f1 = rng.uniform(-args.force_max, args.force_max, 3)
        p1 = rng.uniform(-args.point_max, args.point_max, 3)
        f2 = rng.uniform(-args.force_max, args.force_max, 3)
        q = cmap.q_from_angles(th)
        assert np.allclose(cmap.angles_from_q(q), th)
        v = cmap.v_from_chain(qd)
        a = cmap.v_from_chain(qdd)
        tau_v = cmap.v_from_chain(tau)

        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        pin.updateFramePlacements(model, data)
        fk_tip = data.oMf[fid].homogeneous.copy()
        joint_frames = [tolist(data.oMi[j].homogeneous) for j in ids]
        jdot_qdot = pin.getFrameClassicalAcceleration(model, data, fid, LWA).vector.copy()

        J = pin.computeFrameJacobian(model, data, q, fid, LWA).copy()
        M = symmetrise_upper(pin.crba(model, data, q).copy())
        g = pin.computeGeneralizedGravity(model, data, q).copy()
        h = pin.nonLinearEffects(model, data, q, v).copy()
        C = pin.computeCoriolisMatrix(model, data, q, v).copy()
        tau_rnea = pin.rnea(model, data, q, v, a).copy()
        qdd0 = pin.aba(model, data, q, v, np.zeros(model.nv)).copy()

        # external forces (world-frame forces at points), expressed per joint
        pin.forwardKinematics(model, data, q)
        pin.updateFramePlacements(model, data)
        ext_list = [
            {"link": args.elbow_link, "point_local": p1, "force_world": f1, "fid": elbow_fid},
            {"link": args.tip, "point_local": np.zeros(3), "force_world": f2, "fid": fid},
        ]
        fext = pin.StdVec_Force()
        for _ in range(model.njoints):
            fext.append(pin.Force.Zero())
        for e in ext_list:
            fr = model.frames[e["fid"]]
            p_w = data.oMf[e["fid"]].act(e["point_local"])
            fj = point_force_to_joint_frame(data, fr.parentJoint, p_w, e["force_world"])
            fext[fr.parentJoint] = fext[fr.parentJoint] + fj
        qdd_ext = pin.aba(model, data, q, v, tau_v, fext).copy()

        sample = {
            "q": tolist(th),
            "qd": tolist(qd),
            "qdd": tolist(qdd),
            "tau": tolist(tau),
            "fk_tip": tolist(fk_tip),
            "joint_frames": joint_frames,
            "jacobian_tip": tolist(cmap.cols_to_chain(J)),
            "jdot_qdot_tip": tolist(jdot_qdot),
            "mass": tolist(cmap.mat_to_chain(M)),
            "gravity": tolist(cmap.vec_to_chain(g)),
            "nle": tolist(cmap.vec_to_chain(h)),
            "coriolis_qd": tolist(cmap.vec_to_chain(h - g)),
            "coriolis": tolist(cmap.mat_to_chain(C)),
            "rnea": tolist(cmap.vec_to_chain(tau_rnea)),
            "aba_zero_torque": tolist(cmap.vec_to_chain(qdd0)),
            "aba": tolist(cmap.vec_to_chain(qdd_ext)),
            "ext_forces": [
                {"link": e["link"], "point_local": tolist(e["point_local"]),
                 "force_world": tolist(e["force_world"])}
                for e in ext_list
            ],
        }
        if not args.no_check:
            assert np.allclose(M, M.T)
            assert np.all(np.linalg.eigvalsh(M) > 0), "mass matrix not PD"
            assert np.allclose(cmap.vec_to_chain(pin.rnea(model, data, q, v, a)),
                               M @ qdd + h, atol=1e-8)
            max_skew = max(max_skew, self_check(model, cmap, q, v, fid, sample, fext, 1e-6))
        samples.append(sample)

    out = {
        "urdf": args.urdf,
        "tip": args.tip,
        "elbow_link": args.elbow_link,
        "seed": args.seed,
        "pinocchio_version": pin.__version__,
        "gravity": tolist(model.gravity.linear),
        "joint_names": [model.names[j] for j in ids],
        "joint_types": [model.joints[j].shortname() for j in ids],
        "continuous": [bool(u) for u in cmap.unbounded],
        "lower": tolist(lo), "upper": tolist(hi),
        "velocity_limit": tolist(vel), "effort_limit": tolist(eff),
        "samples": samples,
    }
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    with open(args.out, "w") as fh:
        json.dump(out, fh, indent=1)
    msg = f"wrote {len(samples)} samples, n={n}, nq={model.nq} -> {args.out}"
    if not args.no_check:
        msg += f" (self-checks passed, max |N+N^T| = {max_skew:.2e})"
    print(msg, file=sys.stderr)


if __name__ == "__main__":
    main()
