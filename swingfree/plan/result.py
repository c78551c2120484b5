"""What a plan returns: its status, the solution, its prediction and its re-simulation.

A ``PlanResult`` is built once, after it has been classified, and is frozen
(its arrays are read-only). It samples itself on any grid (``result.sample``)
and is a trajectory for the simulator (``result.trajectory()``).
"""

from __future__ import annotations

import enum
from dataclasses import asdict, dataclass, field

import casadi as ca
import numpy as np

from ..metrics import RunSummary
from .request import PlanRequest


class PlanStatus(str, enum.Enum):
    """Outcome of a plan; anything but SUCCESS comes with a message and a suggestion."""

    SUCCESS = "success"
    INFEASIBLE = "infeasible"                   #: no feasible point (or a floor above the ceiling)
    ITERATION_LIMIT = "iteration_limit"         #: the solver stopped at max_iter or max_cpu_time
    SOLVER_ERROR = "solver_error"               #: the solver failed otherwise
    RESIM_MISMATCH = "resimulation_mismatch"    #: re-simulation disagrees with the prediction
    RESIM_VIOLATION = "resimulation_violation"  #: re-simulation breaks a constraint (lift-off, floor, rest)


@dataclass(frozen=True)
class Prediction:
    """The collocation solution's own account of the motion (at the collocation points)."""

    min_us_dyn: float = float("nan")          #: smallest u_s^dyn
    max_swing_deg: float = float("nan")       #: largest |sling angle| [deg]
    max_defect: float = float("nan")          #: largest violation of the dynamics rows (scaled)
    max_path_violation: float = float("nan")  #: largest violation of the path rows (scaled)
    resim_min_us_gap: float = float("nan")    #: |predicted - re-simulated| min u_s

    def as_dict(self) -> dict:
        """The JSON keys: none for a plan that was never solved, no gap for one never re-simulated."""
        if np.isnan(self.min_us_dyn):
            return {}
        return {k: v for k, v in asdict(self).items() if not (k == "resim_min_us_gap" and np.isnan(v))}


@dataclass(frozen=True)
class SolverStats:
    """How the NLP solve went."""

    return_status: str = "not solved"  #: IPOPT's return status
    iterations: int = 0                #: IPOPT iterations
    build_time: float = 0.0            #: planner build (NLP, derivatives) [s]
    solve_time: float = 0.0            #: NLP solve wall time [s]
    derivatives: str = ""              #: "compiled" or "interpreted"

    def as_dict(self) -> dict:
        out = asdict(self)
        if not self.derivatives:
            out.pop("derivatives")
        return out


@dataclass(frozen=True)
class RobustCheck:
    """The re-simulation of a robust plan on one of its extra sling lengths or payload masses."""

    sling_length_error: float   #: relative error of the sling length (0 for an extra mass)
    min_us_dyn: float           #: smallest u_s^dyn
    residual_swing_deg: float   #: largest |swing| after t_f [deg]
    max_swing_deg: float        #: largest |swing| [deg]
    liftoff_intervals: tuple    #: intervals with a support off the ground
    mass_error: float = 0.0     #: relative error of the payload mass (0 for an extra sling length)

    def as_dict(self) -> dict:
        return {**asdict(self), "liftoff_intervals": list(self.liftoff_intervals)}


def _frozen(a) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class PlanResult:
    """A plan: status, the collocation solution and its re-simulation.

    Arrays: ``xs`` shape (N + 1, 15) states [p, p_d, p_dd, xp] at the interval
    starts, ``us`` shape (N, 3) task jerk per interval; ``t0`` is the plan's time
    origin [s] (0, or the time of a re-plan).
    """

    status: PlanStatus            #: outcome
    message: str                  #: what happened, one line
    suggestion: str               #: what to relax ("" on success)
    binding: str                  #: the most violated constraint ("" when solved)
    request: PlanRequest          #: what was asked
    t0: float                     #: time origin [s]
    t_f: float                    #: duration [s]
    xs: np.ndarray                #: node states, (N + 1, 15)
    us: np.ndarray                #: jerk per interval, (N, 3)
    z: float                      #: the floor of u_s^dyn the NLP reached
    ceiling: float                #: u_s at rest in the end pose
    predicted: Prediction         #: the collocation's own account
    solver: SolverStats           #: how the solve went
    ik_rates: ca.Function = field(repr=False)  #: the IK of the model planned for: (p, p_d, p_dd) -> joints
    model: object = field(default=None, repr=False)  #: the ``Excavator`` planned for (a re-plan continues on it)
    resim: object = None          #: ``SimulationResult`` of the verifying re-simulation (None if not solved)
    resim_summary: RunSummary | None = None  #: its metrics
    robust: tuple = ()            #: ``RobustCheck`` per extra sling length
    clearance: dict | None = None  #: smallest clearance of the re-simulation from the scene: value [m], where, when
    refined_from: tuple = ()      #: the coarser grids (N) whose plans disagreed with their re-simulation

    def __post_init__(self):
        object.__setattr__(self, "xs", _frozen(self.xs))
        object.__setattr__(self, "us", _frozen(self.us))

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS

    @property
    def N(self) -> int:
        """Number of intervals of the grid the plan was solved on."""
        return int(self.us.shape[0])

    def task(self, ts):
        """Task pose, rate and acceleration (p, p_d, p_dd), each (N, 3), at absolute times ``ts`` [s]
        (see ``PlanTrajectory.task``)."""
        return self.trajectory().task(ts)

    def sample(self, ts):
        """Actuated joints (q, q_d, q_dd), each shape (N, 3) [rad, rad/s, rad/s^2], at absolute times ``ts``."""
        return self.trajectory().sample(ts)

    def trajectory(self) -> "PlanTrajectory":
        """The plan as a trajectory the simulator accepts."""
        return PlanTrajectory(self.t0, self.t_f, self.xs, self.us, self.ik_rates)

    def summary(self) -> dict:
        """JSON-ready summary: status, solver, objective, prediction and re-simulated metrics."""
        out = {
            "status": self.status.value, "message": self.message, "suggestion": self.suggestion,
            "binding": self.binding, "mode": self.request.mode.value, "free_time": self.request.free_time,
            "t_f": self.t_f, "z": self.z, "ceiling": self.ceiling, "N": self.N, "refined_from": list(self.refined_from),
            "solver": self.solver.as_dict(), "predicted": self.predicted.as_dict(),
        }
        if self.clearance is not None:
            out.update(self.clearance)
        if self.resim_summary is not None:
            out.update(self.resim_summary.as_dict())
        if self.robust:
            out["robust"] = [r.as_dict() for r in self.robust]
        return out


class PlanTrajectory:
    """A planned motion as a trajectory: piecewise-constant task jerk from ``t0`` for ``t_f``.

    ``xs`` (N + 1, 15) node states and ``us`` (N, 3) jerk as in ``PlanResult``;
    ``ik_rates`` maps task (p, p_d, p_dd) to the actuated joints.
    """

    def __init__(self, t0: float, t_f: float, xs, us, ik_rates):
        self.t0, self.t_f, self.xs, self.us, self.ik_rates = float(t0), float(t_f), xs, us, ik_rates
        self.t_motion = self.t0 + self.t_f
        self.breakpoints = (self.t0, self.t_motion)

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
        x, u = self.xs[k], self.us[k]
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
        out = self.ik_rates(p.T, v.T, a.T)
        return tuple(np.asarray(o, dtype=float).T for o in out)

    def symbolic(self, t):
        """The plan in closed form in ``t`` (CasADi SX), so that its re-simulation runs compiled.

        The piecewise-constant cubic coefficients are ``casadi.pw_const`` of t; the
        pose holds its end values at rest outside the plan, as in ``task``.
        """
        n = self.us.shape[0]
        h = self.t_f / n
        tau = ca.fmin(ca.fmax(t - self.t0, 0.0), self.t_f)
        changes = ca.DM(h * np.arange(1, n))
        coeffs = np.hstack([self.xs[:n, 0:9], self.us, h * np.arange(n)[:, None]])  # (n, 13)
        c = [ca.pw_const(tau, changes, ca.DM(coeffs[:, i])) for i in range(13)]
        s = tau - c[12]
        p0, v0, a0, u = (ca.vertcat(*c[i:i + 3]) for i in (0, 3, 6, 9))
        inside = ca.logic_and(t >= self.t0, t <= self.t0 + self.t_f)
        p = p0 + v0 * s + a0 * s**2 / 2 + u * s**3 / 6
        v = ca.if_else(inside, v0 + a0 * s + u * s**2 / 2, 0.0)
        a = ca.if_else(inside, a0 + u * s, 0.0)
        return tuple(self.ik_rates(p, v, a))

    def evaluate(self, ts):
        return self.sample(ts)
