import math

import numpy as np

from swingfree import metrics
from swingfree.simulate import SimulationSettings, simulate
from swingfree.trajectories import SampledTrajectory, to_table

from .conftest import paper_trajectory


def test_paper_fig5a_dynamic_below_static_and_no_liftoff(fig5a):
    s = metrics.summarize(fig5a)
    assert s["liftoff_intervals"] == ()
    assert np.all(fig5a.normal_forces >= 0)
    # below static at rest (tilted base) and while braking the descent; while the descent
    # accelerates (t < t_f / 2) the payload and links weigh less and u_s^dyn can exceed u_s^st
    braking_or_rest = (fig5a.ts < 0.5) | ((fig5a.ts > 6.5) & (fig5a.ts < 12.0)) | (fig5a.ts > 14.0)
    assert np.all(fig5a.us_dyn[braking_or_rest] < fig5a.us_static[braking_or_rest])
    accelerating = (fig5a.ts > 1.0) & (fig5a.ts < 4.0)
    assert np.all(fig5a.us_dyn[accelerating] > fig5a.us_static[accelerating])
    assert 1.2 < s["min_us_dyn"] < s["min_us_static"]
    assert s["residual_swing_deg"] < 0.5


def test_paper_fig7_lifts_off_and_recovers(fig7):
    s = metrics.summarize(fig7)
    assert s["min_us_dyn"] < 1.0
    assert s["max_dy_A"] > 0.01
    assert any(iv["support"] == "A" for iv in s["liftoff_intervals"])
    # while A is off the ground it carries nothing, B carries all
    off = fig7.dy[:, 0] > 1e-6
    assert np.any(off)
    assert np.all(fig7.normal_forces[off, 0] == 0.0)
    assert np.all(fig7.normal_forces >= 0.0)
    # the machine comes back: B stays on the ground throughout
    assert np.all(fig7.dy[:, 1] < 0)


def test_liftoff_events_are_located_on_dy_zero(fig7):
    ev = [e for e in fig7.events if e.kind == "liftoff"]
    assert ev
    for e in ev:
        # the recorded time lies between the grid samples where dy_A changes sign
        k = np.searchsorted(fig7.ts, e.t)
        assert fig7.dy[k - 1, 0] <= 1e-9 and fig7.dy[k, 0] >= -1e-9


def test_result_converges_with_tolerance(heavy_model):
    tr = paper_trajectory(heavy_model)
    a = simulate(heavy_model, tr, 17.0, initial_swing=math.radians(-7.0))
    fine = SimulationSettings(rtol=1e-11, atol=1e-12)
    b = simulate(heavy_model, tr, 17.0, initial_swing=math.radians(-7.0), settings=fine)
    assert abs(a.us_dyn.min() - b.us_dyn.min()) < 1e-6
    assert np.abs(a.dy - b.dy).max() < 1e-6


def test_sampled_trajectory_simulates_like_the_closed_form(model, fig5a):
    ts = np.linspace(0.0, 12.0, 1201)
    t = to_table(paper_trajectory(model), ts)
    r = simulate(model, SampledTrajectory(t[:, 0], t[:, 1:4], t[:, 4:7], t[:, 7:10]), 15.0)
    assert abs(r.us_dyn.min() - fig5a.us_dyn.min()) < 1e-5
    assert np.abs(r.swing - fig5a.swing).max() < 1e-5


def test_summary_keys(fig5a):
    s = metrics.summarize(fig5a)
    for key in ("min_us_dyn", "t_min_us_dyn", "min_us_static", "residual_swing_deg", "max_swing_deg",
                "max_dy_A", "liftoff_intervals", "peak_torques"):
        assert key in s
    assert set(s["peak_torques"]) == {"tau2", "tau3", "tau4"}


def test_liftoff_intervals_from_events():
    from swingfree.simulate import ContactEvent as E
    evs = [E(1.0, "A", "release"), E(1.1, "A", "liftoff"), E(2.0, "A", "touchdown"), E(3.0, "A", "liftoff")]
    assert metrics.liftoff_intervals(evs, 5.0) == [
        {"support": "A", "start": 1.1, "end": 2.0}, {"support": "A", "start": 3.0, "end": 5.0}]
