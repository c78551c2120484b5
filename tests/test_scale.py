"""Studies that scale (#19): the study's controller built once per worker, the generated controller in the
studies, and tasks scheduled largest first."""

import math

import numpy as np
import pytest

from swingfree import chart
from swingfree.cli import main
from swingfree.closedloop import choose_controller, generated_refusal
from swingfree.control.generated_controller import GeneratedController
from swingfree.errors import ProblemError, SwingfreeError
from swingfree.montecarlo import LABELS, draws, fresh_controller, run_closed_loop_sample, study, summarize
from swingfree.problem import load_problem
from swingfree.sweep import BATCHES_PER_WORKER, SweepSettings, cost_batches, run, task_seeds

from .test_problem_cli import ROOT

PROBLEM = str(ROOT / "problems/robustness_fig5b.toml")


@pytest.fixture(scope="module")
def problem():
    return load_problem(PROBLEM)


# ---------------------------------------------------------------------- one controller per worker
@pytest.mark.parametrize("controller", ["generated", "python"])
def test_a_cached_controller_gives_the_rows_of_one_built_afresh(problem, controller):
    """The worker's controller (built once, a fresh copy per sample) runs sample 1 after sample 0 exactly as a
    controller built afresh for sample 1 alone: nothing of sample 0 leaks into it."""
    drawn, seeds = draws(problem, 2), task_seeds(problem.uncertainty["seed"] + 1, 2)
    compiled = controller == "python"  # (the generated one on CasADi's virtual machine: no C compile in a test)
    first = run_closed_loop_sample(PROBLEM, drawn[0], seeds[0], controller, compiled, cached=True)
    cached = run_closed_loop_sample(PROBLEM, drawn[1], seeds[1], controller, compiled, cached=True)
    afresh = run_closed_loop_sample(PROBLEM, drawn[1], seeds[1], controller, compiled, cached=False)
    assert cached["status"] == afresh["status"] == "ok"
    for key in ("min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time"):
        assert cached[key] == pytest.approx(afresh[key], abs=1e-12, rel=0)
    assert first["min_us_dyn"] != cached["min_us_dyn"]  # the two machines differ
    a, b = (fresh_controller(PROBLEM, controller, compiled) for _ in range(2))
    assert a is not b and a.plan is b.plan  # one nominal plan per worker, a new controller per sample
    if controller == "generated":
        assert a.function is b.function and a.memory is not b.memory and a.history == [] == b.history
        np.testing.assert_array_equal(a.memory, a.memory0)
    else:
        assert a.mpc is not b.mpc and a.history == [] and len(a.commands) == 1


def test_the_study_labels_the_generated_closed_loop(problem):
    result = study(problem, 2, SweepSettings(workers=1, progress=False), names=("closed_loop_generated",),
                   controller="generated", compiled=False)
    rows = result["rows"]
    assert [r["planner"] for r in rows] == [LABELS["generated"]] * 2 == ["closed_loop_generated"] * 2
    for r in rows:  # measured 0.062 and 0.74 deg (sample 1: tyres 26 % softer; the Python one: 0.0005 deg), against
        # the quintic's 5-14 deg on these machines
        assert r["status"] == "ok" and r["residual_swing_deg"] < 1.0 and r["min_us_dyn"] >= problem.plan.u_min
    (s,) = summarize(rows, problem.plan.u_min)
    assert s["planner"] == "closed_loop_generated" and s["samples"] == 2


def test_the_closed_loop_study_runs_the_generated_controller(tmp_path):
    from swingfree.closedloop import make_controller
    from swingfree.loopstudy import closed_loop_study

    p = load_problem(ROOT / "problems/closed_loop_fig5b.toml")
    ctl = GeneratedController(make_controller(p), p.closed_loop.sensors.delay, compiled=False)
    s = closed_loop_study(p, tmp_path, ctl, robust_plan=False)
    assert s["status"] == "ok" and s["residual_swing_deg"] < 0.2
    table = (tmp_path / "table.md").read_text()
    assert "| closed_loop_generated |" in table and "| quintic |" in table


@pytest.mark.parametrize("name, why", [
    ("robustness_limiter", "load sensor ([sensors] boom_torque_noise_kNm"),
    ("closed_loop_hydraulics", "has a [hydraulics] section"),
    ("slewing_lift", "[machine] model = 'slewing'"),
])
def test_the_generated_controller_refuses_what_it_cannot_run(name, why):
    p = load_problem(ROOT / "problems" / f"{name}.toml")
    assert why in generated_refusal(p)
    with pytest.raises(SwingfreeError, match="the generated controller cannot run this problem") as exc:
        choose_controller(p, "generated")
    assert "\n" not in str(exc.value) and why in str(exc.value)


def test_the_study_refuses_a_load_sensor_before_it_plans():
    p = load_problem(ROOT / "problems/robustness_limiter.toml")
    with pytest.raises(ProblemError, match="load sensor"):
        study(p, 2, SweepSettings(workers=1, progress=False), controller="generated")
    with pytest.raises(ProblemError, match="controller = 'matlab': expected one of python, generated"):
        study(p, 2, SweepSettings(workers=1, progress=False), controller="matlab")
    assert generated_refusal(load_problem(PROBLEM)) is None


@pytest.mark.parametrize("command", ["robustness", "closed-loop"])
def test_a_bad_controller_is_a_one_line_error(tmp_path, capsys, command):
    extra = ["--samples", "2"] if command == "robustness" else []
    with pytest.raises(SystemExit) as exc:
        main([command, PROBLEM, *extra, "--out", str(tmp_path / "o"), "--controller", "matlab"])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "argument --controller: invalid choice: 'matlab'" in err
    assert err.count("\n") == 1 and not (tmp_path / "o").exists()


def test_the_cli_refuses_the_generated_controller_on_a_load_sensor(tmp_path, capsys):
    out = tmp_path / "o"
    assert main(["closed-loop", str(ROOT / "problems/robustness_limiter.toml"), "--out", str(out),
                 "--controller", "generated"]) == 2
    err = capsys.readouterr().err
    assert "the generated controller cannot run this problem" in err and "load sensor" in err
    assert err.count("\n") == 1 and not out.exists()


# ---------------------------------------------------------------------- largest first
def test_cost_batches_go_largest_first_and_shrink_towards_the_end():
    rng = np.random.default_rng(3)
    costs = list(rng.uniform(0.1, 1.0, 200)) + [20.0, 0.0, 0.0]
    batches = cost_batches(costs, 2)
    flat = [i for b in batches for i in b]
    assert sorted(flat) == list(range(len(costs)))  # every task once
    assert flat[0] == 200 and batches[0] == [200]  # the costliest first, alone (above its share)
    assert [costs[i] for i in flat] == sorted(costs, reverse=True)
    sums = [sum(costs[i] for i in b) for b in batches]
    assert sums[-2] < sums[1] / 4  # the last batches are small: the workers finish together
    assert len(batches) > 2 * BATCHES_PER_WORKER and batches[-1][-2:] == [201, 202]  # (no cost: together, last)
    # a batch holds about its share of what remains (one task more at most)
    remaining = sum(costs)
    for b, total in zip(batches[:-1], sums):
        target = remaining / (2 * BATCHES_PER_WORKER)
        assert total >= target and total - costs[b[-1]] < target
        remaining -= total
    assert cost_batches([1.0, 3.0, 2.0], 2, batch=2) == [[1, 2], [0]]


def test_costs_must_be_one_finite_number_per_task():
    for costs in ([1.0], [1.0, math.nan], [1.0, -1.0]):
        with pytest.raises(SwingfreeError, match="costs: expected one finite cost >= 0 per task"):
            run(abs, [(1,), (2,)], SweepSettings(workers=1, progress=False), costs=costs)
    assert run(abs, [(-1,), (2,)], SweepSettings(workers=1, progress=False), costs=[0.0, 1.0]) == [1, 2]


def test_a_cells_expected_cost_follows_its_bisection():
    p = chart._checked(load_problem(ROOT / "problems/load_chart.toml"))
    near, far = chart.expected_cost(p, 4.0, 3.0), chart.expected_cost(p, 7.0, -1.0)
    assert chart.expected_cost(p, 7.0, -3.0) == 0.0  # out of reach: nothing to do
    rated = chart.cell(str(ROOT / "problems/load_chart.toml"), 7.0, -1.0, 1e9)["rated_static_kg"]  # (a few runs)
    assert far == pytest.approx(math.log2(rated / chart.KG_TOL) + 1.0, rel=1e-12)
    assert near > far > 1.0
    assert chart.expected_cost(p, 7.0, -1.0, slew=math.pi / 2) == pytest.approx(chart.SLEWED_COST * far)


def test_the_local_cluster_gives_each_worker_one_batch_at_a_time():
    """dask's default saturation (1.1) hands a one-thread worker two tasks: the one it runs and one it holds."""
    from swingfree.sweep import WORKER_SATURATION, _client

    with _client(SweepSettings(workers=2, progress=False)) as client:
        assert client.run_on_scheduler(lambda dask_scheduler: dask_scheduler.WORKER_SATURATION) == 1.0
    assert WORKER_SATURATION == 1.0


def test_a_sampled_motion_is_built_once_per_process_whatever_copy_a_batch_brings(problem):
    """Each batch unpickles its own copy of a planner's samples: the worker keys its trajectory by content."""
    from swingfree.montecarlo import trajectory_of

    ts = np.linspace(0.0, 2.0, 401)
    q = np.column_stack([0.1 * ts ** 3, 0.05 * ts ** 3, -0.02 * ts ** 3])
    spec = ("samples", ts, q, 3 * q / np.maximum(ts, 1e-9)[:, None], 6 * q / np.maximum(ts, 1e-9)[:, None] ** 2)
    copy = tuple(np.array(a) if isinstance(a, np.ndarray) else a for a in spec)
    a, b = trajectory_of(problem, PROBLEM, spec), trajectory_of(problem, PROBLEM, copy)
    assert a is b
    other = ("samples", ts, 2 * q, *spec[3:])
    assert trajectory_of(problem, PROBLEM, other) is not a
