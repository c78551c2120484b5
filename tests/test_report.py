"""The writers behind the README tables and the result files."""

import json
import math

from swingfree.report import markdown_table, update_readme, write_json


def test_markdown_table_formats_numbers_and_leaves_missing_cells_empty():
    rows = [{"name": "a", "x": 1.23456, "n": 3}, {"name": "b", "x": float("nan")}, {"name": "c", "x": "n/a"}]
    text = markdown_table(rows, [("name", "name", ""), ("x", "x [m]", ".2f"), ("n", "count", "d")])
    assert text.splitlines() == ["| name | x [m] | count |", "|---|---|---|", "| a | 1.23 | 3 |",
                                 "| b | nan |  |", "| c | n/a |  |"]


def test_update_readme_replaces_only_its_section(tmp_path):
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- t:start -->\nold\n<!-- t:end -->\nafter\n<!-- u:start -->\nkeep\n<!-- u:end -->\n")
    assert update_readme(readme, "t", "| new |\n")
    assert readme.read_text() == ("intro\n<!-- t:start -->\n| new |\n<!-- t:end -->\nafter\n"
                                  "<!-- u:start -->\nkeep\n<!-- u:end -->\n")
    before = readme.read_text()
    assert not update_readme(readme, "missing", "x") and readme.read_text() == before
    assert not update_readme(tmp_path / "nope.md", "t", "x")


def test_json_writes_non_finite_values_as_null(tmp_path):
    path = write_json(tmp_path / "a" / "s.json", {"x": math.inf, "y": (1, 2.5), "z": float("nan")})
    assert json.loads(path.read_text()) == {"x": None, "y": [1, 2.5], "z": None}


def test_written_files_are_readable_by_everyone(tmp_path):
    import os
    import stat

    from swingfree.report import write_atomic

    path = write_atomic(tmp_path / "x.txt", "data")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
