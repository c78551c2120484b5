"""Studies that combine planners, simulation and figures: what the scripts and the CLI run."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from . import metrics, plots, report
from .ocp import PlannerSettings, PlanRequest, planner_for
from .problem import load_problem
from .simulate import simulate
from .trajectories import PLAN_COLUMNS, to_table

PLAN_RATE = 200.0  #: samples per second of plan.csv [Hz]


def plan_table(plan, rate: float = PLAN_RATE) -> dict:
    """Columns of plan.csv (PLAN_COLUMNS) sampled at ``rate`` from the plan's start to its end."""
    n = int(round(plan.t_f * rate)) + 1
    ts = plan.t0 + np.linspace(0.0, plan.t_f, n)
    return dict(zip(PLAN_COLUMNS, to_table(plan.trajectory(), ts).T))


def run_plan(problem, mode: str | None = None, free_time: bool | None = None,
             settings: PlannerSettings | None = None, **changes):
    """Plan ``problem`` (optionally overriding its [plan] mode, free time and request fields)."""
    request = PlanRequest.from_problem(problem, mode=mode, free_time=free_time, **changes)
    planner = planner_for(problem.model, settings)
    return planner.plan(request, model=problem.model)


def write_plan(out_dir, problem, plan, quintic=None) -> dict:
    """Write plan.csv, summary.json and the comparison figures against the quintic into ``out_dir``."""
    out = Path(out_dir)
    quintic = quintic or simulate(problem)
    summary = {"problem": problem.name, **plan.summary(),
               "quintic": {k: v for k, v in metrics.summarize(quintic).items() if k != "liftoff_intervals"}}
    report.write_csv(out / "plan.csv", plan_table(plan))
    report.write_json(out / "summary.json", summary)
    label = f"OCP {plan.request.mode.value}" + (" free time" if plan.request.free_time else "")
    runs = {"quintic (paper)": quintic, label: plan.resim}
    plots.overlay(runs, out / "comparison.png", f"{problem.name}: quintic vs {label}")
    plots.joints(runs, out / "joints.png", f"{problem.name}: joint motions")
    plots.stability_vs_height(runs, out / "stability_vs_height.png", f"{problem.name}: u_s along the path")
    return summary


PAPER_SCENARIOS = ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7")


def plan_paper_scenarios(problems_dir, out_dir, modes=("paper", "line"), settings=None) -> list[dict]:
    """Plan each paper scenario in each mode; write results and return one table row per run."""
    rows = []
    for name in PAPER_SCENARIOS:
        problem = load_problem(Path(problems_dir) / f"{name}.toml")
        quintic = simulate(problem)
        qs = metrics.summarize(quintic)
        for mode in modes:
            plan = run_plan(problem, mode=mode, settings=settings)
            row = {"scenario": name, "mode": mode, "status": plan.status.value,
                   "quintic_min_us": qs["min_us_dyn"], "quintic_residual_deg": qs["residual_swing_deg"],
                   "quintic_max_dy_A": qs["max_dy_A"], "ceiling": plan.ceiling,
                   "solve_s": plan.solver["solve_time"], "iterations": plan.solver["iterations"]}
            if plan.resim is not None:
                s = plan.resim_summary
                row.update({"plan_min_us": s["min_us_dyn"], "predicted_min_us": plan.predicted["min_us_dyn"],
                            "plan_residual_deg": s["residual_swing_deg"], "plan_max_swing_deg": s["max_swing_deg"],
                            "plan_max_dy_A": s["max_dy_A"], "liftoff": bool(s["liftoff_intervals"])})
                write_plan(Path(out_dir) / name / mode, problem, plan, quintic)
            rows.append(row)
    table = report.markdown_table(rows, [
        ("scenario", "scenario", ""), ("quintic_min_us", "quintic min u_s", ".4f"),
        ("quintic_residual_deg", "quintic residual swing [deg]", ".2f"), ("mode", "mode", ""),
        ("status", "status", ""), ("plan_min_us", "plan min u_s (re-sim)", ".4f"),
        ("predicted_min_us", "predicted", ".4f"), ("ceiling", "ceiling", ".4f"),
        ("plan_residual_deg", "plan residual swing [deg]", ".3f"), ("plan_max_dy_A", "plan max dy_A [m]", ".4f"),
        ("solve_s", "solve [s]", ".2f")])
    report.write_json(Path(out_dir) / "table.json", rows)
    report.write_atomic(Path(out_dir) / "table.md", table)
    return rows
