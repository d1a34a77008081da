"""Digital elevation models on a geographic (lat/lon) grid: SRTM ``.hgt`` and GeoTIFF readers.

A :class:`DEM` is a regular latitude/longitude grid of heights in metres above the vertical
datum of the source (the EGM96 geoid for SRTM). Samples are points (pixel-is-point): sample
``(i, j)`` lies at ``lat = lat_north_deg - i * spacing_deg[0]`` and
``lon = lon_west_deg + j * spacing_deg[1]``; row 0 is the north edge.

SRTM ``.hgt`` format (NASA/USGS SRTM v2.1 and v3): raw, headerless, big-endian int16, square
(1201 x 1201 for 3 arc-second "SRTM3", 3601 x 3601 for 1 arc-second "SRTM1"); the file name
``[NS]dd[EW]ddd.hgt`` gives the south-west corner; the outer rows/columns are shared with the
neighbouring tiles; voids are -32768.

Voids are filled on reading by harmonic (Laplace) interpolation from the surrounding valid
samples (the smoothest surface matching the void's rim); very large void regions (more than
:data:`LAPLACE_MAX_VOID_CELLS` cells, e.g. ocean in some SRTM1 tiles) fall back to the nearest
valid sample. The number of filled samples is reported in ``DEM.n_voids_filled`` and their
positions in ``DEM.filled_mask``.

The embedded crops shipped with the package (``envs/data/terrain/*.npz``, see its
``PROVENANCE.md``) are raw int16 SRTM3 crops with voids preserved; :func:`load_embedded_dem`
reads and fills them like a tile.
"""

from __future__ import annotations

import hashlib
import importlib.resources
import io
import math
import os
import re
import warnings
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.linalg

from envs.terrain.geodesy import meridian_radius_m, prime_vertical_radius_m

__all__ = [
    "TerrainError",
    "MissingDependencyError",
    "DEM",
    "HGT_VOID",
    "HEIGHT_MIN_M",
    "HEIGHT_MAX_M",
    "check_heights",
    "LAPLACE_MAX_VOID_CELLS",
    "fill_voids",
    "parse_hgt_name",
    "read_hgt",
    "read_hgt_raw",
    "mosaic_hgt",
    "read_geotiff",
    "hgt_info",
    "format_hgt_info",
    "embedded_terrain_names",
    "load_embedded_dem",
    "embedded_crop_info",
]

HGT_VOID: int = -32768
"""Void value of SRTM ``.hgt`` files."""

LAPLACE_MAX_VOID_CELLS: int = 250_000
"""Void regions larger than this many samples are filled with the nearest valid sample instead
of by Laplace interpolation (keeps filling SRTM1 ocean voids fast)."""

HEIGHT_MIN_M: float = -500.0
"""Lowest plausible height of a DEM sample, metres (the Dead Sea shore is at -430 m)."""

HEIGHT_MAX_M: float = 9000.0
"""Highest plausible height of a DEM sample, metres (Everest is at 8849 m)."""

_HGT_SIZES: dict[int, tuple[int, str, float]] = {
    2 * 1201 * 1201: (1201, "SRTM3", 3.0),
    2 * 3601 * 3601: (3601, "SRTM1", 1.0),
}
_HGT_NAME_RE = re.compile(r"^([NS])(\d{2})([EW])(\d{3})\.hgt$", re.IGNORECASE)
_EMBEDDED_PACKAGE = "envs.data.terrain"


class TerrainError(ValueError):
    """Bad elevation data or a bad request on it (the message names the file and the problem)."""


class MissingDependencyError(TerrainError, ImportError):
    """An optional package needed to read a format is not installed (the message says which and how)."""


def readonly_array(a: object, dtype: type | np.dtype, copy: bool | None = None) -> np.ndarray:
    """``a`` as a read-only array of ``dtype``.

    Already read-only arrays are used as they are (no copy). A writeable array passed in is
    copied first (so the caller cannot change the result behind our back) unless ``copy=False``
    (the caller hands the array over).
    """
    arr = np.asarray(a, dtype=dtype)
    if not arr.flags.writeable:
        return arr
    if copy or (copy is None and arr is a):
        arr = arr.copy()
    arr.flags.writeable = False
    return arr


# --------------------------------------------------------------------------------------------
# DEM
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class DEM:
    """A regular lat/lon elevation grid (rows north -> south, columns west -> east).

    Attributes:
        elevation_m: (n_rows, n_cols) float64, metres above the source's vertical datum
            (EGM96 geoid for SRTM), voids already filled. Read-only.
        lat_north_deg: latitude of row 0 (degrees).
        lon_west_deg: longitude of column 0 (degrees).
        spacing_deg: ``(lat_spacing, lon_spacing)`` in degrees, both > 0.
        n_voids_filled: number of samples that were voids and have been interpolated.
        sources: human-readable description of where the data came from (file names, crops).
        filled_mask: (n_rows, n_cols) bool, True where the sample was a filled void. Read-only.

    The arrays are stored read-only: a writeable array passed in is copied, a read-only one is
    used as it is (so crops share memory with their parent).
    """

    elevation_m: np.ndarray
    lat_north_deg: float
    lon_west_deg: float
    spacing_deg: tuple[float, float]
    n_voids_filled: int = 0
    sources: tuple[str, ...] = ()
    filled_mask: np.ndarray = field(default=None)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        elev = readonly_array(self.elevation_m, np.float64)
        if elev.ndim != 2 or elev.shape[0] < 2 or elev.shape[1] < 2:
            raise TerrainError(f"DEM elevation_m must be a 2-D array of at least 2 x 2, got shape {elev.shape}")
        if not np.all(np.isfinite(elev)):
            raise TerrainError("DEM elevation_m contains NaN or inf (fill voids first, see fill_voids)")
        dlat, dlon = (float(v) for v in self.spacing_deg)
        if not (dlat > 0 and dlon > 0 and math.isfinite(dlat) and math.isfinite(dlon)):
            raise TerrainError(f"DEM spacing_deg must be two positive numbers, got {self.spacing_deg}")
        north, west = float(self.lat_north_deg), float(self.lon_west_deg)
        south = north - (elev.shape[0] - 1) * dlat
        if not (-90.0 - 1e-9 <= south and north <= 90.0 + 1e-9):
            raise TerrainError(f"DEM latitudes {south}..{north} are outside [-90, 90]")
        if self.filled_mask is None:
            mask = readonly_array(np.zeros(elev.shape, dtype=bool), bool, copy=False)
        else:
            mask = readonly_array(self.filled_mask, bool)
            if mask.shape != elev.shape:
                raise TerrainError(f"DEM filled_mask shape {mask.shape} differs from elevation shape {elev.shape}")
        object.__setattr__(self, "elevation_m", elev)
        object.__setattr__(self, "filled_mask", mask)
        object.__setattr__(self, "lat_north_deg", north)
        object.__setattr__(self, "lon_west_deg", west)
        object.__setattr__(self, "spacing_deg", (dlat, dlon))
        object.__setattr__(self, "n_voids_filled", int(self.n_voids_filled))
        object.__setattr__(self, "sources", tuple(str(s) for s in self.sources))

    # ---- geometry ---------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, int]:
        """(n_rows, n_cols)."""
        return self.elevation_m.shape  # type: ignore[return-value]

    @property
    def lat_south_deg(self) -> float:
        """Latitude of the last (southern) row, degrees."""
        return self.lat_north_deg - (self.shape[0] - 1) * self.spacing_deg[0]

    @property
    def lon_east_deg(self) -> float:
        """Longitude of the last (eastern) column, degrees."""
        return self.lon_west_deg + (self.shape[1] - 1) * self.spacing_deg[1]

    @property
    def lats_deg(self) -> np.ndarray:
        """(n_rows,) latitude of each row, degrees, north -> south (descending)."""
        return self.lat_north_deg - np.arange(self.shape[0]) * self.spacing_deg[0]

    @property
    def lons_deg(self) -> np.ndarray:
        """(n_cols,) longitude of each column, degrees, west -> east (ascending)."""
        return self.lon_west_deg + np.arange(self.shape[1]) * self.spacing_deg[1]

    @property
    def bounds_deg(self) -> tuple[float, float, float, float]:
        """``(lat_min, lat_max, lon_min, lon_max)`` of the sample grid, degrees."""
        return (self.lat_south_deg, self.lat_north_deg, self.lon_west_deg, self.lon_east_deg)

    def describe(self) -> str:
        """One-line description (bounds, shape, voids, sources)."""
        s, n, w, e = self.bounds_deg
        return (
            f"DEM lat {s:.5f}..{n:.5f}, lon {w:.5f}..{e:.5f}, {self.shape[0]} x {self.shape[1]} samples, "
            f"{self.n_voids_filled} voids filled, sources: {', '.join(self.sources) or 'unknown'}"
        )

    def _fractional_index(self, lat_deg: np.ndarray, lon_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r = (self.lat_north_deg - lat_deg) / self.spacing_deg[0]
        c = (lon_deg - self.lon_west_deg) / self.spacing_deg[1]
        # Snap indices within 1e-9 of a sample line (rounding of lat/lon arithmetic) onto it, so
        # sampling at a sample point returns the sample exactly.
        r_round, c_round = np.rint(r), np.rint(c)
        r = np.where(np.abs(r - r_round) < 1e-9, r_round, r)
        c = np.where(np.abs(c - c_round) < 1e-9, c_round, c)
        return r, c

    # ---- operations -------------------------------------------------------------------------
    def crop(self, lat_min: float, lat_max: float, lon_min: float, lon_max: float) -> "DEM":
        """The smallest sub-grid whose samples cover the box ``[lat_min, lat_max] x [lon_min, lon_max]``.

        Raises:
            TerrainError: if the box is empty or not entirely inside the DEM.
        """
        if not (lat_min < lat_max and lon_min < lon_max):
            raise TerrainError(f"crop box lat {lat_min}..{lat_max}, lon {lon_min}..{lon_max} is empty")
        self._check_inside(lat_min, lat_max, lon_min, lon_max, what="crop box")
        eps = 1e-7
        r0, c0 = self._fractional_index(np.float64(lat_max), np.float64(lon_min))
        r1, c1 = self._fractional_index(np.float64(lat_min), np.float64(lon_max))
        n_rows, n_cols = self.shape
        i0 = int(np.clip(math.floor(r0 + eps), 0, n_rows - 2))
        i1 = int(np.clip(math.ceil(r1 - eps), i0 + 1, n_rows - 1))
        j0 = int(np.clip(math.floor(c0 + eps), 0, n_cols - 2))
        j1 = int(np.clip(math.ceil(c1 - eps), j0 + 1, n_cols - 1))
        mask = self.filled_mask[i0 : i1 + 1, j0 : j1 + 1]
        return DEM(
            elevation_m=self.elevation_m[i0 : i1 + 1, j0 : j1 + 1],
            lat_north_deg=self.lat_north_deg - i0 * self.spacing_deg[0],
            lon_west_deg=self.lon_west_deg + j0 * self.spacing_deg[1],
            spacing_deg=self.spacing_deg,
            n_voids_filled=int(mask.sum()),
            sources=self.sources,
            filled_mask=mask,
        )

    def _check_inside(self, lat_min: float, lat_max: float, lon_min: float, lon_max: float, what: str) -> None:
        tol_lat, tol_lon = 1e-9 + 1e-6 * self.spacing_deg[0], 1e-9 + 1e-6 * self.spacing_deg[1]
        s, n, w, e = self.bounds_deg
        if lat_min < s - tol_lat or lat_max > n + tol_lat or lon_min < w - tol_lon or lon_max > e + tol_lon:
            raise TerrainError(
                f"{what} lat {lat_min:.6f}..{lat_max:.6f}, lon {lon_min:.6f}..{lon_max:.6f} is outside the DEM "
                f"(lat {s:.6f}..{n:.6f}, lon {w:.6f}..{e:.6f}; {', '.join(self.sources) or 'unknown source'})"
            )

    def sample(self, lat_deg: np.ndarray | float, lon_deg: np.ndarray | float) -> np.ndarray:
        """Bilinear interpolation of the elevation (metres) at the given points.

        Args:
            lat_deg, lon_deg: broadcastable arrays of degrees.

        Returns:
            float64 array of the broadcast shape; exact at the sample points.

        Raises:
            TerrainError: if any point lies outside the DEM grid.
        """
        lat, lon = np.broadcast_arrays(np.asarray(lat_deg, np.float64), np.asarray(lon_deg, np.float64))
        if lat.size == 0:
            return np.zeros(lat.shape)
        if not (np.all(np.isfinite(lat)) and np.all(np.isfinite(lon))):
            raise TerrainError("DEM.sample: coordinates must be finite")
        self._check_inside(float(lat.min()), float(lat.max()), float(lon.min()), float(lon.max()), "sample points")
        return _bilinear_grid(self.elevation_m, *self._fractional_index(lat, lon))

    def valid_fraction(self) -> float:
        """Fraction of samples that were real data (not filled voids)."""
        return 1.0 - self.n_voids_filled / self.elevation_m.size


def _bilinear_grid(z: np.ndarray, r: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Bilinear interpolation in a 2-D array at fractional (row, col); indices clamped to the grid."""
    n_rows, n_cols = z.shape
    r = np.clip(r, 0.0, n_rows - 1.0)
    c = np.clip(c, 0.0, n_cols - 1.0)
    i = np.minimum(np.floor(r).astype(np.intp), n_rows - 2)
    j = np.minimum(np.floor(c).astype(np.intp), n_cols - 2)
    tr = r - i
    tc = c - j
    z00 = z[i, j]
    z01 = z[i, j + 1]
    z10 = z[i + 1, j]
    z11 = z[i + 1, j + 1]
    return (z00 * (1 - tc) + z01 * tc) * (1 - tr) + (z10 * (1 - tc) + z11 * tc) * tr


def check_heights(values: np.ndarray, *, what: str, void_value: float | None = HGT_VOID) -> None:
    """Refuse elevation data with samples outside [:data:`HEIGHT_MIN_M`, :data:`HEIGHT_MAX_M`]
    (voids, ``== void_value`` or non-finite, excepted).

    Args:
        values: raw samples of any numeric dtype and shape, metres.
        what: the data's name for the message (e.g. the file name).
        void_value: the void marker (None: only NaN/inf are voids).

    Raises:
        TerrainError: naming how many samples are implausible, their range, and, for 16-bit
            data that becomes plausible with the other byte order, that the byte order is wrong.
    """
    z = np.asarray(values)
    valid = np.isfinite(z) if z.dtype.kind == "f" else np.ones(z.shape, dtype=bool)
    if void_value is not None:
        valid &= z != void_value
    zv = z[valid]
    bad = (zv < HEIGHT_MIN_M) | (zv > HEIGHT_MAX_M)
    n_bad = int(bad.sum())
    if n_bad == 0:
        return
    hint = ""
    if z.dtype.kind in "iu" and z.dtype.itemsize == 2:
        swapped = z.byteswap()
        sv = swapped[swapped != void_value] if void_value is not None else swapped.ravel()
        if sv.size and HEIGHT_MIN_M <= sv.min() and sv.max() <= HEIGHT_MAX_M:
            hint = "; byte order? the samples are plausible heights read with the other byte order (SRTM .hgt is big-endian)"
    if not hint:
        hint = "; is this elevation data (byte order? scale? a void value other than the format's?)"
    raise TerrainError(
        f"{what}: {n_bad:,} of {zv.size:,} samples lie outside the plausible heights "
        f"{HEIGHT_MIN_M:g}..{HEIGHT_MAX_M:g} m (they span {float(zv[bad].min()):g}..{float(zv[bad].max()):g} m){hint}"
    )


# --------------------------------------------------------------------------------------------
# Void filling
# --------------------------------------------------------------------------------------------


def fill_voids(
    raw: np.ndarray, void_value: float | None = HGT_VOID, *, what: str = "DEM"
) -> tuple[np.ndarray, np.ndarray]:
    """Fill voids (``== void_value`` or non-finite) by interpolation from valid neighbours.

    Each connected void region is filled by harmonic (Laplace) interpolation: the values solve
    the discrete Laplace equation with the surrounding valid samples as boundary values (edges of
    the array are free). Regions larger than :data:`LAPLACE_MAX_VOID_CELLS` take the value of the
    nearest valid sample.

    Args:
        raw: (n_rows, n_cols) array of any numeric dtype.
        void_value: the void marker (None: only NaN/inf are voids).
        what: name of the data for error messages (e.g. the file name).

    Returns:
        ``(filled, void_mask)``: (n_rows, n_cols) float64 and bool.

    Raises:
        TerrainError: if every sample is a void.
    """
    z = np.asarray(raw).astype(np.float64)
    void = ~np.isfinite(z)
    if void_value is not None:
        void |= z == void_value
    n_void = int(void.sum())
    if n_void == 0:
        return z, void
    if n_void == z.size:
        raise TerrainError(f"{what}: every sample ({z.size}) is a void (-32768); there is no data to fill from")
    z[void] = 0.0
    labels, n_regions = scipy.ndimage.label(void)
    sizes = np.bincount(labels.ravel(), minlength=n_regions + 1)
    big = sizes > LAPLACE_MAX_VOID_CELLS
    big[0] = False
    if big.any():
        big_mask = big[labels]
        _, (ii, jj) = scipy.ndimage.distance_transform_edt(void, return_distances=True, return_indices=True)
        z[big_mask] = z[ii[big_mask], jj[big_mask]]
        lap_mask = void & ~big_mask
    else:
        lap_mask = void
    if lap_mask.any():
        _laplace_fill(z, lap_mask)
    return z, void


def _laplace_fill(z: np.ndarray, unknown: np.ndarray) -> None:
    """In place: replace z[unknown] by the discrete harmonic interpolant of the known values."""
    n_rows, n_cols = z.shape
    idx = -np.ones(z.shape, dtype=np.int64)
    ui, uj = np.nonzero(unknown)
    n = ui.size
    idx[ui, uj] = np.arange(n)
    rows: list[np.ndarray] = []
    cols: list[np.ndarray] = []
    diag = np.zeros(n)
    rhs = np.zeros(n)
    for di, dj in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        ni, nj = ui + di, uj + dj
        inside = (ni >= 0) & (ni < n_rows) & (nj >= 0) & (nj < n_cols)
        k = np.nonzero(inside)[0]
        diag[k] += 1.0
        nbr = idx[ni[k], nj[k]]
        is_unknown = nbr >= 0
        rows.append(k[is_unknown])
        cols.append(nbr[is_unknown])
        known = k[~is_unknown]
        np.add.at(rhs, known, z[ni[known], nj[known]])
    r = np.concatenate(rows)
    c = np.concatenate(cols)
    a = scipy.sparse.csc_matrix(
        (np.concatenate([diag, -np.ones(r.size)]), (np.concatenate([np.arange(n), r]), np.concatenate([np.arange(n), c]))),
        shape=(n, n),
    )
    z[ui, uj] = scipy.sparse.linalg.spsolve(a, rhs)


# --------------------------------------------------------------------------------------------
# SRTM .hgt
# --------------------------------------------------------------------------------------------


def parse_hgt_name(path: str | os.PathLike[str]) -> tuple[int, int]:
    """South-west corner ``(lat_deg, lon_deg)`` from an SRTM file name like ``N55W003.hgt``.

    Case-insensitive; a ``.zip`` suffix (``N55W003.hgt.zip``) is allowed.

    Raises:
        TerrainError: if the name does not follow ``[NS]dd[EW]ddd.hgt`` or is out of range.
    """
    name = Path(path).name
    base = name[:-4] if name.lower().endswith(".zip") else name
    m = _HGT_NAME_RE.match(base)
    if m is None:
        raise TerrainError(
            f"{path}: bad SRTM file name {name!r}; expected [NS]dd[EW]ddd.hgt (south-west corner), e.g. N55W003.hgt"
        )
    lat = int(m.group(2)) * (1 if m.group(1).upper() == "N" else -1)
    lon = int(m.group(4)) * (1 if m.group(3).upper() == "E" else -1)
    if not (-90 <= lat <= 89 and -180 <= lon <= 179):
        raise TerrainError(f"{path}: SRTM file name {name!r} gives an impossible corner lat {lat}, lon {lon}")
    return lat, lon


def _read_hgt_bytes(path: Path) -> tuple[bytes, str]:
    """The raw bytes of a .hgt file (or the single .hgt inside a .hgt.zip) and its display name."""
    if not path.exists():
        raise TerrainError(f"{path}: no such file")
    if not path.is_file():
        raise TerrainError(f"{path}: not a file")
    if path.name.lower().endswith(".zip"):
        try:
            with zipfile.ZipFile(path) as zf:
                members = [n for n in zf.namelist() if n.lower().endswith(".hgt")]
                if len(members) != 1:
                    raise TerrainError(f"{path}: expected exactly one .hgt file inside the zip, found {members}")
                return zf.read(members[0]), f"{path}!{members[0]}"
        except zipfile.BadZipFile as exc:
            raise TerrainError(f"{path}: not a valid zip file ({exc})") from exc
        except OSError as exc:
            raise TerrainError(f"{path}: cannot read ({exc.strerror or exc})") from None
    try:
        return path.read_bytes(), str(path)
    except OSError as exc:
        raise TerrainError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _check_hgt_size(size: int, what: str) -> tuple[int, str, float]:
    if size in _HGT_SIZES:
        return _HGT_SIZES[size]
    s3, s1 = 2 * 1201 * 1201, 2 * 3601 * 3601
    expected = f"expected {s3:,} bytes (SRTM3, 1201 x 1201 int16) or {s1:,} bytes (SRTM1, 3601 x 3601 int16)"
    if size == 0:
        problem = "file is empty"
    elif size < s3:
        problem = f"file is truncated or not an SRTM tile: {size:,} bytes, fewer than an SRTM3 tile"
    elif size < s1:
        problem = f"wrong file size {size:,} bytes (a truncated SRTM1 tile or an oversized SRTM3 tile?)"
    else:
        problem = f"wrong file size {size:,} bytes, more than an SRTM1 tile"
    raise TerrainError(f"{what}: {problem}; {expected}")


def read_hgt_raw(path: str | os.PathLike[str]) -> tuple[np.ndarray, int, int, float]:
    """Read an SRTM ``.hgt`` (or ``.hgt.zip``) without filling voids.

    Returns:
        ``(raw, lat_sw_deg, lon_sw_deg, arcsec)``: raw is (n, n) int16 (row 0 north, voids
        -32768), the south-west corner from the file name, and the spacing in arc-seconds.

    Raises:
        TerrainError: on a bad file name, a missing file, or a wrong/truncated file size.
    """
    raw, lat, lon, arcsec, _ = _read_hgt_checked(Path(path))
    return raw, lat, lon, arcsec


def _read_hgt_checked(p: Path) -> tuple[np.ndarray, int, int, float, bytes]:
    lat, lon = parse_hgt_name(p)
    data, what = _read_hgt_bytes(p)
    n, _, arcsec = _check_hgt_size(len(data), what)
    raw = np.frombuffer(data, dtype=">i2").reshape(n, n).astype(np.int16)
    check_heights(raw, what=what)
    return raw, lat, lon, arcsec, data


def read_hgt(path: str | os.PathLike[str]) -> DEM:
    """Read an SRTM1 (3601 x 3601) or SRTM3 (1201 x 1201) ``.hgt`` tile, voids filled.

    Args:
        path: ``[NS]dd[EW]ddd.hgt`` (case-insensitive), or the same with ``.zip`` appended.

    Returns:
        A :class:`DEM` covering the 1 x 1 degree tile (edges included).

    Raises:
        TerrainError: bad name, missing file, wrong/truncated size, or all samples void.
    """
    raw, lat, lon, arcsec = read_hgt_raw(path)
    filled, void = fill_voids(raw, HGT_VOID, what=str(path))
    spacing = arcsec / 3600.0
    return DEM(
        elevation_m=readonly_array(filled, np.float64, copy=False),
        lat_north_deg=lat + 1.0,
        lon_west_deg=float(lon),
        spacing_deg=(spacing, spacing),
        n_voids_filled=int(void.sum()),
        sources=(Path(path).name,),
        filled_mask=readonly_array(void, bool, copy=False),
    )


def mosaic_hgt(paths: Iterable[str | os.PathLike[str]]) -> DEM:
    """Read adjacent ``.hgt`` tiles and join them into one DEM (voids filled after joining).

    The tiles must have the same resolution and form a full rectangle of 1-degree cells. Tiles
    share their edge rows/columns; on a shared edge a void in one tile takes the neighbour's
    value, and where both are valid but differ the mean is used (with a warning). Tiles across
    the antimeridian are not supported.

    Raises:
        TerrainError: no paths, duplicate tiles, mixed resolutions, or a gap in the rectangle.
    """
    path_list = [Path(p) for p in paths]
    if not path_list:
        raise TerrainError("mosaic_hgt: no tiles given")
    tiles: dict[tuple[int, int], tuple[np.ndarray, Path]] = {}
    arcsec_seen: set[float] = set()
    for p in path_list:
        raw, lat, lon, arcsec = read_hgt_raw(p)
        if (lat, lon) in tiles:
            raise TerrainError(f"mosaic_hgt: {p} and {tiles[(lat, lon)][1]} are the same tile (lat {lat}, lon {lon})")
        tiles[(lat, lon)] = (raw, p)
        arcsec_seen.add(arcsec)
    if len(arcsec_seen) != 1:
        raise TerrainError(f"mosaic_hgt: tiles mix resolutions {sorted(arcsec_seen)} arc-seconds: {[str(p) for p in path_list]}")
    arcsec = arcsec_seen.pop()
    n = next(iter(tiles.values()))[0].shape[0]
    lats = sorted({k[0] for k in tiles})
    lons = sorted({k[1] for k in tiles})
    lat_cells = list(range(lats[0], lats[-1] + 1))
    lon_cells = list(range(lons[0], lons[-1] + 1))
    missing = [(la, lo) for la in lat_cells for lo in lon_cells if (la, lo) not in tiles]
    if missing:
        names = [f"{'N' if la >= 0 else 'S'}{abs(la):02d}{'E' if lo >= 0 else 'W'}{abs(lo):03d}.hgt" for la, lo in missing]
        raise TerrainError(f"mosaic_hgt: the tiles do not form a full rectangle; missing {names}")
    step = n - 1
    out = np.full((step * len(lat_cells) + 1, step * len(lon_cells) + 1), np.nan)
    n_mismatch = 0
    max_mismatch = 0.0
    for (la, lo), (raw, _) in tiles.items():
        r0 = (lat_cells[-1] - la) * step
        c0 = (lo - lon_cells[0]) * step
        block = raw.astype(np.float64)
        block[raw == HGT_VOID] = np.nan
        cur = out[r0 : r0 + n, c0 : c0 + n]
        both = np.isfinite(cur) & np.isfinite(block)
        diff = np.abs(cur[both] - block[both])
        n_mismatch += int((diff > 0).sum())
        max_mismatch = max(max_mismatch, float(diff.max(initial=0.0)))
        merged = np.where(np.isfinite(cur), np.where(np.isfinite(block), 0.5 * (cur + block), cur), block)
        out[r0 : r0 + n, c0 : c0 + n] = merged
    if n_mismatch:
        warnings.warn(
            f"mosaic_hgt: {n_mismatch} shared edge samples differ between tiles (max {max_mismatch:g} m); using the mean",
            stacklevel=2,
        )
    filled, void = fill_voids(out, None, what="mosaic of " + ", ".join(str(p) for p in path_list))
    spacing = arcsec / 3600.0
    return DEM(
        elevation_m=readonly_array(filled, np.float64, copy=False),
        lat_north_deg=lat_cells[-1] + 1.0,
        lon_west_deg=float(lon_cells[0]),
        spacing_deg=(spacing, spacing),
        n_voids_filled=int(void.sum()),
        sources=tuple(tiles[k][1].name for k in sorted(tiles)),
        filled_mask=readonly_array(void, bool, copy=False),
    )


def hgt_info(path: str | os.PathLike[str]) -> dict[str, object]:
    """Summary of an SRTM ``.hgt`` file for ``skyrelay terrain info FILE`` (voids not filled).

    Returns:
        dict with ``file``, ``size_bytes``, ``sha256``, ``format`` ("SRTM1"/"SRTM3"), ``shape``,
        ``lat_min_deg``, ``lat_max_deg``, ``lon_min_deg``, ``lon_max_deg``, ``resolution_arcsec``,
        ``resolution_ns_m``, ``resolution_ew_m`` (approximate, at the centre latitude),
        ``n_samples``, ``n_voids``, ``void_fraction``, ``min_m``, ``max_m``, ``mean_m`` (of valid
        samples; None when all are voids), ``vertical_datum``.

    Raises:
        TerrainError: bad name, missing file, or wrong/truncated size.
    """
    p = Path(path)
    raw, lat, lon, arcsec, data = _read_hgt_checked(p)
    void = raw == HGT_VOID
    valid = raw[~void].astype(np.float64)
    lat_c = lat + 0.5
    spacing_rad = math.radians(arcsec / 3600.0)
    return {
        "file": str(p),
        "size_bytes": p.stat().st_size,
        "sha256": hashlib.sha256(data).hexdigest(),
        "format": "SRTM1" if raw.shape[0] == 3601 else "SRTM3",
        "shape": tuple(int(v) for v in raw.shape),
        "lat_min_deg": float(lat),
        "lat_max_deg": float(lat + 1),
        "lon_min_deg": float(lon),
        "lon_max_deg": float(lon + 1),
        "resolution_arcsec": float(arcsec),
        "resolution_ns_m": float(spacing_rad * meridian_radius_m(lat_c)),
        "resolution_ew_m": float(spacing_rad * prime_vertical_radius_m(lat_c) * math.cos(math.radians(lat_c))),
        "n_samples": int(raw.size),
        "n_voids": int(void.sum()),
        "void_fraction": float(void.mean()),
        "min_m": float(valid.min()) if valid.size else None,
        "max_m": float(valid.max()) if valid.size else None,
        "mean_m": float(valid.mean()) if valid.size else None,
        "vertical_datum": "EGM96 geoid (SRTM)",
    }


def format_hgt_info(info: dict[str, object]) -> str:
    """Human-readable multi-line rendering of :func:`hgt_info`'s dict."""
    def num(v: object, fmt: str) -> str:
        return "n/a" if v is None else format(v, fmt)

    return "\n".join(
        [
            f"file:        {info['file']} ({info['size_bytes']:,} bytes, sha256 {info['sha256']})",
            f"format:      {info['format']}, {info['shape'][0]} x {info['shape'][1]} samples, big-endian int16",  # type: ignore[index]
            f"bounds:      lat {info['lat_min_deg']:g}..{info['lat_max_deg']:g}, lon {info['lon_min_deg']:g}..{info['lon_max_deg']:g} (degrees)",
            f"resolution:  {info['resolution_arcsec']:g} arc-seconds, about {info['resolution_ns_m']:.1f} m N-S x "
            f"{info['resolution_ew_m']:.1f} m E-W",
            f"voids:       {info['n_voids']:,} of {info['n_samples']:,} samples ({100 * info['void_fraction']:.3f} %)",  # type: ignore[operator]
            f"elevation:   min {num(info['min_m'], '.0f')} m, max {num(info['max_m'], '.0f')} m, "
            f"mean {num(info['mean_m'], '.1f')} m ({info['vertical_datum']})",
        ]
    )


# --------------------------------------------------------------------------------------------
# GeoTIFF (optional)
# --------------------------------------------------------------------------------------------


def read_geotiff(path: str | os.PathLike[str], band: int = 1) -> DEM:
    """Read a GeoTIFF DEM in geographic coordinates (lat/lon, WGS84 assumed), voids filled.

    Needs the optional dependency rasterio (``pip install skyrelay[geotiff]``). Pixel values are
    taken at the pixel centres; the raster's nodata value (and NaN) marks voids.

    Raises:
        TerrainError: missing or unreadable file, non-geographic CRS, rotated raster, implausible
            heights, or all voids; :class:`MissingDependencyError` (also an ``ImportError``) if
            rasterio is not installed.
    """
    p = Path(path)
    if not p.exists():
        raise TerrainError(f"{p}: no such file")
    if not p.is_file():
        raise TerrainError(f"{p}: not a file")
    if not os.access(p, os.R_OK):
        raise TerrainError(f"{p}: cannot read (permission denied)")
    try:
        import rasterio  # type: ignore[import-not-found]
    except ImportError:
        raise MissingDependencyError(
            f"{p}: reading GeoTIFF DEMs needs the optional dependency 'rasterio': "
            "install it with `pip install skyrelay[geotiff]` (or `pip install rasterio`)"
        ) from None
    try:
        with rasterio.open(p) as ds:
            if ds.crs is None or not ds.crs.is_geographic:
                raise TerrainError(f"{p}: GeoTIFF must be in geographic lat/lon coordinates (EPSG:4326), got CRS {ds.crs}")
            t = ds.transform
            if t.b != 0 or t.d != 0:
                raise TerrainError(f"{p}: rotated/sheared GeoTIFF rasters are not supported (transform {tuple(t)[:6]})")
            if not 1 <= band <= ds.count:
                raise TerrainError(f"{p}: band {band} does not exist (the file has {ds.count})")
            data = ds.read(band).astype(np.float64)
            nodata = ds.nodata
    except rasterio.errors.RasterioIOError as exc:
        raise TerrainError(f"{p}: cannot read as GeoTIFF ({exc})") from exc
    void_value = None if nodata is None or not math.isfinite(nodata) else float(nodata)
    check_heights(data, what=str(p), void_value=void_value)
    filled, void = fill_voids(data, void_value, what=str(p))
    dlon, dlat = float(t.a), float(-t.e)
    lat_top = float(t.f) + 0.5 * float(t.e)
    lon_left = float(t.c) + 0.5 * float(t.a)
    if dlat < 0:  # rows south -> north: flip to north -> south
        filled, void = filled[::-1], void[::-1]
        lat_top = lat_top + (data.shape[0] - 1) * float(t.e)
        dlat = -dlat
    if dlon <= 0:
        raise TerrainError(f"{p}: GeoTIFF columns must run west to east (pixel width {dlon})")
    return DEM(
        elevation_m=filled,
        lat_north_deg=lat_top,
        lon_west_deg=lon_left,
        spacing_deg=(dlat, dlon),
        n_voids_filled=int(void.sum()),
        sources=(p.name,),
        filled_mask=void,
    )


# --------------------------------------------------------------------------------------------
# Embedded crops (package data)
# --------------------------------------------------------------------------------------------


def embedded_terrain_names() -> list[str]:
    """Names of the terrain crops shipped with the package, e.g. ``['N42E001_pyrenees', ...]``."""
    root = importlib.resources.files(_EMBEDDED_PACKAGE)
    return sorted(entry.name[:-4] for entry in root.iterdir() if entry.name.endswith(".npz"))


def _load_embedded_npz(name: str) -> dict[str, np.ndarray]:
    names = embedded_terrain_names()
    if name not in names:
        raise TerrainError(f"unknown embedded terrain {name!r}; available: {names}")
    blob = importlib.resources.files(_EMBEDDED_PACKAGE).joinpath(name + ".npz").read_bytes()
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def embedded_crop_info(name: str) -> dict[str, object]:
    """Provenance of an embedded crop: source tile, its sha256, row/col range, bounds, shape."""
    d = _load_embedded_npz(name)
    raw = d["elevation_raw"]
    north, west = float(d["lat_north_deg"]), float(d["lon_west_deg"])
    dlat, dlon = (float(v) for v in d["spacing_deg"])
    return {
        "name": name,
        "source_tile": str(d["source_tile"]),
        "source_sha256": str(d["source_sha256"]),
        "rows": tuple(int(v) for v in d["rows"]),
        "cols": tuple(int(v) for v in d["cols"]),
        "shape": tuple(int(v) for v in raw.shape),
        "lat_min_deg": north - (raw.shape[0] - 1) * dlat,
        "lat_max_deg": north,
        "lon_min_deg": west,
        "lon_max_deg": west + (raw.shape[1] - 1) * dlon,
        "n_voids": int((raw == HGT_VOID).sum()),
        "citation": "SRTM 3 arc-second v2.1, courtesy of NASA/NGA/USGS",
    }


def load_embedded_dem(name: str) -> DEM:
    """Load one of the package's embedded SRTM3 crops (voids filled), see :func:`embedded_terrain_names`.

    Raises:
        TerrainError: if the name is unknown.
    """
    d = _load_embedded_npz(name)
    raw = d["elevation_raw"]
    check_heights(raw, what=f"embedded terrain {name}")
    filled, void = fill_voids(raw, HGT_VOID, what=f"embedded terrain {name}")
    rows = tuple(int(v) for v in d["rows"])
    cols = tuple(int(v) for v in d["cols"])
    return DEM(
        elevation_m=filled,
        lat_north_deg=float(d["lat_north_deg"]),
        lon_west_deg=float(d["lon_west_deg"]),
        spacing_deg=tuple(float(v) for v in d["spacing_deg"]),  # type: ignore[arg-type]
        n_voids_filled=int(void.sum()),
        sources=(f"embedded:{name} ({d['source_tile']} rows {rows[0]}..{rows[1]}, cols {cols[0]}..{cols[1]}; "
                 "SRTM 3 arc-second v2.1, courtesy of NASA/NGA/USGS)",),
        filled_mask=void,
    )
