"""memmo's dynamics against Pinocchio 4.0.0, entry by entry, on many random states.

Tolerances: values 1e-9 and derivatives 1e-8, relative to 1 + |reference|.
"""

import numpy as np
import pinocchio as pin

import memmo
from conftest import assert_close, assert_close_or_better, random_state, refined_inverse, se3_to_h, sym_upper

N_STATES = 200
TOL = 1e-9
DTOL = 1e-8
REFS = {"local": pin.LOCAL, "world": pin.WORLD, "local_world_aligned": pin.LOCAL_WORLD_ALIGNED}


def test_structure_matches(pair):
    name, mm, pm = pair
    assert (mm.nq, mm.nv, mm.njoints, mm.nframes) == (pm.nq, pm.nv, pm.njoints, pm.nframes)
    assert list(mm.names) == list(pm.names)
    assert list(mm.parents) == list(pm.parents)
    assert mm.joint_types[1:] == [pm.joints[j].shortname() for j in range(1, pm.njoints)]
    assert mm.idx_qs[1:] == [pm.joints[j].idx_q for j in range(1, pm.njoints)]
    assert mm.idx_vs[1:] == [pm.joints[j].idx_v for j in range(1, pm.njoints)]
    assert mm.frame_names == [f.name for f in pm.frames]
    assert mm.frame_types == [str(f.type).split(".")[-1] for f in pm.frames]
    assert mm.frame_parent_joints == [f.parentJoint for f in pm.frames]
    assert mm.frame_parent_frames == [f.parentFrame for f in pm.frames]
    for k, f in enumerate(pm.frames):
        assert_close(mm.frame_local_placement(k), se3_to_h(f.placement), TOL, f"{name} frame {f.name} placement")
        assert mm.frame_id(f.name) == pm.getFrameId(f.name)
    for j in range(pm.njoints):
        assert_close(mm.joint_placement(j), se3_to_h(pm.jointPlacements[j]), TOL, f"{name} joint placement {j}")
        mass, lever, inertia = mm.inertia(j)
        y = pm.inertias[j]
        assert_close(mass, y.mass, TOL, f"{name} mass {j}")
        assert_close(lever, y.lever, TOL, f"{name} lever {j}")
        assert_close(inertia, y.inertia, TOL, f"{name} inertia {j}")
    assert_close(mm.lower_position_limit, pm.lowerPositionLimit, TOL, "lower limits")
    assert_close(mm.upper_position_limit, pm.upperPositionLimit, TOL, "upper limits")
    assert_close(mm.velocity_limit, pm.velocityLimit, TOL, "velocity limits")
    assert_close(mm.effort_limit, pm.effortLimit, TOL, "effort limits")
    assert_close(mm.armature, pm.armature, TOL, "armature")
    assert_close(mm.total_mass(), pin.computeTotalMass(pm), TOL, "total mass")
    assert sorted(mm.reference_configurations) == sorted(item.key() for item in pm.referenceConfigurations)
    for k, q in mm.reference_configurations.items():
        assert_close(q, pm.referenceConfigurations[k], TOL, f"reference {k}")
    assert_close(memmo.neutral(mm), pin.neutral(pm), TOL, "neutral")


def test_kinematics_and_dynamics_match(pair):
    name, mm, pm = pair
    md, pd = mm.create_data(), pm.createData()
    rng = np.random.default_rng(1234)
    nfr = pm.nframes
    for s in range(N_STATES):
        q, v, a, tau = random_state(pm, rng)
        # Lie group
        q2, _, _, _ = random_state(pm, rng)
        assert_close(memmo.integrate(mm, q, v), pin.integrate(pm, q, v), TOL, f"{name} integrate")
        assert_close(memmo.difference(mm, q, q2), pin.difference(pm, q, q2), TOL, f"{name} difference")
        assert_close(memmo.d_integrate(mm, q, v, 0), pin.dIntegrate(pm, q, v, pin.ARG0), DTOL, f"{name} dIntegrate dq")
        assert_close(memmo.d_integrate(mm, q, v, 1), pin.dIntegrate(pm, q, v, pin.ARG1), DTOL, f"{name} dIntegrate dv")
        assert_close(memmo.d_difference(mm, q, q2, 0), pin.dDifference(pm, q, q2, pin.ARG0), DTOL, f"{name} dDifference q0")
        assert_close(memmo.d_difference(mm, q, q2, 1), pin.dDifference(pm, q, q2, pin.ARG1), DTOL, f"{name} dDifference q1")
        # Kinematics
        memmo.forward_kinematics(mm, md, q, v, a)
        pin.forwardKinematics(pm, pd, q, v, a)
        pin.updateFramePlacements(pm, pd)
        memmo.update_frame_placements(mm, md)
        for j in range(1, pm.njoints):
            assert_close(md.joint_placement(j), se3_to_h(pd.oMi[j]), TOL, f"{name} oMi[{j}]")
            assert_close(md.joint_velocity(j), pd.v[j].vector, TOL, f"{name} v[{j}]")
            assert_close(md.joint_acceleration(j), pd.a[j].vector, TOL, f"{name} a[{j}]")
        for f in range(nfr):
            assert_close(memmo.frame_placement(mm, md, f), se3_to_h(pd.oMf[f]), TOL, f"{name} oMf[{f}]")
        frames = [(s * 7 + k) % nfr for k in range(7)]
        for f in frames:
            for rname, rf in REFS.items():
                assert_close(memmo.frame_velocity(mm, md, f, rname), pin.getFrameVelocity(pm, pd, f, rf).vector, TOL, f"{name} frame v {f} {rname}")
                assert_close(memmo.frame_acceleration(mm, md, f, rname), pin.getFrameAcceleration(pm, pd, f, rf).vector, TOL, f"{name} frame a {f} {rname}")
                assert_close(
                    memmo.frame_classical_acceleration(mm, md, f, rname),
                    pin.getFrameClassicalAcceleration(pm, pd, f, rf).vector,
                    TOL,
                    f"{name} frame classical a {f} {rname}",
                )
        # Jacobians
        J = memmo.compute_joint_jacobians(mm, md, q)
        assert_close(J, pin.computeJointJacobians(pm, pd, q), TOL, f"{name} joint jacobians")
        for f in frames:
            for rname, rf in REFS.items():
                assert_close(memmo.frame_jacobian(mm, md, q, f, rname), pin.computeFrameJacobian(pm, pd, q, f, rf), TOL, f"{name} frame J {f} {rname}")
        jt = 1 + s % (pm.njoints - 1)
        for rname, rf in REFS.items():
            pin.computeJointJacobians(pm, pd, q)
            assert_close(memmo.joint_jacobian(mm, md, q, jt, rname), pin.getJointJacobian(pm, pd, jt, rf), TOL, f"{name} joint J {jt} {rname}")
        # Centre of mass
        assert_close(memmo.center_of_mass(mm, md, q, v, a), pin.centerOfMass(pm, pd, q, v, a), TOL, f"{name} com")
        assert_close(md.vcom, pd.vcom[0], TOL, f"{name} vcom")
        assert_close(md.acom, pd.acom[0], TOL, f"{name} acom")
        assert_close(memmo.jacobian_center_of_mass(mm, md, q), pin.jacobianCenterOfMass(pm, pd, q), TOL, f"{name} Jcom")
        # Dynamics
        assert_close(memmo.rnea(mm, md, q, v, a), pin.rnea(pm, pd, q, v, a), TOL, f"{name} rnea")
        assert_close(memmo.compute_generalized_gravity(mm, md, q), pin.computeGeneralizedGravity(pm, pd, q), TOL, f"{name} gravity")
        assert_close(memmo.nonlinear_effects(mm, md, q, v), pin.nonLinearEffects(pm, pd, q, v), TOL, f"{name} nle")
        assert_close(memmo.crba(mm, md, q), sym_upper(pin.crba(pm, pd, q)), TOL, f"{name} crba")
        # Forward dynamics: where M is ill-conditioned (tiago's wheels, cond ~ 2e7), Pinocchio's
        # rounding can exceed 1e-9; memmo is then checked against an extended-precision solve.
        M = sym_upper(pin.crba(pm, pd, q))
        nle = pin.nonLinearEffects(pm, pd, q, v)
        Mi_exact = lambda: refined_inverse(M)  # noqa: E731
        assert_close_or_better(memmo.aba(mm, md, q, v, tau), pin.aba(pm, pd, q, v, tau), lambda: Mi_exact() @ (tau - nle), TOL, f"{name} aba")
        assert_close_or_better(memmo.compute_minverse(mm, md, q), sym_upper(pin.computeMinverse(pm, pd, q)), Mi_exact, TOL, f"{name} Minv")
        # External forces
        fext = rng.normal(size=(pm.njoints, 6))
        fext[0] = 0.0
        pfext = [pin.Force(f) for f in fext]
        assert_close(memmo.rnea(mm, md, q, v, a, fext), pin.rnea(pm, pd, q, v, a, pfext), TOL, f"{name} rnea fext")
        ddq_f = pin.aba(pm, pd, q, v, tau, pfext).copy()
        tau_f = pin.rnea(pm, pd, q, v, np.zeros(pm.nv), pfext)
        assert_close_or_better(memmo.aba(mm, md, q, v, tau, fext), ddq_f, lambda: Mi_exact() @ (tau - tau_f), TOL, f"{name} aba fext")
        # Derivatives
        ours = memmo.compute_rnea_derivatives(mm, md, q, v, a)
        ref = pin.computeRNEADerivatives(pm, pd, q, v, a)
        for o, r, w in zip(ours, (ref[0], ref[1], sym_upper(ref[2])), ("dtau_dq", "dtau_dv", "dtau_da")):
            assert_close(o, r, DTOL, f"{name} rnea {w}")
        ours = memmo.compute_rnea_derivatives(mm, md, q, v, a, fext)
        ref = pin.computeRNEADerivatives(pm, pd, q, v, a, pfext)
        for o, r, w in zip(ours[:2], ref[:2], ("dtau_dq", "dtau_dv")):
            assert_close(o, r, DTOL, f"{name} rnea fext {w}")
        for fx, pfx, label in ((None, None, "aba"), (fext, pfext, "aba fext")):
            ours = memmo.compute_aba_derivatives(mm, md, q, v, tau, fx)
            ref = pin.computeABADerivatives(pm, pd, q, v, tau, *([pfx] if pfx is not None else []))
            ref = [np.array(r) for r in ref]
            ddq = pin.aba(pm, pd, q, v, tau, *([pfx] if pfx is not None else []))
            rd = pin.computeRNEADerivatives(pm, pd, q, v, ddq, *([pfx] if pfx is not None else []))
            exact = (lambda d=rd[0]: -Mi_exact() @ d, lambda d=rd[1]: -Mi_exact() @ d, Mi_exact)
            for o, r, e, w in zip(ours, (ref[0], ref[1], sym_upper(ref[2])), exact, ("ddq_dq", "ddq_dv", "ddq_dtau")):
                assert_close_or_better(o, r, e, DTOL, f"{name} {label} {w}")
        # Frame velocity / acceleration derivatives
        memmo.compute_forward_kinematics_derivatives(mm, md, q, v, a)
        pin.computeForwardKinematicsDerivatives(pm, pd, q, v, a)
        for f in frames[:3]:
            for rname, rf in REFS.items():
                ours = memmo.frame_acceleration_derivatives(mm, md, f, rname)
                ref = pin.getFrameAccelerationDerivatives(pm, pd, f, rf)
                for o, r, w in zip(ours, ref, ("v_dq", "a_dq", "a_dv", "a_da")):
                    assert_close(o, r, DTOL, f"{name} frame {f} {rname} {w}")
                ours = memmo.frame_velocity_derivatives(mm, md, f, rname)
                ref = pin.getFrameVelocityDerivatives(pm, pd, f, rf)
                for o, r, w in zip(ours, ref, ("v_dq", "v_dv")):
                    assert_close(o, r, DTOL, f"{name} frame {f} {rname} {w}")
