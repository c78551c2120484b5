"""Plans and simulations on the hydraulic plant (issue 18): the valves led by their lag execute a motion as the
ideal joints do; a plan with cylinder rows is verified there; ``simulate`` of a problem with [hydraulics]."""

import tomllib
from dataclasses import replace

import numpy as np
import pytest

from swingfree import load_problem, simulate
from swingfree.errors import SimulationError
from swingfree.hydraulics import L_MIN, MPA, Hydraulics, Supply
from swingfree.hydroplant import run_on_cylinders, simulate_problem, valve_demand
from swingfree.metrics import summarize
from swingfree.plan import PlannerSettings
from swingfree.plan.hydroverify import verify_on_cylinders
from swingfree.plan.registry import plan_problem
from swingfree.plan.result import PlanStatus
from swingfree.plan.verify import Verdict
from swingfree.problem import problem_from_dict

from .test_problem_cli import ROOT

FIG5B = ROOT / "problems" / "paper_fig5b.toml"


@pytest.fixture(scope="module")
def fig5b():
    return load_problem(FIG5B)


@pytest.fixture(scope="module")
def plan(fig5b):
    """Fig. 5b in paper mode with the cylinder rows: stopping 10 deg of swing takes the whole pump."""
    return plan_problem(replace(fig5b, hydraulics=Hydraulics.paper(fig5b.model.params)), mode="paper")


def parse_problem(text: str):
    return problem_from_dict(tomllib.loads(text))


def test_the_arms_rates_are_the_derivatives_of_the_arms():
    hyd = Hydraulics.paper()
    lo, hi = hyd.joint_ranges().min(axis=1), hyd.joint_ranges().max(axis=1)
    h = 1e-6
    for q in np.linspace(lo + 0.05, hi - 0.05, 7):
        arm = [np.asarray(hyd.function(q + d)[1]).ravel() for d in (h, -h)]
        assert np.asarray(hyd.curvature_function(q)).ravel() == pytest.approx((arm[0] - arm[1]) / (2 * h), abs=1e-7)


def test_led_valves_execute_the_set_points_as_ideal_joints_and_unled_ones_lag(fig5b):
    """The valve command L_d_set + T_v L_dd_set is the exact feed-forward of the first-order valve: Fig. 5b's
    quintic on the hydraulic plant moves as on the ideal joints; without the lead (or with a wrong lag) it lags."""
    hyd = Hydraulics.paper(fig5b.model.params)
    ideal = simulate(fig5b)
    kw = {"initial_swing": fig5b.initial_swing, "settings": fig5b.simulation}
    led = run_on_cylinders(fig5b.model, hyd, fig5b.trajectory, fig5b.t_end, **kw)
    assert np.abs(led.q - ideal.q).max() < 1e-8  # rad
    assert np.abs(led.us_dyn - ideal.us_dyn).max() < 1e-6
    assert np.min(led.extra["flow_share"]) == 1.0 and np.max(led.extra["stall_boom"]) == 0.0
    slow = run_on_cylinders(fig5b.model, hyd, fig5b.trajectory, fig5b.t_end,
                            true_supply=replace(hyd.supply, valve_time_constant=0.1), **kw)
    lag = np.degrees(np.abs(slow.q[:, 1:4] - ideal.q[:, 1:4]).max(axis=0))
    assert np.all(lag > 0.01) and np.all(lag < 0.2)  # 25 % more lag than told: a few hundredths of a degree


def test_a_plan_with_cylinder_rows_is_verified_on_the_hydraulic_plant(plan):
    assert plan.success, plan.message
    assert "hydraulic plant" in plan.message and "valve_boom" in plan.resim.extra
    assert plan.resim_summary.residual_swing_deg < 0.01  # the swing-free end holds on the valves
    demand = valve_demand(plan.resim, Hydraulics.paper())
    assert demand.max() <= 400.0 * L_MIN * (1 + 1e-3)
    assert demand.max() > 0.95 * 400.0 * L_MIN  # the plan takes the whole pump
    assert plan.summary()["min_us_dyn"] == pytest.approx(plan.predicted.min_us_dyn, abs=0.005)


def _judged(plan, supply):
    hyd = Hydraulics.paper(plan.model.params, supply)
    ok = Verdict(PlanStatus.SUCCESS, "verified on the ideal joints")
    return verify_on_cylinders(ok, plan.trajectory(), plan.model, plan.request, hyd, PlannerSettings().verification,
                               plan.predicted.min_us_dyn)


def test_the_plant_names_a_pump_or_a_relief_the_plan_does_not_fit(plan):
    smaller = _judged(plan, Supply(pump_flow=300.0 * L_MIN))
    assert smaller.status is PlanStatus.RESIM_VIOLATION
    assert "the valves ask the pump for" in smaller.message and "more than its 300.0 l/min" in smaller.message
    assert "pump_flow_l_min" in smaller.suggestion
    weak = _judged(plan, Supply(relief=(19.0 * MPA, 32.0 * MPA, 32.0 * MPA)))  # the boom holds 20.6 MPa at rest
    assert weak.status is PlanStatus.RESIM_VIOLATION and "boom cylinder" in weak.message
    assert "relief" in weak.message and "relief_pressure_MPa" in weak.suggestion
    assert _judged(plan, Supply()).status is PlanStatus.SUCCESS
    untold = Verdict(PlanStatus.INFEASIBLE, "no motion")
    assert verify_on_cylinders(untold, None, None, None, Hydraulics.paper(), None, 0.0) is untold


def test_simulate_of_a_problem_with_hydraulics_runs_the_true_pump(fig5b):
    text = FIG5B.read_text() + "\n[hydraulics]\npump_flow_l_min = 400.0\n"
    told = simulate_problem(parse_problem(text))
    assert summarize(told).residual_swing_deg == pytest.approx(summarize(simulate(fig5b)).residual_swing_deg,
                                                               abs=1e-6)
    small = simulate_problem(parse_problem(text + "[plant]\npump_flow_l_min = 133.0\n"))
    hyd = Hydraulics.paper()
    assert valve_demand(small, hyd).max() > 150.0 * L_MIN  # the valves ask more than the true pump ...
    assert small.extra["pump_flow"].max() <= 133.0 * L_MIN * (1 + 1e-9)  # ... which gives what it has
    assert np.min(small.extra["flow_share"]) < 0.9
    with pytest.raises(SimulationError, match=r"\[events\]"):
        simulate_problem(parse_problem(text + "[events]\nsling_slack = 0.2\n"))
    with pytest.raises(SimulationError, match="no \\[hydraulics\\]"):
        simulate_problem(fig5b)


def _purple_pixels(gif) -> int:
    """Pixels of the first frame near tab:purple, the bucket cylinder's colour (no other artist uses it)."""
    from PIL import Image

    with Image.open(gif) as im:
        rgb = np.asarray(im.convert("RGB"), dtype=float)
    return int(np.sum(np.linalg.norm(rgb - [148.0, 103.0, 189.0], axis=2) < 25.0))


def test_animation_frames_draw_the_cylinders(fig5b, tmp_path):
    from swingfree import plots

    run = simulate(fig5b.model, fig5b.trajectory, 1.0)
    runs = {"fig5b": (fig5b.model.params, run)}
    with_cylinders = plots.animate(runs, tmp_path / "h.gif", fps=2.0, hydraulics=Hydraulics.paper())
    without = plots.animate(runs, tmp_path / "p.gif", fps=2.0)
    assert _purple_pixels(with_cylinders) > 20 and _purple_pixels(without) == 0
