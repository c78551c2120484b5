"""Every per-sample output of a simulation from one CasADi Function, evaluated over all samples at once.

A simulation stores the passive state at its output samples; everything
else (accelerations, torques, u_s^dyn and u_s^st, support forces and
deformations, the contact functions, the sling angle, the positions of H and
P) is one column of ``ROWS``, computed by a single Function of the sample
(``MappedFunction`` maps it over all samples in one call). The same rows feed
the event detection of the simulator (gap, dy, P).
"""

from __future__ import annotations

import functools

import casadi as ca

from . import kinematics as kin
from .model import SCENARIO_PARAMS, Excavator

#: the rows of one output sample, in order (SI, radians; passive accelerations of theta1, theta5, s)
ROWS = (
    "theta2", "theta3", "theta4", "theta2_d", "theta3_d", "theta4_d", "theta2_dd", "theta3_dd", "theta4_dd",
    "theta1_dd", "theta5_dd", "s_dd", "tau2", "tau3", "tau4", "us_dyn", "N_A", "N_B", "dy_A", "dy_B",
    "gap_A", "gap_B", "dyd_A", "dyd_B", "force_rate_A", "force_rate_B", "us_static", "sling_angle",
    "x_H", "y_H", "x_H_cmd", "y_H_cmd", "x_P", "y_P",
)
_AT = {name: i for i, name in enumerate(ROWS)}


def cols(*names: str) -> list[int]:
    """Indices of the named rows (in the order given)."""
    return [_AT[n] for n in names]


QA, QAD, QADD = cols("theta2", "theta3", "theta4"), cols("theta2_d", "theta3_d", "theta4_d"), \
    cols("theta2_dd", "theta3_dd", "theta4_dd")
QDD_PASSIVE = cols("theta1_dd", "theta5_dd", "s_dd")
TAU = cols("tau2", "tau3", "tau4")
US, US_STATIC, SLING = _AT["us_dyn"], _AT["us_static"], _AT["sling_angle"]
NORMAL, DY, GAP, DYD, FORCE_RATE = cols("N_A", "N_B"), cols("dy_A", "dy_B"), cols("gap_A", "gap_B"), \
    cols("dyd_A", "dyd_B"), cols("force_rate_A", "force_rate_B")
H, H_CMD, P = cols("x_H", "y_H"), cols("x_H_cmd", "y_H_cmd"), cols("x_P", "y_P")


def _rows(model: Excavator, xp, qa, qad, qadd, mode, sp) -> ca.SX:
    """The output column (len(ROWS),) as an SX expression of one sample with scenario parameters ``sp``."""
    p, f = model.params, model.parametric
    qdd_p, tau, us, _, _, _, nf, dy, gap = f["passive_outputs"](xp, qa, qad, qadd, mode, sp)
    _, _, dyd, frate = f["passive_gaps"](xp, qa, qad, qadd, mode, sp)
    q = ca.vertcat(xp[0], qa, xp[1], xp[2])
    pts = kin.points(p, q, kin.CA)
    cmd = kin.task_pose(p, qa, kin.CA)
    out = ca.vertcat(qa, qad, qadd, qdd_p, tau, us, nf, dy, gap, dyd, frate,
                     f["static_stability"](qa, sp), kin.sling_angle(p, q), *pts["H"], cmd[0], cmd[1], *pts["P"])
    return ca.cse(out)


@functools.lru_cache(maxsize=32)
def parametric_rows(model: Excavator) -> ca.Function:
    """``(xp, qa, qad, qadd, mode, sp) -> rows`` with the scenario parameters ``model.SCENARIO_PARAMS`` as input.

    The geometry is the model's; payload mass, sling length, support stiffness and damping are ``sp``.
    """
    xp, qa, qad, qadd = (ca.SX.sym(n, k) for n, k in (("xp", 6), ("qa", 3), ("qad", 3), ("qadd", 3)))
    mode, sp = ca.SX.sym("mode", 2), ca.SX.sym("sp", len(SCENARIO_PARAMS))
    return ca.Function("rows", [xp, qa, qad, qadd, mode, sp], [_rows(model, xp, qa, qad, qadd, mode, sp)])


@functools.lru_cache(maxsize=32)
def joint_rows(model: Excavator) -> ca.Function:
    """``(xp, qa, qad, qadd, mode) -> rows``: the outputs of one sample given the joint motion there (cached)."""
    xp, qa, qad, qadd = (ca.SX.sym(n, k) for n, k in (("xp", 6), ("qa", 3), ("qad", 3), ("qadd", 3)))
    mode = ca.SX.sym("mode", 2)
    rows = parametric_rows(Excavator.from_params(model.geometry()))
    return ca.Function("rows", [xp, qa, qad, qadd, mode], [rows(xp, qa, qad, qadd, mode, model.scenario_values)])


def trajectory_rows(model: Excavator, trajectory) -> ca.Function | None:
    """``(t, xp, mode) -> rows``, the joint motion of a closed-form ``trajectory`` fused in (None if it has none)."""
    t = ca.SX.sym("t")
    sym = trajectory.symbolic(t)
    if sym is None:
        return None
    xp, mode = ca.SX.sym("xp", 6), ca.SX.sym("mode", 2)
    return ca.Function("rows_t", [t, xp, mode], [joint_rows(model)(xp, *sym, mode)])
