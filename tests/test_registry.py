"""Every planner of the registry, through the one protocol: poses, rest, limits, and no silent failure."""

import math

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.plan import Limits, PlannerSettings, PlanStatus
from swingfree.plan.registry import PLANNERS, Outcome, run_all
from swingfree.problem import problem_from_dict
from swingfree.study import compare

from .test_problem_cli import ROOT

#: the limits each planner promises to keep on its own motion (the quintic and the shapers promise none)
PROMISES = {"topp_time_optimal": ("joint_speed", "joint_accel"), "topp_fixed": ("joint_speed", "joint_accel"),
            "ocp": ("joint_speed",), "ocp_robust": ("joint_speed",)}
#: TOPP-RA's profiles start and end with a jump of the joint accelerations (reported, not smoothed)
ACCEL_JUMPS = ("topp_time_optimal", "topp_fixed")


@pytest.fixture(scope="module")
def fig5a():
    return load_problem(ROOT / "problems/paper_fig5a.toml")


@pytest.fixture(scope="module")
def outcomes(fig5a):
    return dict(zip(PLANNERS, run_all(fig5a)))


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_moves_between_the_requested_poses_and_ends_at_rest(fig5a, outcomes, name):
    out = outcomes[name]
    assert isinstance(out, Outcome) and out.status is PlanStatus.SUCCESS, out.message
    assert out.trajectory is not None and out.wall_time >= 0 and out.duration > 0
    ends = np.array([0.0, out.duration])
    q, qd, qdd = out.trajectory.evaluate(ends)
    start = fig5a.model.inverse_kinematics(fig5a.x_h, fig5a.y_start, fig5a.phi)
    end = fig5a.model.inverse_kinematics(fig5a.x_h, fig5a.y_end, fig5a.phi)
    assert q[0] == pytest.approx(start, abs=1e-6) and q[1] == pytest.approx(end, abs=1e-6)
    assert np.abs(qd).max() < 1e-6
    if name not in ACCEL_JUMPS:
        assert np.abs(qdd).max() < 1e-5
    # and holds still afterwards
    later = out.trajectory.evaluate(np.array([out.duration + 1.0]))
    assert later[0][0] == pytest.approx(end, abs=1e-6) and np.abs(later[1]).max() < 1e-9


@pytest.mark.parametrize("name", list(PLANNERS))
def test_planner_keeps_the_limits_it_promises(outcomes, name):
    out, lim = outcomes[name], Limits()
    ts = np.linspace(0.0, out.duration, 4001)
    _, qd, qdd = out.trajectory.evaluate(ts)
    promised = PROMISES.get(name, ())
    # 1 %: TOPP-RA's constant-acceleration parametrizer between grid points, the OCP's rows at the
    # collocation points only (between them it overshoots by < 0.3 %, measured)
    if "joint_speed" in promised:
        assert np.abs(qd).max() <= lim.joint_speed * 1.01
    if "joint_accel" in promised:
        assert np.abs(qdd).max() <= lim.joint_accel * 1.01


def test_ocp_outcomes_carry_their_verified_plan(outcomes):
    for name in ("ocp", "ocp_robust"):
        out = outcomes[name]
        assert out.planner.startswith("ocp_line") and out.plan is not None and out.plan.success
        assert out.wall_time == out.plan.solver.solve_time and out.duration == out.plan.t_f
    assert [r.sling_length_error for r in outcomes["ocp_robust"].plan.robust] == [-0.2, 0.2]


@pytest.fixture(scope="module")
def high_floor():
    """Fig. 5a with a floor of 1.45, above the ceiling 1.3968 of its end pose."""
    import tomllib

    data = tomllib.loads((ROOT / "problems/paper_fig5a.toml").read_text())
    data.setdefault("plan", {})["u_min"] = 1.45
    return problem_from_dict(data)


def test_no_planner_fails_silently(high_floor):
    for out in run_all(high_floor):
        if out.success:
            assert out.trajectory is not None and math.isfinite(out.duration)
        else:
            assert out.trajectory is None and math.isnan(out.duration)
            assert out.message and out.suggestion, out
    failed = {o.planner: o for o in run_all(high_floor, names=("topp_fixed", "ocp"))}
    assert failed["topp_fixed"].status is PlanStatus.INFEASIBLE and "stability floor" in failed["topp_fixed"].message
    assert failed["ocp_line"].status is PlanStatus.INFEASIBLE and "ceiling" in failed["ocp_line"].message


def test_compare_writes_failure_rows(high_floor, tmp_path):
    rows = {r["planner"]: r for r in compare(high_floor, tmp_path, robustness=False)}
    for name in ("topp_time_optimal", "topp_fixed", "ocp_line", "ocp_line_robust"):
        assert rows[name]["status"] == "failed" and rows[name]["note"], rows[name]
        assert not (tmp_path / name / "plan.csv").exists()
    assert rows["quintic"]["status"] == "ok" and (tmp_path / "quintic" / "plan.csv").exists()
    table = (tmp_path / "table.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in table[1:]] == list(rows)


def test_unknown_planner_names_are_refused(fig5a):
    from swingfree.errors import SwingfreeError

    with pytest.raises(SwingfreeError, match="unknown planners \\['zz'\\]; allowed: \\['quintic'"):
        run_all(fig5a, PlannerSettings(), names=("zz",))
