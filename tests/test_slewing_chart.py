"""Dynamic over-side ratings (issue 20 part 6): a slewed chart row rates the motion into its cell at its slew angle
on the 3-D simulator by the planar chart's bisection, with the planar criteria made 3-D (``slewing.dynrating``);
``chart.csv`` has one row per cell and slew angle and the ratios to over front are reported for every rating."""

import math

import numpy as np
import pytest

from swingfree import chart as chart_mod
from swingfree import kinematics as kin
from swingfree.chart import KG_TOL, cell, machine_hydraulics, ratio_ranges, side_ratios, slewed_tables
from swingfree.slewing import dynrating

from .test_slewing_plan import TEST_SETTINGS

CHART = ('[payload]\nmass = 2500.0\nsling_length = 1.5\n[chart]\nradii = [5.0]\nheights = [1.0]\n'
         'drop = 1.0\nduration = 4.0\nswing_deg = 5.0\nslew_deg = [0.0, 90.0]\n')


@pytest.fixture(scope="module")
def slewed_row(tmp_path_factory):
    """The over-side row of the cell (5, 1) m with the quintic's dynamic rating; the plan's is left out here (a plan
    per bisection step; ``planned_run`` is tested once below)."""
    path = tmp_path_factory.mktemp("chart") / "chart.toml"
    path.write_text(CHART)
    mp = pytest.MonkeyPatch()
    mp.setattr(dynrating, "planned_run", lambda *args, **kw: (None, "not planned in this test"))
    try:
        row = cell(str(path), 5.0, 1.0, slew=math.pi / 2)
    finally:
        mp.undo()
    return str(path), row


def _cell_h(problem, radius=5.0, height=1.0):
    p = problem.model.params
    return tuple(float(v) for v in kin.cutting_edge_for_lift_point(p, radius, height + p.yB, problem.chart["phi"]))


def test_a_slewed_row_has_the_quintic_dynamic_rating_at_the_bisection_boundary(slewed_row):
    path, row = slewed_row
    assert row["slew_deg"] == pytest.approx(90.0) and row["tipping_edge"] == "left"
    static, rated = row["rated_static_kg"], row["rated_quintic_kg"]
    assert rated is not None and KG_TOL < rated < static     # the swing of the motion costs load over the side
    assert "planned: no payload passes (not planned in this test)" in row["note"]
    problem = chart_mod._problem(path)
    hyd = machine_hydraulics(problem)
    x_h, y_h = _cell_h(problem)
    runs = {"runs": 0, "plans": 0}
    at, _ = dynrating.quintic_run(problem, x_h, y_h, rated, runs, math.pi / 2)
    above, _ = dynrating.quintic_run(problem, x_h, y_h, rated + KG_TOL, runs, math.pi / 2)
    assert dynrating.passes(at, row["us_static_at_rated"], hyd)           # the rating passes ...
    assert not dynrating.passes(above, row["us_static_at_rated"], hyd)    # ... and kg_tol more does not
    assert at.us_dyn.min() >= row["us_static_at_rated"] > above.us_dyn.min()   # u_s binds in this cell
    # the motion into the cell: slew held at 90 deg, H lowered 1 m in 4 s, starting with 5 deg of swing
    np.testing.assert_allclose(at.q[:, 7], math.pi / 2, atol=1e-12)
    assert math.degrees(at.swing[0]) == pytest.approx(5.0, abs=1e-4) and at.ts[-1] == pytest.approx(7.0)


def test_the_3d_criteria_fail_on_two_tyres_off_or_an_overturn(slewed_row):
    path, row = slewed_row
    problem = chart_mod._problem(path)
    hyd = machine_hydraulics(problem)
    x_h, y_h = _cell_h(problem)
    heavy, _ = dynrating.quintic_run(problem, x_h, y_h, 2.0 * row["tipping_kg"], {"runs": 0}, math.pi / 2)
    lifted = np.sum(heavy.normal_forces <= 0.0, axis=1).max()
    assert lifted >= 2 or any(e.kind == "overturned" for e in heavy.events)
    assert not dynrating.passes(heavy, 0.0, hyd)                          # even with no u_s floor


def test_the_slewing_plan_into_a_slewed_cell_starts_with_the_swing_and_beats_the_quintic(slewed_row):
    path, row = slewed_row
    problem = chart_mod._problem(path)
    x_h, y_h = _cell_h(problem)
    runs = {"runs": 0, "plans": 0}
    mass = row["rated_quintic_kg"] + 100.0                                 # the quintic fails here
    result, why = dynrating.planned_run(problem, x_h, y_h, mass, runs, math.pi / 2, settings=TEST_SETTINGS)
    assert result is not None, why
    assert runs["plans"] == 1 and math.degrees(result.swing[0]) == pytest.approx(5.0, abs=1e-4)
    # the plan starts and ends at 90 deg; between, the OCP may turn the slew drive a little (0.06 deg measured)
    assert result.q[0, 7] == pytest.approx(math.pi / 2, abs=1e-12) and result.q[-1, 7] == pytest.approx(math.pi / 2)
    assert np.abs(result.q[:, 7] - math.pi / 2).max() < math.radians(0.1)
    assert dynrating.passes(result, row["us_static_at_rated"], machine_hydraulics(problem))


def test_the_ratios_to_over_front_cover_every_rating():
    rows = [{"radius_m": 5.0, "height_m": 1.0, "slew_deg": 0.0, "rated_static_kg": 3000.0,
             "rated_quintic_kg": 2500.0, "rated_planned_kg": 2800.0},
            {"radius_m": 5.0, "height_m": 1.0, "slew_deg": 90.0, "rated_static_kg": 1500.0,
             "rated_quintic_kg": 1000.0, "rated_planned_kg": None},
            {"radius_m": 6.0, "height_m": 1.0, "slew_deg": 0.0, "rated_static_kg": 2000.0,
             "rated_quintic_kg": 1000.0, "rated_planned_kg": 1500.0},
            {"radius_m": 6.0, "height_m": 1.0, "slew_deg": 90.0, "rated_static_kg": 1200.0,
             "rated_quintic_kg": 1100.0, "rated_planned_kg": 1200.0}]
    q = side_ratios(rows)
    assert [v["ratio"] for v in q] == [0.5, 0.6]
    assert [v["quintic_ratio"] for v in q] == [0.4, 1.1] and [v["planned_ratio"] for v in q] == [None, 0.8]
    ranges = {v["rating"]: v for v in ratio_ranges(rows)}
    assert ranges["static"] == {"slew_deg": 90.0, "rating": "static", "min": 0.5, "max": 0.6, "cells": 2, "below": 2}
    assert ranges["quintic"]["below"] == 1 and ranges["planned"]["cells"] == 1
    text = "\n".join(slewed_tables(rows, [5.0, 6.0], [1.0]))
    assert "## Ratio slewed 90 deg / over front (quintic rated loads)" in text and "| 1 | 0.400 | 1.100 |" in text
    assert "## Dynamic rated load, slewing OCP slewed 90 deg [kg]" in text and "| 1 | — | 1,200 |" in text
