"""``swingfree compare`` of a slewing problem: every slewing planner as peers, re-simulated in 3-D.

The rows (issue 20 parts 4 and 5), each motion from rest at the start's static equilibrium to rest at the
end's, re-simulated on the unilateral 3-D simulator (``simulate_slewing``) for t_f + 3 s:

- ``quintic``: the arm's task-space quintic (H on its line, as the planar paper) with the slew quintic, what
  ``swingfree simulate`` runs;
- ``joint_quintic``: each joint's own quintic (the planning baseline of issue 20);
- ``zv``, ``zvd``, ``ei``: ``joint_quintic`` input-shaped for the sling's pendulum, ending at the same t_f;
- ``topp_time_optimal``, ``topp_fixed``: TOPP-RA on the joint path of ``joint_quintic`` (``slewing.topp``:
  joint speed and acceleration limits and the stability floor over every edge on the rigid model),
  time-optimal and with the problem's duration;
- ``ocp``: the slewing OCP (``slewing.plan``), verified by its own re-simulation.

Files: ``table.csv``, ``table.md``, ``run.json`` and per planner a folder with its ``plan.csv`` (joints at
100 Hz), ``timeseries.csv`` (its re-simulation) and ``summary.json`` (``swingfree animate`` draws it);
with ``robustness`` also ``robustness.json`` and ``robustness.png`` (residual swing against the sling length).
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import report
from ..errors import SwingfreeError
from ..plan.shaping import SHAPERS
from .motion import JointQuinticMotion
from .ocp import SlewingPlanSettings
from .plan import ResimSummary, baseline_motion, joint_targets, plan_slewing
from .simulate import SlewingTrajectory, SlewMotion, initial_state, simulate_slewing, slewing_model
from .study import plan_table, run_summary
from .topp import SlewingToppSettings, default_floor, plan_slewing_topp

COLUMNS = ("planner", "status", "duration", "min_us_dyn", "t_min_us_dyn", "critical_edge", "residual_swing_deg",
           "max_swing_deg", "max_roll_deg", "liftoff_time", "liftoff_tyre", "liftoffs", "overturned",
           "peak_theta0_d", "peak_theta0_dd", "peak_arm_d", "planning_wall_s", "note")
#: sling-length errors of the robustness study [-]
ROBUSTNESS_ERRORS = tuple(np.linspace(-0.3, 0.3, 7))


def _timed(fn):
    t = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t


def planner_motions(problem, ocp_settings: SlewingPlanSettings | None = None) -> list[dict]:
    """Each planner's outcome: name, motion (or None), wall time [s], note (what it is, or why it failed)."""
    model = slewing_model(problem)
    qa0, qaf = joint_targets(problem)
    out = []

    def add(name, make, note):
        try:
            motion, wall = _timed(make)
        except SwingfreeError as exc:
            out.append({"planner": name, "motion": None, "wall": float("nan"), "note": str(exc)})
            return
        out.append({"planner": name, "motion": motion, "wall": wall, "note": note})

    add("quintic", lambda: SlewingTrajectory(problem.trajectory, SlewMotion(*problem.slew, problem.t_f)),
        "the arm's task-space quintic with the slew quintic (swingfree simulate)")
    add("joint_quintic", lambda: JointQuinticMotion(qa0, qaf, problem.t_f), "each joint's quintic (the baseline)")
    for name in SHAPERS:
        add(name.lower(), lambda name=name: baseline_motion(problem, name),
            f"each joint's quintic, {name}-shaped for sqrt(g / L), ending at t_f")
    floor = default_floor(model, qa0, qaf, problem.plan.u_min)
    topp_settings = SlewingToppSettings(u_min=floor)
    floor_text = "no stability floor" if floor is None else f"u_s >= {floor:.3f} over every edge (rigid model)"
    for name, duration in (("topp_time_optimal", None), ("topp_fixed", problem.t_f)):
        res = plan_slewing_topp(model, qa0, qaf, topp_settings, duration)
        note = (f"TOPP-RA on the joint line, {res.mode}, {floor_text}; joint-acceleration jumps "
                f"{res.accel_jump[0]:.3g} / {res.accel_jump[1]:.3g} rad/s^2 at t = 0 / t_f") if res.success \
            else res.message
        out.append({"planner": name, "motion": res.motion, "wall": res.wall_time, "note": note})
    try:
        plan, wall = _timed(lambda: plan_slewing(problem, ocp_settings))
    except SwingfreeError as exc:
        out.append({"planner": "ocp", "motion": None, "wall": float("nan"), "note": f"planner: {exc}"})
        return out
    out.append({"planner": "ocp", "motion": plan.motion if plan.ok else None, "wall": wall,
                "note": (f"slewing OCP, {plan.iterations} iterations, solve {plan.solve_time:.2f} s, ceiling "
                         f"{plan.ceiling:.4f}") if plan.ok else f"{plan.status.value}: {plan.message}"})
    return out


def _row(outcome: dict, result) -> dict:
    s = run_summary(result)
    motion = outcome["motion"]
    ts = np.linspace(0.0, motion.t_motion, 2001)
    _, qd, qdd = motion.evaluate(ts)
    lifts = s["liftoffs"]
    row = {"planner": outcome["planner"], "status": "overturned" if s["overturned"] else "ok",
            "duration": float(motion.t_motion), "min_us_dyn": s["min_us_dyn"], "t_min_us_dyn": s["t_min_us_dyn"],
            "critical_edge": s["critical_edge"], "residual_swing_deg": s["residual_swing_deg"],
            "max_swing_deg": s["max_swing_deg"], "max_roll_deg": s["max_roll_deg"],
            "liftoff_time": lifts[0][1] if lifts else None, "liftoff_tyre": lifts[0][0] if lifts else "",
            "liftoffs": len(lifts), "overturned": s["overturned"], "peak_theta0_d": float(np.abs(qd[:, 3]).max()),
            "peak_theta0_dd": float(np.abs(qdd[:, 3]).max()), "peak_arm_d": float(np.abs(qd[:, :3]).max()),
            "planning_wall_s": outcome["wall"], "note": outcome["note"]}
    if s["overturned"]:  # the run stopped when the machine tipped: no residual swing to speak of
        row.update(residual_swing_deg=None, note=f"overturned at t = {s['t_end']:.2f} s; {row['note']}")
    return {k: v for k, v in row.items() if v is not None}


def refusal(problem) -> str | None:
    """Why ``compare`` cannot run this slewing problem yet (one line), or None."""
    where = problem.source or problem.name
    if problem.events:
        return f"compare of a slewing problem: the slewing simulator has no [events] yet ({where})"
    if problem.closed_loop is not None:
        return (f"compare of a slewing problem: the closed loop ([plant], [disturbance], [sensors]) runs the planar "
                f"machine only ({where})")
    if problem.hydraulics is not None:
        return f"compare of a slewing problem: [hydraulics] runs the planar machine only ({where})"
    return None


def compare_slewing(problem, out_dir, ocp_settings: SlewingPlanSettings | None = None,
                    robustness: bool = True, rest: float = 3.0) -> list[dict]:
    """Run every slewing planner on ``problem``, re-simulate each in 3-D, write the table and files; the rows."""
    if problem.machine != "slewing":
        raise SwingfreeError(f"problem {problem.name!r} is not a slewing problem ([machine] model = "
                             f"{problem.machine!r})")
    why = refusal(problem)
    if why is not None:
        raise SwingfreeError(why)
    out = Path(out_dir)
    model = slewing_model(problem)
    qa0, _ = joint_targets(problem)
    x0 = initial_state(model, qa0, problem.initial_swing, problem.initial_swing_rate)
    rows, motions = [], {}
    for outcome in planner_motions(problem, ocp_settings):
        name, motion = outcome["planner"], outcome["motion"]
        if motion is None:
            rows.append({"planner": name, "status": "failed", "planning_wall_s": outcome["wall"],
                         "note": outcome["note"]})
            continue
        result = simulate_slewing(model, motion, max(problem.t_end, motion.t_motion + rest), x0=x0,
                                  settings=problem.simulation)
        rows.append(_row(outcome, result))
        motions[name] = motion
        folder = out / name
        report.write_csv(folder / "plan.csv", plan_table(motion))
        report.write_csv(folder / "timeseries.csv", result.columns())
        report.write_json(folder / "summary.json", {
            "problem": problem.name, "source": report.source_from(folder, problem.source), "machine": "slewing",
            "trajectory": name, **run_summary(result)})
    report.write_csv_rows(out / "table.csv", rows, list(COLUMNS))
    report.write_atomic(out / "table.md", f"### {problem.name}\n\n{problem.description}\n\n{markdown(rows)}")
    report.write_json(out / "run.json", {"problem": problem.name, "source": report.source_from(out, problem.source),
                                         "machine": "slewing", "planners": [r["planner"] for r in rows]})
    if robustness and motions:
        curves = robustness_curves(problem, motions, ROBUSTNESS_ERRORS, rest)
        report.write_json(out / "robustness.json", {"sling_length_error": ROBUSTNESS_ERRORS,
                                                    "residual_swing_deg": curves})
        from .. import plots

        plots.robustness(ROBUSTNESS_ERRORS, curves, out / "robustness.png",
                         f"{problem.name}: residual swing vs sling-length error "
                         f"(designed for L = {problem.model.params.L6x} m)")
    return rows


def markdown(rows: list[dict]) -> str:
    """The comparison as a markdown table."""
    return report.markdown_table(rows, [
        ("planner", "planner", ""), ("duration", "duration [s]", ".2f"), ("min_us_dyn", "min u_s^dyn", ".4f"),
        ("critical_edge", "edge", ""), ("t_min_us_dyn", "at t [s]", ".2f"),
        ("residual_swing_deg", "residual swing [deg]", ".4f"), ("max_swing_deg", "max swing [deg]", ".2f"),
        ("max_roll_deg", "max roll [deg]", ".2f"), ("liftoff_tyre", "first lift-off", ""),
        ("liftoff_time", "at [s]", ".2f"), ("peak_theta0_d", "peak theta0_d [rad/s]", ".3f"),
        ("planning_wall_s", "planning [s]", ".3f"), ("status", "status", "")])


def robustness_curves(problem, motions: dict, errors, rest: float = 3.0) -> dict:
    """Residual spherical swing [deg] of each motion, designed for the nominal sling, on slings of L (1 + e); NaN
    (null in JSON) where the machine overturns."""
    qa0, _ = joint_targets(problem)
    curves = {}
    for name, motion in motions.items():
        vals = []
        for e in errors:
            scaled = replace(problem, model=problem.model.with_sling_scaled(1 + e))
            model = slewing_model(scaled)
            sim = simulate_slewing(model, motion, motion.t_motion + rest, x0=initial_state(model, qa0),
                                   settings=problem.simulation)
            tipped = any(ev.kind == "overturned" for ev in sim.events)
            vals.append(float("nan") if tipped else ResimSummary.of(sim).residual_swing_deg)
        curves[name] = vals
    return curves


def compare_command(args, problem) -> int:
    """``swingfree compare`` of a slewing problem: the comparison, its lines on stdout, ``--animate`` of the OCP."""
    out = args.out or f"results/compare/{problem.name}"
    rows = compare_slewing(problem, out, robustness=not args.no_robustness)
    for row in rows:
        if row["status"] == "failed":
            print(f"{row['planner']:18s} failed: {row['note']}")
            continue
        lift = f"{row['liftoff_tyre']} at {row['liftoff_time']:.2f} s" if row["liftoffs"] else "none"
        swing = (f"residual swing {row['residual_swing_deg']:.4f} deg" if not row["overturned"]
                 else "OVERTURNED" + row["note"].split(";")[0].removeprefix("overturned"))
        print(f"{row['planner']:18s} t_f {row['duration']:6.2f} s  min u_s {row['min_us_dyn']:.4f} "
              f"({row['critical_edge']})  {swing}  lift-off {lift}")
    print(f"written to {out}/table.md")
    if getattr(args, "animate", False):
        done = [r["planner"] for r in rows if r["status"] != "failed"]
        if done:
            from .study import animate_result

            name = "ocp" if "ocp" in done else done[0]
            print(f"animation of {name}: {animate_result(Path(out) / name, Path(out) / 'motion.gif')}")
    return 0
