"""Plan the four paper scenarios (paper and line modes, N = 80 as plan_paper_scenarios.py) and the three lift
tasks (as plan_tasks.py) with the cylinder rows: the default supply (32 MPa, 400 l/min) and the pump cut to a
third. Every plan is verified on the hydraulic plant (valve lag 0.08 s led by the set-points, flow sharing,
reliefs). Writes results/hydraulics/scenarios.md and scenarios.json: status, what binds, the plant's min u_s,
residual swing, peak valve demand and peak pressures, solve time.

Usage: python scripts/plan_hydraulic_scenarios.py
"""

from dataclasses import replace
from pathlib import Path

from swingfree import load_problem
from swingfree.hydraulics import L_MIN, Hydraulics, default_supply
from swingfree.metrics import hydraulic_summary
from swingfree.plan import DirectCollocation, PlannerSettings
from swingfree.plan.registry import plan_problem
from swingfree.report import markdown_table, write_atomic, write_json
from swingfree.study import PAPER_SCENARIOS, TASK_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


def _runs():
    """(scenario, mode or None, settings or None) as plan_paper_scenarios.py and plan_tasks.py plan them."""
    paper = PlannerSettings(transcription=DirectCollocation(N=80))
    for name in PAPER_SCENARIOS:
        for mode in ("paper", "line"):
            yield name, mode, paper
    for name in TASK_SCENARIOS:
        yield name, None, None


def main() -> list:
    rows = []
    for name, mode, settings in _runs():
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        for pump in (400.0, 400.0 / 3):
            supply = replace(default_supply(), pump_flow=pump * L_MIN)
            hyd = replace(problem, hydraulics=Hydraulics.paper(problem.model.params, supply))
            plan = plan_problem(hyd, mode=mode, settings=settings)
            row = {"scenario": name, "mode": plan.request.mode.value, "pump_l_min": pump,
                   "status": plan.status.value, "binding": plan.binding or ("" if plan.success else plan.message),
                   "solve_s": plan.solver.solve_time, "iterations": plan.solver.iterations}
            if plan.resim is not None:
                peaks = hydraulic_summary(plan.resim, hyd.hydraulics)
                row.update(min_us=plan.resim_summary.min_us_dyn, residual_deg=plan.resim_summary.residual_swing_deg,
                           on_plant="valve_boom" in plan.resim.extra,
                           peak_flow_l_min=peaks["peak_pump_demand_l_min"]["value"],
                           **{f"peak_p_{c}_MPa": v["value"] for c, v in peaks["peak_pressure_MPa"].items()})
            rows.append(row)
            print(row, flush=True)
    table = markdown_table(rows, [
        ("scenario", "scenario", ""), ("mode", "mode", ""), ("pump_l_min", "pump [l/min]", ".0f"),
        ("status", "status", ""), ("binding", "binding (failed)", ""), ("min_us", "min u_s (plant)", ".4f"),
        ("residual_deg", "residual swing (plant) [deg]", ".4f"),
        ("peak_flow_l_min", "peak valve demand [l/min]", ".1f"), ("peak_p_boom_MPa", "peak p boom [MPa]", ".1f"),
        ("peak_p_stick_MPa", "peak p stick [MPa]", ".1f"), ("peak_p_bucket_MPa", "peak p bucket [MPa]", ".1f"),
        ("solve_s", "solve [s]", ".2f")])
    out = ROOT / "results" / "hydraulics"
    write_json(out / "scenarios.json", rows)
    write_atomic(out / "scenarios.md", table)
    print(table)
    return rows


if __name__ == "__main__":
    main()
