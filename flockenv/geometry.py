"""Arena and obstacle geometry, plus waypoint paths, for the flocking simulator.

Everything here is vectorised over any number of leading dimensions (the arena
wall is a compiled loop over the points): a batch of points ``p`` has shape ``(..., dim)`` and every query
returns arrays of shape ``(...)`` (scalars per point) and ``(..., dim)``
(vectors per point), always with dtype ``float64``.

Sign convention
---------------
Signed distances describe the *free flight area* and are

* **positive** where a point is where it is allowed to be (inside the arena,
  outside every obstacle),
* **zero** on a boundary,
* **negative** where the point violates the boundary (outside the arena wall,
  or inside an obstacle).

Accordingly :meth:`Arena.wall` is positive inside the arena and
:meth:`Arena.obstacles` is positive outside all obstacles.

The accompanying vector always points *from the query point to the nearest
point of the boundary in question*, so ``p + vec`` lies on that boundary and
``|vec| == |sd|`` (exactly for single shapes; for ``signed_distance`` of the
whole free area, which uses the usual ``min`` intersection approximation, the
vector belongs to whichever component boundary was selected).  For a point
outside the arena the vector therefore points back into the arena; for a point
in free space it points towards the nearest obstacle.

Where a direction is undefined (a point exactly at a circle/ring/ball centre,
or exactly at the centre plane of a box) the first coordinate axis (``+x``) is
chosen deterministically, so no NaN is ever produced.  Missing boundaries
(arena shape ``"none"``, or no obstacles) give ``sd = +inf`` and ``vec = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from flockenv.jit import across_cores, record

__all__ = ["Arena", "WaypointPath", "ARENA_SHAPES"]

#: The arena wall shapes (``ArenaConfig.arena_shape`` takes its choices from here).
ARENA_SHAPES = ("none", "circle", "ring", "square")
# the indices of the shapes _wall_kernel tells apart (any other: a circle)
_RING, _SQUARE = ARENA_SHAPES.index("ring"), ARENA_SHAPES.index("square")


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------
def _as_points(p, dim: int) -> np.ndarray:
    arr = np.asarray(p, dtype=np.float64)
    if arr.ndim == 0 or arr.shape[-1] != dim:
        raise ValueError(
            f"points must have shape (..., {dim}) for a {dim}-D arena (got shape {arr.shape})"
        )
    return arr


def _unit(d: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Unit vectors d / r along the last axis; +x where r == 0 (no NaN)."""
    safe = np.where(r > 0.0, r, 1.0)
    u = d / safe[..., None]
    if np.any(r == 0.0):
        e0 = np.zeros(d.shape[-1])
        e0[0] = 1.0
        u = np.where((r == 0.0)[..., None], e0, u)
    return u


def _finite_float(x, name: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number (got {x!r})") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number (got {x!r})")
    return v


def _point_tuple(x, name: str) -> tuple:
    try:
        vals = tuple(x)
    except TypeError:
        raise ValueError(f"{name} must be a sequence of coordinates (got {x!r})") from None
    return tuple(_finite_float(v, name) for v in vals)


# --------------------------------------------------------------------------
# Arena
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class Arena:
    """Flight arena (wall) with optional circular/ball and polygonal obstacles.

    Parameters
    ----------
    shape : {"none", "square", "circle", "ring"}
        Arena wall shape.  ``"square"`` is an axis-aligned hypercube, ``"circle"``
        a disc/ball, ``"ring"`` an annulus (disc with a hole), ``"none"`` means no
        wall at all.
    size : float
        Square: side length.  Circle and ring: outer radius.  Must be > 0
        (ignored, but still required to be finite, for shape ``"none"``).
    inner_radius : float
        Ring only: radius of the hole, in ``[0, size)``.  Must be 0 otherwise.
    center : tuple of float
        Arena centre; its length defines ``dim``.
    obstacle_circles : tuple of (center, radius)
        Circular (ball in D dimensions) obstacles.
    obstacle_polygons : tuple of vertex tuples
        Simple polygons (2-D only), >= 3 vertices each, either orientation.
    """

    shape: str
    size: float
    inner_radius: float = 0.0
    center: tuple = (0.0, 0.0)
    obstacle_circles: tuple = ()
    obstacle_polygons: tuple = ()

    # ------------------------------------------------------------------
    def __post_init__(self):
        if self.shape not in ARENA_SHAPES:
            raise ValueError(
                f"arena shape must be one of {list(ARENA_SHAPES)} (got {self.shape!r})"
            )
        size = _finite_float(self.size, "arena size")
        if self.shape != "none" and not size > 0.0:
            raise ValueError(f"arena size must be > 0 (got {self.size!r})")
        inner = _finite_float(self.inner_radius, "ring inner_radius")
        if self.shape == "ring":
            if not 0.0 <= inner < size:
                raise ValueError(
                    f"ring inner_radius must be in [0, size) = [0, {size}) (got {self.inner_radius!r})"
                )
        elif inner != 0.0:
            raise ValueError(
                f"inner_radius is only used by shape 'ring' and must be 0 for shape "
                f"{self.shape!r} (got {self.inner_radius!r})"
            )

        center = _point_tuple(self.center, "arena center")
        if len(center) < 1:
            raise ValueError("arena center must have at least 1 coordinate (got 0)")
        dim = len(center)

        # --- circular / ball obstacles ---------------------------------
        circ_c, circ_r = [], []
        try:
            circles = tuple(self.obstacle_circles)
        except TypeError:
            raise ValueError(
                f"obstacle_circles must be a tuple of (center, radius) pairs (got {self.obstacle_circles!r})"
            ) from None
        for i, item in enumerate(circles):
            try:
                c, r = item
            except (TypeError, ValueError):
                raise ValueError(
                    f"obstacle_circles[{i}] must be a (center, radius) pair (got {item!r})"
                ) from None
            c = _point_tuple(c, f"obstacle_circles[{i}] center")
            if len(c) != dim:
                raise ValueError(
                    f"obstacle_circles[{i}] center length must equal dim={dim} (got {len(c)})"
                )
            r = _finite_float(r, f"obstacle_circles[{i}] radius")
            if not r > 0.0:
                raise ValueError(f"obstacle_circles[{i}] radius must be > 0 (got {r!r})")
            circ_c.append(c)
            circ_r.append(r)

        # --- polygon obstacles -----------------------------------------
        try:
            polygons = tuple(self.obstacle_polygons)
        except TypeError:
            raise ValueError(
                f"obstacle_polygons must be a tuple of vertex tuples (got {self.obstacle_polygons!r})"
            ) from None
        if polygons and dim != 2:
            raise ValueError(
                f"obstacle_polygons are only supported in 2-D arenas (got dim={dim})"
            )
        polys = []
        for i, poly in enumerate(polygons):
            try:
                verts = tuple(_point_tuple(v, f"obstacle_polygons[{i}] vertex") for v in poly)
            except TypeError:
                raise ValueError(
                    f"obstacle_polygons[{i}] must be a sequence of (x, y) vertices (got {poly!r})"
                ) from None
            if len(verts) < 3:
                raise ValueError(
                    f"obstacle_polygons[{i}] needs >= 3 vertices (got {len(verts)})"
                )
            if any(len(v) != 2 for v in verts):
                raise ValueError(f"obstacle_polygons[{i}] vertices must be (x, y) pairs")
            v = np.asarray(verts, dtype=np.float64)
            w = np.roll(v, -1, axis=0)
            area = 0.5 * float(np.sum(v[:, 0] * w[:, 1] - w[:, 0] * v[:, 1]))
            if area == 0.0:
                raise ValueError(f"obstacle_polygons[{i}] must have non-zero area (got 0)")
            polys.append(v)

        # --- private numpy caches (frozen: use object.__setattr__) -------
        object.__setattr__(self, "_center", np.asarray(center, dtype=np.float64))
        object.__setattr__(self, "_wall", Wall.pack(shape=ARENA_SHAPES.index(self.shape),
                                                    center=self._center, size=size, inner=inner))
        object.__setattr__(
            self, "_circle_centers", np.asarray(circ_c, dtype=np.float64).reshape(len(circ_c), dim)
        )
        object.__setattr__(self, "_circle_radii", np.asarray(circ_r, dtype=np.float64))
        # Polygons: padded edge arrays (P, Nmax, 2) and a validity mask (P, Nmax).
        n_max = max((len(v) for v in polys), default=0)
        edge_a = np.zeros((len(polys), n_max, 2))
        edge_b = np.zeros((len(polys), n_max, 2))
        edge_ok = np.zeros((len(polys), n_max), dtype=bool)
        for j, v in enumerate(polys):
            n = len(v)
            edge_a[j, :n] = v
            edge_b[j, :n] = np.roll(v, -1, axis=0)
            edge_ok[j, :n] = True
        object.__setattr__(self, "_edge_a", edge_a)
        object.__setattr__(self, "_edge_b", edge_b)
        object.__setattr__(self, "_edge_ok", edge_ok)

    # ------------------------------------------------------------------
    @property
    def dim(self) -> int:
        """Spatial dimension (length of ``center``)."""
        return len(self.center)

    @property
    def has_obstacles(self) -> bool:
        return len(self._circle_radii) > 0 or self._edge_a.shape[0] > 0

    # ------------------------------------------------------------------
    def wall(self, p, par: int = 0):
        """Signed distance to the arena wall (positive inside) and vector to it.

        Returns ``(sd, vec)`` with shapes ``(...)`` and ``(..., dim)``; ``par`` 1 computes
        them across cores (for large batches).
        """
        p = _as_points(p, self.dim)
        lead = p.shape[:-1]
        if self.shape == "none":
            return np.full(lead, np.inf), np.zeros(p.shape)
        flat = np.ascontiguousarray(p).reshape(-1, self.dim)
        sd, vec = np.empty(len(flat)), np.empty(flat.shape)
        _wall_kernel[par](flat, self._wall, sd, vec)
        return sd.reshape(lead), vec.reshape(p.shape)

    # ------------------------------------------------------------------
    def _circle_terms(self, p):
        """Per-ball signed distances (..., M) and vectors (..., M, dim)."""
        d = p[..., None, :] - self._circle_centers  # (..., M, dim)
        r = np.sqrt(np.sum(d * d, axis=-1))
        sd = r - self._circle_radii
        vec = -_unit(d, r) * sd[..., None]
        return sd, vec

    def _polygon_terms(self, p):
        """Per-polygon signed distances (..., P) and vectors (..., P, 2)."""
        a, b, ok = self._edge_a, self._edge_b, self._edge_ok  # (P, N, 2), (P, N)
        x = p[..., None, None, :]  # (..., 1, 1, 2)
        ab = b - a
        ab2 = np.sum(ab * ab, axis=-1)  # (P, N)
        ap = x - a  # (..., P, N, 2)
        t = np.sum(ap * ab, axis=-1) / np.where(ab2 > 0.0, ab2, 1.0)
        t = np.clip(t, 0.0, 1.0)
        diff = a + t[..., None] * ab - x  # closest edge point minus p
        dist = np.sqrt(np.sum(diff * diff, axis=-1))
        dist = np.where(ok, dist, np.inf)
        k = np.argmin(dist, axis=-1)  # (..., P)
        dmin = np.take_along_axis(dist, k[..., None], axis=-1)[..., 0]
        vec = np.take_along_axis(diff, k[..., None, None], axis=-2)[..., 0, :]
        # even-odd crossing test of a ray towards +x
        px, py = x[..., 0], x[..., 1]
        ay, by = a[..., 1], b[..., 1]
        straddle = (ay > py) != (by > py)
        dy = np.where(by != ay, by - ay, 1.0)
        x_cross = a[..., 0] + (py - ay) * (b[..., 0] - a[..., 0]) / dy
        crossing = straddle & (px < x_cross) & ok
        inside = (np.count_nonzero(crossing, axis=-1) % 2) == 1
        sd = np.where(inside, -dmin, dmin)
        return sd, vec

    def obstacles(self, p):
        """Signed distance to the nearest obstacle (positive outside all) and vector.

        Returns ``(sd, vec)`` with shapes ``(...)`` and ``(..., dim)``; with no
        obstacles ``sd = +inf`` and ``vec = 0``.
        """
        p = _as_points(p, self.dim)
        lead = p.shape[:-1]
        if not self.has_obstacles:
            return np.full(lead, np.inf), np.zeros(p.shape)
        sds, vecs = [], []
        if len(self._circle_radii):
            s, v = self._circle_terms(p)
            sds.append(s)
            vecs.append(v)
        if self._edge_a.shape[0]:
            s, v = self._polygon_terms(p)
            sds.append(s)
            vecs.append(v)
        sd_all = np.concatenate(sds, axis=-1)
        vec_all = np.concatenate(vecs, axis=-2)
        j = np.argmin(sd_all, axis=-1)
        sd = np.take_along_axis(sd_all, j[..., None], axis=-1)[..., 0]
        vec = np.take_along_axis(vec_all, j[..., None, None], axis=-2)[..., 0, :]
        return sd, vec

    # ------------------------------------------------------------------
    def signed_distance(self, p, par: int = 0):
        """Signed distance of the free flight area (positive = allowed) and vector.

        Elementwise the smaller of :meth:`wall` and :meth:`obstacles`, with the
        vector of the chosen one (``par``: as for :meth:`wall`).
        """
        p = _as_points(p, self.dim)
        sd_w, vec_w = self.wall(p, par)
        if not self.has_obstacles:
            return sd_w, vec_w
        sd_o, vec_o = self.obstacles(p)
        use_o = sd_o < sd_w
        sd = np.where(use_o, sd_o, sd_w)
        vec = np.where(use_o[..., None], vec_o, vec_w)
        return sd, vec

    def outside(self, p):
        """``(is_outside, distance)``: outside the free area, and how far (>= 0)."""
        sd, _ = self.signed_distance(p)
        return sd < 0.0, np.maximum(0.0, -sd)

    def contains(self, p):
        """Boolean ``(...)``: point is in the free flight area (boundary included)."""
        return ~self.outside(p)[0]


@record
class Wall(NamedTuple):
    """An arena's wall, as :func:`_wall_kernel` takes it."""

    shape: int          # index into ARENA_SHAPES (not "none")
    center: np.ndarray  # (D,)
    size: float         # square: side; circle and ring: outer radius
    inner: float        # the ring's inner radius


@across_cores
def _wall_kernel(p, wall, sd, vec):
    """Arena.wall for points ``p`` (n, D), the :class:`Wall` record ``wall``.

    Square: outside, the nearest point is the clamp onto the box; inside, the nearest
    face is along the axis where the point is closest to it (the first on ties).
    Circle and ring: radial, +x at the centre.
    """
    wall = Wall(*wall)
    shape, center, size, inner = wall.shape, wall.center, wall.size, wall.inner
    n, D = p.shape
    for m in numba.prange(n):
        if shape == _SQUARE:
            h = 0.5 * size
            out2 = 0.0
            k_best = 0
            q_best = -np.inf
            for k in range(D):
                d = p[m, k] - center[k]
                q = abs(d) - h
                if q > 0.0:
                    out2 += q * q
                if q > q_best:
                    q_best, k_best = q, k
            if q_best > 0.0:  # outside
                sd[m] = -math.sqrt(out2)
                for k in range(D):
                    d = p[m, k] - center[k]
                    vec[m, k] = min(max(d, -h), h) - d
            else:
                sd[m] = -q_best
                d = p[m, k_best] - center[k_best]
                for k in range(D):
                    vec[m, k] = 0.0
                vec[m, k_best] = (-1.0 if d < 0.0 else 1.0) * (-q_best)
        else:
            r2 = 0.0
            for k in range(D):
                d = p[m, k] - center[k]
                r2 += d * d
            r = math.sqrt(r2)
            sd_o = size - r
            use_inner = shape == _RING and r - inner < sd_o
            s = r - inner if use_inner else sd_o
            sd[m] = s
            for k in range(D):
                u = (p[m, k] - center[k]) / r if r > 0.0 else (1.0 if k == 0 else 0.0)
                vec[m, k] = -u * s if use_inner else u * s


# --------------------------------------------------------------------------
# WaypointPath
# --------------------------------------------------------------------------
@dataclass(frozen=True)
class WaypointPath:
    """A point moving at constant ``speed`` along a polyline of ``waypoints``.

    It starts at ``waypoints[0]`` at ``t = 0``.  With ``loop=True`` the path is
    closed (edge last -> first included) and repeats with period
    ``length / speed``; otherwise it stops at the last waypoint.  Times
    ``t < 0`` are treated as 0.  Zero-length edges are skipped (never NaN); a
    path whose total length is 0 simply stays at ``waypoints[0]``.
    """

    waypoints: tuple
    speed: float
    loop: bool = True

    def __post_init__(self):
        try:
            pts = tuple(self.waypoints)
        except TypeError:
            raise ValueError(
                f"waypoints must be a sequence of points (got {self.waypoints!r})"
            ) from None
        if len(pts) < 2:
            raise ValueError(f"waypoints needs >= 2 points (got {len(pts)})")
        pts = tuple(_point_tuple(w, f"waypoints[{i}]") for i, w in enumerate(pts))
        dim = len(pts[0])
        if dim < 1:
            raise ValueError("waypoints must have at least 1 coordinate each (got 0)")
        for i, w in enumerate(pts):
            if len(w) != dim:
                raise ValueError(
                    f"waypoints[{i}] must have {dim} coordinates like waypoints[0] (got {len(w)})"
                )
        speed = _finite_float(self.speed, "waypoint speed")
        if not speed > 0.0:
            raise ValueError(f"waypoint speed must be > 0 (got {self.speed!r})")
        if not isinstance(self.loop, (bool, np.bool_)):
            raise ValueError(f"waypoint loop must be a bool (got {self.loop!r})")

        w = np.asarray(pts, dtype=np.float64)
        a = w
        b = np.roll(w, -1, axis=0)
        if not self.loop:
            a, b = a[:-1], b[:-1]
        ab = b - a
        seg = np.sqrt(np.sum(ab * ab, axis=-1))
        direction = ab / np.where(seg > 0.0, seg, 1.0)[:, None]
        starts = np.concatenate([[0.0], np.cumsum(seg)])
        object.__setattr__(self, "_a", a)
        object.__setattr__(self, "_dir", direction)
        object.__setattr__(self, "_seg", seg)
        object.__setattr__(self, "_starts", starts)
        object.__setattr__(self, "_length", float(starts[-1]))

    # ------------------------------------------------------------------
    @property
    def dim(self) -> int:
        return len(self.waypoints[0])

    @property
    def length(self) -> float:
        """Total path length (including the closing edge when looping)."""
        return self._length

    @property
    def period(self) -> float:
        """``length / speed``: loop period, or time to reach the end if not looping."""
        return self._length / float(self.speed)

    def _locate(self, t):
        t = np.maximum(np.asarray(t, dtype=np.float64), 0.0)
        s = float(self.speed) * t
        L = self._length
        if L > 0.0:
            s = np.mod(s, L) if self.loop else np.minimum(s, L)
        else:
            s = np.zeros_like(s)
        n_edges = len(self._seg)
        k = np.searchsorted(self._starts, s, side="right") - 1
        k = np.clip(k, 0, n_edges - 1)
        local = np.clip(s - self._starts[k], 0.0, self._seg[k])
        return s, k, local

    def position(self, t):
        """Target position(s), shape ``(*t.shape, dim)``."""
        _, k, local = self._locate(t)
        return self._a[k] + self._dir[k] * local[..., None]

    def velocity(self, t):
        """Target velocity, shape ``(*t.shape, dim)``; outgoing edge at vertices."""
        s, k, _ = self._locate(t)
        v = float(self.speed) * self._dir[k]
        if not self.loop:
            v = np.where((s >= self._length)[..., None], 0.0, v)
        return v
