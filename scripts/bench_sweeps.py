"""Benchmark: the 4 x 4 load chart of problems/load_chart.toml on 2 dask workers and serially.

Writes results/bench/sweeps.json and the chart (of the parallel run) to results/chart/load_chart/.
Usage: PYTHONPATH=. python3 scripts/bench_sweeps.py [--workers 2]
"""

import argparse
from pathlib import Path

from swingfree.bench import bench_sweeps
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    out = bench_sweeps(ROOT / "problems" / "load_chart.toml", workers=args.workers,
                       out_dir=ROOT / "results" / "chart" / "load_chart")
    write_json(ROOT / "results" / "bench" / "sweeps.json", out)
    print({k: v for k, v in out.items() if k != "runs"})
