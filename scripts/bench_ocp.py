"""Benchmark: planner build, cold solve and warm re-plan on the Fig. 5b scenario (line mode, N = 60).

Writes results/bench/ocp.json. Usage: python scripts/bench_ocp.py
"""

from pathlib import Path

from swingfree.bench import bench_ocp
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    out = bench_ocp(ROOT / "problems" / "paper_fig5b.toml")
    write_json(ROOT / "results" / "bench" / "ocp.json", out)
    print(out)
