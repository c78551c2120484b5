"""Monte Carlo robustness: reproducible draws within the half-widths, serial equals parallel, the summary."""

import csv
import tomllib

import numpy as np
import pytest

from swingfree.cli import main
from swingfree.errors import ProblemError
from swingfree.montecarlo import COLUMNS, draws, study, summarize, write
from swingfree.problem import load_problem, problem_from_dict
from swingfree.sweep import SweepSettings

from .test_problem_cli import ROOT

PROBLEM = ROOT / "problems/robustness_fig5b.toml"


@pytest.fixture(scope="module")
def problem():
    return load_problem(PROBLEM)


def test_draws_stay_within_the_half_widths_and_repeat_with_the_seed(problem):
    p, u = problem.model.params, problem.uncertainty
    a, b = draws(problem, 200), draws(problem, 200)
    assert a == b
    for key, nominal in (("mass", p.m5), ("sling_length", p.L6x), ("stiffness", p.k), ("damping", p.b)):
        rel = np.array([d[key] / nominal - 1 for d in a])
        assert np.abs(rel).max() <= u[key] and np.abs(rel).max() > 0.9 * u[key]  # uniform over the whole width
        assert abs(rel.mean()) < 0.25 * u[key]
    swing = np.degrees([d["swing"] - problem.initial_swing for d in a])
    assert np.abs(swing).max() <= 3.0 and np.abs(swing).max() > 2.7
    other = problem_from_dict({**tomllib.loads(PROBLEM.read_text()), "uncertainty": {"mass": 0.1, "seed": 1}})
    assert draws(other, 3)[0]["mass"] != a[0]["mass"] and draws(other, 3)[0]["sling_length"] == p.L6x


def test_serial_equals_parallel_and_the_files(problem, tmp_path):
    serial = study(problem, 3, SweepSettings(workers=1, progress=False), names=("quintic", "zv"))
    parallel = study(problem, 3, SweepSettings(workers=2, progress=False), names=("quintic", "zv"))
    assert serial["rows"] == parallel["rows"]
    assert [r["planner"] for r in serial["rows"]] == ["quintic"] * 3 + ["zv"] * 3
    # the quintic leaves its 10 deg of swing on every machine (within the draws' 3 deg and the sling's 15 %)
    assert all(5.0 < r["residual_swing_deg"] < 14.0 for r in serial["rows"] if r["planner"] == "quintic")
    write(serial, problem, tmp_path)
    with open(tmp_path / "samples.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert tuple(rows[0]) == COLUMNS and len(rows) == 6
    assert float(rows[0]["mass"]) == pytest.approx(serial["draws"][0]["mass"])
    assert (tmp_path / "quintic" / "plan.csv").exists() and (tmp_path / "robustness.png").stat().st_size > 10_000
    assert "P(min u_s < 1.15)" in (tmp_path / "summary.md").read_text()


def test_summary_by_hand():
    rows = [{"planner": "a", "min_us_dyn": u, "residual_swing_deg": s, "liftoff_time": t}
            for u, s, t in ((1.1, 1.0, 0.0), (1.2, 2.0, 0.3), (1.3, 3.0, 0.0), (1.4, float("nan"), 0.0))]
    (s,) = summarize(rows, 1.25)
    assert s["samples"] == 4 and s["p_liftoff"] == 0.25 and s["p_below_u_min"] == 0.5
    assert s["us_p5"] == pytest.approx(np.percentile([1.1, 1.2, 1.3, 1.4], 5))
    assert s["swing_median_deg"] == 2.0 and s["swing_p95_deg"] == pytest.approx(np.percentile([1, 2, 3], 95))


@pytest.mark.parametrize("section, message", [
    ({"mass": -0.1}, "[uncertainty] mass = -0.1 is out of range: expected relative half-width"),
    ({"swing_deg": 50.0}, "[uncertainty] swing_deg = 50.0 is out of range"),
    ({"seed": 1.5}, "[uncertainty] seed = 1.5: wrong type"),
    ({"colour": 1}, "unknown key [uncertainty] 'colour'"),
])
def test_bad_uncertainty_names_the_field(section, message):
    data = {**tomllib.loads(PROBLEM.read_text()), "uncertainty": section}
    with pytest.raises(ProblemError) as exc:
        problem_from_dict(data)
    assert message in str(exc.value)


def test_a_study_needs_an_uncertainty_section(tmp_path, capsys):
    assert main(["robustness", str(ROOT / "problems/paper_fig5b.toml"), "--samples", "2", "--out",
                 str(tmp_path / "o")]) == 2
    assert "needs an [uncertainty] section" in capsys.readouterr().err and not (tmp_path / "o").exists()
    with pytest.raises(SystemExit):
        main(["robustness", str(PROBLEM), "--samples", "0", "--out", str(tmp_path / "o")])


def test_a_plan_rebuilt_in_a_worker_is_the_plan(problem):
    """The OCP's motion travels as its node states and jerk; on the nominal machine it re-simulates as the
    planner's own verification did (the planner re-simulates from its exact start state, the task from rest
    with the scenario's swing: the same state, so the same numbers up to the integrator)."""
    from swingfree.montecarlo import motion_spec, run_sample
    from swingfree.plan.registry import run_all

    (ocp,) = run_all(problem, names=("ocp",))
    p = problem.model.params
    nominal = {"mass": p.m5, "sling_length": p.L6x, "stiffness": p.k, "damping": p.b, "swing": problem.initial_swing}
    spec = motion_spec(ocp)
    assert spec[0] == "plan"
    res = run_sample(str(PROBLEM), spec, nominal)
    assert res["min_us_dyn"] == pytest.approx(ocp.plan.resim_summary.min_us_dyn, abs=1e-6)
    assert res["residual_swing_deg"] < 0.01


def test_the_closed_loop_runs_on_every_drawn_machine(problem):
    """Two drawn machines: the controller, knowing only the nominal one, still ends without swing (the
    issue's target is 0.2 deg; measured 0.0002 and 0.004 deg) and keeps the floor."""
    result = study(problem, 2, SweepSettings(workers=1, progress=False), names=("closed_loop",))
    rows = result["rows"]
    assert [r["planner"] for r in rows] == ["closed_loop", "closed_loop"]
    assert [r["mass"] for r in rows] == [d["mass"] for d in draws(problem, 2)]
    for r in rows:
        assert r["residual_swing_deg"] < 0.2 and r["liftoff_time"] == 0.0
        assert r["min_us_dyn"] >= problem.plan.u_min


def test_the_upper_bound_of_a_probability_never_seen_is_the_closed_form():
    from swingfree.montecarlo import upper_bound

    assert upper_bound(0, 300) == pytest.approx(1 - 0.05 ** (1 / 300), rel=1e-9)  # 0.0099: "none of 300"
    assert upper_bound(3, 300) > upper_bound(0, 300) and upper_bound(5, 5) == 1.0


def test_an_open_loop_outcome_is_unsafe_on_a_lift_off_or_a_broken_floor():
    from swingfree.montecarlo import outcome

    ok = {"overturned": False, "liftoff_time": 0.0, "min_us_dyn": 1.2}
    assert outcome(ok, 1.15) == "ok"
    assert outcome({**ok, "liftoff_time": 3.2}, 1.15) == "unsafe"
    assert outcome({**ok, "min_us_dyn": 1.1}, 1.15) == "unsafe"
    assert outcome({**ok, "min_us_dyn": float("nan"), "overturned": True}, 1.15) == "overturned"
    assert outcome(ok, 1.15, status="aborted") == "aborted"
