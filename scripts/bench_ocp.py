"""Benchmark: planner build, cold solve and warm re-plan on the Fig. 5b scenario (line mode, N = 60), and the
slewing planner (issue 20) on problems/slewing_plan.toml (N = 40): build, solve, verifying re-simulation.

Writes results/bench/ocp.json. Usage: python scripts/bench_ocp.py
"""

import time
from pathlib import Path

from swingfree.bench import bench_ocp
from swingfree.problem import load_problem
from swingfree.report import write_json
from swingfree.slewing.plan import SlewingPlanner, SlewingPlanSettings
from swingfree.slewing.simulate import slewing_model

ROOT = Path(__file__).resolve().parents[1]


def bench_slewing(path) -> dict:
    """The slewing row: planner build (derivatives loaded from the cache or compiled), then one plan."""
    problem = load_problem(path)
    t = time.perf_counter()
    planner = SlewingPlanner(slewing_model(problem), SlewingPlanSettings())
    build = time.perf_counter() - t
    t = time.perf_counter()
    plan = planner.plan(problem)
    s = plan.resim_summary
    return {"problem": problem.name, "N": planner.settings.N, "build_s": build, "solve_s": plan.solve_time,
            "plan_with_resimulation_s": time.perf_counter() - t, "iterations": plan.iterations,
            "status": plan.status.value, "residual_swing_deg": s.residual_swing_deg if s else None,
            "min_us_dyn": s.min_us_dyn if s else None, "ceiling": plan.ceiling}


if __name__ == "__main__":
    out = bench_ocp(ROOT / "problems" / "paper_fig5b.toml")
    out["slewing"] = bench_slewing(ROOT / "problems" / "slewing_plan.toml")
    write_json(ROOT / "results" / "bench" / "ocp.json", out)
    print(out)
