"""The planner's cylinder rows (forces within relief, cylinder speeds, the shared pump flow, the pump power), their
TOPP-RA counterparts, and a planner without hydraulics that is today's."""

import csv
import json
from dataclasses import replace

import casadi as ca
import numpy as np
import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.errors import SwingfreeError
from swingfree.hydraulics import L_MIN, Hydraulics, default_supply
from swingfree.metrics import hydraulic_summary
from swingfree.plan import PlanStatus, topp
from swingfree.plan.registry import plan_problem
from swingfree.plan.rows import (
    FLOW_EPS,
    HYDRAULIC_MARGIN,
    PATH_ROWS,
    W_EPS,
    BoundsContext,
    path_bounds,
    path_rows,
    supplied_flow,
    supplied_power,
)
from swingfree.plan.settings import Limits
from swingfree.plan.topp import RigidArm
from swingfree.trajectories import SampledTrajectory

from .test_problem_cli import ROOT

FIG5B = ROOT / "problems/paper_fig5b.toml"
HYD = Hydraulics.paper()


def _with_pump(problem, l_min: float):
    supply = replace(default_supply(), pump_flow=l_min * L_MIN)
    return replace(problem, hydraulics=Hydraulics.paper(problem.model.params, supply))


def test_without_hydraulics_the_rows_and_bounds_are_todays_and_with_them_the_cylinders_replace_the_torques():
    assert path_rows() is PATH_ROWS and Limits().hydraulics is None
    rows = path_rows(0, 4, HYD)
    kept = [r for r in PATH_ROWS if not r.name.startswith("torque")]
    assert len(kept) == len(PATH_ROWS) - 3 and rows[:len(kept)] == tuple(kept)  # the torque rows leave
    assert [r.name for r in rows[len(kept):]] == [
        "boom-force", "stick-force", "bucket-force", "pump-flow", "pump-power"]
    ctx = BoundsContext(Limits(), (1.5, 7.5), np.zeros(15), np.ones(15))
    lo, hi = path_bounds(ctx)
    torque = [i for i, r in enumerate(PATH_ROWS) if r.name.startswith("torque")]
    assert np.all(lo[torque] == -1.0) and np.all(hi[torque] == 1.0)
    lo, hi = path_bounds(replace(ctx, limits=Limits(hydraulics=HYD)), rows)
    assert np.isinf(hi[-1])  # no pump power given: no power row
    assert hi[-2] == pytest.approx(HYDRAULIC_MARGIN)  # 400 l/min in units of 400 l/min, less the margin
    lo_f, hi_f = HYD.force_limits()
    assert hi[len(kept)] * HYD.cap_areas[0] * 1e7 == pytest.approx(HYDRAULIC_MARGIN * hi_f[0])


def test_limits_refuse_anything_but_hydraulics():
    with pytest.raises(SwingfreeError, match=r"Limits.hydraulics = 3: expected None or a swingfree.hydraulics"):
        Limits(hydraulics=3)


def test_the_smooth_pump_rows_bound_the_exact_ones_from_above_and_closely():
    rng = np.random.default_rng(1)
    ld, f = ca.SX.sym("ld", 3), ca.SX.sym("f", 3)
    flow = ca.Function("flow", [ld], [supplied_flow(ld, HYD)])
    power = ca.Function("power", [f, ld], [supplied_power(f, ld)])
    for _ in range(200):
        rates, forces = rng.normal(0, 0.2, 3), rng.normal(0, 3e5, 3)
        exact = np.sum(np.where(rates > 0, HYD.cap_areas * rates, -HYD.rod_areas * rates))
        assert exact <= float(flow(rates)) <= exact + 0.5 * np.sum(HYD.cap_areas + HYD.rod_areas) * FLOW_EPS
        work = np.sum(np.maximum(forces * rates, 0.0))
        assert work <= float(power(forces, rates)) <= work + 1.5 * W_EPS


@pytest.fixture(scope="module")
def fig5b():
    return load_problem(FIG5B)


def test_plans_keep_the_pump_and_the_relief_and_a_third_of_the_pump_is_named_when_it_binds(fig5b):
    plan = plan_problem(_with_pump(fig5b, 400.0), mode="line")
    assert plan.success, plan.message
    peaks = hydraulic_summary(plan.resim, HYD)
    assert 250.0 < peaks["peak_pump_flow_l_min"]["value"] <= 400.0 * 1.001
    assert all(p["value"] <= 32.0 * 1.01 for p in peaks["peak_pressure_MPa"].values())
    starved = plan_problem(_with_pump(fig5b, 400.0 / 3), mode="line")
    assert starved.status is PlanStatus.INFEASIBLE
    assert starved.binding.startswith("pump-flow at t = ") and "pump_flow_l_min" in starved.suggestion
    assert "pump-flow at t = " in starved.message


def test_topp_keeps_the_pump_flow_and_the_relief_and_slows_down_for_a_smaller_pump(fig5b):
    m = fig5b.model
    durations = []
    for pump in (400.0, 400.0 / 3):
        hyd = _with_pump(fig5b, pump).hydraulics
        res = topp.plan_topp_line(m, fig5b.start_pose, fig5b.end_pose, topp.ToppSettings(limits=Limits(hydraulics=hyd)))
        assert res.success, res.message
        q, qd, qdd = res.trajectory.evaluate(res.trajectory.ts)
        assert np.max(hyd.flows(q, qd).sum(axis=1)) <= pump * L_MIN * 1.001
        arm = RigidArm(m, fig5b.phi)
        forces = hyd.forces(q, np.array([arm.torques(*row) for row in zip(q, qd, qdd)]))
        lo, hi = hyd.force_limits()
        assert np.all(forces <= hi * 1.001) and np.all(forces >= lo * 1.001)
        durations.append(res.t_f)
    assert durations[1] > 2.0 * durations[0]


def test_cli_plan_with_hydraulics_writes_the_cylinder_forces_and_the_peaks(tmp_path):
    path = tmp_path / "fig5b.toml"
    path.write_text(FIG5B.read_text() + "\n[hydraulics]\nrelief_pressure_MPa = 32.0\npump_flow_l_min = 400.0\n")
    out = tmp_path / "plan"
    assert main(["plan", str(path), "--mode", "line", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["peak_pump_flow_l_min"]["value"] <= 400.0 * 1.001
    assert set(summary["peak_pressure_MPa"]) == {"boom", "stick", "bucket"}
    assert "peak_pump_flow_l_min" in summary["quintic"]
    with open(out / "plan.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {"F_boom", "F_stick", "F_bucket"} <= set(rows[0]) and float(rows[0]["F_boom"]) > 0
    assert SampledTrajectory.from_csv(out / "plan.csv").t_motion == pytest.approx(float(rows[-1]["t"]))  # still a plan
    # the plan verified on the hydraulic plant, and plan.csv, simulated there, executes as the plan says
    assert "hydraulic plant" in summary["message"] and summary["peak_pump_demand_l_min"]["value"] <= 400.0 * 1.001
    assert main(["simulate", str(path), "--trajectory", str(out / "plan.csv"), "--out", str(tmp_path / "sim")]) == 0
    again = json.loads((tmp_path / "sim" / "summary.json").read_text())
    for key in ("min_us_dyn", "residual_swing_deg", "max_swing_deg"):
        assert again[key] == pytest.approx(summary[key], rel=1e-5, abs=1e-5)
    assert again["peak_pump_demand_l_min"]["value"] == pytest.approx(summary["peak_pump_demand_l_min"]["value"],
                                                                     rel=1e-4)


def test_a_pump_power_limit_holds_where_the_plan_without_it_needs_more(fig5b):
    """Fig. 5b's line plan needs 17 kW of pump power; with pump_power = 5 kW it plans within it (re-simulated)."""
    hyd = Hydraulics.paper(fig5b.model.params, replace(default_supply(), pump_power=5e3))
    plan = plan_problem(replace(fig5b, hydraulics=hyd), mode="line")
    assert plan.success, plan.message
    r = plan.resim
    forces, rates = hyd.forces(r.q[:, 1:4], r.tau), hyd.arms(r.q[:, 1:4]) * r.qd[:, 1:4]
    assert np.max(np.sum(np.maximum(forces * rates, 0.0), axis=1)) <= 5e3 * 1.001
    free = plan_problem(_with_pump(fig5b, 400.0), mode="line").resim
    forces, rates = hyd.forces(free.q[:, 1:4], free.tau), hyd.arms(free.q[:, 1:4]) * free.qd[:, 1:4]
    assert np.max(np.sum(np.maximum(forces * rates, 0.0), axis=1)) > 10e3
