"""The slewing machine's mass matrix and bias against Pinocchio (the ``pin`` package, in the [test] extra).

Pinocchio builds the same machine as a kinematic tree of joints and spatial
inertias from the same data (``SlewingParams``) and computes M by the composite
rigid-body algorithm and V + G by the recursive Newton-Euler algorithm: no
Lagrangian, no CasADi, none of swingfree's frames. Its joint order is the
tree's, mapped here onto q = [theta1..theta5, s, phi, theta0, psi].
"""

import math

import numpy as np
import pinocchio as pin
import pytest

from swingfree.slewing import kinematics as kin3
from swingfree.slewing.model import SlewingExcavator

#: Pinocchio's joint order (prismatic heave, pitch, roll, slew, boom, stick, bucket, theta5, psi) as indices of q
PIN_ORDER = [5, 0, 6, 7, 1, 2, 3, 4, 8]


def _se3(x=0.0, y=0.0, z=0.0, rot=None):
    return pin.SE3(np.eye(3) if rot is None else rot, np.array([x, y, z]))


def build_pinocchio(sp):
    """The slewing machine as a Pinocchio model (y up: gravity (0, -g, 0))."""
    p = sp.planar
    model = pin.Model()
    model.gravity = pin.Motion(np.array([0.0, -p.g, 0.0]), np.zeros(3))
    heave = model.addJoint(0, pin.JointModelPY(), _se3(), "s")
    pitch = model.addJoint(heave, pin.JointModelRZ(), _se3(), "theta1")
    roll = model.addJoint(pitch, pin.JointModelRX(), _se3(), "phi")
    model.appendBodyToJoint(roll, pin.Inertia(sp.m_uc, sp.uc_centre(), sp.uc_inertia()), _se3())
    slew = model.addJoint(roll, pin.JointModelRY(), _se3(sp.slew_axis_x), "theta0")
    model.appendBodyToJoint(slew, pin.Inertia(sp.m_up, np.array([sp.x_up - sp.slew_axis_x, sp.y_up, 0.0]),
                                              sp.up_inertia()), _se3())
    boom = model.addJoint(slew, pin.JointModelRZ(), _se3(p.L1x - sp.slew_axis_x, p.L1y), "theta2")
    model.appendBodyToJoint(boom, pin.Inertia(p.m2, np.array([p.LC2x, p.LC2y, 0.0]), sp.link_inertia("boom")), _se3())
    stick = model.addJoint(boom, pin.JointModelRZ(), _se3(p.L2x), "theta3")
    model.appendBodyToJoint(stick, pin.Inertia(p.m3, np.array([p.LC3x, p.LC3y, 0.0]), sp.link_inertia("stick")),
                            _se3())
    bucket = model.addJoint(stick, pin.JointModelRZ(), _se3(p.L3x), "theta4")
    model.appendBodyToJoint(bucket, pin.Inertia(p.m4, np.array([p.LC4x, p.LC4y, 0.0]), sp.link_inertia("bucket")),
                            _se3())
    c, s = math.cos(p.delta), math.sin(p.delta)
    rz_delta = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    sling = model.addJoint(bucket, pin.JointModelRZ(), _se3(p.L5x * c, p.L5x * s, rot=rz_delta), "theta5")
    tilt = model.addJoint(sling, pin.JointModelRevoluteUnaligned(np.array([0.0, -1.0, 0.0])), _se3(), "psi")
    model.appendBodyToJoint(tilt, pin.Inertia(p.m5, np.array([p.L6x, 0.0, 0.0]), np.zeros((3, 3))), _se3())
    for name, xyz in sp.supports().items():
        model.addFrame(pin.Frame(name, roll, 0, _se3(*xyz), pin.FrameType.OP_FRAME))
    return model


@pytest.fixture(scope="module")
def machines():
    m3 = SlewingExcavator.paper()
    model = build_pinocchio(m3.params)
    return m3, model, model.createData()


def _states(n):
    rng = np.random.default_rng(7)
    for _ in range(n):
        q = np.r_[rng.uniform(-0.05, 0.05), rng.uniform(0.2, 1.3), rng.uniform(-2.6, -0.6), rng.uniform(2.0, 4.5),
                  rng.uniform(-2.5, -0.5), rng.uniform(-0.05, 0.02), rng.uniform(-0.05, 0.05),
                  rng.uniform(-math.pi, math.pi), rng.uniform(-1.0, 1.0)]
        yield q, rng.normal(0.0, 0.5, 9), rng.normal(0.0, 1.0, 9)


def test_mass_matrix_and_bias_agree_with_pinocchio(machines):
    m3, model, data = machines
    assert model.nq == model.nv == 9
    for q, qd, qdd in _states(200):
        qp, vp, ap = q[PIN_ORDER], qd[PIN_ORDER], qdd[PIN_ORDER]
        mp = pin.crba(model, data, qp)
        mp = np.triu(mp) + np.triu(mp, 1).T  # crba fills the upper triangle
        mm = np.empty((9, 9))
        mm[np.ix_(PIN_ORDER, PIN_ORDER)] = mp
        m_ours = m3.mass_matrix(q)
        assert np.max(np.abs(m_ours - mm)) <= 1e-10 * np.abs(mm).max()
        bias = np.empty(9)
        bias[PIN_ORDER] = pin.rnea(model, data, qp, vp, np.zeros(9))
        assert np.max(np.abs(m3.bias(q, qd) - bias)) <= 1e-10 * np.abs(bias).max()
        tau = np.empty(9)
        tau[PIN_ORDER] = pin.rnea(model, data, qp, vp, ap)
        assert np.max(np.abs(m3.generalized_forces(q, qd, qdd) - tau)) <= 1e-10 * np.abs(tau).max()
        t_pin = pin.computeKineticEnergy(model, data, qp, vp)
        assert m3.kinetic_energy(q, qd) == pytest.approx(t_pin, rel=1e-10)


def test_the_payload_and_tyres_are_where_pinocchio_puts_them(machines):
    """Forward kinematics of the payload R and the slew axis; the tyres' positions and vertical Jacobians J_s."""
    m3, model, data = machines
    for q, _, _ in _states(20):
        qp = q[PIN_ORDER]
        pin.forwardKinematics(model, data, qp)
        pin.updateFramePlacements(model, data)
        pin.computeJointJacobians(model, data, qp)
        js = m3.support_jacobian(q)
        pts = m3.points(q)
        for i, name in enumerate(kin3.SUPPORTS):
            fid = model.getFrameId(name)
            assert np.allclose(pts[name], data.oMf[fid].translation, atol=1e-12)
            jac = pin.getFrameJacobian(model, data, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            row = np.empty(9)
            row[PIN_ORDER] = jac[1]
            assert np.allclose(js[i], row, atol=1e-12)
        tilt = model.getJointId("psi")
        r_pin = data.oMi[tilt].act(np.array([m3.params.planar.L6x, 0.0, 0.0]))
        assert np.allclose(m3.points(q)["R"], r_pin, atol=1e-12)
        assert np.allclose(m3.points(q)["S"], data.oMi[model.getJointId("theta0")].translation, atol=1e-12)
