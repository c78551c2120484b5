"""The closed loop (#11): nominal = open loop, mismatch beaten, estimates converge, executed motion re-simulates,
bad closed-loop sections refused."""

import csv
import json

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.closedloop import SUMMARY_KEYS, run_closed_loop, simulate_on_plant, summarize_run
from swingfree.control.controller import LANDING
from swingfree.errors import ProblemError
from swingfree.loopstudy import resimulate

#: a shorter Fig. 5b-like lift (8 s, 6 deg of initial swing) so that a closed loop takes a few seconds
LIFT = """
name = "cl"
[payload]
mass = 2500.0
sling_length = 1.5
[motion]
x_H = 4.0
y_H_start = 3.0
y_H_end = -3.0
phi_deg = 180.0
duration = 8.0
[initial]
swing_deg = -6.0
[simulation]
t_end = 10.0
[plan]
mode = "line"
u_min = 1.15
"""
MISMATCH = """
[plant]
mass = 2750.0
sling_length = 1.68
stiffness = 3.5e6
damping = 25.0e3
actuator_time_constant_s = 0.15
joint_speed_limit = [0.6, 0.8, 1.0]
[disturbance]
time = 3.0
swing_rate_deg_s = -6.0
[sensors]
rate_hz = 20.0
delay_s = 0.05
swing_noise_deg = 0.2
swing_bias_deg = 0.3
pitch_noise_deg = 0.02
pitch_rate_noise_deg_s = 0.1
joint_noise_deg = 0.05
"""


def _problem(tmp_path, extra: str, name: str = "cl.toml"):
    path = tmp_path / name
    path.write_text(LIFT + extra)
    return path


def test_on_the_nominal_machine_the_closed_loop_is_the_open_loop_plan(tmp_path):
    problem = load_problem(_problem(tmp_path, "[sensors]\nrate_hz = 20.0\n"))
    run = run_closed_loop(problem)
    plan = run.controller.plan
    assert plan.success
    got = summarize_run(run.result, plan.t_f)
    expected = plan.resim_summary
    assert got["residual_swing_deg"] <= 0.01
    assert got["min_us_dyn"] == pytest.approx(expected["min_us_dyn"], rel=1e-3)
    assert got["liftoff_time"] == 0.0
    # the estimator stays where the truth is
    assert np.allclose(run.controller.theta[:2], problem.model.scenario_values[:2], rtol=1e-3)
    assert run.status == "ok" and run.controller.lag.tau < 1e-3  # the ideal arm is identified as one
    # the commanded joints are C2 across periods: each period starts where the last one ends
    for a, b in zip(run.commands[:-1], run.commands[1:]):
        for end, start in zip(a.sample([a.t1]), b.sample([b.t0])):
            assert np.max(np.abs(end - start)) < 1e-9


@pytest.fixture(scope="module")
def mismatch(tmp_path_factory):
    """The closed loop from the command line on a machine that is not the model."""
    tmp = tmp_path_factory.mktemp("mismatch")
    path = _problem(tmp, MISMATCH)
    out = tmp / "out"
    assert main(["closed-loop", str(path), "--out", str(out), "--no-robust"]) == 0
    return load_problem(path), out


def test_with_mismatch_the_closed_loop_beats_the_open_loop(mismatch):
    problem, out = mismatch
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary) == set(SUMMARY_KEYS)
    rows = {r["planner"]: r for r in csv.DictReader((out / "table.csv").open())}
    assert list(rows) == ["quintic", "open_loop_plan", "robust_plan", "closed_loop"]
    open_loop = float(rows["open_loop_plan"]["residual_swing_deg"])
    assert open_loop > 1.0  # the plan, exact on the model, swings on this machine
    assert summary["residual_swing_deg"] < 0.3 and summary["residual_swing_deg"] < open_loop / 10  # #16 target
    assert summary["min_us_dyn"] >= problem.plan.u_min and summary["liftoff_time"] == 0.0
    assert summary["max_dy_A"] < 0.0
    K = int(round(problem.t_f * 20))  # the plan's periods, three to land, and the landing's own if it needs them
    assert K + 3 <= summary["updates"] <= K + LANDING + 3
    for name in ("executed.csv", "estimates.csv", "table.md"):
        assert (out / name).stat().st_size > 100
    assert (out / "closed_loop.png").stat().st_size > 10_000


def test_the_estimates_converge_on_a_known_plant(mismatch):
    problem, out = mismatch
    truth = problem.closed_loop.plant
    summary = json.loads((out / "summary.json").read_text())
    # the accuracies of the README's sweep on the real bench (no heave or swing rate measured, a lagging arm)
    assert summary["estimates"]["sling_length"] == pytest.approx(truth.sling_length, rel=0.01)
    assert summary["estimates"]["mass"] == pytest.approx(truth.mass, rel=0.03)
    assert summary["estimates"]["sensor_bias_deg"] == pytest.approx(0.3, abs=0.05)
    assert summary["estimates"]["actuator_lag_s"] == pytest.approx(0.15, abs=0.005)
    est = {k: np.array([float(r[k]) for r in csv.DictReader((out / "estimates.csv").open())])
           for k in ("t", "sling_length", "mass")}
    told = problem.model.params
    assert est["sling_length"][0] == pytest.approx(told.L6x) and est["mass"][0] == pytest.approx(told.m5)
    after = est["t"] >= 3.0  # within the first few swings
    assert np.all(np.abs(est["sling_length"][after] / truth.sling_length - 1) < 0.03)
    assert np.all(np.abs(est["mass"][after] / truth.mass - 1) < 0.06)


def test_executed_motion_re_simulates_to_the_summary(mismatch):
    problem, out = mismatch
    summary = json.loads((out / "summary.json").read_text())
    with (out / "executed.csv").open() as fh:
        header = fh.readline().strip().split(",")
        ts = np.array([float(line.split(",")[0]) for line in fh])
    assert header[:4] == ["t", "theta2", "theta3", "theta4"] and len(header) == 10
    assert np.max(np.diff(ts)) <= 1 / 200 + 1e-9 and ts[-1] >= problem.t_f
    again = resimulate(problem, out / "executed.csv", problem.t_f)
    assert again["min_us_dyn"] == pytest.approx(summary["min_us_dyn"], abs=1e-4)
    assert again["residual_swing_deg"] == pytest.approx(summary["residual_swing_deg"], abs=2e-3)
    assert again["max_dy_A"] == pytest.approx(summary["max_dy_A"], abs=1e-5)
    # and the plant sees the disturbance in both: without the controller the swing stays
    quintic = summarize_run(simulate_on_plant(problem, problem.trajectory, problem.t_end), problem.t_f)
    assert quintic["residual_swing_deg"] > 1.0


@pytest.mark.parametrize("edit, message", [
    ("[sensors]\nrate_hz = -20.0\n", r"\[sensors\] rate_hz = -20.0 is out of range"),
    ("[sensors]\ndelay_s = 9.0\n", r"\[sensors\] delay_s = 9.0 is out of range: expected a delay shorter than"),
    ("[sensors]\nswing_noise_deg = -0.1\n", r"\[sensors\] swing_noise_deg = -0.1 is out of range"),
    ("[sensors]\nrate_hz = 7.3\n", r"\[sensors\] rate_hz = 7.3: the motion \(8.0 s\) must last a whole number"),
    ("[plant]\ncolour = 1.0\n",
     r"unknown key \[plant\] 'colour'; allowed: \['actuator_time_constant_s', 'bulk_modulus_MPa', 'damping'"),
    ("[plant]\nmass = -5.0\n", r"\[plant\] mass = -5.0 is out of range: expected true payload mass"),
    ("[disturbance]\ntime = 3.0\n", r"\[disturbance\] needs time and swing_rate_deg_s and/or force_N"),
    ("[disturbance]\ntime = 3.0\nforce_N = 300.0\n", r"force_N and duration_s go together"),
    ("[disturbance]\ntime = 3.0\nforce_N = 300.0\nduration_s = -1.0\n", r"duration_s = -1.0 is out of range"),
    ("[sensors]\nlatency = \"late\"\n", r"\[sensors\] latency = 'late' is out of range: expected one of \['fixed'"),
    ("[sensors]\nseed = 1.5\n", r"\[sensors\] seed = 1.5: wrong type"),
    ("[sensors]\nswing_bias_deg = 20.0\n", r"\[sensors\] swing_bias_deg = 20.0 is out of range"),
    ("[sensors]\npitch_noise_deg = -1.0\n", r"\[sensors\] pitch_noise_deg = -1.0 is out of range"),
    ("[sensors]\npitch_rate_noise_deg_s = 30.0\n", r"pitch_rate_noise_deg_s = 30.0 is out of range"),
    ("[sensors]\njoint_noise_deg = 9.0\n", r"\[sensors\] joint_noise_deg = 9.0 is out of range"),
    ("[sensors]\nboom_torque_noise_kNm = 0.0\n", r"\[sensors\] boom_torque_noise_kNm = 0.0 is out of range"),
    ("[plant]\nactuator_time_constant_s = -0.1\n", r"actuator_time_constant_s = -0.1 is out of range"),
    ("[plant]\njoint_speed_limit = [0.6, 0.8]\n", r"joint_speed_limit = \[0.6, 0.8\] is out of range: expected"),
    ("[plant]\njoint_speed_limit = 0.6\n", r"joint_speed_limit = 0.6: wrong type"),
    ("[plant]\nsling_stiffness = 0.0\n", r"sling_stiffness = 0.0 is out of range"),
    ("[plant]\nswing_deg = 90.0\n", r"\[plant\] swing_deg = 90.0 is out of range"),
    ("[actuators]\ntime_constant_s = -1.0\n", r"\[actuators\] time_constant_s = -1.0 is out of range"),
    ("[actuators]\nlag = 1.0\n", r"unknown key \[actuators\] 'lag'; allowed: \['time_constant_s'\]"),
    ("[plant]\njoint_speed_limit = [0.6, 0.8, 1.0]\n", r"joint_speed_limit needs joints that lag"),
    ("[disturbance]\ntime = 30.0\nswing_rate_deg_s = 1.0\n", r"\[disturbance\] time = 30.0 is out of range"),
])
def test_bad_closed_loop_sections_name_the_field(tmp_path, capsys, edit, message):
    path = _problem(tmp_path, edit)
    with pytest.raises(ProblemError, match=message):
        load_problem(path)
    out = tmp_path / "out"
    assert main(["closed-loop", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swingfree: error:") and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_shipped_closed_loop_problems_have_a_plant():
    from .test_problem_cli import ROOT

    for name in ("closed_loop_fig5b", "closed_loop_heavy"):
        spec = load_problem(ROOT / "problems" / f"{name}.toml").closed_loop
        assert spec.plant is not None and spec.disturbance is not None
        assert spec.sensors.delay == 0.05 and spec.sensors.swing_noise > 0


def test_compare_gains_the_closed_loop_row_on_a_plant(tmp_path):
    from swingfree.study import _closed_loop_row

    problem = load_problem(_problem(tmp_path, MISMATCH))
    row, (result, _) = _closed_loop_row(problem)
    assert row["planner"] == "closed_loop" and row["status"] == "ok" and "[plant]" in row["note"]
    assert row["residual_swing_deg"] < 0.2 and row["liftoff_time"] == 0.0
    assert result.ts[-1] == pytest.approx(problem.t_end)
