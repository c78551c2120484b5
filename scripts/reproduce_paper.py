"""Reproduce the seed paper's Figs. 4-7 into results/paper/ and its findings table into the README.

Usage: python scripts/reproduce_paper.py
"""

from pathlib import Path

from swingfree.paper import reproduce
from swingfree.report import update_readme

ROOT = Path(__file__).resolve().parents[1]

if __name__ == "__main__":
    out = reproduce(ROOT / "problems", ROOT / "results" / "paper")
    update_readme(ROOT / "README.md", "paper-findings", out["table"])
    print(out["table"])
