"""Benchmark: the Monte Carlo study's open-loop runs (every planner's motion on drawn machines), serially and
on 2 local dask workers, with and without batching, in one process.

The planners run once (``run_all``); then the (planner, machine) simulations of ``montecarlo.study`` are
timed: serially in this process; on a 2-worker ``LocalCluster`` with one task per simulation
(``batch=1``, as before) and with the default batches. The cluster's start-up is inside the wall time,
as a user waits for it. Each task's CPU time and worker are recorded (the machine is shared: compare
CPU per worker with the wall time). Closed-loop rows are not timed here (the controller is rewritten
this session). Writes results/bench/montecarlo.json.
Usage: python scripts/bench_montecarlo.py [--samples 20]
"""

import argparse
import os
import time
from pathlib import Path

from swingfree import montecarlo, sweep
from swingfree.plan.registry import run_all
from swingfree.problem import load_problem
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]


def timed_sample(*args) -> tuple:
    """``montecarlo.run_sample`` with its CPU time [s] and worker process id (dask pickles it by value)."""
    c = time.process_time()
    row = montecarlo.run_sample(*args)
    return row, time.process_time() - c, os.getpid()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=20)
    a = ap.parse_args()
    problem = load_problem(ROOT / "problems" / "robustness_fig5b.toml")
    t = time.perf_counter()
    specs = {o.planner: montecarlo.motion_spec(o) for o in run_all(problem, None) if o.success}
    t_plan = time.perf_counter() - t
    drawn = montecarlo.draws(problem, a.samples)
    tasks = [(problem.source, specs[name], values) for name in specs for values in drawn]
    out = {"problem": problem.name, "samples": a.samples, "planners": sorted(specs), "tasks": len(tasks),
           "planning_wall_s": t_plan, "cpus": os.cpu_count()}
    results = {}
    for label, settings in (("serial", sweep.SweepSettings(workers=1, progress=False)),
                            ("2_workers_batch_1", sweep.SweepSettings(workers=2, batch=1, progress=False)),
                            ("2_workers_batched", sweep.SweepSettings(workers=2, progress=False))):
        load0, c0, t0 = os.getloadavg()[0], time.process_time(), time.perf_counter()
        timed = sweep.run(timed_sample, tasks, settings)
        results[label] = [r for r, _, _ in timed]
        per_worker: dict = {}
        for _, cpu, pid in timed:
            per_worker[str(pid)] = per_worker.get(str(pid), 0.0) + cpu
        out[label] = {"wall_s": time.perf_counter() - t0, "cpu_s_this_process": time.process_time() - c0,
                      "task_cpu_s_per_worker": per_worker,
                      "load_avg_1min_before": load0, "load_avg_1min_after": os.getloadavg()[0],
                      "batch": settings.batch_size(len(tasks), 2) if label != "serial" else None}
        print(label, out[label])
    out["same_numbers"] = all(results[k] == results["serial"] for k in results)
    for k in ("2_workers_batch_1", "2_workers_batched"):
        out[k]["speedup"] = out["serial"]["wall_s"] / out[k]["wall_s"]
    out["note"] = ("wall includes the local cluster's start-up (worker processes importing swingfree and "
                   "loading the cached compiled functions); the machine is shared by other sessions")
    write_json(ROOT / "results" / "bench" / "montecarlo.json", out)
    print({k: v for k, v in out.items() if not isinstance(v, dict)})


if __name__ == "__main__":
    main()
