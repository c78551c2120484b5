"""Benchmarks (not tests): wall times of the simulator and the planner on this machine."""

from __future__ import annotations

import os
import platform
import statistics
import time

from .problem import load_problem
from .simulate import simulate


def machine() -> dict:
    """What the numbers were measured on."""
    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}


def timed(fn, repeat: int) -> list[float]:
    """Wall times [s] of ``repeat`` calls of ``fn``."""
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return times


def bench_simulate(problem_path, repeat: int = 7) -> dict:
    """Median wall time of ``simulate(problem)`` (model build excluded, first call discarded)."""
    problem = load_problem(problem_path)
    result = simulate(problem)  # warm-up: builds and caches the compiled functions
    times = timed(lambda: simulate(problem), repeat)
    return {
        "problem": problem.name, "simulated_time_s": problem.t_end, "repeat": repeat,
        "median_wall_s": statistics.median(times), "min_wall_s": min(times),
        "real_time_factor": problem.t_end / statistics.median(times),
        "rhs_evaluations": result.stats["rhs_evaluations"], "method": problem.simulation.method,
        "rtol": problem.simulation.rtol, "atol": problem.simulation.atol, **machine(),
    }
