"""Plan the lift tasks over terrain and obstacles; write results/tasks/, the README table and the README's GIF.

Usage: python scripts/plan_tasks.py
"""

from pathlib import Path

from swingfree.report import update_readme
from swingfree.study import animate, plan_tasks

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    out = ROOT / "results" / "tasks"
    rows = plan_tasks(ROOT / "problems", out)
    table = (out / "table.md").read_text()
    update_readme(ROOT / "README.md", "task-table", table)
    animate(out / "task_trench_to_bank", out / "task_trench_to_bank" / "motion.gif")
    print(table)
