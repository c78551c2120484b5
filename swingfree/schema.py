"""The schema of a problem file: every section's keys, their types, checks and descriptions.

``SCHEMA`` maps section -> key -> (types, check, description); ``problem`` checks each key of a file
against it and names the field and what is allowed when it is wrong. The closed loop's sections come
from ``plant.SCHEMA``.
"""

from __future__ import annotations

import math

from .plant import SCHEMA as CLOSED_LOOP_SCHEMA

_NUM = (int, float)


def _is_number(v) -> bool:
    return isinstance(v, _NUM) and not isinstance(v, bool) and math.isfinite(v)


def _is_pose(v) -> bool:
    return len(v) in (3, 4) and all(_is_number(x) for x in v)


def _is_relief(v) -> bool:
    """One pressure in (0, 100] MPa, or a list of three."""
    values = v if isinstance(v, list) else [v]
    return (not isinstance(v, list) or len(v) == 3) and all(_is_number(p) and 0 < p <= 100 for p in values)


def _is_points(v) -> bool:
    return len(v) >= 2 and all(isinstance(p, list) and len(p) == 2 and all(_is_number(x) for x in p) for p in v)

# section -> key -> (types, check, description)
SCHEMA: dict[str, dict[str, tuple]] = {
    "payload": {
        "mass": (_NUM, lambda v: v >= 0, "payload mass m5 [kg], >= 0"),
        "sling_length": (_NUM, lambda v: v > 0, "sling length L6x [m], > 0"),
        "radius": (_NUM, lambda v: 0 <= v <= 10, "bounding circle of the payload for clearance [m], in [0, 10]"),
    },
    "supports": {
        "stiffness": (_NUM, lambda v: v > 0, "support stiffness k [N/m], > 0"),
        "damping": (_NUM, lambda v: v >= 0, "support damping b [Ns/m], >= 0"),
        "unilateral": (bool, lambda v: True, "true: a support can lift off (default); false: bilateral springs"),
        "track": (_NUM, lambda v: 0.5 <= v <= 10, "left-right distance of the tyres [m], in [0.5, 10] (slewing "
                  "machine only; default 2.2, swingfree/data/slewing_machine.toml)"),
    },
    "machine": {
        "model": (str, lambda v: v in ("planar", "slewing"),
                  'the machine model: "planar" (default, the paper\'s) or "slewing" (3-D, swingfree.slewing)'),
    },
    "motion": {
        "x_H": (_NUM, math.isfinite, "abscissa of the vertical line of H [m]"),
        "y_H_start": (_NUM, math.isfinite, "start height of H [m]"),
        "y_H_end": (_NUM, math.isfinite, "end height of H [m]"),
        "phi_deg": (_NUM, math.isfinite, "absolute bucket angle [deg]"),
        "duration": (_NUM, lambda v: 0 < v < 1e4, "motion time t_f [s], > 0"),
        "slew_deg_start": (_NUM, lambda v: -720 <= v <= 720,
                           "slew angle at the start [deg], in [-720, 720] (slewing machine only; default 0)"),
        "slew_deg_end": (_NUM, lambda v: -720 <= v <= 720,
                         "slew angle at the end of the motion [deg], in [-720, 720] (slewing machine only; "
                         "default: the start)"),
    },
    "task": {
        "start": (list, _is_pose, "start pose [x_H, y_H, phi_deg] [m, m, deg] (slewing machine: "
                  "[x_H, y_H, phi_deg, slew_deg], x_H and y_H in the boom plane)"),
        "end": (list, _is_pose, "end pose [x_H, y_H, phi_deg] [m, m, deg] (slewing machine: "
                "[x_H, y_H, phi_deg, slew_deg])"),
        "duration": (_NUM, lambda v: 0 < v < 1e4, "motion time t_f [s], > 0 (the guess when free_time)"),
    },
    "terrain": {
        "profile": (list, _is_points, "ground polyline [[x, y], ...] [m], at least 2 points, x non-decreasing"),
    },
    "initial": {
        "swing_deg": (_NUM, lambda v: -90 < v < 90, "initial sling angle from the vertical [deg], in (-90, 90)"),
        "swing_rate_deg_s": (_NUM, math.isfinite, "initial sling angular rate [deg/s]"),
    },
    "simulation": {
        "t_end": (_NUM, lambda v: 0 < v < 1e4, "simulated time [s], > 0 (default duration + 3)"),
        "rtol": (_NUM, lambda v: 0 < v < 1e-2, "relative tolerance, in (0, 1e-2)"),
        "atol": (_NUM, lambda v: 0 < v < 1e-2, "absolute tolerance, in (0, 1e-2)"),
        "output_rate": (_NUM, lambda v: 1 <= v <= 1e4, "output samples per second [Hz], in [1, 1e4]"),
        "method": (str, lambda v: v in ("cvodes", "DOP853", "RK45", "Radau", "BDF", "LSODA"),
                   "integrator: cvodes (default) or a solve_ivp method DOP853, RK45, Radau, BDF, LSODA"),
    },
    "events": {
        "sling_slack": (_NUM, lambda v: v > 0, "slack of the sling with the payload on the ground [m], > 0"),
        "sling_slack_time": (_NUM, lambda v: v > 0,
                             "the sling tightens when H has risen as much as in this time of the motion [s], > 0"),
        "mass_change_time": (_NUM, lambda v: v >= 0, "time of a sudden payload mass change [s], >= 0"),
        "mass_fraction": (_NUM, lambda v: 0 <= v <= 1, "payload mass fraction left after the change, in [0, 1]"),
    },
    "plan": {
        "mode": (str, lambda v: v in ("paper", "line", "corridor", "free"), "path mode: paper, line, corridor or free"),
        "dphi_deg": (_NUM, lambda v: 0 <= v <= 90, "bucket angle freedom +-dphi [deg], in [0, 90]"),
        "corridor_width": (_NUM, lambda v: 0 <= v <= 5, "half width of the corridor around x_H [m], in [0, 5]"),
        "u_min": (_NUM, lambda v: v > 0, "floor on the dynamic stability coefficient, > 0"),
        "free_time": (bool, lambda v: True, "minimise the duration instead of fixing it"),
        "t_f_min": (_NUM, lambda v: v > 0, "lower bound of a free duration [s]"),
        "t_f_max": (_NUM, lambda v: v > 0, "upper bound of a free duration [s]"),
        "residual_swing_deg": (_NUM, lambda v: v >= 0,
                               "largest re-simulated swing allowed after the motion [deg], >= 0 (default: none)"),
        "clearance": (_NUM, lambda v: 0 <= v <= 5,
                      "min distance of payload circle, sling and bucket from terrain and obstacles [m], in [0, 5]"),
        "robust_sling": (list, lambda v: len(set(v)) == len(v) and all(
            isinstance(e, _NUM) and not isinstance(e, bool) and e > -0.9 and e != 0 for e in v),
            ("relative sling-length errors the plan must also bring to rest, e.g. [-0.2, 0.2]: "
             "distinct numbers > -0.9, not 0")),
        "robust_mass": (list, lambda v: len(set(v)) == len(v) and all(
            isinstance(e, _NUM) and not isinstance(e, bool) and e > -0.9 and e != 0 for e in v),
            ("relative payload-mass errors the plan must also hold, e.g. [-0.15, 0.15]: "
             "distinct numbers > -0.9, not 0")),
    },
    "chart": {
        "radii": (list, lambda v: _increasing(v, 0.0),
                  "lift point radii from C1 [m]: a non-empty list of finite numbers > 0, strictly increasing"),
        "heights": (list, lambda v: _increasing(v, None),
                    "lift point heights above the ground [m]: a non-empty list of finite numbers, "
                    "strictly increasing"),
        "phi_deg": (_NUM, math.isfinite, "bucket angle at the lift point [deg] (default 180)"),
        "drop": (_NUM, lambda v: 0 <= v < 1e3, "lowering into the cell [m], >= 0 (default 1.0)"),
        "duration": (_NUM, lambda v: 0 < v < 1e4, "time of the lowering [s], > 0 (default 4.0)"),
        "swing_deg": (_NUM, lambda v: -90 < v < 90,
                      "swing at the start of the lowering [deg], in (-90, 90) (default 5.0)"),
        "slew_deg": (list, lambda v: len(v) > 0 and len(set(v)) == len(v) and all(
            _is_number(a) and 0 <= a <= 180 for a in v),
            "slew angles of the chart's rows [deg] (0 over the front, 90 over the side, 180 over the rear): "
            "a non-empty list of distinct numbers in [0, 180] (default [0])"),
    },
    "uncertainty": {
        "mass": (_NUM, lambda v: 0 <= v < 0.9, "relative half-width of the payload mass, in [0, 0.9)"),
        "sling_length": (_NUM, lambda v: 0 <= v < 0.9, "relative half-width of the sling length, in [0, 0.9)"),
        "stiffness": (_NUM, lambda v: 0 <= v < 0.9, "relative half-width of the tyre stiffness, in [0, 0.9)"),
        "damping": (_NUM, lambda v: 0 <= v < 0.9, "relative half-width of the tyre damping, in [0, 0.9)"),
        "swing_deg": (_NUM, lambda v: 0 <= v < 45, "half-width added to the initial swing [deg], in [0, 45)"),
        "seed": (int, lambda v: 0 <= v < 2**63, "seed of the draws, a whole number >= 0"),
    },
    "hydraulics": {
        "relief_pressure_MPa": ((int, float, list), _is_relief,
                                "main relief pressure [MPa]: one number in (0, 100] for every cylinder, "
                                "or [boom, stick, bucket]"),
        "pump_flow_l_min": (_NUM, lambda v: 0 < v <= 1e4, "total pump flow [l/min], in (0, 1e4]"),
        "valve_time_constant_s": (_NUM, lambda v: 0 < v <= 5, "first-order lag of the valves [s], in (0, 5]"),
        "pump_power_kW": (_NUM, lambda v: 0 < v <= 1e4, "pump power [kW], in (0, 1e4] (default: no power limit)"),
    },
    **CLOSED_LOOP_SCHEMA,
}
TOP = {"name": (str, lambda v: bool(v), "scenario name"), "description": (str, lambda v: True, "free text")}


def _increasing(values: list, above: float | None) -> bool:
    """A non-empty list of finite numbers (each > ``above`` if given), strictly increasing."""
    ok = bool(values) and all(isinstance(v, _NUM) and not isinstance(v, bool) and math.isfinite(v) for v in values)
    return ok and all(b > a for a, b in zip(values, values[1:])) and (above is None or values[0] > above)
