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


def _plain_dop853(problem):
    """The baseline of issue #12: a plain compiled DOP853 integration of the same model.

    scipy's ``solve_ivp`` (DOP853, the problem's rtol and atol) on the same right-hand
    side as a compiled CasADi Function of (t, x, mode), called the plain way (numpy in,
    DM out), both supports loaded (Fig. 5b has no contact change), the state at the same
    output samples (``t_eval``); no events, no outputs.
    """
    import casadi as ca
    import numpy as np
    import scipy.integrate

    from .simulate import initial_state

    model, trajectory = problem.model, problem.trajectory
    t, xp, mode = ca.SX.sym("t"), ca.SX.sym("xp", 6), ca.SX.sym("mode", 2)
    rhs = ca.Function("rhs", [t, xp, mode], [model.passive_rhs(xp, *trajectory.symbolic(t), mode)])
    x0 = initial_state(model, trajectory.evaluate([0.0])[0][0], problem.initial_swing)
    ts = np.arange(int(round(problem.t_end * problem.simulation.output_rate)) + 1) / problem.simulation.output_rate
    loaded = np.ones(2)
    return scipy.integrate.solve_ivp(lambda tt, xx: np.asarray(rhs(tt, xx, loaded)).ravel(), (0.0, problem.t_end), x0,
                                     method="DOP853", rtol=problem.simulation.rtol, atol=problem.simulation.atol,
                                     t_eval=ts)


def bench_simulate(problem_path, repeat: int = 7) -> dict:
    """Wall times of ``simulate(problem)``, of the DOP853 engine and of the plain DOP853 baseline, interleaved.

    Model and compiled functions are built before timing (first call discarded); each
    repeat runs the three one after the other, so load on the machine hits all alike.
    """
    import dataclasses

    problem = load_problem(problem_path)
    dop = dataclasses.replace(problem.simulation, method="DOP853")
    runs = {"cvodes": lambda: simulate(problem), "dop853_engine": lambda: simulate(problem, settings=dop),
            "plain_dop853": lambda: _plain_dop853(problem)}
    first = {name: fn() for name, fn in runs.items()}  # warm-up: builds and caches the compiled functions
    times = {name: [] for name in runs}
    for _ in range(repeat):
        for name, fn in runs.items():
            times[name] += timed(fn, 1)
    med = {name: statistics.median(v) for name, v in times.items()}
    return {
        "problem": problem.name, "simulated_time_s": problem.t_end, "repeat": repeat,
        "median_wall_s": med["cvodes"], "min_wall_s": min(times["cvodes"]),
        "real_time_factor": problem.t_end / med["cvodes"],
        "rhs_evaluations": first["cvodes"].stats["rhs_evaluations"], "method": problem.simulation.method,
        "rtol": problem.simulation.rtol, "atol": problem.simulation.atol,
        "cvodes_atol": problem.simulation.atol * problem.simulation.cvodes_atol_factor,
        "dop853_engine_median_s": med["dop853_engine"],
        "dop853_engine_rhs_evaluations": first["dop853_engine"].stats["rhs_evaluations"],
        "plain_dop853_median_s": med["plain_dop853"], "plain_dop853_rhs_evaluations": int(first["plain_dop853"].nfev),
        "speedup_vs_plain_dop853": med["plain_dop853"] / med["cvodes"],
        "speedup_vs_dop853_engine": med["dop853_engine"] / med["cvodes"],
        "times_s": times, "plain_dop853_is": _plain_dop853.__doc__.split("\n\n")[1].replace("\n", " ").strip(),
        **machine(),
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


def bench_sweeps(problem_path, workers: int = 2, out_dir=None, largest_first: bool = True) -> dict:
    """Wall and CPU time of the problem's load chart on ``workers`` dask worker processes and serially.

    Runs, one after the other: the chart on ``workers`` workers (its cells in task order, as ``build_chart``
    runs them), with ``largest_first`` the same cells largest expected cost first (``build_chart``'s option),
    and serially in this process. The machine's load average is recorded around each run, since the machine may be
    shared. Per-cell wall and CPU times are those the cells measured themselves; ``idle_s_per_worker`` is the
    run's wall time less the cells' wall times on that worker (its start-up and the idle tail). With
    ``out_dir``, the chart of the parallel run is written there.
    """
    from .chart import build_chart, write_chart
    from .sweep import SweepSettings

    runs, charts = {}, {}
    labels = ["task_order", *(["largest_first"] if largest_first else []), "serial"]
    for label in labels:
        n = 1 if label == "serial" else workers
        load0, cpu0 = os.getloadavg(), time.process_time()
        settings = SweepSettings(workers=n, progress=False)
        chart = build_chart(problem_path, settings, largest_first=label == "largest_first")
        charts[label] = chart
        rows = chart["rows"]
        walls: dict = {}
        for r in rows:
            walls[str(r["worker_pid"])] = walls.get(str(r["worker_pid"]), 0.0) + r["cell_wall_s"]
        runs[label] = {"workers": n, "wall_s": chart["wall_s"], "cpu_s_this_process": time.process_time() - cpu0,
                       "load_average_before": load0, "load_average_after": os.getloadavg(),
                       "cell_wall_s": {f"{r['radius_m']:g} m, {r['height_m']:g} m": r["cell_wall_s"] for r in rows},
                       "cell_cpu_s": {f"{r['radius_m']:g} m, {r['height_m']:g} m": r["cell_cpu_s"] for r in rows},
                       "cell_worker": {f"{r['radius_m']:g} m, {r['height_m']:g} m": r["worker_pid"] for r in rows},
                       "sum_of_cell_wall_s": sum(r["cell_wall_s"] for r in rows),
                       "sum_of_cell_cpu_s": sum(r["cell_cpu_s"] for r in rows),
                       "cpu_s_per_worker": _per_worker(rows),
                       "idle_s_per_worker": {pid: chart["wall_s"] - w for pid, w in walls.items()}}
        print(label, {k: v for k, v in runs[label].items() if not k.startswith("cell_")}, flush=True)
    keys = ("rated_static_kg", "rated_quintic_kg", "rated_planned_kg", "tipping_kg", "hydraulic_kg", "note")
    same = all(a.get(k) == b.get(k) for label in labels[:-1]
               for a, b in zip(charts[label]["rows"], charts["serial"]["rows"]) for k in keys)
    if out_dir is not None:
        write_chart(charts["task_order"], out_dir)
    rows, serial = charts["serial"]["rows"], runs["serial"]
    speed = {label: {"speedup": serial["wall_s"] / runs[label]["wall_s"],
                     "cpu_bound_speedup": serial["sum_of_cell_cpu_s"] / max(runs[label]["cpu_s_per_worker"].values()),
                     "cpu_inflation": runs[label]["sum_of_cell_cpu_s"] / serial["sum_of_cell_cpu_s"]}
             for label in labels[:-1]}
    return {
        "problem": charts["serial"]["problem"].name, "cells": len(rows),
        "rated_cells": sum(1 for r in rows if r["rated_static_kg"] is not None),
        "plans": sum(r["plans"] for r in rows), "simulations": sum(r["runs"] for r in rows),
        "serial_wall_s": serial["wall_s"], "parallel_wall_s": runs["task_order"]["wall_s"], "workers": workers,
        "speedup": speed["task_order"]["speedup"], "target_speedup": 1.8, "by_schedule": speed,
        "same_ratings_serial_and_parallel": same,
        "median_cell_wall_s_serial": statistics.median(serial["cell_wall_s"].values()),
        "median_cell_wall_s_parallel": statistics.median(runs["task_order"]["cell_wall_s"].values()),
        "sum_of_cell_cpu_s_serial": serial["sum_of_cell_cpu_s"],
        "sum_of_cell_cpu_s_parallel": runs["task_order"]["sum_of_cell_cpu_s"],
        "cpu_bound_speedup": speed["task_order"]["cpu_bound_speedup"],
        "runs": runs, "kg_tol": _kg_tol(), "note": (
            "the machine may be shared: compare the load averages and wall with CPU times; cpu_bound_speedup is "
            "the serial cells' CPU time over the busiest worker's (what 2 free cores would give, before the "
            "cluster's start-up); cpu_inflation: the parallel cells' CPU time over the serial ones' (the same "
            "work); idle_s_per_worker: the run's wall time less that worker's cells' (start-up and idle tail)"),
        **machine(),
    }


def _per_worker(rows) -> dict:
    """CPU seconds of the cells each worker process ran."""
    out: dict = {}
    for r in rows:
        out[str(r["worker_pid"])] = out.get(str(r["worker_pid"]), 0.0) + r["cell_cpu_s"]
    return out


def _kg_tol() -> float:
    from .chart import KG_TOL

    return KG_TOL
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
        walls, phases, iters, runs, renewed, limiter = [], [], [], [], [], []
        for seed in range(repeat):
            run = run_closed_loop(problem, make_controller(problem), seed=seed)
            walls.append(run.update_s * 1e3)
            hist = run.controller.history
            phases += [h["times"] for h in hist if h.get("times")]
            renewed += [bool(h["relinearised"]) for h in hist if h.get("times")]
            iters += [h["iterations"] for h in hist if h.get("iterations") is not None]
            limiter += [h["limiter_ms"] for h in hist if "limiter_ms" in h]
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
            **({"limiter_ms_median": float(np.median(limiter)), "limiter_ms_p95": float(np.percentile(limiter, 95)),
                "limiter_ms_max": float(np.max(limiter))} if limiter else {}),
            "runs": runs,
        }
    return out
