"""Monte Carlo robustness: every planner's one motion run on machines drawn from the problem's uncertainty.

Each planner of ``plan.registry.PLANNERS`` plans once, on the nominal machine;
the closed loop (``closedloop``) runs its controller on every drawn machine;
its motion (written as ``<planner>/plan.csv``, 200 Hz) is then simulated on
every drawn machine - rebuilt exactly in the worker where that is cheap
(``motion_spec``). A draw is uniform in each half-width of ``[uncertainty]`` around the
nominal value: payload mass, sling length, tyre stiffness and damping
(relative), and the initial swing (absolute, added). The draws are made here,
from per-sample seeds of ``sweep.task_seeds(seed, samples)``, so a run gives
the same numbers serially and on any cluster; the simulations are tasks of
``sweep.run``, the closed loops and the open-loop runs on one cluster, the
costliest first (``TASK_COST``).

The closed loop runs the Python controller (``controller="python"``, rows
``closed_loop``) or the generated one (``"generated"``, rows
``closed_loop_generated``; ``closedloop.generated_refusal`` says which problems it
cannot run). Every sample's controller is the same (it knows only the told
machine): each worker builds it once (``_template``) and gives each sample a
fresh one (``fresh_controller``), whose rows equal those of one built afresh.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
import math
from pathlib import Path

import numpy as np

from . import metrics, report, sweep
from .closedloop import choose_controller, generated_refusal, run_closed_loop, simulate_on_plant, summarize_run
from .control import Controller
from .errors import ProblemError
from .model import EMPTY_HOOK_MASS, Excavator
from .plan.registry import PLANNERS, run_all
from .plan.result import PlanTrajectory
from .plan.settings import PlannerSettings
from .plant import ClosedLoopSpec, PlantSpec
from .simulate import simulate
from .trajectories import PLAN_COLUMNS, SampledTrajectory

#: columns of samples.csv
COLUMNS = ("sample", "planner", "mass", "sling_length", "stiffness", "damping", "swing_deg", "status",
           "min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time")
PLAN_RATE = 200.0  #: samples per second of each planner's motion [Hz]


def nominal_values(problem) -> dict:
    """The told machine's values of the drawn quantities but the swing: mass [kg], sling length [m], stiffness
    [N/m], damping [Ns/m] (the ``[uncertainty]`` keys, which give each one's relative half-width)."""
    p = problem.model.params
    return {"mass": p.m5, "sling_length": p.L6x, "stiffness": p.k, "damping": p.b}


def draws(problem, samples: int) -> list[dict]:
    """The drawn machines: per sample its actual mass [kg], sling length [m], stiffness [N/m], damping
    [Ns/m] and initial swing [rad]."""
    u = problem.uncertainty
    if not u:
        raise ProblemError(f"{problem.source or problem.name}: a robustness study needs an [uncertainty] section")
    nominal = nominal_values(problem)
    out = []
    for seed in sweep.task_seeds(u["seed"], samples):
        rng = np.random.default_rng(seed)
        values = {k: v * (1.0 + rng.uniform(-u[k], u[k])) for k, v in nominal.items()}
        values["swing"] = problem.initial_swing + rng.uniform(-u["swing"], u["swing"])
        out.append(values)
    return out


#: planners whose motion a worker rebuilds itself, cheaply and exactly (the others' motions travel as arrays)
REBUILT = ("quintic", "zv", "zvd", "ei")


def motion_spec(outcome) -> tuple:
    """What a task needs to rebuild a planner's motion in a worker: ("planner", name) for the cheap
    planners, ("plan", t0, t_f, xs, us) for an optimal-control plan (exact, piecewise-constant jerk),
    ("samples", ts, q, qd, qdd) otherwise - plain arrays, no CasADi objects."""
    if outcome.planner in REBUILT:
        return ("planner", outcome.planner)
    if outcome.plan is not None:
        plan = outcome.plan
        return ("plan", plan.t0, plan.t_f, np.asarray(plan.xs), np.asarray(plan.us))
    return ("samples", *_motion(outcome.trajectory))


@functools.lru_cache(maxsize=16)
def _rebuilt(problem_path: str, name: str):
    """A cheap planner's motion, made once per worker process."""
    outcome = PLANNERS[name](sweep._problem(problem_path), PlannerSettings())
    return outcome.trajectory


def trajectory_of(problem, problem_path: str, spec: tuple):
    """The trajectory that ``motion_spec`` describes, on the problem's machine geometry."""
    if spec[0] == "planner":
        return _rebuilt(str(problem_path), spec[1])
    if spec[0] == "plan":
        return PlanTrajectory(spec[1], spec[2], spec[3], spec[4], problem.model.ik_rates)
    arrays = [np.ascontiguousarray(a, dtype=float) for a in spec[1:]]
    # by content: every batch unpickles its own copy of a motion, and building one (spline, integrators) costs
    # 0.14 s of CPU, two runs' worth: one trajectory per motion and process
    key = hashlib.sha1(b"".join(a.tobytes() + str(a.shape).encode() for a in arrays)).hexdigest()
    if key not in _SAMPLED:
        if len(_SAMPLED) >= 8:
            _SAMPLED.pop(next(iter(_SAMPLED)))
        _SAMPLED[key] = SampledTrajectory(*arrays)
    return _SAMPLED[key]


_SAMPLED: dict = {}  #: content hash -> SampledTrajectory of the last few sampled motions of this process


def drawn_problem(problem, values: dict):
    """The problem with a drawn machine as its true plant ([plant] values and the initial swing; its actuators,
    sling, disturbance and sensors as the problem has them): what the controller is told stays nominal."""
    base = problem.closed_loop or ClosedLoopSpec()
    plant = dataclasses.replace(base.plant or PlantSpec(), mass=max(values["mass"], EMPTY_HOOK_MASS),
                                sling_length=values["sling_length"], stiffness=values["stiffness"],
                                damping=values["damping"], swing=values["swing"])
    return dataclasses.replace(problem, closed_loop=dataclasses.replace(base, plant=plant))


def outcome(summary, u_min: float, status: str = "ok") -> str:
    """A run's outcome: the closed loop's ``status``, or for an open-loop motion ``unsafe`` (a lift-off or the
    floor u_min broken) or ``overturned``."""
    if status != "ok":
        return status
    if summary["overturned"]:
        return "overturned"
    return "unsafe" if summary["liftoff_time"] > 0 or not summary["min_us_dyn"] >= u_min else "ok"


def run_sample(problem_path: str, spec: tuple, values: dict) -> dict:
    """A sweep task: the metrics of one planner's motion (``motion_spec``) on one drawn machine, as its servos'
    set-points on the problem's true plant (its actuators, sling and disturbance)."""
    problem = sweep._problem(str(problem_path))
    traj = trajectory_of(problem, problem_path, spec)
    t_end = max(problem.t_end, traj.t_motion + 3.0)
    if problem.events:  # payload loss and loose slings: the rigid model's events
        params = problem.model.params.replace(m5=max(values["mass"], EMPTY_HOOK_MASS), L6x=values["sling_length"],
                                              k=values["stiffness"], b=values["damping"])
        r = simulate(Excavator.from_params(params), traj, t_end, initial_swing=values["swing"],
                     initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation, events=problem.events)
    else:
        r = simulate_on_plant(drawn_problem(problem, values), traj, t_end)
    s = metrics.summarize(r)
    u_min = problem.plan.u_min if problem.plan.u_min is not None else 1.0
    return {"status": outcome(s, u_min), **{k: s[k] for k in ("min_us_dyn", "residual_swing_deg", "max_dy_A",
                                                               "liftoff_time")}}


#: the planner label of the closed loop's rows per controller (``closedloop.CONTROLLERS``)
LABELS = {"python": "closed_loop", "generated": "closed_loop_generated"}


@functools.lru_cache(maxsize=4)
def _template(problem_path: str, controller: str, compiled: bool):
    """The study's controller, built once per worker process (nominal plan, step model, generated Function):
    every drawn machine gets the same one, since the controller knows only the told machine."""
    return choose_controller(sweep._problem(problem_path), controller, compiled)


def fresh_controller(problem_path: str, controller: str = "python", compiled: bool = True, cached: bool = True):
    """A controller for one sample in the state before its first update, as ``choose_controller`` builds it.

    ``cached``: from this process's ``_template`` - the Python controller rebuilt on the template's nominal plan
    (its estimator, lag identifier, MPC with its QP solver and limiter new), the generated one a copy of the
    template ``reset`` (sharing its compiled Function); False: built afresh (the plan solved again).
    """
    if not cached:
        return choose_controller(sweep._problem(str(problem_path)), controller, compiled)
    template = _template(str(problem_path), controller, compiled)
    if controller == "python":
        return Controller(template.model, template.request, template.settings, template.plan_settings,
                          plan=template.plan)
    ctl = copy.copy(template)
    ctl.reset()
    return ctl


def run_closed_loop_sample(problem_path: str, values: dict, seed: int, controller: str = "python",
                           compiled: bool = True, cached: bool = True) -> dict:
    """A sweep task: the closed loop (``closedloop.run_closed_loop``) on one drawn machine, with the
    problem's disturbance, sensors and [plant] actuators; the controller (``fresh_controller``) knows only the
    nominal machine and the told initial swing (the drawn one is the plant's)."""
    problem = sweep._problem(str(problem_path))
    ctl = fresh_controller(problem_path, controller, compiled, cached)
    run = run_closed_loop(drawn_problem(problem, values), controller=ctl, seed=seed)
    s = summarize_run(run.result, run.result.t_motion)
    return {"status": run.status, **{k: s[k] for k in ("min_us_dyn", "residual_swing_deg", "max_dy_A",
                                                        "liftoff_time")}}


#: expected CPU seconds of a task (``sweep.run``'s costs: the closed loops first), measured on this machine at load
#: ~6: a closed loop per controller, and an open-loop run on the average of the planners (15 ms the quintic to
#: 146 ms the OCP's plan, plus a drawn machine's model, 39 ms, built once for its runs: ``study`` orders them by
#: machine so that consecutive runs share it)
TASK_COST = {"python": 3.8, "generated": 0.62, "open": 0.07}


def run_task(kind: str, *args) -> dict:
    """A sweep task of the study: ``run_sample(*args)`` (kind "open") or ``run_closed_loop_sample(*args)``
    ("closed"), so that both kinds share one cluster."""
    return run_closed_loop_sample(*args) if kind == "closed" else run_sample(*args)


def _motion(traj) -> tuple:
    ts = np.linspace(0.0, traj.t_motion, int(round(traj.t_motion * PLAN_RATE)) + 1)
    q, qd, qdd = traj.evaluate(ts)
    return ts, q, qd, qdd


def study(problem, samples: int, settings: sweep.SweepSettings | None = None, planner_settings=None,
          names=None, controller: str = "python", compiled: bool = True) -> dict:
    """Plan with every planner (or those in ``names``; "closed_loop" or "closed_loop_generated" for the closed
    loop), run every motion and the closed loop with ``controller`` (``closedloop.CONTROLLERS``; ``compiled``
    False: the generated one on CasADi's virtual machine) on every drawn machine, all on one cluster (the closed
    loops, the costliest tasks, first).

    Returns ``{"rows", "motions", "failed", "draws"}``: one row per (sample, planner) with the columns
    ``COLUMNS`` (the closed loop's planner is ``LABELS[controller]``), each planner's motion, and the planners
    that made none (with their message).
    """
    if not (isinstance(samples, int) and samples >= 1):
        raise ProblemError(f"--samples must be a whole number >= 1, got {samples!r}")
    drawn = draws(problem, samples)
    closed = names is None or any(label in names for label in LABELS.values())
    if controller not in LABELS:
        raise ProblemError(f"controller = {controller!r}: expected one of {', '.join(LABELS)}")
    if closed and controller == "generated" and generated_refusal(problem) is not None:
        raise ProblemError(f"the generated controller cannot run this problem: {generated_refusal(problem)}; "
                           "use --controller python")
    motions, specs, failed = {}, {}, {}
    open_names = None if names is None else tuple(n for n in names if n not in LABELS.values())
    for outcome in run_all(problem, planner_settings, open_names) if open_names != () else ():
        if outcome.success:
            motions[outcome.planner] = _motion(outcome.trajectory)
            specs[outcome.planner] = motion_spec(outcome)
        else:
            failed[outcome.planner] = outcome.message
    # the runs machine by machine (a drawn machine's model is built once for all its planners' runs; the
    # model cache holds 32), equal costs keep that order; the rows planner by planner
    runs = [(name, k) for k in range(samples) for name in specs]
    tasks = [("open", problem.source, specs[name], drawn[k]) for name, k in runs]
    costs = [TASK_COST["open"]] * len(runs)
    if closed:  # the closed loop on every drawn machine, with its own reproducible sensor noise
        seeds = sweep.task_seeds(problem.uncertainty["seed"] + 1, samples)
        tasks += [("closed", problem.source, v, s, controller, compiled) for v, s in zip(drawn, seeds)]
        costs += [TASK_COST[controller]] * samples
    done = sweep.run(run_task, tasks, settings, label="Monte Carlo runs", costs=costs)
    by_run = dict(zip(runs, done))
    results = [by_run[(name, k)] for name in specs for k in range(samples)] + done[len(runs):]
    labels = [name for name in specs for _ in drawn] + ([LABELS[controller]] * samples if closed else [])
    rows = []
    for k, (name, res) in enumerate(zip(labels, results)):
        values = drawn[k % samples]
        rows.append({"sample": k % samples, "planner": name, "mass": values["mass"],
                     "sling_length": values["sling_length"], "stiffness": values["stiffness"],
                     "damping": values["damping"], "swing_deg": math.degrees(values["swing"]), **res})
    return {"rows": rows, "motions": motions, "failed": failed, "draws": drawn}


def upper_bound(k: int, n: int, confidence: float = 0.95) -> float:
    """One-sided Clopper-Pearson upper bound of a probability seen k times in n trials."""
    import scipy.stats

    return 1.0 if k >= n else float(scipy.stats.beta.ppf(confidence, k + 1, n - k))


def summarize(rows: list[dict], u_min: float) -> list[dict]:
    """Per planner: P(lift-off), P(min u_s < u_min), P(aborted) and P(unsafe) (unsafe or overturned; with their
    95 % upper bounds), the 5th percentile of min u_s, and the median and 95th percentile of the residual
    swing [deg]."""
    out = []
    for name in dict.fromkeys(r["planner"] for r in rows):
        mine = [r for r in rows if r["planner"] == name]
        n = len(mine)
        us = np.array([r["min_us_dyn"] for r in mine])
        swing = np.array([r["residual_swing_deg"] for r in mine], dtype=float)
        aborted = sum(r.get("status") == "aborted" for r in mine)
        unsafe = sum(r.get("status") in ("unsafe", "overturned") for r in mine)
        out.append({"planner": name, "samples": n,
                    "p_liftoff": float(np.mean([r["liftoff_time"] > 0 for r in mine])),
                    "p_below_u_min": float(np.mean(us < u_min)), "us_p5": float(np.percentile(us, 5)),
                    "p_aborted": aborted / n, "p_aborted_95": upper_bound(aborted, n),
                    "p_unsafe": unsafe / n, "p_unsafe_95": upper_bound(unsafe, n),
                    "swing_median_deg": float(np.nanmedian(swing)),
                    "swing_p95_deg": float(np.nanpercentile(swing, 95))})
    return out


def write(result: dict, problem, out_dir) -> list[Path]:
    """samples.csv, summary.md, summary.json, one plan.csv per planner and the box plot, all or none."""
    from . import plots

    out = Path(out_dir)
    u_min = problem.plan.u_min if problem.plan.u_min is not None else 1.0
    summary = summarize(result["rows"], u_min)
    table = report.markdown_table(summary, [
        ("planner", "planner", ""), ("samples", "samples", "d"), ("p_liftoff", "P(lift-off)", ".2f"),
        ("p_below_u_min", f"P(min u_s < {u_min:g})", ".2f"), ("us_p5", "5th pct of min u_s", ".4f"),
        ("p_aborted", "P(aborted)", ".3f"), ("p_unsafe", "P(unsafe)", ".3f"),
        ("p_unsafe_95", "P(unsafe) 95 % bound", ".3f"),
        ("swing_median_deg", "median residual swing [deg]", ".3f"),
        ("swing_p95_deg", "95th pct residual swing [deg]", ".3f")])
    failed = "".join(f"\n- {name}: made no motion ({msg})" for name, msg in result["failed"].items())
    text = f"### {problem.name}: {len(result['draws'])} machines drawn from [uncertainty]\n\n{table}{failed}\n"
    written = [report.write_csv_rows(out / "samples.csv", result["rows"], list(COLUMNS)),
               report.write_atomic(out / "summary.md", text),
               report.write_json(out / "summary.json", {"problem": problem.name,
                                                         "source": report.source_from(out, problem.source),
                                                         "uncertainty": problem.uncertainty, "u_min": u_min,
                                                         "planners": summary, "failed": result["failed"]})]
    for name, (ts, q, qd, qdd) in result["motions"].items():
        cols = dict(zip(PLAN_COLUMNS, np.column_stack([ts, q, qd, qdd]).T))
        written.append(report.write_csv(out / name / "plan.csv", cols))
    written.append(plots.montecarlo(result["rows"], out / "robustness.png", u_min,
                                    f"{problem.name}: {len(result['draws'])} drawn machines"))
    return written
