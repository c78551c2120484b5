"""The main job: reproduce the paper's Figs. 4-7 and compare the planners with its quintic.

Writes results/paper/ and results/ocp/ and refreshes the README tables.
Usage: python scripts/reproduce_all.py
"""

import runpy
from pathlib import Path

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    for script in ("reproduce_paper.py", "plan_paper_scenarios.py"):
        print(f"== {script}")
        runpy.run_path(str(HERE / script), run_name="__main__")
