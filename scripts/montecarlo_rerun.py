"""Re-run chosen machines of a robustness study's closed loop, one by one, with the study's own draws and seeds.

What a change of the controller does to the machines a study found unsafe, in minutes instead of the whole
study's half hour: the same drawn machine (``montecarlo.draws``), the same noise seed
(``sweep.task_seeds(seed + 1, samples)``), the same closed loop (``closedloop.run_closed_loop``), so a sample
re-run on unchanged code gives the study's row.

Usage: python scripts/montecarlo_rerun.py PROBLEM SAMPLES [--samples N] [--workers W]
  e.g. python scripts/montecarlo_rerun.py problems/robustness_limiter.toml 15,123,208
"""

import argparse
from concurrent.futures import ProcessPoolExecutor

from swingfree import montecarlo, sweep
from swingfree.problem import load_problem


def rerun(args: tuple) -> dict:
    """One drawn machine's closed loop: (problem path, sample index, study size) -> its row and lift-off time."""
    path, i, samples = args
    problem = load_problem(path)
    values = montecarlo.draws(problem, samples)[i]
    seed = sweep.task_seeds(problem.uncertainty["seed"] + 1, samples)[i]
    row = montecarlo.run_closed_loop_sample(path, values, seed)
    return {"sample": i, "mass_error": values["mass"] / problem.model.params.m5 - 1.0, **row}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("problem")
    parser.add_argument("ids", help="comma-separated sample indices, e.g. 15,123,208")
    parser.add_argument("--samples", type=int, default=300, help="the study's --samples (its draws depend on it)")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    ids = [int(v) for v in args.ids.split(",")]
    with ProcessPoolExecutor(args.workers) as pool:
        for row in pool.map(rerun, [(args.problem, i, args.samples) for i in ids]):
            print(f"sample {row['sample']:3d} payload {row['mass_error']:+.1%}: {row['status']:9s} "
                  f"min u_s^dyn {row['min_us_dyn']:.4f}, residual swing {row['residual_swing_deg']:.3f} deg, "
                  f"lift-off {row['liftoff_time']:.2f} s", flush=True)


if __name__ == "__main__":
    main()
