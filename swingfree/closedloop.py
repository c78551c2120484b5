"""The closed-loop harness: the controller against the full unilateral model of the true machine.

The plant is ``simulate`` on the machine of the problem's ``[plant]`` section (the
controller is told only ``[payload]`` and ``[supports]``), simulated period by
period from its current passive state (``x0``, ``t0``) with the command of that
period as the trajectory. A measurement is the plant's passive state at
``t_k - delay`` (interpolated in the simulator's 200 Hz samples, exact on their
grid), with white noise on the sling angle; the update's wall time is measured,
and the command it returns is executed one period later. The ``[disturbance]``
adds its rate to theta5_d at its time (the period is split there). After the
motion and the controller's three-period landing the end pose is held to the
end of the run. A run on which the machine overturns ends there.

``executed.csv`` holds the commanded actuated motion at 200 Hz (the columns of
``plan.csv``): re-simulating it on the plant (``resimulate``) gives the summary again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import metrics, plots, report
from .control import Command, Controller, ControllerSettings, Measurement
from .model import Excavator
from .plan.ocp import planner_for
from .plan.request import PlanRequest
from .plan.settings import PlannerSettings
from .simulate import SimulationResult, initial_state, simulate
from .trajectories import PLAN_COLUMNS, SampledTrajectory

SUMMARY_KEYS = ("min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time", "update_ms_median",
                "update_ms_max", "updates", "estimates")
EXECUTED_RATE = 200.0  #: samples per second of executed.csv [Hz]
#: relative errors a robust plan is made for when the problem's [plan] names none
ROBUST_SLING = (-0.15, 0.15)


def plant_model(problem) -> Excavator:
    """The true machine: the problem's model with the [plant] values."""
    spec = problem.closed_loop
    changes = spec.plant.overrides() if spec is not None and spec.plant is not None else {}
    return Excavator.from_params(problem.model.params.replace(**changes)) if changes else problem.model


def _sensors(problem):
    from .plant import Sensors

    spec = problem.closed_loop
    return spec.sensors if spec is not None else Sensors()


def _disturbance(problem):
    spec = problem.closed_loop
    return spec.disturbance if spec is not None else None


def advance(plant: Excavator, trajectory, t0: float, t1: float, x0, disturbance, settings) -> tuple:
    """Simulate the plant from ``t0`` to ``t1`` [s]; the disturbance's jump is applied when its time falls in
    (t0, t1] (or at t0 = 0). Returns (results, passive state at t1)."""
    out, x, t = [], np.asarray(x0, float).copy(), t0
    cuts = [disturbance.time] if disturbance is not None and t0 < disturbance.time < t1 else []
    for t_stop in [*cuts, t1]:
        r = simulate(plant, trajectory, t_stop, x0=x, t0=t, settings=settings)
        out.append(r)
        x = np.r_[r.q[-1, [0, 4, 5]], r.qd[-1, [0, 4, 5]]]
        if disturbance is not None and abs(t_stop - disturbance.time) < 1e-12:
            x[4] += disturbance.swing_rate
        t = t_stop
    return out, x


def concatenate(results: list, t_motion: float) -> SimulationResult:
    """One result from consecutive pieces (a sample shared by two pieces is kept once)."""
    keep = [np.r_[True, r.ts[1:] > r.ts[0]] if i == 0 else r.ts > results[i - 1].ts[-1] + 1e-12
            for i, r in enumerate(results)]
    cat = {name: np.concatenate([getattr(r, name)[k] for r, k in zip(results, keep)])
           for name in ("ts", "q", "qd", "qdd", "us_dyn", "us_static", "normal_forces", "dy", "tau", "swing", "h",
                        "h_cmd")}
    events = sorted([e for r in results for e in r.events], key=lambda e: e.t)
    extra = {n: np.concatenate([r.extra[n][k] for r, k in zip(results, keep)]) for n in results[0].extra}
    return SimulationResult(**cat, t_motion=float(t_motion), events=events, extra=extra)


def simulate_on_plant(problem, trajectory, t_end: float, plant: Excavator | None = None) -> SimulationResult:
    """A trajectory on the true machine from its rest state at the start with the initial swing, disturbed."""
    plant = plant or plant_model(problem)
    qa0 = trajectory.evaluate([0.0])[0][0]
    x0 = initial_state(plant, qa0, problem.initial_swing, problem.initial_swing_rate)
    results, _ = advance(plant, trajectory, 0.0, t_end, x0, _disturbance(problem), problem.simulation)
    return concatenate(results, trajectory.t_motion)


@dataclass
class ClosedLoopRun:
    """One closed-loop lift."""

    result: SimulationResult    #: the plant's motion (t_motion: the plan's end t_f)
    controller: Controller      #: the controller, with its history of estimates
    commands: list              #: every executed ``Command``
    update_s: np.ndarray        #: wall time of each update [s]
    plant: Excavator            #: the true machine


def _measure(results: list, t: float, x_start, qa_start, rng, noise: float) -> tuple:
    """The plant's passive state and actuated joints at time t (from the simulated pieces), with noise on the
    sling angle."""
    xp, qa = np.asarray(x_start, float).copy(), np.asarray(qa_start, float).copy()
    for r in reversed(results):
        if r.ts[0] <= t + 1e-12:
            cols = [r.q[:, 0], r.q[:, 4], r.q[:, 5], r.qd[:, 0], r.qd[:, 4], r.qd[:, 5]]
            xp = np.array([np.interp(t, r.ts, c) for c in cols])
            qa = np.array([np.interp(t, r.ts, r.q[:, i]) for i in (1, 2, 3)])
            break
    if noise > 0:
        xp[1] += rng.normal(0.0, noise)
    return xp, qa


def make_controller(problem, settings: ControllerSettings | None = None) -> Controller:
    """The controller of a problem: nominal model, its request, the [sensors] rate and noise."""
    sensors = _sensors(problem)
    base = settings or ControllerSettings()
    est = replace(base.estimator, swing_noise=max(sensors.swing_noise, 1e-4))
    return Controller(problem.model, PlanRequest.from_problem(problem),
                      replace(base, period=sensors.period, estimator=est))


def run_closed_loop(problem, controller: Controller | None = None, seed: int = 0) -> ClosedLoopRun:
    """The closed loop of ``problem`` on its [plant] (see the module docstring)."""
    import time

    plant = plant_model(problem)
    ctl = controller or make_controller(problem)
    sensors, dist = _sensors(problem), _disturbance(problem)
    rng = np.random.default_rng(seed)
    h, K = ctl.period, ctl.reference.K
    qa0 = ctl.first_command.sample([0.0])[0][0]
    x = initial_state(plant, qa0, problem.initial_swing, problem.initial_swing_rate)
    x_start, results, walls, commands = x.copy(), [], [], [ctl.first_command]
    for k in range(K + 3):
        t_m = max(k * h - sensors.delay, 0.0)
        y, qa = _measure(results, t_m, x_start, qa0, rng, sensors.swing_noise)
        t = time.perf_counter()
        nxt = ctl.update(Measurement(t_m, y, qa))
        walls.append(time.perf_counter() - t)
        cmd = commands[k]
        pieces, x = advance(plant, cmd, cmd.t0, cmd.t1, x, dist, problem.simulation)
        results += pieces
        commands.append(nxt)
        if any(e.kind == "overturned" for r in pieces for e in r.events):  # the run ends with the machine
            return ClosedLoopRun(concatenate(results, K * h), ctl, commands[:-1], np.array(walls), plant)
    last = commands[-1]
    t_end = max(problem.t_end, last.t0 + 1e-3)
    hold = Command(last.t0, t_end, last.task, np.zeros(3), last.ik_rates)
    pieces, _ = advance(plant, hold, hold.t0, t_end, x, dist, problem.simulation)
    results += pieces
    commands[-1] = hold
    return ClosedLoopRun(concatenate(results, K * h), ctl, commands, np.array(walls), plant)


def summarize_run(result: SimulationResult, t_f: float) -> dict:
    """The metrics of the summary that depend on the motion only (residual swing after ``t_f``)."""
    s = metrics.summarize(replace(result, t_motion=t_f))
    return {k: s[k] for k in ("min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time")}


def _row(name: str, result: SimulationResult, t_f: float, note: str = "") -> dict:
    """A row of the comparison table: the motion metrics, and whether the machine overturned."""
    status = "overturned" if any(e.kind == "overturned" for e in result.events) else "ok"
    return {"planner": name, "status": status, **summarize_run(result, t_f), "note": note}


def run_summary(run: ClosedLoopRun) -> dict:
    """summary.json: exactly ``SUMMARY_KEYS``."""
    theta = run.controller.theta
    ms = run.update_s * 1e3
    return {**summarize_run(run.result, run.result.t_motion), "update_ms_median": float(np.median(ms)),
            "update_ms_max": float(np.max(ms)), "updates": int(ms.size),
            "estimates": {"sling_length": float(theta[1]), "mass": float(theta[0])}}


def executed_columns(commands: list, rate: float = EXECUTED_RATE) -> dict:
    """The commanded actuated motion sampled at ``rate`` [Hz] over every command (PLAN_COLUMNS)."""
    t1 = commands[-1].t1
    ts = np.arange(int(math.floor(t1 * rate + 1e-9)) + 1) / rate
    idx = np.minimum(np.searchsorted([c.t1 for c in commands], ts - 1e-12), len(commands) - 1)
    q, qd, qdd = (np.empty((ts.size, 3)) for _ in range(3))
    for i in np.unique(idx):
        sel = idx == i
        q[sel], qd[sel], qdd[sel] = commands[i].sample(ts[sel])
    return dict(zip(PLAN_COLUMNS, np.column_stack([ts, q, qd, qdd]).T))


def resimulate(problem, path, t_f: float) -> dict:
    """Re-simulate an executed.csv on the problem's plant: the motion metrics of the summary."""
    traj = SampledTrajectory.from_csv(path)
    return summarize_run(simulate_on_plant(problem, traj, max(problem.t_end, traj.t_motion)), t_f)


def _open_loop_rows(problem, run: ClosedLoopRun, robust_plan: bool = True) -> tuple:
    """Quintic, the controller's nominal plan and a robust plan, each on the plant (label -> result, rows)."""
    ctl = run.controller
    t_end = problem.t_end
    trajectories = {"quintic": problem.trajectory, "open_loop_plan": ctl.plan.trajectory()}
    sling = problem.plan.robust_sling or ROBUST_SLING
    mass = problem.plan.robust_mass
    rows, runs = [], {}
    for name, traj in trajectories.items():
        r = simulate_on_plant(problem, traj, t_end, run.plant)
        runs[name] = r
        rows.append(_row(name, r, ctl.reference.K * ctl.period))
    note = f"robust to sling {list(sling)}" + (f", mass {list(mass)}" if mass else "")
    if not robust_plan:
        rows.append({"planner": "robust_plan", "status": "skipped", "note": note})
        return runs, rows
    robust_settings = PlannerSettings(transcription=ctl.plan_settings.transcription, robust_sling=sling,
                                      robust_mass=mass)
    robust = planner_for(problem.model, robust_settings).plan(ctl.request, model=problem.model)
    if robust.success:
        r = simulate_on_plant(problem, robust.trajectory(), t_end, run.plant)
        runs["robust_plan"] = r
        rows.append(_row("robust_plan", r, ctl.reference.K * ctl.period, note))
    else:
        rows.append({"planner": "robust_plan", "status": "failed", "note": f"{note}: {robust.message}"})
    return runs, rows


def closed_loop_study(problem, out_dir, controller: Controller | None = None, seed: int = 0,
                      robust_plan: bool = True) -> dict:
    """Run the closed loop and its open-loop peers on the plant; write every output into ``out_dir``.

    Files (written only after everything was computed): summary.json, executed.csv, table.csv, table.md,
    estimates.csv and closed_loop.png.
    """
    from pathlib import Path

    run = run_closed_loop(problem, controller, seed)
    summary = run_summary(run)
    runs, rows = _open_loop_rows(problem, run, robust_plan)
    ceiling = run.controller.mpc.ceiling
    warn = f"; the estimated ceiling {ceiling:.4f} is below u_min" if ceiling < run.controller.reference.u_min else ""
    rows.append({**_row("closed_loop", run.result, run.result.t_motion,
                        f"estimates: L = {summary['estimates']['sling_length']:.4f} m, "
                        f"m5 = {summary['estimates']['mass']:.1f} kg{warn}"),
                 **{k: summary[k] for k in ("update_ms_median", "update_ms_max")}})
    runs["closed_loop"] = run.result
    hist = run.controller.history
    est = {"t": np.array([hh["t"] for hh in hist]), "mass": np.array([hh["theta"][0] for hh in hist]),
           "sling_length": np.array([hh["theta"][1] for hh in hist]),
           "stiffness": np.array([hh["theta"][2] for hh in hist]), "damping": np.array([hh["theta"][3] for hh in hist]),
           "update_ms": run.update_s * 1e3}
    out = Path(out_dir)
    columns = ["planner", "status", "min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time",
               "update_ms_median", "update_ms_max", "note"]
    table = report.markdown_table(rows, [
        ("planner", "planner", ""), ("status", "status", ""), ("min_us_dyn", "min u_s^dyn", ".4f"),
        ("t_min_us_dyn", "at t [s]", ".2f"), ("residual_swing_deg", "residual swing [deg]", ".4f"),
        ("max_dy_A", "max dy_A [m]", ".4f"), ("liftoff_time", "lift-off [s]", ".2f"),
        ("update_ms_median", "update median [ms]", ".1f"), ("update_ms_max", "update max [ms]", ".1f"),
        ("note", "note", "")])
    truth = run.plant.params
    report.write_json(out / "summary.json", summary)
    report.write_csv(out / "executed.csv", executed_columns(run.commands))
    report.write_csv_rows(out / "table.csv", rows, columns)
    report.write_atomic(out / "table.md", f"### {problem.name} (closed loop on the [plant])\n\n{table}")
    report.write_csv(out / "estimates.csv", est)
    plots.closed_loop(runs, est, {"mass": truth.m5, "sling_length": truth.L6x}, run.result.t_motion,
                      out / "closed_loop.png", f"{problem.name}: on the true machine")
    return summary
