"""The closed-loop study: the controller's run and its open-loop peers on the same true machine, and its files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import plots, report
from .closedloop import (
    ClosedLoopRun,
    commanded_columns,
    executed_columns,
    run_closed_loop,
    run_summary,
    simulate_on_plant,
    summarize_run,
    true_plant,
)
from .control import Controller
from .errors import SimulationError
from .plan.ocp import planner_for
from .plan.registry import with_hydraulics
from .plan.settings import PlannerSettings
from .plant import PlantSpec
from .trajectories import SampledTrajectory

#: relative errors a robust plan is made for when the problem's [plan] names none
ROBUST_SLING = (-0.15, 0.15)
COLUMNS = ["planner", "status", "min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time",
           "update_ms_median", "update_ms_max", "note"]


def resimulate(problem, path, t_f: float) -> dict:
    """Re-simulate an executed.csv (the plant's actual joints) with ideal joints on the true machine: the
    motion metrics of the summary."""
    traj = SampledTrajectory.from_csv(path)
    return summarize_run(simulate_on_plant(problem, traj, max(problem.t_end, traj.t_motion),
                                           plant=ideal_twin(problem)), t_f)


def ideal_twin(problem):
    """The true machine with ideal joints (its sling and the disturbance's force as they are)."""
    spec = problem.closed_loop
    if problem.hydraulics is not None:  # the rigid model's ideal joints instead of the cylinders
        problem = dataclasses.replace(problem, hydraulics=None)
    if spec is None:
        return true_plant(problem)
    ideal = dataclasses.replace(spec.plant or PlantSpec(), actuator_time_constant=0.0, joint_speed_limit=None)
    return true_plant(dataclasses.replace(problem, closed_loop=dataclasses.replace(spec, plant=ideal)))


def _row(name: str, result, t_f: float, note: str = "", status: str | None = None) -> dict:
    """A row of the comparison table: the motion metrics, and whether the machine overturned."""
    if status is None:
        status = "overturned" if any(e.kind == "overturned" for e in result.events) else "ok"
    return {"planner": name, "status": status, **summarize_run(result, t_f), "note": note}


def _peer(problem, name: str, traj, t_f: float, note: str = "") -> tuple:
    try:
        r = simulate_on_plant(problem, traj, problem.t_end)
    except SimulationError as exc:
        return None, {"planner": name, "status": "plant_failed", "note": str(exc)}
    return r, _row(name, r, t_f, note)


def open_loop_rows(problem, run: ClosedLoopRun, robust_plan: bool = True) -> tuple:
    """Quintic, the controller's nominal plan and a robust plan, each on the plant (label -> result, rows)."""
    ctl = run.controller
    t_f = ctl.reference.K * ctl.period
    sling = problem.plan.robust_sling or ROBUST_SLING
    mass = problem.plan.robust_mass
    rows, runs = [], {}
    for name, traj in {"quintic": problem.trajectory, "open_loop_plan": ctl.plan.trajectory()}.items():
        r, row = _peer(problem, name, traj, t_f)
        runs[name] = r
        rows.append(row)
    note = f"robust to sling {list(sling)}" + (f", mass {list(mass)}" if mass else "")
    if not robust_plan:
        rows.append({"planner": "robust_plan", "status": "skipped", "note": note})
        return {k: v for k, v in runs.items() if v is not None}, rows
    robust_settings = with_hydraulics(PlannerSettings(transcription=ctl.plan_settings.transcription,
                                                      robust_sling=sling, robust_mass=mass), problem)
    robust = planner_for(problem.model, robust_settings).plan(ctl.request, model=problem.model)
    if robust.success:
        runs["robust_plan"], row = _peer(problem, "robust_plan", robust.trajectory(), t_f, note)
        rows.append(row)
    else:
        rows.append({"planner": "robust_plan", "status": "failed", "note": f"{note}: {robust.message}"})
    return {k: v for k, v in runs.items() if v is not None}, rows


def _estimates(run: ClosedLoopRun) -> dict:
    hist = run.controller.history
    n = len(hist)
    update_ms = np.full(n, np.nan)  # (an update that raised has no wall time)
    update_ms[:min(n, run.update_s.size)] = run.update_s[:n] * 1e3
    return {"t": np.array([hh["t"] for hh in hist]), "mass": np.array([hh["theta"][0] for hh in hist]),
            "sling_length": np.array([hh["theta"][1] for hh in hist]),
            "stiffness": np.array([hh["theta"][2] for hh in hist]),
            "damping": np.array([hh["theta"][3] for hh in hist]),
            "sensor_bias_deg": np.degrees([hh["bias"] for hh in hist]),
            "actuator_lag_s": np.array([hh["lag"] for hh in hist]),
            "limiter": np.array([{"ok": 0, "warn": 1, "stop": 2}[hh["limiter"]] for hh in hist]),
            "update_ms": update_ms}


def closed_loop_study(problem, out_dir, controller: Controller | None = None, seed: int | None = None,
                      robust_plan: bool = True) -> dict:
    """Run the closed loop and its open-loop peers on the plant; write every output into ``out_dir``.

    Files (written only after everything was computed, also when the run failed or overturned):
    summary.json, executed.csv (the plant's actual joints), commanded.csv (the set-points), table.csv,
    table.md, estimates.csv and closed_loop.png.
    """
    run = run_closed_loop(problem, controller, seed)
    summary = run_summary(run)
    runs, rows = open_loop_rows(problem, run, robust_plan)
    ctl = run.controller
    ceiling = ctl.history[-1]["ceiling"] if ctl.history else float("nan")  # the last update's (either controller)
    warn = f"; the estimated ceiling {ceiling:.4f} is below u_min" if ceiling < ctl.reference.u_min else ""
    est = summary["estimates"]
    from .control.generated_controller import GeneratedController

    label = "closed_loop_generated" if isinstance(ctl, GeneratedController) else "closed_loop"
    rows.append({**_row(label, run.result, ctl.reference.K * ctl.period,
                        f"estimates: L = {est['sling_length']:.4f} m, m5 = {est['mass']:.1f} kg, "
                        f"bias {est['sensor_bias_deg']:.3f} deg, lag {est['actuator_lag_s']:.3f} s{warn}"
                        + (f"; {run.message}" if run.message else ""), status=run.status),
                 **{k: summary[k] for k in ("update_ms_median", "update_ms_max")}})
    runs["closed_loop"] = run.result
    estimates = _estimates(run)
    out = Path(out_dir)
    table = report.markdown_table(rows, [
        ("planner", "planner", ""), ("status", "status", ""), ("min_us_dyn", "min u_s^dyn", ".4f"),
        ("t_min_us_dyn", "at t [s]", ".2f"), ("residual_swing_deg", "residual swing [deg]", ".4f"),
        ("max_dy_A", "max dy_A [m]", ".4f"), ("liftoff_time", "lift-off [s]", ".2f"),
        ("update_ms_median", "update median [ms]", ".1f"), ("update_ms_max", "update max [ms]", ".1f"),
        ("note", "note", "")])
    truth = run.plant.model.params
    report.write_json(out / "summary.json", summary)
    report.write_csv(out / "executed.csv", executed_columns(run.result))
    report.write_csv(out / "commanded.csv", commanded_columns(run.commands))
    report.write_csv_rows(out / "table.csv", rows, COLUMNS)
    report.write_atomic(out / "table.md", f"### {problem.name} (closed loop on the [plant])\n\n{table}")
    report.write_csv(out / "estimates.csv", estimates)
    plots.closed_loop(runs, estimates, {"mass": truth.m5, "sling_length": truth.L6x}, run.result.t_motion,
                      out / "closed_loop.png", f"{problem.name}: on the true machine ({run.status})")
    return summary
