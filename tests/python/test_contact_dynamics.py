"""Contact-constrained dynamics against Pinocchio (values) and Crocoddyl 3.2.1 (derivatives)."""

import crocoddyl
import numpy as np
import pinocchio as pin
import pytest

import memmo
from conftest import assert_close, build_pair, random_state

N_STATES = 60
TOL = 1e-9
DTOL = 1e-8


def _pin_contact_terms(pm, pd, q, v, specs):
    """Stacked LOCAL Jacobian and desired acceleration a0 (drift + Baumgarte) by Pinocchio."""
    pin.computeAllTerms(pm, pd, q, v)
    pin.forwardKinematics(pm, pd, q, v, np.zeros(pm.nv))
    pin.updateFramePlacements(pm, pd)
    Js, a0s = [], []
    for fid, kind, ref, (kp, kd) in specs:
        J = pin.getFrameJacobian(pm, pd, fid, pin.LOCAL)
        vf = pin.getFrameVelocity(pm, pd, fid, pin.LOCAL)
        if kind == "6d":
            a = pin.getFrameAcceleration(pm, pd, fid, pin.LOCAL).vector.copy()
            a += kp * pin.log6(ref.actInv(pd.oMf[fid])).vector + kd * vf.vector
            Js.append(J)
        else:
            a = pin.getFrameClassicalAcceleration(pm, pd, fid, pin.LOCAL).linear.copy()
            a += kp * pd.oMf[fid].rotation.T @ (pd.oMf[fid].translation - ref.translation) + kd * vf.linear
            Js.append(J[:3])
        a0s.append(a)
    return np.vstack(Js), np.concatenate(a0s)


CASES = {
    "talos-wb22": [("left_sole_link", "6d"), ("right_sole_link", "6d")],
    "talos-legs14": [("left_sole_link", "6d"), ("right_sole_link", "3d")],
    "talos-arm6": [("gripper_left_joint", "3d")],
    "panda": [("panda_hand", "6d")],
}


def _specs(pm, q0, frames, rng, gains):
    pd = pm.createData()
    pin.framesForwardKinematics(pm, pd, q0)
    specs = []
    for name, kind in frames:
        fid = pm.getFrameId(name)
        # reference slightly away from the current placement, so the Kp term is exercised
        ref = pd.oMf[fid] * pin.exp6(pin.Motion(0.02 * rng.normal(size=6)))
        specs.append((fid, kind, ref, gains))
    return specs


def _memmo_contacts(specs):
    out = []
    for fid, kind, ref, gains in specs:
        r = ref.homogeneous if kind == "6d" else ref.translation
        out.append(memmo.RigidContact(fid, kind, np.asarray(r), gains=gains))
    return out


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("gains", [(0.0, 50.0), (10.0, 5.0)])
def test_contact_dynamics_matches_pinocchio(name, gains):
    mm, pm = build_pair(name)
    md, pd = mm.create_data(), pm.createData()
    rng = np.random.default_rng(7)
    for _ in range(N_STATES):
        q, v, _, tau = random_state(pm, rng)
        specs = _specs(pm, q, CASES[name], rng, gains)
        J, a0 = _pin_contact_terms(pm, pd, q, v, specs)
        ddq_ref = pin.forwardDynamics(pm, pd, q, v, tau, J, a0, 0.0).copy()
        lam_ref = pd.lambda_c.copy()
        ddq, lam = memmo.contact_dynamics(mm, md, q, v, tau, _memmo_contacts(specs))
        scale = 1.0 + np.abs(ddq_ref).max()
        assert_close(ddq / scale, ddq_ref / scale, TOL, f"{name} ddq")
        assert_close(lam, lam_ref, TOL * (1.0 + np.abs(lam_ref).max()), f"{name} lambda")
        # the constraint holds: J ddq + a0 = 0
        assert np.abs(J @ ddq + a0).max() <= 1e-7 * (1 + np.abs(a0).max())


def _croc_model(pm, specs):
    state = crocoddyl.StateMultibody(pm)
    act = crocoddyl.ActuationModelFull(state)
    contacts = crocoddyl.ContactModelMultiple(state, act.nu)
    for k, (fid, kind, ref, gains) in enumerate(specs):
        g = np.array(gains)
        if kind == "6d":
            c = crocoddyl.ContactModel6D(state, fid, ref, pin.LOCAL, act.nu, g)
        else:
            c = crocoddyl.ContactModel3D(state, fid, ref.translation, pin.LOCAL, act.nu, g)
        contacts.addContact(f"c{k}", c)
    costs = crocoddyl.CostModelSum(state, act.nu)
    return crocoddyl.DifferentialActionModelContactFwdDynamics(state, act, contacts, costs, 0.0, True)


@pytest.mark.parametrize("name", list(CASES))
@pytest.mark.parametrize("gains", [(0.0, 50.0), (10.0, 5.0)])
def test_contact_derivatives_match_crocoddyl(name, gains):
    mm, pm = build_pair(name)
    md = mm.create_data()
    rng = np.random.default_rng(11)
    for _ in range(N_STATES // 2):
        q, v, _, tau = random_state(pm, rng)
        specs = _specs(pm, q, CASES[name], rng, gains)
        dam = _croc_model(pm, specs)
        dd = dam.createData()
        x = np.concatenate([q, v])
        dam.calc(dd, x, tau)
        dam.calcDiff(dd, x, tau)
        ddq_dq, ddq_dv, ddq_dtau, df_dq, df_dv, df_dtau = memmo.contact_dynamics_derivatives(mm, md, q, v, tau, _memmo_contacts(specs))
        nv = pm.nv
        assert_close(ddq_dq, dd.Fx[:, :nv], DTOL * (1 + np.abs(dd.Fx).max()), f"{name} ddq_dq")
        assert_close(ddq_dv, dd.Fx[:, nv:], DTOL * (1 + np.abs(dd.Fx).max()), f"{name} ddq_dv")
        assert_close(ddq_dtau, dd.Fu, DTOL * (1 + np.abs(dd.Fu).max()), f"{name} ddq_dtau")
        off = 0
        for k, (_, kind, _, _) in enumerate(specs):
            cd = dd.multibody.contacts.contacts[f"c{k}"]
            n = 6 if kind == "6d" else 3
            sc = 1 + np.abs(cd.df_dx).max()
            assert_close(df_dq[off : off + n], cd.df_dx[:, :nv], DTOL * sc, f"{name} df_dq {k}")
            assert_close(df_dv[off : off + n], cd.df_dx[:, nv:], DTOL * sc, f"{name} df_dv {k}")
            assert_close(df_dtau[off : off + n], cd.df_du, DTOL * (1 + np.abs(cd.df_du).max()), f"{name} df_dtau {k}")
            off += n


def test_rank_deficient_contacts_use_damping():
    """Two identical 6D contacts make Jc rank deficient: the solve is damped, finite, and the
    constraint still holds to the damping's order."""
    mm = memmo.load_model("talos-wb22")
    md = mm.create_data()
    q = mm.reference_configurations["half_sitting"]
    memmo.frames_forward_kinematics(mm, md, q)
    fid = mm.frame_id("left_sole_link")
    ref = memmo.frame_placement(mm, md, fid)
    cs = [memmo.RigidContact(fid, "6d", ref), memmo.RigidContact(fid, "6d", ref)]
    ddq, lam = memmo.contact_dynamics(mm, md, q, np.zeros(mm.nv), np.zeros(mm.nv), cs)
    assert np.all(np.isfinite(ddq)) and np.all(np.isfinite(lam))
    # both copies share the load
    assert np.allclose(lam[:6], lam[6:], atol=1e-6 * (1 + np.abs(lam).max()))


@pytest.mark.parametrize("name", ["talos-wb22", "talos-arm6"])
def test_algorithms_leave_the_kinematics_in_data(name):
    """The OCP layer reads joint placements and LOCAL joint velocities from `Data` after the
    dynamics calls (frame velocity / CoM residuals): every dynamics entry point must leave them
    consistent with the state."""
    mm, pm = build_pair(name)
    md, pd = mm.create_data(), pm.createData()
    rng = np.random.default_rng(5)
    q, v, a, tau = random_state(pm, rng)
    pin.forwardKinematics(pm, pd, q, v)
    specs = _specs(pm, q, CASES.get(name, [("gripper_left_joint", "3d")]), rng, (0.0, 50.0))
    calls = {
        "aba": lambda: memmo.aba(mm, md, q, v, tau),
        "rnea": lambda: memmo.rnea(mm, md, q, v, a),
        "aba_derivatives": lambda: memmo.compute_aba_derivatives(mm, md, q, v, tau),
        "rnea_derivatives": lambda: memmo.compute_rnea_derivatives(mm, md, q, v, a),
        "contact_dynamics": lambda: memmo.contact_dynamics(mm, md, q, v, tau, _memmo_contacts(specs)),
        "contact_derivatives": lambda: memmo.contact_dynamics_derivatives(mm, md, q, v, tau, _memmo_contacts(specs)),
    }
    for what, call in calls.items():
        md2 = mm.create_data()
        md = md2
        call()
        for j in range(1, pm.njoints):
            if what != "rnea":  # Pinocchio's RNEA does not compute world placements either
                assert_close(md.joint_placement(j), pd.oMi[j].homogeneous, TOL, f"{what}: oMi[{j}]")
            assert_close(md.joint_velocity(j), pd.v[j].vector, TOL, f"{what}: v[{j}]")
