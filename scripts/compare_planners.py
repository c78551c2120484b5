"""Compare every planner (quintic, TOPP-RA, ZV/ZVD/EI, OCP) on the paper scenarios; results/compare/.

Usage: python scripts/compare_planners.py [scenario ...]   (default: paper_fig5a paper_fig5b paper_fig7)
"""

import sys
from pathlib import Path

from swingfree.plan import DirectCollocation, PlannerSettings
from swingfree.problem import load_problem
from swingfree.report import update_readme, write_atomic
from swingfree.study import compare

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    names = sys.argv[1:] or ["paper_fig5a", "paper_fig5b", "paper_fig7"]
    settings = PlannerSettings(transcription=DirectCollocation(N=80))
    tables = []
    for name in names:
        out = ROOT / "results" / "compare" / name
        compare(load_problem(ROOT / "problems" / f"{name}.toml"), out, ocp_settings=settings)
        tables.append((out / "table.md").read_text())
    text = "\n".join(tables)
    write_atomic(ROOT / "results" / "compare" / "tables.md", text)
    update_readme(ROOT / "README.md", "compare-table", text)
    print(text)
