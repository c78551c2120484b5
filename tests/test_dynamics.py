"""The Lagrangian model against independent checks."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swingfree import Excavator
from swingfree import kinematics as kin
from swingfree.simulate import SimulationSettings, simulate
from swingfree.trajectories import Quintic, TaskSpaceTrajectory

from .conftest import random_state


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10**6))
def test_mass_matrix_is_symmetric_positive_definite(model, seed):
    q, _, _ = random_state(np.random.default_rng(seed))
    m = model.mass_matrix(q)
    assert np.allclose(m, m.T, rtol=0, atol=1e-9 * np.abs(m).max())
    assert np.linalg.eigvalsh(m).min() > 0.0


def test_kinetic_energy_equals_sum_over_bodies_by_finite_differences(model):
    """T = 1/2 qd' M qd against Koenig's theorem with velocities from numerical differentiation of the points."""
    p = model.params
    rng = np.random.default_rng(1)
    for _ in range(5):
        q, qd, _ = random_state(rng)
        h = 1e-6
        pm, pp = (kin.points(p, q + s * qd) for s in (-h, h))
        t_direct = 0.0
        for body, mass in zip(kin.BODIES, (p.m1, p.m2, p.m3, p.m4, p.m5)):
            c = kin.BODY_CENTRES[body]
            v = (np.array(pp[c]) - np.array(pm[c])) / (2 * h)
            t_direct += 0.5 * mass * v @ v
        w = np.cumsum(qd[:4])  # absolute angular rates of base, boom, stick, bucket
        t_direct += 0.5 * (p.J1 * w[0] ** 2 + p.J2 * w[1] ** 2 + p.J3 * w[2] ** 2 + p.J4 * w[3] ** 2)
        assert 0.5 * qd @ model.mass_matrix(q) @ qd == pytest.approx(t_direct, rel=1e-7)


def test_gravity_vector_is_the_gradient_of_the_paper_potential_12(model):
    p = model.params
    q, _, _ = random_state(np.random.default_rng(2))

    def pg(q):  # equation (12) term by term
        t1, t2, t3, t4, t5, s = q
        s1, c1 = math.sin(t1), math.cos(t1)
        a12, a123, a1234 = t1 + t2, t1 + t2 + t3, t1 + t2 + t3 + t4
        base = p.L1x * s1 + p.L1y * c1 + s
        y2 = base + p.LC2x * math.sin(a12) + p.LC2y * math.cos(a12)
        y3 = base + p.L2x * math.sin(a12) + p.LC3x * math.sin(a123) + p.LC3y * math.cos(a123)
        y4 = base + p.L2x * math.sin(a12) + p.L3x * math.sin(a123) + p.LC4x * math.sin(a1234) + p.LC4y * math.cos(a1234)
        y5 = (base + p.L2x * math.sin(a12) + p.L3x * math.sin(a123) + p.L5x * math.sin(p.delta + a1234)
              + p.L6x * math.sin(p.delta + a1234 + t5))
        return p.g * (p.m1 * s + p.m2 * y2 + p.m3 * y3 + p.m4 * y4 + p.m5 * y5)

    h = 1e-6
    grad = np.array([(pg(q + h * e) - pg(q - h * e)) / (2 * h) for e in np.eye(6)])
    assert model.bias(q, np.zeros(6)) == pytest.approx(grad, rel=1e-6, abs=1e-3)


def test_equilibrium_has_zero_generalized_force(model):
    qa = model.inverse_kinematics(4.0, 4.0, math.pi)
    q = model.equilibrium(qa)
    gen = model.bias(q, np.zeros(6)) + (-model.support_generalized_forces(q, np.zeros(6), unilateral=False))
    weight = 9.81 * 25390
    assert np.abs(gen[list(kin.PASSIVE)]).max() < 1e-9 * weight
    assert model.swing_angle(q) == pytest.approx(0.0, abs=1e-12)
    # both tyres compressed, the front one more (the machine leans towards the load)
    dya, dyb = model.support_deformations(q)
    assert dyb < dya < 0.0


def test_simulation_from_equilibrium_stays_at_rest(model):
    """Started at model.equilibrium with the arm held, every passive coordinate stays put.

    Two sources of drift, each bounded from what sets it:
    - the integrator: the deviation (largest in s, 1.9e-10 m, and at mid-step samples of the
      dense output: it vanishes at the step ends) measured 1.5 times DOP853's per-step
      allowance atol + rtol |q|; allowed 5 times;
    - the root finder: Excavator.equilibrium accepts a residual force of 1e-9 of the weight W,
      which displaces the rest state by up to 1e-9 W / K (K the stiffness of the coordinate:
      2k for the heave, k (xA^2 + xB^2) for the pitch, m5 g L6x for the pendulum), and a
      start that far off oscillates within twice that. Measured residual here: 1e-16 of W.
    """
    qa = model.inverse_kinematics(4.0, 0.0, math.pi)
    hold = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(0.0, 0.0, 1.0), math.pi)
    settings = SimulationSettings()
    r = simulate(model, hold, 5.0, settings=settings)
    q_eq = model.equilibrium(qa)
    p = model.params
    weight = p.g * (p.m1 + p.m2 + p.m3 + p.m4 + p.m5)
    stiffness = {0: p.k * (p.xA**2 + p.xB**2), 4: p.m5 * p.g * p.L6x, 5: 2 * p.k}
    tol = {i: 5 * (settings.atol + settings.rtol * abs(q_eq[i])) + 2 * 1e-9 * weight / k_i
           for i, k_i in stiffness.items()}  # theta1 6.1e-10 rad, theta5 1.6e-8 rad, s 6.7e-10 m
    for i in stiffness:
        assert np.abs(r.q[:, i] - q_eq[i]).max() < tol[i], kin.Q_NAMES[i]
    assert np.all(r.q[:, 1:4] == q_eq[1:4])  # the arm is held exactly
    assert np.abs(r.swing).max() < tol[0] + tol[4]  # the sling's angle from the vertical is theta1 + theta5 + ...


def test_passive_actuated_split_reproduces_equation_15(model):
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd, qdd = random_state(rng)
        xp = np.r_[q[[0, 4, 5]], qd[[0, 4, 5]]]
        qa, qad, qadd = q[1:4], qd[1:4], qdd[1:4]
        mode = np.ones(2)
        xp_dot = np.asarray(model.passive_rhs(xp, qa, qad, qadd, mode)).ravel()
        full_qdd = np.array([xp_dot[3], *qadd, xp_dot[4], xp_dot[5]])
        lhs = model.generalized_forces(q, qd, full_qdd) + (-model.support_generalized_forces(q, qd, unilateral=False))
        tau = np.asarray(model.passive_outputs(xp, qa, qad, qadd, mode)[1]).ravel()
        scale = np.abs(lhs).max()
        assert np.abs(lhs[list(kin.PASSIVE)]).max() < 1e-9 * scale
        assert lhs[list(kin.ACTUATED)] == pytest.approx(tau, rel=1e-9)
        assert tau == pytest.approx(model.torques(q, qd, full_qdd), rel=1e-12)


def test_energy_is_conserved_without_damping(model):
    """b = 0, bilateral supports, actuators locked: T + P_G + P_k constant over 15 s."""
    m = Excavator.paper(b=0.0)
    hold = TaskSpaceTrajectory(m.ik_rates, 4.0, Quintic(0.0, 0.0, 1.0), math.pi)
    r = simulate(m, hold, 15.0, initial_swing=math.radians(25.0), initial_swing_rate=0.3,
                 settings=SimulationSettings(unilateral=False, rtol=1e-11, atol=1e-12))
    energy = np.array([m.energy(q, qd) for q, qd in zip(r.q[::20], r.qd[::20])])
    swing_energy = m.params.m5 * 9.81 * m.params.L6x * (1 - math.cos(math.radians(25)))
    drift = np.abs(energy - energy[0]).max()
    assert drift < 1e-8 * swing_energy, f"energy drift {drift:.3e} J"  # measured 7e-9 J, i.e. 2e-12
    # and the motion is not trivial: the payload keeps swinging, the base rocks
    assert np.abs(np.degrees(r.swing)).max() > 20.0
    assert np.ptp(r.q[:, 0]) > 1e-4


def test_damping_dissipates_energy(model):
    hold = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(0.0, 0.0, 1.0), math.pi)
    r = simulate(model, hold, 6.0, initial_swing=math.radians(15.0), settings=SimulationSettings(unilateral=False))
    energy = np.array([model.energy(q, qd) for q, qd in zip(r.q[::10], r.qd[::10])])
    assert np.all(np.diff(energy) <= 1e-6 * abs(energy[0]))
    assert energy[-1] < energy[0]
