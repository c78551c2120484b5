"""Benchmark: the planner with and without the cylinder rows on Fig. 5b (line mode, N = 60), three solves of
each, alternating, so both see the same machine load. Prints the solve wall times, the CPU time of plan() and
the ratios of the medians; writes results/bench/hydraulic_ocp.json.

Usage: python scripts/bench_hydraulic_ocp.py
"""

import statistics
import time
from dataclasses import replace
from pathlib import Path

from swingfree import load_problem
from swingfree.hydraulics import Hydraulics
from swingfree.plan import PlannerSettings, PlanRequest, planner_for
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    request = PlanRequest.from_problem(problem, mode="line")
    plain = PlannerSettings()
    hydraulic = replace(plain, limits=replace(plain.limits, hydraulics=Hydraulics.paper(problem.model.params)))
    planners = {"plain": planner_for(problem.model, plain), "hydraulic": planner_for(problem.model, hydraulic)}
    out = {name: {"solve_s": [], "plan_cpu_s": [], "iterations": []} for name in planners}
    for _ in range(3):
        for name, planner in planners.items():
            cpu = time.process_time()
            plan = planner.plan(request, model=problem.model)
            out[name]["plan_cpu_s"].append(time.process_time() - cpu)
            out[name]["solve_s"].append(plan.solver.solve_time)
            out[name]["iterations"].append(plan.solver.iterations)
            assert plan.success, plan.message
    for key in ("solve_s", "plan_cpu_s"):
        out[f"ratio_{key}"] = statistics.median(out["hydraulic"][key]) / statistics.median(out["plain"][key])
    write_json(ROOT / "results" / "bench" / "hydraulic_ocp.json", out)
    print(out)
