"""Benchmark: cold plans (the quintic as first guess) of Fig. 5b-like requests, in IPOPT iterations and wall time.

Ten requests around Fig. 5b (line mode, N = 60): the line's abscissa, the start and end heights and the payload
mass drawn from a fixed seed (x_H +- 0.5 m, heights +- 0.5 m, mass 1500-3000 kg), each planned once after one
untimed plan that builds the planner; median and spread of the iterations and of the solve time. This is the
baseline of issue 19's part 6 (target: cold solve <= 0.3 s). Beside it, each request warm-started from the
nearest plan of a library of one (Fig. 5b's own plan, ``previous=``): what a library of solved plans could give.
Writes results/bench/cold_plan.json.
Usage: python scripts/bench_cold_plan.py [--requests 10]
"""

import argparse
import dataclasses
import os
import statistics
from pathlib import Path

import numpy as np

from swingfree.model import Excavator
from swingfree.plan import PlannerSettings, PlanRequest, planner_for
from swingfree.plan.registry import plan_problem
from swingfree.problem import load_problem
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--requests", type=int, default=10)
    a = ap.parse_args()
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    nominal = plan_problem(problem, mode="line")  # builds (or loads) the planner: not timed
    rng = np.random.default_rng(19)
    rows = []
    for _ in range(a.requests):
        dx, dy0, dy1 = rng.uniform(-0.5, 0.5, 3)
        mass = float(rng.uniform(1500.0, 3000.0))
        model = Excavator.from_params(problem.model.params.replace(m5=mass))
        req = dataclasses.replace(problem, model=model, x_h=problem.x_h + dx, y_start=problem.y_start + dy0,
                                  y_end=problem.y_end + dy1)
        plan = plan_problem(req, mode="line")
        # the same request warm-started from the nearest solved plan of a library of one (Fig. 5b's own)
        warm = planner_for(problem.model, PlannerSettings()).plan(PlanRequest.from_problem(req, mode="line"),
                                                                  model=model, previous=nominal)
        rows.append({"x_h": req.x_h, "y_start": req.y_start, "y_end": req.y_end, "mass": mass,
                     "status": plan.status.value, "iterations": plan.solver.iterations,
                     "solve_s": plan.solver.solve_time, "from_library_status": warm.status.value,
                     "from_library_iterations": warm.solver.iterations, "from_library_solve_s": warm.solver.solve_time,
                     "from_library_dz": abs(warm.z - plan.z) if plan.success and warm.success else None})
        print(rows[-1])
    ok = [r for r in rows if r["status"] == "success"]
    out = {"requests": rows, "successes": len(ok), "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
           "median_iterations": statistics.median(r["iterations"] for r in rows),
           "median_solve_s": statistics.median(r["solve_s"] for r in rows),
           "max_solve_s": max(r["solve_s"] for r in rows), "target_solve_s": 0.3,
           "from_library_median_iterations": statistics.median(r["from_library_iterations"] for r in rows),
           "from_library_median_solve_s": statistics.median(r["from_library_solve_s"] for r in rows)}
    write_json(ROOT / "results" / "bench" / "cold_plan.json", out)
    print({k: v for k, v in out.items() if k != "requests"})


if __name__ == "__main__":
    main()
