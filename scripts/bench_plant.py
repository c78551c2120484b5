"""Benchmark: wall time of advancing the extended plant period by period, as the closed loop does.

The 240 periods of 50 ms of the Fig. 5b motion (12 s): each period is a closed-loop ``Command`` (the quintic's
task state at its start, its jerk at mid-period). Timed: ``simulate`` per period (the harness before
``plantmodel``), the ideal ``PlantModel`` and the extended one (servo tau = 0.15 s with the speed limits
[0.6, 0.8, 1.0] rad/s, an elastic sling of 2e6 N/m, 300 N on the payload for 1.5 s at 4 s). The first period
of each plant (its compile) is timed apart. Writes results/bench/plant.json.
Usage: python scripts/bench_plant.py
"""

import time
from pathlib import Path

import numpy as np

from swingfree.control.controller import Command
from swingfree.plantmodel import ActuatorModel, PayloadForce, PlantModel
from swingfree.problem import load_problem
from swingfree.report import write_json
from swingfree.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.05


def commands(problem) -> list:
    tr, prof = problem.trajectory, problem.trajectory.profile
    out = []
    for k in range(int(round(prof.t_f / PERIOD))):
        t0 = k * PERIOD
        y, yd, ydd = (v[0] for v in prof.values(np.array([t0])))
        task = np.array([tr.x_h, y, tr.phi, 0.0, yd, 0.0, 0.0, ydd, 0.0])
        jerk = np.array([0.0, prof.jerk(np.array([t0 + PERIOD / 2]))[0], 0.0])
        out.append(Command(t0, t0 + PERIOD, task, jerk, problem.model.ik_rates))
    return out


def run(plant, cmds, x) -> tuple:
    t = time.perf_counter()
    _, x = plant.advance(cmds[0], cmds[0].t0, cmds[0].t1, x)
    first = time.perf_counter() - t
    t = time.perf_counter()
    for c in cmds[1:]:
        _, x = plant.advance(c, c.t0, c.t1, x)
    return first, time.perf_counter() - t, x


if __name__ == "__main__":
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    cmds = commands(problem)
    qa0 = problem.trajectory.evaluate([0.0])[0][0]
    plants = {"ideal": PlantModel(problem.model, settings=problem.simulation),
              "lag_elastic_force": PlantModel(problem.model, ActuatorModel(0.15, (0.6, 0.8, 1.0)), 2.0e6,
                                              (PayloadForce(4.0, 1.5, 300.0),), problem.simulation)}
    out = {"periods": len(cmds), "period_s": PERIOD}
    for name, plant in plants.items():
        first, rest, x = run(plant, cmds, plant.initial_state(qa0, problem.initial_swing))
        out[name] = {"first_period_s": first, "other_periods_s": rest, "theta5_end": float(x[1])}
    x = plants["ideal"].initial_state(qa0, problem.initial_swing)
    t = time.perf_counter()
    for c in cmds:
        r = simulate(problem.model, c, c.t1, x0=x, t0=c.t0, settings=problem.simulation)
        x = np.r_[r.q[-1, [0, 4, 5]], r.qd[-1, [0, 4, 5]]]
    out["simulate_per_period_s"] = time.perf_counter() - t
    out["ratio_extended_to_ideal"] = out["lag_elastic_force"]["other_periods_s"] / out["ideal"]["other_periods_s"]
    write_json(ROOT / "results" / "bench" / "plant.json", out)
    for name in plants:
        print(f"{name}: first period {out[name]['first_period_s']:.2f} s, "
              f"other {len(cmds) - 1} periods {out[name]['other_periods_s']:.3f} s")
    print(f"simulate per period (no shared integrator): {out['simulate_per_period_s']:.3f} s; "
          f"extended / ideal = {out['ratio_extended_to_ideal']:.2f}")
