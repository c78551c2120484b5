"""Command line: ``swingfree simulate|plan|compare|closed-loop|export-controller|animate|load-chart|robustness|``
``identify-tyres``.

Every failure the user can cause (bad problem file, unreachable point,
malformed CSV, infeasible plan) prints one clear line to stderr and exits
with status 2; no partial result file is left behind.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from . import cliargs
from .errors import SwingfreeError


def _cmd_simulate(args) -> int:
    from . import metrics, report
    from .problem import load_problem
    from .simulate import simulate
    from .study import clearance_of
    from .trajectories import SampledTrajectory

    problem = load_problem(args.problem)
    if problem.machine == "slewing":
        return _slewing_simulate(args, problem)
    if problem.hydraulics is not None:  # the hydraulic plant (issue 18): cylinders, valves, pump, reliefs
        from .hydroplant import simulate_problem

        traj = SampledTrajectory.from_csv(args.trajectory) if args.trajectory else None
        result = simulate_problem(problem, traj)
    elif args.trajectory:
        traj = SampledTrajectory.from_csv(args.trajectory)
        t_end = max(problem.t_end, traj.t_motion)
        result = simulate(problem.model, traj, t_end, initial_swing=problem.initial_swing,
                          initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation,
                          events=problem.events)
    else:
        result = simulate(problem)
    summary = {"problem": problem.name, "source": report.source_from(args.out, problem.source),
               "trajectory": args.trajectory or "quintic",
               **metrics.summarize(result).as_dict(), **clearance_of(problem, result),
               **metrics.hydraulic_summary(result, problem.hydraulics)}
    out = Path(args.out)
    report.write_csv(out / "timeseries.csv", result.columns())
    report.write_json(out / "summary.json", summary)
    if args.plots:
        from . import plots

        plots.deformation_and_stability({problem.name: result}, out / "deformation_stability.png", problem.description)
        plots.stability_vs_height({problem.name: result}, out / "stability_vs_height.png", problem.description)
    _print_summary(summary)
    _maybe_animate(args, out)
    return 0


def _slewing_simulate(args, problem) -> int:
    from .slewing.study import simulate_to

    for flag, given in (("--trajectory", args.trajectory), ("--plots", args.plots), ("--animate", args.animate)):
        if given:
            raise SwingfreeError(f"simulate {flag} runs the planar machine only; {problem.source or problem.name} "
                                 "has [machine] model = 'slewing'")
    simulate_to(problem, args.out)
    return 0


def _slewing_plan(args, problem) -> int:
    from .plan import SolverOptions
    from .slewing.ocp import SlewingPlanSettings
    from .slewing.study import plan_to

    for flag, given in (("--mode", args.mode), ("--free-time", args.free_time), ("--dphi-deg", args.dphi_deg),
                        ("--robust-sling", args.robust_sling), ("--robust-mass", args.robust_mass),
                        ("--plots", args.plots), ("--animate", args.animate)):
        if given:
            raise SwingfreeError(f"plan {flag} is for the planar machine only; {problem.source or problem.name} "
                                 "has [machine] model = 'slewing'")
    n = 40 if args.N is None else args.N
    settings = SlewingPlanSettings(N=n, degree=args.degree, solver=SolverOptions(max_iter=500))
    plan_to(problem, args.out, settings, u_min=args.u_min)
    return 0


def _refuse_slewing(problem, what: str) -> None:
    """A one-line refusal (exit 2) of a command that does not run the slewing machine yet."""
    if problem.machine == "slewing":
        raise SwingfreeError(f"{what} does not run the slewing machine yet (issue 20): "
                             f"{problem.source or problem.name} has [machine] model = 'slewing'")


def _maybe_animate(args, out) -> None:
    if getattr(args, "animate", False):
        from .study import animate

        print(f"animation       {animate(out, Path(out) / 'motion.gif')}")


def _cmd_animate(args) -> int:
    import json

    from .study import animate

    meta = [Path(args.result) / n for n in ("summary.json", "run.json") if (Path(args.result) / n).is_file()]
    if meta and json.loads(meta[0].read_text()).get("machine") == "slewing":
        from .slewing.study import animate_result

        print(f"written to {animate_result(args.result, args.out, fps=args.fps)}")
        return 0

    print(f"written to {animate(args.result, args.out, fps=args.fps)}")
    return 0


def _print_hydraulics(summary: dict) -> None:
    """The cylinders' peak pressures and the pump's peak flow and demand (with [hydraulics] only)."""
    for name, peak in summary.get("peak_pressure_MPa", {}).items():
        print(f"peak p {name:7s} {peak['value']:.1f} MPa ({peak['side']}, relief {peak['relief']:g}) "
              f"at t = {peak['t']:.2f} s")
    for key, label in (("peak_pump_flow_l_min", "peak pump flow "), ("peak_pump_demand_l_min", "peak valve dem.")):
        if key in summary:
            flow = summary[key]
            print(f"{label} {flow['value']:.0f} l/min (pump {flow['pump']:g}) at t = {flow['t']:.2f} s")


def _print_summary(summary: dict) -> None:
    if summary.get("overturned"):
        print(f"OVERTURNED      the machine tipped over: the run stopped at t = {summary['t_end']:.2f} s")
    print(f"min u_s^dyn     {summary['min_us_dyn']:.4f} at t = {summary['t_min_us_dyn']:.2f} s")
    print(f"min u_s^st      {summary['min_us_static']:.4f}")
    print(f"residual swing  {summary['residual_swing_deg']:.3f} deg (max {summary['max_swing_deg']:.2f} deg)")
    print(f"max dy_A        {summary['max_dy_A'] * 1e3:.2f} mm, lift-off {summary['liftoff_time']:.3f} s")
    _print_hydraulics(summary)
    if "min_clearance_m" in summary:
        print(f"min clearance   {summary['min_clearance_m']:.3f} m ({summary['clearance_at']}, "
              f"t = {summary['t_min_clearance']:.2f} s)")
    for r in summary.get("robust", []):
        what = f"sling {r['sling_length_error']:+.0%}" if r["sling_length_error"] else f"mass {r['mass_error']:+.0%}"
        print(f"{what:15s} residual swing {r['residual_swing_deg']:.3f} deg, min u_s^dyn {r['min_us_dyn']:.4f}")


def _cmd_plan(args) -> int:

    from .plan import DirectCollocation, PlannerSettings, SolverOptions
    from .plan.registry import plan_problem
    from .problem import load_problem
    from .study import write_plan

    problem = load_problem(args.problem)
    if problem.machine == "slewing":
        return _slewing_plan(args, problem)
    changes = {}
    if args.u_min is not None:
        changes["u_min"] = args.u_min
    if args.dphi_deg is not None:
        changes["dphi"] = math.radians(args.dphi_deg)
    robust = () if args.robust_sling is None else tuple(args.robust_sling)
    mass = () if args.robust_mass is None else tuple(args.robust_mass)
    settings = PlannerSettings(transcription=DirectCollocation(N=60 if args.N is None else args.N, degree=args.degree),
                               solver=SolverOptions(solver=args.solver), robust_sling=robust, robust_mass=mass)
    plan = plan_problem(problem, mode=args.mode, free_time=args.free_time or None, settings=settings, **changes)
    s = plan.solver
    print(f"status          {plan.status.value}: {plan.message}")
    print(f"solver          {s.return_status}, {s.iterations} iterations, build {s.build_time:.1f} s, "
          f"solve {s.solve_time:.2f} s")
    if not plan.success:
        raise PlanFailed(f"plan failed ({plan.status.value}): {plan.message}; suggestion: {plan.suggestion}")
    quintic = None
    if problem.hydraulics is not None:  # the paper's quintic on the hydraulic plant too
        from .hydroplant import simulate_problem

        quintic = simulate_problem(problem)
    summary = write_plan(args.out, problem, plan, quintic, figures=args.plots)
    print(f"t_f             {plan.t_f:.3f} s; z = {plan.z:.4f}, ceiling {plan.ceiling:.4f}")
    _print_summary(summary)
    q = summary["quintic"]
    print(f"quintic         min u_s^dyn {q['min_us_dyn']:.4f}, residual swing {q['residual_swing_deg']:.3f} deg"
          + (f", min clearance {q['min_clearance_m']:.3f} m ({q['clearance_at']})" if "min_clearance_m" in q else ""))
    _maybe_animate(args, args.out)
    return 0


def _cmd_identify(args) -> int:
    import json

    from . import identify, report

    ts, ax, ay = identify.read_accelerometer_csv(args.data)
    res = identify.identify(ts, ax, ay, mass=args.mass, inertia=args.inertia, la=args.la, lb=args.lb,
                            x_m=args.xm, y_m=args.ym)
    if args.plot:
        from . import plots
        plots.free_decay(res.ts, res.heave, res.fit(res.ts - res.ts[0]), args.plot, f"R^2 = {res.fit.r2:.3f}")
    if args.json:
        print(json.dumps(report._jsonable(res.as_dict())))
        return 0
    print(" k   A_k [m/s^2]   B_k [1/s]   omega_dk [rad/s]   psi_k [rad]")
    for i, m in enumerate(res.as_dict()["modes"], 1):
        print(f" {i}   {m['A']:11.4f}   {m['B']:9.4f}   {m['omega_d']:16.4f}   {m['psi']:11.4f}")
    print(f"R^2 = {res.fit.r2:.4f}")
    print("j   a_j measured    a_j model (23)")
    for j, (e, t) in enumerate(zip(res.coefficients_measured, res.coefficients_model)):
        print(f"{j}   {e:14.6g}  {t:14.6g}")
    print(f"k = {res.k / 1e3:.1f} kN/m")
    print(f"b = {res.b:.0f} Ns/m")
    return 0


def _cmd_compare(args) -> int:
    from .problem import load_problem
    from .study import compare

    problem = load_problem(args.problem)
    if problem.machine == "slewing":
        from .slewing.compare import compare_command

        return compare_command(args, problem)
    out = args.out or f"results/compare/{problem.name}"
    rows = compare(problem, out, robustness=not args.no_robustness)
    for row in rows:
        if row["status"] != "failed":
            print(f"{row['planner']:18s} t_f {row['duration']:6.2f} s  min u_s {row['min_us_dyn']:.4f}  "
                  f"residual swing {row['residual_swing_deg']:.3f} deg  lift-off {row['liftoff_time']:.2f} s")
        else:
            print(f"{row['planner']:18s} failed: {row['note']}")
    print(f"written to {out}/table.md")
    _maybe_animate(args, out)
    return 0


def _cmd_load_chart(args) -> int:
    from .chart import build_chart, ratio_ranges, write_chart
    from .sweep import SweepSettings

    chart = build_chart(args.problem, SweepSettings(workers=args.workers, scheduler=args.scheduler))
    print("radius [m]  height [m]  slew [deg]  static [kg]  quintic [kg]  planned [kg]  note")
    for r in chart["rows"]:
        kg = [("" if r.get(k) is None else f"{r[k]:.0f}")
              for k in ("rated_static_kg", "rated_quintic_kg", "rated_planned_kg")]
        print(f"{r['radius_m']:10g}  {r['height_m']:10g}  {r['slew_deg']:10g}  {kg[0]:>11}  {kg[1]:>12}  {kg[2]:>12}  "
              f"{r['note']}")
    for q in ratio_ranges(chart["rows"]):
        print(f"slewed {q['slew_deg']:g} deg / over front ({q['rating']} rated): {q['min']:.3f} to {q['max']:.3f} "
              f"over {q['cells']} cells, below in {q['below']}")
    paths = write_chart(chart, args.out)
    print(f"{len(chart['rows'])} cells in {chart['wall_s']:.1f} s; written to " + ", ".join(str(p) for p in paths))
    return 0


def _cmd_robustness(args) -> int:
    from .montecarlo import study, summarize, write
    from .problem import load_problem
    from .sweep import SweepSettings

    problem = load_problem(args.problem)
    _refuse_slewing(problem, "robustness")
    result = study(problem, args.samples, SweepSettings(workers=args.workers, scheduler=args.scheduler),
                   controller=args.controller)
    u_min = problem.plan.u_min if problem.plan.u_min is not None else 1.0
    table = summarize(result["rows"], u_min)
    w = max([18, *(len(s["planner"]) for s in table), *(len(n) for n in result["failed"])])
    print(f"{'planner':{w}s}  P(lift-off)  P(u_s < {u_min:g})  5% min u_s  median / 95% residual swing [deg]")
    for s in table:
        print(f"{s['planner']:{w}s}  {s['p_liftoff']:11.2f}  {s['p_below_u_min']:13.2f}  {s['us_p5']:10.4f}  "
              f"{s['swing_median_deg']:.3f} / {s['swing_p95_deg']:.3f}")
    for name, message in result["failed"].items():
        print(f"{name:{w}s}  made no motion: {message}")
    write(result, problem, args.out)
    print(f"written to {args.out}/samples.csv, summary.md, robustness.png")
    return 0


def _cmd_closed_loop(args) -> int:
    from .closedloop import STATUSES, choose_controller
    from .loopstudy import closed_loop_study
    from .problem import load_problem

    problem = load_problem(args.problem)
    _refuse_slewing(problem, "closed-loop")
    controller = choose_controller(problem, args.controller)
    s = closed_loop_study(problem, args.out, controller, seed=args.seed, robust_plan=not args.no_robust)
    print(f"status          {s['status']}" + (f": {s['message']}" if s["message"] else ""))
    print(f"min u_s^dyn     {s['min_us_dyn']:.4f} at t = {s['t_min_us_dyn']:.2f} s")
    print(f"residual swing  {s['residual_swing_deg']:.4f} deg")
    print(f"max dy_A        {s['max_dy_A'] * 1e3:.2f} mm, lift-off {s['liftoff_time']:.3f} s")
    _print_hydraulics(s)
    print(f"updates         {s['updates']}: {s['update_ms_median']:.1f} ms median, {s['update_ms_p99']:.1f} ms p99, "
          f"{s['update_ms_max']:.1f} ms max, {s['overruns']} overruns")
    e = s["estimates"]
    print(f"estimates       sling {e['sling_length']:.4f} m, mass {e['mass']:.1f} kg, "
          f"sensor bias {e['sensor_bias_deg']:.3f} deg, lag {e['actuator_lag_s']:.3f} s")
    print(f"written to {args.out}/summary.json, executed.csv, commanded.csv, table.md")
    return STATUSES[s["status"]]


def _cmd_export_controller(args) -> int:
    from .control.export import export_controller
    from .problem import load_problem

    problem = load_problem(args.problem)
    _refuse_slewing(problem, "export-controller")
    if problem.hydraulics is not None:  # (its QP has no cylinder rows: it would drop them silently)
        raise SwingfreeError(f"export-controller does not generate the cylinders' rows yet: "
                             f"{problem.source or problem.name} has a [hydraulics] section")
    s = export_controller(problem, args.out)
    print(f"recorded run    {s['status']}: {s['updates']} updates, residual swing {s['residual_swing_deg']:.4f} deg, "
          f"min u_s^dyn {s['min_us_dyn']:.4f}")
    print(f"written to {args.out}/: {', '.join(s['files'])}; build with {args.out}/build.sh, run "
          "./run_controller measurements.csv commands.csv")
    return 0


class PlanFailed(SwingfreeError):
    """The planner returned a non-success status."""


class _Parser(argparse.ArgumentParser):
    """argparse, but a usage error is one line naming the option (exit status 2)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message}\n")


def _controller_option(p) -> None:
    """--controller of a command that runs the closed loop (``closedloop.CONTROLLERS``)."""
    p.add_argument("--controller", choices=("python", "generated"), default="python",
                   help="the closed loop's controller: python (default) or generated (its update one compiled "
                        "CasADi Function; no load sensor, [hydraulics] or slewing machine)")


def _cluster_options(p) -> None:
    """--workers and --scheduler of a command that runs its tasks on dask.distributed."""
    p.add_argument("--workers", type=cliargs.whole(1, 256),
                   help="local worker processes (default: one per core; 1: no cluster)")
    p.add_argument("--scheduler", help="address of a running dask scheduler, e.g. tcp://127.0.0.1:8786")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="swingfree", description="Swing-free, tip-safe lifting motions for hydraulic excavators used as cranes.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser("simulate", help="simulate a problem's quintic (or a given trajectory) on the full model")
    p.add_argument("problem", type=cliargs.existing_file, help="problem file (TOML), e.g. problems/paper_fig5b.toml")
    p.add_argument("--out", required=True, type=cliargs.folder, help="folder for summary.json and timeseries.csv")
    p.add_argument("--trajectory", type=cliargs.existing_file,
                   help="CSV with columns t, theta2..4, theta2_d.., theta2_dd.. (rad) instead of the quintic")
    p.add_argument("--plots", action="store_true", help="also draw the paper-style figures")
    p.add_argument("--animate", action="store_true", help="also write motion.gif")
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser("plan", help="plan a swing-free, tip-safe motion by optimal control and verify it")
    p.add_argument("problem", type=cliargs.existing_file, help="problem file (TOML)")
    p.add_argument("--out", required=True, type=cliargs.folder,
                   help="folder for plan.csv, summary.json (and with --plots the comparison figures)")
    p.add_argument("--plots", action="store_true",
                   help="also draw comparison.png, joints.png and stability_vs_height.png (about 1 s)")
    p.add_argument("--mode", choices=["paper", "line", "corridor", "free"],
                   help="path freedom (default: the problem's [plan] mode)")
    p.add_argument("--free-time", action="store_true", help="minimise the duration (needs u_min)")
    p.add_argument("--u-min", type=cliargs.number(0.0, 10.0, lo_open=True, what="a floor in (0, 10]"),
                   help="floor on u_s^dyn (default: the problem's [plan] u_min)")
    p.add_argument("--dphi-deg", type=cliargs.number(0.0, 90.0, what="an angle in [0, 90] deg"),
                   help="bucket angle freedom +- [deg]")
    p.add_argument("--N", type=cliargs.whole(2, 2000),
                   help="collocation intervals (default 60; 40 for a slewing problem)")
    p.add_argument("--degree", type=cliargs.whole(3, 9), default=3, help="collocation degree (default 3)")
    p.add_argument("--solver", default="ipopt", choices=["ipopt"], help="NLP solver")
    p.add_argument("--robust-sling", type=cliargs.error_list, metavar="E1,E2",
                   help="relative sling-length errors the plan must also bring to rest, e.g. -0.2,0.2 "
                        "(default: the problem's [plan] robust_sling)")
    p.add_argument("--animate", action="store_true", help="also write motion.gif (the quintic and the plan)")
    p.add_argument("--robust-mass", type=cliargs.error_list, metavar="E1,E2",
                   help="relative payload-mass errors the plan must also hold (floor, supports, rest), "
                        "e.g. -0.15,0.15 (default: the problem's [plan] robust_mass)")
    p.set_defaults(func=_cmd_plan)

    p = sub.add_parser("compare", help="run every planner on a problem and compare them on the full model")
    p.add_argument("problem", type=cliargs.existing_file, help="problem file (TOML)")
    p.add_argument("--out", type=cliargs.folder, help="folder (default results/compare/<scenario>)")
    p.add_argument("--no-robustness", action="store_true", help="skip the sling-length robustness study")
    p.add_argument("--animate", action="store_true", help="also write motion.gif (the quintic and the OCP plan)")
    p.set_defaults(func=_cmd_compare)

    p = sub.add_parser("animate", help="a GIF of a simulate, plan or compare result folder")
    p.add_argument("result", help="the --out folder of swingfree simulate, plan or compare")
    p.add_argument("--out", required=True, type=cliargs.gif, help="the GIF to write, e.g. motion.gif")
    p.add_argument("--fps", type=cliargs.number(1.0, 50.0, what="frames per second in [1, 50]"), default=10.0,
                   help="frames per second (default 10)")
    p.set_defaults(func=_cmd_animate)

    p = sub.add_parser("load-chart", help="rated loads over the problem's [chart] grid: static, quintic and planned")
    p.add_argument("problem", type=cliargs.existing_file,
                   help="problem file (TOML) with a [chart] section, e.g. problems/load_chart.toml")
    p.add_argument("--out", required=True, type=cliargs.folder, help="folder for chart.csv, chart.md and chart.png")
    _cluster_options(p)
    p.set_defaults(func=_cmd_load_chart)

    p = sub.add_parser("robustness", help="every planner's motion on machines drawn from the problem's [uncertainty]")
    p.add_argument("problem", type=cliargs.existing_file, help="problem file (TOML) with an [uncertainty] section")
    p.add_argument("--samples", type=cliargs.whole(1, 100000), required=True, help="machines to draw")
    p.add_argument("--out", required=True, type=cliargs.folder, help="folder for samples.csv, summary.md and the plot")
    _cluster_options(p)
    _controller_option(p)
    p.set_defaults(func=_cmd_robustness)
    p = sub.add_parser("closed-loop", help="run the controller on the problem's [plant] and compare it with the "
                                          "open-loop motions")
    p.add_argument("problem", type=cliargs.existing_file,
                   help="problem file (TOML) with [plant], [disturbance], [sensors]")
    p.add_argument("--out", required=True, type=cliargs.folder,
                   help="folder for summary.json, executed.csv, commanded.csv, table.csv/md, estimates.csv and "
                        "closed_loop.png; exit status 0 ok, 3 aborted, 4 unsafe or overturned, 5 plant or "
                        "controller failed, 2 bad input")
    p.add_argument("--seed", type=cliargs.whole(0, 2**32 - 1), default=None,
                   help="seed of the sensor noise (default: the [sensors] seed)")
    p.add_argument("--no-robust", action="store_true", help="skip the robust plan's row of the table (it is slow)")
    _controller_option(p)
    p.set_defaults(func=_cmd_closed_loop)

    p = sub.add_parser("export-controller", help="the closed-loop controller as generated C: sources, header, a loop "
                                                "program, build.sh and a recorded run's measurements")
    p.add_argument("problem", type=cliargs.existing_file,
                   help="problem file (TOML); its [sensors] set the rate and delay")
    p.add_argument("--out", required=True, type=cliargs.folder,
                   help="folder for sf_controller.c/.h, sf_controller_data.h, "
                   "run_controller.c, build.sh, measurements.csv, commands_python.csv (replaced if it is an export)")
    p.set_defaults(func=_cmd_export_controller)

    p = sub.add_parser("identify-tyres", help="tyre stiffness and damping from a free-decay accelerometer record")
    positive = cliargs.number(0.0, lo_open=True, what="a finite number > 0")
    p.add_argument("data", type=cliargs.existing_file, help="CSV with columns t, a_x, a_y (s, m/s^2)")
    p.add_argument("--mass", type=positive, required=True, help="mass of machine and fixed arm m [kg]")
    p.add_argument("--inertia", type=positive, required=True, help="inertia about the mass centre J [kg m^2]")
    p.add_argument("--la", type=positive, required=True, help="distance from the mass centre to support A [m]")
    p.add_argument("--lb", type=positive, required=True, help="distance from the mass centre to support B [m]")
    p.add_argument("--xm", type=cliargs.number(what="a finite number"), required=True,
                   help="accelerometer x_M relative to the mass centre [m]")
    p.add_argument("--ym", type=cliargs.number(what="a finite number"), required=True,
                   help="accelerometer y_M relative to the mass centre [m], not 0")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", type=cliargs.png, help="PNG of measured vs fitted s_dd")
    p.set_defaults(func=_cmd_identify)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except SwingfreeError as exc:
        print(f"swingfree: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
