"""The terrain on a regular local grid: heights, terrain profiles, slope and hillshade.

:class:`Terrain` is a DEM (:mod:`envs.terrain.dem`) resampled onto a regular grid in the project's local
frame (:mod:`envs.terrain.geodesy`): ``x`` east and ``y`` north in metres about an :class:`~envs.terrain.geodesy.Origin`,
heights in metres **above the vertical datum** of the DEM (EGM96 geoid for SRTM), not strict
ENU "up" (see :mod:`envs.terrain.geodesy` for why: ITM handles earth curvature from profiles of heights above
the datum, and the planner's bounds are altitudes).

Profiles follow the ITM / SPLAT! "PFL" layout: ``[n_intervals, step_m, z_0, ..., z_n]`` with
``n_intervals + 1`` equally spaced elevations from the transmitter ``a`` to the receiver ``b``.
:meth:`Terrain.profiles` extracts many at once with a numba kernel (the environment's hot path).

The DEM readers (``read_hgt``, ``mosaic_hgt``, ``read_geotiff``, ...) live in :mod:`envs.terrain.dem`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numba
import numpy as np

from envs.terrain.dem import DEM, TerrainError, load_embedded_dem
from envs.terrain.geodesy import Origin, enu_to_geodetic

__all__ = ["Terrain", "load_default_terrain", "default_window", "MAX_GRID_SAMPLES"]


# --------------------------------------------------------------------------------------------
# numba kernels (grid: z[iy, ix] at x = x0 + ix * res, y = y0 + iy * res)
# --------------------------------------------------------------------------------------------


# Floating-point flags: no reassociation and no FMA contraction, so that the profile kernel and
# the height kernel round identically (profile end points equal height(a), height(b) exactly),
# (1 - t) * a + t * b is exactly a at t = 0 and b at t = 1, and the interpolant is exact at
# grid points. Inputs are checked to be finite beforehand.
_FASTMATH = {"nsz"}

MAX_GRID_SAMPLES: int = 16_000_000
"""Most samples a terrain grid may have (4000 x 4000, 128 MB of float64): a larger request is
refused before anything is allocated."""


@numba.njit(cache=True, fastmath=_FASTMATH)
def _height_kernel(
    zp: np.ndarray, nx: int, ny: int, x0: float, y0: float, inv_res: float, xs: np.ndarray, ys: np.ndarray
) -> np.ndarray:
    """Bilinear heights at (xs[k], ys[k]); zp is the grid padded by one edge row/column."""
    nxp = zp.shape[1]
    zf = zp.ravel()
    fmx = nx - 1.0
    fmy = ny - 1.0
    out = np.empty(xs.size)
    for k in range(xs.size):
        if not (np.isfinite(xs[k]) and np.isfinite(ys[k])):
            raise ValueError("Terrain.height: coordinates must be finite (got NaN or inf)")
        fx = min(max((xs[k] - x0) * inv_res, 0.0), fmx)
        fy = min(max((ys[k] - y0) * inv_res, 0.0), fmy)
        ix = np.int64(fx)
        iy = np.int64(fy)
        tx = fx - ix
        ty = fy - iy
        q = iy * nxp + ix
        z00 = zf[q]
        z01 = zf[q + 1]
        z10 = zf[q + nxp]
        z11 = zf[q + nxp + 1]
        out[k] = (z00 * (1.0 - tx) + z01 * tx) * (1.0 - ty) + (z10 * (1.0 - tx) + z11 * tx) * ty
    return out


height_kernel = _height_kernel
"""Bilinear heights ``(zp, nx, ny, x0, y0, inv_res, xs, ys) -> (k,)`` m, compiled (arguments from
:meth:`Terrain.height_kernel_args`): what :meth:`Terrain.height` computes, callable from numba code."""


@numba.njit(cache=True)
def _profiles_setup(
    a: np.ndarray, b: np.ndarray, step_scalar: float, step_arr: np.ndarray, max_points: int
) -> tuple[np.ndarray, int, int]:
    """Intervals per link (n_int), output width and a status (0 ok, 1 non-finite coordinate,
    2 step not > 0). step_arr of size 0 means "use step_scalar"; max_points <= 0: no cap."""
    n = a.shape[0]
    n_int = np.empty(n, dtype=np.int64)
    width = 2
    for k in range(n):
        if not (np.isfinite(a[k, 0]) and np.isfinite(a[k, 1]) and np.isfinite(b[k, 0]) and np.isfinite(b[k, 1])):
            return n_int, width, 1
        step = step_arr[k] if step_arr.size > 0 else step_scalar
        if not step > 0.0:
            return n_int, width, 2
        d = math.hypot(b[k, 0] - a[k, 0], b[k, 1] - a[k, 1])
        m = 1
        if d > 0.0:
            m = int(math.ceil(d / step - 1e-9))
            if m < 1:
                m = 1
        if max_points > 0 and m > max_points - 1:
            m = max_points - 1
        n_int[k] = m
        if m + 1 > width:
            width = m + 1
    if max_points > 0:
        width = max_points
    return n_int, width, 0


@numba.njit(cache=True, fastmath=_FASTMATH)
def _profiles_chunk(
    zp: np.ndarray,
    nx: int,
    ny: int,
    x0: float,
    y0: float,
    inv_res: float,
    a: np.ndarray,
    b: np.ndarray,
    n_int: np.ndarray,
    out: np.ndarray,
    step_out: np.ndarray,
    k_begin: int,
    k_end: int,
) -> None:
    """Profiles k_begin..k_end-1. Two passes per link (grid indices and weights, then the
    gathers) so that the first pass vectorises; same arithmetic as _height_kernel."""
    nxp = zp.shape[1]
    zf = zp.ravel()
    width = out.shape[1]
    qs = np.empty(width, dtype=np.int64)
    txs = np.empty(width)
    tys = np.empty(width)
    fmx = nx - 1.0
    fmy = ny - 1.0
    for k in range(k_begin, k_end):
        ax = a[k, 0]
        ay = a[k, 1]
        bx = b[k, 0]
        by = b[k, 1]
        m = n_int[k]
        step_out[k] = math.hypot(bx - ax, by - ay) / m
        inv_m = 1.0 / m
        fxa = (ax - x0) * inv_res
        fya = (ay - y0) * inv_res
        fxb = (bx - x0) * inv_res
        fyb = (by - y0) * inv_res
        for p in range(m + 1):
            t = p * inv_m
            fx = min(max((1.0 - t) * fxa + t * fxb, 0.0), fmx)
            fy = min(max((1.0 - t) * fya + t * fyb, 0.0), fmy)
            ix = np.int64(fx)
            iy = np.int64(fy)
            txs[p] = fx - ix
            tys[p] = fy - iy
            qs[p] = iy * nxp + ix
        # m * (1 / m) may round below 1: redo the end point from b exactly.
        fx = min(max(fxb, 0.0), fmx)
        fy = min(max(fyb, 0.0), fmy)
        ix = np.int64(fx)
        iy = np.int64(fy)
        txs[m] = fx - ix
        tys[m] = fy - iy
        qs[m] = iy * nxp + ix
        row = out[k]
        for p in range(m + 1):
            q = qs[p]
            tx = txs[p]
            ty = tys[p]
            z00 = zf[q]
            z01 = zf[q + 1]
            z10 = zf[q + nxp]
            z11 = zf[q + nxp + 1]
            row[p] = (z00 * (1.0 - tx) + z01 * tx) * (1.0 - ty) + (z10 * (1.0 - tx) + z11 * tx) * ty


@numba.njit(cache=True)
def _profiles_serial(
    zp: np.ndarray, nx: int, ny: int, x0: float, y0: float, inv_res: float,
    a: np.ndarray, b: np.ndarray, step_scalar: float, step_arr: np.ndarray, max_points: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    n_int, width, status = _profiles_setup(a, b, step_scalar, step_arr, max_points)
    out = np.full((a.shape[0], width), np.nan)
    step_out = np.empty(a.shape[0])
    if status == 0:
        _profiles_chunk(zp, nx, ny, x0, y0, inv_res, a, b, n_int, out, step_out, 0, a.shape[0])
    return out, n_int + 1, step_out, status


@numba.njit(cache=True, parallel=True)
def _profiles_parallel(
    zp: np.ndarray, nx: int, ny: int, x0: float, y0: float, inv_res: float,
    a: np.ndarray, b: np.ndarray, step_scalar: float, step_arr: np.ndarray, max_points: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    n_int, width, status = _profiles_setup(a, b, step_scalar, step_arr, max_points)
    n = a.shape[0]
    out = np.full((n, width), np.nan)
    step_out = np.empty(n)
    if status == 0:
        chunk = 256
        for c in numba.prange((n + chunk - 1) // chunk):
            _profiles_chunk(zp, nx, ny, x0, y0, inv_res, a, b, n_int, out, step_out, c * chunk, min(n, (c + 1) * chunk))
    return out, n_int + 1, step_out, status


_EMPTY_STEPS = np.zeros(0)
_EMPTY_STEPS.flags.writeable = False


def _xy_array(arr: object, name: str) -> np.ndarray:
    a = np.ascontiguousarray(arr, dtype=np.float64)
    if a.ndim == 1 and a.shape[0] == 2:
        a = a.reshape(1, 2)
    if a.ndim != 2 or a.shape[1] != 2:
        raise ValueError(f"{name} must have shape (n, 2) (x, y in metres), got {a.shape}")
    return a


# --------------------------------------------------------------------------------------------
# Terrain
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Terrain:
    """Elevation on a regular local grid (see the module docstring for the frame).

    Attributes:
        x_m: (nx,) ascending east coordinates of the grid columns, metres.
        y_m: (ny,) ascending north coordinates of the grid rows, metres.
        elevation_m: (ny, nx) float64 heights above the datum, metres; ``elevation_m[iy, ix]``
            is at ``(x_m[ix], y_m[iy])`` (row index = north index, ascending). Read-only.
        resolution_m: grid spacing in metres (the same in x and y).
        origin: the local frame's origin (None for synthetic terrain).
        area_m: ``(x_min, x_max, y_min, y_max)`` the area the grid was built for (without
            margin); the grid covers it. Defaults to :attr:`bounds_m`.
        n_voids_filled: voids that had been filled in the whole source DEM.
        n_voids_filled_in_window: filled DEM samples inside the window's lat/lon box.
        sources: provenance strings of the source DEM.
    """

    x_m: np.ndarray
    y_m: np.ndarray
    elevation_m: np.ndarray
    resolution_m: float
    origin: Origin | None = None
    area_m: tuple[float, float, float, float] | None = None
    n_voids_filled: int = 0
    n_voids_filled_in_window: int = 0
    sources: tuple[str, ...] = ()
    _padded: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        x = np.array(self.x_m, dtype=np.float64)
        y = np.array(self.y_m, dtype=np.float64)
        z = np.ascontiguousarray(np.array(self.elevation_m, dtype=np.float64))
        res = float(self.resolution_m)
        if not (res > 0 and math.isfinite(res)):
            raise TerrainError(f"Terrain resolution_m must be positive, got {self.resolution_m}")
        if x.ndim != 1 or y.ndim != 1 or x.size < 2 or y.size < 2:
            raise TerrainError(f"Terrain x_m and y_m must be 1-D with >= 2 points, got {x.shape}, {y.shape}")
        if z.shape != (y.size, x.size):
            raise TerrainError(f"Terrain elevation_m must have shape (ny, nx) = {(y.size, x.size)}, got {z.shape}")
        for name, v in (("x_m", x), ("y_m", y)):
            if not np.allclose(np.diff(v), res, rtol=0, atol=1e-6 * res):
                raise TerrainError(f"Terrain {name} must be ascending with constant spacing resolution_m = {res}")
        if not np.all(np.isfinite(z)):
            raise TerrainError("Terrain elevation_m contains NaN or inf")
        area = self.area_m if self.area_m is not None else (x[0], x[-1], y[0], y[-1])
        area = tuple(float(v) for v in area)
        tol = 1e-6 * res
        if not (x[0] - tol <= area[0] < area[1] <= x[-1] + tol and y[0] - tol <= area[2] < area[3] <= y[-1] + tol):
            raise TerrainError(f"Terrain area_m {area} must be a non-empty box inside the grid {(x[0], x[-1], y[0], y[-1])}")
        for arr in (x, y, z):
            arr.flags.writeable = False
        object.__setattr__(self, "x_m", x)
        object.__setattr__(self, "y_m", y)
        object.__setattr__(self, "elevation_m", z)
        object.__setattr__(self, "resolution_m", res)
        object.__setattr__(self, "area_m", area)
        object.__setattr__(self, "sources", tuple(self.sources))
        # The grid padded by one edge row/column: the kernels then need no index clamping.
        padded = np.ascontiguousarray(np.pad(z, ((0, 1), (0, 1)), mode="edge"))
        padded.flags.writeable = False
        object.__setattr__(self, "_padded", padded)

    def _kernel_grid(self) -> tuple[np.ndarray, int, int, float, float, float]:
        return (self._padded, self.x_m.size, self.y_m.size, float(self.x_m[0]), float(self.y_m[0]), 1.0 / self.resolution_m)

    def height_kernel_args(self) -> tuple[np.ndarray, int, int, float, float, float]:
        """The grid as compiled callers pass it to :func:`height_kernel` (``height_kernel(*args, xs, ys)``
        is :meth:`height` for flat float64 arrays, inside numba code)."""
        return self._kernel_grid()

    # ---- construction -----------------------------------------------------------------------
    @classmethod
    def from_dem(
        cls,
        dem: DEM,
        origin: Origin,
        x_range_m: tuple[float, float] = (0.0, 7000.0),
        y_range_m: tuple[float, float] = (0.0, 7000.0),
        resolution_m: float = 30.0,
        margin_m: float = 0.0,
    ) -> "Terrain":
        """Resample ``dem`` (bilinear in lat/lon) onto a local grid.

        The grid starts at ``(x_min - margin_m, y_min - margin_m)`` with spacing exactly
        ``resolution_m`` and extends until it covers ``x_max + margin_m`` / ``y_max + margin_m``
        (so the last row/column may lie up to one cell beyond; see :attr:`bounds_m`).

        Raises:
            TerrainError: if the window (with margin) is not inside the DEM, or if every DEM
                sample under the window was a void.
        """
        (x_lo, x_hi), (y_lo, y_hi) = (float(v) for v in x_range_m), (float(v) for v in y_range_m)
        res = float(resolution_m)
        if not (res > 0 and math.isfinite(res)):
            raise TerrainError(f"resolution_m must be positive, got {resolution_m}")
        if not (x_hi > x_lo and y_hi > y_lo):
            raise TerrainError(f"empty window x {x_lo}..{x_hi}, y {y_lo}..{y_hi} (metres)")
        if margin_m < 0:
            raise TerrainError(f"margin_m must be >= 0, got {margin_m}")
        nx = int(math.ceil((x_hi - x_lo + 2 * margin_m) / res - 1e-9)) + 1
        ny = int(math.ceil((y_hi - y_lo + 2 * margin_m) / res - 1e-9)) + 1
        if nx * ny > MAX_GRID_SAMPLES:
            raise TerrainError(
                f"a grid of x {x_lo - margin_m:.0f}..{x_hi + margin_m:.0f} m, y {y_lo - margin_m:.0f}..{y_hi + margin_m:.0f} m "
                f"at resolution_m = {res:g} m has {nx:,} x {ny:,} samples, more than the {MAX_GRID_SAMPLES:,} allowed; "
                f"use a coarser resolution or a smaller area"
            )
        x = (x_lo - margin_m) + np.arange(nx) * res
        y = (y_lo - margin_m) + np.arange(ny) * res
        # the window's edges first: a window outside the DEM is refused before the full grid exists
        ex = np.concatenate([x, x, np.full(ny, x[0]), np.full(ny, x[-1])])
        ey = np.concatenate([np.full(nx, y[0]), np.full(nx, y[-1]), y, y])
        lat_e, lon_e, _ = enu_to_geodetic(ex, ey, 0.0, origin)
        box = (float(lat_e.min()), float(lat_e.max()), float(lon_e.min()), float(lon_e.max()))
        s, n, w, e = dem.bounds_deg
        if box[0] < s or box[1] > n or box[2] < w or box[3] > e:
            raise TerrainError(
                f"window x {x[0]:.0f}..{x[-1]:.0f} m, y {y[0]:.0f}..{y[-1]:.0f} m about origin "
                f"({origin.lat_deg:.6f}, {origin.lon_deg:.6f}) covers lat {box[0]:.5f}..{box[1]:.5f}, "
                f"lon {box[2]:.5f}..{box[3]:.5f}, which is outside the DEM (lat {s:.5f}..{n:.5f}, "
                f"lon {w:.5f}..{e:.5f}; {', '.join(dem.sources) or 'unknown source'})"
            )
        xx, yy = np.meshgrid(x, y)
        lat, lon, _ = enu_to_geodetic(xx, yy, 0.0, origin)
        box = (float(lat.min()), float(lat.max()), float(lon.min()), float(lon.max()))
        under = dem.crop(*box)
        if under.n_voids_filled == under.elevation_m.size:
            raise TerrainError(
                f"window lat {box[0]:.5f}..{box[1]:.5f}, lon {box[2]:.5f}..{box[3]:.5f} lies entirely in voids of "
                f"{', '.join(dem.sources) or 'the DEM'}: there is no real elevation data there"
            )
        elev = dem.sample(lat, lon)
        return cls(
            x_m=x,
            y_m=y,
            elevation_m=elev,
            resolution_m=res,
            origin=origin,
            area_m=(x_lo, x_hi, y_lo, y_hi),
            n_voids_filled=dem.n_voids_filled,
            n_voids_filled_in_window=under.n_voids_filled,
            sources=dem.sources,
        )

    @classmethod
    def from_array(
        cls,
        elevation_m: np.ndarray,
        resolution_m: float,
        x0_m: float = 0.0,
        y0_m: float = 0.0,
        origin: Origin | None = None,
        sources: tuple[str, ...] = ("synthetic",),
    ) -> "Terrain":
        """Terrain from a (ny, nx) array whose ``[0, 0]`` sample is at ``(x0_m, y0_m)`` (row = north index)."""
        z = np.asarray(elevation_m, dtype=np.float64)
        if z.ndim != 2:
            raise TerrainError(f"elevation_m must be 2-D (ny, nx), got shape {z.shape}")
        ny, nx = z.shape
        return cls(
            x_m=x0_m + np.arange(nx) * float(resolution_m),
            y_m=y0_m + np.arange(ny) * float(resolution_m),
            elevation_m=z,
            resolution_m=resolution_m,
            origin=origin,
            sources=sources,
        )

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(ny, nx)."""
        return self.elevation_m.shape  # type: ignore[return-value]

    @property
    def bounds_m(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the grid points, metres."""
        return (float(self.x_m[0]), float(self.x_m[-1]), float(self.y_m[0]), float(self.y_m[-1]))

    def contains(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
        """Boolean array: True where ``(x, y)`` lies inside the grid's bounds (edges included)."""
        x0, x1, y0, y1 = self.bounds_m
        x, y = np.asarray(x_m, np.float64), np.asarray(y_m, np.float64)
        return (x >= x0) & (x <= x1) & (y >= y0) & (y <= y1)

    def height(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> np.ndarray:
        """Bilinear terrain height (metres above the datum) at ``(x, y)``, vectorised.

        Exact at the grid points. Points outside the grid are clamped to the nearest grid edge
        (they get the edge's height; use :meth:`contains` to detect them).

        Returns:
            float64 array of the broadcast shape of ``x_m`` and ``y_m`` (0-d for scalars).
        """
        x = np.asarray(x_m, np.float64)
        y = np.asarray(y_m, np.float64)
        if x.shape != y.shape:
            x, y = np.broadcast_arrays(x, y)
        h = _height_kernel(*self._kernel_grid(), np.ascontiguousarray(x).ravel(), np.ascontiguousarray(y).ravel())
        return h.reshape(x.shape)

    # ---- profiles ---------------------------------------------------------------------------
    def profile(self, a_xy: np.ndarray, b_xy: np.ndarray, step_m: float | None = None) -> np.ndarray:
        """Terrain profile from ``a`` to ``b`` in ITM PFL layout.

        Args:
            a_xy, b_xy: (2,) ground positions (x, y) in metres of the two terminals.
            step_m: wanted spacing (metres); default :attr:`resolution_m`.

        Returns:
            (n_intervals + 3,) float64 ``[n_intervals, step_m, z_0, ..., z_n]`` where
            ``n_intervals = max(1, ceil(distance / step_m))``, the actual step is
            ``distance / n_intervals`` and ``z_0 = height(a)``, ``z_n = height(b)`` exactly.
            A zero-length hop (a == b) gives ``n_intervals = 1``, ``step_m = 0`` and two equal
            elevations; the caller decides what a zero distance means (ITM rejects it).
        """
        elev, n_pts, step = self.profiles(np.reshape(a_xy, (1, 2)), np.reshape(b_xy, (1, 2)), step_m)
        n = int(n_pts[0])
        out = np.empty(n + 2)
        out[0] = n - 1
        out[1] = step[0]
        out[2:] = elev[0, :n]
        return out

    def profiles(
        self,
        a_xy: np.ndarray,
        b_xy: np.ndarray,
        step_m: float | np.ndarray | None = None,
        max_points: int | None = None,
        parallel: bool = False,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Many terrain profiles at once (compiled; the environment's hot path).

        Args:
            a_xy, b_xy: (n, 2) start and end positions (x, y) in metres.
            step_m: wanted spacing in metres, scalar or (n,); default :attr:`resolution_m`.
            max_points: output width. Profiles that would need more points are sampled more
                coarsely (``n_intervals = max_points - 1``, so their step grows). Default: the
                largest point count in the batch.
            parallel: use numba's thread pool. Only worth it for batches of thousands of links
                on otherwise idle cores (its start-up cost per call is large, and it slows down
                when the cores are busy); leave it False when environments already run in
                parallel processes.

        Returns:
            ``(elevations, n_points, step_m)``: (n, width) float64 elevations in metres from
            ``a`` to ``b`` (row k valid up to ``n_points[k]``, padded with NaN), (n,) int64
            point counts (``n_intervals + 1``, at least 2), and (n,) float64 actual steps
            (0 for a zero-length hop). Row k as PFL: ``[n_points[k] - 1, step_m[k],
            *elevations[k, :n_points[k]]]``.
        """
        a = _xy_array(a_xy, "a_xy")
        b = _xy_array(b_xy, "b_xy")
        if a.shape != b.shape:
            raise ValueError(f"a_xy and b_xy must have the same shape, got {a.shape} and {b.shape}")
        if step_m is None:
            step_scalar, step_arr = self.resolution_m, _EMPTY_STEPS
        elif np.ndim(step_m) == 0:
            step_scalar, step_arr = float(step_m), _EMPTY_STEPS  # type: ignore[arg-type]
        else:
            step_scalar = 0.0
            step_arr = np.ascontiguousarray(np.broadcast_to(np.asarray(step_m, np.float64), (a.shape[0],)))
        if max_points is None:
            cap = -1
        elif max_points < 2:
            raise ValueError(f"max_points must be >= 2, got {max_points}")
        else:
            cap = int(max_points)
        kernel = _profiles_parallel if parallel else _profiles_serial
        out, n_points, step_out, status = kernel(*self._kernel_grid(), a, b, step_scalar, step_arr, cap)
        if status == 1:
            raise ValueError("Terrain.profiles: a_xy and b_xy must be finite (got NaN or inf)")
        if status == 2:
            raise ValueError(f"Terrain.profiles: step_m must be > 0, got {step_m}")
        return out, n_points, step_out

    def los_obstruction_m(
        self,
        a_xyz: np.ndarray,
        b_xyz: np.ndarray,
        step_m: float | None = None,
        effective_earth_radius_m: float | None = None,
    ) -> np.ndarray:
        """How far the terrain rises above the straight line between two antennas.

        Args:
            a_xyz, b_xyz: (n, 3) or (3,) antenna positions (x, y, altitude above the datum), metres.
            step_m: profile spacing (default :attr:`resolution_m`).
            effective_earth_radius_m: if given (e.g. 4/3 * 6371 km), the earth bulge
                ``d1 * d2 / (2 R_eff)`` is added to the terrain; default flat (None).

        Returns:
            (n,) float64: max over the interior profile points of (terrain - line), metres.
            Positive means the line of sight is blocked by that much.
        """
        a = np.atleast_2d(np.asarray(a_xyz, np.float64))
        b = np.atleast_2d(np.asarray(b_xyz, np.float64))
        elev, n_pts, step = self.profiles(a[:, :2], b[:, :2], step_m)
        width = elev.shape[1]
        k = np.arange(width)[None, :]
        m = (n_pts - 1)[:, None]
        t = k / m
        line = a[:, 2:3] * (1 - t) + b[:, 2:3] * t
        ground = elev
        if effective_earth_radius_m is not None:
            d = step[:, None] * k
            ground = ground + d * (step[:, None] * m - d) / (2.0 * effective_earth_radius_m)
        diff = np.where((k > 0) & (k < m), ground - line, -np.inf)
        return diff.max(axis=1)

    # ---- maps ---------------------------------------------------------------------------------
    def slope_deg(self) -> np.ndarray:
        """(ny, nx) terrain slope in degrees (central differences)."""
        dz_dy, dz_dx = np.gradient(self.elevation_m, self.resolution_m)
        return np.degrees(np.arctan(np.hypot(dz_dx, dz_dy)))

    def hillshade(self, azimuth_deg: float = 315.0, altitude_deg: float = 45.0) -> np.ndarray:
        """(ny, nx) hillshade in [0, 1] for maps: cosine between the surface normal and a sun at
        ``azimuth_deg`` (clockwise from north) and ``altitude_deg`` above the horizon."""
        dz_dy, dz_dx = np.gradient(self.elevation_m, self.resolution_m)
        az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
        light = np.array([math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt)])
        norm = np.sqrt(dz_dx**2 + dz_dy**2 + 1.0)
        shade = (-dz_dx * light[0] - dz_dy * light[1] + light[2]) / norm
        return np.clip(shade, 0.0, 1.0)

    def stats(self) -> dict[str, object]:
        """Summary: min/max/mean/std elevation (m), shape, resolution, bounds, voids filled."""
        z = self.elevation_m
        return {
            "min_m": float(z.min()),
            "max_m": float(z.max()),
            "mean_m": float(z.mean()),
            "std_m": float(z.std()),
            "shape": self.shape,
            "resolution_m": self.resolution_m,
            "bounds_m": self.bounds_m,
            "area_m": self.area_m,
            "origin": None if self.origin is None else (self.origin.lat_deg, self.origin.lon_deg, self.origin.h_m),
            "n_voids_filled": self.n_voids_filled,
            "n_voids_filled_in_window": self.n_voids_filled_in_window,
            "sources": self.sources,
        }


# --------------------------------------------------------------------------------------------
# The default window (paper section V scenario placed on N55W003)
# --------------------------------------------------------------------------------------------


def default_window() -> dict[str, object]:
    """A copy of :data:`envs.data.terrain.DEFAULT_WINDOW` (embedded DEM name, origin, area)."""
    from envs.data.terrain import DEFAULT_WINDOW

    return dict(DEFAULT_WINDOW)


def load_default_terrain(resolution_m: float = 30.0, margin_m: float = 0.0) -> Terrain:
    """The paper scenario's terrain: the default window of the embedded N55W003 crop.

    Area x, y in [0, 7000] m about the origin in :data:`envs.data.terrain.DEFAULT_WINDOW`.
    """
    w = default_window()
    dem = load_embedded_dem(str(w["dem"]))
    origin = Origin(float(w["origin_lat_deg"]), float(w["origin_lon_deg"]), float(w["origin_h_m"]))  # type: ignore[arg-type]
    return Terrain.from_dem(
        dem,
        origin,
        x_range_m=tuple(w["x_range_m"]),  # type: ignore[arg-type]
        y_range_m=tuple(w["y_range_m"]),  # type: ignore[arg-type]
        resolution_m=resolution_m,
        margin_m=margin_m,
    )
