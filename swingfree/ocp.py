"""Swing-free, tip-safe motion planning by direct collocation on the full 6-DOF model.

Problem, transcription and solution are separate, as in rockit:

- ``PlanRequest`` says what is wanted (start state, end pose, duration, path
  mode, limits, stability floor); ``PlanRequest.from_problem`` reads a scenario.
- ``DirectCollocation(N, degree, scheme)`` says how it is transcribed.
- ``Planner(model, settings).plan(request) -> PlanResult``; the result samples
  itself on any grid (``result.sample(ts)``) and is always re-simulated on the
  unilateral model before it is called a success.

Formulation. The actuated motion is written in task space: the pose
p = [x_H, y_H, phi] of the cutting edge (undeformed base frame), with p, p_d,
p_dd as states and the jerk as control, so the joint angles and rates follow
exactly from the analytic IK (``kinematics.ik_rates_function``). The passive
coordinates theta1, theta5, s obey the split (16) with bilateral supports; the
constraints N_A, N_B >= 0 and dy_A, dy_B <= 0 at every collocation point keep
that model valid. They are collocated as a second-order system: their
accelerations at the collocation points (Radau or Legendre) are the variables,
the equations of motion are residuals there, and positions and rates are the
exact integrals of the interpolated acceleration (see ``_Collocation``). This
has a third of the variables of first-order collocation, converges in fewer
iterations and re-simulates closer to its prediction. The objective is
lexicographic in spirit:

1. maximise z, the minimum of u_s^dyn (M_res - z M_ov >= 0 at every collocation
   point, with a smooth max splitting each body's moment), capped at the
   *stability ceiling* (u_s at rest in the end pose, which no motion can beat);
2. minimise the swing: the mean of psi^2 + (psi_d / omega)^2, psi the sling
   angle from the vertical, omega = sqrt(g / L);
3. a small jerk term.

The end requires the whole machine at rest in equilibrium (task rates zero,
passive rates and accelerations zero), so no residual swing or rocking is left.
The NLP is built once per model geometry and settings; the payload mass, sling
length, k and b, 1/N, the weights and the limits are NLP parameters, and the
start state, end pose, duration, mode widths and floor enter through bounds, so
re-planning never rebuilds. Its exact derivatives are taken per interval and
compiled to C once per machine geometry and degree (``stagenlp``).

Robust plans (``PlannerSettings.robust_sling``): every extra sling length is a
copy of the passive dynamics sharing the actuated motion, z and the end at
rest, so one motion leaves no swing on each of them; each is re-simulated.
"""

from __future__ import annotations

import enum
import functools
import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from . import kinematics as kin
from .errors import SwingfreeError
from .metrics import summarize
from .model import SCENARIO_PARAMS, Excavator
from .params import ExcavatorParams
from .simulate import SimulationSettings, initial_state, simulate
from .stability import restoring_overturning
from .stagenlp import Block, build_nlp, compiler_available
from .trajectories import Quintic

NX = 15  #: state: p (3), p_d (3), p_dd (3), passive xp (6)
NU = 3   #: control: task jerk
#: path rows that depend on the passive motion (stability, support forces, contact, torques): a robust
#: plan repeats them for every sling length; the others (joint speeds, reach, task bounds) depend on the
#: actuated motion alone
_PASSIVE_ROWS = (0, 1, 2, 3, 4, 8, 9, 10)
#: scale of each state (decision variables are state / scale)
_X_SCALE = np.array([1, 1, 1, 1, 1, 1, 1, 1, 1, 0.01, 0.1, 0.01, 0.05, 0.2, 0.05])
#: scale of the passive accelerations (algebraic variables)
_A_SCALE = np.array([0.2, 1.0, 0.2])
#: the NLP parameter vector: the scenario (SCENARIO_PARAMS), the free-time switch, 1/N, the constants;
#: a robust planner appends its sling-length errors
_P_NAMES = ("m5", "L6x", "k", "b", "free_time", "inv_n", "w_stability", "w_time", "w_swing", "w_jerk",
            "joint_speed", "torque2", "torque3", "torque4", "task_jerk", "phi_jerk")
_P_CONST = 6  #: index of the first constant in _P_NAMES
assert _P_NAMES[:4] == SCENARIO_PARAMS


class PathMode(str, enum.Enum):
    """Freedom of the cutting edge H between the given start and end poses."""

    PAPER = "paper"        #: H on the vertical line, phi constant: only the timing is free
    LINE = "line"          #: H on the vertical line, phi within +-dphi
    CORRIDOR = "corridor"  #: |x_H - x_line| <= width, phi within +-dphi
    FREE = "free"          #: end poses and limits only


class PlanStatus(str, enum.Enum):
    """Outcome of a plan; anything but SUCCESS comes with a message and a suggestion."""

    SUCCESS = "success"
    INFEASIBLE = "infeasible"                   #: the NLP has no feasible point
    ITERATION_LIMIT = "iteration_limit"         #: the solver stopped at max_iter
    SOLVER_ERROR = "solver_error"               #: the solver failed otherwise
    RESIM_MISMATCH = "resimulation_mismatch"    #: re-simulation disagrees with the prediction
    RESIM_VIOLATION = "resimulation_violation"  #: re-simulation breaks a constraint (lift-off, floor)


@dataclass(frozen=True)
class Limits:
    """Motion limits; defaults suit the paper's 25-t machine."""

    task_speed: float = 2.0              #: |x_H_d|, |y_H_d| [m/s]
    task_accel: float = 3.0              #: |x_H_dd|, |y_H_dd| [m/s^2]
    task_jerk: float = 5.0               #: |x_H_ddd|, |y_H_ddd| [m/s^3]
    phi_speed: float = 0.3               #: |phi_d| [rad/s]
    phi_accel: float = 0.5               #: |phi_dd| [rad/s^2]
    phi_jerk: float = 1.0                #: |phi_ddd| [rad/s^3]
    joint_speed: float = 0.8             #: |theta2..4_d| [rad/s]
    torque: tuple = (1.5e6, 6.0e5, 2.0e5)  #: |tau2|, |tau3|, |tau4| [N m]
    reach_margin: float = 0.05           #: keep |EG| this far inside the boom+stick annulus [m]


@dataclass(frozen=True)
class DirectCollocation:
    """How the continuous problem is transcribed."""

    N: int = 60               #: number of intervals
    degree: int = 3           #: collocation polynomial degree (>= 3 keeps the task states exactly cubic)
    scheme: str = "radau"     #: "radau" or "legendre"

    def __post_init__(self):
        if self.N < 2 or self.degree < 3 or self.scheme not in ("radau", "legendre"):
            raise SwingfreeError(f"DirectCollocation needs N >= 2, degree >= 3, scheme radau|legendre; got {self}")


@dataclass(frozen=True)
class PlannerSettings:
    """Algorithm options of the planner."""

    transcription: DirectCollocation = field(default_factory=DirectCollocation)  #: grid and scheme
    solver: str = "ipopt"             #: NLP solver plugin of CasADi (only IPOPT is supported)
    linear_solver: str = "mumps"      #: IPOPT's linear solver
    compiled: bool | None = None      #: compile the NLP derivatives to C (cached on disk); None: if a compiler exists
    max_iter: int = 400               #: solver iteration limit
    max_cpu_time: float = 60.0        #: solver time limit [s]
    tol: float = 1e-5                 #: IPOPT tolerance of the scaled optimality error (1e-4 stops before the swing is minimised)
    constr_viol_tol: float = 1e-6     #: IPOPT tolerance of the constraint violation (scaled variables)
    mu_strategy: str = "monotone"     #: IPOPT barrier update ("monotone" took 48 iterations on Fig. 5b, "adaptive" 69)
    mu_init: float = 0.01             #: IPOPT initial barrier parameter
    w_stability: float = 100.0        #: weight of -z
    w_swing: float = 1.0              #: weight of the mean squared swing [1/rad^2]
    w_jerk: float = 1e-2              #: weight of the mean squared normalised jerk
    w_time: float = 1.0               #: weight of t_f [1/s] when the duration is free
    smoothing: float = 100.0          #: smooth-max width of the body moments [N m]
    resim_us_tol: float = 0.005       #: allowed |predicted - re-simulated| min u_s
    resim_rest: float = 3.0           #: rest simulated after t_f [s]
    limits: Limits = field(default_factory=Limits)  #: motion limits
    robust_sling: tuple = ()          #: relative sling-length errors the plan must also bring to rest, e.g. (-0.2, 0.2)
    print_level: int = 0              #: IPOPT print level

    def __post_init__(self):
        # a list of errors (from a problem file or a caller) is kept as a tuple: settings are hashable
        try:
            errors = tuple(float(e) for e in self.robust_sling)
        except (TypeError, ValueError):
            errors = None
        if errors is None or any(e <= -0.9 or e == 0.0 for e in errors) or len(set(errors)) != len(errors):
            raise SwingfreeError(f"PlannerSettings.robust_sling must hold distinct non-zero relative errors > -0.9; "
                                 f"got {self.robust_sling!r}")
        object.__setattr__(self, "robust_sling", errors)


@dataclass(frozen=True)
class PlanRequest:
    """What is wanted: from a start state to an end pose at rest."""

    start_pose: tuple                 #: (x_H, y_H, phi) at t = 0 [m, m, rad]
    end_pose: tuple                   #: (x_H, y_H, phi) at t_f
    t_f: float                        #: duration [s] (initial guess when free_time)
    mode: PathMode = PathMode.LINE    #: path freedom
    dphi: float = math.radians(20.0)  #: bucket angle freedom in line/corridor/free [rad]
    corridor_width: float = 0.5       #: half width of the corridor [m]
    u_min: float | None = None        #: floor on u_s^dyn (None: no floor)
    free_time: bool = False           #: minimise the duration
    t_f_bounds: tuple = (1.0, 60.0)   #: bounds of a free duration [s]
    initial_swing: float = 0.0        #: sling angle from the vertical at t = 0 [rad]
    initial_swing_rate: float = 0.0   #: its rate [rad/s]
    x0: tuple | None = None           #: measured start state (15,) [p, p_d, p_dd, xp]; overrides the above
    name: str = "plan"                #: label

    @classmethod
    def from_problem(cls, problem, mode: str | None = None, free_time: bool | None = None, **changes) -> "PlanRequest":
        """The request of a problem file: its quintic's start and end, duration and [plan] options."""
        plan = problem.plan
        req = cls(
            start_pose=(problem.x_h, problem.y_start, problem.phi),
            end_pose=(problem.x_h, problem.y_end, problem.phi),
            t_f=problem.t_f,
            mode=PathMode(mode or plan.get("mode", "line")),
            dphi=plan.get("dphi", math.radians(20.0)),
            corridor_width=plan.get("corridor_width", 0.5),
            u_min=plan.get("u_min"),
            free_time=plan.get("free_time", False) if free_time is None else free_time,
            t_f_bounds=(plan.get("t_f_min", 1.0), plan.get("t_f_max", 60.0)),
            initial_swing=problem.initial_swing,
            initial_swing_rate=problem.initial_swing_rate,
            name=problem.name,
        )
        return replace(req, **changes)


@dataclass
class PlanResult:
    """A plan: status, the collocation solution and its re-simulation.

    Arrays: ``xs`` shape (N + 1, 15) states at the interval starts, ``us``
    shape (N, 3) task jerk per interval, ``t0`` the plan's time origin.
    """

    status: PlanStatus
    message: str
    suggestion: str
    request: PlanRequest
    t0: float
    t_f: float
    xs: np.ndarray
    us: np.ndarray
    z: float
    ceiling: float
    predicted: dict
    solver: dict
    resim: object = None
    resim_summary: dict = field(default_factory=dict)
    binding: str = ""
    _ik_rates: object = None

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS

    def task(self, ts):
        """Task pose, rate and acceleration (p, p_d, p_dd), each (N, 3), at absolute times ``ts`` [s].

        Exact: with piecewise-constant jerk the task states are piecewise cubic,
        which the collocation polynomials (degree >= 3) represent exactly.
        Before t0 and after t0 + t_f the pose holds its end value at rest.
        """
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        n = self.us.shape[0]
        h = self.t_f / n
        tau = np.clip(ts - self.t0, 0.0, self.t_f)
        k = np.minimum((tau / h).astype(int), n - 1)
        s = (tau - k * h)[:, None]
        x = self.xs[k]
        u = self.us[k]
        p0, v0, a0 = x[:, 0:3], x[:, 3:6], x[:, 6:9]
        p = p0 + v0 * s + a0 * s**2 / 2 + u * s**3 / 6
        v = v0 + a0 * s + u * s**2 / 2
        a = a0 + u * s
        outside = (ts < self.t0) | (ts > self.t0 + self.t_f)
        v[outside] = 0.0
        a[outside] = 0.0
        return p, v, a

    def sample(self, ts):
        """Actuated joints (q, q_d, q_dd), each shape (N, 3) [rad, rad/s, rad/s^2], at absolute times ``ts``."""
        p, v, a = self.task(ts)
        out = self._ik_rates(p.T, v.T, a.T)
        return tuple(np.asarray(o, dtype=float).T for o in out)

    def trajectory(self) -> "PlanTrajectory":
        """The plan as a trajectory the simulator accepts."""
        return PlanTrajectory(self)

    def summary(self) -> dict:
        """JSON-ready summary: solver, objective, prediction and re-simulated metrics."""
        return {
            "status": self.status.value, "message": self.message, "suggestion": self.suggestion,
            "binding": self.binding, "mode": self.request.mode.value, "free_time": self.request.free_time,
            "t_f": self.t_f, "z": self.z, "ceiling": self.ceiling, "solver": self.solver,
            "predicted": self.predicted, **self.resim_summary,
        }


class PlanTrajectory:
    """A ``PlanResult`` seen as a trajectory: ``evaluate(ts)`` samples the plan."""

    def __init__(self, plan: PlanResult):
        self.plan = plan
        self.t_motion = plan.t0 + plan.t_f
        self.breakpoints = (plan.t0, self.t_motion)

    def symbolic(self, t):
        """The plan in closed form in ``t`` (CasADi SX), so that its re-simulation runs compiled.

        The piecewise-constant cubic coefficients are ``casadi.pw_const`` of t; the
        pose holds its end values at rest outside the plan, as in ``PlanResult.task``.
        """
        plan = self.plan
        n = plan.us.shape[0]
        h = plan.t_f / n
        tau = ca.fmin(ca.fmax(t - plan.t0, 0.0), plan.t_f)
        changes = ca.DM(h * np.arange(1, n))
        coeffs = np.hstack([plan.xs[:n, 0:9], plan.us, h * np.arange(n)[:, None]])  # (n, 13)
        c = [ca.pw_const(tau, changes, ca.DM(coeffs[:, i])) for i in range(13)]
        s = tau - c[12]
        p0, v0, a0, u = (ca.vertcat(*c[i:i + 3]) for i in (0, 3, 6, 9))
        inside = ca.logic_and(t >= plan.t0, t <= plan.t0 + plan.t_f)
        p = p0 + v0 * s + a0 * s**2 / 2 + u * s**3 / 6
        v = ca.if_else(inside, v0 + a0 * s + u * s**2 / 2, 0.0)
        a = ca.if_else(inside, a0 + u * s, 0.0)
        return tuple(plan._ik_rates(p, v, a))

    def evaluate(self, ts):
        return self.plan.sample(ts)


@dataclass(frozen=True)
class _Collocation:
    """Second-order collocation on one interval, local time tau in [0, 1].

    The passive accelerations at the d collocation points define a polynomial
    of degree d - 1 (the Lagrange interpolant); velocity and position are its
    exact first and second integrals from the interval's start state:
    v(tau) = v0 + h sum_j a_j L1_j(tau), q(tau) = q0 + h tau v0 + h^2 sum_j a_j L2_j(tau).
    """

    tau: np.ndarray  #: 0 and the collocation points, shape (d + 1,)
    A1: np.ndarray   #: L1_j(tau_i), shape (d, d)
    A2: np.ndarray   #: L2_j(tau_i), shape (d, d)
    b1: np.ndarray   #: L1_j(1), shape (d,)
    b2: np.ndarray   #: L2_j(1), shape (d,)
    B: np.ndarray    #: quadrature weights of the collocation points, shape (d,)


def _collocation(degree: int, scheme: str) -> _Collocation:
    pts = np.asarray(ca.collocation_points(degree, scheme))
    d = degree
    A1, A2, b1, b2, B = np.zeros((d, d)), np.zeros((d, d)), np.zeros(d), np.zeros(d), np.zeros(d)
    for j in range(d):
        basis = np.polynomial.Polynomial([1.0])
        for r in range(d):
            if r != j:
                basis *= np.polynomial.Polynomial([-pts[r], 1.0]) / (pts[j] - pts[r])
        L1 = basis.integ(lbnd=0.0)
        L2 = L1.integ(lbnd=0.0)
        A1[:, j], A2[:, j], b1[j], b2[j], B[j] = L1(pts), L2(pts), L1(1.0), L2(1.0), L1(1.0)
    return _Collocation(np.append(0.0, pts), A1, A2, b1, b2, B)


class Planner:
    """Builds the collocation NLP once for a model geometry and settings, then plans and re-plans.

    Parameters
    ----------
    model : Excavator
        The machine; its scenario parameters (payload mass, sling length, k, b)
        are NLP parameters, so one planner serves every payload.
    settings : PlannerSettings
    """

    def __init__(self, model: Excavator, settings: PlannerSettings | None = None):
        self.model = model
        self.settings = settings or PlannerSettings()
        t = time.perf_counter()
        self._build()
        self.build_time = time.perf_counter() - t
        self._last: PlanResult | None = None
        self._last_model = model
        qa, qad = ca.SX.sym("qa", 3), ca.SX.sym("qad", 3)
        jac = ca.jacobian(ca.vertcat(*kin.task_pose(model.params, qa, kin.CA)), qa)
        self._task_rates = ca.Function("task_rates", [qa, qad], [jac, ca.jtimes(jac @ qad, qa, qad)])

    # ------------------------------------------------------------------ NLP
    def _constants(self) -> np.ndarray:
        """Numeric tail of the NLP parameter vector: weights and limits (see ``_P_NAMES``)."""
        st, lim = self.settings, self.settings.limits
        return np.array([st.w_stability, st.w_time, st.w_swing, st.w_jerk, lim.joint_speed, *lim.torque,
                         lim.task_jerk, lim.phi_jerk], dtype=float)

    def _point_function(self) -> ca.Function:
        """Per collocation point, in implicit form: the passive accelerations ``a`` are algebraic
        variables and the equations of motion (15) of theta1, theta5, s are residuals, written with
        the cheap d'Alembert inverse dynamics. Returns the residual, the path constraints, the
        running costs, and u_s and the sling angle for reporting. ``c`` is the constants part of the
        NLP parameters."""
        st, m = self.settings, self.model
        fn = m.parametric
        x = ca.SX.sym("x", NX)
        a = ca.SX.sym("a", 3)       # [theta1_dd, theta5_dd, s_dd]
        u = ca.SX.sym("u", NU)
        sp = ca.SX.sym("sp", len(SCENARIO_PARAMS))
        z = ca.SX.sym("z")
        c = ca.SX.sym("c", len(_P_NAMES) - _P_CONST)
        joint_speed, torque, jerk_scale = c[4], c[5:8], ca.vertcat(c[8], c[8], c[9])
        p, pd, pdd, xp = x[0:3], x[3:6], x[6:9], x[9:15]
        qa, qad, qadd = m.ik_rates(p, pd, pdd)
        q = ca.vertcat(xp[0], qa, xp[1], xp[2])
        qd = ca.vertcat(xp[3], qad, xp[4], xp[5])
        qdd = ca.vertcat(a[0], qadd, a[1], a[2])
        q_id = fn["inverse_dynamics"](q, qd, qdd, sp)
        f_raw, _, dy, _ = fn["support_forces"](q, qd, sp)
        residual = (q_id + fn["support_jacobian"](q, sp).T @ f_raw)[list(kin.PASSIVE)] * 1e-4
        us_exact, _, _, moments = fn["stability"](q, qd, qdd, sp)
        res, ov = restoring_overturning(moments, st.smoothing)
        tau = q_id[1:4]
        psi_raw = kin.sling_angle(m.params, q)
        psi = ca.atan2(ca.sin(psi_raw), ca.cos(psi_raw))  # wrapped: theta5 is kept in (-pi, pi]
        psi_d = qd[0] + qd[1] + qd[2] + qd[3] + qd[4]
        omega2 = m.params.g / sp[1]
        gx = p[0] - m.params.L4x * ca.cos(p[2]) - m.params.L1x
        gy = p[1] - m.params.L4x * ca.sin(p[2]) - m.params.L1y
        path = ca.vertcat(
            (res - z * ov) * 1e-5,                 # >= 0: stability epigraph
            f_raw * 1e-5,                          # <= 0: supports press (N >= 0)
            dy * 1e2,                              # <= 0: supports compressed
            qad / joint_speed,                     # in [-1, 1]
            tau / torque,                          # in [-1, 1]
            gx**2 + gy**2,                         # reach annulus
            x[0:6],                                # task pose and rate bounds between the nodes
        )
        cost_swing = psi**2 + psi_d**2 / omega2
        cost_jerk = ca.sumsqr(u / jerk_scale)
        outs = [residual, path, cost_swing, cost_jerk, us_exact, psi]
        cse = ca.cse(ca.vertcat(*[ca.vec(o) for o in outs]))
        sizes = np.cumsum([0] + [int(o.numel()) for o in outs])
        outs = [cse[int(sizes[i]):int(sizes[i + 1])] for i in range(len(outs))]
        return ca.Function(
            "point", [x, a, u, sp, z, c], outs,
            ["x", "a", "u", "sp", "z", "c"], ["residual", "path", "cost_swing", "cost_jerk", "us", "psi"],
        )

    def _stage_function(self, point: ca.Function) -> ca.Function:
        """One interval: (local variables, NLP parameters) -> (constraints, running cost).

        Local variables (scaled): the interval's start node (``nx``: the task state
        and one passive state per sling length), z and T, the passive accelerations
        at its collocation points ((3, d) per sling length), its jerk (3), and the
        next node. Constraint rows: the gap to the next node (``nx``), the
        equations of motion (3 d per sling length), then per collocation point its
        path constraints (``npath`` for the nominal sling, the passive ones for
        each other length).
        """
        d = self.settings.transcription.degree
        col = self._col
        nx, errors = self._nx, self._models
        n_acc = 3 * d * len(errors)
        w = ca.SX.sym("w", 2 * nx + 2 + n_acc + NU)
        P = ca.SX.sym("P", self._np)
        xs, z, T = w[0:nx], w[nx], w[nx + 1]
        acc_all = w[nx + 2:nx + 2 + n_acc]
        u = w[nx + 2 + n_acc:nx + 2 + n_acc + NU]
        xn = w[nx + 2 + n_acc + NU:]
        inv_n, c = P[5], P[_P_CONST:len(_P_NAMES)]
        h = T * inv_n
        scale = ca.DM(self._xscale)
        ends, residuals = [], []
        paths = [[] for _ in range(d)]
        cost = 0
        for m in range(len(errors)):
            sp_m = self._sling_params(P, m)
            o = 9 + 6 * m
            q0, v0 = xs[o:o + 3] * scale[o:o + 3], xs[o + 3:o + 6] * scale[o + 3:o + 6]
            acc = ca.reshape(acc_all[3 * d * m:3 * d * (m + 1)], 3, d) * ca.repmat(ca.DM(_A_SCALE), 1, d)
            for i in range(d):
                q_i = q0 + h * col.tau[i + 1] * v0 + h**2 * (acc @ ca.DM(col.A2[i]))
                v_i = v0 + h * (acc @ ca.DM(col.A1[i]))
                x_i = ca.vertcat(_cubic(xs[0:9], u, col.tau[i + 1] * h), q_i, v_i)
                res, path, cs, cj = point(x_i, acc[:, i], u, sp_m, z, c)[0:4]
                residuals.append(res)
                paths[i].append(path if m == 0 else path[list(_PASSIVE_ROWS)])
                cost += col.B[i] * P[_P_NAMES.index("w_swing")] * cs * inv_n / len(errors)
                if m == 0:
                    cost += col.B[i] * P[_P_NAMES.index("w_jerk")] * cj * inv_n
            q1 = q0 + h * v0 + h**2 * (acc @ ca.DM(col.b2))
            v1 = v0 + h * (acc @ ca.DM(col.b1))
            ends += [q1 / scale[o:o + 3], v1 / scale[o + 3:o + 6]]
        gap = xn - ca.vertcat(_cubic(xs[0:9], u, h), *ends)
        g = ca.vertcat(gap, *residuals, *[r for rows in paths for r in rows])
        return ca.Function("stage", [w, P], [g, cost])

    def _sling_params(self, P, m: int):
        """Scenario parameters of model m: the nominal ones, the sling length scaled by its error (an NLP parameter)."""
        if m == 0:
            return P[0:4]
        return ca.vertcat(P[0], P[1] * (1 + P[len(_P_NAMES) + m - 1]), P[2], P[3])

    def _terminal_function(self, point: ca.Function) -> ca.Function:
        """The end: (last node, z, T; NLP parameters) -> (rest in equilibrium, 3 per sling length; linear objective)."""
        nx = self._nx
        w = ca.SX.sym("w", nx + 2)
        P = ca.SX.sym("P", self._np)
        z, T, ft = w[nx], w[nx + 1], P[4]
        x = w[0:nx] * ca.DM(self._xscale)
        res = []
        for m in range(len(self._models)):
            sp_m = self._sling_params(P, m)
            x_m = ca.vertcat(x[0:9], x[9 + 6 * m:15 + 6 * m])
            res.append(point(x_m, ca.DM.zeros(3), ca.DM.zeros(NU), sp_m, z, P[_P_CONST:len(_P_NAMES)])[0])
        obj = (1 - ft) * (-P[_P_NAMES.index("w_stability")] * z) + ft * P[_P_NAMES.index("w_time")] * T
        return ca.Function("terminal", [w, P], [ca.vertcat(*res), obj])

    def _build(self):
        tr = self.settings.transcription
        n, d = tr.N, tr.degree
        self._col = _collocation(d, tr.scheme)
        point = self._point_function()
        self._point = point
        errors = self.settings.robust_sling
        self._models = (0.0, *errors)  # relative sling-length error of every model, the nominal first
        self._np = len(_P_NAMES) + len(errors)  # NLP parameters: _P_NAMES, then the sling-length errors
        mm = len(self._models)
        self._nx = nx = 9 + 6 * mm     # a node: task state and one passive state per model
        self._xscale = self._expand(_X_SCALE)
        # variables node after node: node k's state, then interval k's accelerations and jerk;
        # z and T are two variables at the end, shared by every node
        stride = nx + 3 * d * mm + NU
        nodes = np.arange(n + 1)[:, None] * stride
        self._ix_x = nodes + np.arange(nx)                          # (n + 1, nx)
        self._ix_ac = nodes[:n] + nx + np.arange(3 * d * mm)         # (n, 3 d per model)
        self._ix_u = nodes[:n] + nx + 3 * d * mm + np.arange(NU)     # (n, 3)
        self._ix_z, self._ix_T = n * stride + nx, n * stride + nx + 1
        self._nw = n * stride + nx + 2
        node = np.hstack([self._ix_x, np.full((n + 1, 2), [self._ix_z, self._ix_T])])  # (n + 1, 17)
        stage_index = np.hstack([node[:n], self._ix_ac, self._ix_u, self._ix_x[1:]])
        terminal_index = node[n][None, :]
        self._blocks = [Block(self._stage_function(point), stage_index),
                        Block(self._terminal_function(point), terminal_index)]
        self._npath = int(point.size1_out(point.index_out("path")))
        # kind of every constraint row: -1 dynamics (equalities), else the index of the path constraint
        n_dyn = nx + 3 * d * mm
        point_kind = np.r_[np.arange(self._npath), np.tile(_PASSIVE_ROWS, mm - 1)]
        stage_kind = np.r_[np.full(n_dyn, -1), np.tile(point_kind, d)]
        self._row_kind = np.r_[np.tile(stage_kind, n), np.full(3 * mm, -1)]
        self._solvers = {}
        compiled = self.settings.compiled
        if compiled is None:
            compiled = compiler_available()
        self._compiled = bool(compiled)
        # compile (or load) the derivatives now, so that the first plan does not pay for it
        self._solver_for(np.ones(self._row_kind.size, dtype=bool))

    def _solver_for(self, keep: np.ndarray):
        """The IPOPT solver of the NLP whose constraint rows are ``keep``; built once per row set."""
        key = keep.tobytes()
        if key not in self._solvers:
            nlp, derivs, info = build_nlp(self._blocks, self._nw, self._np, keep, compiled=self._compiled)
            self._library = info
            self._solvers[key] = ca.nlpsol("swingfree_ocp", "ipopt", nlp, {**self._solver_options(), **derivs})
        return self._solvers[key]

    def _solver_options(self) -> dict:
        st = self.settings
        if st.solver != "ipopt":
            raise SwingfreeError(f"PlannerSettings.solver must be 'ipopt' (got {st.solver!r})")
        return {
            "print_time": False, "calc_lam_p": False, "no_nlp_grad": True,
            "ipopt.print_level": st.print_level, "ipopt.sb": "yes", "ipopt.max_iter": st.max_iter,
            "ipopt.tol": st.tol, "ipopt.constr_viol_tol": st.constr_viol_tol, "ipopt.acceptable_tol": 1e-4,
            "ipopt.acceptable_iter": 5, "ipopt.linear_solver": st.linear_solver,
            "ipopt.mu_strategy": st.mu_strategy, "ipopt.mu_init": st.mu_init, "ipopt.max_cpu_time": st.max_cpu_time,
        }

    # ------------------------------------------------------------------ bounds
    def _path_bounds(self, state_lo, state_hi):
        """Bounds (lo, hi) of the path constraints of one collocation point, each (npath,)."""
        lim = self.settings.limits
        lo_r, hi_r = kin.reach(self.model.params)
        lo = [0.0, -np.inf, -np.inf, -np.inf, -np.inf, -1, -1, -1, -1, -1, -1, (lo_r + lim.reach_margin) ** 2]
        hi = [np.inf, 0.0, 0.0, 0.0, 0.0, 1, 1, 1, 1, 1, 1, (hi_r - lim.reach_margin) ** 2]
        # a task coordinate fixed at the nodes (with zero rate and acceleration) is fixed in between:
        # an equality there would only make the constraint Jacobian rank-deficient
        fixed = state_lo[0:6] == state_hi[0:6]
        lo = np.r_[lo, np.where(fixed, -np.inf, state_lo[0:6])]
        hi = np.r_[hi, np.where(fixed, np.inf, state_hi[0:6])]
        return lo, hi

    def _state_bounds(self, req: PlanRequest):
        lim = self.settings.limits
        (_, ys_, ps_), (xf, yf, pf) = req.start_pose, req.end_pose
        lo = np.full(NX, -np.inf)
        hi = np.full(NX, np.inf)
        ylo, yhi = min(ys_, yf), max(ys_, yf)
        plo, phi_ = min(ps_, pf), max(ps_, pf)
        if req.mode is PathMode.PAPER:
            xlo = xhi = xf
            plo_, phi2 = plo, phi_
        elif req.mode is PathMode.LINE:
            xlo = xhi = xf
            plo_, phi2 = plo - req.dphi, phi_ + req.dphi
        elif req.mode is PathMode.CORRIDOR:
            xlo, xhi = xf - req.corridor_width, xf + req.corridor_width
            plo_, phi2 = plo - req.dphi, phi_ + req.dphi
        else:
            xlo, xhi = -np.inf, np.inf
            ylo, yhi = -np.inf, np.inf
            plo_, phi2 = plo - req.dphi, phi_ + req.dphi
        lo[0:3], hi[0:3] = [xlo, ylo, plo_], [xhi, yhi, phi2]
        lo[3:6], hi[3:6] = [-lim.task_speed, -lim.task_speed, -lim.phi_speed], [lim.task_speed, lim.task_speed, lim.phi_speed]
        lo[6:9], hi[6:9] = [-lim.task_accel, -lim.task_accel, -lim.phi_accel], [lim.task_accel, lim.task_accel, lim.phi_accel]
        fixed_x = xlo == xhi
        fixed_phi = plo_ == phi2
        for i, fixed in ((0, fixed_x), (2, fixed_phi)):
            if fixed:
                lo[[i + 3, i + 6]] = 0.0
                hi[[i + 3, i + 6]] = 0.0
        ulo = np.array([-lim.task_jerk, -lim.task_jerk, -lim.phi_jerk])
        uhi = -ulo
        if fixed_x:
            ulo[0] = uhi[0] = 0.0
        if fixed_phi:
            ulo[2] = uhi[2] = 0.0
        end = np.concatenate([[xf, yf, pf], np.zeros(6)])
        return lo, hi, ulo, uhi, end

    # ------------------------------------------------------------------ API
    def ceiling(self, req: PlanRequest, sp=None) -> float:
        """Stability ceiling: u_s at rest in the end pose (and the start, when it starts at rest)."""
        m = self._model_for(sp)
        values = []
        poses = [req.end_pose] + ([req.start_pose] if req.x0 is None and req.initial_swing == 0 and req.initial_swing_rate == 0 else [])
        for pose in poses:
            q = m.equilibrium(m.inverse_kinematics(*pose))
            values.append(m.stability(q, np.zeros(6), np.zeros(6)))
        return float(min(values))

    def _model_for(self, sp) -> Excavator:
        if sp is None:
            return self.model
        return Excavator.from_params(self.model.params.replace(**dict(zip(SCENARIO_PARAMS, map(float, sp)))))

    def start_state(self, req: PlanRequest, model: Excavator | None = None) -> np.ndarray:
        """Scaled-free start state (15,): the request's measured x0, or rest at the start pose with its swing."""
        if req.x0 is not None:
            return np.asarray(req.x0, dtype=float)
        m = model or self.model
        qa0 = m.inverse_kinematics(*req.start_pose)
        xp0 = initial_state(m, qa0, req.initial_swing, req.initial_swing_rate)
        return np.concatenate([req.start_pose, np.zeros(6), xp0])

    def plan(self, request, model: Excavator | None = None, warm: PlanResult | None = None, t0: float = 0.0) -> PlanResult:
        """Plan a motion for ``request`` (a PlanRequest or a problem) on ``model`` (default: the planner's).

        The payload mass, sling length, k and b are taken from ``model``; it must
        share the planner model's geometry.
        """
        if not isinstance(request, PlanRequest):
            model = model or request.model
            request = PlanRequest.from_problem(request)
        model = model or self.model
        self._check_geometry(model)
        if request.free_time and request.u_min is None:
            raise SwingfreeError("a free-time plan needs a stability floor: set u_min (CLI --u-min or [plan] u_min)")
        tr = self.settings.transcription
        n = tr.N
        sp = model.scenario_values
        x0 = self.start_state(request, model)
        for pose, what in ((request.start_pose, "start"), (request.end_pose, "end")):
            try:
                model.inverse_kinematics(*pose)
            except SwingfreeError as exc:
                raise type(exc)(f"{what} pose: {exc}") from exc
        ceiling = self.ceiling(request, sp)
        if request.u_min is not None and request.u_min > ceiling:
            return self._unreachable_floor(request, ceiling, t0, model)
        lo, hi, ulo, uhi, end = self._state_bounds(request)
        # bounds of every scaled decision variable; every sling length starts from the same state
        lbx_s = np.tile(self._expand(lo) / self._xscale, (n + 1, 1))
        ubx_s = np.tile(self._expand(hi) / self._xscale, (n + 1, 1))
        lbx_s[0] = ubx_s[0] = self._expand(x0) / self._xscale
        lbx_s[n, :3] = ubx_s[n, :3] = end[:3]
        lbx_s[n, 3:9] = ubx_s[n, 3:9] = 0.0
        rates = 9 + 6 * np.arange(len(self._models))[:, None] + np.arange(3, 6)
        lbx_s[n, rates.ravel()] = ubx_s[n, rates.ravel()] = 0.0
        lbu, ubu = np.tile(ulo, (n, 1)), np.tile(uhi, (n, 1))
        z_lo = request.u_min if request.u_min is not None else 0.0
        if request.free_time:
            t_lo, t_hi = request.t_f_bounds
        else:
            t_lo = t_hi = request.t_f
        lbx, ubx = np.full(self._nw, -np.inf), np.full(self._nw, np.inf)
        lbx[self._ix_x], ubx[self._ix_x] = lbx_s, ubx_s
        lbx[self._ix_u], ubx[self._ix_u] = lbu, ubu
        lbx[self._ix_z], ubx[self._ix_z] = z_lo, ceiling
        lbx[self._ix_T], ubx[self._ix_T] = t_lo, t_hi
        plo, phi = self._path_bounds(lo, hi)
        kind = self._row_kind  # dynamics rows are equalities, path rows take their point's bounds
        lbg = np.where(kind < 0, 0.0, plo[kind])
        ubg = np.where(kind < 0, 0.0, phi[kind])
        keep = np.isfinite(lbg) | np.isfinite(ubg)  # rows unbounded for this request are left out
        w0 = self._initial_guess(request, x0, end, warm, t0, model)
        w0 = np.clip(w0, lbx, ubx)
        pvec = np.concatenate([sp, [1.0 if request.free_time else 0.0, 1.0 / n], self._constants(), self._models[1:]])
        solver = self._solver_for(keep)
        t = time.perf_counter()
        sol = solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg[keep], ubg=ubg[keep], p=pvec)
        solve_time = time.perf_counter() - t
        stats = solver.stats()
        wopt = np.asarray(sol["x"]).ravel()
        fixed = lbx == ubx
        wopt[fixed] = lbx[fixed]  # IPOPT may relax fixed bounds by ~1e-8; the start and end are exact
        g = np.zeros(keep.size)
        g[keep] = np.asarray(sol["g"]).ravel()
        result = self._result(request, model, wopt, sp, ceiling, stats, solve_time, t0,
                              np.where(keep, lbg, -np.inf), np.where(keep, ubg, np.inf), g)
        self._last = result
        return result

    def replan(self, state, t_now: float, request: PlanRequest | None = None) -> PlanResult:
        """Re-plan from a measured state at time ``t_now`` [s] of the last plan, to the same end.

        ``state`` is the 15-vector [p, p_d, p_dd, xp] (see ``state_from_joints``).
        The remaining duration is the last plan's end time minus ``t_now``; the
        solve is warm-started from the last plan.
        """
        last = self._last
        if last is None and request is None:
            raise SwingfreeError("replan needs a previous plan or a request")
        base = request or last.request
        t_end = (last.t0 + last.t_f) if last is not None else base.t_f
        remaining = t_end - t_now
        if remaining <= 0.1:
            raise SwingfreeError(f"nothing left to re-plan: t_now = {t_now:.3f} s is past the plan's end {t_end:.3f} s")
        req = replace(base, x0=tuple(np.asarray(state, dtype=float)), t_f=remaining,
                      start_pose=tuple(np.asarray(state, dtype=float)[:3]))
        return self.plan(req, model=self._last_model, warm=last, t0=t_now)

    def state_from_joints(self, qa, qad, qadd, xp) -> np.ndarray:
        """Planner state (15,) from measured actuated joints (q, q_d, q_dd) and passive state xp (6,)."""
        p = kin.task_pose(self.model.params, np.asarray(qa, float))
        j, jdq = (np.asarray(v) for v in self._task_rates(np.asarray(qa, float), np.asarray(qad, float)))
        pd = j @ np.asarray(qad, float)
        pdd = j @ np.asarray(qadd, float) + jdq.ravel()
        return np.concatenate([np.array(p, float), pd, pdd, np.asarray(xp, float)])

    # ------------------------------------------------------------------ internals
    def _expand(self, x) -> np.ndarray:
        """States [task 9, passive 6] (last axis) with the passive part repeated for every sling length."""
        x = np.asarray(x, dtype=float)
        return np.concatenate([x[..., :9]] + [x[..., 9:15]] * len(self._models), axis=-1)

    def _check_geometry(self, model: Excavator):
        a, b = model.params, self.model.params
        diff = [k for k in a.names() if k not in SCENARIO_PARAMS and getattr(a, k) != getattr(b, k)]
        if diff:
            raise SwingfreeError(f"the planner was built for another machine geometry (differs in {diff}); build a Planner for this model")

    def _initial_guess(self, req, x0, end, warm, t0, model=None):
        n = self.settings.transcription.N
        t_f = req.t_f
        t_nodes = np.arange(n + 1) / n * t_f
        t_coll = np.concatenate([(k + self._col.tau[1:]) / n * t_f for k in range(n)])
        m = model or self.model

        def guess(ts):
            if warm is not None:
                p, v, a = warm.task(t0 + ts)
                if warm.resim is not None:  # the verified passive motion, with its accelerations
                    sim = warm.resim
                    cols = [c[:, i] for c in (sim.q, sim.qd, sim.qdd) for i in (0, 4, 5)]
                    xa = np.column_stack([np.interp(t0 + ts, sim.ts, c) for c in cols])
                    return np.hstack([p, v, a, xa[:, :6]]), xa[:, 6:]
                xp = np.array([np.interp(t0 + ts, warm.t0 + np.linspace(0, warm.t_f, warm.xs.shape[0]), warm.xs[:, 9 + i])
                               for i in range(6)]).T
                return np.hstack([p, v, a, xp]), np.zeros((ts.size, 3))
            # the quintic along the straight line, with the passive state moving linearly from the
            # start to rest in the end pose (a simulated quintic as the guess took more iterations)
            prof = [np.asarray(v) for v in _quintic_guess(x0[:3], end[:3], t_f, ts)]
            frac = np.clip(ts / t_f, 0, 1)[:, None]
            xp = x0[9:15] * (1 - frac) + frac * np.r_[x0[9], _theta5_rest(m, end), x0[11], 0, 0, 0]
            xp[:, [0, 2]] = x0[[9, 11]]
            return np.hstack([*prof[:3], xp]), np.zeros((ts.size, 3))

        xs = guess(t_nodes)[0]
        ac = guess(t_coll)[1]
        xs[0] = x0
        if warm is not None:
            tm = t0 + (np.arange(n) + 0.5) / n * t_f
            k = np.minimum(((tm - warm.t0) / (warm.t_f / warm.us.shape[0])).astype(int), warm.us.shape[0] - 1)
            us = warm.us[np.clip(k, 0, None)]
            z0 = warm.z
        else:
            tm = (np.arange(n) + 0.5) / n * t_f
            us = _quintic_guess(x0[:3], end[:3], t_f, tm)[3]
            z0 = 1.0
        w = np.zeros(self._nw)
        w[self._ix_x] = self._expand(xs) / self._xscale
        w[self._ix_ac] = np.tile((ac / _A_SCALE).reshape(n, -1), (1, len(self._models)))
        w[self._ix_u] = us
        w[self._ix_z], w[self._ix_T] = z0, t_f
        return w

    def _result(self, req, model, w, sp, ceiling, stats, solve_time, t0, lbg, ubg, g):
        n, d = self.settings.transcription.N, self.settings.transcription.degree
        xs = (w[self._ix_x] * self._xscale)[:, :NX]  # the nominal sling length
        ac = w[self._ix_ac][:, :3 * d].reshape(n * d, 3) * _A_SCALE
        us = w[self._ix_u]
        z, t_f = float(w[self._ix_z]), float(w[self._ix_T])
        h = t_f / n
        s_loc = np.tile(self._col.tau[1:] * h, n)[:, None]
        xk, uk = np.repeat(xs[:n, 0:9], d, axis=0), np.repeat(us, d, axis=0)
        p, v, acc = xk[:, 0:3], xk[:, 3:6], xk[:, 6:9]
        task = np.hstack([p + v * s_loc + acc * s_loc**2 / 2 + uk * s_loc**3 / 6,
                          v + acc * s_loc + uk * s_loc**2 / 2, acc + uk * s_loc])
        col, ak = self._col, ac.reshape(n, d, 3)
        q0, v0 = np.repeat(xs[:n, 9:12], d, axis=0), np.repeat(xs[:n, 12:15], d, axis=0)
        qc = q0 + s_loc * v0 + h**2 * np.einsum("ij,kjc->kic", col.A2, ak).reshape(n * d, 3)
        vc = v0 + h * np.einsum("ij,kjc->kic", col.A1, ak).reshape(n * d, 3)
        xc = np.hstack([task, qc, vc])
        ret = stats.get("return_status", "")
        if ret == "Invalid_Option":  # e.g. an HSL linear solver that is not installed
            raise SwingfreeError(f"IPOPT rejected its options (PlannerSettings.linear_solver = "
                                 f"{self.settings.linear_solver!r}; CasADi bundles 'mumps')")
        pts = self._point.map(n * d)(xc.T, ac.T, np.repeat(us, d, axis=0).T, sp, z, self._constants())
        us_pred = np.asarray(pts[4]).ravel()
        psi_pred = np.asarray(pts[5]).ravel()
        viol = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        dyn = self._row_kind < 0
        predicted = {
            "min_us_dyn": float(np.min(us_pred)),
            "max_swing_deg": float(np.degrees(np.max(np.abs(psi_pred)))),
            "max_defect": float(np.max(viol[dyn])),
            "max_path_violation": float(np.max(viol[~dyn])),
        }
        solver = {"return_status": ret, "iterations": int(stats.get("iter_count", -1)),
                  "build_time": self.build_time, "solve_time": solve_time,
                  "derivatives": "compiled" if self._compiled else "interpreted"}
        result = PlanResult(status=PlanStatus.SUCCESS, message="", suggestion="", request=req, t0=t0, t_f=t_f,
                            xs=xs, us=us, z=z, ceiling=ceiling, predicted=predicted, solver=solver,
                            _ik_rates=model.ik_rates)
        self._last_model = model
        if ret in ("Solve_Succeeded", "Solved_To_Acceptable_Level"):
            return self._verify(result, model)
        binding = self._binding(viol[~dyn], viol[dyn], req)
        result.binding = binding
        if ret in ("Infeasible_Problem_Detected", "Restoration_Failed", "Local_Infeasibility") or "nfeasib" in ret:
            result.status = PlanStatus.INFEASIBLE
            result.message = f"no motion satisfies the constraints (solver: {ret}); most violated: {binding}"
        elif ret in ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded"):
            result.status = PlanStatus.ITERATION_LIMIT
            result.message = f"the solver stopped after {solver['iterations']} iterations; most violated: {binding}"
        else:
            result.status = PlanStatus.SOLVER_ERROR
            result.message = f"the solver failed: {ret}; most violated: {binding}"
        result.suggestion = _SUGGESTIONS.get(binding.split(" ")[0], "relax the limits or lengthen t_f")
        return result

    def _unreachable_floor(self, req, ceiling, t0, model) -> PlanResult:
        n = self.settings.transcription.N
        return PlanResult(
            status=PlanStatus.INFEASIBLE, request=req, t0=t0, t_f=req.t_f,
            message=(f"the floor u_min = {req.u_min} is above the stability ceiling {ceiling:.4f} "
                     "(u_s at rest in the end pose): no motion can hold it"),
            suggestion=f"lower u_min below {ceiling:.4f}, or choose an end pose closer to the machine",
            binding="stability", xs=np.zeros((n + 1, NX)), us=np.zeros((n, NU)), z=float("nan"),
            ceiling=ceiling, predicted={}, solver={"return_status": "not solved", "iterations": 0,
                                                   "build_time": self.build_time, "solve_time": 0.0},
            _ik_rates=model.ik_rates)

    def _binding(self, path_viol, defect_viol, req) -> str:
        names = ["stability", "support-force-A", "support-force-B", "contact-A", "contact-B",
                 "joint-speed-2", "joint-speed-3", "joint-speed-4", "torque-2", "torque-3", "torque-4", "reach",
                 "x_H", "y_H", "phi", "x_H-rate", "y_H-rate", "phi-rate"]
        kind = self._row_kind[self._row_kind >= 0]
        per = np.array([path_viol[kind == k].max(initial=0.0) for k in range(self._npath)])
        k = int(np.argmax(per))
        if per[k] <= 1e-6:
            return "dynamics (the end at rest cannot be reached in t_f)" if defect_viol.max(initial=0) > 1e-6 else "none"
        return f"{names[k]} (violation {per[k]:.3g})"

    def _verify(self, result: PlanResult, model: Excavator) -> PlanResult:
        """Re-simulate on the unilateral model; mark the plan failed if it disagrees or breaks a constraint."""
        st = self.settings
        x0 = result.xs[0]
        sim = simulate(model, result.trajectory(), result.t0 + result.t_f + st.resim_rest, x0=x0[9:15],
                       settings=SimulationSettings(), t0=result.t0)
        summary = summarize(sim)
        result.resim = sim
        result.resim_summary = summary
        gap = abs(summary["min_us_dyn"] - result.predicted["min_us_dyn"])
        result.predicted["resim_min_us_gap"] = gap
        floor = result.request.u_min
        if summary["liftoff_intervals"]:
            result.status = PlanStatus.RESIM_VIOLATION
            result.message = f"re-simulation lifts support {summary['liftoff_intervals'][0]['support']} off the ground"
            result.suggestion = "raise u_min or lengthen t_f"
        elif floor is not None and summary["min_us_dyn"] < floor - st.resim_us_tol:
            result.status = PlanStatus.RESIM_VIOLATION
            result.message = f"re-simulated min u_s {summary['min_us_dyn']:.4f} is below the floor {floor}"
            result.suggestion = "refine the grid (larger N)"
        elif gap > st.resim_us_tol:
            result.status = PlanStatus.RESIM_MISMATCH
            result.message = (f"re-simulated min u_s {summary['min_us_dyn']:.4f} differs from the prediction "
                              f"{result.predicted['min_us_dyn']:.4f} by {gap:.4f}")
            result.suggestion = "refine the grid (larger N or degree)"
        else:
            result.message = "solved and verified by re-simulation"
        robust = []
        for err in self._models[1:]:  # the other sling lengths the plan was made for
            other = model.with_sling_scaled(1 + err)
            s = summarize(simulate(other, result.trajectory(), result.t0 + result.t_f + st.resim_rest,
                                   x0=x0[9:15], settings=SimulationSettings(), t0=result.t0))
            robust.append({"sling_length_error": err, **{k: s[k] for k in _ROBUST_KEYS}})
            if s["liftoff_intervals"] and result.status is PlanStatus.SUCCESS:
                result.status = PlanStatus.RESIM_VIOLATION
                result.message = f"with the sling {err:+.0%} long the re-simulation lifts a support"
                result.suggestion = "raise u_min or lengthen t_f"
        if robust:
            result.resim_summary["robust"] = robust
        return result


#: re-simulated metrics reported for each extra sling length of a robust plan
_ROBUST_KEYS = ("min_us_dyn", "residual_swing_deg", "max_swing_deg", "liftoff_intervals")

_SUGGESTIONS = {
    "stability": "lower u_min, lengthen t_f or widen dphi (the floor cannot be held)",
    "support-force-A": "lengthen t_f or lower the payload mass (support A would lift)",
    "support-force-B": "lengthen t_f (support B would lift)",
    "contact-A": "lengthen t_f or lower the payload mass (support A would lift)",
    "contact-B": "lengthen t_f",
    "joint-speed-2": "lengthen t_f or raise Limits.joint_speed",
    "joint-speed-3": "lengthen t_f or raise Limits.joint_speed",
    "joint-speed-4": "lengthen t_f or raise Limits.joint_speed",
    "torque-2": "lengthen t_f or raise Limits.torque",
    "torque-3": "lengthen t_f or raise Limits.torque",
    "torque-4": "lengthen t_f or raise Limits.torque",
    "reach": "move the poses inside the workspace",
    "dynamics": "lengthen t_f or relax the rate limits",
    "x_H": "widen the corridor", "y_H": "check the start and end heights", "phi": "widen dphi",
    "x_H-rate": "lengthen t_f or raise Limits.task_speed", "y_H-rate": "lengthen t_f or raise Limits.task_speed",
    "phi-rate": "lengthen t_f or raise Limits.phi_speed",
}


def _cubic(x, u, s):
    """Task state (p, p_d, p_dd), 9 values, after time s from x = (p, p_d, p_dd) under constant jerk u."""
    p, v, a = x[0:3], x[3:6], x[6:9]
    return ca.vertcat(p + v * s + a * s**2 / 2 + u * s**3 / 6, v + a * s + u * s**2 / 2, a + u * s)


def _theta5_rest(model: Excavator, end) -> float:
    q = model.equilibrium(model.inverse_kinematics(*end[:3]))
    return float(q[4])


def _quintic_guess(p0, pf, t_f, ts):
    """The paper's quintic (1) per task coordinate from p0 to pf (3,): (p, p_d, p_dd, p_ddd), each (N, 3)."""
    profiles = [Quintic(float(a), float(b), t_f) for a, b in zip(p0, pf)]
    p, v, a = (np.column_stack(c) for c in zip(*(q.values(ts) for q in profiles)))
    return p, v, a, np.column_stack([q.jerk(ts) for q in profiles])


@functools.lru_cache(maxsize=8)
def _planner_for(geometry: ExcavatorParams, settings: PlannerSettings) -> Planner:
    return Planner(Excavator.from_params(geometry), settings)


def planner_for(model: Excavator, settings: PlannerSettings | None = None) -> Planner:
    """A planner for ``model``'s geometry, built once per geometry and settings in this process."""
    geometry = model.params.replace(**{k: getattr(ExcavatorParams.paper(), k) for k in SCENARIO_PARAMS})
    return _planner_for(geometry, settings or PlannerSettings())
