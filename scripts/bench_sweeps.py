"""Benchmark: the 4 x 4 load chart of problems/load_chart.toml on 2 dask workers (its cells in task order, as
``swingfree chart`` runs them; and, unless --no-largest-first, largest expected cost first) and serially, one after
the other.

Writes results/bench/sweeps.json and the chart (of the task-order run) to results/chart/load_chart/.
Usage: python3 scripts/bench_sweeps.py [--workers 2] [--no-largest-first]   (about 3 min on an idle machine)
"""

import argparse
from pathlib import Path

from swingfree.bench import bench_sweeps
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--no-largest-first", action="store_true", help="skip the run scheduled largest cost first")
    args = ap.parse_args()
    out = bench_sweeps(ROOT / "problems" / "load_chart.toml", workers=args.workers,
                       out_dir=ROOT / "results" / "chart" / "load_chart", largest_first=not args.no_largest_first)
    write_json(ROOT / "results" / "bench" / "sweeps.json", out)
    print({k: v for k, v in out.items() if k != "runs"})
