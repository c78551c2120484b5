"""A library of solved plans: the first guess of a cold plan, interpolated from its neighbours.

A cold plan started from the paper's quintic spends most of its IPOPT iterations
at a barrier parameter of 1e-3, creeping towards an active set it could have
been told. The library holds, on a regular grid of requests (the line's abscissa
x_H, the start and end heights, the payload mass), the solved NLP's primal
variables and its multipliers. A request inside the grid's box and otherwise
equal to the grid's base request (the same planner settings, machine geometry,
angles, duration, floor, initial swing, sling, supports) starts from

- the primal: its own quintic guess plus the multilinear interpolation of the
  neighbours' (solution - quintic guess), clipped to its bounds, and
- the multipliers: the multilinear interpolation of the neighbours',

with IPOPT's warm start (``WARM_OPTIONS``: a small initial barrier parameter).
Anything else starts cold. The library is built by ``scripts/build_plan_library.py``
into ``swingfree/data/plan_library.npz``; it is keyed by a fingerprint of the
planner (settings, geometry, NLP sizes), so a changed planner ignores a stale
library instead of misusing it.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import math
from pathlib import Path

import numpy as np

from ..errors import SwingfreeError
from ..report import write_atomic

#: the shipped library
LIBRARY_PATH = Path(__file__).resolve().parents[1] / "data" / "plan_library.npz"
#: the indexed request fields, in the grid's axis order
AXES = ("x_h", "y_start", "y_end", "mass")
#: IPOPT options of a solve started from the library (primal and multipliers)
WARM_OPTIONS = {"warm_start_init_point": "yes", "mu_init": 1e-6, "warm_start_bound_push": 1e-6,
                "warm_start_bound_frac": 1e-6, "warm_start_slack_bound_push": 1e-6,
                "warm_start_slack_bound_frac": 1e-6, "warm_start_mult_bound_push": 1e-6}


def fingerprint(settings, params, nw: int, n_rows: int) -> str:
    """What a library entry depends on besides its request: the planner settings (but their solver options:
    the print level or the iteration limit do not change a solution), the machine geometry (its parameters
    without the scenario's) and the NLP's sizes; a hex digest."""
    kept = tuple((f.name, getattr(settings, f.name)) for f in dataclasses.fields(settings) if f.name != "solver")
    text = repr((kept, params, nw, n_rows))
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def request_key(req, model) -> tuple[tuple, dict] | None:
    """(the request's grid coordinates (4,) in ``AXES`` order, its other fields that must match the library's
    base), or None for a request the library cannot index (not a line at one x_H, a measured start, a scene)."""
    start, end = req.start_pose, req.end_pose
    if req.x0 is not None or req.scene is not None or start[0] != end[0] or req.free_time:
        return None
    sp = model.scenario_values
    coords = (start[0], start[1], end[1], float(sp[0]))
    context = {"phi": [start[2], end[2]], "t_f": req.t_f, "mode": req.mode.value, "dphi": req.dphi,
               "corridor_width": req.corridor_width, "u_min": req.u_min,
               "initial_swing": [req.initial_swing, req.initial_swing_rate], "L6x_k_b": [float(v) for v in sp[1:]]}
    return coords, context


def _same(a, b) -> bool:
    """Equal contexts: the same keys, numbers within 1e-9 relative."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, (int, float)) and isinstance(b, (int, float)) and not isinstance(a, bool):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)
    return a == b


@dataclasses.dataclass(frozen=True)
class PlanLibrary:
    """Solved plans on a regular grid of requests (see the module's docstring).

    ``axes`` are the grid's coordinates per ``AXES`` entry; ``dw`` (grid..., nw) the solutions minus their
    quintic guesses (the NLP's scaled variables), ``lam_x`` (grid..., nw) and ``lam_g`` (grid..., n_rows) the
    multipliers (zero for a row left out of the NLP); ``context`` the base request's other fields and
    ``key`` the planner's ``fingerprint``; ``valid`` which nodes hold a plan.
    """

    axes: tuple         #: per axis the grid's coordinates, increasing [m, m, m, kg]
    dw: np.ndarray      #: (n1, n2, n3, n4, nw) solution minus quintic guess
    lam_x: np.ndarray   #: (n1, n2, n3, n4, nw) bound multipliers
    lam_g: np.ndarray   #: (n1, n2, n3, n4, n_rows) row multipliers
    context: dict       #: the base request's fields that every entry shares
    key: str            #: the planner's fingerprint
    valid: np.ndarray   #: (n1, n2, n3, n4) bool: the node holds a plan (False: unreachable, not solved)

    def __post_init__(self):
        shape = tuple(np.asarray(a).size for a in self.axes)
        if len(self.axes) != len(AXES) or any(n < 2 or not np.all(np.diff(a) > 0) for n, a in zip(shape, self.axes)):
            raise SwingfreeError(f"PlanLibrary.axes: expected {len(AXES)} increasing axes ({', '.join(AXES)}) of "
                                 f">= 2 values each, got sizes {shape}")
        for name in ("dw", "lam_x", "lam_g", "valid"):
            got = np.shape(getattr(self, name))
            if got[:len(shape)] != shape or len(got) != len(shape) + (name != "valid"):
                raise SwingfreeError(f"PlanLibrary.{name} has shape {got}: expected the grid {shape}"
                                     + ("" if name == "valid" else " then one axis of values"))

    def save(self, path: str | Path) -> Path:
        """Write the library as a compressed .npz (float32 values)."""
        buf = io.BytesIO()
        np.savez_compressed(buf, **{f"axis{i}": np.asarray(a, float) for i, a in enumerate(self.axes)},
                            dw=self.dw.astype(np.float32), lam_x=self.lam_x.astype(np.float32),
                            lam_g=self.lam_g.astype(np.float32), valid=np.asarray(self.valid, bool),
                            meta=np.array(json.dumps({"context": self.context, "key": self.key})))
        return write_atomic(path, buf.getvalue())

    @classmethod
    def load(cls, path: str | Path) -> "PlanLibrary":
        """Read a library written by ``save``."""
        with np.load(path) as data:
            meta = json.loads(str(data["meta"]))
            axes = tuple(np.asarray(data[f"axis{i}"]) for i in range(len(AXES)))
            return cls(axes, data["dw"], data["lam_x"], data["lam_g"], meta["context"], meta["key"], data["valid"])

    def weights(self, coords) -> list[tuple[tuple, float]] | None:
        """The multilinear interpolation of ``coords`` (4,): [(grid index, weight)] over the valid corners of its
        cell (weights renormalised), or None outside the box or in a cell without a valid corner."""
        per_axis = []
        for axis, c in zip(self.axes, coords):
            if not axis[0] - 1e-9 <= c <= axis[-1] + 1e-9:
                return None
            i = int(np.clip(np.searchsorted(axis, c) - 1, 0, axis.size - 2))
            t = float(np.clip((c - axis[i]) / (axis[i + 1] - axis[i]), 0.0, 1.0))
            per_axis.append(((i, 1.0 - t), (i + 1, t)))
        out = []
        for corner in np.ndindex(*(2,) * len(per_axis)):
            index = tuple(per_axis[a][k][0] for a, k in enumerate(corner))
            weight = math.prod(per_axis[a][k][1] for a, k in enumerate(corner))
            if weight > 0 and self.valid[index]:
                out.append((index, weight))
        total = sum(w for _, w in out)
        return [(i, w / total) for i, w in out] if out else None

    def start(self, req, model, key: str, w_cold: np.ndarray, lbx: np.ndarray, ubx: np.ndarray):
        """The first guess of ``req`` on ``model``: (w (nw,), lam_x (nw,), lam_g (n_rows,)), or None when the
        library does not cover it (another planner ``key``, context or box). ``w_cold`` is the request's own
        quintic guess (nw,), unclipped; ``lbx``, ``ubx`` its variable bounds."""
        found = request_key(req, model)
        if key != self.key or found is None or not _same(found[1], self.context):
            return None
        weights = self.weights(found[0])
        if weights is None or w_cold.shape != self.dw.shape[-1:]:
            return None
        dw, lam_x, lam_g = (sum(wt * a[i].astype(float) for i, wt in weights) for a in (self.dw, self.lam_x,
                                                                                         self.lam_g))
        return np.clip(w_cold + dw, lbx, ubx), lam_x, lam_g


@functools.lru_cache(maxsize=1)
def shipped_library() -> PlanLibrary | None:
    """The library shipped in ``swingfree/data`` (None if there is none)."""
    return PlanLibrary.load(LIBRARY_PATH) if LIBRARY_PATH.exists() else None
