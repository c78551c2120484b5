"""Sampled trajectories on CVODES: the samples' own piecewise polynomial as CasADi Functions
(``trajectories.SampledMotion``) against scipy's evaluation, a closed form and DOP853."""

import dataclasses

import numpy as np
import pytest

from swingfree.engines import CvodesEngine, ScipyEngine
from swingfree.plantmodel import ActuatorModel, PlantModel
from swingfree.problem import load_problem
from swingfree.simulate import simulate
from swingfree.trajectories import SampledTrajectory

from .test_problem_cli import ROOT


@pytest.fixture(scope="module")
def fig5b():
    return load_problem(ROOT / "problems" / "paper_fig5b.toml")


def _samples(trajectory, rate=200.0, t_end=None):
    ts = np.arange(0.0, (t_end or trajectory.t_motion) + 1e-9, 1 / rate)
    return SampledTrajectory(ts, *trajectory.evaluate(ts))


@pytest.mark.parametrize("uniform", [True, False])
def test_sampled_motion_is_the_samples_own_interpolation(uniform):
    rng = np.random.default_rng(3)
    ts = np.linspace(0.0, 3.0, 61) if uniform else np.sort(np.r_[0.0, rng.uniform(0.0, 3.0, 60), 3.0])
    w = np.array([1.0, 2.0, 3.0])
    tr = SampledTrajectory(ts, np.sin(ts[:, None] * w), np.cos(ts[:, None] * w) * w, -np.sin(ts[:, None] * w) * w**2)
    motion, theta = tr.parametric()
    assert theta.size == 0
    fn = motion.function()
    tt = np.r_[-0.5, ts[0], np.linspace(0.0, 3.0, 997), ts[-1], 3.5]
    got = [np.hstack([np.asarray(v).ravel() for v in fn(t)]) for t in tt]
    want = np.hstack(tr.evaluate(tt))
    err = np.abs(np.array(got) - want).max(axis=0)
    assert err[0:3].max() < 1e-12 and err[3:6].max() < 1e-9 and err[6:9].max() < 1e-6  # measured 9e-15, 6e-12, 7e-9


def test_samples_run_on_cvodes_as_the_closed_form(fig5b, monkeypatch):
    """The Fig. 5b quintic and its 200 Hz samples: the same motion to 1e-8 rad on CVODES, at a similar cost."""
    closed = simulate(fig5b)
    made = []
    real = CvodesEngine.__init__

    def spy(self, *args, **kwargs):
        made.append(args[1])
        real(self, *args, **kwargs)

    monkeypatch.setattr(CvodesEngine, "__init__", spy)
    sampled_tr = _samples(fig5b.trajectory)
    sampled = simulate(fig5b.model, sampled_tr, fig5b.t_end, initial_swing=fig5b.initial_swing,
                       settings=fig5b.simulation)
    assert any(m is sampled_tr for m in made)  # CVODES, not the DOP853 fallback
    np.testing.assert_allclose(sampled.q, closed.q, rtol=0, atol=1e-8)  # measured 1.4e-9
    np.testing.assert_allclose(sampled.us_dyn, closed.us_dyn, rtol=0, atol=1e-7)  # measured 1.0e-8
    # the samples' jerk jumps every 5 ms cost CVODES some steps (measured 5050 against 3203 evaluations)
    assert sampled.stats["rhs_evaluations"] < 3 * closed.stats["rhs_evaluations"]


def test_extended_plant_on_samples_runs_on_cvodes_and_agrees_with_dop853(fig5b, monkeypatch):
    """Lagging joints on 200 Hz set-point samples of 4 s of the quintic: CVODES and DOP853 agree."""
    sampled = _samples(fig5b.trajectory, t_end=4.0)
    plant = PlantModel(fig5b.model, ActuatorModel(0.15, (0.6, 0.8, 1.0)), settings=fig5b.simulation)
    dop = PlantModel(fig5b.model, ActuatorModel(0.15, (0.6, 0.8, 1.0)),
                     settings=dataclasses.replace(fig5b.simulation, method="DOP853"))
    x0 = plant.initial_state(sampled.evaluate([0.0])[0][0], fig5b.initial_swing)
    kinds = []
    for p in (plant, dop):
        make = p._engine
        monkeypatch.setattr(p, "_engine", lambda *a, make=make: kinds.append(type(make(*a))) or make(*a))
    r1, x1 = plant.advance(sampled, 0.0, 4.0, x0)
    r2, x2 = dop.advance(sampled, 0.0, 4.0, x0)
    assert kinds[0] is CvodesEngine and issubclass(kinds[-1], ScipyEngine)
    np.testing.assert_allclose(r1.q, r2.q, rtol=0, atol=1e-7)
    np.testing.assert_allclose(x1, x2, rtol=0, atol=1e-6)


def test_a_plan_csv_runs_as_its_samples(fig5b, tmp_path):
    """plan.csv holds the samples' doubles (``report.write_csv``), so a re-read plan runs on CVODES with the
    same steps as the samples themselves (with the 10 digits written before, the Fig. 5b plan's plan.csv took
    8x the evaluations of its samples)."""
    from swingfree.report import write_csv
    from swingfree.trajectories import PLAN_COLUMNS

    ts = np.arange(0.0, fig5b.trajectory.t_motion + 1e-9, 1 / 200.0)
    values = np.hstack([ts[:, None], *fig5b.trajectory.evaluate(ts)])
    tr = SampledTrajectory(ts, values[:, 1:4], values[:, 4:7], values[:, 7:10])
    write_csv(tmp_path / "plan.csv", dict(zip(PLAN_COLUMNS, values.T)))
    back = SampledTrajectory.from_csv(tmp_path / "plan.csv")
    tt = np.linspace(0.0, ts[-1], 3001)
    np.testing.assert_array_equal(np.hstack(back.evaluate(tt)), np.hstack(tr.evaluate(tt)))
    runs = [simulate(fig5b.model, t, fig5b.t_end, initial_swing=fig5b.initial_swing, settings=fig5b.simulation)
            for t in (tr, back)]
    assert runs[1].stats["rhs_evaluations"] == runs[0].stats["rhs_evaluations"]
    np.testing.assert_array_equal(runs[1].q, runs[0].q)
