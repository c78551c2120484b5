"""Command line: ``swingfree simulate|plan|compare|identify-tyres ...``.

Every failure the user can cause (bad problem file, unreachable point,
malformed CSV, infeasible plan) prints one clear line to stderr and exits
with status 2; no partial result file is left behind.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .errors import SwingfreeError


def _cmd_simulate(args) -> int:
    from . import metrics, plots, report
    from .problem import load_problem
    from .simulate import simulate
    from .trajectories import SampledTrajectory

    problem = load_problem(args.problem)
    if args.trajectory:
        traj = SampledTrajectory.from_csv(args.trajectory)
        t_end = max(problem.t_end, traj.t_motion)
        result = simulate(problem.model, traj, t_end, initial_swing=problem.initial_swing,
                          initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation)
    else:
        result = simulate(problem)
    summary = {"problem": problem.name, "trajectory": args.trajectory or "quintic", **metrics.summarize(result)}
    out = Path(args.out)
    report.write_csv(out / "timeseries.csv", result.columns())
    report.write_json(out / "summary.json", summary)
    if args.plots:
        plots.deformation_and_stability({problem.name: result}, out / "deformation_stability.png", problem.description)
        plots.stability_vs_height({problem.name: result}, out / "stability_vs_height.png", problem.description)
    _print_summary(summary)
    return 0


def _print_summary(summary: dict) -> None:
    print(f"min u_s^dyn     {summary['min_us_dyn']:.4f} at t = {summary['t_min_us_dyn']:.2f} s")
    print(f"min u_s^st      {summary['min_us_static']:.4f}")
    print(f"residual swing  {summary['residual_swing_deg']:.3f} deg (max {summary['max_swing_deg']:.2f} deg)")
    print(f"max dy_A        {summary['max_dy_A'] * 1e3:.2f} mm, lift-off {summary['liftoff_time']:.3f} s")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="swingfree", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("simulate", help="simulate a problem's quintic (or a given trajectory) on the full model")
    p.add_argument("problem", help="problem file (TOML), e.g. problems/paper_fig5b.toml")
    p.add_argument("--out", required=True, help="folder for summary.json and timeseries.csv")
    p.add_argument("--trajectory", help="CSV with columns t, theta2..4, theta2_d.., theta2_dd.. (rad) instead of the quintic")
    p.add_argument("--plots", action="store_true", help="also draw the paper-style figures")
    p.set_defaults(func=_cmd_simulate)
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
