"""Integration of the passive coordinates piece by piece, for the hybrid simulator (``simulate``).

A *piece* runs in one contact mode from a start state until the next bound
(a breakpoint of the motion, a payload change, the end) or a terminal event:
a support's contact function ``gap`` crossing zero (the mode changes), the
base pitch reaching the overturning limit, a slack sling becoming taut. On
the way it returns the passive state and every output row
(``outputs.ROWS``) at the output samples strictly inside the piece, and the
lift-off instants (dy crossing zero upwards), which end nothing.

Two engines integrate a piece:

``CvodesEngine`` (method ``"cvodes"``, the default)
    CasADi's CVODES (Adams, functional iteration: the model is not stiff) on
    the closed-form right-hand side of the trajectory. One integrator call
    covers ``chunk`` output samples, the next one twice as many (up to
    ``MAX_CALL``) while nothing happens, and the last one ends exactly at the
    bound, so that CVODES never steps across it; the integrator's output grid
    is the sample grid, so there is no interpolation and no Python in the
    stepping. After each call the rows of all its samples come from one
    mapped Function, and the event functions are checked for sign changes
    between consecutive samples; a crossing is located by
    ``scipy.optimize.brentq`` on the integrator started from the last sample
    before it (to 1e-12 s), and the piece ends there.
``ScipyEngine`` (a ``solve_ivp`` method, e.g. ``"DOP853"``)
    scipy's integrator with terminal events and dense output, as before; used
    for trajectories without a closed form (sampled plans).

Sign changes are detected between output samples (5 ms apart at 200 Hz; the
DOP853 engine checks them between its steps, typically 20-60 ms apart).
"""

from __future__ import annotations

import functools
import math
import os
import shutil
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.integrate
import scipy.optimize

from . import kinematics as kin
from . import outputs as out
from .errors import SimulationError
from .fastcall import BufferedFunction, DirectBuffer, MappedFunction
from .model import SCENARIO_PARAMS, Excavator

#: event columns: gap_A, gap_B (terminal, contact change), dy_A, dy_B (lift-off, logged only),
#: overturning (|theta1| - limit), sling tightening (|P - R0| - L)
N_EVENTS = 6
ROOT_XTOL = 1e-12  #: time tolerance of a located event [s]
MAX_CALL = 2048  #: output samples of the longest CVODES call


class NoClosedForm(SimulationError):
    """The trajectory has no ``symbolic`` form for CVODES to integrate."""


@dataclass
class Piece:
    """What one integrated piece gives back (see the module docstring)."""

    t_end: float                 #: where the piece stopped [s]
    x_end: np.ndarray            #: state there, (6,) (or the extended plant's (n_x,))
    stop: str                    #: "bound", "contact", "overturn" or "sling"
    flips: tuple = ()            #: supports (0 = A, 1 = B) whose gap crossed zero at t_end
    liftoffs: list = field(default_factory=list)  #: (t [s], support) where dy crossed zero upwards
    ts: np.ndarray = None        #: output sample times strictly inside the piece, (n,)
    xs: np.ndarray = None        #: states there, (n, 6) (or (n, n_x))
    rows: np.ndarray = None      #: output rows there, (n, len(outputs.ROWS))
    nfev: int = 0                #: right-hand side evaluations


@dataclass(frozen=True)
class EventSpec:
    """Which events a piece watches."""

    mode: tuple                  #: contact mode (1 = loaded) of A and B
    unilateral: bool             #: supports can lift off: the gap and dy events are active
    overturn_pitch: float        #: |theta1| [rad] that ends the run
    sling: tuple | None = None   #: (x_R0, y_R0, L) of a slack sling, or None

    def directions(self) -> np.ndarray:
        """+1: the event fires when its function rises through 0; -1: when it falls."""
        return np.array([1.0 if self.mode[0] else -1.0, 1.0 if self.mode[1] else -1.0, 1.0, 1.0, 1.0, 1.0])

    def terminal(self) -> np.ndarray:
        return np.array([self.unilateral, self.unilateral, False, False, True, self.sling is not None])

    def active(self) -> np.ndarray:
        return np.array([self.unilateral] * 4 + [True, self.sling is not None])

    def values(self, rows: np.ndarray, xs: np.ndarray) -> np.ndarray:
        """Event functions (n, N_EVENTS) from the output rows and states of n samples."""
        e = np.empty((rows.shape[0], N_EVENTS))
        e[:, 0:2] = rows[:, out.GAP]
        e[:, 2:4] = rows[:, out.DY]
        e[:, 4] = np.abs(xs[:, 0]) - self.overturn_pitch
        if self.sling is None:
            e[:, 5] = -1.0
        else:
            e[:, 5] = np.hypot(rows[:, out.P[0]] - self.sling[0], rows[:, out.P[1]] - self.sling[1]) - self.sling[2]
        return e

    def crossings(self, before: np.ndarray, after: np.ndarray) -> np.ndarray:
        """Boolean (n, N_EVENTS): which events fire between consecutive values ``before`` and ``after``."""
        d = self.directions()
        up = (before < 0) & (after >= 0)
        down = (before > 0) & (after <= 0)
        return np.where(d > 0, up, down) & self.active()


class CvodesMachine:
    """The CasADi Functions of ``CvodesEngine`` for one machine geometry and one joint motion ``(t, theta) -> joints``.

    Shared (``machine``) by every run on that geometry and every motion of that kind:
    the scenario parameters ``sp`` (payload, sling, supports) and ``theta``, the
    motion's numbers (e.g. line, heights and duration of a quintic), are inputs,
    so a new payload or a new motion needs no new integrator. With ``compiled``
    the right-hand side and the output rows are compiled to C once (CasADi's JIT).
    """

    def __init__(self, geometry: Excavator, motion: ca.Function, rtol: float, atol: float, compiled: bool,
                 extension=None):
        n_motion, n_ext = motion.nnz_in(1), 0 if extension is None else extension.n_values
        self.n_x = 6 if extension is None else extension.n_x  #: state size (an extension appends states)
        t, xp, mode = ca.SX.sym("t"), ca.SX.sym("xp", self.n_x), ca.SX.sym("mode", 2)
        sp, theta = ca.SX.sym("sp", len(SCENARIO_PARAMS)), ca.SX.sym("theta", n_motion + n_ext)
        self.n_theta, self.compiled = n_motion + n_ext, bool(compiled)
        jit = _jit_options() if compiled else {}
        args = [t, xp, mode, sp, theta]
        if extension is None:
            qa, qad, qadd = motion(t, theta)
            xp_dot = geometry.parametric["passive_rhs"](xp, qa, qad, qadd, mode, sp)
            row = out.parametric_rows(geometry)(xp, qa, qad, qadd, mode, sp)
            self.extra_names = ()
        else:  # the extension's equations under the motion's set-points; its values follow the motion's theta
            xp_dot, row = extension.equations(geometry, t, xp, mode, sp, theta[n_motion:], *motion(t, theta[:n_motion]))
            self.extra_names = tuple(extension.extra_names)
        #: output rows per sample: ``outputs.ROWS``, then ``extra_names``
        self.n_rows = len(out.ROWS) + len(self.extra_names)
        self.rhs = ca.Function("rhs", args, [xp_dot], jit)
        rows = ca.Function("rows", args, [row], jit)
        self.rows_map = MappedFunction(rows)
        self.rows_one = DirectBuffer(rows)
        self.opts = {"reltol": rtol, "abstol": atol, "linear_multistep_method": "adams",
                     "nonlinear_solver_iteration": "functional", "max_num_steps": 200000,
                     "disable_internal_warnings": True}
        self._integrators: dict[int, DirectBuffer] = {}

    def integrator(self, n: int) -> DirectBuffer:
        """CVODES over n equal steps of a scaled time: p = (t_a, T, mode, sp, theta); outputs at t_a + T k / n."""
        fn = self._integrators.pop(n, None)
        if fn is None:
            if len(self._integrators) >= 32:  # keep the 32 last used sizes
                self._integrators.pop(next(iter(self._integrators)))
            sym = ca.MX.sym if self.compiled else ca.SX.sym  # SX inlines the right-hand side; MX calls the compiled one
            x, p, tau = sym("x", self.n_x), sym("p", 4 + len(SCENARIO_PARAMS) + self.n_theta), sym("tau")
            k = 4 + len(SCENARIO_PARAMS)
            dae = {"t": tau, "x": x, "p": p, "ode": p[1] * self.rhs(p[0] + tau * p[1], x, p[2:4], p[4:k], p[k:])}
            grid = np.arange(1, n + 1) / n
            fn = DirectBuffer(ca.integrator(f"cvodes{n}", "cvodes", dae, 0.0, grid, self.opts))
        self._integrators[n] = fn
        return fn


def _jit_options() -> dict:
    return {"jit": True, "compiler": "shell", "jit_cleanup": True,
            "jit_options": {"compiler": compiler(), "flags": ["-O1"], "verbose": False}}


def compiler() -> str | None:
    """The C compiler CasADi's JIT would use (``$CC``, gcc or cc), or None."""
    return shutil.which(os.environ.get("CC", "gcc")) or shutil.which("cc")


@functools.lru_cache(maxsize=16)
def machine(geometry: Excavator, motion: ca.Function, rtol: float, atol: float, compiled: bool,
            extension=None) -> CvodesMachine:
    """The shared ``CvodesMachine`` of a geometry, a parametric joint motion and an optional (hashable)
    extension of the plant (compiled if asked and possible)."""
    if compiled:
        try:
            return CvodesMachine(geometry, motion, rtol, atol, True, extension)
        except RuntimeError:  # the compiler failed: CasADi's virtual machine gives the same numbers
            pass
    return CvodesMachine(geometry, motion, rtol, atol, False, extension)


class CvodesEngine:
    """Pieces integrated by CVODES on a closed-form trajectory (see the module docstring).

    Parameters
    ----------
    model : Excavator
    trajectory : object with ``symbolic(t)`` returning CasADi expressions, and optionally
        ``parametric() -> (Function (t, theta) -> (qa, qad, qadd), theta)`` to share the integrators
    rtol, atol : float
        CVODES relative and absolute tolerances.
    h : float
        Output sample spacing [s].
    chunk : int
        Output samples per integrator call.
    compiled : bool or None
        Compile the shared right-hand side and outputs to C (None: if a compiler is found).
        Motions without ``parametric`` run on CasADi's virtual machine.
    extension : object or None
        Extra plant coordinates (``plantmodel.Extension``); None: the passive six of the nominal model.
    extension_values : (extension.n_values,) array
        The extension's numbers (appended to the motion's theta).
    """

    def __init__(self, model: Excavator, trajectory, rtol: float, atol: float, h: float, chunk: int = 256,
                 compiled: bool | None = None, extension=None, extension_values=()):
        geometry = Excavator.from_params(model.geometry())
        param = getattr(trajectory, "parametric", lambda: None)()
        if param is not None:
            motion, theta = param
            compiled = compiler() is not None if compiled is None else bool(compiled)
            self._m = machine(geometry, motion, rtol, atol, compiled, extension)
        else:
            t = ca.SX.sym("t")
            sym = trajectory.symbolic(t)
            if sym is None:
                raise NoClosedForm("the cvodes engine needs a trajectory with a closed form (symbolic)")
            motion, theta = ca.Function("motion", [t, ca.SX.sym("theta", 0)], list(sym)), np.zeros(0)
            self._m = CvodesMachine(geometry, motion, rtol, atol, False, extension)
        self.model, self.h, self.chunk = model, float(h), int(chunk)
        self.n_x, self.extra_names = self._m.n_x, self._m.extra_names
        self._sp = np.asarray(model.scenario_values, dtype=float)
        self._theta = np.r_[np.asarray(theta, dtype=float), np.asarray(extension_values, dtype=float)]
        self._p_tail = np.r_[self._sp, self._theta]
        self.nfev = 0

    def integrate(self, t_a: float, x_a, span: float, n: int, mode) -> np.ndarray:
        """States (n, n_x) at t_a + span k / n, k = 1..n, from state x_a at t_a."""
        if span <= 0.0:
            return np.tile(np.asarray(x_a, dtype=float), (n, 1))
        fn = self._m.integrator(n)
        try:
            xf = fn(x_a, (), np.r_[t_a, span, mode[0], mode[1], self._p_tail])[0]
        except RuntimeError as exc:
            raise SimulationError(f"CVODES failed integrating from t = {t_a:.4f} s: "
                                  f"{str(exc).splitlines()[-1]}") from exc
        self.nfev += int(fn.stats().get("nfevals", 0))
        return xf.reshape(n, self.n_x).copy()

    def rows(self, ts, xs, mode) -> np.ndarray:
        """Output rows (n, len(ROWS)) of n samples in one contact mode."""
        ts = np.asarray(ts, dtype=float)
        n = ts.size
        return self._m.rows_map(ts, xs, np.broadcast_to(np.asarray(mode, dtype=float), (n, 2)),
                                np.broadcast_to(self._sp, (n, self._sp.size)),
                                np.broadcast_to(self._theta, (n, self._theta.size)))

    def rows_one(self, t: float, x, mode) -> np.ndarray:
        """Output row (len(ROWS),) of one sample."""
        return self._m.rows_one(t, x, mode, self._sp, self._theta)[0].copy()

    def piece(self, t: float, x, t_stop: float, inside, spec: EventSpec) -> Piece:
        """Integrate from (t, x) to ``t_stop`` or the first terminal event; samples at ``inside``."""
        targets = np.append(np.asarray(inside, dtype=float), t_stop)
        xs = np.empty((targets.size, self.n_x))
        rows = np.empty((targets.size, self._m.n_rows))
        x = np.asarray(x, dtype=float)
        prev_e = spec.values(self.rows_one(t, x, spec.mode)[None, :], x[None, :])[0]
        size = self.chunk
        done, liftoffs = 0, []
        nfev0 = self.nfev
        while done < targets.size:
            k, size = self._advance(t, x, targets, xs, done, size, spec.mode)
            blk = slice(done, done + k)
            rows[blk] = self.rows(targets[blk], xs[blk], spec.mode)
            e = spec.values(rows[blk], xs[blk])
            fired = spec.crossings(np.vstack([prev_e, e[:-1]]), e)
            hit = np.flatnonzero(np.any(fired & spec.terminal(), axis=1))
            last = hit[0] if hit.size else k - 1
            for j, i in zip(*np.nonzero(fired[:last + 1, 2:4])):  # lift-offs up to a terminal event
                t_a, x_a, e_a = self._before(t, x, targets, xs, done + j, prev_e if j == 0 else e[j - 1])
                r, xr, _ = self._root(2 + int(i), spec, t_a, x_a, e_a, targets[done + j])
                if self.rows_one(r, xr, spec.mode)[out.DYD[i]] > 0:  # a lift-off only while it rises
                    liftoffs.append((r, int(i)))
            if hit.size:
                j = done + hit[0]
                t_a, x_a, e_a = self._before(t, x, targets, xs, j, prev_e if hit[0] == 0 else e[hit[0] - 1])
                return self._terminal(spec, fired[hit[0]], t_a, x_a, e_a, targets[j], liftoffs,
                                      targets[:j], xs[:j], rows[:j], nfev0)
            prev_e = e[-1]
            done += k
        n = targets.size - 1
        return Piece(float(t_stop), xs[-1].copy(), "bound", (), liftoffs, targets[:n], xs[:n], rows[:n],
                     self.nfev - nfev0)

    def _advance(self, t, x, targets, xs, done, size, mode):
        """Integrate the next samples into ``xs[done:]``; returns how many and the size of the call after it.

        Calls double in length while no event interrupts (fewer CVODES restarts) and end
        exactly at the bound, so that CVODES never steps across it.
        """
        t_prev = targets[done - 1] if done else t
        x_prev = xs[done - 1] if done else x
        rem = targets[done:]
        on = np.abs(rem - t_prev - np.arange(1, rem.size + 1) * self.h) < 1e-9
        run = rem.size if on.all() else int(np.argmin(on))
        if run == 0:  # off the sample grid (after an event, or a bound between samples): one step
            xs[done] = self.integrate(t_prev, x_prev, rem[0] - t_prev, 1, mode)[0]
            return 1, size
        n = min(run, size)
        xs[done:done + n] = self.integrate(t_prev, x_prev, n * self.h, n, mode)
        return n, min(2 * size, MAX_CALL)

    @staticmethod
    def _before(t, x, targets, xs, j, e_prev):
        """Time, state and event values of the sample before target j."""
        return (targets[j - 1], xs[j - 1], e_prev) if j > 0 else (t, x, e_prev)

    def _state_at(self, t_a, x_a, t, mode):
        return self.integrate(t_a, x_a, t - t_a, 1, mode)[0]

    def _root(self, col, spec, t_a, x_a, e_a, t_b):
        """Where event ``col`` crosses zero in (t_a, t_b]: (time, state, event values), on the far side."""
        def g(tt):
            xx = self._state_at(t_a, x_a, tt, spec.mode)
            return spec.values(self.rows_one(tt, xx, spec.mode)[None, :], xx[None, :])[0][col]

        g_b = g(t_b)
        if np.sign(g_b) == np.sign(e_a[col]) or e_a[col] == 0.0:
            r = t_b  # the crossing is within integration noise of the sample
        else:
            r = scipy.optimize.brentq(g, t_a, t_b, xtol=ROOT_XTOL, maxiter=200)
        d = spec.directions()[col]
        for k in range(4):  # step just past the root, onto the new side
            xr = self._state_at(t_a, x_a, r, spec.mode)
            er = spec.values(self.rows_one(r, xr, spec.mode)[None, :], xr[None, :])[0]
            if d * er[col] >= 0 or r >= t_b:
                break
            r = min(t_b, r + ROOT_XTOL * 4**k)
        return r, xr, er

    def _terminal(self, spec, fired, t_a, x_a, e_a, t_b, liftoffs, ts, xs, rows, nfev0) -> Piece:
        """The piece ends at the earliest terminal event in (t_a, t_b]."""
        roots = {c: self._root(c, spec, t_a, x_a, e_a, t_b) for c in np.flatnonzero(fired & spec.terminal())}
        first = min(r[0] for r in roots.values())
        cols = [c for c, r in roots.items() if r[0] <= first + 10 * ROOT_XTOL]
        r, xr, _ = roots[cols[0]]
        liftoffs = [(tl, i) for tl, i in liftoffs if tl <= r]
        stop = "overturn" if 4 in cols else ("sling" if 5 in cols else "contact")
        flips = tuple(int(c) for c in cols if c < 2)
        return Piece(float(r), xr.copy(), stop, flips, liftoffs, ts.copy(), xs.copy(), rows.copy(), self.nfev - nfev0)


class ScipyEngine:
    """Pieces integrated by scipy's ``solve_ivp`` with terminal events and dense output.

    Works for any trajectory; a closed-form one is fused into one compiled
    right-hand side of (t, x, mode), otherwise the joints come from
    ``trajectory.evaluate`` at every call.
    """

    def __init__(self, model: Excavator, trajectory, method: str, rtol: float, atol: float):
        self.model, self.trajectory = model, trajectory
        self.method, self.rtol, self.atol = method, rtol, atol
        self._dyn = _Dynamics(model, trajectory)
        fused = out.trajectory_rows(model, trajectory)
        self._fused = fused is not None
        self._rows_map = MappedFunction(fused if self._fused else out.joint_rows(model))

    def rows(self, ts, xs, mode) -> np.ndarray:
        """Output rows (n, len(ROWS)) of n samples in one contact mode."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        modes = np.broadcast_to(np.asarray(mode, dtype=float), (ts.size, 2))
        if self._fused:
            return self._rows_map(ts, xs, modes)
        qa, qad, qadd = self.trajectory.evaluate(ts)
        return self._rows_map(xs, qa, qad, qadd, modes)

    def rows_one(self, t: float, x, mode) -> np.ndarray:
        """Output row (len(ROWS),) of one sample."""
        return self.rows([t], np.asarray(x, dtype=float)[None, :], mode)[0]

    def piece(self, t: float, x, t_stop: float, inside, spec: EventSpec) -> Piece:
        """Integrate from (t, x) to ``t_stop`` or the first terminal event; samples at ``inside``."""
        dyn, mode = self._dyn, np.asarray(spec.mode, dtype=float)
        evs = _segment_events(dyn, mode) if spec.unilateral else [_never] * 4
        evs.append(_overturn_event(spec.overturn_pitch))
        if spec.sling is not None:
            evs.append(_sling_event(self.model.params, self.trajectory, spec.sling))
        sol = scipy.integrate.solve_ivp(lambda tt, xx: dyn.rhs(tt, xx, mode), (t, t_stop), np.asarray(x, dtype=float),
                                        method=self.method, rtol=self.rtol, atol=self.atol, events=evs,
                                        dense_output=True)
        if sol.status < 0:
            raise SimulationError(f"integration failed at t = {sol.t[-1]:.4f} s: {sol.message}")
        t_new = float(sol.t[-1])
        liftoffs = []
        if spec.unilateral:
            for i in range(2):
                liftoffs += [(float(te), i) for te in sol.t_events[2 + i]
                             if te > t and dyn.gaps(te, sol.sol(te), mode)[2][i] > 0]
        stop, flips = "bound", ()
        if sol.status == 1 and sol.t_events[4].size:
            stop = "overturn"
        elif sol.status == 1 and spec.sling is not None and sol.t_events[-1].size:
            stop = "sling"
        elif sol.status == 1:
            stop, flips = "contact", tuple(i for i in range(2) if sol.t_events[i].size)
        ts = np.asarray(inside, dtype=float)
        ts = ts[ts < t_new]
        xs = sol.sol(ts).T if ts.size else np.empty((0, sol.y.shape[0]))
        rows = self.rows(ts, xs, mode) if ts.size else np.empty((0, getattr(self, "n_rows", len(out.ROWS))))
        return Piece(t_new, sol.y[:, -1].copy(), stop, flips, liftoffs, ts, xs, rows, int(sol.nfev))


class _Dynamics:
    """Compiled right-hand side and contact functions for one model and trajectory (scipy engine)."""

    def __init__(self, model: Excavator, trajectory):
        self.model = model
        self.trajectory = trajectory
        t = ca.SX.sym("t")
        xp = ca.SX.sym("xp", 6)
        mode = ca.SX.sym("mode", 2)
        sym = trajectory.symbolic(t)
        if sym is not None:  # closed-form motion: one fused function of (t, x, mode)
            qa, qad, qadd = sym
            self._rhs = BufferedFunction(ca.Function("rhs", [t, xp, mode],
                                                     [model.passive_rhs(xp, qa, qad, qadd, mode)]))
            self._gaps = BufferedFunction(ca.Function("gaps", [t, xp, mode],
                                                      list(model.passive_gaps(xp, qa, qad, qadd, mode))))
            self._fused = True
        else:
            self._rhs = BufferedFunction(model.passive_rhs)
            self._gaps = BufferedFunction(model.passive_gaps)
            self._fused = False
        self._cache_key = None
        self._cache_val = None

    def _joint(self, t):
        qa, qad, qadd = self.trajectory.evaluate([t])
        return qa[0], qad[0], qadd[0]

    def rhs(self, t, x, mode):
        if self._fused:
            return self._rhs(t, x, mode)[0].copy()
        return self._rhs(x, *self._joint(t), mode)[0].copy()

    def gaps(self, t, x, mode):
        """(gap [m], dy [m], dy_d, force_rate) per support, each shape (2,)."""
        key = (t, x.tobytes(), tuple(mode))
        if key != self._cache_key:
            if self._fused:
                values = self._gaps(t, x, mode)
            else:
                values = self._gaps(x, *self._joint(t), mode)
            self._cache_key, self._cache_val = key, tuple(v.copy() for v in values)
        return self._cache_val


def _never(t, x):
    return 1.0


def _segment_events(dynamics: _Dynamics, mode):
    events = []
    for i in range(2):
        def gap_event(t, x, i=i):
            return dynamics.gaps(t, x, mode)[0][i]
        gap_event.terminal = True
        gap_event.direction = 1.0 if mode[i] else -1.0
        events.append(gap_event)
    for i in range(2):
        def dy_event(t, x, i=i):
            return dynamics.gaps(t, x, mode)[1][i]
        dy_event.terminal = False
        dy_event.direction = 1.0  # lift-off; touchdown is the gap event
        events.append(dy_event)
    return events


def _overturn_event(limit: float):
    """Terminal event: the base pitch |theta1| reaches ``limit``: the machine has tipped over."""
    def event(t, x):
        return abs(x[0]) - limit
    event.terminal = True
    event.direction = 1.0
    return event


def _sling_event(params, trajectory, sling):
    """Terminal event: |P - R0| - L crosses zero upwards (the slack sling becomes taut)."""
    def event(t, x):
        qa = trajectory.evaluate([t])[0][0]
        px, py = kin.points(params, np.r_[x[0], qa, x[1], x[2]])["P"]
        return math.hypot(px - sling[0], py - sling[1]) - sling[2]
    event.terminal = True
    event.direction = 1.0
    return event
