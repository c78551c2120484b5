import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swingfree import kinematics as kin
from swingfree.errors import UnreachableError


def _pose_of(model, qa):
    pts = model.points(np.r_[0.0, qa, 0.0, 0.0])
    return np.array([pts["H"][0], pts["H"][1], qa.sum()])


@settings(max_examples=200, deadline=None)
@given(x=st.floats(2.0, 7.5), y=st.floats(-5.0, 5.0), phi=st.floats(math.radians(90), math.radians(250)))
def test_forward_of_inverse_is_identity(model, x, y, phi):
    try:
        qa = model.inverse_kinematics(x, y, phi)
    except UnreachableError:
        return
    pose = _pose_of(model, qa)
    assert pose[:2] == pytest.approx([x, y], abs=1e-9)
    assert math.remainder(pose[2] - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    assert qa[1] < 0.0  # stick folded below the boom


@settings(max_examples=200, deadline=None)
@given(t2=st.floats(-0.5, 1.4), t3=st.floats(-2.9, -0.1), t4=st.floats(1.0, 4.5))
def test_inverse_of_forward_is_identity_on_the_working_branch(model, t2, t3, t4):
    qa = np.array([t2, t3, t4])
    x, y, phi = _pose_of(model, qa)
    back = model.inverse_kinematics(x, y, phi)
    assert back == pytest.approx(qa, abs=1e-8)


def test_vectorised_inverse_kinematics_matches_scalar(model):
    ys = np.linspace(4.0, -4.5, 9)
    batch = model.inverse_kinematics(4.0, ys, math.pi)
    assert batch.shape == (9, 3)
    for y, row in zip(ys, batch):
        assert row == pytest.approx(model.inverse_kinematics(4.0, y, math.pi))


def test_unreachable_point_names_the_point_and_the_reach(model):
    with pytest.raises(UnreachableError, match=r"H = \(12\.000, 0\.000\).*reach.*1\.500 to 7\.500"):
        model.inverse_kinematics(12.0, 0.0, math.pi)


def test_ik_rates_match_finite_differences_of_the_ik(model):
    # an arbitrary smooth task-space motion, with phi changing too
    def pose(t):
        return np.array([4.0 + 0.3 * math.sin(t), 2.0 - 1.5 * t, math.pi + 0.2 * math.cos(2 * t)])

    def pose_d(t):
        return np.array([0.3 * math.cos(t), -1.5, -0.4 * math.sin(2 * t)])

    def pose_dd(t):
        return np.array([-0.3 * math.sin(t), 0.0, -0.8 * math.cos(2 * t)])

    t, h = 0.7, 1e-5
    qa, qad, qadd = (np.asarray(v).ravel() for v in model.ik_rates(pose(t), pose_d(t), pose_dd(t)))
    q_m, q_p = (model.inverse_kinematics(*pose(t + s)) for s in (-h, h))
    assert qa == pytest.approx(model.inverse_kinematics(*pose(t)), abs=1e-12)
    assert qad == pytest.approx((q_p - q_m) / (2 * h), abs=1e-7)
    qd_m, qd_p = (np.asarray(model.ik_rates(pose(t + s), pose_d(t + s), pose_dd(t + s))[1]).ravel() for s in (-h, h))
    assert qadd == pytest.approx((qd_p - qd_m) / (2 * h), abs=1e-6)


def test_payload_hangs_vertically_at_theta5_20_deg_for_phi_180(model):
    q = np.r_[0.0, model.inverse_kinematics(4.0, 0.0, math.pi), math.radians(20.0), 0.0]
    pts = model.points(q)
    assert pts["R"][0] == pytest.approx(pts["P"][0], abs=1e-12)
    assert pts["P"][1] - pts["R"][1] == pytest.approx(model.params.L6x)
    assert model.swing_angle(q) == pytest.approx(0.0, abs=1e-12)


def test_support_deformations_are_equations_9_and_10(model):
    p = model.params
    q = np.array([0.01, 0.5, -1.0, 3.0, 0.0, -0.02])
    pts = model.points(q)
    dya, dyb = model.support_deformations(q)
    # deformation = y of the support point now minus its y undeformed (6)-(8)
    assert dya == pytest.approx(pts["A"][1] - p.yA, abs=1e-15)
    assert dyb == pytest.approx(pts["B"][1] - p.yB, abs=1e-15)
    assert dya == pytest.approx(q[5] + p.yA * (math.cos(q[0]) - 1) + p.xA * math.sin(q[0]))


def test_points_of_a_batch(model):
    q = np.tile(np.array([0.0, 0.5, -1.0, 3.0, 0.0, 0.0]), (4, 1)).T
    pts = kin.points(model.params, q)
    assert set(pts) == set(kin.POINTS)
    assert pts["R"][0].shape == (4,)
