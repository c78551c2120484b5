"""Robust planning over the payload mass: [plan] robust_mass, --robust-mass, PlannerSettings.robust_mass."""

import json

import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.errors import SwingfreeError
from swingfree.plan import PlannerSettings
from swingfree.plan.rows import ParameterLayout

from .test_problem_cli import BASE, ROOT


def test_mass_errors_are_named_nlp_parameters():
    lay = ParameterLayout(n_errors=1, n_mass=2)
    assert lay.names[-3:] == ("sling_error_1", "mass_error_1", "mass_error_2")
    values = dict(zip(lay.names, range(lay.size)))
    values.pop("sling_error_1"), values.pop("mass_error_1"), values.pop("mass_error_2")
    vec = lay.values(**values, sling_errors=(0.1,), mass_errors=(-0.15, 0.15))
    assert list(vec[-3:]) == [0.1, -0.15, 0.15]
    assert lay.mass_error(vec, 2) == 0.15
    with pytest.raises(ValueError, match="mass errors"):
        lay.values(**values, sling_errors=(0.1,), mass_errors=(0.1,))


@pytest.mark.parametrize("value", [(-0.15, 0.0), (0.1, 0.1), (-0.95,), ("heavy",)])
def test_robust_mass_is_checked(value):
    with pytest.raises(SwingfreeError, match="PlannerSettings.robust_mass"):
        PlannerSettings(robust_mass=value)


def test_plan_section_reads_robust_mass(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(BASE + "\n[plan]\nrobust_mass = [-0.15, 0.15]\n")
    assert load_problem(path).plan.robust_mass == (-0.15, 0.15)
    path.write_text(BASE + "\n[plan]\nrobust_mass = [0.0]\n")
    with pytest.raises(SwingfreeError, match="robust_mass"):
        load_problem(path)


def test_cli_robust_mass_plan_holds_the_floor_on_every_mass(tmp_path, capsys):
    """Like --robust-sling: each extra mass is a copy of the passive dynamics in the NLP, re-simulated."""
    out = tmp_path / "robust"
    assert main(["plan", str(ROOT / "problems/paper_fig5a.toml"), "--robust-mass=-0.15,0.15", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "success"
    robust = summary["robust"]
    assert [r["mass_error"] for r in robust] == [-0.15, 0.15]
    assert [r["sling_length_error"] for r in robust] == [0.0, 0.0]
    for r in robust:  # re-simulated with that payload: at rest, no lift-off, the shared floor held
        assert r["residual_swing_deg"] < 0.05 and r["liftoff_intervals"] == []
        assert r["min_us_dyn"] >= summary["z"] - 0.01
    # the floor is shared: the heavier payload's ceiling bounds it, far below the nominal ceiling 1.3968
    assert summary["z"] < summary["ceiling"] - 0.05
    assert "mass +15%" in capsys.readouterr().out
