"""Table 1 of the seed paper, value by value, against the parameters swingfree uses.

The oracle is the paper's text (``tests/seed_table.py`` parses the vendored
lines of Table 1), not ``swingfree/data/paper_table1.toml``.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from swingfree import kinematics as kin
from swingfree import load_problem
from swingfree.params import ExcavatorParams

from .seed_table import SYMBOLS, TABLE1, parse_number, parse_table1, seed_path, vendored_lines

ROOT = Path(__file__).resolve().parents[1]


def test_vendored_table1_is_verbatim_from_the_seed():
    """tests/data/seed_table1.txt equals the seed's lines from '**Table 1.**' on (skipped only without the seed)."""
    path = seed_path()
    if not path.exists():
        pytest.skip(f"seed text not present at {path} (a user's clone); the vendored copy is used")
    seed = path.read_text().splitlines()
    start = next(i for i, line in enumerate(seed) if line.startswith("**Table 1.**"))
    vendored = vendored_lines()
    assert seed[start:start + len(vendored)] == vendored
    # the copy ends with the table: the next non-empty line of the seed is no table row
    following = next(line for line in seed[start + len(vendored):] if line.strip())
    assert "$" not in following.split("\t", 1)[0] and "\t" not in following


def test_the_parser_reads_the_seed_notation():
    assert parse_number("18 \\times 10^3") == 18e3
    assert parse_number("45.01 \\times 10^3") == pytest.approx(45010.0, rel=1e-15)
    assert parse_number("-1.04") == -1.04 and parse_number("3") == 3.0
    with pytest.raises(ValueError):
        parse_number("4.61e6")  # not how the paper writes it
    values = parse_table1(vendored_lines())
    assert len(values) == 31  # 10 base, 5 boom, 5 stick, 7 bucket, 2 payload, 2 supports
    assert values["{}^1x_B"] == 1.5 and values["\\delta"] == 70.0


def test_every_symbol_of_table1_maps_to_a_parameter_and_back():
    values = parse_table1(vendored_lines())
    assert set(values) == set(SYMBOLS)
    mapped = {f for f in SYMBOLS.values() if f is not None}
    # every parameter comes from Table 1 except g, which the paper does not give
    assert set(ExcavatorParams.names()) - mapped == {"g"}
    assert len(mapped) == len([f for f in SYMBOLS.values() if f is not None])  # one symbol per field


@pytest.mark.parametrize("field", sorted(TABLE1))
def test_paper_parameters_equal_table1(field):
    """ExcavatorParams.paper() field by field against the paper's text (delta converted from degrees)."""
    assert getattr(ExcavatorParams.paper(), field) == pytest.approx(TABLE1[field], rel=1e-14, abs=0.0)


def test_delta_is_70_degrees_in_radians():
    assert ExcavatorParams.paper().delta == pytest.approx(math.radians(70.0), rel=1e-15)


def test_base_mass_centre_is_the_base_frame_origin():
    """L_C1x = L_C1y = 0: the base body's mass centre is C1, the origin of the base frame, for any pitch."""
    values = parse_table1(vendored_lines())
    assert values["L_{C_{1x}}"] == 0.0 and values["L_{C_{1y}}"] == 0.0
    assert kin.BODY_CENTRES["base"] == "C1"
    p = ExcavatorParams.paper()
    q = np.array([0.2, 0.5, -1.0, 2.0, 0.1, 0.03])
    assert kin.points(p, q)["C1"] == pytest.approx((0.0, 0.03), abs=1e-15)
    # and the supports sit at their Table 1 coordinates in that frame
    q0 = np.zeros(6)
    assert kin.points(p, q0)["A"] == pytest.approx((TABLE1["xA"], TABLE1["yA"]), abs=1e-15)
    assert kin.points(p, q0)["B"] == pytest.approx((TABLE1["xB"], TABLE1["yB"]), abs=1e-15)


@pytest.mark.parametrize("path", sorted((ROOT / "problems").glob("paper_*.toml")), ids=lambda p: p.stem)
def test_paper_scenarios_use_table1_except_the_payload_mass(path):
    """The paper's scenarios restate k, b and L6x: they must be Table 1's (only m5 differs by scenario)."""
    params = load_problem(path).model.params
    for field, value in TABLE1.items():
        if field != "m5":
            assert getattr(params, field) == pytest.approx(value, rel=1e-14, abs=0.0), field
