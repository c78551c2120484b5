"""Reading numeric CSV columns with errors that name the file and the column."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np


def read_columns(path: str | Path, columns, error: type[Exception], what: str = "file") -> np.ndarray:
    """The named ``columns`` of a CSV file as a (N, len(columns)) float array.

    Raises ``error`` with the file, the missing columns or the bad value named.
    """
    path = Path(path)
    try:
        with path.open(newline="") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from exc
    if not rows:
        raise error(f"{what} {path} has no data rows")
    missing = [c for c in columns if c not in rows[0]]
    if missing:
        raise error(f"{what} {path} lacks column(s) {missing}; required: {list(columns)}, has {list(rows[0])}")
    try:
        return np.array([[float(r[c]) for c in columns] for r in rows])
    except (TypeError, ValueError) as exc:
        raise error(f"{what} {path}: non-numeric value ({exc})") from exc
