"""The machine over one control period, as the controller and its estimator see it.

The state of a period is ``z = [p, p_d, p_dd, xp]`` (15): the cutting edge's
pose, rate and acceleration in task space (as in the planner) and the passive
state ``xp = [theta1, theta5, s, theta1_d, theta5_d, s_d]``. Over a period of
length h the task jerk ``u`` (3) is constant, so the task states are exact
cubics; the passive coordinates follow the model's split (16) with both
supports loaded (the controller keeps them loaded). One period is integrated by
CasADi's fixed-step Runge-Kutta (``casadi.simpleRK``, order 4) with the scenario
parameters ``theta = [m5, L6x, k, b]`` (``model.SCENARIO_PARAMS``) as inputs, so
one compiled library serves every estimate of the payload, sling and tyres.

Functions (all CasADi, compiled to C once per geometry and cached like the
planner's derivatives):

- ``step(z, u, theta, h) -> z+``
- ``step_jac(z, u, theta, h) -> z+, dz+/dz (15, 15), dz+/du (15, 3), dz+/dtheta (15, 4)``
- ``load(z, theta) -> tau2, d tau2/dz, d tau2/dtheta``: the boom's torque, what a load-moment sensor
  (the boom cylinders' pressure) measures;
- ``outputs(z, theta) -> y`` and ``outputs_jac(z, theta) -> y, dy/dz (NY, 15)``, with ``y`` named by
  ``OUTPUTS``: u_s^dyn, the normal forces N_A, N_B [N], the actuated joint rates
  [rad/s], the sling angle from the vertical psi [rad] and its rate [rad/s].
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np
import scipy.optimize

from .. import kinematics as kin
from ..model import SCENARIO_PARAMS, Excavator
from ..plan.stagenlp import compiled_functions, compiler_available

NZ = 15  #: period state: p, p_d, p_dd (task), xp (passive)
NU = 3   #: task jerk
NTH = len(SCENARIO_PARAMS)  #: scenario parameters m5, L6x, k, b
#: the outputs of ``outputs``, in order
OUTPUTS = ("us", "N_A", "N_B", "theta2_d", "theta3_d", "theta4_d", "psi", "psi_d")
NY = len(OUTPUTS)
#: longest Runge-Kutta sub-step [s]: two steps per 50 ms period leave 3e-7 m/s in s_d and 5e-8 rad/s in
#: theta5_d against a 200-step reference (Fig. 5b, mid-motion)
MAX_SUBSTEP = 0.025


def _rhs(model: Excavator) -> ca.Function:
    """d z / dt from (z, [u, theta]) with both supports loaded."""
    z, pu = ca.SX.sym("z", NZ), ca.SX.sym("pu", NU + NTH)
    p, v, a, xp = z[0:3], z[3:6], z[6:9], z[9:15]
    u, th = pu[0:NU], pu[NU:]
    qa, qad, qadd = model.ik_rates(p, v, a)
    xp_dot = model.parametric["passive_rhs"](xp, qa, qad, qadd, ca.DM([1.0, 1.0]), th)
    return ca.Function("rhs", [z, pu], [ca.vertcat(v, a, u, xp_dot)])


def _outputs(model: Excavator, z, th):
    p, v, a, xp = z[0:3], z[3:6], z[6:9], z[9:15]
    qa, qad, qadd = model.ik_rates(p, v, a)
    out = model.parametric["passive_outputs"](xp, qa, qad, qadd, ca.DM([1.0, 1.0]), th)
    us, normal = out[2], out[6]
    q = ca.vertcat(xp[0], qa, xp[1], xp[2])
    raw = kin.sling_angle(model.params, q)
    psi = ca.atan2(ca.sin(raw), ca.cos(raw))  # wrapped to (-pi, pi], as the planner's swing cost
    psi_d = xp[3] + qad[0] + qad[1] + qad[2] + xp[4]
    return ca.vertcat(us, normal, qad, psi, psi_d)


def _boom_torque(model: Excavator, z, th):
    """The boom's joint torque tau2 [N m] (what the boom cylinders' pressure measures) in the state z."""
    p, v, a, xp = z[0:3], z[3:6], z[6:9], z[9:15]
    qa, qad, qadd = model.ik_rates(p, v, a)
    return model.parametric["passive_outputs"](xp, qa, qad, qadd, ca.DM([1.0, 1.0]), th)[1][0]


@dataclass(frozen=True)
class StepModel:
    """Compiled functions of one control period for a machine geometry (see the module docstring)."""

    step: ca.Function         #: (z, u, theta, h) -> z+
    step_jac: ca.Function     #: (z, u, theta, h) -> z+, A, B, P
    outputs: ca.Function      #: (z, theta) -> y
    outputs_jac: ca.Function  #: (z, theta) -> y, C
    substeps: int             #: Runge-Kutta steps per period
    load: ca.Function | None = None  #: (z, theta) -> boom torque tau2 [N m], d tau2/dz (1, 15), d tau2/dtheta (1, 4)
    cylinders: object = None  #: the cylinder rows with [hydraulics] (``hydrorows.CylinderRows``; None: none)

    @classmethod
    def build(cls, model: Excavator, period: float, compiled: bool | None = None) -> "StepModel":
        """The functions for periods up to ``period`` [s] (more Runge-Kutta sub-steps for longer ones)."""
        substeps = max(2, math.ceil(period / MAX_SUBSTEP - 1e-9))
        rk = ca.simpleRK(_rhs(model), substeps, 4)
        z, u, th, h = ca.SX.sym("z", NZ), ca.SX.sym("u", NU), ca.SX.sym("theta", NTH), ca.SX.sym("h")
        zn = rk(z, ca.vertcat(u, th), h)
        jac = ca.jacobian(zn, ca.vertcat(z, u, th))
        y = _outputs(model, z, th)
        fns = [ca.Function("sf_step", [z, u, th, h], [zn]),
               ca.Function("sf_step_jac", [z, u, th, h], [zn, jac[:, 0:NZ], jac[:, NZ:NZ + NU], jac[:, NZ + NU:]]),
               ca.Function("sf_outputs", [z, th], [y]),
               ca.Function("sf_outputs_jac", [z, th], [y, ca.jacobian(y, z)])]
        use_c = compiler_available() if compiled is None else compiled
        tau2 = _boom_torque(model, z, th)
        load = ca.Function("sf_load", [z, th], [tau2, ca.jacobian(tau2, z), ca.jacobian(tau2, th)])
        return cls(*compiled_functions(fns, bool(use_c)), substeps, compiled_functions([load], bool(use_c))[0])

    def linearise(self, zs, us, theta, h: float) -> tuple:
        """Per period j of a trajectory: z+ (n, 15), A (n, 15, 15), B (n, 15, 3) at ``zs`` (n, 15), ``us`` (n, 3)."""
        n = zs.shape[0]
        zn, A, B, _ = self.step_jac.map(n)(zs.T, us.T, np.asarray(theta, float), h)
        zn = np.asarray(zn).T
        A = np.asarray(A).reshape(NZ, n, NZ).transpose(1, 0, 2)
        B = np.asarray(B).reshape(NZ, n, NU).transpose(1, 0, 2)
        return zn, A, B

    def output_rows(self, zs, theta) -> tuple:
        """Outputs y (n, NY) and their Jacobians C (n, NY, 15) at the states ``zs`` (n, 15)."""
        n = zs.shape[0]
        y, C = self.outputs_jac.map(n)(zs.T, np.asarray(theta, float))
        return np.asarray(y).T, np.asarray(C).reshape(NY, n, NZ).transpose(1, 0, 2)


def rest_state(model: Excavator, qa, theta) -> np.ndarray:
    """Passive state xp (6,) at rest in static equilibrium for arm angles ``qa`` and scenario ``theta``.

    ``model.equilibrium`` for other payload, sling and tyre values without building a model: the
    parametric gradient of the potential and its Jacobian, solved by scipy's ``root``.
    """
    qa = np.asarray(qa, dtype=float)
    th = np.asarray(theta, dtype=float)
    fn = model.parametric["equilibrium"]

    def fun(zz):
        g, jac = fn(zz, qa, th)
        return np.asarray(g).ravel(), np.asarray(jac)

    z0 = np.array([0.0, float(kin.theta5_vertical(model.params, np.r_[0.0, qa])), 0.0])
    sol = scipy.optimize.root(fun, z0, jac=True, method="hybr", options={"xtol": 1e-13})
    return np.array([sol.x[0], math.remainder(sol.x[1], 2 * math.pi), sol.x[2], 0.0, 0.0, 0.0])
