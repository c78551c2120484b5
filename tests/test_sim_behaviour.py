"""Simulator behaviours users rely on: touchdown impacts, the contact-event sequence, the slack
sling's tightening, the chattering limit, the overturn stop and ``swingfree simulate --plots``."""

import dataclasses
import json
import math
import re
import struct
import tomllib
from pathlib import Path

import numpy as np
import pytest

from swingfree import Excavator, load_problem, metrics
from swingfree import kinematics as kin
from swingfree.cli import main
from swingfree.errors import SimulationError
from swingfree.problem import problem_from_dict
from swingfree.simulate import SimulationSettings, simulate
from swingfree.trajectories import Quintic, TaskSpaceTrajectory

from .test_paper_regression import PINS, _check_summary

ROOT = Path(__file__).resolve().parents[1]

# dy of a support at its lift-off / touchdown event, from a cubic through the 200 Hz samples of
# the smooth motion on the event's side (both sides for a lift-off, which changes no mode; the
# free flight before a touchdown): measured at most 1.2e-8 m over Figs. 6-8 (interpolation error
# of 5 ms samples). At closing speeds of 0.04-0.37 m/s a touchdown located 1 us off gives 4e-8-4e-7 m.
TOL_DY_EVENT = 1e-7


def _problem(name: str, **payload):
    data = tomllib.loads((ROOT / "problems" / f"{name}.toml").read_text())
    data["payload"].update(payload)
    return problem_from_dict(data)


@pytest.fixture(scope="module")
def runs():
    """Figs. 6, 7, 8 and the overturning 4300 kg pick-up, simulated once."""
    out = {name: simulate(load_problem(ROOT / "problems" / f"{name}.toml"))
           for name in ("paper_fig6", "paper_fig7", "paper_fig8")}
    out["paper_fig8_4300kg"] = simulate(_problem("paper_fig8", mass=4300.0))
    return out


# contact state machine of one support: loaded -release-> unloaded (still compressed, the damper
# would pull) -liftoff-> in the air -touchdown-> loaded; unloaded -engage-> loaded
_NEXT = {("loaded", "release"): "unloaded", ("unloaded", "liftoff"): "air", ("unloaded", "engage"): "loaded",
         ("air", "touchdown"): "loaded"}


@pytest.mark.parametrize("name", ["paper_fig6", "paper_fig7", "paper_fig8", "paper_fig8_4300kg"])
def test_contact_events_follow_the_contact_state_machine(runs, name):
    r = runs[name]
    assert [e.t for e in r.events] == sorted(e.t for e in r.events)
    state = {"A": "loaded", "B": "loaded"}
    for e in r.events:
        if e.support in state:
            key = (state[e.support], e.kind)
            assert key in _NEXT, f"{e} in state {state[e.support]}"
            state[e.support] = _NEXT[key]
        else:
            assert (e.support, e.kind) in {("sling", "tightening"), ("machine", "overturned")}, e
    assert state["B"] == "loaded" and not any(e.support == "B" for e in r.events)  # the tipping edge stays down


def _dy_at(r, t: float, side: str) -> tuple[float, float]:
    """dy_A and its rate at time ``t`` from a cubic through four samples: before ``t`` or around it."""
    k = int(np.searchsorted(r.ts, t))
    idx = np.arange(k - 4, k) if side == "before" else np.arange(k - 2, k + 2)
    c = np.polyfit(r.ts[idx] - t, r.dy[idx, 0], 3)
    return float(c[-1]), float(c[-2])


def test_fig7_touchdown_impacts(runs):
    """A lifts off and lands five times: the gap closes at each touchdown, which loads the tyre at once."""
    r = runs["paper_fig7"]
    lift = [e.t for e in r.events if e.kind == "liftoff"]
    down = [e.t for e in r.events if e.kind == "touchdown"]
    assert len(down) == PINS["paper_fig7"]["touchdowns"] and len(lift) == len(down) + 1  # airborne at the end
    for t_up, t_down in zip(lift, down):
        assert t_up < t_down
        dy, rate = _dy_at(r, t_up, "around")
        assert abs(dy) < TOL_DY_EVENT and rate > 0
        dy, rate = _dy_at(r, t_down, "before")
        assert abs(dy) < TOL_DY_EVENT and rate < -0.01  # an impact: it lands with a closing speed
        air = (r.ts > t_up) & (r.ts < t_down)
        assert np.all(r.dy[air, 0] > 0) and np.all(r.normal_forces[air, 0] == 0.0)
        k = int(np.searchsorted(r.ts, t_down))  # first sample after the touchdown
        assert r.dy[k, 0] < 0 and r.normal_forces[k, 0] > 1e3  # the damper's force acts at once
    assert np.all(r.normal_forces >= 0.0)
    assert np.all(r.normal_forces[:, 1] > 1e5)


def test_released_support_carries_nothing_until_it_lifts(runs):
    """Between release (the damper would pull) and lift-off the tyre is compressed but unloaded."""
    for name in ("paper_fig6", "paper_fig7", "paper_fig8"):
        r = runs[name]
        ev = [e for e in r.events if e.support == "A"]
        for rel, nxt in zip(ev, ev[1:]):
            if rel.kind == "release":
                assert nxt.kind == "liftoff" and nxt.t - rel.t < 0.02
                inside = (r.ts > rel.t) & (r.ts < nxt.t)
                assert np.all(r.normal_forces[inside, 0] == 0.0) and np.all(r.dy[inside, 0] < 0)


def test_release_and_engage_without_liftoff():
    """A heave impulse of 0.202 m/s: A's damper would pull (release), then presses again (engage) before A lifts.

    At rtol 1e-12: with the default 1e-9 the integrator steps over this 13 ms excursion of the
    gap and the support pulls the ground (up to 0.4 kN) with no event at all, or misses the engage
    and lets A sink through the ground (a simulator bug, reported on issue #13); here the contact
    logic itself is tested.
    """
    model = Excavator.paper()
    qa = model.inverse_kinematics(4.0, 0.0, math.pi)
    q = model.equilibrium(qa)
    hold = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(0.0, 0.0, 1.0), math.pi)
    r = simulate(model, hold, 0.3, x0=np.array([q[0], q[4], q[5], 0.0, 0.0, 0.202]),
                 settings=SimulationSettings(rtol=1e-12, atol=1e-13, output_rate=5000.0))
    assert [(e.support, e.kind) for e in r.events] == [("A", "release"), ("A", "engage")]
    t_rel, t_eng = (e.t for e in r.events)
    assert 0.005 < t_eng - t_rel < 0.05
    between = (r.ts > t_rel) & (r.ts < t_eng)
    assert np.all(r.normal_forces[between, 0] == 0.0) and np.all(r.dy[between, 0] < 0.0)
    after = r.ts > t_eng
    assert np.all(r.normal_forces[after, 0] > 0.0)
    assert np.all(r.normal_forces >= 0.0)


def test_fig6_barely_lifts_and_lands(runs):
    r = runs["paper_fig6"]
    assert [(e.support, e.kind) for e in r.events] == [("A", "release"), ("A", "liftoff"), ("A", "touchdown")]
    dy, rate = _dy_at(r, r.events[2].t, "before")
    assert abs(dy) < TOL_DY_EVENT and rate < 0
    assert r.dy[-1, 0] < -1e-3 and r.normal_forces[-1, 0] > 1e3  # back on the ground, loaded


def test_slack_sling_tightens_once_at_the_sling_length(runs):
    """Fig. 8: the sling becomes taut when |P - R0| reaches L, before any tyre event; R leaves from R0."""
    pb = load_problem(ROOT / "problems" / "paper_fig8.toml")
    r = runs["paper_fig8"]
    p = pb.model.params
    # the slack is the rise of H in the first 2 s of the quintic (1): y_s + (y_f - y_s)(10 u^3 - 15 u^4 + 6 u^5)
    u = 2.0 / pb.t_f
    slack = (pb.y_end - pb.y_start) * (10 * u**3 - 15 * u**4 + 6 * u**5)
    assert pb.events[0].slack == pytest.approx(slack, rel=1e-12)
    assert r.events[0].support == "sling" and r.events[0].kind == "tightening"
    assert [e.kind for e in r.events].count("tightening") == 1
    t_taut = r.events[0].t
    assert 2.0 < t_taut < 2.02  # the base's small tilt under the moving arm delays it by 7 ms
    p0 = np.array(kin.points(p, r.q[0])["P"])
    rest = p0 - np.array([0.0, p.L6x - slack])        # where the payload lies
    k = int(np.searchsorted(r.ts, t_taut))
    # distance P-R0 from the samples before (machine alone, smooth): L at t_taut
    idx = np.arange(k - 4, k)
    dist = [np.linalg.norm(np.array(kin.points(p, q)["P"]) - rest) for q in r.q[idx]]
    assert np.polyval(np.polyfit(r.ts[idx] - t_taut, dist, 3), 0.0) == pytest.approx(p.L6x, abs=1e-8)
    # the payload starts from R0: R from the samples after, extrapolated back to t_taut
    idx = np.arange(k, k + 4)
    pts = np.array([kin.points(p, q)["R"] for q in r.q[idx]])
    for j in range(2):
        assert np.polyval(np.polyfit(r.ts[idx] - t_taut, pts[:, j], 3), 0.0) == pytest.approx(rest[j], abs=1e-6)
    assert np.all(np.isnan(r.swing[:k])) and not np.any(np.isnan(r.swing[k:]))
    # before the pick-up the hook is empty: A keeps most of its load (u_s pinned in test_paper_regression)
    assert np.all(r.normal_forces[:k, 0] > 5e4)


def test_chattering_limit_triggers_at_its_count(runs):
    """max_segments bounds the integrated pieces: Fig. 7 needs 13 (11 contact changes and the end of the motion)."""
    pb = load_problem(ROOT / "problems" / "paper_fig7.toml")
    n = runs["paper_fig7"].stats["segments"]
    assert n == 13 < pb.simulation.max_segments  # the default limit (2000) is respected
    ok = simulate(pb, settings=dataclasses.replace(pb.simulation, max_segments=n - 1))
    assert ok.stats["segments"] == n
    with pytest.raises(SimulationError, match=r"more than 11 contact changes before t = 16\.818 s \(chattering\)"):
        simulate(pb, settings=dataclasses.replace(pb.simulation, max_segments=n - 2))


def test_overturn_stops_the_run_at_the_overturn_pitch(runs):
    """4300 kg picked up with loose slings: the run stops where |theta1| reaches 0.35 rad (20 deg) and says so."""
    r = runs["paper_fig8_4300kg"]
    assert math.degrees(0.35) == pytest.approx(20.0, abs=0.06)
    over = [e for e in r.events if e.kind == "overturned"]
    assert len(over) == 1 and over[0].support == "machine" and r.events[-1] is over[0]
    assert r.ts[-1] == over[0].t < 17.0
    assert abs(r.q[-1, 0]) == pytest.approx(0.35, abs=1e-9)
    assert np.all(np.abs(r.q[:-1, 0]) < 0.35)
    s = metrics.summarize(r)
    assert s["overturned"] and math.isnan(s["residual_swing_deg"])
    # a stricter threshold stops earlier, at its own value
    pb = _problem("paper_fig8", mass=4300.0)
    early = simulate(pb, settings=dataclasses.replace(pb.simulation, overturn_pitch=0.1))
    assert early.events[-1].kind == "overturned" and early.ts[-1] < r.ts[-1]
    assert abs(early.q[-1, 0]) == pytest.approx(0.1, abs=1e-9)


def _png_size(path: Path) -> tuple[int, int]:
    """(width, height) from a PNG's IHDR chunk; asserts the PNG signature."""
    head = path.read_bytes()[:24]
    assert head[:8] == b"\x89PNG\r\n\x1a\n" and head[12:16] == b"IHDR"
    return struct.unpack(">II", head[16:24])


def test_cli_simulate_with_plots_writes_its_files(tmp_path, capsys):
    out = tmp_path / "fig7"
    assert main(["simulate", str(ROOT / "problems" / "paper_fig7.toml"), "--out", str(out), "--plots"]) == 0
    for name in ("deformation_stability.png", "stability_vs_height.png"):
        w, h = _png_size(out / name)
        assert w >= 400 and h >= 300 and (out / name).stat().st_size > 20_000
    assert (out / "deformation_stability.png").read_bytes() != (out / "stability_vs_height.png").read_bytes()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["trajectory"] == "quintic"
    _check_summary(summary, PINS["paper_fig7"])
    header = (out / "timeseries.csv").read_text().split("\n", 1)[0].split(",")
    assert header[0] == "t" and {"us_dyn", "N_A", "dy_A", "swing_deg"} <= set(header)
    printed = capsys.readouterr().out
    assert re.search(r"min u_s\^dyn\s+0\.9718 at t = 8\.47 s", printed)
    # without --plots: no figure
    assert main(["simulate", str(ROOT / "problems" / "paper_fig7.toml"), "--out", str(tmp_path / "np")]) == 0
    assert sorted(p.name for p in (tmp_path / "np").iterdir()) == ["summary.json", "timeseries.csv"]
