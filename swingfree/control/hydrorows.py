"""The MPC's cylinder rows (issue 18, part 3): the cylinders' forces within relief and the shared pump flow.

With ``[hydraulics]`` the tracking MPC (and through it the limiter's safe manoeuvre, which solves the same
MPC on the same ``StepModel``) keeps, at its row points, the rows the planner's OCP has
(``plan.rows.hydraulic_rows``), linearised about its rollout like its other rows:

- per cylinder j (boom, stick, bucket) its force ``F_j = tau_j / (dL_j/dtheta_j)`` within relief,
  ``-p_j A_rod,j <= F_j <= p_j A_cap,j`` (rod side pulling, cap side pushing), tau_j the driving torque of
  the model (17) in the period state (the passive motion included);
- the pump flow in the OCP's smooth form, ``sum 1/2 (A_cap + A_rod) sqrt(L_d^2 + eps^2) + 1/2 (A_cap - A_rod)
  L_d <= Q`` (``plan.rows.supplied_flow``: from above the exact ``sum A_i |L_i_d|``, cap area extending,
  annulus retracting), ``L_d = dL/dtheta theta_d``;
- with ``pump_power_kW`` the pump's power ``sum max(0, F_i L_i_d) <= P`` in the OCP's smooth form
  (``plan.rows.supplied_power``; no rows without a power).

Each bound keeps ``plan.rows.HYDRAULIC_MARGIN`` (99 %) of the told relief and pump, as the OCP's. The rows'
values are scaled as the OCP's (forces by ``A_cap P_SCALE``, flow by ``Q_SCALE``, power by ``W_SCALE``) and
are soft on the MPC's limit slack (``linear.two_sided``), like the joint-speed rows. ``rows_function`` is the
CasADi Function of the period state, ``CylinderRows.blocks`` the rows in the QP's variables; ``with_rows``
gives a step model that carries them (a step model without them is today's, bit for bit).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from ..hydraulics import CYLINDERS, Hydraulics
from ..jitcache import compiled_functions
from ..model import Excavator
from ..plan.rows import HYDRAULIC_MARGIN, P_SCALE, Q_SCALE, W_SCALE, supplied_flow, supplied_power
from ..plan.stagenlp import compiler_available
from .linear import two_sided
from .stepmodel import NTH, NZ, StepModel

#: the rows, in the order of ``rows_function``'s outputs
ROWS = (*(f"{c}-force" for c in CYLINDERS), "pump-flow", "pump-power")
NC = len(ROWS)


def cylinder_values(model: Excavator, hyd: Hydraulics, z, theta) -> tuple:
    """Cylinder forces F (3,) [N] (positive pushing) and rates L_d (3,) [m/s] in the period state ``z`` (15,)
    (SX or MX) with the scenario parameters ``theta`` (4,), both supports loaded."""
    p, v, a, xp = z[0:3], z[3:6], z[6:9], z[9:15]
    qa, qad, qadd = model.ik_rates(p, v, a)
    tau = model.parametric["passive_outputs"](xp, qa, qad, qadd, ca.DM([1.0, 1.0]), theta)[1]
    arm = hyd.arms_symbolic(qa)
    return tau / arm, arm * qad


def rows_function(model: Excavator, hyd: Hydraulics) -> ca.Function:
    """CasADi Function (z (15), theta (4)) -> (g (5,), dg/dz (5, 15)): the scaled rows ``ROWS`` (forces / (A_cap
    P_SCALE), smooth pump flow / Q_SCALE, smooth pump power / W_SCALE) and their Jacobian. The supply enters only
    the bounds."""
    z, th = ca.SX.sym("z", NZ), ca.SX.sym("theta", NTH)
    force, ld = cylinder_values(model, hyd, z, th)
    g = ca.vertcat(force / ca.DM(hyd.cap_areas * P_SCALE), supplied_flow(ld, hyd) / Q_SCALE,
                   supplied_power(force, ld) / W_SCALE)
    return ca.Function("sf_cylinder_rows", [z, th], [g, ca.jacobian(g, z)])


def row_bounds(hyd: Hydraulics) -> tuple:
    """(lo (5,), hi (5,)) of the scaled rows: HYDRAULIC_MARGIN of the told relief forces, pump flow and pump power
    (inf: no pump power given)."""
    lo, hi = hyd.force_limits()
    scale = hyd.cap_areas * P_SCALE
    m, sup = HYDRAULIC_MARGIN, hyd.supply
    power = np.inf if sup.pump_power is None else m * sup.pump_power / W_SCALE
    return (np.r_[m * lo / scale, -np.inf, -np.inf], np.r_[m * hi / scale, m * sup.pump_flow / Q_SCALE, power])


@dataclass(frozen=True)
class CylinderRows:
    """The cylinder rows of one machine: their Function and bounds (see the module docstring)."""

    function: ca.Function  #: (z, theta) -> g (5,), dg/dz (5, 15), ``rows_function``
    lo: np.ndarray         #: lower bounds of g (5,) (scaled; -inf: none)
    hi: np.ndarray         #: upper bounds of g (5,) (inf: none)

    def values(self, zs, theta) -> tuple:
        """g (n, 5) and dg/dz (n, 5, 15) at the period states ``zs`` (n, 15)."""
        n = zs.shape[0]
        g, D = self.function.map(n)(np.asarray(zs, float).T, np.asarray(theta, float))
        return np.asarray(g).T, np.asarray(D).reshape(NC, n, NZ).transpose(1, 0, 2)

    def blocks(self, lin, o: int, sel, r, S) -> list:
        """The rows at the row points ``sel`` (m,) of an update whose linearisation ``lin`` starts ``o`` periods
        before it, in the QP's variables: the predicted state deviation is r (n + 1, 15) + S (n + 1, 15, nv) v.
        Returns ``linear.two_sided`` blocks (rows, lo, hi, margin) on the limit slack (none for an infinite
        bound). The values and Jacobians along the linearisation are computed once per linearisation
        (``lin.cylinders``)."""
        if lin.cylinders is None:
            lin.cylinders = self.values(lin.zs, lin.theta)
        g, D = lin.cylinders
        y = g[o + sel] + np.einsum("mij,mj->mi", D[o + sel], r[sel])
        G = np.einsum("mij,mjc->mic", D[o + sel], S[sel])
        out = []
        for j in range(NC):
            scale = max(abs(b) for b in (self.lo[j], self.hi[j], 1e-9) if np.isfinite(b))
            out += two_sided(G[:, j, :], y[:, j], self.lo[j], self.hi[j], scale)
        return out


def with_rows(step_model: StepModel, model: Excavator, hyd: Hydraulics | None,
              compiled: bool | None = None) -> StepModel:
    """``step_model`` carrying the cylinder rows of ``hyd`` (``StepModel.cylinders``); unchanged for None."""
    if hyd is None:
        return step_model
    use_c = compiler_available() if compiled is None else compiled
    fn = compiled_functions([rows_function(model, hyd)], bool(use_c))[0]
    return replace(step_model, cylinders=CylinderRows(fn, *row_bounds(hyd)))
