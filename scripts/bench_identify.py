"""Benchmark: recovery of k and b from simulated, noisy free decays (20 seeds, R^2 ~ 0.97).

Writes results/bench/identify.json. Usage: python scripts/bench_identify.py
"""

from pathlib import Path

from swingfree.bench import bench_identify
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    out = bench_identify()
    write_json(ROOT / "results" / "bench" / "identify.json", out)
    print(out)
