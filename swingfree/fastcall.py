"""Low-overhead numeric calls of CasADi Functions in hot loops (the integrator's right-hand side).

``Function.buffer()`` evaluates a Function on preallocated numpy arrays without
converting them to DM on every call: about 5 us per call instead of ~100 us
for the Python call with numpy arguments.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


class BufferedFunction:
    """A CasADi Function evaluated in place; inputs are copied into fixed buffers.

    Outputs are densified. ``__call__`` returns the output arrays themselves
    (overwritten by the next call): copy what you keep.
    """

    def __init__(self, fn: ca.Function):
        args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        dense = ca.Function(fn.name() + "_dense", args, [ca.densify(o) for o in fn.call(args)])
        self._buf, self._eval = dense.buffer()
        self.args = [np.zeros(dense.nnz_in(i)) for i in range(dense.n_in())]
        self.res = [np.zeros(dense.nnz_out(i)) for i in range(dense.n_out())]
        for i, a in enumerate(self.args):
            self._buf.set_arg(i, memoryview(a))
        for i, r in enumerate(self.res):
            self._buf.set_res(i, memoryview(r))

    def __call__(self, *values) -> list[np.ndarray]:
        for a, v in zip(self.args, values):
            a[...] = v
        self._eval()
        return self.res
