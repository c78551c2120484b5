"""The command line's argument types: each parses one option's text or rejects it in one line naming what is
allowed (argparse then exits with status 2)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path


def error_list(text: str) -> list[float]:
    """Comma-separated relative errors, e.g. "-0.2,0.2"."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        values = []
    if not values or not all(math.isfinite(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers such as -0.2,0.2, got {text!r}")
    return values


def number(lo: float = -math.inf, hi: float = math.inf, lo_open: bool = False, what: str = "a number"):
    """An argparse type: a finite float in [lo, hi] (or (lo, hi] with ``lo_open``)."""
    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not (math.isfinite(v) and (v > lo if lo_open else v >= lo) and v <= hi):
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
        return v
    return parse


def whole(lo: int, hi: int):
    """An argparse type: a whole number in [lo, hi]."""
    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            v = lo - 1
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"expected a whole number in [{lo}, {hi}], got {text!r}")
        return v
    return parse


def folder(text: str) -> str:
    """An argparse type: a folder to write into (created if missing), not an existing file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text!r} is an existing file: expected a folder to write into")
    for parent in path.parents:
        if parent.exists():
            if not parent.is_dir():
                raise argparse.ArgumentTypeError(f"{str(parent)!r} is a file: cannot create the folder {text!r}")
            break
    return text


def existing_file(text: str) -> str:
    """An argparse type: a readable file."""
    if not Path(text).is_file():
        raise argparse.ArgumentTypeError(f"no such file {text!r}")
    return text


def gif(text: str) -> str:
    """An argparse type: a GIF path to write (its folder is created)."""
    path = Path(text)
    if path.suffix.lower() != ".gif" or path.is_dir():
        raise argparse.ArgumentTypeError(f"expected a .gif file, got {text!r}")
    return text


def png(text: str) -> str:
    """An argparse type: a PNG path to write (its folder must exist)."""
    path = Path(text)
    if path.suffix.lower() != ".png" or path.is_dir() or not path.parent.is_dir():
        raise argparse.ArgumentTypeError(f"expected a .png file in an existing folder, got {text!r}")
    return text
