import math

from swingfree import Excavator
from swingfree.simulate import simulate
from swingfree.validation import torque_comparison

from .conftest import paper_trajectory


def _measured(model, t_end=8.0):
    """'Measurements' made by a model: joint samples and the torques that drove them."""
    tr = paper_trajectory(model, t_f=6.0)
    r = simulate(model, tr, t_end, initial_swing=math.radians(-5.0))
    return r.ts, r.q[:, 1:4], r.qd[:, 1:4], r.qdd[:, 1:4], r.tau


def test_the_model_reproduces_its_own_torques():
    truth = Excavator.paper(m5=2500.0)
    ts, qa, qad, qadd, tau = _measured(truth)
    v = torque_comparison(truth, ts, qa, qad, qadd, tau, initial_swing=math.radians(-5.0))
    assert v.error < 1e-3


def test_the_torque_error_grows_with_a_parameter_error():
    truth = Excavator.paper(m5=2500.0)
    ts, qa, qad, qadd, tau = _measured(truth)
    errors = [torque_comparison(Excavator.paper(m5=2500.0 * (1 + d)), ts, qa, qad, qadd, tau,
                                initial_swing=math.radians(-5.0)).error for d in (0.05, 0.1, 0.2)]
    assert errors[0] > 0.005
    assert errors[0] < errors[1] < errors[2]
