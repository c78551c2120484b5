"""The optimal-control planner against independent checks: re-simulation, the quintic, mode ordering."""

import json
import math

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.plan import PlanStatus, planner_for
from swingfree.plan.registry import plan_problem as run_plan
from swingfree.simulate import simulate

from .test_problem_cli import ROOT


@pytest.fixture(scope="module")
def fig5a():
    return load_problem(ROOT / "problems/paper_fig5a.toml")


@pytest.fixture(scope="module")
def fig6():
    return load_problem(ROOT / "problems/paper_fig6.toml")


@pytest.fixture(scope="module")
def line_plan(fig5a):
    return run_plan(fig5a, mode="line")


def test_line_plan_reaches_the_ceiling_without_swing(line_plan):
    plan = line_plan
    assert plan.status is PlanStatus.SUCCESS, plan.message
    s = plan.resim_summary
    # the floor z sits at the ceiling (IPOPT's constr_viol_tol 1e-6 on the scaled z), and the re-simulated
    # minimum within 3e-4 of it (measured: 1.2e-4 relative at N = 60; the README's 0.01 % is at N = 80)
    assert plan.z == pytest.approx(plan.ceiling, abs=1e-5)
    assert s.min_us_dyn >= (1 - 3e-4) * plan.ceiling
    assert s.residual_swing_deg <= 0.01  # measured 0.0001 deg
    assert s.liftoff_intervals == ()


def test_prediction_agrees_with_resimulation(line_plan):
    """The collocation's own account against the independent re-simulation on the unilateral model:
    defects at IPOPT's constr_viol_tol, min u_s within 5e-4 (measured 1.7e-4), the largest swing within
    0.05 deg (collocation points against the 200 Hz re-simulation)."""
    pred, s = line_plan.predicted, line_plan.resim_summary
    assert pred.max_defect < 1e-6 and pred.max_path_violation < 1e-6
    assert abs(pred.min_us_dyn - s.min_us_dyn) < 5e-4
    assert abs(pred.max_swing_deg - s.max_swing_deg) < 0.05


def test_plan_beats_the_quintic(fig5a, line_plan):
    quintic = simulate(fig5a)
    assert line_plan.resim_summary["min_us_dyn"] > quintic.us_dyn.min() + 0.05
    assert line_plan.t_f == pytest.approx(fig5a.t_f)


def test_plan_meets_its_boundary_conditions(fig5a, line_plan):
    ts = np.array([0.0, line_plan.t_f])
    p, v, a = line_plan.task(ts)
    assert p[0] == pytest.approx([fig5a.x_h, fig5a.y_start, fig5a.phi], abs=1e-9)
    assert p[1] == pytest.approx([fig5a.x_h, fig5a.y_end, fig5a.phi], abs=1e-6)
    assert np.abs(v).max() < 1e-6 and np.abs(a).max() < 1e-6
    # H stays on the vertical line; phi keeps its band at the collocation points and overshoots
    # by less than 1e-4 rad (0.006 deg) between them
    p, _, _ = line_plan.task(np.linspace(0, line_plan.t_f, 500))
    assert np.abs(p[:, 0] - fig5a.x_h).max() < 1e-9
    assert np.abs(p[:, 2] - fig5a.phi).max() <= math.radians(20.0) + 1e-4


def test_sample_is_consistent_with_the_joint_rates(line_plan):
    t, h = 5.0, 1e-5
    q, qd, qdd = line_plan.sample([t - h, t, t + h])
    assert (q[2] - q[0]) / (2 * h) == pytest.approx(qd[1], abs=1e-6)
    assert (qd[2] - qd[0]) / (2 * h) == pytest.approx(qdd[1], abs=1e-5)


def test_wider_mode_is_never_worse(fig6):
    z = {mode: run_plan(fig6, mode=mode).z for mode in ("paper", "line", "corridor")}
    assert z["corridor"] >= z["line"] - 1e-4
    assert z["line"] >= z["paper"] - 1e-4
    assert z["line"] > z["paper"] + 0.01  # the bucket angle buys stability


def test_floor_above_the_ceiling_is_infeasible_with_a_message(fig5a):
    plan = run_plan(fig5a, mode="line", u_min=2.0)
    assert plan.status is PlanStatus.INFEASIBLE
    assert "ceiling" in plan.message and "u_min" in plan.suggestion
    assert not plan.success


def test_infeasible_floor_below_the_ceiling(fig6):
    """A floor the paper path cannot hold (lowering 4300 kg in 3 s) is reported, not returned."""
    plan = run_plan(fig6, mode="paper", u_min=1.06, t_f=3.0)
    assert plan.status in (PlanStatus.INFEASIBLE, PlanStatus.ITERATION_LIMIT)
    assert plan.message and plan.suggestion


def test_replan_from_a_perturbed_state(fig5a, line_plan):
    planner = planner_for(fig5a.model)
    t_now = 4.0
    k = int(np.searchsorted(line_plan.resim.ts, t_now))
    sim = line_plan.resim
    xp = np.r_[sim.q[k, [0, 4, 5]], sim.qd[k, [0, 4, 5]]]
    xp[1] += math.radians(2.0)  # the payload was pushed
    state = planner.state_from_joints(sim.q[k, 1:4], sim.qd[k, 1:4], sim.qdd[k, 1:4], xp)
    re = planner.replan(line_plan, state, t_now)
    assert re.status is PlanStatus.SUCCESS, re.message
    assert re.t0 == t_now and re.t0 + re.t_f == pytest.approx(line_plan.t_f)
    assert re.resim_summary["residual_swing_deg"] < 0.05
    # the new plan starts where the machine is
    q0 = re.sample([t_now])[0][0]
    assert q0 == pytest.approx(sim.q[k, 1:4], abs=1e-6)


def test_cli_plan_writes_a_plan_the_simulator_accepts(tmp_path):
    out = tmp_path / "plan"
    assert main(["plan", str(ROOT / "problems/paper_fig5a.toml"), "--mode", "line", "--out", str(out), "--plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "success"
    rows = (out / "plan.csv").read_text().splitlines()
    assert rows[0].split(",") == ["t", "theta2", "theta3", "theta4", "theta2_d", "theta3_d", "theta4_d",
                                  "theta2_dd", "theta3_dd", "theta4_dd"]
    ts = np.array([float(r.split(",")[0]) for r in rows[1:]])
    assert ts[0] == 0.0 and ts[-1] == pytest.approx(12.0) and np.diff(ts).max() <= 0.01 + 1e-9
    assert main(["simulate", str(ROOT / "problems/paper_fig5a.toml"), "--trajectory", str(out / "plan.csv"),
                 "--out", str(tmp_path / "sim")]) == 0
    resim = json.loads((tmp_path / "sim/summary.json").read_text())
    assert resim["min_us_dyn"] == pytest.approx(summary["min_us_dyn"], abs=2e-3)
    for name in ("comparison.png", "joints.png"):
        assert (out / name).stat().st_size > 10_000


def test_cli_plan_failure_exits_nonzero_and_writes_nothing(tmp_path, capsys):
    out = tmp_path / "plan"
    assert main(["plan", str(ROOT / "problems/paper_fig5a.toml"), "--u-min", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "infeasible" in err and "lower u_min" in err
    assert not out.exists()


def test_free_time_plan_is_shorter_and_keeps_the_floor(fig5a):
    plan = run_plan(fig5a, mode="line", free_time=True)
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert plan.t_f < 0.6 * fig5a.t_f
    assert plan.resim_summary["min_us_dyn"] >= 1.15 - 0.005
    assert plan.resim_summary["residual_swing_deg"] < 0.05


def test_free_time_needs_a_floor(fig5a):
    from swingfree.errors import SwingfreeError

    with pytest.raises(SwingfreeError, match="free-time plan needs a stability floor"):
        run_plan(fig5a, mode="line", free_time=True, u_min=None)


def test_unavailable_linear_solver_is_a_clear_error(fig5a):
    from swingfree.errors import SwingfreeError
    from swingfree.plan import DirectCollocation, Planner, PlannerSettings, SolverOptions

    planner = Planner(fig5a.model, PlannerSettings(transcription=DirectCollocation(N=10),
                                                   solver=SolverOptions(linear_solver="ma27")))
    with pytest.raises(SwingfreeError, match="linear_solver = 'ma27'"):
        planner.plan(fig5a)


@pytest.fixture(scope="module")
def robust_plan(fig5a):
    from swingfree.plan import PlannerSettings

    return run_plan(fig5a, mode="line", settings=PlannerSettings(robust_sling=(-0.2, 0.2)))


def test_robust_plan_brings_every_sling_length_to_rest(fig5a, robust_plan, line_plan):
    from swingfree.study import robustness_curves

    assert robust_plan.status is PlanStatus.SUCCESS, robust_plan.message
    robust = robust_plan.robust
    assert [r.sling_length_error for r in robust] == [-0.2, 0.2]
    for r in robust:  # re-simulated on the model with that sling
        assert r.residual_swing_deg < 0.05 and r.liftoff_intervals == ()
    # independently: the nominal plan swings on those slings, the robust one does not
    curves = robustness_curves(fig5a, {"nominal": line_plan.trajectory(), "robust": robust_plan.trajectory()},
                               [-0.2, 0.2])
    assert max(curves["robust"]) < 0.05
    assert min(curves["nominal"]) > 1.0
    # a plan with less freedom never does better, and this one stays within 0.5 % of the ceiling
    assert robust_plan.z <= line_plan.z + 1e-6
    assert robust_plan.resim_summary["min_us_dyn"] >= 0.995 * robust_plan.ceiling


def test_robust_sling_is_checked(fig5a):
    from swingfree.errors import SwingfreeError
    from swingfree.plan import Planner, PlannerSettings

    with pytest.raises(SwingfreeError, match="robust_sling"):
        Planner(fig5a.model, PlannerSettings(robust_sling=(-0.2, 0.0)))


def test_cli_robust_plan_reports_every_sling_length(tmp_path, capsys):
    out = tmp_path / "robust"
    assert main(["plan", str(ROOT / "problems/paper_fig5a.toml"), "--robust-sling=-0.2,0.2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert [r["sling_length_error"] for r in summary["robust"]] == [-0.2, 0.2]
    assert all(r["residual_swing_deg"] < 0.05 for r in summary["robust"])
    printed = capsys.readouterr().out
    assert "sling -20%" in printed and "sling +20%" in printed


def test_cli_free_time_plan_is_shorter_and_verified(tmp_path, capsys):
    out = tmp_path / "fast"
    assert main(["plan", str(ROOT / "problems/paper_fig5a.toml"), "--free-time", "--u-min", "1.2",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "success" and summary["free_time"] is True
    assert summary["t_f"] < 0.6 * 12.0 and summary["min_us_dyn"] >= 1.2 - 0.005
    assert "t_f " in capsys.readouterr().out
