"""Benchmark: wall time of simulating the Fig. 5b scenario (15 s) at the accuracy of the paper figures.

Writes results/bench/simulate.json. Usage: python scripts/bench_simulate.py [--repeat 7]
"""

import argparse
from pathlib import Path

from swingfree.bench import bench_simulate
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    out = bench_simulate(ROOT / "problems" / "paper_fig5b.toml", repeat=args.repeat)
    write_json(ROOT / "results" / "bench" / "simulate.json", out)
    print(out)
