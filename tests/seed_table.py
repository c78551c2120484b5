"""Table 1 of the seed paper, parsed from its text: an oracle independent of swingfree/data.

``tests/data/seed_table1.txt`` holds the table's lines verbatim from the seed
text (``shared/seed/000_3c6e9182b1a540e5.txt``, from the line starting with
``**Table 1.**``); ``test_table1.py`` checks the copy against the seed when the
seed is present. The paper's units (text beside the table): mass kg, inertia
kg m^2, length m, angle degrees, stiffness N/m, damping Ns/m. The only
conversion to swingfree's SI-and-radians is delta, degrees to radians.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

HERE = Path(__file__).resolve().parent
VENDORED = HERE / "data" / "seed_table1.txt"
SEED_NAME = "000_3c6e9182b1a540e5.txt"

#: Paper symbol (as written in the seed's LaTeX) -> ExcavatorParams field. None: no field,
#: because the base frame's origin *is* the base mass centre C1 (L_C1x = L_C1y = 0).
SYMBOLS = {
    "m_1": "m1", "J_1": "J1", "L_{1x}": "L1x", "L_{1y}": "L1y", "L_{C_{1x}}": None, "L_{C_{1y}}": None,
    "{}^1x_B": "xB", "{}^1y_B": "yB", "{}^1x_A": "xA", "{}^1y_A": "yA",
    "m_2": "m2", "J_2": "J2", "L_{2x}": "L2x", "L_{C_{2x}}": "LC2x", "L_{C_{2y}}": "LC2y",
    "m_3": "m3", "J_3": "J3", "L_{3x}": "L3x", "L_{C_{3x}}": "LC3x", "L_{C_{3y}}": "LC3y",
    "m_4": "m4", "J_4": "J4", "L_{4x}": "L4x", "L_{5x}": "L5x", "L_{C_{4x}}": "LC4x", "L_{C_{4y}}": "LC4y",
    "\\delta": "delta",
    "m_5": "m5", "L_{6x}": "L6x",
    "k": "k", "b": "b",
}

#: Fields whose paper unit differs from swingfree's: field -> factor to SI / radians.
UNIT_FACTORS = {"delta": math.pi / 180.0}  # the paper gives delta = 70 in degrees

_ENTRY = re.compile(r"\$([^$=]+?)\s*=\s*([^$]+?)\$")
_NUMBER = re.compile(r"^(-?\d+(?:\.\d+)?)(?:\s*\\times\s*10\^\{?(-?\d+)\}?)?$")


def seed_path() -> Path:
    """Where the seed text is expected: ``$SWINGFREE_SEED_DIR`` or ``<repo>/../shared/seed/``.

    Returns
    -------
    pathlib.Path
        The path of the seed file (it may not exist, e.g. in a user's clone).
    """
    folder = os.environ.get("SWINGFREE_SEED_DIR")
    base = Path(folder) if folder else HERE.parent.parent / "shared" / "seed"
    return base / SEED_NAME


def parse_number(text: str) -> float:
    """A number as the seed writes it: ``0.51``, ``-1.04``, ``18 \\times 10^3``.

    Parameters
    ----------
    text : str
        The right-hand side of one ``$symbol = value$`` entry.

    Returns
    -------
    float
    """
    m = _NUMBER.match(text.strip())
    if not m:
        raise ValueError(f"not a number of Table 1: {text!r}")
    mantissa, exponent = m.groups()
    return float(mantissa) * (10.0 ** int(exponent) if exponent else 1.0)


def parse_table1(lines: list[str]) -> dict[str, float]:
    """Paper symbol -> value in the paper's units, from the lines of Table 1.

    Parameters
    ----------
    lines : list of str
        The table's lines: a title, a ``Link<TAB>Value`` header, one row per link
        (``<link><TAB>$sym = value$ , ...``).

    Returns
    -------
    dict
        Every symbol of the table, in order; a symbol given twice raises ValueError.
    """
    values: dict[str, float] = {}
    for line in lines:
        if "\t" not in line or line.startswith("Link\t"):
            continue
        _, entries = line.split("\t", 1)
        for symbol, value in _ENTRY.findall(entries):
            symbol = symbol.strip()
            if symbol in values:
                raise ValueError(f"symbol {symbol!r} given twice in Table 1")
            values[symbol] = parse_number(value)
    return values


def table1_params(values: dict[str, float]) -> dict[str, float]:
    """ExcavatorParams field -> SI value (radians) of the parsed table.

    Parameters
    ----------
    values : dict
        Output of ``parse_table1``.

    Returns
    -------
    dict
        One entry per mapped field (``SYMBOLS``), converted by ``UNIT_FACTORS``.
    """
    out = {}
    for symbol, value in values.items():
        field = SYMBOLS[symbol]
        if field is not None:
            out[field] = value * UNIT_FACTORS.get(field, 1.0)
    return out


def vendored_lines() -> list[str]:
    """Lines of the vendored copy of Table 1 (without line ends)."""
    return VENDORED.read_text().splitlines()


#: The paper's Table 1 as ExcavatorParams fields (SI, radians), from the vendored copy.
TABLE1 = table1_params(parse_table1(vendored_lines()))
