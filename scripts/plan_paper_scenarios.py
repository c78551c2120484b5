"""Plan the four paper scenarios in 'paper' and 'line' modes; write results/ocp/ and the README table.

Usage: python scripts/plan_paper_scenarios.py
"""

from pathlib import Path

from swingfree.plan import DirectCollocation, PlannerSettings
from swingfree.report import update_readme
from swingfree.study import plan_paper_scenarios

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    # N = 80: at N = 60 the paper mode rides its floor between collocation points and re-simulates
    # up to 0.009 below its prediction (see the issue notes); N = 80 keeps every gap under 0.005
    settings = PlannerSettings(transcription=DirectCollocation(N=80))
    rows = plan_paper_scenarios(ROOT / "problems", ROOT / "results" / "ocp", settings=settings)
    table = (ROOT / "results" / "ocp" / "table.md").read_text()
    update_readme(ROOT / "README.md", "ocp-table", table)
    print(table)
