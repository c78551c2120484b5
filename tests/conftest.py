import math

import numpy as np
import pytest

from swingfree import Excavator
from swingfree.simulate import simulate
from swingfree.trajectories import Quintic, TaskSpaceTrajectory


@pytest.fixture(scope="session")
def model():
    return Excavator.paper()


@pytest.fixture(scope="session")
def heavy_model():
    return Excavator.paper(m5=4300.0)


def paper_trajectory(model, t_f=12.0):
    return TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(4.0, -4.5, t_f), math.pi)


@pytest.fixture(scope="session")
def fig5a(model):
    return simulate(model, paper_trajectory(model), 15.0)


@pytest.fixture(scope="session")
def fig7(heavy_model):
    return simulate(heavy_model, paper_trajectory(heavy_model), 17.0, initial_swing=math.radians(-7.0))


def random_state(rng, n=6):
    """A plausible configuration: base near level, arm in its working range."""
    q = np.array([
        rng.uniform(-0.05, 0.05), rng.uniform(0.2, 1.3), rng.uniform(-2.6, -0.6),
        rng.uniform(2.0, 4.5), rng.uniform(-1.0, 1.0), rng.uniform(-0.05, 0.02),
    ])
    qd = rng.normal(0.0, 0.3, 6)
    qdd = rng.normal(0.0, 1.0, 6)
    return q, qd, qdd
