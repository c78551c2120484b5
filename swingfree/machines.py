"""The CasADi Functions of the CVODES engine (``engines.CvodesEngine``), built once per machine and kept.

A ``CvodesMachine`` holds, for one machine geometry, one kind of joint motion
and one (optional) plant extension, the right-hand side of the passive
coordinates, the output rows and the CVODES integrators over n output samples.
Everything that differs between runs of that machine (payload, sling, supports:
``sp``; the motion's numbers: ``theta``; the extension's numbers) is an input,
so ``machine`` shares one ``CvodesMachine`` between all of them in a process,
and the compiled C of its right-hand side and rows is kept in the cache folder
(``jitcache.cache_dir``, keyed by a hash of the Functions): a second process
loads the library in milliseconds instead of compiling it again.

Two kinds of motion:

- a closed form, ``motion`` a CasADi SX Function ``(t, theta) -> (qa, qad, qadd)``
  (a quintic line, a closed-loop period): the motion is fused into the SX
  right-hand side;
- samples, ``motion`` the class ``trajectories.SampledMotion``: the compiled
  right-hand side and rows take the joint values; the integrators (cheap to
  build, milliseconds) are made per sampled trajectory, its piecewise polynomial
  looked up by CasADi interpolants in the integrator's MX expression; the engine
  evaluates the samples' polynomial in numpy for the rows.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from . import outputs as out
from .errors import SwingfreeError
from .fastcall import DirectBuffer, MappedFunction
from .jitcache import compiled_functions, compiler
from .model import SCENARIO_PARAMS, Excavator
from .trajectories import SampledMotion

__all__ = ["CvodesMachine", "compiler", "machine"]


class CvodesMachine:
    """The CasADi Functions of ``CvodesEngine`` for one machine geometry and one joint motion.

    The scenario parameters ``sp`` (payload, sling, supports) and ``theta``, the
    motion's numbers (e.g. line, heights and duration of a quintic; a sampled
    motion's pieces), are inputs, so a new payload or a new motion needs no new
    integrator. With ``compiled`` the right-hand side and the output rows are
    compiled to C once and cached on disk (``jitcache.compiled_functions``).

    Parameters
    ----------
    geometry : Excavator
    motion : casadi.Function (SX), or the class SampledMotion
    rtol, atol : float
        CVODES tolerances.
    compiled : bool
    extension : object or None
        ``plantmodel.Extension`` (hashable), or None for the passive six.
    """

    def __init__(self, geometry: Excavator, motion, rtol: float, atol: float, compiled: bool, extension=None):
        self.joint_input = motion is SampledMotion  #: the rows take the joint values (samples)
        n_motion = 0 if self.joint_input else motion.nnz_in(1)
        n_ext = 0 if extension is None else extension.n_values
        self.n_x = 6 if extension is None else extension.n_x  #: state size (an extension appends states)
        self.n_theta, self.n_ext, self.compiled = n_motion + n_ext, n_ext, bool(compiled)
        self.extra_names = () if extension is None else tuple(extension.extra_names)
        #: output rows per sample: ``outputs.ROWS``, then ``extra_names``
        self.n_rows = len(out.ROWS) + len(self.extra_names)
        t, xp, mode = ca.SX.sym("t"), ca.SX.sym("xp", self.n_x), ca.SX.sym("mode", 2)
        sp = ca.SX.sym("sp", len(SCENARIO_PARAMS))
        if self.joint_input:
            ev = ca.SX.sym("ext", n_ext)
            joints = [ca.SX.sym(n, 3) for n in ("qa", "qad", "qadd")]
            xp_dot, row = _equations(geometry, extension, t, xp, mode, sp, ev, *joints)
            args = [t, xp, mode, sp, ev, *joints]
        else:
            theta = ca.SX.sym("theta", n_motion + n_ext)
            joints = motion(t, theta[:n_motion])
            xp_dot, row = _equations(geometry, extension, t, xp, mode, sp, theta[n_motion:], *joints)
            args = [t, xp, mode, sp, theta]
        what = f"the simulator's equations ({'sampled' if self.joint_input else motion.name()} motion" + \
            ("" if extension is None else f", plant {extension}") + ")"
        fns = [ca.Function("sf_rhs", args, [xp_dot]), ca.Function("sf_rows", args, [row])]
        self.rhs, rows = compiled_functions(fns, self.compiled, what, "machine", {"enable_fd": True})
        self.rows_map = MappedFunction(rows)
        self.rows_one = DirectBuffer(rows)
        self.opts = {"reltol": rtol, "abstol": atol, "linear_multistep_method": "adams",
                     "nonlinear_solver_iteration": "functional", "max_num_steps": 200000,
                     "disable_internal_warnings": True}
        self._integrators: dict = {}

    def p_tail(self, sp, theta, extension_values) -> np.ndarray:
        """The integrator's parameters after (t_a, T, mode): sp, then the motion's theta and the extension's
        values (for samples: the extension's values first, so that the long theta comes last)."""
        parts = (sp, extension_values, theta) if self.joint_input else (sp, theta, extension_values)
        return np.concatenate([np.asarray(v, dtype=float).ravel() for v in parts])

    def integrator(self, n: int, lookup: SampledMotion | None = None) -> DirectBuffer:
        """CVODES over n equal steps of a scaled time: p = (t_a, T, mode, p_tail); outputs at t_a + T k / n.

        ``lookup``: the sampled trajectory's motion (for a machine of samples).
        """
        key = n if lookup is None else (id(lookup), n)
        fn = self._integrators.pop(key, (None, None))[1]
        if fn is None:
            if len(self._integrators) >= 32:  # keep the 32 last used
                self._integrators.pop(next(iter(self._integrators)))
            # SX inlines the right-hand side; MX calls the compiled one (and looks samples up)
            sym = ca.MX.sym if self.compiled or self.joint_input else ca.SX.sym
            x, p, tau = sym("x", self.n_x), sym("p", 4 + len(SCENARIO_PARAMS) + self.n_theta), sym("tau")
            k = 4 + len(SCENARIO_PARAMS)
            tt = p[0] + tau * p[1]
            if self.joint_input:
                joints = lookup.joints(tt)
                rhs = self.rhs(tt, x, p[2:4], p[4:k], p[k:k + self.n_ext], *joints)
            else:
                rhs = self.rhs(tt, x, p[2:4], p[4:k], p[k:])
            dae = {"t": tau, "x": x, "p": p, "ode": p[1] * rhs}
            grid = np.arange(1, n + 1) / n
            fn = DirectBuffer(ca.integrator(f"cvodes{n}", "cvodes", dae, 0.0, grid, self.opts))
        self._integrators[key] = (lookup, fn)  # the lookup stays alive while its integrators are kept
        return fn


def _equations(geometry: Excavator, extension, t, xp, mode, sp, ext_values, qa, qad, qadd) -> tuple:
    """(x_dot, rows) as SX: the nominal passive six, or the extension's equations under the set-points."""
    if extension is None:
        return (geometry.parametric["passive_rhs"](xp, qa, qad, qadd, mode, sp),
                out.parametric_rows(geometry)(xp, qa, qad, qadd, mode, sp))
    return extension.equations(geometry, t, xp, mode, sp, ext_values, qa, qad, qadd)


@functools.lru_cache(maxsize=16)
def machine(geometry: Excavator, motion, rtol: float, atol: float, compiled: bool,
            extension=None) -> CvodesMachine:
    """The shared ``CvodesMachine`` of a geometry, a parametric joint motion (an SX Function or a
    ``SampledMotion``) and an optional (hashable) extension of the plant (compiled if asked and possible)."""
    if compiled:
        try:
            return CvodesMachine(geometry, motion, rtol, atol, True, extension)
        except (RuntimeError, OSError, SwingfreeError):  # the compiler failed: CasADi's VM, the same numbers
            pass
    return CvodesMachine(geometry, motion, rtol, atol, False, extension)
