"""Hybrid simulation of the slewing machine: prescribed arm and slew, four unilateral tyres.

A path parallel to ``swingfree.simulate`` (whose engines are written for the
planar model's two supports): the passive state ``xp = [theta1, theta5, s, phi,
psi]`` and its rates are integrated by scipy's ``solve_ivp`` (DOP853 unless told)
on a right-hand side fused with the motion's closed form. Each tyre carries its
spring-damper force only while ``gap = max(dy, dy + b/k dyd) < 0``; a gap
crossing zero ends the piece (terminal event) and the contact modes are decided
again from the state (ties at gap = 0 by the gap's rate, as the planar
simulator does), so that the right-hand side is smooth inside each piece. The
run stops when the pitch or the roll reaches ``settings.overturn_pitch``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.integrate

from ..errors import SimulationError
from ..fastcall import BufferedFunction
from ..simulate import ContactEvent, SimulationSettings
from ..trajectories import quintic_values
from . import kinematics as kin3
from .model import SlewingExcavator, full_coordinates
from .params import SlewingParams

_I, _II = list(kin3.PASSIVE), list(kin3.ACTUATED)
NP = len(_I)
#: output row layout: q, qd, qdd (9 each), us_dyn, us per edge (4), normal forces, dy, gap, tau (4 each), swing
_ROW = {"q": slice(0, 9), "qd": slice(9, 18), "qdd": slice(18, 27), "us_dyn": 27, "us_edges": slice(28, 32),
        "normal": slice(32, 36), "dy": slice(36, 40), "gap": slice(40, 44), "tau": slice(44, 48), "swing": 48}


@dataclass(frozen=True)
class SlewMotion:
    """The slew angle theta0(t): the paper's rest-to-rest quintic from ``start`` to ``end`` in ``t_f``."""

    start: float  #: slew angle at t = 0 [rad]
    end: float    #: slew angle from t_f on [rad]
    t_f: float    #: duration [s], > 0

    def __post_init__(self):
        if not (math.isfinite(self.start) and math.isfinite(self.end) and self.t_f > 0 and math.isfinite(self.t_f)):
            raise SimulationError(f"SlewMotion needs finite angles and a duration > 0 s, got {self}")


class SlewingTrajectory:
    """Prescribed joints [theta2, theta3, theta4, theta0]: a planar arm motion and a slew motion together.

    Parameters
    ----------
    arm : object with ``symbolic(t)`` (CasADi expressions of theta2..theta4 and rates),
        ``evaluate(ts)``, ``t_motion`` and ``breakpoints``, e.g. ``TaskSpaceTrajectory``
    slew : SlewMotion
    """

    def __init__(self, arm, slew: SlewMotion):
        self.arm, self.slew = arm, slew
        self.t_motion = max(float(arm.t_motion), slew.t_f)
        self.breakpoints = tuple(sorted({*arm.breakpoints, 0.0, slew.t_f}))
        t = ca.SX.sym("t")
        sym = arm.symbolic(t)
        if sym is None:
            raise SimulationError("the slewing simulator needs an arm motion with a closed form (symbolic)")
        s = quintic_values(t, slew.start, slew.end, slew.t_f, ca)
        self._fn = ca.Function("slewing_motion", [t], [ca.vertcat(a, b) for a, b in zip(sym, s)])

    def symbolic(self, t):
        """(qa, qad, qadd), each a CasADi 4-vector [theta2, theta3, theta4, theta0] in the scalar ``t``."""
        return tuple(self._fn(t))

    def evaluate(self, ts):
        """Joint samples (qa, qad, qadd), each shape (N, 4), at times ``ts`` (N,) [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        out = self._fn.map(ts.size)(ts[None, :])
        return tuple(np.asarray(o).T for o in out)


@dataclass
class SlewingResult:
    """Time series of a slewing simulation; arrays are time-major.

    Attributes
    ----------
    ts : (N,) s
    q, qd, qdd : (N, 9) coordinates [theta1..theta5, s, phi, theta0, psi] and rates (rad, m)
    us_dyn : (N,) u_s^dyn, the minimum over the support polygon's edges
    us_edges : (N, 4) u_s per edge (``kinematics.EDGES``)
    critical : (N,) index of the critical edge
    normal_forces, dy, gap : (N, 4) ground reaction [N] (>= 0), deformation [m], contact function [m] per tyre
    tau : (N, 4) driving torques [tau2, tau3, tau4, tau0] [N m]
    swing : (N,) spherical swing: the sling's angle from the downward vertical [rad], >= 0
    t_motion : end of the prescribed motion [s]
    events : contact changes, in time order (``support`` one of ``kinematics.SUPPORTS``)
    """

    ts: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    us_dyn: np.ndarray
    us_edges: np.ndarray
    normal_forces: np.ndarray
    dy: np.ndarray
    gap: np.ndarray
    tau: np.ndarray
    swing: np.ndarray
    t_motion: float
    events: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    @property
    def critical(self) -> np.ndarray:
        """Index (N,) of the critical edge at each sample (into ``kinematics.EDGES``)."""
        return np.argmin(self.us_edges, axis=1)

    def columns(self) -> dict:
        """Name -> (N,) array of every series, SI and radians (for CSV output); tyres and edges by name."""
        cols = {"t": self.ts}
        for suffix, arr in (("", self.q), ("_d", self.qd), ("_dd", self.qdd)):
            cols.update({name + suffix: arr[:, i] for i, name in enumerate(kin3.Q_NAMES)})
        cols["us_dyn"] = self.us_dyn
        cols.update({f"us_{edge}": self.us_edges[:, i] for i, edge in enumerate(kin3.EDGES)})
        cols["critical_edge"] = self.critical.astype(float)
        for prefix, arr in (("N", self.normal_forces), ("dy", self.dy)):
            cols.update({f"{prefix}_{tyre}": arr[:, i] for i, tyre in enumerate(kin3.SUPPORTS)})
        cols.update({name: self.tau[:, i] for i, name in enumerate(("tau2", "tau3", "tau4", "tau0"))})
        cols["swing_deg"] = np.degrees(self.swing)
        return cols

    def critical_edge(self) -> str:
        """The edge of the smallest u_s^dyn over the run."""
        return kin3.EDGES[int(self.critical[int(np.argmin(self.us_dyn))])]


class _Machine:
    """The fused Functions of one model and one motion: right-hand side, contact functions, output rows."""

    def __init__(self, model: SlewingExcavator, trajectory):
        t, xp, mode = ca.SX.sym("t"), ca.SX.sym("xp", 2 * NP), ca.SX.sym("mode", len(kin3.SUPPORTS))
        qa, qad, qadd = trajectory.symbolic(t)
        f = model.functions
        fq, fqd = full_coordinates(xp[:NP], qa), full_coordinates(xp[NP:], qad)
        qdd_p = model.passive_outputs(xp, qa, qad, qadd, mode)[0]
        fqdd = full_coordinates(qdd_p, qadd)
        f_raw, gap, dy, _ = f["support_forces"](fq, fqd)
        dyd, _, frate = f["support_rates"](fq, fqd, fqdd)
        us_dyn, us_e, _, _, _ = f["stability"](fq, fqd, fqdd)
        tau = f["inverse_dynamics"](fq, fqd, fqdd)[_II]
        rhs = model.passive_rhs(xp, qa, qad, qadd, mode)
        pts = f["points"](fq)
        sling = pts[kin3.POINTS.index("R"), :] - pts[kin3.POINTS.index("P"), :]
        swing = ca.atan2(ca.sqrt(sling[0] ** 2 + sling[2] ** 2), -sling[1])  # from the downward vertical
        row = ca.vertcat(fq, fqd, fqdd, us_dyn, us_e, -mode * f_raw, dy, gap, tau, swing)
        self.rhs = BufferedFunction(ca.Function("rhs", [t, xp, mode], [rhs]))
        self.contact = BufferedFunction(ca.Function("contact", [t, xp, mode], [gap, dy, dyd, frate]))
        self.rows = ca.Function("rows", [t, xp, mode], [row])
        self.k_tyre = 0.5 * model.params.planar.k

    def rows_at(self, ts, xs, mode) -> np.ndarray:
        """Output rows (n, 49) of n samples in one contact mode."""
        n = len(ts)
        out = self.rows.map(n)(np.asarray(ts, float)[None, :], np.asarray(xs, float).T, np.tile(mode[:, None], n))
        return np.asarray(out).T


def decide_mode(machine: _Machine, t: float, x, hint, tol: float = 1e-10) -> np.ndarray:
    """Contact mode (4,) consistent with the state; ties at |gap| <= tol [m] go by the gap's rate."""
    gap, _, dyd, frate = (v.copy() for v in machine.contact(t, x, hint))
    mode = np.zeros(len(kin3.SUPPORTS))
    for i in range(mode.size):
        if abs(gap[i]) > tol:
            mode[i] = 1.0 if gap[i] < 0 else 0.0
        else:
            rate = dyd[i] if dyd[i] <= 0.0 else frate[i] / machine.k_tyre
            mode[i] = 1.0 if rate < 0 else 0.0
    return mode


def _events(machine: _Machine, mode, unilateral: bool, limit: float) -> list:
    events = []
    if unilateral:
        for i in range(len(kin3.SUPPORTS)):
            def gap_event(t, x, i=i):
                return machine.contact(t, x, mode)[0][i]
            gap_event.terminal, gap_event.direction = True, 1.0 if mode[i] else -1.0
            events.append(gap_event)

            def dy_event(t, x, i=i):
                return machine.contact(t, x, mode)[1][i]
            dy_event.terminal, dy_event.direction = False, 1.0
            events.append(dy_event)

    def overturn(t, x):
        return max(abs(x[0]), abs(x[3])) - limit
    overturn.terminal, overturn.direction = True, 1.0
    events.append(overturn)
    return events


def _rhs_of(machine: _Machine, mode):
    """The right-hand side (t, x) -> x_dot in one contact mode."""
    return lambda t, x: machine.rhs(t, x, mode)[0].copy()


def initial_state(model: SlewingExcavator, qa0, swing: float = 0.0, swing_rate: float = 0.0,
                  swing_out: float = 0.0) -> np.ndarray:
    """Passive state (10,) at static equilibrium for qa0 = [theta2, theta3, theta4, theta0], the payload
    deflected by ``swing`` [rad] in the boom plane (rate ``swing_rate`` [rad/s]) and ``swing_out`` across it."""
    q = model.equilibrium(qa0)
    x = np.r_[q[_I], np.zeros(NP)]
    x[1] += swing
    x[4] += swing_out
    x[NP + 1] = swing_rate
    return x


def simulate_slewing(model: SlewingExcavator, trajectory: SlewingTrajectory, t_end: float, *, x0=None,
                     initial_swing: float = 0.0, initial_swing_rate: float = 0.0,
                     settings: SimulationSettings | None = None) -> SlewingResult:
    """Simulate the slewing machine for a prescribed motion of theta2..theta4 and theta0 from t = 0 to ``t_end`` [s].

    ``settings.method`` "cvodes" (the planar default) runs DOP853 here; the tolerances, output rate,
    unilateral flag, segment limit and overturning limit (on pitch and roll) are the planar ones.
    """
    settings = settings or SimulationSettings()
    if not t_end > 0:
        raise SimulationError(f"t_end must be > 0 s, got {t_end!r}")
    method = "DOP853" if settings.method == "cvodes" else settings.method
    machine = _Machine(model, trajectory)
    qa0 = trajectory.evaluate([0.0])[0][0]
    x = initial_state(model, qa0, initial_swing, initial_swing_rate) if x0 is None else np.asarray(x0, float).copy()
    n = int(math.floor(t_end * settings.output_rate + 1e-9)) + 1
    grid = np.arange(n) / settings.output_rate
    grid = np.append(grid, t_end) if grid[-1] < t_end - 1e-12 else grid
    bounds = sorted({b for b in trajectory.breakpoints if 0.0 < b < t_end} | {float(t_end)})
    mode = decide_mode(machine, 0.0, x, np.ones(4)) if settings.unilateral else np.ones(4)
    t, rows, log, pieces, nfev = 0.0, [], [], 0, 0
    while t < t_end:
        if pieces > settings.max_segments:
            raise SimulationError(f"more than {settings.max_segments} contact changes before t = {t:.3f} s")
        t_stop = next(b for b in bounds if b > t)
        piece_mode = mode.copy()
        evs = _events(machine, piece_mode, settings.unilateral, settings.overturn_pitch)
        sol = scipy.integrate.solve_ivp(_rhs_of(machine, piece_mode), (t, t_stop),
                                        x, method=method, rtol=settings.rtol, atol=settings.atol, events=evs,
                                        dense_output=True)
        if sol.status < 0:
            raise SimulationError(f"integration failed at t = {sol.t[-1]:.4f} s: {sol.message}")
        pieces, nfev = pieces + 1, nfev + int(sol.nfev)
        t_new = float(sol.t[-1])
        inside = grid[(grid >= t - 1e-9) & (grid < t_new - 1e-9)]
        if inside.size:
            rows.append((inside, machine.rows_at(inside, sol.sol(inside).T, mode)))
        if settings.unilateral:
            for i, name in enumerate(kin3.SUPPORTS):
                log += [ContactEvent(float(te), name, "liftoff") for te in sol.t_events[2 * i + 1]]
        x = sol.y[:, -1].copy()
        if sol.status == 1 and sol.t_events[-1].size:
            log.append(ContactEvent(t_new, "machine", "overturned"))
            t_end = t_new
            break
        if sol.status == 1:  # a tyre's contact changed: decide every tyre's mode from the state
            new = decide_mode(machine, t_new, x, mode)
            dy = machine.contact(t_new, x, new)[1]
            for i in np.flatnonzero(new != mode):
                kind = ("engage" if dy[i] < -1e-9 else "touchdown") if new[i] else "release"
                log.append(ContactEvent(t_new, kin3.SUPPORTS[i], kind))
            mode = new
        t = t_new
    rows.append((np.array([t_end]), machine.rows_at([t_end], x[None, :], mode)))
    log.sort(key=lambda e: e.t)
    ts = np.concatenate([r[0] for r in rows])
    r = np.vstack([r[1] for r in rows])
    return SlewingResult(ts=ts, q=r[:, _ROW["q"]], qd=r[:, _ROW["qd"]], qdd=r[:, _ROW["qdd"]],
                         us_dyn=r[:, _ROW["us_dyn"]], us_edges=r[:, _ROW["us_edges"]],
                         normal_forces=r[:, _ROW["normal"]], dy=r[:, _ROW["dy"]], gap=r[:, _ROW["gap"]],
                         tau=r[:, _ROW["tau"]], swing=r[:, _ROW["swing"]], t_motion=trajectory.t_motion, events=log,
                         stats={"segments": pieces, "rhs_evaluations": nfev})


def slewing_model(problem) -> SlewingExcavator:
    """The slewing machine of a ``problem.Problem``: its planar machine (payload, supports), its track if given."""
    overrides = {} if problem.track is None else {"track": problem.track}
    return SlewingExcavator.from_params(SlewingParams.paper(planar=problem.model.params, **overrides))


def simulate_problem(problem, settings: SimulationSettings | None = None) -> SlewingResult:
    """Simulate a problem with ``[machine] model = "slewing"``: its baseline arm motion, slewing from
    ``problem.slew[0]`` to ``problem.slew[1]`` with the same quintic timing, from rest at equilibrium."""
    if problem.machine != "slewing":
        raise SimulationError(f"problem {problem.name!r} has [machine] model = {problem.machine!r}, not \"slewing\"")
    if problem.events:
        raise SimulationError(f"problem {problem.name!r}: the slewing simulator has no [events] yet")
    trajectory = SlewingTrajectory(problem.trajectory, SlewMotion(problem.slew[0], problem.slew[1], problem.t_f))
    return simulate_slewing(slewing_model(problem), trajectory, problem.t_end, initial_swing=problem.initial_swing,
                            initial_swing_rate=problem.initial_swing_rate, settings=settings or problem.simulation)
