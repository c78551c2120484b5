"""The paper's findings (Figs. 5-10 and the raising run) pinned as regression values.

Every pinned number was measured once by the code and committed with its
source: ``results/paper/<scenario>/summary.json`` and ``results/paper/findings.md``
as written by ``scripts/reproduce_paper.py`` at commit 5341339 (DOP853,
rtol 1e-9, atol 1e-10, 200 Hz output). A change of physics moves them; a change
of bookkeeping alone does not.

Tolerances come from the integrator's accuracy: every scenario was simulated
at (rtol, atol) = (1e-9, 1e-10) (the default), (1e-10, 1e-11) and
(1e-11, 1e-12); the largest difference of each quantity from the default run,
over all scenarios, is quoted next to its tolerance, which is 5-10 times it.

``paper.reproduce`` takes about 3 s here (simulations, figures, files), so the
whole reproduction runs once per module, into a temporary folder.
"""

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest

from swingfree import paper

ROOT = Path(__file__).resolve().parents[1]

#: Scenario -> pinned values from results/paper/<scenario>/summary.json (commit 5341339).
#: first_liftoff: start of the first lift-off interval [s] (None: no lift-off);
#: liftoff_time: total time off the ground [s]; touchdowns: touchdown events of A;
#: residual_deg: residual swing [deg] (None: the run stopped before the motion ended).
PINS = {
    "paper_fig5a": dict(min_us=1.2924824062513711, t_min=8.35, max_dy_A=-0.004989057136488451,
                        max_dy_B=-0.039710401322482214, first_liftoff=None, intervals=0, liftoff_time=0.0,
                        touchdowns=0, residual_deg=0.08757095003612889, min_us_static=1.349275853289219),
    "paper_fig5b": dict(min_us=1.2352488887666677, t_min=9.765, max_dy_A=-0.0037947181076432197,
                        max_dy_B=-0.03747310067023391, first_liftoff=None, intervals=0, liftoff_time=0.0,
                        touchdowns=0, residual_deg=9.656621821097719, min_us_static=1.349275853289219),
    "paper_fig6": dict(min_us=0.9976213391192053, t_min=8.26, max_dy_A=2.739629171534183e-05,
                       max_dy_B=-0.04842677287495366, first_liftoff=8.270782870410907, intervals=1,
                       liftoff_time=0.42275877842573806, touchdowns=1, residual_deg=0.10701783299899152,
                       min_us_static=1.0408092798518271),
    "paper_fig7": dict(min_us=0.9718116658025406, t_min=8.475, max_dy_A=0.2208568512006531,
                       max_dy_B=-0.03559348862808383, first_liftoff=7.072750870937275, intervals=6,
                       liftoff_time=8.288043677251343, touchdowns=5, residual_deg=6.386167459974647,
                       min_us_static=1.0408092798518271),
    "paper_fig8": dict(min_us=0.9814015427961142, t_min=4.635, max_dy_A=0.04084861515859305,
                       max_dy_B=-0.03578359654956622, first_liftoff=2.176769101229638, intervals=4,
                       liftoff_time=1.8075486378506298, touchdowns=4, residual_deg=3.202950670101019,
                       min_us_static=1.1585237294906054),
    "paper_fig8_4300kg": dict(min_us=0.9554582766106027, t_min=4.768246056055589, max_dy_A=0.833699477566781,
                              max_dy_B=-0.03578359654956622, first_liftoff=2.1584489416692056, intervals=1,
                              liftoff_time=2.6097971143863834, touchdowns=0, residual_deg=None,
                              min_us_static=1.0408092798518271),
    "paper_fig9": dict(min_us=1.2124090330643789, t_min=2.245, max_dy_A=-0.0034809723680833578,
                       max_dy_B=-0.032402545960108914, first_liftoff=None, intervals=0, liftoff_time=0.0,
                       touchdowns=0, residual_deg=9.635489379043134, min_us_static=1.349275853289219),
    "paper_fig10": dict(min_us=1.4504652278131955, t_min=6.0, max_dy_A=-0.006908910179499187,
                        max_dy_B=-0.03577810123270584, first_liftoff=None, intervals=0, liftoff_time=0.0,
                        touchdowns=0, residual_deg=9.582491382189932, min_us_static=1.538103275428826),
    "paper_raise": dict(min_us=1.2913870126102422, t_min=3.68, max_dy_A=-0.004975952738609773,
                        max_dy_B=-0.03974399072654096, first_liftoff=None, intervals=0, liftoff_time=0.0,
                        touchdowns=0, residual_deg=0.08478580710302483, min_us_static=1.349275853289219),
}

#: Further numbers printed in the findings rows, measured with the same runs (commit 5341339;
#: the rtol sweep's largest difference is given with each).
EXTRA = {
    "rest_gap_5a_pct": -2.9249718121058206,      # u_s^dyn vs u_s^st at t = 0 [%]; sweep diff 0
    "gap_25_5b_pct": -1.3419522908026602,        # at y_H = 2.5 m [%]; sweep diff 2.2e-7
    "worst_upper_5b_pct": -15.138327035191917,   # lowest above y_H = 2 m [%]; sweep diff 4.4e-8
    "us_static_top": 2.349120902989716,          # u_s^st at y_H = 4 m; sweep diff 0 (no integration)
    "y_static_min": -3.174101188115505,          # y_H of the minimum of u_s^st [m]; sweep diff 0
    "t_max_dy_A_6": 8.55,                        # sample of max dy_A in Fig. 6 [s]; same sample in the sweep
    "t_taut_8": 2.0068085621424943,              # sling taut [s]; sweep diff 1.2e-11
    "us_before_taut_8": 2.277079348511516,       # min u_s^dyn before the pick-up; sweep diff 2.7e-10
    "dy_A_end_8": -0.010323428505953374,         # [m]; sweep diff 2.2e-11
    "pitch_ptp_9": 0.009487460577646024,         # base pitch peak-to-peak after 6 s [rad]; sweep diff 1.2e-11
    "pitch_ptp_10": 0.006460681031848927,        # sweep diff 7.5e-12
    "y_min_raise": -3.037904648217285,           # y_H at min u_s^dyn of the raising run [m]; same sample
    "t_overturn_8_4300": 4.768246056055589,      # [s]; sweep diff 1.7e-11
}

# Tolerances, each a few times the largest difference measured between rtol 1e-9 and 1e-10 / 1e-11.
TOL_US = 5e-9          # min u_s^dyn, min u_s^st and the u_s-derived numbers: measured 6.1e-10 (Fig. 10)
TOL_DY = 1e-8          # max dy_A, dy_B [m]: measured 1.8e-9 (Fig. 7, A 0.22 m in the air)
TOL_T_EVENT = 5e-7     # first lift-off time [s]: measured 6.2e-8 (Fig. 6, A barely lifts, 27 um)
TOL_LIFTOFF = 1e-6     # total lift-off time [s]: measured 1.1e-7 (Fig. 6)
TOL_SWING = 1e-6       # residual swing [deg]: measured 1.4e-7 (Fig. 7, after five impacts)
TOL_PCT = 2e-6         # the percentages of Figs. 5a/5b [%]: measured 2.2e-7
# Times of a minimum are output samples (200 Hz): the sweep gave the same sample in every
# scenario, and the neighbouring samples lie >= 1e-7 above the minimum (>> TOL_US), so the
# sample must be the pinned one exactly.
TOL_SAMPLE = 1e-9


@pytest.fixture(scope="module")
def reproduced(tmp_path_factory):
    """``paper.reproduce`` of every paper scenario into a temporary folder, once per module."""
    out = tmp_path_factory.mktemp("paper")
    return {"out": out, **paper.reproduce(ROOT / "problems", out)}


def _check_summary(s: dict, pin: dict) -> None:
    """Assert a summary (as written to summary.json) agrees with the pinned values."""
    assert s["min_us_dyn"] == pytest.approx(pin["min_us"], abs=TOL_US)
    # an overturned run ends at the located overturn, which is where its u_s is smallest: an event time
    assert s["t_min_us_dyn"] == pytest.approx(pin["t_min"], abs=TOL_T_EVENT if s["overturned"] else TOL_SAMPLE)
    assert s["min_us_static"] == pytest.approx(pin["min_us_static"], abs=TOL_US)
    assert s["max_dy_A"] == pytest.approx(pin["max_dy_A"], abs=TOL_DY)
    assert s["max_dy_B"] == pytest.approx(pin["max_dy_B"], abs=TOL_DY)
    intervals = s["liftoff_intervals"]
    assert len(intervals) == pin["intervals"]
    if pin["first_liftoff"] is None:
        assert intervals == []
    else:
        assert intervals[0]["start"] == pytest.approx(pin["first_liftoff"], abs=TOL_T_EVENT)
    assert s["liftoff_time"] == pytest.approx(pin["liftoff_time"], abs=TOL_LIFTOFF)
    touchdowns = [e for e in s["events"] if e["kind"] == "touchdown" and e["what"] == "A"]
    assert len(touchdowns) == pin["touchdowns"]
    if pin["residual_deg"] is None:
        assert s["residual_swing_deg"] is None  # NaN in the result, null in the JSON
    else:
        assert s["residual_swing_deg"] == pytest.approx(pin["residual_deg"], abs=TOL_SWING)


@pytest.mark.parametrize("name", sorted(PINS))
def test_scenario_matches_its_pinned_values(reproduced, name):
    """summary.json as reproduce writes it: min u_s^dyn and its time, dy, lift-off, touchdowns, swing."""
    s = json.loads((reproduced["out"] / name / "summary.json").read_text())
    assert s["problem"] == name
    _check_summary(s, PINS[name])


@pytest.mark.parametrize("name", sorted(PINS))
def test_committed_summary_agrees_with_the_pins(name):
    """The summaries committed under results/paper/ are the pinned ones (not stale, pins not edited alone)."""
    path = ROOT / "results" / "paper" / name / "summary.json"
    _check_summary(json.loads(path.read_text()), PINS[name])


def test_every_paper_scenario_is_pinned():
    assert set(paper.SCENARIOS) | {"paper_fig8_4300kg"} == set(PINS)


def test_overturning_pickup_stops_at_the_pinned_time(reproduced):
    r = reproduced["results"]["paper_fig8_4300kg"]
    over = [e for e in r.events if e.kind == "overturned"]
    assert len(over) == 1 and over[0].support == "machine"
    assert over[0].t == pytest.approx(EXTRA["t_overturn_8_4300"], abs=TOL_T_EVENT)
    assert r.ts[-1] == over[0].t


def _numbers(pattern: str, text: str) -> list[tuple[float, int]]:
    """Numbers captured by ``pattern`` in ``text``, each with its count of printed decimals."""
    m = re.search(pattern, text)
    assert m, f"{pattern!r} not found in {text!r}"
    return [(float(g), len(g.split(".")[1]) if "." in g else 0) for g in m.groups()]


def _agrees(printed: tuple[float, int], pinned: float, tol: float, scale: float = 1.0) -> None:
    """A printed number equals ``pinned * scale`` up to its rounding and the pin's tolerance."""
    value, decimals = printed
    assert abs(value - pinned * scale) <= 0.5 * 10.0 ** -decimals + tol * scale + 1e-12, (value, pinned * scale)


def test_findings_rows_print_the_pinned_numbers(reproduced):
    """Each number of the findings table (Figs. 5-10, raising) against the pinned values."""
    rows = {r["figure"]: r["swingfree"] for r in reproduced["findings"]}
    assert list(rows) == ["5a", "5b", "5", "6", "7", "8", "9", "10", "-"]
    p5a, p5b, p6, p7, p8 = (PINS[k] for k in ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7", "paper_fig8"))

    rest, us, ust = _numbers(r"at rest ([+-][\d.]+)% \(tilt\); min u_s\^dyn ([\d.]+) vs min u_s\^st ([\d.]+)",
                             rows["5a"])
    _agrees(rest, EXTRA["rest_gap_5a_pct"], TOL_PCT)
    _agrees(us, p5a["min_us"], TOL_US)
    _agrees(ust, p5a["min_us_static"], TOL_US)

    gap, worst, us = _numbers(r"([+-][\d.]+)% at y_H = 2.5 m; lowest ([+-][\d.]+)% above y_H = 2 m; "
                              r"min u_s\^dyn ([\d.]+)", rows["5b"])
    _agrees(gap, EXTRA["gap_25_5b_pct"], TOL_PCT)
    _agrees(worst, EXTRA["worst_upper_5b_pct"], TOL_PCT)
    _agrees(us, p5b["min_us"], TOL_US)

    top, low, y = _numbers(r"u_s\^st ([\d.]+) at y_H = 4 m, ([\d.]+) at its minimum \(y_H = ([+-]?[\d.]+) m\)",
                           rows["5"])
    _agrees(top, EXTRA["us_static_top"], TOL_US)
    _agrees(low, p5a["min_us_static"], TOL_US)
    _agrees(y, EXTRA["y_static_min"], 0.0)

    dy, t_dy, lift, us, t_us = _numbers(r"max dy_A ([+-][\d.]+) mm at ([\d.]+) s; lift-off (\d+) ms; "
                                        r"min u_s\^dyn ([\d.]+) at ([\d.]+) s", rows["6"])
    _agrees(dy, p6["max_dy_A"], TOL_DY, scale=1e3)
    _agrees(t_dy, EXTRA["t_max_dy_A_6"], TOL_SAMPLE)
    _agrees(lift, p6["liftoff_time"], TOL_LIFTOFF, scale=1e3)
    _agrees(us, p6["min_us"], TOL_US)
    _agrees(t_us, p6["t_min"], TOL_SAMPLE)

    dy, n_td, us, t_us, dy_b = _numbers(r"max dy_A ([\d.]+) m, (\d+) touchdowns of A, min u_s\^dyn ([\d.]+) at "
                                        r"([\d.]+) s; B never lifts \(max dy_B ([+-]?[\d.]+) mm\)", rows["7"])
    _agrees(dy, p7["max_dy_A"], TOL_DY)
    assert n_td[0] == p7["touchdowns"]
    _agrees(us, p7["min_us"], TOL_US)
    _agrees(t_us, p7["t_min"], TOL_SAMPLE)
    _agrees(dy_b, p7["max_dy_B"], TOL_DY, scale=1e3)

    taut, before, us, t_us, dy, lift, end, over = _numbers(
        r"3500 kg: sling taut at ([\d.]+) s; u_s\^dyn ([\d.]+) before, min ([\d.]+) at ([\d.]+) s; A lifts ([\d.]+) mm "
        r"for ([\d.]+) s; recovers \(dy_A ([+-]?[\d.]+) mm at the end\); "
        r"with 4300 kg the machine overturns at ([\d.]+) s",
        rows["8"])
    _agrees(taut, EXTRA["t_taut_8"], TOL_T_EVENT)
    _agrees(before, EXTRA["us_before_taut_8"], TOL_US)
    _agrees(us, p8["min_us"], TOL_US)
    _agrees(t_us, p8["t_min"], TOL_SAMPLE)
    _agrees(dy, p8["max_dy_A"], TOL_DY, scale=1e3)
    _agrees(lift, p8["liftoff_time"], TOL_LIFTOFF)
    _agrees(end, EXTRA["dy_A_end_8"], TOL_DY, scale=1e3)
    _agrees(over, EXTRA["t_overturn_8_4300"], TOL_T_EVENT)

    for fig, name, key in (("9", "paper_fig9", "pitch_ptp_9"), ("10", "paper_fig10", "pitch_ptp_10")):
        ptp, n_iv, us = _numbers(r"base pitch oscillates ([\d.]+) mrad peak-to-peak; no lift-off \((\d+) intervals\); "
                                 r"min u_s\^dyn ([\d.]+)", rows[fig])
        _agrees(ptp, EXTRA[key], 1e-10, scale=1e3)  # pitch: sweep diff 1.2e-11 rad
        assert n_iv[0] == PINS[name]["intervals"] == 0
        _agrees(us, PINS[name]["min_us"], TOL_US)

    us, y, swing = _numbers(r"2500 kg: min u_s\^dyn ([\d.]+) at y_H = ([+-]?[\d.]+) m, residual swing ([\d.]+) deg",
                            rows["-"])
    _agrees(us, PINS["paper_raise"]["min_us"], TOL_US)
    _agrees(y, EXTRA["y_min_raise"], 0.0)
    _agrees(swing, PINS["paper_raise"]["residual_deg"], TOL_SWING)


def test_extra_numbers_from_the_time_series(reproduced):
    """The EXTRA pins recomputed here from the time series, not through paper.findings."""
    res = reproduced["results"]
    r5a, r5b, r8, r9 = (res[k] for k in ("paper_fig5a", "paper_fig5b", "paper_fig8", "paper_fig9"))
    k = int(np.flatnonzero(r5b.h_cmd[:, 1] <= 2.5)[0])
    assert 100 * (r5b.us_dyn[k] / r5b.us_static[k] - 1) == pytest.approx(EXTRA["gap_25_5b_pct"], abs=TOL_PCT)
    assert 100 * (r5a.us_dyn[0] / r5a.us_static[0] - 1) == pytest.approx(EXTRA["rest_gap_5a_pct"], abs=TOL_PCT)
    during = r5a.ts <= 12.0
    assert r5a.h_cmd[during][np.argmin(r5a.us_static[during]), 1] == pytest.approx(EXTRA["y_static_min"], abs=1e-12)
    taut = [e.t for e in r8.events if e.kind == "tightening"]
    assert taut == [pytest.approx(EXTRA["t_taut_8"], abs=TOL_T_EVENT)]
    assert r8.dy[-1, 0] == pytest.approx(EXTRA["dy_A_end_8"], abs=TOL_DY)
    later = r9.ts > 6.0
    assert r9.q[later, 0].max() - r9.q[later, 0].min() == pytest.approx(EXTRA["pitch_ptp_9"], abs=1e-10)
    assert not math.isnan(r9.swing[-1])


def test_findings_table_is_the_committed_one(reproduced):
    """reproduce's findings.md equals results/paper/findings.md and the README's table, character for character."""
    table = (reproduced["out"] / "findings.md").read_text()
    assert table == reproduced["table"]
    assert table == (ROOT / "results" / "paper" / "findings.md").read_text()
    readme = (ROOT / "README.md").read_text()
    section = readme.split("<!-- paper-findings:start -->\n", 1)[1].split("<!-- paper-findings:end -->", 1)[0]
    assert section == table
