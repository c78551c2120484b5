"""The main job: reproduce the paper's Figs. 4-10 and compare the planners with its quintic.

Writes results/paper/, results/ocp/, results/compare/ and results/tasks/ and refreshes the README tables.
Usage: python scripts/reproduce_all.py
"""

import runpy
from pathlib import Path

from tqdm import tqdm

HERE = Path(__file__).resolve().parent

if __name__ == "__main__":
    scripts = ("reproduce_paper.py", "plan_paper_scenarios.py", "compare_planners.py", "plan_tasks.py")
    for script in tqdm(scripts, desc="reproduce_all", unit="study"):
        tqdm.write(f"== {script}")
        runpy.run_path(str(HERE / script), run_name="__main__")
