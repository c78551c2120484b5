"""The work site: a ground profile and keep-out obstacles, as convex polygons, with exact clearances.

The ground is a polyline (x, y) [m] with x non-decreasing (equal x is a
vertical wall); the ground *region* below it is split into one convex piece
per sloping or flat segment (the segment and the two verticals below its
ends, down to ``DEPTH`` below the lowest point), so that the ground and the
obstacles are all convex polygons. Each polygon is kept as its faces
``n_i . x <= b_i`` (outward unit normals), which is what both the exact
clearances here and the planner's smooth constraints use.

Clearances are signed: the Euclidean distance of a body from a polygon when
apart, minus the penetration depth when they overlap. Bodies are segments
with a radius: the payload is the circle about R (a degenerate segment), the
sling the segment P-R, the bucket the segment H-P.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import kinematics as kin
from .errors import ProblemError

#: the supports' level, the default flat ground [m]
GROUND_LEVEL = -1.04
#: how far the ground pieces reach below the lowest point of the profile [m]
DEPTH = 20.0
#: half width of the default flat ground [m]
FLAT_HALF_WIDTH = 100.0
#: the most convex pieces (ground pieces and obstacles) a scene may have: the planner's slots
SLOTS = 6
#: the most faces (vertices) of one obstacle
FACES = 4


@dataclass(frozen=True)
class Polygon:
    """A convex polygon: vertices (k, 2) counter-clockwise and faces n . x <= b."""

    name: str                 #: what the reports call it ("obstacle 1", "terrain segment 2 (x 5.0 to 9.0 m)")
    vertices: np.ndarray      #: (k, 2) counter-clockwise [m]
    normals: np.ndarray       #: (k, 2) outward unit normals of the faces
    offsets: np.ndarray       #: (k,) n_i . x = b_i on face i [m]

    @classmethod
    def of(cls, name: str, vertices, where: str = "polygon") -> "Polygon":
        """A polygon from vertices in either orientation; refused unless convex with >= 3 vertices."""
        v = np.asarray(vertices, dtype=float)
        if v.ndim != 2 or v.shape[1] != 2 or v.shape[0] < 3 or not np.all(np.isfinite(v)):
            raise ProblemError(f"{where} must be a list of at least 3 finite [x, y] vertices [m], got {vertices!r}")
        edges = np.roll(v, -1, axis=0) - v
        cross = edges[:, 0] * np.roll(edges, -1, axis=0)[:, 1] - edges[:, 1] * np.roll(edges, -1, axis=0)[:, 0]
        lengths = np.hypot(edges[:, 0], edges[:, 1])
        if np.any(lengths < 1e-9):
            raise ProblemError(f"{where} has repeated vertices: {vertices!r}")
        area2 = float(np.sum(v[:, 0] * np.roll(v, -1, axis=0)[:, 1] - np.roll(v, -1, axis=0)[:, 0] * v[:, 1]))
        if abs(area2) < 1e-9:
            raise ProblemError(f"{where} has no area: {vertices!r}")
        sign = np.sign(area2)
        if np.any(cross * sign < -1e-12 * lengths * np.roll(lengths, -1)):
            raise ProblemError(f"{where} is not convex: {vertices!r} (split it into convex polygons)")
        if sign < 0:
            v = v[::-1]
            edges = np.roll(v, -1, axis=0) - v
            lengths = np.hypot(edges[:, 0], edges[:, 1])
        normals = np.column_stack([edges[:, 1], -edges[:, 0]]) / lengths[:, None]
        return cls(name, v, normals, np.einsum("ij,ij->i", normals, v))

    def signed_distance(self, pts) -> np.ndarray:
        """Signed distance [m] of points ``pts`` (N, 2) from the polygon: > 0 outside, < 0 inside (depth)."""
        pts = np.atleast_2d(pts)
        inside = pts @ self.normals.T - self.offsets  # (N, k)
        depth = inside.max(axis=1)
        a, b = self.vertices, np.roll(self.vertices, -1, axis=0)
        d = _point_segment_distance(pts[:, None, :], a[None], b[None]).min(axis=1)
        return np.where(depth < 0, depth, d)


def _point_segment_distance(p, a, b):
    """Distance of points p from segments a-b (broadcast over the leading axes; last axis xy)."""
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=-1) / np.maximum(np.sum(ab * ab, axis=-1), 1e-300), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[..., None] * ab), axis=-1)


def _segments_cross(a, b, c, d) -> np.ndarray:
    """Whether segments a-b (N, 2) cross segments c-d (k, 2): (N, k)."""
    def orient(p, q, r):
        return (q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1]) - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0])
    a, b, c, d = a[:, None], b[:, None], c[None], d[None]
    return (orient(a, b, c) * orient(a, b, d) <= 0) & (orient(c, d, a) * orient(c, d, b) <= 0)


def segment_clearance(poly: Polygon, a, b, radius: float = 0.0) -> np.ndarray:
    """Signed clearance [m] of segments a-b (N, 2) with ``radius`` from ``poly``: (N,)."""
    a, b = np.atleast_2d(a), np.atleast_2d(b)
    va, vb = poly.vertices, np.roll(poly.vertices, -1, axis=0)
    ends = np.minimum(poly.signed_distance(a), poly.signed_distance(b))
    to_vertices = _point_segment_distance(va[None], a[:, None], b[:, None]).min(axis=1)
    apart = np.minimum(ends, to_vertices)
    crossing = _segments_cross(a, b, va, vb).any(axis=1)
    # overlapping: the deepest of a few points along the segment (exact for the payload circle)
    ts = np.linspace(0.0, 1.0, 9)
    along = np.stack([poly.signed_distance(a + t * (b - a)) for t in ts], axis=1).min(axis=1)
    overlap = crossing | (ends < 0)
    return np.where(overlap, np.minimum(along, 0.0), apart) - radius


@dataclass(frozen=True)
class Scene:
    """Ground and obstacles: every convex polygon a body must keep clear of."""

    profile: np.ndarray                      #: ground polyline (k, 2) [m]
    obstacles: tuple = ()                    #: ``Polygon`` keep-out obstacles
    ground: tuple = field(default=())        #: ``Polygon`` pieces of the ground region

    @classmethod
    def of(cls, profile=None, obstacles=(), where: str = "") -> "Scene":
        """A scene from a ground polyline (default: flat at the supports' level) and obstacle vertex lists."""
        if profile is None:
            profile = [[-FLAT_HALF_WIDTH, GROUND_LEVEL], [FLAT_HALF_WIDTH, GROUND_LEVEL]]
        prof = np.asarray(profile, dtype=float)
        if prof.ndim != 2 or prof.shape[1] != 2 or prof.shape[0] < 2 or not np.all(np.isfinite(prof)):
            raise ProblemError(f"{where}[terrain] profile must be at least 2 finite [x, y] points [m], got {profile!r}")
        if np.any(np.diff(prof[:, 0]) < 0):
            k = int(np.flatnonzero(np.diff(prof[:, 0]) < 0)[0])
            raise ProblemError(f"{where}[terrain] profile goes back in x at point {k + 2} "
                               f"({prof[k + 1, 0]} < {prof[k, 0]}): x must be non-decreasing")
        bottom = float(prof[:, 1].min()) - DEPTH
        pieces = []
        for k in range(prof.shape[0] - 1):
            (x0, y0), (x1, y1) = prof[k], prof[k + 1]
            if x1 > x0:  # a wall (x1 == x0) is the side of its neighbours
                name = f"terrain segment {k + 1} (x {x0:g} to {x1:g} m)"
                pieces.append(Polygon.of(name, [[x0, bottom], [x1, bottom], [x1, y1], [x0, y0]], where))
        obs = tuple(Polygon.of(f"obstacle {i + 1}", v, f"{where}[[obstacles]] {i + 1} polygon")
                    for i, v in enumerate(obstacles))
        return cls(prof, obs, tuple(pieces))

    @property
    def polygons(self) -> tuple:
        """Every polygon: the ground pieces, then the obstacles."""
        return (*self.ground, *self.obstacles)

    def clearances(self, bodies: dict) -> tuple[np.ndarray, list]:
        """Signed clearance of every body from every polygon.

        ``bodies`` maps a body name to (a (N, 2), b (N, 2), radius [m]). Returns
        the smallest clearance per sample (N,) and, per sample, the (body,
        polygon) where it occurs.
        """
        best, where = None, None
        for body, (a, b, radius) in bodies.items():
            for poly in self.polygons:
                c = segment_clearance(poly, a, b, radius)
                if best is None:
                    best, where = c, np.full(c.shape, f"{body} / {poly.name}", dtype=object)
                else:
                    closer = c < best
                    best = np.where(closer, c, best)
                    where = np.where(closer, f"{body} / {poly.name}", where)
        return best, list(where)


def bodies_of(points: dict, payload_radius: float) -> dict:
    """The bodies that must keep clear, from the named points (each (N, 2) or (2,)) of the machine."""
    h, p, r = (np.atleast_2d(np.asarray(points[k], dtype=float)) for k in ("H", "P", "R"))
    return {"payload": (r, r, payload_radius), "sling": (p, r, 0.0), "bucket": (h, p, 0.0)}


def min_clearance(scene: Scene, points: dict, payload_radius: float) -> tuple[float, str, int]:
    """The smallest signed clearance [m] over samples, where it occurs and at which sample."""
    c, where = scene.clearances(bodies_of(points, payload_radius))
    i = int(np.argmin(c))
    return float(c[i]), where[i], i


def check_pose(scene: Scene, points: dict, payload_radius: float, clearance: float, what: str) -> None:
    """Refuse a pose whose payload, sling or bucket is inside the ground or an obstacle."""
    c, where, _ = min_clearance(scene, points, payload_radius)
    if c < 0:
        raise ProblemError(f"{what}: the {where.split(' / ')[0]} is inside {where.split(' / ')[1]} "
                           f"(clearance {c:.3f} m)")
    if c < clearance:
        raise ProblemError(f"{what}: the {where.split(' / ')[0]} is {c:.3f} m from {where.split(' / ')[1]}, "
                           f"less than the clearance {clearance} m")


def face_table(polygons, slots: int, faces: int) -> np.ndarray:
    """The faces of up to ``slots`` polygons, padded, as (slots, faces, 3) rows [n_x, n_y, b].

    A polygon with fewer faces repeats its last face (the smooth max over faces
    stays a lower bound of the true one); unused slots are far away and their
    rows left out of the NLP.
    """
    if len(polygons) > slots:
        raise ProblemError(f"the scene has {len(polygons)} convex pieces; the planner takes at most {slots}")
    out = np.zeros((slots, faces, 3))
    out[:, :, 0] = 1.0
    out[:, :, 2] = -1e3  # x <= -1000: far from anything the machine reaches
    for j, poly in enumerate(polygons):
        k = len(poly.offsets)
        if k > faces:
            raise ProblemError(f"{poly.name} has {k} faces; the planner takes at most {faces}")
        idx = np.minimum(np.arange(faces), k - 1)
        out[j, :, :2], out[j, :, 2] = poly.normals[idx], poly.offsets[idx]
    return out


def motion_clearance(scene: Scene, params, ts, qs, payload_radius: float) -> dict:
    """The smallest signed clearance of a simulated motion: value [m], where and when.

    ``qs`` (N, 6) are the full coordinates at times ``ts`` (N,) [s] on the machine ``params``.
    """
    pts = kin.points(params, np.asarray(qs, dtype=float).T)
    points = {k: np.column_stack(pts[k]) for k in ("H", "P", "R")}
    c, where, i = min_clearance(scene, points, payload_radius)
    return {"min_clearance_m": c, "clearance_at": where, "t_min_clearance": float(np.asarray(ts)[i])}
