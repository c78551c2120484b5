"""u_s = M_res / M_ov against the rigid-support reactions of the Lagrangian model."""

import math

import casadi as ca
import numpy as np
import pytest
import scipy.optimize

from swingfree import Excavator
from swingfree import kinematics as kin
from swingfree.dynamics import build_symbolic

from .conftest import random_state


def rigid_reactions(params, q, qd, qdd):
    """Ground reactions (N_A, N_B, H) of a rigid support, from the Lagrangian alone.

    The base is locked (theta1 = s = 0 and the machine cannot slide: a 7th
    coordinate x is added and locked too). The constraint forces the locked
    coordinates need are rows theta1, s, x of M qdd + V + G; they are produced
    by vertical reactions at A and B and a horizontal one at ground level:
    Q_x = H, Q_s = N_A + N_B, Q_theta1 = x_A N_A + x_B N_B - y_ground H.
    """
    sym = build_symbolic(params, surge=True)
    f = ca.Function("f", [sym.q, sym.qd, sym.qdd], [sym.M @ sym.qdd + sym.V + sym.G])
    Q = np.asarray(f(np.r_[q, 0.0], np.r_[qd, 0.0], np.r_[qdd, 0.0])).ravel()
    p = params
    a = np.array([[0.0, 0.0, 1.0], [1.0, 1.0, 0.0], [p.xA, p.xB, -p.yA]])
    return np.linalg.solve(a, np.array([Q[6], Q[5], Q[0]]))


def test_rigid_reaction_at_A_is_the_moment_balance_about_B():
    """N_A (x_B - x_A) = M_res - M_ov for any motion of the arm and payload on a rigid base."""
    model = Excavator.paper()
    p = model.params
    rng = np.random.default_rng(7)
    for _ in range(10):
        q, qd, qdd = random_state(rng)
        q[[0, 5]] = 0.0
        qd[[0, 5]] = 0.0
        qdd[[0, 5]] = 0.0
        n_a, n_b, h = rigid_reactions(p, q, qd, qdd)
        mom = model.moments(q, qd, qdd)
        assert n_a * (p.xB - p.xA) == pytest.approx(mom["m_res"] - mom["m_ov"], rel=1e-9, abs=1e-6)
        us = model.stability(q, qd, qdd)
        if mom["m_ov"] == 0.0:  # nothing overturns: u_s is infinite
            assert us == math.inf and n_a > 0
            continue
        assert (us - 1.0) * mom["m_ov"] == pytest.approx(n_a * (p.xB - p.xA), rel=1e-9, abs=1e-6)


def test_us_is_exactly_one_where_the_rigid_reaction_at_A_vanishes():
    """Find the payload mass that unloads A in the paper's end pose; u_s^st is 1 there."""
    qa = kin.inverse_kinematics(Excavator.paper().params, 4.0, -4.5, math.pi)

    def reaction_a(m5):
        p = Excavator.paper().params.replace(m5=m5)
        q = np.r_[0.0, qa, float(kin.theta5_vertical(p, np.r_[0.0, qa])), 0.0]
        return rigid_reactions(p, q, np.zeros(6), np.zeros(6))[0]

    m_tip = scipy.optimize.brentq(reaction_a, 1000.0, 20000.0, xtol=1e-10)
    us = Excavator.paper(m5=m_tip).static_stability(qa)
    assert us == pytest.approx(1.0, abs=1e-9)
    assert Excavator.paper(m5=0.99 * m_tip).static_stability(qa) > 1.0
    assert Excavator.paper(m5=1.01 * m_tip).static_stability(qa) < 1.0


def test_static_stability_decreases_as_the_payload_is_lowered(model):
    """The paper's finding: stability drops from the top to the bottom of the vertical line."""
    ys = np.linspace(4.0, -4.5, 35)
    us = model.static_stability(model.inverse_kinematics(4.0, ys, math.pi))
    upper = ys >= -2.0
    assert np.all(np.diff(us[upper]) < 0)
    assert ys[np.argmin(us)] < -2.0
    assert us.min() < 0.6 * us[0]


def test_dynamic_at_rest_in_equilibrium_is_below_static(model):
    """At rest the tilt of the deformed supports leans the machine towards B (paper, Fig. 5a)."""
    for y in (4.0, 0.0, -4.5):
        qa = model.inverse_kinematics(4.0, y, math.pi)
        q = model.equilibrium(qa)
        assert model.stability(q, np.zeros(6), np.zeros(6)) < model.static_stability(qa)


def test_body_moments_signs(model):
    """Base and counter-weight restore, the payload overturns."""
    qa = model.inverse_kinematics(4.0, 0.0, math.pi)
    mom = model.moments(np.r_[0.0, qa, 0.0, 0.0], np.zeros(6), np.zeros(6))
    assert mom["base"] > 0 and mom["payload"] < 0
    assert mom["m_res"] == pytest.approx(sum(max(mom[b], 0) for b in kin.BODIES))
    assert mom["m_ov"] == pytest.approx(sum(max(-mom[b], 0) for b in kin.BODIES))
