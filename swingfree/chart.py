"""Load chart: rated loads over a grid of lift points, static and dynamic (``swingfree load-chart``).

The machine, sling and supports are the problem's; the grid and the motion into each cell are its ``[chart]``
section (radii, heights, phi_deg, drop, duration, swing_deg). A cell is a position of the lifting point P (the
sling's top): ``radius`` is its horizontal distance from the base frame origin C1 and ``height`` its height above
the ground (the supports' level y_B), with the bucket at angle phi; the cutting edge H (what the kinematics and the
planner use) follows from P and phi (``kinematics.cutting_edge_for_lift_point``).

Per cell, in that pose:

tipping load
    the payload at which the static coefficient u_s^st (base undeformed, payload hanging, at rest) is 1. Every body
    moment about B is independent of the payload except the payload's own, which is linear in it, so M_res(m) and
    M_ov(m) are straight lines and the load is where they cross.
hydraulic capacity
    the payload at which the static holding force of a cylinder reaches its relief (``hydraulics``: F_j = tau_j /
    (dL_j/dtheta_j), within -p A_rod pulling and p A_cap pushing, p the problem's [hydraulics] relief or the data
    file's); the torques (17), and so the forces, are linear in the payload too. ``hydraulic_cylinder`` names the
    cylinder that limits it (boom, stick or bucket).
static rated load
    min(0.75 tipping, 0.87 hydraulic), ``limited_by`` the branch that sets it (tipping or hydraulics), and
    ``us_static_at_rated``, the u_s^st it leaves in the cell.
dynamic rated loads (quintic, planned)
    the largest payload for which the motion into the cell -- H lowered by ``drop`` along its vertical line in
    ``duration`` seconds, starting with ``swing_deg`` of swing, by the paper's quintic or by the planner's plan in
    line mode (``PathMode.LINE``) -- re-simulated on the full model until ``REST`` seconds after the motion keeps
    min u_s^dyn >= us_static_at_rated, every cylinder force within 0.87 of its relief force, and both supports down
    (no lift-off).

The search for a dynamic rating is a bisection over the payload on re-simulated runs, bracketed by the static
rating: if the static rated load passes, it is the dynamic one; otherwise the bracket [lower end, static rating]
is halved until it is narrower than ``kg_tol`` (default 25 kg) and its lower end, the heaviest payload seen to
pass, is the rating (so it is at most ``kg_tol`` below the boundary). The lower end is ``kg_tol``, or for the
planned rating the quintic's rating when the plan passes there (it usually does: a narrower bracket, fewer
plans). None passes: the cell is left empty with the reason. (The lower end is not an empty hook: the planner
does not solve with the 1 g that stands for one.) It assumes that a payload lighter than one that passes also
passes (monotone in the payload); the planner re-plans for every payload. So a dynamic rating is never above the
static one. A plan that fails (any status but success) counts as not passing.

A ``[chart] slew_deg`` angle > 0 adds a row per cell rated on the 3-D machine: statically over the support
polygon's weakest edge (``slewing.rating``), dynamically by the same bisection on the quintic's and the slewing
OCP's motion into the cell at that slew angle, re-simulated in 3-D (``slewing.dynrating``: the criteria above with
no two tyres off the ground at once for "supports down").

A chart problem needs no [motion]: its cells are its motions. A cell whose start or end pose is out of reach, or
whose lift point gives no tipping load (P not beyond the tipping point B), is left empty with the reason in
``note``; a grid with no reachable cell is an error.
"""

from __future__ import annotations

import functools
import math
import os
import time
from pathlib import Path

import numpy as np

from . import kinematics as kin
from . import metrics, report, sweep
from .errors import ProblemError, SwingfreeError
from .hydraulics import CYLINDERS, Hydraulics
from .model import EMPTY_HOOK_MASS, SCENARIO_PARAMS, Excavator
from .plan import PathMode, PlannerSettings, PlanRequest, planner_for
from .problem import load_problem
from .simulate import simulate
from .trajectories import Quintic, TaskSpaceTrajectory

COLUMNS = ("radius_m", "height_m", "x_H", "y_H", "phi_deg", "tipping_kg", "hydraulic_kg", "rated_static_kg",
           "rated_quintic_kg", "rated_planned_kg", "hydraulic_cylinder", "limited_by", "us_static_at_rated", "note",
           "cell_wall_s", "cell_cpu_s", "worker_pid", "runs", "plans", "slew_deg",
           "tipping_edge")
TIPPING_SHARE = 0.75    #: static rating: this share of the tipping load ...
HYDRAULIC_SHARE = 0.87  #: ... or of the hydraulic capacity, whichever is lower
FORCE_SHARE = 0.87      #: dynamic ratings: every cylinder force within this share of its relief force
REST = 3.0              #: re-simulated time after the motion [s]
KG_TOL = 25.0           #: width of the bisection bracket at which a dynamic rating is reported [kg]
SLEWED_COST = 3.0       #: a slewed row's expected cost relative to an over-front one's (3-D runs; a rough guess)


def _sp(model: Excavator, mass: float) -> np.ndarray:
    """Scenario parameters of ``model`` with the payload mass replaced."""
    sp = np.array(model.scenario_values, dtype=float)
    sp[SCENARIO_PARAMS.index("m5")] = mass
    return sp


def static_pose(model: Excavator, qa) -> np.ndarray:
    """q of the static rating: base undeformed, payload vertical under P, for arm angles ``qa``."""
    q = np.r_[0.0, qa, 0.0, 0.0]
    q[4] = kin.theta5_vertical(model.params, q)
    return q


def tipping_load(model: Excavator, qa) -> float:
    """Payload [kg] at which u_s^st = 1 in pose ``qa`` (inf if the payload does not overturn)."""
    q, zero = static_pose(model, qa), np.zeros(6)
    stab = model.parametric["stability"]
    (_, r0, o0, _), (_, r1, o1, _) = (stab(q, zero, zero, _sp(model, m)) for m in (0.0, 1.0))
    r0, o0, r1, o1 = (float(v) for v in (r0, o0, r1, o1))
    slope = (o1 - o0) - (r1 - r0)  # d(M_ov - M_res)/dm per kg
    return (r0 - o0) / slope if slope > 0 else math.inf


def static_torques(model: Excavator, qa, mass: float) -> np.ndarray:
    """Static driving torques [tau2, tau3, tau4] [N m] in pose ``qa`` with payload ``mass``."""
    q, zero = static_pose(model, qa), np.zeros(6)
    return np.asarray(model.parametric["generalized_forces"](q, zero, zero, _sp(model, mass))).ravel()[1:4]


def holding_forces(model: Excavator, qa, mass: float, hydraulics: Hydraulics) -> np.ndarray:
    """Static cylinder forces (3,) [N] (positive pushing) in pose ``qa`` with payload ``mass``."""
    return hydraulics.forces(np.asarray(qa, dtype=float), static_torques(model, qa, mass))


def hydraulic_capacity(model: Excavator, qa, hydraulics: Hydraulics) -> tuple[float, str | None]:
    """Payload [kg] at which the first static cylinder force reaches its relief force, and that cylinder.

    0 if a cylinder is already beyond relief unloaded; (inf, None) if no payload reaches a relief.
    """
    a = holding_forces(model, qa, 0.0, hydraulics)
    b = holding_forces(model, qa, 1.0, hydraulics) - a
    lo, hi = hydraulics.force_limits()
    caps = []
    for j in range(3):
        if not lo[j] < a[j] < hi[j]:
            caps.append((0.0, CYLINDERS[j]))
        elif b[j] != 0.0:
            caps.append((((hi[j] if b[j] > 0 else lo[j]) - a[j]) / b[j], CYLINDERS[j]))
    return min(caps, default=(math.inf, None))


def machine_hydraulics(problem) -> Hydraulics:
    """The problem's cylinders and [hydraulics] supply, or the data file's for a problem without the table."""
    return problem.hydraulics or Hydraulics.paper(problem.model.params)


def static_stability(model: Excavator, qa, mass: float) -> float:
    """u_s^st in pose ``qa`` with payload ``mass`` [kg]."""
    return float(model.parametric["static_stability"](qa, _sp(model, mass)))


def _loaded(params, mass: float) -> Excavator:
    """The machine with payload ``mass`` [kg] (models are cached per parameter set)."""
    return Excavator.from_params(params.replace(m5=max(mass, EMPTY_HOOK_MASS)))


def passes(result, us_target: float, hydraulics: Hydraulics) -> bool:
    """The dynamic criteria on a re-simulated run: u_s, cylinder forces within 87 % of relief, supports down."""
    s = metrics.summarize(result)
    lo, hi = hydraulics.force_limits()
    forces = hydraulics.forces(result.q[:, 1:4], result.tau)
    return (not s["overturned"] and not s["liftoff_intervals"] and s["max_dy_A"] <= 0.0 and s["max_dy_B"] <= 0.0
            and s["min_us_dyn"] >= us_target
            and bool(np.all((forces <= FORCE_SHARE * hi) & (forces >= FORCE_SHARE * lo))))


def largest_passing(ok, hi: float, kg_tol: float, hint: float | None = None) -> tuple[float | None, int]:
    """Bisection: the largest payload in [kg_tol, hi] for which ``ok`` holds, to ``kg_tol``; (value or None, calls).

    ``hi`` (the static rating) is tried first; then ``hint`` (a payload likely to pass, e.g.
    another rating of the cell) as the lower end of the bracket, else ``kg_tol``. None when
    even ``kg_tol`` fails.
    """
    if ok(hi):
        return hi, 1
    calls = 1
    lo = None
    if hint is not None and kg_tol < hint < hi:
        calls += 1
        lo = hint if ok(hint) else None
    if lo is None:
        lo = min(kg_tol, 0.5 * hi)
        calls += 1
        if not ok(lo):
            return None, calls
    while hi - lo > kg_tol:
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
        calls += 1
    return lo, calls


def cell(problem_path: str, radius: float, height: float, kg_tol: float = KG_TOL, slew: float = 0.0) -> dict:
    """One cell of the chart (a sweep task) at slew angle ``slew`` [rad]: the row of ``chart.csv``, its wall and
    CPU time [s]. A slewed row (``slew`` > 0) is rated statically on the 3-D machine (``slewing.rating``)."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    problem = _problem(str(problem_path))
    c, model, p = problem.chart, problem.model, problem.model.params
    x_h, y_h = (float(v) for v in kin.cutting_edge_for_lift_point(p, radius, height + p.yB, c["phi"]))
    row = {**dict.fromkeys(COLUMNS), "radius_m": radius, "height_m": height, "x_H": x_h, "y_H": y_h,
           "phi_deg": math.degrees(c["phi"]), "note": "", "runs": 0, "plans": 0, "slew_deg": math.degrees(slew)}
    try:
        qa = _reach(problem, x_h, y_h)
    except SwingfreeError as exc:
        return {**row, "note": f"out of reach: {exc}", **_times(t0, cpu0)}
    hydraulics = machine_hydraulics(problem)
    if slew != 0.0:
        return {**_slewed(problem, row, qa, slew, hydraulics, kg_tol), **_times(t0, cpu0)}
    tip, (hyd, cylinder) = tipping_load(model, qa), hydraulic_capacity(model, qa, hydraulics)
    rated = float(min(TIPPING_SHARE * tip, HYDRAULIC_SHARE * hyd))
    row.update(tipping_kg=float(tip) if math.isfinite(tip) else None,
               hydraulic_kg=float(hyd) if math.isfinite(hyd) else None, hydraulic_cylinder=cylinder,
               limited_by="tipping" if TIPPING_SHARE * tip <= HYDRAULIC_SHARE * hyd else "hydraulics")
    if not math.isfinite(rated) or rated <= 0.0:
        why = ("no limit: the payload does not overturn the machine here (P not beyond B)" if not math.isfinite(rated)
               else "no payload: the empty machine is already at its limit in this pose")
        return {**row, "note": why, **_times(t0, cpu0)}
    us_target = static_stability(model, qa, rated)
    row.update(rated_static_kg=rated, us_static_at_rated=us_target)
    row["note"] = _dynamic(row, {"quintic": _quintic_run, "planned": _planned_run}, problem, (x_h, y_h), rated,
                           lambda result: passes(result, us_target, hydraulics), kg_tol)
    return {**row, **_times(t0, cpu0)}


def expected_cost(problem, radius: float, height: float, kg_tol: float = KG_TOL, slew: float = 0.0) -> float:
    """A cell's cost for ``build_chart(largest_first=True)``: 0 unrated or out of reach, else log2(rating / kg_tol)
    + 1 bisection steps, x ``SLEWED_COST`` slewed (7.6-7.9 at 4 m: 4.8-7.6 s CPU; 6.2-6.5 at 7 m: 4.2-4.7 s)."""
    p = problem.model.params
    x_h, y_h = (float(v) for v in kin.cutting_edge_for_lift_point(p, radius, height + p.yB, problem.chart["phi"]))
    try:
        qa = _reach(problem, x_h, y_h)
    except SwingfreeError:
        return 0.0
    hyd, _ = hydraulic_capacity(problem.model, qa, machine_hydraulics(problem))
    rated = min(TIPPING_SHARE * tipping_load(problem.model, qa), HYDRAULIC_SHARE * hyd)
    return (math.log2(rated / kg_tol) + 1.0) * (SLEWED_COST if slew else 1.0) if kg_tol < rated < math.inf else 0.0


def _reach(problem, x_h: float, y_h: float) -> np.ndarray:
    """The cell's arm angles (``SwingfreeError`` if its pose or the motion's start is out of reach)."""
    qa = problem.model.inverse_kinematics(x_h, y_h, problem.chart["phi"])
    problem.model.inverse_kinematics(x_h, y_h + problem.chart["drop"], problem.chart["phi"])
    return qa


def _dynamic(row: dict, runs: dict, problem, cell_h, rated: float, check, kg_tol: float) -> str:
    """Bisect each dynamic rating (``runs``: name -> run(problem, x_h, y_h, mass, row)) into ``row``; the note."""
    notes = []
    for name, run in runs.items():
        failures = []

        def ok(mass, run=run, failures=failures):
            result, why = run(problem, *cell_h, mass, row)
            if result is None:
                failures.append(why)
                return False
            return check(result)

        value, _ = largest_passing(ok, rated, kg_tol, hint=row["rated_quintic_kg"] if name == "planned" else None)
        row[f"rated_{name}_kg"] = value
        if value is None:
            notes.append(f"{name}: no payload passes" + (f" ({failures[-1]})" if failures else ""))
    return "; ".join(notes)


def _slewed(problem, row: dict, qa, slew: float, hydraulics: Hydraulics, kg_tol: float) -> dict:
    """A slewed row: the static columns (the 3-D machine's polygon, the planar hydraulic branch) and the dynamic
    ratings of the motion into the cell at that slew angle on the 3-D simulator (``slewing.dynrating``)."""
    from .slewing import dynrating
    from .slewing.rating import slewed_rating
    from .slewing.simulate import slewing_model

    hyd, cylinder = hydraulic_capacity(problem.model, qa, hydraulics)
    out = slewed_rating(slewing_model(problem), qa, slew, hyd, TIPPING_SHARE, HYDRAULIC_SHARE)
    row.update(out, hydraulic_kg=float(hyd) if math.isfinite(hyd) else None, hydraulic_cylinder=cylinder)
    if out["rated_static_kg"] is None:
        return {**row, "note": "no payload: the empty machine is already at its limit in this pose"}
    runs = {name: functools.partial(_with_slew, run, slew) for name, run in
            (("quintic", dynrating.quintic_run), ("planned", dynrating.planned_run))}
    target = out["us_static_at_rated"]
    row["note"] = _dynamic(row, runs, problem, (row["x_H"], row["y_H"]), out["rated_static_kg"],
                           lambda result: dynrating.passes(result, target, hydraulics), kg_tol)
    return row


def _with_slew(run, slew: float, problem, x_h: float, y_h: float, mass: float, row: dict):
    return run(problem, x_h, y_h, mass, row, slew)


def _times(t0: float, cpu0: float) -> dict:
    return {"cell_wall_s": time.perf_counter() - t0, "cell_cpu_s": time.process_time() - cpu0,
            "worker_pid": os.getpid()}


def _motion(problem, x_h: float, y_h: float):
    c = problem.chart
    return (x_h, y_h + c["drop"], c["phi"]), (x_h, y_h, c["phi"]), c["duration"]


def _quintic_run(problem, x_h, y_h, mass, row):
    """The paper's quintic into the cell with payload ``mass``, re-simulated: (result, '')."""
    start, end, t_f = _motion(problem, x_h, y_h)
    model = _loaded(problem.model.params, float(mass))
    traj = TaskSpaceTrajectory(model.ik_rates, x_h, Quintic(start[1], end[1], t_f), start[2])
    row["runs"] += 1
    return simulate(model, traj, t_f + REST, initial_swing=problem.chart["swing"],
                    settings=problem.simulation), ""


def _planned_run(problem, x_h, y_h, mass, row):
    """The planner's line-mode plan into the cell with payload ``mass``, re-simulated here: (result or None, why)."""
    start, end, t_f = _motion(problem, x_h, y_h)
    model = _loaded(problem.model.params, float(mass))
    request = PlanRequest(start_pose=start, end_pose=end, t_f=t_f, mode=PathMode.LINE,
                          initial_swing=problem.chart["swing"],
                          name=f"chart cell {row['radius_m']:g} m, {row['height_m']:g} m")
    row["plans"] += 1
    try:
        plan = planner_for(model, PlannerSettings()).plan(request, model=model)
    except SwingfreeError as exc:
        return None, f"planner: {exc}"
    if not plan.success:
        return None, f"plan {plan.status.value} at {mass:.0f} kg: {plan.message}"
    traj = plan.trajectory()
    row["runs"] += 1
    return simulate(model, traj, traj.t_motion + REST, initial_swing=problem.chart["swing"],
                    settings=problem.simulation), ""


@functools.lru_cache(maxsize=8)
def _problem(path: str):
    """The chart problem, read and checked once per process."""
    return _checked(load_problem(path))


def _checked(problem):
    c = problem.chart
    if not c:
        raise ProblemError(f"{problem.source}: no [chart] section; a load chart needs [chart] radii and heights")
    for key in ("radii", "heights"):
        if not c[key]:
            raise ProblemError(f"{problem.source}: [chart] lacks {key}; "
                               f"required: radii and heights (lists of numbers [m])")
    return problem


def build_chart(problem_path, settings: sweep.SweepSettings | None = None, kg_tol: float = KG_TOL,
                largest_first: bool = False) -> dict:
    """Every cell of the problem's chart, on dask.distributed (or serially): {"rows", "problem", "wall_s"}.

    Rows go radius by radius, heights increasing, and the cells run in that order (``largest_first``: by
    ``expected_cost``, measured slower: docs/scaling.md). Raises ``ProblemError`` for a problem without a usable
    [chart], or when no cell of the grid is in reach."""
    path = str(Path(problem_path))
    problem = _checked(load_problem(path))
    if not kg_tol > 0:
        raise ProblemError(f"kg_tol must be > 0 kg, got {kg_tol!r}")
    c = problem.chart
    if 0.0 not in c.get("slews", (0.0,)):
        raise ProblemError(f"{path}: [chart] slew_deg must include 0 (the over-front rows the others compare with)")
    tasks = [(path, r, h, kg_tol, s) for r in c["radii"] for h in c["heights"] for s in c.get("slews", (0.0,))]
    t0 = time.perf_counter()
    costs = [expected_cost(problem, r, h, kg_tol, s) for _, r, h, _, s in tasks] if largest_first else None
    rows = sweep.run(cell, tasks, settings, label="load chart cells", costs=costs)
    if all(r.get("rated_static_kg") is None for r in rows):
        raise ProblemError(f"{path}: [chart] no cell of the grid can be rated; first cell: {rows[0]['note']}")
    return {"rows": rows, "problem": problem, "wall_s": time.perf_counter() - t0}


def table_markdown(chart: dict) -> str:
    """chart.md: manufacturer-style tables, heights top-down, radii across, kg."""
    rows, problem = chart["rows"], chart["problem"]
    c = problem.chart
    radii, heights = c["radii"], sorted(c["heights"], reverse=True)
    at = _front(rows)
    lines = [f"# Load chart: {problem.name}", "",
             f"Payload sling {problem.model.params.L6x:g} m, supports k = {problem.model.params.k:.4g} N/m, "
             f"b = {problem.model.params.b:.4g} Ns/m; bucket angle {math.degrees(c['phi']):g} deg. "
             f"Lift point P: radius "
             f"from C1, height above the ground. Dynamic ratings: lowered {c['drop']:g} m in {c['duration']:g} s "
             f"with {math.degrees(c['swing']):g} deg of swing, re-simulated {REST:g} s beyond.", ""]
    tables = (("rated_static_kg",
               f"Static rated load [kg] = min({TIPPING_SHARE:g} tipping, {HYDRAULIC_SHARE:g} hydraulic)"),
              ("rated_quintic_kg", "Dynamic rated load, paper's quintic [kg]"),
              ("rated_planned_kg", "Dynamic rated load, planned motion (line mode) [kg]"),
              ("tipping_kg", "Tipping load [kg]"), ("hydraulic_kg", "Hydraulic capacity [kg]"))
    for key, title in tables:
        lines += [f"## {title}", "", "| height [m] \\ radius [m] | " + " | ".join(f"{r:g}" for r in radii) + " |",
                  "|---|" + "---|" * len(radii)]
        for h in heights:
            cells = [at[(r, h)].get(key) for r in radii]
            lines.append(f"| {h:g} | " + " | ".join("—" if v is None else f"{v:,.0f}" for v in cells) + " |")
        lines.append("")
    lines += ["## What limits the static rating", "",
              "| height [m] \\ radius [m] | " + " | ".join(f"{r:g}" for r in radii) + " |",
              "|---|" + "---|" * len(radii)]
    for h in heights:
        cells = [at[(r, h)] for r in radii]
        lines.append(f"| {h:g} | " + " | ".join(_limit(c) for c in cells) + " |")
    lines.append("")
    lines += slewed_tables(rows, radii, heights)
    notes = [(r["radius_m"], r["height_m"], r["note"]) for r in rows if r["note"] and not r.get("slew_deg")]
    if notes:
        lines += ["## Notes", ""] + [f"- {r:g} m, {h:g} m: {n}" for r, h, n in notes] + [""]
    return "\n".join(lines)


def write_chart(chart: dict, out_dir) -> list[Path]:
    """Write chart.csv, chart.md and chart.png into ``out_dir``; returns the paths."""
    from . import plots

    out = Path(out_dir)
    c = chart["problem"].chart
    at = _front(chart["rows"])
    grids = {label: np.array([[_num(at[(r, h)].get(key)) for r in c["radii"]] for h in c["heights"]])
             for label, key in (("static", "rated_static_kg"), ("quintic", "rated_quintic_kg"),
                                ("planned", "rated_planned_kg"))}
    paths = []
    try:  # all three or none
        paths.append(report.write_csv_rows(out / "chart.csv", chart["rows"], list(COLUMNS)))
        paths.append(report.write_atomic(out / "chart.md", table_markdown(chart)))
        paths.append(plots.load_chart(c["radii"], c["heights"], grids, out / "chart.png",
                                      f"{chart['problem'].name}: rated loads [kg]"))
    except BaseException:
        for path in paths:
            path.unlink(missing_ok=True)
        raise
    return paths


def _front(rows: list) -> dict:
    """(radius, height) -> the over-front row (slew 0)."""
    return {(r["radius_m"], r["height_m"]): r for r in rows if not r.get("slew_deg")}


RATINGS = (("static", "rated_static_kg"), ("quintic", "rated_quintic_kg"), ("planned", "rated_planned_kg"))


def side_ratios(rows: list) -> list[dict]:
    """Per slewed row with both static ratings: radius, height, slew_deg, the static rated loads and their ratio to
    the over-front one of its cell (``ratio``), and ``quintic_ratio``, ``planned_ratio``: the dynamic ones' (None
    where either is missing)."""
    front = _front(rows)
    out = []
    for r in rows:
        f = front.get((r["radius_m"], r["height_m"]))
        if r.get("slew_deg") and f and r.get("rated_static_kg") is not None and f.get("rated_static_kg"):
            q = {"radius_m": r["radius_m"], "height_m": r["height_m"], "slew_deg": r["slew_deg"],
                 "rated_kg": r["rated_static_kg"], "front_kg": f["rated_static_kg"],
                 "ratio": r["rated_static_kg"] / f["rated_static_kg"]}
            for kind, key in RATINGS[1:]:
                q[f"{kind}_ratio"] = r[key] / f[key] if r.get(key) is not None and f.get(key) else None
            out.append(q)
    return out


def ratio_ranges(rows: list) -> list[dict]:
    """Per slew angle and rating (static, quintic, planned): the smallest and largest ratio to over front, the
    number of cells with both and how many of them are below over front."""
    ratios = side_ratios(rows)
    out = []
    for slew in sorted({q["slew_deg"] for q in ratios}):
        for kind, _ in RATINGS:
            key = "ratio" if kind == "static" else f"{kind}_ratio"
            vals = [q[key] for q in ratios if q["slew_deg"] == slew and q[key] is not None]
            if vals:
                out.append({"slew_deg": slew, "rating": kind, "min": min(vals), "max": max(vals), "cells": len(vals),
                            "below": sum(v < 1.0 for v in vals)})
    return out


def slewed_tables(rows: list, radii, heights) -> list[str]:
    """chart.md's over-side/over-rear tables: per slew angle the rated loads (static and dynamic) and their ratios
    to over front."""
    lines = []
    ratios = {(q["radius_m"], q["height_m"], q["slew_deg"]): q for q in side_ratios(rows)}
    names = {"static": "Static rated load", "quintic": "Dynamic rated load, paper's quintic",
             "planned": "Dynamic rated load, slewing OCP"}
    for slew in sorted({r["slew_deg"] for r in rows if r.get("slew_deg")}):
        for kind, key in RATINGS:
            rated = {(r["radius_m"], r["height_m"]): r.get(key) for r in rows if r.get("slew_deg") == slew}
            rk = "ratio" if kind == "static" else f"{kind}_ratio"
            ratio = {(r, h): ratios.get((r, h, slew), {}).get(rk) for r in radii for h in heights}
            for title, values, fmt in (
                    (f"{names[kind]} slewed {slew:g} deg [kg] (3-D machine, weakest edge)", rated, "{:,.0f}"),
                    (f"Ratio slewed {slew:g} deg / over front ({kind} rated loads)", ratio, "{:.3f}")):
                lines += [f"## {title}", "",
                          "| height [m] \\ radius [m] | " + " | ".join(f"{r:g}" for r in radii) + " |",
                          "|---|" + "---|" * len(radii)]
                for h in heights:
                    cells = [values.get((r, h)) for r in radii]
                    lines.append(f"| {h:g} | " + " | ".join("—" if v is None else fmt.format(v) for v in cells) + " |")
                lines.append("")
    return lines


def _limit(row: dict) -> str:
    """What sets a cell's static rating: "tipping", or "hydraulics (boom)" naming the cylinder."""
    if row.get("rated_static_kg") is None:
        return "—"
    return "tipping" if row["limited_by"] == "tipping" else f"hydraulics ({row['hydraulic_cylinder']})"


def _num(v) -> float:
    return math.nan if v is None else float(v)
