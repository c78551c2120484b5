"""The CVODES simulator (default since issue #12) against the summaries the DOP853 simulator wrote.

``results/paper/*/summary.json`` were written by the DOP853 simulator (rtol 1e-9,
atol 1e-10) before the switch. The tolerances below are what one decade of rtol
does to those numbers: the largest change over the nine runs when the DOP853
simulator runs at rtol 1e-8 / atol 1e-9 instead (``PYTHONPATH=. python3
scripts/summary_sensitivity.py``, measured 2026-12-14):

    min u_s^dyn 3.7e-8, its time 4.4e-9 s (the same output sample; only the
    overturning run's last sample moves with the event), max dy_A 1.2e-8 m,
    residual swing 1.0e-6 deg, lift-off start and end 4.1e-7 s.

The CVODES simulator changes them by at most 7.6e-10, 2.1e-9 s, 3.0e-9 m,
2.3e-7 deg and 1.1e-7 s (same script), and gives the same events.
"""

import json
import math

import numpy as np
import pytest

from swingfree import load_problem, metrics, simulate
from swingfree.simulate import SimulationSettings
from swingfree.trajectories import Quintic, TaskSpaceTrajectory

from .conftest import paper_trajectory
from .test_problem_cli import ROOT

TOL = {"min_us_dyn": 5e-8, "t_min_us_dyn": 1e-8, "max_dy_A": 2e-8, "residual_swing_deg": 2e-6}
TOL_LIFTOFF = 5e-7  #: s
SCENARIOS = ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7", "paper_fig8", "paper_fig9", "paper_fig10",
             "paper_raise", "paper_fig8_4300kg")


def _problem(name):
    if name == "paper_fig8_4300kg":  # as scripts/reproduce_paper.py makes it
        import tomllib

        from swingfree.problem import problem_from_dict
        data = tomllib.loads((ROOT / "problems/paper_fig8.toml").read_text())
        data["payload"]["mass"] = 4300.0
        return problem_from_dict(data)
    return load_problem(ROOT / f"problems/{name}.toml")


@pytest.mark.parametrize("name", SCENARIOS)
def test_paper_summaries_stay_what_dop853_wrote(name):
    pb = _problem(name)
    assert pb.simulation.method == "cvodes"
    s = metrics.summarize(simulate(pb))
    ref = json.loads((ROOT / f"results/paper/{name}/summary.json").read_text())
    for key, tol in TOL.items():
        if ref[key] is None:  # NaN in the file: the run ended (overturned) before the motion did
            assert math.isnan(s[key]), key
        else:
            assert s[key] == pytest.approx(ref[key], abs=tol), key
    assert [(e["what"], e["kind"]) for e in s["events"]] == [(e["what"], e["kind"]) for e in ref["events"]]
    assert len(s["liftoff_intervals"]) == len(ref["liftoff_intervals"])
    for iv, iv_ref in zip(s["liftoff_intervals"], ref["liftoff_intervals"]):
        assert iv["support"] == iv_ref["support"]
        assert iv["start"] == pytest.approx(iv_ref["start"], abs=TOL_LIFTOFF)
        assert iv["end"] == pytest.approx(iv_ref["end"], abs=TOL_LIFTOFF)
    touchdowns = [e for e in s["events"] if e["kind"] == "touchdown"]
    assert len(touchdowns) == sum(1 for e in ref["events"] if e["kind"] == "touchdown")
    assert s["overturned"] == ref["overturned"] and s["t_end"] == pytest.approx(ref["t_end"], abs=TOL_LIFTOFF)


def test_compiled_and_interpreted_right_hand_sides_give_the_same_run(heavy_model):
    tr = paper_trajectory(heavy_model)
    runs = [simulate(heavy_model, tr, 17.0, initial_swing=math.radians(-7.0),
                     settings=SimulationSettings(compiled=c)) for c in (True, False)]
    assert [(e.support, e.kind) for e in runs[0].events] == [(e.support, e.kind) for e in runs[1].events]
    assert np.abs(runs[0].us_dyn - runs[1].us_dyn).max() < 1e-9
    assert np.abs(runs[0].q - runs[1].q).max() < 1e-10


class _ClosedFormOnly:
    """A trajectory with ``symbolic`` but no ``parametric`` (like a plan): its own, uncompiled machine."""

    def __init__(self, inner):
        self.inner, self.t_motion, self.breakpoints = inner, inner.t_motion, inner.breakpoints

    def symbolic(self, t):
        return self.inner.symbolic(t)

    def evaluate(self, ts):
        return self.inner.evaluate(ts)


def test_a_motion_without_parametric_form_simulates_the_same(heavy_model, fig7):
    tr = _ClosedFormOnly(paper_trajectory(heavy_model))
    r = simulate(heavy_model, tr, 17.0, initial_swing=math.radians(-7.0))
    assert [(e.support, e.kind) for e in r.events] == [(e.support, e.kind) for e in fig7.events]
    assert np.abs(r.us_dyn - fig7.us_dyn).max() < 1e-9


def test_bounds_between_samples_and_a_coarse_output_rate_match_dop853(heavy_model):
    """Duration and end off the 5 ms grid, 10 Hz output (CVODES still checks contacts at 200 Hz)."""
    tr = TaskSpaceTrajectory(heavy_model.ik_rates, 4.0, Quintic(4.0, -4.5, 11.3337), math.pi)
    runs = {m: simulate(heavy_model, tr, 16.1234, initial_swing=math.radians(-7.0),
                        settings=SimulationSettings(method=m, output_rate=10.0)) for m in ("cvodes", "DOP853")}
    a, b = runs["cvodes"], runs["DOP853"]
    assert a.ts.size == b.ts.size == 163 and a.ts[-1] == b.ts[-1] == 16.1234
    assert np.allclose(a.ts[:-1], np.arange(162) / 10.0)
    assert [(e.support, e.kind) for e in a.events] == [(e.support, e.kind) for e in b.events]
    assert any(e.kind == "liftoff" for e in a.events)
    assert max(abs(e.t - f.t) for e, f in zip(a.events, b.events)) < TOL_LIFTOFF
    assert np.abs(a.us_dyn - b.us_dyn).max() < 1e-5
    assert np.abs(a.dy - b.dy).max() < 1e-7


def test_dop853_engine_is_still_there(model, fig5a):
    r = simulate(model, paper_trajectory(model), 15.0, settings=SimulationSettings(method="DOP853"))
    assert r.stats["rhs_evaluations"] > 0 and np.abs(r.us_dyn - fig5a.us_dyn).max() < 1e-7
