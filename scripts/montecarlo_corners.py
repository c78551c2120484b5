"""The closed loop on the corners of a robustness study's [uncertainty] box (issue #17: none unsafe).

Every combination of each drawn quantity at its box's low or high end (payload mass, sling length, tyre
stiffness and damping, initial swing: 2^5 = 32 machines), each as the study's true plant
(``montecarlo.drawn_problem``: its actuators, sling, gust and sensors), run by the same closed loop as the
study's rows (``montecarlo.run_closed_loop_sample``), with a sensor-noise seed per corner.

Writes results/robustness/<name>_corners.json and .md (one row per corner: the drawn values, status, min
u_s^dyn, residual swing, lift-off) and prints the count of each status.
Usage: python scripts/montecarlo_corners.py PROBLEM [--workers 2]
  e.g. python scripts/montecarlo_corners.py problems/robustness_limiter.toml
"""

import argparse
import itertools
import math
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from swingfree import montecarlo, sweep
from swingfree.problem import load_problem
from swingfree.report import markdown_table, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
QUANTITIES = ("mass", "sling_length", "stiffness", "damping", "swing")
COLUMNS = [("corner", "corner", "d"), ("mass_kg", "mass [kg]", ".0f"), ("sling_length", "sling [m]", ".3f"),
           ("stiffness", "stiffness [N/m]", ".3e"), ("damping", "damping [Ns/m]", ".0f"),
           ("swing_deg", "swing [deg]", ".1f"), ("status", "status", "s"), ("min_us_dyn", "min u_s^dyn", ".4f"),
           ("residual_swing_deg", "residual swing [deg]", ".3f"), ("liftoff_time", "lift-off [s]", ".2f")]


def corners(problem) -> list[dict]:
    """The box's corners as ``montecarlo.draws`` gives its samples: the actual values per quantity."""
    u, nominal = problem.uncertainty, montecarlo.nominal_values(problem)
    out = []
    for signs in itertools.product((-1.0, 1.0), repeat=len(QUANTITIES)):
        values = {k: v * (1.0 + s * u[k]) for (k, v), s in zip(nominal.items(), signs)}
        values["swing"] = problem.initial_swing + signs[-1] * u["swing"]
        out.append(values)
    return out


def run(args: tuple) -> dict:
    """One corner's closed loop: (problem path, corner index, values, seed) -> its row."""
    path, i, values, seed = args
    row = montecarlo.run_closed_loop_sample(path, values, seed)
    return {"corner": i, "mass_kg": values["mass"], **{k: values[k] for k in QUANTITIES[1:4]},
            "swing_deg": math.degrees(values["swing"]), **row}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    problem = load_problem(args.problem)
    boxes = corners(problem)
    seeds = sweep.task_seeds(problem.uncertainty["seed"] + 2, len(boxes))  # not the study's samples' seeds
    with ProcessPoolExecutor(args.workers) as pool:
        rows = list(pool.map(run, [(args.problem, i, v, s) for i, (v, s) in enumerate(zip(boxes, seeds))]))
    for r in rows:
        print(f"corner {r['corner']:2d}: {r['status']:9s} min u_s^dyn {r['min_us_dyn']:.4f}, residual swing "
              f"{r['residual_swing_deg']:.3f} deg, lift-off {r['liftoff_time']:.2f} s", flush=True)
    counts = dict(Counter(r["status"] for r in rows))
    print(counts)
    out = ROOT / "results" / "robustness" / f"{problem.name}_corners"
    write_json(out.with_suffix(".json"), {"problem": args.problem, "counts": counts, "rows": rows})
    write_atomic(out.with_suffix(".md"), f"# The closed loop on the {len(rows)} corners of {problem.name}'s "
                 f"[uncertainty] box\n\n`python3 scripts/montecarlo_corners.py {args.problem}`: {counts}\n\n"
                 + markdown_table(rows, COLUMNS) + "\n")


if __name__ == "__main__":
    main()
