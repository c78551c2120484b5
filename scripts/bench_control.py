"""Benchmark: wall time of each closed-loop control update on the two closed-loop example problems.

Writes results/bench/control.json. Usage: python scripts/bench_control.py [repeat]
"""

import sys
from pathlib import Path

from swingfree.bench import bench_control
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    repeat = int(sys.argv[1]) if len(sys.argv) > 1 else 3
    problems = [ROOT / "problems" / f"{name}.toml" for name in ("closed_loop_fig5b", "closed_loop_heavy")]
    out = bench_control(problems, repeat)
    write_json(ROOT / "results" / "bench" / "control.json", out)
    for name, r in out["problems"].items():
        print(f"{name}: {r['updates']} updates, median {r['update_ms_median']:.1f} ms, "
              f"p95 {r['update_ms_p95']:.1f} ms, "
              f"max {r['update_ms_max']:.1f} ms (QP median {r['qp_ms_median']:.1f} ms; limiter median "
              f"{r.get('limiter_ms_median', float('nan')):.2f}, p95 {r.get('limiter_ms_p95', float('nan')):.2f}, "
              f"max {r.get('limiter_ms_max', float('nan')):.2f} ms)")
