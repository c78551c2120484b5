"""Benchmark: sampled trajectories on CVODES against the closed form and DOP853, in one process.

Runs (15 s each, Fig. 5b): the closed-form quintic on CVODES; its own 200 Hz samples on CVODES (the same
motion: isolates the cost of samples); the Fig. 5b line plan's own closed form (``PlanTrajectory``: what
its motion costs without samples); the Fig. 5b line plan's 200 Hz samples at full precision and as
plan.csv stores them (``report.write_csv``: shortest round-trip text, so the same doubles; with the 10
significant digits written before, the rounding was noise in the samples' jerk that CVODES paid in
steps: 14.7x), on CVODES and on DOP853 (the cross-check: the issue's 8.1 s). Wall and CPU ratios (the
machine is shared). Each CVODES run is timed
warm (the median of 3, after a first run that builds the integrators); DOP853 once.
Agreement: max |q - q_ref| [rad] and |u_s^dyn - ref| over the samples.
Writes results/bench/sampled.json.
Usage: python scripts/bench_sampled.py
"""

import dataclasses
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from swingfree.plan.registry import plan_problem
from swingfree.problem import load_problem
from swingfree.report import write_csv, write_json
from swingfree.simulate import simulate
from swingfree.study import plan_table
from swingfree.trajectories import PLAN_COLUMNS, SampledTrajectory

ROOT = Path(__file__).resolve().parents[1]


def timed(fn, repeat: int) -> tuple:
    """(result, median wall [s], median CPU [s]) of ``repeat`` calls after a first, untimed one."""
    result = fn()
    walls, cpus = [], []
    for _ in range(repeat):
        c, t = time.process_time(), time.perf_counter()
        result = fn()
        walls.append(time.perf_counter() - t)
        cpus.append(time.process_time() - c)
    return result, statistics.median(walls), statistics.median(cpus)


def main() -> None:
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    t_end = 15.0
    plan = plan_problem(problem, mode="line")
    table = plan_table(plan.trajectory(), plan.t0, plan.t0 + plan.t_f)
    data = np.column_stack([table[c] for c in PLAN_COLUMNS])
    plan_exact = SampledTrajectory(data[:, 0], data[:, 1:4], data[:, 4:7], data[:, 7:10])
    with tempfile.TemporaryDirectory() as tmp:
        write_csv(Path(tmp) / "plan.csv", table)
        plan_csv = SampledTrajectory.from_csv(Path(tmp) / "plan.csv")
    ts = np.arange(0.0, problem.trajectory.t_motion + 1e-9, 0.005)
    quintic_samples = SampledTrajectory(ts, *problem.trajectory.evaluate(ts))

    def run(trajectory, settings=problem.simulation):
        return simulate(problem.model, trajectory, t_end, initial_swing=problem.initial_swing, settings=settings)

    closed, t_closed, c_closed = timed(lambda: run(problem.trajectory), 3)
    qs, t_qs, c_qs = timed(lambda: run(quintic_samples), 3)
    own, t_own, c_own = timed(lambda: run(plan.trajectory()), 3)
    exact, t_exact, c_exact = timed(lambda: run(plan_exact), 3)
    sampled, t_sampled, c_sampled = timed(lambda: run(plan_csv), 3)
    dop_settings = dataclasses.replace(problem.simulation, method="DOP853")
    c, t = time.process_time(), time.perf_counter()
    dop = run(plan_csv, dop_settings)
    t_dop, c_dop = time.perf_counter() - t, time.process_time() - c

    def diff(a, b) -> dict:
        return {"max_q_rad": float(np.abs(a.q - b.q).max()), "max_us_dyn": float(np.abs(a.us_dyn - b.us_dyn).max())}

    out = {
        "machine": {"cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0],
                    "max_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024},
        "closed_form_quintic_cvodes": {"wall_s": t_closed, "cpu_s": c_closed, **closed.stats},
        "quintic_200hz_samples_cvodes": {"wall_s": t_qs, "cpu_s": c_qs, **qs.stats,
                                         "ratio_to_closed_form": t_qs / t_closed, "cpu_ratio": c_qs / c_closed,
                                         "vs_closed_form": diff(qs, closed)},
        "plan_closed_form_cvodes": {"wall_s": t_own, "cpu_s": c_own, **own.stats,
                                    "ratio_to_closed_form": t_own / t_closed, "cpu_ratio": c_own / c_closed},
        "plan_full_precision_cvodes": {"wall_s": t_exact, "cpu_s": c_exact, **exact.stats,
                                       "ratio_to_closed_form": t_exact / t_closed, "cpu_ratio": c_exact / c_closed,
                                       "vs_plan_csv": diff(exact, sampled)},
        "plan_csv_cvodes": {"wall_s": t_sampled, "cpu_s": c_sampled, **sampled.stats,
                            "ratio_to_closed_form": t_sampled / t_closed, "cpu_ratio": c_sampled / c_closed,
                            "target_ratio": 3.0},
        "plan_csv_dop853": {"wall_s": t_dop, "cpu_s": c_dop, **dop.stats,
                            "cvodes_speedup": t_dop / t_sampled, "cvodes_vs_dop853": diff(sampled, dop)},
    }
    write_json(ROOT / "results" / "bench" / "sampled.json", out)
    for k, v in out.items():
        print(k, {a: (round(b, 5) if isinstance(b, float) else b) for a, b in v.items()})


if __name__ == "__main__":
    main()
