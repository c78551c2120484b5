"""Plan the four paper scenarios (paper and line modes, N = 80 as plan_paper_scenarios.py) with the cylinder
rows: the default supply (32 MPa, 400 l/min) and the pump cut to a third. Writes results/hydraulics/scenarios.md
and scenarios.json: status, what binds, the re-simulated peak pump demand and peak pressures, solve time.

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
from swingfree.study import PAPER_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


def main() -> list:
    settings = PlannerSettings(transcription=DirectCollocation(N=80))
    rows = []
    for name in PAPER_SCENARIOS:
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        for pump in (400.0, 400.0 / 3):
            supply = replace(default_supply(), pump_flow=pump * L_MIN)
            hyd = replace(problem, hydraulics=Hydraulics.paper(problem.model.params, supply))
            for mode in ("paper", "line"):
                plan = plan_problem(hyd, mode=mode, settings=settings)
                row = {"scenario": name, "mode": mode, "pump_l_min": pump, "status": plan.status.value,
                       "binding": plan.binding, "solve_s": plan.solver.solve_time,
                       "iterations": plan.solver.iterations}
                if plan.resim is not None:
                    peaks = hydraulic_summary(plan.resim, hyd.hydraulics)
                    row.update(min_us=plan.resim_summary.min_us_dyn,
                               peak_flow_l_min=peaks["peak_pump_flow_l_min"]["value"],
                               **{f"peak_p_{c}_MPa": v["value"] for c, v in peaks["peak_pressure_MPa"].items()})
                rows.append(row)
                print(row, flush=True)
    table = markdown_table(rows, [
        ("scenario", "scenario", ""), ("mode", "mode", ""), ("pump_l_min", "pump [l/min]", ".0f"),
        ("status", "status", ""), ("binding", "binding (failed)", ""), ("min_us", "min u_s (re-sim)", ".4f"),
        ("peak_flow_l_min", "peak pump demand [l/min]", ".0f"), ("peak_p_boom_MPa", "peak p boom [MPa]", ".1f"),
        ("peak_p_stick_MPa", "peak p stick [MPa]", ".1f"), ("peak_p_bucket_MPa", "peak p bucket [MPa]", ".1f"),
        ("solve_s", "solve [s]", ".2f")])
    out = ROOT / "results" / "hydraulics"
    write_json(out / "scenarios.json", rows)
    write_atomic(out / "scenarios.md", table)
    print(table)
    return rows


if __name__ == "__main__":
    main()
