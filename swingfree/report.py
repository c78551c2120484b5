"""Writing results: atomic files (temporary file, then rename), JSON summaries, CSV tables."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

_UMASK = os.umask(0)
os.umask(_UMASK)  # read once: the process's file-creation mask


def write_atomic(path: str | Path, data: str | bytes) -> Path:
    """Write ``data`` to ``path`` through a temporary file in the same folder, then rename.

    A reader never sees a half-written file, and a failure leaves no file behind.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp makes the file private; results are for everyone to read
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _jsonable(value):
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def source_from(out_dir: str | Path, source: str | None) -> str | None:
    """The problem file ``source`` as a path relative to the result folder ``out_dir`` (portable)."""
    if source is None:
        return None
    return os.path.relpath(Path(source).resolve(), Path(out_dir).resolve())


def source_of(meta: str | Path, source: str | None) -> Path | None:
    """The problem file named by ``source`` in the result file ``meta`` (relative to its folder)."""
    if not source:
        return None
    path = Path(source)
    return path if path.is_absolute() else Path(meta).parent / path


def write_json(path: str | Path, obj) -> Path:
    """Atomically write ``obj`` as indented JSON (numpy values converted, non-finite as null)."""
    return write_atomic(path, json.dumps(_jsonable(obj), indent=2) + "\n")


def csv_text(columns: dict) -> str:
    """CSV text of equally long columns, name -> (N,) array.

    Each value is written as the shortest text that reads back as the same double (``repr``, at most 17
    significant digits): a plan re-read from its plan.csv is the plan's own samples, bit for bit (rounded to
    10 digits, the rounding was noise in the samples' jerk that an integrator paid for in steps).
    """
    names = list(columns)
    data = np.column_stack([np.asarray(columns[n], dtype=float) for n in names])
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    writer.writerows([[repr(v) for v in row] for row in data.tolist()])
    return buf.getvalue()


def write_csv(path: str | Path, columns: dict) -> Path:
    """Atomically write columns (name -> (N,) array) as CSV."""
    return write_atomic(path, csv_text(columns))


def write_csv_rows(path: str | Path, rows: list[dict], columns: list[str]) -> Path:
    """Atomically write dict rows as CSV with the given columns (missing values empty)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow(["" if row.get(c) is None else (f"{row[c]:.10g}" if isinstance(row[c], float) else row[c])
                         for c in columns])
    return write_atomic(path, buf.getvalue())


def markdown_table(rows: list[dict], columns: list[tuple[str, str, str]]) -> str:
    """Markdown table of ``rows``; ``columns`` are (key, header, format spec)."""
    head = "| " + " | ".join(h for _, h, _ in columns) + " |"
    rule = "|" + "|".join("---" for _ in columns) + "|"
    lines = [head, rule]
    for row in rows:
        cells = []
        for key, _, fmt in columns:
            v = row.get(key, "")
            cells.append(format(v, fmt) if isinstance(v, (int, float)) and fmt else str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def update_readme(path: str | Path, section: str, text: str) -> bool:
    """Replace the text between ``<!-- section:start -->`` and ``<!-- section:end -->`` in ``path``.

    Returns False (and changes nothing) when the file or the markers are missing.
    """
    path = Path(path)
    if not path.exists():
        return False
    content = path.read_text()
    start, end = f"<!-- {section}:start -->", f"<!-- {section}:end -->"
    if start not in content or end not in content:
        return False
    head, rest = content.split(start, 1)
    _, tail = rest.split(end, 1)
    write_atomic(path, f"{head}{start}\n{text.rstrip()}\n{end}{tail}")
    return True
