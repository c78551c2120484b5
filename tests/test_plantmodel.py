"""The extended plant (swingfree.plantmodel): reduction to the nominal simulation, servo actuators,
the elastic sling and the payload force, each against a closed form or an independent oracle."""

import math

import casadi as ca
import numpy as np
import pytest

from swingfree.control.controller import Command
from swingfree.errors import ParameterError
from swingfree.plantmodel import ActuatorModel, PlantModel
from swingfree.problem import load_problem
from swingfree.simulate import SimulationSettings, simulate

from .test_problem_cli import ROOT


@pytest.fixture(scope="module")
def fig5b():
    return load_problem(ROOT / "problems" / "paper_fig5b.toml")


class JointRamp:
    """Set-points q_set(t) = q0 + step + rate t (a step at t = 0 and a ramp), in closed form."""

    def __init__(self, q0, step, rate, t_end):
        self.q0, self.step, self.rate = (np.asarray(v, float) for v in (q0, step, rate))
        self.t_motion, self.breakpoints = t_end, (0.0, t_end)

    def symbolic(self, t):
        return ca.DM(self.q0 + self.step) + ca.DM(self.rate) * t, ca.DM(self.rate), ca.DM.zeros(3)

    def evaluate(self, ts):
        ts = np.atleast_1d(np.asarray(ts, float))[:, None]
        return self.q0 + self.step + self.rate * ts, np.broadcast_to(self.rate, (ts.size, 3)), np.zeros((ts.size, 3))


def _command(problem, t0, h=0.05):
    """A closed-loop Command of one period on the quintic's task motion at t0."""
    tr, prof = problem.trajectory, problem.trajectory.profile
    y, yd, ydd = (v[0] for v in prof.values(np.array([t0])))
    task = np.array([tr.x_h, y, tr.phi, 0.0, yd, 0.0, 0.0, ydd, 0.0])
    return Command(t0, t0 + h, task, np.array([0.0, prof.jerk(np.array([t0 + h / 2]))[0], 0.0]), problem.model.ik_rates)


def test_ideal_plant_reproduces_simulate(fig5b):
    """Ideal joints, rigid sling, no force: the quintic over 15 s and a closed-loop period as ``simulate``."""
    pm = PlantModel(fig5b.model, settings=fig5b.simulation)
    tr = fig5b.trajectory
    x0 = pm.initial_state(tr.evaluate([0.0])[0][0], fig5b.initial_swing)
    assert pm.n_state == 6 and pm.extension is None
    r, x1 = pm.advance(tr, 0.0, 15.0, x0)
    ref = simulate(fig5b.model, tr, 15.0, x0=x0, settings=fig5b.simulation)
    assert r.ts.size == ref.ts.size and r.extra == {}
    for name in ("q", "qd", "qdd", "us_dyn", "normal_forces", "tau"):
        np.testing.assert_allclose(getattr(r, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name)
    np.testing.assert_array_equal(x1, np.r_[ref.q[-1, [0, 4, 5]], ref.qd[-1, [0, 4, 5]]])
    cmd = _command(fig5b, 6.0)
    xk = pm.with_passive(x1, np.r_[ref.q[1200, [0, 4, 5]], ref.qd[1200, [0, 4, 5]]])
    r, _ = pm.advance(cmd, cmd.t0, cmd.t1, xk)
    ref = simulate(fig5b.model, cmd, cmd.t1, x0=xk, t0=cmd.t0, settings=fig5b.simulation)
    for name in ("q", "qd", "qdd", "us_dyn", "swing"):
        np.testing.assert_allclose(getattr(r, name), getattr(ref, name), rtol=0, atol=1e-9, err_msg=name)


def _servo_run(problem, tau, step, rate, limit=None, t_end=1.0):
    pm = PlantModel(problem.model, ActuatorModel(tau, limit), settings=problem.simulation)
    q0 = problem.trajectory.evaluate([0.0])[0][0]
    x0 = pm.initial_state(q0)
    r, x1 = pm.advance(JointRamp(q0, step, rate, t_end), 0.0, t_end, x0)
    return pm, q0, r, x1


def test_servo_step_and_ramp_follow_the_first_order_law(fig5b):
    """q(t) = q_set(t) - step e^(-t/tau) - rate tau (1 - e^(-t/tau)): the step's decay and the ramp's lag tau q_d."""
    tau, step, rate = 0.15, np.array([0.02, -0.01, 0.0]), np.array([0.0, 0.0, 0.05])
    pm, q0, r, x1 = _servo_run(fig5b, tau, step, rate)
    assert pm.n_state == 9
    t = r.ts[:, None]
    decay = np.exp(-t / tau)
    expected = q0 + step + rate * t - step * decay - rate * tau * (1 - decay)
    np.testing.assert_allclose(r.q[:, 1:4], expected, rtol=0, atol=1e-7)
    np.testing.assert_allclose(r.qd[:, 1:4], step / tau * decay + rate * (1 - decay), rtol=0, atol=1e-6)
    np.testing.assert_allclose(r.qdd[:, 1:4], (rate - step / tau) / tau * decay, rtol=0, atol=1e-5)
    lag = (q0 + step + rate * 1.0) - r.q[-1, 1:4]
    assert lag[2] == pytest.approx(rate[2] * tau * (1 - math.exp(-1.0 / tau)), rel=1e-5)
    np.testing.assert_array_equal(x1[6:9], r.q[-1, 1:4])
    np.testing.assert_allclose(r.extra["theta2_set"], q0[0] + step[0], atol=1e-15)


def test_servo_speed_clip_holds(fig5b):
    """A step larger than limit tau: the joint moves at the limit, then decays from (q_set - q) = limit tau."""
    tau, lim = 0.15, (0.1, 0.8, 1.0)
    step = np.array([0.1, 0.0, 0.0])
    _, q0, r, _ = _servo_run(fig5b, tau, step, np.zeros(3), lim, t_end=1.5)
    assert np.max(np.abs(r.qd[:, 1:4]) - np.array(lim)) <= 1e-9
    t = r.ts
    t_c = (step[0] - lim[0] * tau) / lim[0]  # 0.85 s at the limit
    expected = np.where(t < t_c, q0[0] + lim[0] * t, q0[0] + step[0] - lim[0] * tau * np.exp(-(t - t_c) / tau))
    np.testing.assert_allclose(r.q[:, 1], expected, rtol=0, atol=1e-7)
    assert np.all(r.qdd[t < t_c - 0.01, 1] == 0.0)


def test_bad_actuator_values_are_refused():
    with pytest.raises(ParameterError, match="time_constant"):
        ActuatorModel(-0.1)
    with pytest.raises(ParameterError, match="speed_limit"):
        ActuatorModel(0.1, (0.5, 0.0, 1.0))
    with pytest.raises(ParameterError, match="needs a time_constant"):
        ActuatorModel(0.0, (0.5, 0.5, 1.0))
    from swingfree.model import Excavator
    from swingfree.plantmodel import PayloadForce

    with pytest.raises(ParameterError, match="sling_stiffness"):
        PlantModel(Excavator.paper(), sling_stiffness=0.0)
    with pytest.raises(ParameterError, match="duration"):
        PayloadForce(1.0, 0.0, 300.0)


# ---------------------------------------------------------------------- elastic sling
K_SLING = 2.0e6  #: N/m, the issue's sling


def _at_rest(problem, pm, t_end, x0):
    q0 = problem.trajectory.evaluate([0.0])[0][0]
    return pm.advance(JointRamp(q0, np.zeros(3), np.zeros(3), t_end), 0.0, t_end, x0)


def test_sling_static_stretch_is_an_equilibrium(fig5b):
    """At rest the stretch is m5 g / k_s and stays there (the state does not move)."""
    pm = PlantModel(fig5b.model, sling_stiffness=K_SLING, settings=fig5b.simulation)
    p = fig5b.model.params
    x0 = pm.initial_state(fig5b.trajectory.evaluate([0.0])[0][0])
    assert pm.n_state == 8 and x0[6] == pytest.approx(p.m5 * p.g / K_SLING, rel=1e-12)
    r, x1 = _at_rest(fig5b, pm, 2.0, x0)
    assert np.max(np.abs(r.extra["sling_stretch"] - p.m5 * p.g / K_SLING)) < 1e-9
    np.testing.assert_allclose(r.extra["sling_tension"], p.m5 * p.g, rtol=1e-6)
    assert np.max(np.abs(x1 - x0)) < 1e-9 and not r.events
    # the supports carry the whole weight, and u_s^dyn is the rigid plant's at rest (same load line through P)
    weight = p.g * sum(getattr(p, f"m{i}") for i in range(1, 6))
    np.testing.assert_allclose(r.normal_forces.sum(axis=1), weight, rtol=1e-9)
    rigid = PlantModel(fig5b.model, settings=fig5b.simulation)
    r0, _ = _at_rest(fig5b, rigid, 2.0, x0[:6])
    np.testing.assert_allclose(r.us_dyn, r0.us_dyn, rtol=1e-9)


def _linear_oracle(model, qa0, k_s):
    """Mass and stiffness (4, 4) of (theta1, theta5, s, eps) about the rest state, from the *rigid* model with the
    statically stretched sling: M_rigid plus the payload's axial coupling m5 e . dP/dq (e = down the sling),
    K_rigid (finite differences of gravity and supports) plus k_s; e is normal to dR/dtheta1,5, so no more terms."""
    from swingfree import kinematics as kin
    from swingfree.model import Excavator

    p = model.params
    rig = Excavator.from_params(p.replace(L6x=p.L6x + p.m5 * p.g / k_s))
    q = rig.equilibrium(qa0)
    passive, h = [0, 4, 5], 1e-6

    def forces(qq):
        return (rig.support_generalized_forces(qq, np.zeros(6), unilateral=False) - rig.bias(qq, np.zeros(6)))[passive]

    m, k = np.zeros((4, 4)), np.zeros((4, 4))
    m[:3, :3], m[3, 3], k[3, 3] = rig.mass_matrix(q)[np.ix_(passive, passive)], p.m5, k_s
    for j, c in enumerate(passive):
        dq = np.zeros(6)
        dq[c] = h
        k[:3, j] = -(forces(q + dq) - forces(q - dq)) / (2 * h)
        dpy = (kin.points(p, q + dq)["P"][1] - kin.points(p, q - dq)["P"][1]) / (2 * h)
        m[3, j] = m[j, 3] = -p.m5 * dpy
    return m, k


def test_sling_axial_frequency_and_energy_against_the_linear_oracle(fig5b):
    """Started on the oracle's axial mode (1 mm), the stretch oscillates at its frequency (within 1e-4, the
    brief asks 1 %); with every damper off and bilateral supports the energy is conserved."""
    import scipy.linalg

    from swingfree.model import Excavator

    model = Excavator.from_params(fig5b.model.params.replace(b=0.0))
    qa0 = fig5b.trajectory.evaluate([0.0])[0][0]
    m, k = _linear_oracle(model, qa0, K_SLING)
    w2, modes = scipy.linalg.eigh(k, m)
    axial = int(np.argmax(np.abs(modes[3]) / np.linalg.norm(modes, axis=0)))
    omega = math.sqrt(w2[axial])
    assert omega > 1.2 * math.sqrt(K_SLING / model.params.m5)  # the machine's compliance matters: not one mass
    pm = PlantModel(model, sling_stiffness=K_SLING, settings=SimulationSettings(unilateral=False),
                    sling_damping_ratio=0.0)
    x0 = pm.initial_state(qa0)
    x = x0.copy()
    x[[0, 1, 2, 6]] += modes[:, axial] / modes[3, axial] * 1e-3
    r, _ = _at_rest(fig5b, pm, 3.0, x)
    e = r.extra["sling_stretch"] - x0[6]
    i = np.flatnonzero((e[1:] > 0) != (e[:-1] > 0))
    tz = r.ts[i] + (r.ts[i + 1] - r.ts[i]) * e[i] / (e[i] - e[i + 1])
    assert tz.size > 20
    assert math.pi * (tz.size - 1) / (tz[-1] - tz[0]) == pytest.approx(omega, rel=1e-4)
    # energy, nonlinear: 5 deg of swing and 5 mm of stretch
    x = pm.with_passive(x0, x0[:6] + np.array([0.0, math.radians(5.0), 0.0, 0.0, 0.0, 0.0]))
    x[6] += 5e-3
    r, _ = _at_rest(fig5b, pm, 4.0, x)
    energy = pm.energy(r)
    swing_energy = model.params.m5 * model.params.g * model.params.L6x * (1 - math.cos(math.radians(5.0)))
    assert np.ptp(r.extra["sling_stretch"]) > 9e-3 and np.ptp(r.swing) > math.radians(9.0)
    assert np.ptp(energy) < 1e-6 * swing_energy


def test_stiff_sling_converges_to_the_rigid_one(fig5b):
    """The Fig. 5b quintic over 15 s: the elastic plant's motion approaches the rigid one as 1 / k_s."""
    tr = fig5b.trajectory
    qa0 = tr.evaluate([0.0])[0][0]
    rigid = PlantModel(fig5b.model, settings=fig5b.simulation)
    r0, _ = rigid.advance(tr, 0.0, 15.0, rigid.initial_state(qa0, fig5b.initial_swing))
    diffs = {}
    for k_s in (1e7, 1e8):
        pm = PlantModel(fig5b.model, sling_stiffness=k_s, settings=fig5b.simulation)
        r, _ = pm.advance(tr, 0.0, 15.0, pm.initial_state(qa0, fig5b.initial_swing))
        late = r.ts > 1.0  # after the axial ring-down of the released initial swing
        diffs[k_s] = (np.max(np.abs(r.swing - r0.swing)), np.max(np.abs(r.q[:, 0] - r0.q[:, 0])),
                      np.max(np.abs(r.us_dyn - r0.us_dyn)[late]), abs(r.us_dyn.min() - r0.us_dyn.min()))
    stiff, soft = np.array(diffs[1e8]), np.array(diffs[1e7])
    assert np.all(stiff < [1e-3, 1e-5, 2e-3, 1e-4]), stiff  # measured: 5.1e-4 rad, 5.5e-6 rad, 1.1e-3, 3.2e-5
    assert np.all(stiff < 0.2 * soft), (stiff, soft)


def test_slack_sling_carries_nothing_and_is_reported(fig5b):
    """Started 5 mm short of taut, the payload falls freely (R(t) = R(0) - g t^2 / 2 e_y from rest) until the
    sling tightens; a 'taut' event is logged there and the tension is zero while slack."""
    from swingfree import kinematics as kin

    p = fig5b.model.params
    pm = PlantModel(fig5b.model, sling_stiffness=K_SLING, settings=fig5b.simulation)
    x = pm.initial_state(fig5b.trajectory.evaluate([0.0])[0][0])
    x[6] = -5e-3
    r, _ = _at_rest(fig5b, pm, 0.1, x)
    taut = [e for e in r.events if e.support == "sling"]
    assert taut and taut[0].kind == "taut" and 0.02 < taut[0].t < math.sqrt(2 * 5e-3 / p.g)
    slack = r.extra["sling_stretch"] <= 0
    assert slack[0] and np.all(r.extra["sling_tension"][slack] == 0.0) and r.extra["sling_tension"].max() > p.m5 * p.g
    px, py = kin.points(p, r.q.T)["P"]
    length = p.L6x + r.extra["sling_stretch"]
    angle = r.q[:, 0] + r.q[:, 1] + r.q[:, 2] + r.q[:, 3] + p.delta + r.q[:, 4]
    rx, ry = px + length * np.cos(angle), py + length * np.sin(angle)
    t = r.ts[slack]
    np.testing.assert_allclose(rx[slack], rx[0], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ry[slack], ry[0] - p.g * t**2 / 2, rtol=0, atol=1e-9)
    assert np.all(r.ts[slack] < taut[0].t) and np.all(r.ts[~slack] > taut[0].t)


# ---------------------------------------------------------------------- payload force
def test_payload_force_swings_the_pendulum_as_the_closed_form(fig5b):
    """100 N for 0.5 s on the payload hanging at rest: theta5's swing is the small-angle pendulum's response
    phi'' + g/L phi = F(t) / (m5 L) to the ramped force (Duhamel, closed form), within 1 % of its peak on a
    machine with 100x stiffer supports (on the nominal one the pivot's own motion makes it about 10 %)."""
    from swingfree.model import Excavator
    from swingfree.plantmodel import FORCE_RAMP, PayloadForce

    p = fig5b.model.params
    force, t0, duration = 100.0, 1.0, 0.5
    pm = PlantModel(Excavator.from_params(p.replace(k=100 * p.k)), forces=(PayloadForce(t0, duration, force),),
                    settings=fig5b.simulation)
    r, _ = _at_rest(fig5b, pm, 8.0, pm.initial_state(fig5b.trajectory.evaluate([0.0])[0][0]))
    w = math.sqrt(p.g / p.L6x)

    def ramp_response(tt):
        return np.where(tt > 0, tt - np.sin(w * tt) / w, 0.0)

    t = r.ts
    phi = force / (p.m5 * p.L6x * FORCE_RAMP * w**2) * (
        ramp_response(t - t0) - ramp_response(t - t0 - FORCE_RAMP) - ramp_response(t - t0 - duration)
        + ramp_response(t - t0 - duration - FORCE_RAMP))
    assert np.max(np.abs(r.swing[t < t0])) < 1e-12
    assert np.trapezoid(r.extra["payload_force"], t) == pytest.approx(force * duration, rel=1e-9)
    assert np.max(np.abs(r.swing - phi)) < 0.01 * np.max(np.abs(phi))
    assert np.max(np.abs(phi)) > 4e-3


# ---------------------------------------------------------------------- engines and overturn
def test_extended_plant_on_cvodes_scipy_and_samples_agree(fig5b):
    """Lag (one joint on its speed limit), elastic sling and a force on the Fig. 5b quintic: CVODES on the closed
    form, DOP853 on it and DOP853 on its 200 Hz samples (an executed.csv) give the same motion."""
    from swingfree.plantmodel import PayloadForce
    from swingfree.trajectories import SampledTrajectory

    tr = fig5b.trajectory
    args = (ActuatorModel(0.15, (0.6, 0.8, 0.2)), K_SLING, (PayloadForce(3.0, 1.5, 300.0),))
    cv = PlantModel(fig5b.model, *args, settings=fig5b.simulation)
    dop = PlantModel(fig5b.model, *args, settings=SimulationSettings(method="DOP853"))
    x0 = cv.initial_state(tr.evaluate([0.0])[0][0], fig5b.initial_swing)
    ra, xa = cv.advance(tr, 0.0, 8.0, x0)
    assert np.max(np.abs(ra.qd[:, 3])) == pytest.approx(0.2, abs=1e-12)  # the clip is active
    ts = np.arange(0.0, 12.0 + 1e-9, 1 / 200)
    for traj, plant in ((tr, dop), (SampledTrajectory(ts, *tr.evaluate(ts)), cv)):
        r, x = plant.advance(traj, 0.0, 8.0, x0)
        assert r.ts.size == ra.ts.size and sorted(r.extra) == sorted(ra.extra)
        np.testing.assert_allclose(r.q, ra.q, rtol=0, atol=1e-7)  # measured: 3e-9
        np.testing.assert_allclose(r.us_dyn, ra.us_dyn, rtol=0, atol=1e-6)
        np.testing.assert_allclose(x, xa, rtol=0, atol=1e-6)


def test_a_push_overturns_the_machine_and_the_run_stops(fig5b):
    """40 kN outwards on the payload for 3 s tips the machine: the run stops at |theta1| = overturn_pitch with
    the 'overturned' event, the state there returned."""
    from swingfree.plantmodel import PayloadForce

    pm = PlantModel(fig5b.model, ActuatorModel(0.1), K_SLING, (PayloadForce(0.5, 3.0, 4.0e4),),
                    settings=fig5b.simulation)
    r, x = _at_rest(fig5b, pm, 6.0, pm.initial_state(fig5b.trajectory.evaluate([0.0])[0][0]))
    assert r.events[-1].kind == "overturned" and r.ts[-1] == r.events[-1].t < 6.0
    assert abs(x[0]) == pytest.approx(fig5b.simulation.overturn_pitch, abs=1e-6) and x.shape == (11,)
