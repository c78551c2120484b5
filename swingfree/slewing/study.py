"""The slewing machine's command-line results: ``simulate`` and ``plan`` of a slewing problem to files.

The same files as the planar commands: ``simulate`` writes timeseries.csv (``SlewingResult.columns``:
q, rates, u_s per edge, tyre forces, ...) and summary.json; ``plan`` writes plan.csv (the planned
joints theta2..4 and theta0 with rates and accelerations), timeseries.csv (its re-simulation) and
summary.json (the plan's verdict, the baseline's numbers and the input-shaped baselines', the peers).
A failed plan writes nothing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import report
from ..csvio import read_columns
from ..errors import SwingfreeError
from ..plan.shaping import SHAPERS
from . import kinematics as kin3
from .plan import ResimSummary, SlewingPlanSettings, baseline_motion, plan_slewing
from .simulate import SlewingResult, simulate_problem, simulate_slewing, slewing_model

JOINTS = ("theta2", "theta3", "theta4", "theta0")


class SlewingPlanFailed(SwingfreeError):
    """The slewing planner returned a non-success status."""


def run_summary(result: SlewingResult) -> dict:
    """The JSON numbers of a slewing run (SI, degrees as named); ``max_dy_A`` / ``max_dy_B``: the largest
    deformation of the rear tyres AR, AL (the planar support A) / the front tyres BL, BR (B) [m]."""
    s = ResimSummary.of(result).as_dict()
    overturned = any(e.kind == "overturned" for e in result.events)
    a, b = [kin3.SUPPORTS.index(n) for n in ("AR", "AL")], [kin3.SUPPORTS.index(n) for n in ("BL", "BR")]
    return {**s, "t_min_us_dyn": s.pop("t_min_us"), "overturned": overturned, "t_end": float(result.ts[-1]),
            "max_dy_A": float(result.dy[:, a].max()), "max_dy_B": float(result.dy[:, b].max()),
            "events": [{"t": e.t, "support": e.support, "kind": e.kind} for e in result.events]}


def print_run(summary: dict) -> None:
    """The summary's lines on stdout."""
    if summary["overturned"]:
        print(f"OVERTURNED      the machine tipped over: the run stopped at t = {summary['t_end']:.2f} s")
    print(f"min u_s^dyn     {summary['min_us_dyn']:.4f} at t = {summary['t_min_us_dyn']:.2f} s "
          f"(edge {summary['critical_edge']})")
    print(f"residual swing  {summary['residual_swing_deg']:.4f} deg (max {summary['max_swing_deg']:.2f} deg), "
          f"max roll {summary['max_roll_deg']:.2f} deg")
    lifts = ", ".join(f"{tyre} at {t:.2f} s" for tyre, t in summary["liftoffs"]) or "none"
    print(f"tyre lift-offs  {lifts}")


def simulate_to(problem, out_dir) -> dict:
    """``swingfree simulate`` of a slewing problem: its baseline (arm quintic and slew quintic) to files."""
    result = simulate_problem(problem)
    summary = {"problem": problem.name, "source": report.source_from(out_dir, problem.source),
               "machine": "slewing", "trajectory": "quintic", **run_summary(result)}
    out = Path(out_dir)
    report.write_csv(out / "timeseries.csv", result.columns())
    report.write_json(out / "summary.json", summary)
    print_run(summary)
    return summary


def plan_table(motion, dt: float = 0.01) -> dict:
    """The planned joints on a grid of ``dt`` [s] to the motion's end: t, theta2..4, theta0, rates, accelerations."""
    n = int(round(motion.t_motion / dt))
    ts = np.linspace(0.0, motion.t_motion, n + 1)
    q, qd, qdd = motion.evaluate(ts)
    cols = {"t": ts}
    for suffix, arr in (("", q), ("_d", qd), ("_dd", qdd)):
        cols.update({name + suffix: arr[:, i] for i, name in enumerate(JOINTS)})
    return cols


def plan_to(problem, out_dir, settings: SlewingPlanSettings | None = None, u_min: float | None = None) -> dict:
    """``swingfree plan`` of a slewing problem: plan, verify, compare with each joint's quintic, write files."""
    if u_min is not None:
        from dataclasses import replace

        problem = replace(problem, plan=replace(problem.plan, u_min=u_min))
    plan = plan_slewing(problem, settings)
    print(f"status          {plan.status.value}: {plan.message}")
    print(f"solver          {plan.return_status}, {plan.iterations} iterations, build {plan.build_time:.1f} s, "
          f"solve {plan.solve_time:.2f} s")
    if not plan.ok:
        raise SlewingPlanFailed(f"plan failed ({plan.status.value}): {plan.message}; suggestion: {plan.suggestion}")
    model = slewing_model(problem)
    base = simulate_slewing(model, baseline_motion(problem), plan.t_f + (settings or SlewingPlanSettings()).rest,
                            x0=plan.x0)
    rest = plan.t_f + (settings or SlewingPlanSettings()).rest
    shaped = {name: run_summary(simulate_slewing(model, baseline_motion(problem, name), rest, x0=plan.x0))
              for name in SHAPERS}
    summary = {"problem": problem.name, "source": report.source_from(out_dir, problem.source), "machine": "slewing",
               **plan.summary(), "joint_quintic": run_summary(base), "shaped_joint_quintic": shaped}
    out = Path(out_dir)
    report.write_csv(out / "plan.csv", plan_table(plan.motion))
    report.write_csv(out / "timeseries.csv", plan.resim.columns())
    report.write_json(out / "summary.json", summary)
    print(f"t_f             {plan.t_f:.3f} s; z = {plan.z:.4f}, ceiling {plan.ceiling:.4f}")
    print_run(run_summary(plan.resim))
    q = summary["joint_quintic"]
    print(f"joint quintic   min u_s^dyn {q['min_us_dyn']:.4f} (edge {q['critical_edge']}), residual swing "
          f"{q['residual_swing_deg']:.3f} deg")
    for name, r in shaped.items():
        print(f"{name + ' shaped':15s} min u_s^dyn {r['min_us_dyn']:.4f} (edge {r['critical_edge']}), residual swing "
              f"{r['residual_swing_deg']:.3f} deg, {len(r['liftoffs'])} tyre lift-offs")
    return summary


def animate_result(result_dir, out, fps: float = 10.0) -> Path:
    """``swingfree animate`` of a slewing ``simulate`` or ``plan`` folder: its timeseries.csv (the run, or the
    plan's re-simulation) drawn in 3-D on its problem's machine (``plots.animate_slewing``)."""
    import json

    from ..problem import load_problem

    folder = Path(result_dir)
    if not (folder / "summary.json").is_file() and (folder / "run.json").is_file():  # a compare folder: its plan
        done = [n for n in json.loads((folder / "run.json").read_text()).get("planners", [])
                if (folder / n / "summary.json").is_file()]
        if not done:
            raise SwingfreeError(f"{folder} holds no planner's run to animate")
        folder = folder / ("ocp" if "ocp" in done else done[0])
    meta = folder / "summary.json"
    info = json.loads(meta.read_text())
    source = report.source_of(meta, info.get("source"))
    if source is None or not source.is_file():
        raise SwingfreeError(f"{meta} names no readable problem file (source = {info.get('source')!r})")
    problem = load_problem(source)
    names = ["t", *kin3.Q_NAMES, "us_dyn", "critical_edge"]
    data = read_columns(folder / "timeseries.csv", names, SwingfreeError, "time series")
    model = slewing_model(problem)
    points = np.stack([np.asarray(model.functions["points"](q)) for q in data[:, 1:10]])   # (N, 12, 3)
    from .. import plots

    kind = "plan (re-simulated)" if "status" in info else info.get("trajectory", "quintic")
    return plots.animate_slewing(data[:, 0], points, data[:, 10], data[:, 11], out, kin3.POINTS, kin3.EDGES, fps,
                                 f"{problem.name}: {kind}")
