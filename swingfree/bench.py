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


def bench_identify(seeds: int = 20, r2: float = 0.97) -> dict:
    """Spread of k and b recovered from simulated free decays with noise giving R^2 ~ r2."""
    from . import identify as ident

    truth = {"k": 4.61e6, "b": 45098.0}
    geo = {"mass": 22890.0, "inertia": 154320.0, "la": 2.5, "lb": 0.5, "x_m": 1.0, "y_m": 0.8}
    clean = ident.simulate_decay(truth["k"], truth["b"], **geo)
    sigma = ident.noise_for_r2(*clean, geo["x_m"], geo["y_m"], r2)
    ks, bs, r2s = [], [], []
    t = time.perf_counter()
    for seed in range(seeds):
        ts, ax, ay = ident.simulate_decay(truth["k"], truth["b"], **geo, noise=sigma, seed=seed)
        res = ident.identify(ts, ax, ay, **geo)
        ks.append(res.k)
        bs.append(res.b)
        r2s.append(res.fit.r2)
    wall = (time.perf_counter() - t) / seeds
    return {
        "truth": truth, "geometry": geo, "noise_sigma": sigma, "seeds": seeds,
        "k_mean": statistics.mean(ks), "k_std": statistics.stdev(ks),
        "k_max_rel_error": max(abs(k / truth["k"] - 1) for k in ks),
        "b_mean": statistics.mean(bs), "b_std": statistics.stdev(bs),
        "b_max_rel_error": max(abs(b / truth["b"] - 1) for b in bs),
        "r2_mean": statistics.mean(r2s), "wall_per_identification_s": wall, **machine(),
    }


_LOAD_SCRIPT = """
import json, sys, time
t0 = time.perf_counter()
from swingfree import load_problem
from swingfree.plan import Planner, PlannerSettings
problem = load_problem(sys.argv[1])
t1 = time.perf_counter()
planner = Planner(problem.model, PlannerSettings())
t2 = time.perf_counter()
print(json.dumps({"imports_and_model_s": t1 - t0, "planner_s": t2 - t1,
                  "compiled_now": planner.library["compiled_now"]}))
"""


def _fresh_process(problem_path, cache: str) -> dict:
    """Build a planner in a new Python process with the derivative cache ``cache``; its timings."""
    import json
    import subprocess
    import sys

    env = {**os.environ, "SWINGFREE_CACHE": cache}
    t = time.perf_counter()
    run = subprocess.run([sys.executable, "-c", _LOAD_SCRIPT, str(problem_path)], capture_output=True,
                         text=True, env=env, check=True)
    out = json.loads(run.stdout.strip().splitlines()[-1])
    out["process_wall_s"] = time.perf_counter() - t
    return out


def bench_ocp(problem_path, repeat: int = 5) -> dict:
    """Planner timings on a scenario in line mode at N = 60: compile, load, cold solve, warm re-plan.

    ``first_process`` builds with an empty derivative cache (it compiles), ``second_process``
    loads what the first compiled. The re-plan starts from the re-simulated state at
    t = 4 s with the payload pushed by 2 deg. Solve times are IPOPT's; plan times add the
    initial guess, the result and the re-simulation that verifies it.
    """
    import math
    import tempfile

    import numpy as np

    from .plan import Planner, PlannerSettings, PlanRequest, SolverOptions

    with tempfile.TemporaryDirectory() as cache:
        first = _fresh_process(problem_path, cache)
        second = _fresh_process(problem_path, cache)
    problem = load_problem(problem_path)
    planner = Planner(problem.model, PlannerSettings())
    request = PlanRequest.from_problem(problem, mode="line")
    cold, cold_wall, plan = [], [], None
    for _ in range(repeat):
        t = time.perf_counter()
        plan = planner.plan(request, model=problem.model)
        cold_wall.append(time.perf_counter() - t)
        cold.append(plan.solver.solve_time)
    sim = plan.resim
    k = int(np.searchsorted(sim.ts, 4.0))
    xp = np.r_[sim.q[k, [0, 4, 5]], sim.qd[k, [0, 4, 5]]]
    xp[1] += math.radians(2.0)
    state = planner.state_from_joints(sim.q[k, 1:4], sim.qd[k, 1:4], sim.qdd[k, 1:4], xp)
    interpreted_planner = Planner(problem.model, PlannerSettings(solver=SolverOptions(compiled=False)))
    interpreted = interpreted_planner.plan(request, model=problem.model)
    warm, warm_wall = [], []
    for _ in range(repeat):
        t = time.perf_counter()
        re = planner.replan(plan, state, 4.0)
        warm_wall.append(time.perf_counter() - t)
        warm.append(re.solver.solve_time)
    return {
        "problem": problem.name, "mode": "line", "N": planner.settings.transcription.N,
        "degree": planner.settings.transcription.degree, "solver": planner.settings.solver.solver,
        "linear_solver": planner.settings.solver.linear_solver, "derivatives": plan.solver.derivatives,
        "first_process": first, "second_process": second,
        "cold_solve_median_s": statistics.median(cold), "cold_solve_min_s": min(cold),
        "cold_plan_median_s": statistics.median(cold_wall), "cold_iterations": plan.solver.iterations,
        "cold_status": plan.status.value, "cold_min_us_dyn": plan.resim_summary.min_us_dyn,
        "cold_solve_interpreted_s": interpreted.solver.solve_time,
        "cold_iterations_interpreted": interpreted.solver.iterations,
        "warm_replan_median_s": statistics.median(warm), "warm_replan_min_s": min(warm),
        "warm_plan_median_s": statistics.median(warm_wall), "warm_iterations": re.solver.iterations,
        "warm_status": re.status.value, "warm_residual_swing_deg": re.resim_summary.residual_swing_deg,
        "repeat": repeat, **machine(),
    }


def bench_control(problem_paths, repeat: int = 3) -> dict:
    """Wall time of every control update in closed loops of the given problems on their [plant].

    One warm-up run per problem builds and caches what is compiled (not counted);
    then ``repeat`` runs with different noise seeds. Times are of ``Controller.update``
    (estimation, MPC linearisation, condensing and QP, guard), split by phase.
    """
    import numpy as np

    from .closedloop import make_controller, run_closed_loop, run_summary

    out = {"repeat": repeat, "problems": {}, **machine()}
    for path in problem_paths:
        problem = load_problem(path)
        run_closed_loop(problem, make_controller(problem), seed=99)  # warm-up
        walls, phases, iters, runs, renewed = [], [], [], [], []
        for seed in range(repeat):
            run = run_closed_loop(problem, make_controller(problem), seed=seed)
            walls.append(run.update_s * 1e3)
            hist = run.controller.history
            phases += [h["times"] for h in hist if h.get("times")]
            renewed += [bool(h["relinearised"]) for h in hist if h.get("times")]
            iters += [h["iterations"] for h in hist if h.get("iterations") is not None]
            s = run_summary(run)
            runs.append({k: s[k] for k in ("update_ms_median", "update_ms_max", "residual_swing_deg", "min_us_dyn",
                                           "liftoff_time")})
        ms = np.concatenate(walls)
        ph = np.array(phases) * 1e3
        new = np.array(renewed)
        out["problems"][problem.name] = {
            "updates": int(ms.size), "update_ms_median": float(np.median(ms)),
            "update_ms_p95": float(np.percentile(ms, 95)), "update_ms_max": float(np.max(ms)),
            "linearise_ms_median_when_done": float(np.median(ph[new, 0])) if new.any() else 0.0,
            "linearise_ms_max": float(np.max(ph[:, 0])), "linearisations_per_run": float(new.sum() / repeat),
            "mpc_ms_median_without_linearisation": float(np.median(ph[~new].sum(axis=1))) if (~new).any() else 0.0,
            "condense_ms_median": float(np.median(ph[:, 1])), "qp_ms_median": float(np.median(ph[:, 2])),
            "qp_ms_max": float(np.max(ph[:, 2])), "qp_iterations_median": float(np.median(iters)),
            "runs": runs,
        }
    return out
