"""Every PlanStatus produced on purpose, each with its message, binding constraint and suggestion.

Each test fails if the gate that produces its status is removed: the verification by
re-simulation (mismatch, violation), the classification of the solver's return status
(infeasible, iteration limit, solver error) and the floor check before solving.
"""

import math

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.errors import SwingfreeError
from swingfree.plan import DirectCollocation, PlannerSettings, PlanRequest, PlanStatus, SolverOptions, planner_for
from swingfree.plan.registry import plan_problem
from swingfree.plan.rows import PATH_ROWS, row_index
from swingfree.plan.settings import Verification
from swingfree.plan.verify import binding, classify_failure, suggestion_for, verify

from .test_problem_cli import ROOT


@pytest.fixture(scope="module")
def fig5a():
    return load_problem(ROOT / "problems/paper_fig5a.toml")


@pytest.fixture(scope="module")
def line_plan(fig5a):
    return plan_problem(fig5a, mode="line")


def test_success_is_verified_by_its_own_resimulation(line_plan):
    plan = line_plan
    assert plan.status is PlanStatus.SUCCESS and plan.message == "solved and verified by re-simulation"
    assert plan.suggestion == "" and plan.binding == ""
    # the gate really ran: a re-simulation on the unilateral model exists and agrees with the prediction
    # within 0.0005 (measured 0.00017 at N = 60 on Fig. 5b, 0.00015 after the second-order collocation)
    assert plan.resim is not None and plan.resim.ts[-1] == pytest.approx(plan.t_f + Verification().rest)
    gap = abs(plan.predicted.min_us_dyn - plan.resim_summary.min_us_dyn)
    assert plan.predicted.resim_min_us_gap == pytest.approx(gap)
    assert plan.predicted.resim_min_us_gap < 5e-4


def test_mismatch_on_a_grid_too_coarse_for_the_paper_mode(fig5a):
    """Paper mode at N = 60 rides its floor between the collocation points: the re-simulation dips
    0.009 below the prediction (measured), more than the 0.005 allowed, so it is not a success."""
    plan = plan_problem(fig5a, mode="paper", settings=PlannerSettings(refine=0))
    assert plan.status is PlanStatus.RESIM_MISMATCH, plan.message
    assert "differs from the prediction" in plan.message and "refine the grid" in plan.suggestion
    assert plan.predicted.resim_min_us_gap > Verification().us_tol
    assert not plan.success and plan.resim is not None and plan.refined_from == ()
    # the same request on a finer grid verifies (the scripts plan the paper mode at N = 80)
    fine = plan_problem(fig5a, mode="paper", settings=PlannerSettings(transcription=DirectCollocation(N=80)))
    assert fine.status is PlanStatus.SUCCESS, fine.message


def test_refinement_turns_the_mismatch_into_a_verified_plan(fig5a):
    """By default a mismatch is re-solved on a 1.5x finer grid, warm-started from the coarse plan."""
    plan = plan_problem(fig5a, mode="paper")
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert plan.refined_from == (60,) and plan.N == 90
    assert plan.predicted.resim_min_us_gap < Verification().us_tol
    summary = plan.summary()
    assert summary["N"] == 90 and summary["refined_from"] == [60]


def test_violation_when_the_plan_lifts_a_tyre_on_the_machine_it_runs_on(fig5a, line_plan):
    """The 2.5 t plan on a machine carrying 4.3 t: its re-simulation lifts support A."""
    heavy = fig5a.model.with_payload_fraction(4300.0 / 2500.0)
    verdict = verify(line_plan.trajectory(), heavy, line_plan.request, line_plan.predicted.min_us_dyn, (),
                     Verification())
    assert verdict.status is PlanStatus.RESIM_VIOLATION
    assert verdict.message == "re-simulation lifts support A off the ground"
    assert "lengthen t_f" in verdict.suggestion and verdict.summary.liftoff_intervals


def test_violation_of_the_floor_and_of_the_allowed_residual_swing(fig5a, line_plan):
    floor = line_plan.resim_summary.min_us_dyn + 0.05  # a floor the re-simulated motion does not hold
    req = PlanRequest(**{**vars(line_plan.request), "u_min": floor})
    verdict = verify(line_plan.trajectory(), fig5a.model, req, line_plan.predicted.min_us_dyn, (), Verification())
    assert verdict.status is PlanStatus.RESIM_VIOLATION and f"below the floor {floor}" in verdict.message
    # end to end: a problem that allows no residual swing at all gets a violation, not a success
    plan = plan_problem(fig5a, mode="line", residual_swing=0.0)
    assert plan.status is PlanStatus.RESIM_VIOLATION
    assert "of swing after t_f, more than the allowed 0.000 deg" in plan.message


def test_floor_above_the_ceiling_is_infeasible_before_solving(fig5a):
    plan = plan_problem(fig5a, mode="line", u_min=2.0)
    assert plan.status is PlanStatus.INFEASIBLE and plan.binding == "stability"
    assert "above the stability ceiling" in plan.message and "lower u_min below" in plan.suggestion
    assert plan.solver.iterations == 0 and plan.resim is None


def test_infeasible_names_the_binding_constraint():
    """Fig. 7 in paper mode: no timing of the quintic's path ends at rest without lift-off (measured:
    IPOPT reports local infeasibility after 270 iterations)."""
    fig7 = load_problem(ROOT / "problems/paper_fig7.toml")
    plan = plan_problem(fig7, mode="paper")
    assert plan.status is PlanStatus.INFEASIBLE, plan.message
    assert plan.message.startswith("no motion satisfies the constraints (solver: ")
    assert plan.binding == "dynamics (the end at rest cannot be reached in t_f)"
    assert plan.suggestion == "lengthen t_f or relax the rate limits"
    assert plan.resim is None and plan.resim_summary is None


def test_iteration_limit(fig5a):
    settings = PlannerSettings(transcription=DirectCollocation(N=20), solver=SolverOptions(max_iter=3))
    plan = plan_problem(fig5a, mode="line", settings=settings)
    assert plan.status is PlanStatus.ITERATION_LIMIT
    assert plan.message.startswith("the solver stopped after 3 iterations (Maximum_Iterations_Exceeded)")
    assert plan.binding and plan.suggestion and plan.resim is None


def test_solver_error(fig5a):
    """IPOPT stops with Diverging_Iterates when any iterate exceeds its bound: T = 12 s > 1 at once."""
    settings = PlannerSettings(transcription=DirectCollocation(N=20),
                               solver=SolverOptions(extra={"diverging_iterates_tol": 1.0}))
    plan = plan_problem(fig5a, mode="line", settings=settings)
    assert plan.status is PlanStatus.SOLVER_ERROR
    assert plan.message.startswith("the solver failed: Diverging_Iterates; most violated: ")
    assert plan.suggestion


@pytest.mark.parametrize("ret, status", [
    ("Infeasible_Problem_Detected", PlanStatus.INFEASIBLE), ("Restoration_Failed", PlanStatus.INFEASIBLE),
    ("Maximum_Iterations_Exceeded", PlanStatus.ITERATION_LIMIT),
    ("Maximum_CpuTime_Exceeded", PlanStatus.ITERATION_LIMIT),
    ("Invalid_Number_Detected", PlanStatus.SOLVER_ERROR), ("Error_In_Step_Computation", PlanStatus.SOLVER_ERROR),
])
def test_every_failed_return_status_is_classified(ret, status):
    verdict = classify_failure(ret, 17, "torque-3 (violation 0.2)")
    assert verdict.status is status and verdict.binding == "torque-3 (violation 0.2)"
    assert verdict.suggestion == "lengthen t_f or raise Limits.torque"
    assert ret in verdict.message


def test_binding_names_the_most_violated_row_from_the_table():
    kinds = np.array([-1, -1, row_index("stability"), row_index("torque-3"), row_index("torque-3")])
    assert binding(kinds, np.array([0.0, 0.0, 1e-3, 0.0, 0.2])) == "torque-3 (violation 0.2)"
    assert binding(kinds, np.array([0.0, 0.0, 1e-3, 0.0, 0.0])) == "stability (violation 0.001)"
    assert binding(kinds, np.array([1e-3, 0.0, 0.0, 0.0, 0.0])).startswith("dynamics")
    assert binding(kinds, np.zeros(5)) == "none"


def test_every_row_has_a_distinct_name_and_a_suggestion():
    names = [row.name for row in PATH_ROWS]
    assert len(set(names)) == len(names)
    for row in PATH_ROWS:
        assert suggestion_for(f"{row.name} (violation 1)") == row.suggestion != ""


def test_free_mode_plans_and_verifies(fig5a):
    """Free mode (H anywhere between the poses) is at least as stable as line mode."""
    plan = plan_problem(fig5a, mode="free")
    line = plan_problem(fig5a, mode="line")
    assert plan.status is PlanStatus.SUCCESS, plan.message
    assert plan.request.mode.value == "free"
    assert plan.z >= line.z - 1e-4
    assert plan.resim_summary.residual_swing_deg < 0.05


def test_replan_needs_the_plan_it_continues_and_time_left(fig5a, line_plan):
    planner = planner_for(fig5a.model)
    state = line_plan.xs[0]
    with pytest.raises(SwingfreeError, match="replan needs the plan it continues"):
        planner.replan(None, state, 1.0)
    with pytest.raises(SwingfreeError, match="nothing left to re-plan"):
        planner.replan(line_plan, state, line_plan.t_f + 1.0)


def test_planner_keeps_no_state_between_callers(fig5a, line_plan):
    """Two callers re-planning with one shared planner do not cross: each re-plan continues its own plan."""
    planner = planner_for(fig5a.model)
    other = planner.plan(PlanRequest.from_problem(fig5a, mode="line", t_f=14.0), model=fig5a.model)
    t_now = 4.0
    k = int(np.searchsorted(line_plan.resim.ts, t_now))
    sim = line_plan.resim
    xp = np.r_[sim.q[k, [0, 4, 5]], sim.qd[k, [0, 4, 5]]]
    state = planner.state_from_joints(sim.q[k, 1:4], sim.qd[k, 1:4], sim.qdd[k, 1:4], xp)
    mine = planner.replan(line_plan, state, t_now)
    assert mine.t0 + mine.t_f == pytest.approx(line_plan.t_f)  # not the other caller's 14 s
    assert other.t_f == pytest.approx(14.0)


def test_a_negative_bucket_freedom_is_refused_at_the_request(fig5a):
    with pytest.raises(SwingfreeError, match=r"PlanRequest.dphi = -0.1: expected an angle in \[0, pi/2\]"):
        PlanRequest.from_problem(fig5a, dphi=-0.1)
    with pytest.raises(SwingfreeError, match=r"PlanRequest.u_min = -1: expected None or a floor > 0"):
        PlanRequest.from_problem(fig5a, u_min=-1)
    with pytest.raises(SwingfreeError, match="PlanRequest.mode = 'sideways': expected one of"):
        PlanRequest.from_problem(fig5a, mode="sideways")
    assert math.isclose(PlanRequest.from_problem(fig5a).dphi, math.radians(20.0))
