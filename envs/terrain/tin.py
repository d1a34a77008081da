"""Triangulated irregular network (TIN) of the terrain for the MILP (paper section III-E, Fig. 3).

:func:`build_tin` starts from the four corners of the area and greedily inserts the grid point
with the largest vertical error into a Delaunay triangulation (``scipy.spatial.Delaunay``) until
the error is within a tolerance or the vertex budget is used up. The tolerance may vary over the
grid (:func:`tolerance_grid`: tighter near given points and segments, e.g. the UAV starts and the
corridor between the stations); the point inserted is then the one whose error exceeds its own
tolerance the most, so vertices go where the terrain is rough and accuracy is asked for. With
``bound="upper"`` the vertex heights are then lifted, by an exact linear programme, so that the TIN
lies on or above every grid point (the planner's clearance constraint (41), ``z >= h_TIN + d_TIN``,
must not cut under peaks); ``bound="lower"`` is the mirror image. Lifting spreads a peak's error
over whole triangles, so with a tolerance the triangles still above it are refined and the LP
solved again, within the budget.

Frame: the local frame of :mod:`envs.terrain.geodesy` (x east, y north in metres; heights in metres above the
vertical datum of the DEM, not strict ENU up).

The TIN covers the requested area snapped outward to the grid lines (``TIN.area_m``), so that
no strip of the area lies past the last grid line. Guarantees are stated for the bilinear terrain
(:meth:`Terrain.height`), not only at grid points: the bound LP holds the TIN on its side of the
terrain at every grid point of that area and where the TIN's edges cross the grid lines. On each
piece of a grid cell inside one triangle, ``TIN - terrain`` is a linear minus a bilinear function,
which has no interior extremum and is linear along the grid lines, so the bound holds on every
grid line. The only residual is along a TIN edge crossing a cell diagonally, where the bilinear
terrain is a parabola: at most a quarter of the cell's twist ``|z00 - z10 - z01 + z11|`` (1.0-4.8 m
for the steepest cells of the planner suite's crops, 0.29 m under the terrain at worst measured there:
``bench/bench_tin_bound.py``), which the planner's clearance absorbs. Before the area was
snapped and the crossings bounded, thin triangles along the edges of an area whose side is not a
multiple of the resolution folded hundreds of metres under the terrain between bounded grid points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numba
import numpy as np
import scipy.optimize
import scipy.sparse
import scipy.spatial

from envs.terrain.grid import Terrain
from envs.terrain.dem import TerrainError

__all__ = ["TIN", "build_tin", "tolerance_grid"]

Bound = Literal["none", "upper", "lower"]

# Barycentric tolerance for "point is inside the triangle" (points on an edge belong to both).
_INSIDE_EPS = 1e-9
# Extra lift (metres) added after the LP so that the bound holds despite solver tolerances.
_BOUND_SAFETY_M = 1e-6


# --------------------------------------------------------------------------------------------
# numba kernels
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _barycentric_setup(p: np.ndarray) -> tuple[float, float, float, float, float, float, float]:
    """Affine map to barycentrics (l1, l2; l0 = 1 - l1 - l2) of triangle p (3, >=2)."""
    x0, y0 = p[0, 0], p[0, 1]
    a, b = p[1, 0] - x0, p[2, 0] - x0
    c, d = p[1, 1] - y0, p[2, 1] - y0
    det = a * d - b * c
    return x0, y0, d / det, -b / det, -c / det, a / det, det


@numba.njit(cache=True)
def _triangle_error(
    z: np.ndarray, gx0: float, gy0: float, res: float,
    i_lo: int, i_hi: int, j_lo: int, j_hi: int, p: np.ndarray, sign: float,
    tol: np.ndarray, per_point: bool,
) -> tuple[float, int, int]:
    """Max of sign * (grid - interpolant) (sign 0: absolute error) over the grid points
    (iy in [j_lo, j_hi], ix in [i_lo, i_hi]) inside triangle p (3, 3) = (x, y, h); with
    ``per_point`` the excess over the grid's tolerance ``tol`` (ny, nx) instead.
    Returns (max, iy, ix) of its location; (-inf, -1, -1) if no grid point is inside."""
    x0, y0, m00, m01, m10, m11, det = _barycentric_setup(p)
    best = -np.inf
    bi = -1
    bj = -1
    if det == 0.0:
        return best, bi, bj
    xmin = min(p[0, 0], p[1, 0], p[2, 0])
    xmax = max(p[0, 0], p[1, 0], p[2, 0])
    ymin = min(p[0, 1], p[1, 1], p[2, 1])
    ymax = max(p[0, 1], p[1, 1], p[2, 1])
    c0 = max(i_lo, int(math.ceil((xmin - gx0) / res - 1e-9)))
    c1 = min(i_hi, int(math.floor((xmax - gx0) / res + 1e-9)))
    r0 = max(j_lo, int(math.ceil((ymin - gy0) / res - 1e-9)))
    r1 = min(j_hi, int(math.floor((ymax - gy0) / res + 1e-9)))
    h0, h1, h2 = p[0, 2], p[1, 2], p[2, 2]
    for iy in range(r0, r1 + 1):
        dy = gy0 + iy * res - y0
        for ix in range(c0, c1 + 1):
            dx = gx0 + ix * res - x0
            l1 = m00 * dx + m01 * dy
            l2 = m10 * dx + m11 * dy
            l0 = 1.0 - l1 - l2
            if l0 < -_INSIDE_EPS or l1 < -_INSIDE_EPS or l2 < -_INSIDE_EPS:
                continue
            e = z[iy, ix] - (l0 * h0 + l1 * h1 + l2 * h2)
            if sign == 0.0:
                e = abs(e)
            else:
                e = sign * e
            if per_point:
                e -= tol[iy, ix]
            if e > best:
                best = e
                bi = iy
                bj = ix
    return best, bi, bj


@numba.njit(cache=True)
def _assign_grid(
    ny: int, nx: int, gx0: float, gy0: float, res: float,
    i_lo: int, i_hi: int, j_lo: int, j_hi: int, verts: np.ndarray, tris: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Containing triangle (-1 if none) and barycentric weights (ny, nx, 3) of every grid point
    in the index box; a point on a shared edge goes to the triangle that contains it best."""
    tri_of = -np.ones((ny, nx), dtype=np.int64)
    lam = np.zeros((ny, nx, 3))
    score = np.full((ny, nx), -np.inf)
    for t in range(tris.shape[0]):
        p = np.empty((3, 2))
        for k in range(3):
            p[k, 0] = verts[tris[t, k], 0]
            p[k, 1] = verts[tris[t, k], 1]
        x0, y0, m00, m01, m10, m11, det = _barycentric_setup(p)
        if det == 0.0:
            continue
        c0 = max(i_lo, int(math.ceil((min(p[0, 0], p[1, 0], p[2, 0]) - gx0) / res - 1e-9)))
        c1 = min(i_hi, int(math.floor((max(p[0, 0], p[1, 0], p[2, 0]) - gx0) / res + 1e-9)))
        r0 = max(j_lo, int(math.ceil((min(p[0, 1], p[1, 1], p[2, 1]) - gy0) / res - 1e-9)))
        r1 = min(j_hi, int(math.floor((max(p[0, 1], p[1, 1], p[2, 1]) - gy0) / res + 1e-9)))
        for iy in range(r0, r1 + 1):
            dy = gy0 + iy * res - y0
            for ix in range(c0, c1 + 1):
                dx = gx0 + ix * res - x0
                l1 = m00 * dx + m01 * dy
                l2 = m10 * dx + m11 * dy
                l0 = 1.0 - l1 - l2
                s = min(l0, l1, l2)
                if s >= -_INSIDE_EPS and s > score[iy, ix]:
                    score[iy, ix] = s
                    tri_of[iy, ix] = t
                    lam[iy, ix, 0] = l0
                    lam[iy, ix, 1] = l1
                    lam[iy, ix, 2] = l2
    return tri_of, lam


@numba.njit(cache=True)
def _locate(xs: np.ndarray, ys: np.ndarray, affine: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best containing triangle (largest minimum barycentric) and barycentrics of each point.
    affine: (T, 6) = x0, y0, m00, m01, m10, m11 per triangle."""
    n = xs.size
    tri = np.empty(n, dtype=np.int64)
    lam = np.empty((n, 3))
    for k in range(n):
        best = -np.inf
        bt = 0
        b1 = 0.0
        b2 = 0.0
        for t in range(affine.shape[0]):
            dx = xs[k] - affine[t, 0]
            dy = ys[k] - affine[t, 1]
            l1 = affine[t, 2] * dx + affine[t, 3] * dy
            l2 = affine[t, 4] * dx + affine[t, 5] * dy
            s = min(1.0 - l1 - l2, l1, l2)
            if s > best:
                best = s
                bt = t
                b1 = l1
                b2 = l2
                if s >= 0.0:
                    break
        tri[k] = bt if best >= -_INSIDE_EPS else -1
        lam[k, 0] = 1.0 - b1 - b2
        lam[k, 1] = b1
        lam[k, 2] = b2
    return tri, lam


# --------------------------------------------------------------------------------------------
# TIN
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TIN:
    """A triangulated terrain over a rectangular area.

    Attributes:
        vertices_m: (m, 3) float64 vertex positions ``(x, y, h)`` in metres (local frame,
            heights above the datum; lifted/lowered for bounded TINs).
        triangles: (T, 3) int64 vertex indices, counter-clockwise.
        vertex_triangles: ``D_l`` of eq. (39): for vertex l, the sorted (k,) int64 indices of
            the triangles having l as a vertex.
        max_error_m: achieved error at the grid points: ``max |TIN - grid|`` for
            ``bound="none"``, ``max(TIN - grid)`` (over-estimate) for "upper",
            ``max(grid - TIN)`` for "lower".
        mean_abs_error_m: mean ``|TIN - grid|`` over the grid points in the area.
        bound: "none", "upper" or "lower".
        area_m: ``(x_min, x_max, y_min, y_max)`` covered by the triangles, metres: the requested
            area snapped outward to the terrain's grid lines (it contains the requested area).
        tolerance_m: the requested tolerance (None: vertex budget only, or a tolerance grid).
        within_tolerance: whether the one-sided error meets the requested tolerance (or
            tolerance grid) at every grid point; None when no tolerance was asked for.
    """

    vertices_m: np.ndarray
    triangles: np.ndarray
    vertex_triangles: tuple[np.ndarray, ...]
    max_error_m: float
    mean_abs_error_m: float
    bound: str
    area_m: tuple[float, float, float, float]
    tolerance_m: float | None = None
    within_tolerance: bool | None = None
    _affine: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        v = np.array(self.vertices_m, dtype=np.float64)
        t = np.array(self.triangles, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or t.ndim != 2 or t.shape[1] != 3:
            raise ValueError(f"TIN vertices_m must be (m, 3) and triangles (T, 3), got {v.shape}, {t.shape}")
        affine = np.empty((t.shape[0], 6))
        for k in range(t.shape[0]):
            x0, y0, m00, m01, m10, m11, det = _barycentric_setup(v[t[k], :2])
            if not det > 0:
                raise ValueError(f"TIN triangle {k} is degenerate or not counter-clockwise (det {det})")
            affine[k] = (x0, y0, m00, m01, m10, m11)
        d_l = tuple(np.array(d, dtype=np.int64) for d in self.vertex_triangles)
        for arr in (v, t, affine, *d_l):
            arr.flags.writeable = False
        object.__setattr__(self, "vertex_triangles", d_l)
        object.__setattr__(self, "vertices_m", v)
        object.__setattr__(self, "triangles", t)
        object.__setattr__(self, "_affine", affine)

    @property
    def n_vertices(self) -> int:
        """m^TIN."""
        return int(self.vertices_m.shape[0])

    @property
    def n_triangles(self) -> int:
        """T^TIN."""
        return int(self.triangles.shape[0])

    def _clamp(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
        x, y = np.broadcast_arrays(np.asarray(x_m, np.float64), np.asarray(y_m, np.float64))
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
            raise ValueError("TIN: coordinates must be finite")
        x0, x1, y0, y1 = self.area_m
        return np.clip(x, x0, x1).ravel(), np.clip(y, y0, y1).ravel(), x.shape

    def barycentric(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """Containing triangle and barycentric weights of points (clamped to the area).

        Returns:
            ``(triangle, weights)``: shape ``s`` int64 and ``s + (3,)`` float64, where ``s`` is
            the broadcast shape; weights go with ``triangles[triangle]``.
        """
        xs, ys, shape = self._clamp(x_m, y_m)
        tri, lam = _locate(np.ascontiguousarray(xs), np.ascontiguousarray(ys), self._affine)
        return tri.reshape(shape), lam.reshape(shape + (3,))

    def find_triangle(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
        """Index of the triangle containing each point (int64 array of the broadcast shape);
        -1 outside the area (points are not clamped here)."""
        x, y = np.broadcast_arrays(np.asarray(x_m, np.float64), np.asarray(y_m, np.float64))
        x0, x1, y0, y1 = self.area_m
        tri, _ = self.barycentric(x, y)
        inside = (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)
        return np.where(inside, tri, -1)

    def height(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
        """TIN height (metres) at points, vectorised; points outside the area are clamped to it."""
        tri, lam = self.barycentric(x_m, y_m)
        h = self.vertices_m[:, 2][self.triangles[tri]]
        return np.sum(h * lam, axis=-1)

    def planes(self) -> np.ndarray:
        """(T, 3) plane of each triangle: ``h = a x + b y + c`` as rows ``(a, b, c)``."""
        p = self.vertices_m[self.triangles]  # (T, 3, 3)
        rhs = p[:, :, 2]
        mat = np.concatenate([p[:, :, :2], np.ones(p.shape[:2] + (1,))], axis=2)
        return np.linalg.solve(mat, rhs[..., None])[..., 0]

    def triangle_areas_m2(self) -> np.ndarray:
        """(T,) triangle areas in square metres."""
        p = self.vertices_m[self.triangles][:, :, :2]
        e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
        return 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


# --------------------------------------------------------------------------------------------
# Construction
# --------------------------------------------------------------------------------------------


def _delaunay(points_xy: np.ndarray) -> np.ndarray:
    """Counter-clockwise, non-degenerate Delaunay triangles of the points (int64 (T, 3))."""
    tri = scipy.spatial.Delaunay(points_xy)
    if len(tri.coplanar):
        raise TerrainError(f"Delaunay triangulation dropped {len(tri.coplanar)} point(s) (duplicates?)")
    s = tri.simplices.astype(np.int64)
    p = points_xy[s]
    det = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (p[:, 2, 0] - p[:, 0, 0])
    s[det < 0] = s[det < 0][:, [0, 2, 1]]
    return s[np.abs(det) > 1e-9 * max(1.0, float(np.ptp(points_xy, axis=0).max()) ** 2)]


@dataclass(frozen=True)
class _Window:
    """The grid points of the TIN's area: index box ``[j_lo, j_hi] x [i_lo, i_hi]`` of the grid."""

    terrain: Terrain
    area: tuple[float, float, float, float]
    i_lo: int
    i_hi: int
    j_lo: int
    j_hi: int

    @property
    def sub(self) -> tuple[slice, slice]:
        return slice(self.j_lo, self.j_hi + 1), slice(self.i_lo, self.i_hi + 1)

    @property
    def n_points(self) -> int:
        return max(0, self.i_hi - self.i_lo + 1) * max(0, self.j_hi - self.j_lo + 1)

    def args(self) -> tuple[np.ndarray, float, float, float, int, int, int, int]:
        """``(z, gx0, gy0, res, i_lo, i_hi, j_lo, j_hi)`` as the numba kernels take them."""
        t = self.terrain
        return t.elevation_m, t.bounds_m[0], t.bounds_m[2], t.resolution_m, self.i_lo, self.i_hi, self.j_lo, self.j_hi

    def xy(self) -> np.ndarray:
        """``(n_points, 2)`` positions of the window's grid points, row-major like ``z[sub]``."""
        t = self.terrain
        gy, gx = np.meshgrid(t.y_m[self.j_lo : self.j_hi + 1], t.x_m[self.i_lo : self.i_hi + 1], indexing="ij")
        return np.column_stack([gx.ravel(), gy.ravel()])


def _window(terrain: Terrain, area_m: tuple[float, float, float, float] | None) -> _Window:
    """The area (default ``terrain.area_m``), checked to lie inside the grid and snapped outward to
    the grid lines, and its grid points.

    Snapping leaves no strip between the last grid line and an edge of the area (a sampled area's
    side is rarely a multiple of the resolution): every point of the area lies in a grid cell the
    TIN covers whole, and the TIN's edges along the boundary can have vertices at grid points
    instead of running straight from corner to corner over whatever terrain the edge crosses.
    """
    area = tuple(float(v) for v in (area_m if area_m is not None else terrain.area_m))
    ax0, ax1, ay0, ay1 = area
    gx0, gx1, gy0, gy1 = terrain.bounds_m
    tol_xy = 1e-6 * terrain.resolution_m
    if not (ax1 > ax0 and ay1 > ay0):
        raise ValueError(f"empty area {area}")
    if ax0 < gx0 - tol_xy or ax1 > gx1 + tol_xy or ay0 < gy0 - tol_xy or ay1 > gy1 + tol_xy:
        raise TerrainError(f"TIN area {area} is not inside the terrain grid {terrain.bounds_m}")
    res = terrain.resolution_m
    ny, nx = terrain.elevation_m.shape
    i_lo = max(0, int(math.floor((ax0 - gx0) / res + 1e-9)))
    i_hi = min(nx - 1, int(math.ceil((ax1 - gx0) / res - 1e-9)))
    j_lo = max(0, int(math.floor((ay0 - gy0) / res + 1e-9)))
    j_hi = min(ny - 1, int(math.ceil((ay1 - gy0) / res - 1e-9)))
    snapped = (float(terrain.x_m[i_lo]), float(terrain.x_m[i_hi]), float(terrain.y_m[j_lo]), float(terrain.y_m[j_hi]))
    return _Window(terrain=terrain, area=snapped, i_lo=i_lo, i_hi=i_hi, j_lo=j_lo, j_hi=j_hi)


class _Greedy:
    """Greedy insertion into a Delaunay triangulation: the vertices placed so far, the grid points
    they occupy, and the per-triangle worst point (cached by vertex triple, since a triangle that
    survives a re-triangulation keeps its grid points).

    The worst point of a triangle is the one with the largest absolute interpolation error or,
    with a tolerance grid, the largest excess of that error over the point's tolerance."""

    def __init__(self, win: _Window, tol_grid: np.ndarray | None) -> None:
        t = win.terrain
        x0, x1, y0, y1 = win.area
        corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        self.win = win
        self.vertices: list[np.ndarray] = list(np.column_stack([corners, t.height(corners[:, 0], corners[:, 1])]))
        self.used: set[tuple[int, int]] = set()  # grid points already vertices (the corners may be)
        gx0, gy0, res = t.bounds_m[0], t.bounds_m[2], t.resolution_m
        for cx, cy in corners:
            ix, iy = int(round((cx - gx0) / res)), int(round((cy - gy0) / res))
            if abs(gx0 + ix * res - cx) <= 1e-6 * res and abs(gy0 + iy * res - cy) <= 1e-6 * res:
                self.used.add((iy, ix))
        # Errors at or below this are rounding noise of the interpolation, not terrain.
        self.noise_m = 1e-9 * (1.0 + float(np.abs(t.elevation_m).max()))
        self.per_point = tol_grid is not None
        self.tol = np.maximum(tol_grid, self.noise_m) if tol_grid is not None else np.zeros((1, 1))
        self._cache: dict[tuple[int, ...], tuple[float, int, int]] = {}

    def __len__(self) -> int:
        return len(self.vertices)

    def triangulation(self) -> tuple[np.ndarray, np.ndarray]:
        """``(vertices (m, 3), triangles (T, 3))`` of the current vertex set."""
        v = np.array(self.vertices)
        return v, _delaunay(v[:, :2])

    def _worst(self) -> tuple[float, int, int]:
        """The worst grid point over all triangles (refreshing the cache)."""
        v, tris = self.triangulation()
        cache: dict[tuple[int, ...], tuple[float, int, int]] = {}
        best = (-np.inf, -1, -1)
        for s in tris:
            key = tuple(sorted(int(k) for k in s))
            hit = self._cache.get(key)
            if hit is None:
                hit = _triangle_error(*self.win.args(), v[s], 0.0, self.tol, self.per_point)
            cache[key] = hit
            if hit[0] > best[0]:
                best = hit
        self._cache = cache
        return best

    def insert(self, iy: int, ix: int) -> bool:
        """Add grid point (iy, ix) at its grid height; False if it is a vertex already."""
        if (iy, ix) in self.used:
            return False
        t = self.win.terrain
        self.used.add((iy, ix))
        self.vertices.append(np.array([t.x_m[ix], t.y_m[iy], t.elevation_m[iy, ix]]))
        return True

    def run(self, limit: int, tolerance_m: float | None) -> None:
        """Insert worst points until ``limit`` vertices or no point is worse than the tolerance
        (``tolerance_m``, or the tolerance grid; 0 with neither)."""
        stop = 0.0 if self.per_point else max(self.noise_m, tolerance_m or 0.0)
        while len(self) < limit:
            err, iy, ix = self._worst()
            if iy < 0 or err <= stop or not self.insert(iy, ix):
                return


@dataclass(frozen=True)
class _Fit:
    """Vertex heights of one triangulation and the errors at the window's grid points."""

    vertices: np.ndarray  # (m, 3), heights after lifting / lowering
    triangles: np.ndarray  # (T, 3)
    tri_of: np.ndarray  # (n,) triangle of each grid point
    interp0: np.ndarray  # (n,) interpolating TIN (grid heights at the vertices) at the grid points
    diff: np.ndarray  # (n,) TIN - grid
    one_sided: np.ndarray  # (n,) the error the bound is judged by (|diff|, TIN - grid, grid - TIN)


def _edge_crossings(win: _Window, v: np.ndarray, tris: np.ndarray) -> tuple[np.ndarray, ...]:
    """Where the TIN's edges cross the grid lines inside the area (grid points excluded).

    Inside one grid cell the TIN is linear on each triangle's part, so ``TIN - terrain`` is a
    linear function minus a bilinear one; it has no interior minimum, and along a grid line it
    is linear between the grid points and these crossings. Bounding here as well keeps a TIN
    edge that crosses a cell from folding below the terrain between two bounded grid points.

    Returns:
        ``(cols (c, 3), w (c, 3), xy (c, 2), h (c,), tri (c,))``: the edge's two vertices (and a
        third with weight 0), the interpolation weights, the positions (metres), the bilinear
        terrain heights (metres) and a triangle holding the edge.
    """
    t = win.terrain
    gx0, gy0, res = t.bounds_m[0], t.bounds_m[2], t.resolution_m
    edges: dict[tuple[int, int], tuple[int, int]] = {}
    for k, s in enumerate(tris):
        for a in range(3):
            u, w_ = int(s[a]), int(s[(a + 1) % 3])
            edges.setdefault((min(u, w_), max(u, w_)), (k, int(s[(a + 2) % 3])))
    cols, ws, xys, tri = [], [], [], []
    for (u, w_), (k, third) in edges.items():
        pu, pw = v[u, :2], v[w_, :2]
        params = []
        for ax, g0, lo, hi in ((0, gx0, win.i_lo, win.i_hi), (1, gy0, win.j_lo, win.j_hi)):
            a_, b_ = sorted((pu[ax], pw[ax]))
            if b_ - a_ <= 1e-9 * res:
                continue
            first = max(lo, int(math.ceil((a_ - g0) / res + 1e-9)))
            last = min(hi, int(math.floor((b_ - g0) / res - 1e-9)))
            lines = g0 + res * np.arange(first, last + 1)
            params.append((lines - pu[ax]) / (pw[ax] - pu[ax]))
        if not params:
            continue
        tt = np.concatenate(params)
        tt = tt[(tt > 0.0) & (tt < 1.0)]
        cols.append(np.tile([u, w_, third], (tt.size, 1)))
        ws.append(np.column_stack([1.0 - tt, tt, np.zeros(tt.size)]))
        xys.append(pu[None, :] + tt[:, None] * (pw - pu)[None, :])
        tri.append(np.full(tt.size, k))
    if not cols:
        return np.zeros((0, 3), np.int64), np.zeros((0, 3)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, np.int64)
    xy = np.concatenate(xys)
    return (np.concatenate(cols).astype(np.int64), np.concatenate(ws), xy,
            np.asarray(t.height(xy[:, 0], xy[:, 1]), dtype=np.float64), np.concatenate(tri).astype(np.int64))


def _fit(win: _Window, v: np.ndarray, tris: np.ndarray, bound: Bound) -> _Fit:
    """Locate the grid points in ``tris`` and, for a bounded TIN, solve the bound LP (which also
    holds the bound where the TIN's edges cross the grid lines, :func:`_edge_crossings`)."""
    z, *rest = win.args()
    ny, nx = z.shape
    tri_of, lam = _assign_grid(ny, nx, *rest, v, tris)
    t_idx = tri_of[win.sub].ravel()
    if np.any(t_idx < 0):
        raise TerrainError("internal error: some grid points of the area are not covered by the TIN")
    w = lam[win.sub].reshape(-1, 3)
    zg = z[win.sub].ravel()
    cols = tris[t_idx]
    interp0 = np.sum(v[:, 2][cols] * w, axis=1)
    v = v.copy()
    if bound != "none":
        cols_e, w_e, xy_e, z_e, tri_e = _edge_crossings(win, v, tris)
        v[:, 2] = _solve_bound(
            v[:, 2], np.concatenate([cols, cols_e]), np.concatenate([w, w_e]), np.concatenate([zg, z_e]),
            np.concatenate([win.xy(), xy_e]), np.concatenate([t_idx, tri_e]), bound,
        )
    diff = np.sum(v[:, 2][cols] * w, axis=1) - zg
    one_sided = np.abs(diff) if bound == "none" else (diff if bound == "upper" else -diff)
    return _Fit(vertices=v, triangles=tris, tri_of=t_idx, interp0=interp0, diff=diff, one_sided=one_sided)


def _refinement_points(win: _Window, fit: _Fit, tol: np.ndarray, room: int) -> list[tuple[int, int]]:
    """For each triangle whose one-sided error exceeds the tolerance somewhere (worst first, at
    most ``room``), its grid point of largest interpolation error (where a vertex helps most)."""
    excess = fit.one_sided - tol
    n_t = fit.triangles.shape[0]
    tri_excess = np.full(n_t, -np.inf)
    np.maximum.at(tri_excess, fit.tri_of, excess)
    z = win.terrain.elevation_m[win.sub].ravel()
    err0 = np.abs(z - fit.interp0)
    order = np.lexsort((-err0, fit.tri_of))  # by triangle, then largest interpolation error
    first = order[np.r_[0, np.flatnonzero(np.diff(fit.tri_of[order])) + 1]]
    ncols = win.i_hi - win.i_lo + 1
    out = []
    for t in np.argsort(-tri_excess, kind="stable"):
        if tri_excess[t] <= 0 or len(out) >= room:
            break
        k = first[np.searchsorted(fit.tri_of[first], t)]
        if fit.tri_of[k] == t and err0[k] > 0:
            out.append((win.j_lo + int(k) // ncols, win.i_lo + int(k) % ncols))
    return out


def _assemble(win: _Window, fit: _Fit, bound: Bound, tolerance_m: float | None, met: bool | None) -> TIN:
    vt: list[list[int]] = [[] for _ in range(fit.vertices.shape[0])]
    for t, s in enumerate(fit.triangles):
        for k in s:
            vt[int(k)].append(t)
    return TIN(
        vertices_m=fit.vertices,
        triangles=fit.triangles,
        vertex_triangles=tuple(np.array(sorted(x), dtype=np.int64) for x in vt),
        max_error_m=float(fit.one_sided.max(initial=0.0)),
        mean_abs_error_m=float(np.abs(fit.diff).mean()) if fit.diff.size else 0.0,
        bound=bound,
        area_m=win.area,
        tolerance_m=tolerance_m,
        within_tolerance=met,
    )


def build_tin(
    terrain: Terrain,
    *,
    tolerance_m: float | None = None,
    max_vertices: int | None = 16,
    bound: Bound = "none",
    area_m: tuple[float, float, float, float] | None = None,
    tolerance_grid_m: np.ndarray | None = None,
) -> TIN:
    """Greedy Delaunay TIN of ``terrain`` over ``area_m`` (default ``terrain.area_m``).

    Starts from the four corners of the area snapped outward to the grid lines and repeatedly inserts
    the grid point (inside the area) with the largest absolute vertical error, at its grid height,
    re-triangulating each time, until the max error is <= the tolerance or ``max_vertices``
    vertices are placed. With a tolerance grid the point inserted is the one whose error exceeds
    its own tolerance the most, so that vertices go where the terrain is rough *and* accuracy is
    asked for.

    Args:
        terrain: the terrain grid.
        tolerance_m: stop when the max error at the grid points is at most this (metres). For a
            bounded TIN the tolerance applies to the one-sided error after lifting: while it is
            exceeded and the budget allows, each triangle where it is gets a vertex at its grid
            point of largest interpolation error and the LP is solved again.
        max_vertices: vertex budget (>= 4), None for no budget (then a tolerance is needed).
        bound: "none" (interpolating), "upper" (TIN >= terrain at every grid point of the area and
            where the TIN's edges cross grid lines) or "lower" (the mirror image). Bounds are exact:
            vertex heights solve the LP "minimise the summed over-estimate over all grid points (a
            weighted sum of vertex lifts) subject to TIN >= terrain at those points", with HiGHS.
        area_m: ``(x_min, x_max, y_min, y_max)`` inside the terrain grid.
        tolerance_grid_m: optional tolerance per grid point, metres, shape of
            ``terrain.elevation_m`` (``inf``: no requirement there); replaces ``tolerance_m``
            (see :func:`tolerance_grid`).

    Returns:
        The :class:`TIN`. The paper's coarse TIN (Fig. 3b) has 16 vertices and 24 triangles.

    Raises:
        ValueError: bad arguments. TerrainError: area outside the grid or LP failure.
    """
    tol_grid = _check_build_args(terrain, tolerance_m, max_vertices, bound, tolerance_grid_m)
    win = _window(terrain, area_m)
    budget = max_vertices if max_vertices is not None else 4 + win.n_points
    greedy = _Greedy(win, tol_grid)
    greedy.run(budget, tolerance_m)
    fit = _fit(win, *greedy.triangulation(), bound)
    if tol_grid is None and tolerance_m is None:
        return _assemble(win, fit, bound, tolerance_m, None)
    tol = tol_grid[win.sub].ravel() if tol_grid is not None else np.full(fit.diff.size, float(tolerance_m))
    # A bounded TIN can still exceed the tolerance after lifting (the lift spreads over whole
    # triangles): refine the triangles where it does and lift again. Each round adds grid points
    # that are not vertices yet, so this ends.
    while bound != "none" and len(greedy) < budget:
        pts = _refinement_points(win, fit, tol, budget - len(greedy))
        if not [p for p in pts if greedy.insert(*p)]:
            break
        fit = _fit(win, *greedy.triangulation(), bound)
    return _assemble(win, fit, bound, tolerance_m, bool(np.all(fit.one_sided <= tol + 1e-9)))


def _check_build_args(
    terrain: Terrain, tolerance_m: float | None, max_vertices: int | None, bound: str, tolerance_grid_m: np.ndarray | None
) -> np.ndarray | None:
    """Validate :func:`build_tin`'s arguments; the tolerance grid as float64 (or None)."""
    if bound not in ("none", "upper", "lower"):
        raise ValueError(f"bound must be 'none', 'upper' or 'lower', got {bound!r}")
    if max_vertices is None and tolerance_m is None and tolerance_grid_m is None:
        raise ValueError("give tolerance_m, tolerance_grid_m, max_vertices or more than one")
    if max_vertices is not None and max_vertices < 4:
        raise ValueError(f"max_vertices must be >= 4 (the area corners), got {max_vertices}")
    if tolerance_m is not None and not tolerance_m >= 0:
        raise ValueError(f"tolerance_m must be >= 0, got {tolerance_m}")
    if tolerance_grid_m is None:
        return None
    grid = np.asarray(tolerance_grid_m, dtype=np.float64)
    if grid.shape != terrain.elevation_m.shape or np.any(np.isnan(grid)) or np.any(grid < 0):
        raise ValueError(
            f"tolerance_grid_m must be a non-negative array of the grid's shape {terrain.elevation_m.shape}, "
            f"got shape {grid.shape}"
        )
    if max_vertices is None and not np.all(np.isfinite(grid)):
        raise ValueError("a tolerance grid with infinite entries needs max_vertices or tolerance limits everywhere")
    return grid


def tolerance_grid(
    terrain: Terrain,
    tolerance_m: float | None,
    *,
    focus_tolerance_m: float | None = None,
    focus_points_m: np.ndarray | None = None,
    focus_segments_m: np.ndarray | None = None,
    focus_radius_m: float = 0.0,
) -> np.ndarray | None:
    """A tolerance per grid point for :func:`build_tin`: ``focus_tolerance_m`` within
    ``focus_radius_m`` of a focus point or segment, ``tolerance_m`` elsewhere (``inf`` for None).

    Args:
        terrain: the grid the tolerances are for.
        tolerance_m: the tolerance away from the focus, metres (None: none asked there).
        focus_tolerance_m: the tolerance near the focus, metres (None: no focus).
        focus_points_m: ``(k, 2)`` points ``(x, y)``, metres.
        focus_segments_m: ``(s, 2, 2)`` segments (two ``(x, y)`` ends each), metres.
        focus_radius_m: distance from a point or a segment that counts as near, metres.

    Returns:
        ``(ny, nx)`` tolerances in metres, or None when neither tolerance is given.
    """
    if tolerance_m is None and focus_tolerance_m is None:
        return None
    far = math.inf if tolerance_m is None else float(tolerance_m)
    grid = np.full(terrain.elevation_m.shape, far)
    if focus_tolerance_m is None:
        return grid
    gx, gy = np.meshgrid(terrain.x_m, terrain.y_m)
    pts = np.zeros((0, 2)) if focus_points_m is None else np.asarray(focus_points_m, dtype=np.float64).reshape(-1, 2)
    segs = np.zeros((0, 2, 2)) if focus_segments_m is None else np.asarray(focus_segments_m, np.float64).reshape(-1, 2, 2)
    near = np.zeros(grid.shape, dtype=bool)
    for a, b in [(p, p) for p in pts] + [(s[0], s[1]) for s in segs]:
        d = b - a
        length2 = float(d @ d)
        u = np.zeros(grid.shape) if length2 == 0 else np.clip(((gx - a[0]) * d[0] + (gy - a[1]) * d[1]) / length2, 0, 1)
        near |= np.hypot(gx - a[0] - u * d[0], gy - a[1] - u * d[1]) <= focus_radius_m
    grid[near] = np.minimum(grid[near], float(focus_tolerance_m))
    return grid


def _upper_hull_rows(xy: np.ndarray, zs: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Indices of the points that can bind "plane over triangle >= z": per triangle, the vertices
    of the upper convex hull of its points (a plane lies above a point set iff it lies above
    that set's upper hull). Small or degenerate groups are kept whole."""
    keep: list[np.ndarray] = []
    order = np.argsort(tri, kind="stable")
    bounds = np.flatnonzero(np.diff(tri[order])) + 1
    for idx in np.split(order, bounds):
        if idx.size <= 16:
            keep.append(idx)
            continue
        pts = np.column_stack([xy[idx], zs[idx]])
        try:
            hull = scipy.spatial.ConvexHull(pts)
        except scipy.spatial.QhullError:
            keep.append(idx)
            continue
        up = hull.equations[:, 2] > 1e-12
        keep.append(idx[np.unique(hull.simplices[up])] if up.any() else idx)
    return np.sort(np.concatenate(keep)) if keep else np.zeros(0, dtype=np.int64)


def _solve_bound(
    h0: np.ndarray, cols: np.ndarray, w: np.ndarray, zg: np.ndarray, xy: np.ndarray, tri: np.ndarray, bound: str
) -> np.ndarray:
    """Vertex heights of the tightest TIN on one side of the grid (exact LP, HiGHS).

    upper: minimise sum_p TIN(p) s.t. TIN(p) >= z_p for all grid points p, h >= h0.
    Only points the interpolating TIN (h0) does not already satisfy can bind (weights >= 0 and
    h >= h0), and of those only the upper-hull vertices of each triangle's points, so only those
    rows enter the LP (an exact reduction). lower: the mirror image.

    Args:
        h0: (m,) interpolating vertex heights. cols, w: (N, 3) vertex ids and barycentric
            weights of the N grid points; zg: (N,) grid heights; xy: (N, 2); tri: (N,) triangle.
    """
    sgn = 1.0 if bound == "upper" else -1.0
    m = h0.size
    interp0 = np.sum(h0[cols] * w, axis=1)
    viol = np.flatnonzero(sgn * (zg - interp0) > 0)
    if viol.size == 0:
        return h0.copy()
    rows_kept = viol[_upper_hull_rows(xy[viol], sgn * zg[viol], tri[viol])]
    n_rows = rows_kept.size
    c = sgn * np.bincount(cols.ravel(), weights=w.ravel(), minlength=m)
    a_ub = scipy.sparse.csr_matrix(
        (-sgn * w[rows_kept].ravel(), (np.repeat(np.arange(n_rows), 3), cols[rows_kept].ravel())), shape=(n_rows, m)
    )
    b_ub = -sgn * zg[rows_kept]
    bounds = [(h, None) if bound == "upper" else (None, h) for h in h0]
    res = scipy.optimize.linprog(c, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    if res.status != 0:
        raise TerrainError(f"TIN bound LP failed: {res.message}")
    h = np.asarray(res.x, dtype=np.float64)
    # Close any residual violation (solver tolerances; checked at every grid point, not only the
    # LP's rows) with a uniform shift, which moves the interpolant by the same amount everywhere
    # since barycentric weights sum to 1.
    resid = float((sgn * (zg - np.sum(h[cols] * w, axis=1))).max(initial=0.0))
    return h + sgn * (max(resid, 0.0) + _BOUND_SAFETY_M)
