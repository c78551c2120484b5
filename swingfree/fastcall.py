"""Low-overhead numeric calls of CasADi Functions in hot loops (the integrator's right-hand side).

``Function.buffer()`` evaluates a Function on preallocated numpy arrays without
converting them to DM on every call: about 5 us per call instead of ~100 us
for the Python call with numpy arguments.
"""

from __future__ import annotations

import casadi as ca
import numpy as np


def _bind(obj, args: list, res: list) -> None:
    """Point the CasADi buffer ``obj._buf`` at the numpy arrays ``args`` and ``res`` (kept on ``obj``)."""
    obj.args, obj.res = args, res
    for i, a in enumerate(args):
        obj._buf.set_arg(i, memoryview(a))
    for i, r in enumerate(res):
        obj._buf.set_res(i, memoryview(r))


def _call(obj, values) -> list[np.ndarray]:
    """Copy ``values`` into the bound inputs, evaluate, return the bound outputs."""
    for a, v in zip(obj.args, values):
        a[...] = v
    obj._eval()
    return obj.res


class BufferedFunction:
    """A CasADi Function evaluated in place; inputs are copied into fixed buffers.

    Outputs are densified. ``__call__`` returns the output arrays themselves
    (overwritten by the next call): copy what you keep.
    """

    def __init__(self, fn: ca.Function):
        args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in())]
        dense = ca.Function(fn.name() + "_dense", args, [ca.densify(o) for o in fn.call(args)])
        self._buf, self._eval = dense.buffer()
        _bind(self, [np.zeros(dense.nnz_in(i)) for i in range(dense.n_in())],
              [np.zeros(dense.nnz_out(i)) for i in range(dense.n_out())])

    def __call__(self, *values) -> list[np.ndarray]:
        return _call(self, values)


class DirectBuffer:
    """Any numeric CasADi Function (integrators included) evaluated in place on numpy buffers.

    Inputs and outputs are dense, stored column-major as CasADi does: an (n, N)
    matrix is the C-ordered numpy array of shape (N, n), i.e. time-major. ``__call__``
    copies the given values into the input buffers and returns the output
    arrays themselves (overwritten by the next call).
    """

    def __init__(self, fn: ca.Function):
        for i in range(fn.n_in()):
            if not fn.sparsity_in(i).is_dense():
                raise ValueError(f"DirectBuffer needs dense inputs; {fn.name()}:{fn.name_in(i)} is sparse")
        self.fn = fn
        self._buf, self._eval = fn.buffer()
        _bind(self, [np.zeros(_shape(fn.sparsity_in(i))) for i in range(fn.n_in())],
              [np.zeros(_shape(fn.sparsity_out(i))) for i in range(fn.n_out())])

    def __call__(self, *values) -> list[np.ndarray]:
        return _call(self, values)

    def stats(self) -> dict:
        """Statistics of the last evaluation (e.g. an integrator's step count)."""
        return self._buf.stats()


def _shape(sp) -> tuple:
    """numpy shape of a dense CasADi matrix stored column-major: (columns, rows), squeezed to 1-D for a column."""
    return (sp.size1(),) if sp.size2() == 1 else (sp.size2(), sp.size1())


class MappedFunction:
    """A single-sample CasADi Function evaluated over N samples at once (``Function.map``).

    ``__call__`` takes time-major arrays, shape (N, n_i) per input (or (N,) for
    scalar inputs), and returns the first output time-major, shape (N, n_out),
    as a new array. The mapped, buffered Function is built once per N.
    """

    def __init__(self, fn: ca.Function, keep: int = 8):
        self.fn = fn
        self._keep = keep
        self._maps: dict[int, DirectBuffer] = {}

    def __call__(self, *values) -> np.ndarray:
        n = len(values[0])
        mapped = self._maps.get(n)
        if mapped is None:
            if len(self._maps) >= self._keep:
                self._maps.pop(next(iter(self._maps)))
            mapped = self._maps[n] = DirectBuffer(self.fn.map(n))
        out = mapped(*(np.reshape(v, a.shape) for v, a in zip(values, mapped.args)))[0]
        return out.reshape(n, -1).copy()
