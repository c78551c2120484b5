"""Benchmark: cold plans of Fig. 5b-like requests from the quintic and from the plan library, side by side.

Ten requests around Fig. 5b (line mode, N = 60): the line's abscissa, the start and end heights and the payload
mass drawn from a fixed seed (x_H +- 0.5 m, heights +- 0.5 m, mass 1500-3000 kg), none on a node of the
library (checked). Each is planned twice in this process, after one untimed plan that builds the planner:
from the paper's quintic (the planner's library switched off) and from the shipped library of solved plans
(``swingfree.plan.library``: interpolated primal and multipliers, IPOPT warm start). Reported per request and
as medians: IPOPT iterations, the solve's wall and CPU time, the whole ``Planner.plan`` call's wall and CPU time
(``time.process_time``; the machine is shared, so CPU beside wall), the status and the two plans' z.
This is issue 19's part 6 (target: cold solve <= 0.3 s, the median over >= 10 requests not in the library).
Writes results/bench/cold_plan.json.
Usage: python scripts/bench_cold_plan.py [--requests 10]
"""

import argparse
import dataclasses
import os
import statistics
import time
from pathlib import Path

import numpy as np

from swingfree.model import Excavator
from swingfree.plan import PlannerSettings, PlanRequest, planner_for
from swingfree.plan.library import request_key, shipped_library
from swingfree.problem import load_problem
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]


class CpuTimed:
    """An NLP solver that adds the CPU time [s] of its calls to ``cpu``."""

    def __init__(self, solver, cpu: list):
        self.solver, self.cpu = solver, cpu

    def __call__(self, **kwargs):
        c = time.process_time()
        try:
            return self.solver(**kwargs)
        finally:
            self.cpu.append(time.process_time() - c)

    def stats(self):
        return self.solver.stats()


def timed_plan(planner, req, model, library) -> dict:
    """One plan of ``req`` with the planner's library set to ``library``: its numbers (the solve's CPU time
    from its solver calls, the solve's wall time from ``SolverStats``)."""
    saved, planner.plan_library = planner.plan_library, library
    cpu: list = []
    solver_for = planner._solver_for
    planner._solver_for = lambda keep, warm=False: CpuTimed(solver_for(keep, warm), cpu)
    try:
        c, t = time.process_time(), time.perf_counter()
        plan = planner.plan(req, model=model)
        wall, plan_cpu = time.perf_counter() - t, time.process_time() - c
    finally:
        planner.plan_library = saved
        del planner._solver_for
    return {"status": plan.status.value, "iterations": plan.solver.iterations, "solve_s": plan.solver.solve_time,
            "solve_cpu_s": sum(cpu), "plan_wall_s": wall, "plan_cpu_s": plan_cpu, "z": plan.z}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--requests", type=int, default=10)
    a = ap.parse_args()
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    planner = planner_for(problem.model, PlannerSettings())
    library = shipped_library()
    if library is None:
        raise SystemExit("no plan library shipped: run scripts/build_plan_library.py")
    planner.plan(PlanRequest.from_problem(problem, mode="line"))  # builds the solvers: not timed
    nodes = {tuple(float(v) for v in c) for c in np.array(np.meshgrid(*library.axes, indexing="ij")).reshape(4, -1).T}
    rng = np.random.default_rng(19)
    rows = []
    for _ in range(a.requests):
        dx, dy0, dy1 = rng.uniform(-0.5, 0.5, 3)
        mass = float(rng.uniform(1500.0, 3000.0))
        model = Excavator.from_params(problem.model.params.replace(m5=mass))
        moved = dataclasses.replace(problem, model=model, x_h=problem.x_h + dx, y_start=problem.y_start + dy0,
                                    y_end=problem.y_end + dy1)
        req = PlanRequest.from_problem(moved, mode="line")
        coords = request_key(req, model)[0]
        if coords in nodes:
            raise SystemExit(f"request {coords} is a library node")
        row = {"x_h": moved.x_h, "y_start": moved.y_start, "y_end": moved.y_end, "mass": mass,
               "covered": library.start(req, model, planner.library_key, np.zeros(planner.transcription.layout.nw),
                                        np.full(planner.transcription.layout.nw, -np.inf),
                                        np.full(planner.transcription.layout.nw, np.inf)) is not None}
        for name, lib in (("quintic", None), ("library", library)):
            row[name] = timed_plan(planner, req, model, lib)
        rows.append(row)
        print(row, flush=True)

    def med(name, key):
        return statistics.median(r[name][key] for r in rows)

    out = {"requests": rows, "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0], "target_solve_s": 0.3,
           "note": "the machine was shared with other engineers' jobs: CPU times beside wall times"}
    for name in ("quintic", "library"):
        out[name] = {"successes": sum(r[name]["status"] == "success" for r in rows),
                     **{f"median_{k}": med(name, k) for k in ("iterations", "solve_s", "solve_cpu_s", "plan_wall_s",
                                                                   "plan_cpu_s")},
                     "max_solve_s": max(r[name]["solve_s"] for r in rows)}
    both = [r for r in rows if r["quintic"]["status"] == r["library"]["status"] == "success"]
    out["max_dz_both_success"] = max((abs(r["quintic"]["z"] - r["library"]["z"]) for r in both), default=None)
    write_json(ROOT / "results" / "bench" / "cold_plan.json", out)
    print({k: v for k, v in out.items() if k != "requests"})


if __name__ == "__main__":
    main()
