"""Studies that combine planners, simulation and figures: what the scripts and the CLI run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import metrics, report
from .plan.registry import plan_problem, run_all
from .problem import load_problem
from .scene import motion_clearance
from .simulate import simulate
from .trajectories import PLAN_COLUMNS, to_table

PLAN_RATE = 200.0  #: samples per second of plan.csv [Hz]


def plan_table(trajectory, t0: float, t1: float, rate: float = PLAN_RATE) -> dict:
    """Columns of plan.csv (PLAN_COLUMNS): ``trajectory`` sampled at ``rate`` [Hz] from t0 to t1 [s]."""
    ts = t0 + np.linspace(0.0, t1 - t0, int(round((t1 - t0) * rate)) + 1)
    return dict(zip(PLAN_COLUMNS, to_table(trajectory, ts).T))


def clearance_of(problem, result) -> dict:
    """The smallest clearance of a run of the problem's machine from its scene (empty without a scene)."""
    if problem.scene is None:
        return {}
    return motion_clearance(problem.scene, problem.model.params, result.ts, result.q, problem.payload_radius)


def write_plan(out_dir, problem, plan, quintic=None, figures: bool = True) -> dict:
    """Write plan.csv, summary.json and (with ``figures``) the comparison figures against the quintic into
    ``out_dir``."""
    out = Path(out_dir)
    quintic = quintic or simulate(problem)
    quintic_summary = {**metrics.summarize(quintic).as_dict(), **clearance_of(problem, quintic),
                       **metrics.hydraulic_summary(quintic, problem.hydraulics)}
    summary = {"problem": problem.name, "source": report.source_from(out, problem.source), **plan.summary(),
               **metrics.hydraulic_summary(plan.resim, problem.hydraulics),
               "quintic": {k: v for k, v in quintic_summary.items() if k not in ("liftoff_intervals", "events")}}
    table = plan_table(plan.trajectory(), plan.t0, plan.t0 + plan.t_f)
    if problem.hydraulics is not None:  # the cylinder forces of the re-simulation, only with [hydraulics]
        table.update(metrics.cylinder_forces(plan.resim, problem.hydraulics, table["t"]))
    report.write_csv(out / "plan.csv", table)
    report.write_json(out / "summary.json", summary)
    if not figures:
        return summary
    from . import plots  # matplotlib only when figures are drawn

    label = f"OCP {plan.request.mode.value}" + (" free time" if plan.request.free_time else "")
    runs = {"quintic (paper)": quintic, label: plan.resim}
    plots.overlay(runs, out / "comparison.png", f"{problem.name}: quintic vs {label}")
    plots.joints(runs, out / "joints.png", f"{problem.name}: joint motions")
    plots.stability_vs_height(runs, out / "stability_vs_height.png", f"{problem.name}: u_s along the path")
    return summary


PAPER_SCENARIOS = ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7")


def plan_paper_scenarios(problems_dir, out_dir, modes=("paper", "line"), settings=None) -> list[dict]:
    """Plan each paper scenario in each mode; write results and return one table row per run."""
    rows = []
    for name in PAPER_SCENARIOS:
        problem = load_problem(Path(problems_dir) / f"{name}.toml")
        quintic = simulate(problem)
        qs = metrics.summarize(quintic)
        for mode in modes:
            plan = plan_problem(problem, mode=mode, settings=settings)
            row = {"scenario": name, "mode": mode, "status": plan.status.value,
                   "quintic_min_us": qs.min_us_dyn, "quintic_residual_deg": qs.residual_swing_deg,
                   "quintic_max_dy_A": qs.max_dy_A, "ceiling": plan.ceiling,
                   "solve_s": plan.solver.solve_time, "iterations": plan.solver.iterations}
            if plan.resim is not None:
                s = plan.resim_summary
                row.update({"plan_min_us": s.min_us_dyn, "predicted_min_us": plan.predicted.min_us_dyn,
                            "plan_residual_deg": s.residual_swing_deg, "plan_max_swing_deg": s.max_swing_deg,
                            "plan_max_dy_A": s.max_dy_A, "liftoff": bool(s.liftoff_intervals)})
                write_plan(Path(out_dir) / name / mode, problem, plan, quintic)
            rows.append(row)
    table = report.markdown_table(rows, [
        ("scenario", "scenario", ""), ("quintic_min_us", "quintic min u_s", ".4f"),
        ("quintic_residual_deg", "quintic residual swing [deg]", ".2f"), ("mode", "mode", ""),
        ("status", "status", ""), ("plan_min_us", "plan min u_s (re-sim)", ".4f"),
        ("predicted_min_us", "predicted", ".4f"), ("ceiling", "ceiling", ".4f"),
        ("plan_residual_deg", "plan residual swing [deg]", ".3f"), ("plan_max_dy_A", "plan max dy_A [m]", ".4f"),
        ("solve_s", "solve [s]", ".2f")])
    report.write_json(Path(out_dir) / "table.json", rows)
    report.write_atomic(Path(out_dir) / "table.md", table)
    return rows


# ---------------------------------------------------------------------- comparison of planners
COMPARE_KEYS = ("duration", "min_us_dyn", "t_min_us_dyn", "y_H_at_min_us_dyn", "rms_swing_deg", "residual_swing_deg",
                "max_swing_deg", "max_dy_A", "liftoff_time", "overturned")


def compare(problem, out_dir, ocp_settings=None, robustness: bool = True) -> list[dict]:
    """Run every planner on ``problem``, simulate each on the full model, write table and figures."""
    from .simulate import simulate as sim

    out = Path(out_dir)
    rows, runs = [], {}
    for outcome in run_all(problem, ocp_settings, progress=True):
        name, traj = outcome.planner, outcome.trajectory
        row = {"planner": name, "planning_wall_s": outcome.wall_time, "note": outcome.message}
        if outcome.success:
            t_end = max(problem.t_end, traj.t_motion + 3.0)
            r = sim(problem.model, traj, t_end, initial_swing=problem.initial_swing,
                    initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation, events=problem.events)
            s = metrics.summarize(r)
            row.update({k: s[k] for k in COMPARE_KEYS})
            row.update({f"peak_{k}": v for k, v in s.peak_torques.items()})
            row.update({f"peak_{k}": v for k, v in s.peak_joint_speeds.items()})
            row["status"] = "overturned" if s.overturned else "ok"
            row.update(clearance_of(problem, r))
            report.write_csv(out / name / "plan.csv", plan_table(traj, 0.0, traj.t_motion))
            runs[name] = (r, traj)
        else:
            row["status"] = "failed"
        rows.append(row)
    if problem.closed_loop is not None and problem.closed_loop.plant is not None:
        row, runs["closed_loop"] = _closed_loop_row(problem)
        rows.append(row)
    scene = ["min_clearance_m", "clearance_at"] if problem.scene is not None else []
    columns = ["planner", "status", *COMPARE_KEYS, "peak_tau2", "peak_tau3", "peak_tau4",
               "peak_theta2_d", "peak_theta3_d", "peak_theta4_d", "planning_wall_s", *scene, "note"]
    report.write_csv_rows(out / "table.csv", rows, columns)
    clearance = [("min_clearance_m", "min clearance [m]", ".3f")] if scene else []
    table = report.markdown_table(rows, [
        ("planner", "planner", ""), ("duration", "duration [s]", ".2f"), ("min_us_dyn", "min u_s^dyn", ".4f"),
        ("t_min_us_dyn", "at t [s]", ".2f"), ("rms_swing_deg", "mean swing [deg]", ".3f"),
        ("residual_swing_deg", "residual swing [deg]", ".3f"), ("max_swing_deg", "max swing [deg]", ".2f"),
        ("max_dy_A", "max dy_A [m]", ".4f"), ("liftoff_time", "lift-off [s]", ".2f"), *clearance,
        ("peak_tau2", "peak tau2 [N m]", ".3g"), ("peak_theta2_d", "peak theta2_d [rad/s]", ".3f"),
        ("planning_wall_s", "planning [s]", ".3f"), ("status", "status", "")])
    report.write_atomic(out / "table.md", f"### {problem.name}\n\n{problem.description}\n\n{table}")
    report.write_json(out / "run.json", {"problem": problem.name, "source": report.source_from(out, problem.source)})
    results = {name: r for name, (r, _) in runs.items()}
    from . import plots

    plots.overlay(results, out / "overlay.png", f"{problem.name}: every planner on the full model")
    plots.stability_vs_height(results, out / "stability_vs_height.png", f"{problem.name}: u_s along the path")
    plots.joints(results, out / "joints.png", f"{problem.name}: joint motions")
    plots.torques(results, out / "torques.png", f"{problem.name}: driving torques")
    if robustness:
        errors = np.linspace(-0.3, 0.3, 7)
        curves = robustness_curves(problem, {n: tr for n, (_, tr) in runs.items()
                                             if n in ("zv", "zvd", "ei", "quintic") or n.startswith("ocp")}, errors)
        report.write_json(out / "robustness.json", {"sling_length_error": errors, "residual_swing_deg": curves})
        plots.robustness(errors, curves, out / "robustness.png",
                         f"{problem.name}: residual swing vs sling-length error "
                         f"(designed for L = {problem.model.params.L6x} m)")
    return rows


def _closed_loop_row(problem) -> tuple:
    """The closed loop on the problem's [plant] (with its disturbance and sensors) as a row of the comparison."""
    from .closedloop import run_closed_loop, run_summary

    run = run_closed_loop(problem)
    s = metrics.summarize(run.result)
    row = {"planner": "closed_loop", "status": run.status,
           "planning_wall_s": run_summary(run)["update_ms_median"] / 1e3, **{k: s[k] for k in COMPARE_KEYS},
           **{f"peak_{k}": v for k, v in s.peak_torques.items()},
           **{f"peak_{k}": v for k, v in s.peak_joint_speeds.items()},
           "note": "on the [plant] machine (the other rows: the nominal one); planning = median update"}
    return row, (run.result, None)


def robustness_curves(problem, trajectories: dict, errors) -> dict:
    """Residual swing [deg] of each trajectory, designed for the nominal sling, on slings of length L (1 + e).

    Each run starts as the scenario does (with its initial swing): a plan that cancels that swing is
    judged on what it was made for, and a motion that cannot cancel it keeps it.
    """
    from .simulate import simulate as sim

    curves = {}
    for name, traj in trajectories.items():
        vals = []
        for e in errors:
            model = problem.model.with_sling_scaled(1 + e)
            r = sim(model, traj, traj.t_motion + 3.0, initial_swing=problem.initial_swing,
                    initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation)
            vals.append(metrics.summarize(r).residual_swing_deg)
        curves[name] = vals
    return curves


def animate(result_dir, out, fps: float = 10.0) -> Path:
    """A GIF of what ``result_dir`` holds, re-simulated from its files on its problem's machine.

    A ``swingfree simulate`` folder shows its motion; a ``plan`` folder the quintic and the plan side by
    side; a ``compare`` folder the quintic and the optimal-control plan side by side.
    """
    from .errors import SwingfreeError
    from .hydroplant import simulate_problem
    from .trajectories import SampledTrajectory

    folder = Path(result_dir)
    meta = next((folder / n for n in ("summary.json", "run.json") if (folder / n).is_file()), None)
    if meta is None:
        raise SwingfreeError(f"{folder} holds no summary.json or run.json: expected the --out folder of "
                             "swingfree simulate, plan or compare")
    info = json.loads(meta.read_text())
    source = report.source_of(meta, info.get("source"))
    if source is None or not source.is_file():
        raise SwingfreeError(f"{meta} names no readable problem file (source = {info.get('source')!r})")
    problem = load_problem(source)

    def run_of(csv):
        traj = SampledTrajectory.from_csv(csv)
        if problem.hydraulics is not None:  # on the hydraulic plant, as swingfree simulate runs it
            return simulate_problem(problem, traj)
        return simulate(problem.model, traj, max(problem.t_end, traj.t_motion + 3.0),
                        initial_swing=problem.initial_swing, initial_swing_rate=problem.initial_swing_rate,
                        settings=problem.simulation, events=problem.events)

    runs = {}
    quintic = (lambda: simulate_problem(problem)) if problem.hydraulics is not None else (lambda: simulate(problem))
    if (folder / "plan.csv").is_file() and "status" in info:  # a plan
        runs = {"quintic (paper)": quintic(), f"plan ({info.get('mode', '')})": run_of(folder / "plan.csv")}
    elif meta.name == "run.json":  # a comparison
        ocp = sorted(p for p in folder.glob("ocp_*/plan.csv") if "robust" not in p.parent.name)
        runs = {"quintic": run_of(folder / "quintic" / "plan.csv")}
        if ocp:
            runs[ocp[0].parent.name] = run_of(ocp[0])
    elif info.get("trajectory", "quintic") == "quintic":
        runs = {problem.name: quintic()}
    else:
        runs = {problem.name: run_of(info["trajectory"])}
    from . import plots

    return plots.animate({k: (problem.model.params, r) for k, r in runs.items()}, out, problem.scene,
                         problem.payload_radius, fps, f"{problem.name}: {problem.description}"[:110],
                         problem.hydraulics)


TASK_SCENARIOS = ("task_trench_to_bank", "task_into_trench", "task_past_obstacle")


def plan_tasks(problems_dir, out_dir, names=TASK_SCENARIOS, settings=None) -> list[dict]:
    """Plan each lift task, compare it with its straight-line quintic, write results and the table."""
    rows = []
    for name in names:
        problem = load_problem(Path(problems_dir) / f"{name}.toml")
        quintic = simulate(problem)
        qs, qc = metrics.summarize(quintic), clearance_of(problem, quintic)
        plan = plan_problem(problem, settings=settings)
        row = {"scenario": name, "status": plan.status.value, "quintic_min_us": qs.min_us_dyn,
               "quintic_clearance": qc["min_clearance_m"], "quintic_residual_deg": qs.residual_swing_deg,
               "quintic_liftoff": qs.liftoff_time, "duration": plan.t_f, "solve_s": plan.solver.solve_time,
               "N": plan.N}
        if plan.resim is not None:
            s = plan.resim_summary
            row.update({"plan_min_us": s.min_us_dyn, "plan_clearance": plan.clearance["min_clearance_m"],
                        "plan_residual_deg": s.residual_swing_deg, "plan_liftoff": s.liftoff_time})
            write_plan(Path(out_dir) / name, problem, plan, quintic)
        rows.append(row)
    table = report.markdown_table(rows, [
        ("scenario", "task", ""), ("quintic_min_us", "quintic min u_s", ".4f"),
        ("quintic_clearance", "quintic min clearance [m]", ".3f"),
        ("quintic_residual_deg", "quintic residual swing [deg]", ".2f"),
        ("quintic_liftoff", "quintic lift-off [s]", ".2f"),
        ("status", "plan status", ""), ("plan_min_us", "plan min u_s", ".4f"),
        ("plan_clearance", "plan min clearance [m]", ".3f"), ("plan_residual_deg", "plan residual swing [deg]", ".4f"),
        ("plan_liftoff", "plan lift-off [s]", ".2f"), ("duration", "duration [s]", ".1f"), ("N", "N", ""),
        ("solve_s", "solve [s]", ".1f")])
    report.write_json(Path(out_dir) / "table.json", rows)
    report.write_atomic(Path(out_dir) / "table.md", table)
    return rows
