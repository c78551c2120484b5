"""Benchmark: the planner with and without the cylinder rows on Fig. 5b (line mode, N = 60), three solves of
each, alternating, so both see the same machine load. Records per solve IPOPT's wall time, the CPU time
(``time.process_time``) of the solve alone (the solver called as ``Planner.plan`` calls it) and of the whole
``plan()`` (with its verification; the hydraulic one also on the hydraulic plant), the iterations and the CPU
time of the derivative callbacks; prints the ratios of the medians; writes results/bench/hydraulic_ocp.json.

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
KEYS = ("solve_s", "solve_cpu_s", "plan_cpu_s", "derivatives_cpu_s", "iterations")


class _Timed:
    """A solver that records the CPU time of each call (the planner's IPOPT, unchanged otherwise)."""

    def __init__(self, solver, log):
        self.solver, self.log = solver, log

    def __call__(self, **kw):
        cpu = time.process_time()
        out = self.solver(**kw)
        self.log.append((time.process_time() - cpu, self.solver.stats()))
        return out

    def stats(self):
        return self.solver.stats()


def main() -> dict:
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    request = PlanRequest.from_problem(problem, mode="line")
    plain = PlannerSettings()
    hydraulic = replace(plain, limits=replace(plain.limits, hydraulics=Hydraulics.paper(problem.model.params)))
    planners = {"plain": planner_for(problem.model, plain), "hydraulic": planner_for(problem.model, hydraulic)}
    out = {name: {k: [] for k in KEYS} for name in planners}
    for planner in planners.values():  # builds the solver of the plan's row set (not timed)
        planner.plan(request, model=problem.model)
    for _ in range(3):
        for name, planner in planners.items():
            log = []
            planner._solvers = {k: s if isinstance(s, _Timed) else _Timed(s, log)
                                for k, s in planner._solvers.items()}
            for s in planner._solvers.values():
                s.log = log
            cpu = time.process_time()
            plan = planner.plan(request, model=problem.model)
            out[name]["plan_cpu_s"].append(time.process_time() - cpu)
            assert plan.success and len(log) == 1, plan.message
            cpu_solve, stats = log[0]
            out[name]["solve_cpu_s"].append(cpu_solve)
            out[name]["solve_s"].append(plan.solver.solve_time)
            out[name]["iterations"].append(plan.solver.iterations)
            out[name]["derivatives_cpu_s"].append(sum(v for k, v in stats.items() if k.startswith("t_proc_nlp")))
    for key in KEYS[:4]:
        out[f"ratio_{key}"] = statistics.median(out["hydraulic"][key]) / statistics.median(out["plain"][key])
    write_json(ROOT / "results" / "bench" / "hydraulic_ocp.json", out)
    print(out)
    return out


if __name__ == "__main__":
    main()
