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
    with pytest.raises(ParameterError, match="cvodes"):
        from swingfree.model import Excavator
        PlantModel(Excavator.paper(), ActuatorModel(0.1), settings=SimulationSettings(method="DOP853"))
