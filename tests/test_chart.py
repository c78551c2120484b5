"""Load chart: static ratings against independent checks, dynamic ratings, bad [chart] input, serial = parallel."""

import csv
import math
import re

import numpy as np
import pytest
import scipy.optimize

from swingfree import Excavator, load_problem
from swingfree import kinematics as kin
from swingfree.chart import (
    HYDRAULIC_SHARE,
    TIPPING_SHARE,
    _quintic_run,
    build_chart,
    cell,
    holding_forces,
    hydraulic_capacity,
    passes,
    static_pose,
    tipping_load,
)
from swingfree.cli import main
from swingfree.errors import ProblemError, SwingfreeError
from swingfree.hydraulics import CYLINDERS, MPA, Hydraulics, Supply
from swingfree.sweep import SweepSettings

from .test_problem_cli import ROOT

CHART = (ROOT / "problems/load_chart.toml").read_text()
HYD = Hydraulics.paper()
KG_TOL = 1000.0  #: coarse bisection, to keep the 2 x 2 chart (run twice) short


def _write(tmp_path, text, name="chart.toml"):
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def _grid(radii, heights, extra=""):
    head = CHART.split("[chart]")[0]
    return f"{head}[chart]\nradii = {radii}\nheights = {heights}\n{extra}"


def _pose(radius=6.0, height=1.0):
    m = Excavator.paper()
    xh, yh = kin.cutting_edge_for_lift_point(m.params, radius, height + m.params.yB, math.pi)
    return m, m.inverse_kinematics(xh, yh, math.pi)


def test_the_lift_point_is_where_the_chart_puts_it():
    m, qa = _pose(6.0, 1.0)
    assert kin.points(m.params, np.r_[0.0, qa, 0.0, 0.0])["P"] == pytest.approx((6.0, 1.0 - 1.04), abs=1e-12)


def test_tipping_load_is_where_static_stability_is_one():
    m, qa = _pose()
    by_brentq = scipy.optimize.brentq(lambda mass: Excavator.paper(m5=mass).static_stability(qa) - 1.0, 100.0, 20000.0,
                                      xtol=1e-6)
    assert tipping_load(m, qa) == pytest.approx(by_brentq, rel=1e-8)


def _relief_ratio(m, qa, mass, hyd=HYD):
    """Largest cylinder force over its relief force, from the model's torques at payload ``mass``."""
    tau = Excavator.paper(m5=mass).torques(static_pose(m, qa), np.zeros(6), np.zeros(6))
    forces = hyd.forces(qa, tau)
    lo, hi = hyd.force_limits()
    return np.max(np.where(forces > 0, forces / hi, forces / lo))


def test_hydraulic_capacity_is_where_a_static_cylinder_force_reaches_its_relief():
    m, qa = _pose(4.0, 3.0)
    cap, cylinder = hydraulic_capacity(m, qa, HYD)
    by_brentq = scipy.optimize.brentq(lambda mass: _relief_ratio(m, qa, mass) - 1.0, 100.0, 40000.0, xtol=1e-6)
    assert cap == pytest.approx(by_brentq, rel=1e-8) and cylinder == "boom"
    assert _relief_ratio(m, qa, 0.99 * cap) < 1.0
    weak = HYD.with_supply(Supply(relief=0.1 * MPA))
    assert hydraulic_capacity(m, qa, weak)[0] == 0.0  # a relief the unloaded arm already exceeds


def test_capacity_rises_with_the_relief_pressure_in_every_cell():
    m = Excavator.paper()
    for radius in (4.0, 5.0, 6.0, 7.0):
        for height in (-3.0, -1.0, 1.0, 3.0):
            try:
                _, qa = _pose(radius, height)
            except SwingfreeError:
                continue
            caps = [hydraulic_capacity(m, qa, HYD.with_supply(Supply(relief=p * MPA)))[0] for p in (25, 32, 40)]
            assert caps[0] < caps[1] < caps[2], (radius, height, caps)


def test_the_hand_worked_cell_of_the_docs_is_the_programs():
    """docs/hydraulics.md works the cell 4 m / 3 m by hand (statics of the weights about E, F, G); the program
    and the number in the docs agree with that statics."""
    m, qa = _pose(4.0, 3.0)
    p = m.params
    pts = kin.points(p, static_pose(m, qa))

    def statics(mass):  # driving torques holding the weights beyond each joint: sum m g (x_i - x_joint)
        bodies = (("C2", p.m2), ("C3", p.m3), ("C4", p.m4), ("P", mass))
        return np.array([sum(mi * p.g * (pts[c][0] - pts[j][0]) for c, mi in bodies[first:])
                         for j, first in (("E", 0), ("F", 1), ("G", 2))])

    a, b = statics(0.0), statics(1.0) - statics(0.0)
    assert holding_forces(m, qa, 1000.0, HYD) == pytest.approx((a + 1000.0 * b) / HYD.arms(qa), rel=1e-10)
    boom_cap = (HYD.force_limits()[1][0] * HYD.arms(qa)[0] - a[0]) / b[0]
    assert hydraulic_capacity(m, qa, HYD)[0] == pytest.approx(boom_cap, rel=1e-10)
    doc = (ROOT / "docs/hydraulics.md").read_text()
    stated = re.search(r"hydraulic capacity of the cell: \*\*([\d,]+) kg\*\*", doc).group(1)
    assert float(stated.replace(",", "")) == pytest.approx(boom_cap, abs=0.5)


@pytest.fixture(scope="module")
def chart_2x2(tmp_path_factory):
    path = _write(tmp_path_factory.mktemp("chart"), _grid([5.0, 6.5], [-1.0, 2.0]))
    serial = build_chart(path, SweepSettings(workers=1, progress=False), kg_tol=KG_TOL)
    parallel = build_chart(path, SweepSettings(workers=2, progress=False), kg_tol=KG_TOL)
    return path, serial, parallel


def _numbers(rows):
    return [{k: v for k, v in r.items() if k not in ("cell_wall_s", "cell_cpu_s", "worker_pid")} for r in rows]


def test_serial_equals_parallel_for_a_2x2_chart(chart_2x2):
    _, serial, parallel = chart_2x2
    assert _numbers(parallel["rows"]) == _numbers(serial["rows"])
    assert len(serial["rows"]) == 4 and all(r["rated_planned_kg"] is not None for r in serial["rows"])


def test_ratings_obey_their_definitions(chart_2x2):
    path, serial, _ = chart_2x2
    problem = load_problem(path)
    for r in serial["rows"]:
        assert r["rated_static_kg"] == pytest.approx(min(TIPPING_SHARE * r["tipping_kg"],
                                                         HYDRAULIC_SHARE * r["hydraulic_kg"]))
        assert 0 < r["rated_quintic_kg"] <= r["rated_static_kg"] and 0 < r["rated_planned_kg"] <= r["rated_static_kg"]
        hydraulic = TIPPING_SHARE * r["tipping_kg"] > HYDRAULIC_SHARE * r["hydraulic_kg"]
        assert r["limited_by"] == ("hydraulics" if hydraulic else "tipping") and r["hydraulic_cylinder"] in CYLINDERS
    # the quintic's rating passes the dynamic criteria and the tolerance more does not
    r = serial["rows"][0]
    runs = [_quintic_run(problem, r["x_H"], r["y_H"], mass, {"runs": 0})[0]
            for mass in (r["rated_quintic_kg"], r["rated_quintic_kg"] + KG_TOL)]
    assert passes(runs[0], r["us_static_at_rated"], HYD) and not passes(runs[1], r["us_static_at_rated"], HYD)


def test_unreachable_cells_get_a_note(tmp_path):
    row = cell(_write(tmp_path, _grid([9.0], [1.0])), 9.0, 1.0)
    assert row["rated_static_kg"] is None and row["note"].startswith("out of reach: point H")
    with pytest.raises(ProblemError, match=r"\[chart\] no cell of the grid can be rated; first cell: out of reach"):
        build_chart(_write(tmp_path, _grid([9.0, 10.0], [1.0]), "far.toml"), SweepSettings(workers=1, progress=False))


@pytest.mark.parametrize("radii, heights, extra, message", [
    ("[]", "[1.0]", "",
     r"\[chart\] radii = \[\] is out of range: expected lift point radii from C1 \[m\]: a non-empty list"),
    ("[5.0, 4.0]", "[1.0]", "", r"\[chart\] radii = \[5.0, 4.0\] is out of range.*strictly increasing"),
    ("[5.0]", "[1.0, nan]", "", r"\[chart\] heights = \[1.0, nan\] is out of range.*finite numbers"),
    ("[5.0]", "[1.0, inf]", "", r"\[chart\] heights .* is out of range"),
    ("[5.0]", "[1.0]", "drop = -1.0", r"\[chart\] drop = -1.0 is out of range: expected lowering into the cell"),
    ("[5.0]", "[1.0]", "duration = -4.0", r"\[chart\] duration = -4.0 is out of range"),
    ("[5.0]", "[1.0]", "radius = 3.0", r"unknown key \[chart\] 'radius'"),
    ("[5.0]", "\"high\"", "", r"\[chart\] heights = 'high': wrong type"),
])
def test_bad_chart_values_name_the_field(tmp_path, radii, heights, extra, message):
    path = _write(tmp_path, _grid(radii, heights, extra))
    with pytest.raises(ProblemError, match=message):
        load_problem(path)
    out = tmp_path / "out"
    assert main(["load-chart", path, "--out", str(out), "--workers", "1"]) == 2
    assert not out.exists()


def test_cli_without_a_chart_section_fails_cleanly(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["load-chart", str(ROOT / "problems/paper_fig5a.toml"), "--out", str(out)]) == 2
    assert "no [chart] section" in capsys.readouterr().err and not out.exists()
    with pytest.raises(SystemExit) as exc:  # a usage error: argparse's one line and status 2
        main(["load-chart", str(ROOT / "problems/load_chart.toml"), "--out", str(out), "--workers", "0"])
    assert exc.value.code == 2 and "argument --workers: expected a whole number in [1, 256]" in capsys.readouterr().err
    assert not out.exists()


def test_cli_writes_the_chart_files(tmp_path):
    path = _write(tmp_path, _grid([5.0, 9.0], [1.0]))
    out = tmp_path / "out"
    assert main(["load-chart", path, "--out", str(out), "--workers", "1"]) == 0
    with open(out / "chart.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:10] == ["radius_m", "height_m", "x_H", "y_H", "phi_deg", "tipping_kg", "hydraulic_kg",
                            "rated_static_kg", "rated_quintic_kg", "rated_planned_kg"]
    assert "note" in rows[0] and len(rows) == 3 and "hydraulic_cylinder" in rows[0] and "limited_by" in rows[0]
    near, far = (dict(zip(rows[0], r)) for r in rows[1:])
    assert float(near["rated_planned_kg"]) <= float(near["rated_static_kg"]) and near["note"] == ""
    assert near["limited_by"] in ("tipping", "hydraulics") and near["hydraulic_cylinder"] == "boom"
    assert far["radius_m"] == "9" and far["rated_static_kg"] == "" and far["note"].startswith("out of reach")
    md = (out / "chart.md").read_text()
    assert "| height [m] \\ radius [m] | 5 | 9 |" in md and "| 1 | " in md
    assert (out / "chart.png").stat().st_size > 10000
