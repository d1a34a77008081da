"""Tests of envs.terrain.dem and envs.terrain.grid: SRTM readers, void filling, mosaics, embedded crops, the
local terrain grid, profiles, and the default window."""

from __future__ import annotations

import importlib.util
import sys
import warnings
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs.data.terrain import DEFAULT_WINDOW
from envs.terrain.build_crops import CROPS, window_metrics
from envs.terrain.dem import HGT_VOID, LAPLACE_MAX_VOID_CELLS
from envs.terrain.geodesy import Origin, enu_to_geodetic
from envs.terrain.grid import Terrain, load_default_terrain
from envs.terrain.dem import DEM, TerrainError, embedded_crop_info, embedded_terrain_names, fill_voids, format_hgt_info, hgt_info, load_embedded_dem, mosaic_hgt, parse_hgt_name, read_geotiff, read_hgt

SHARED_TILES = Path(__file__).resolve().parents[2] / "shared" / "data" / "terrain"
HAS_RASTERIO = importlib.util.find_spec("rasterio") is not None


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def smooth_field(lat: np.ndarray, lon: np.ndarray) -> np.ndarray:
    """A smooth global test surface in metres (continuous across tile edges)."""
    return 500 + 300 * np.sin(3 * lat) * np.cos(2 * lon) + 40 * lat - 15 * lon


def tile_samples(lat_sw: int, lon_sw: int, n: int) -> np.ndarray:
    if n > 1201:  # SRTM1: a cheap separable pattern keeps the test fast
        i = np.arange(n, dtype=np.int16)[:, None]
        j = np.arange(n, dtype=np.int16)[None, :]
        return (i % 997 + 2 * (j % 1013)).astype(np.int16)
    i = np.arange(n)[:, None]
    j = np.arange(n)[None, :]
    lat = lat_sw + 1 - i / (n - 1)
    lon = lon_sw + j / (n - 1)
    return np.rint(smooth_field(lat, lon)).astype(np.int16)


def write_hgt(path: Path, raw: np.ndarray) -> Path:
    path.write_bytes(np.ascontiguousarray(raw, dtype=">i2").tobytes())
    return path


# --------------------------------------------------------------------------------------------
# .hgt reading
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("n, arcsec", [(1201, 3.0), (3601, 1.0)], ids=["SRTM3", "SRTM1"])
def test_read_hgt_full_size_tiles(tmp_path: Path, n: int, arcsec: float) -> None:
    raw = tile_samples(55, -3, n)
    dem = read_hgt(write_hgt(tmp_path / "N55W003.hgt", raw))
    assert dem.shape == (n, n)
    assert dem.spacing_deg == (arcsec / 3600, arcsec / 3600)
    assert dem.bounds_deg == pytest.approx((55.0, 56.0, -3.0, -2.0), abs=1e-12)
    assert dem.n_voids_filled == 0 and not dem.filled_mask.any()
    assert dem.sources == ("N55W003.hgt",)
    step = 1 if n == 1201 else 7  # a sparse check keeps the 13-million-sample SRTM1 case fast
    np.testing.assert_array_equal(dem.elevation_m[::step, ::step], raw[::step, ::step])
    assert not dem.elevation_m.flags.writeable
    # Row 0 is north, pixel-is-point: sample (i, j) at lat = 56 - i/(n-1), lon = -3 + j/(n-1).
    i, j = 17, n - 5
    assert float(dem.sample(56 - i / (n - 1), -3 + j / (n - 1))) == raw[i, j]
    assert dem.lats_deg[0] == 56.0 and dem.lons_deg[-1] == pytest.approx(-2.0)


def test_hgt_names(tmp_path: Path) -> None:
    assert parse_hgt_name("N55W003.hgt") == (55, -3)
    assert parse_hgt_name("/x/s33e151.HGT") == (-33, 151)
    assert parse_hgt_name("N42E001.hgt.zip") == (42, 1)
    for bad in ["N55W03.hgt", "X55W003.hgt", "N55W003.tif", "N95W003.hgt", "N55W181.hgt", "tile.hgt"]:
        with pytest.raises(TerrainError, match="name"):
            parse_hgt_name(bad)
    path = write_hgt(tmp_path / "dem_55.hgt", tile_samples(55, -3, 1201))
    with pytest.raises(TerrainError, match="dem_55.hgt"):
        read_hgt(path)
    with pytest.raises(TerrainError, match="no such file"):
        read_hgt(tmp_path / "N10E010.hgt")


def test_lowercase_and_southwest_names(tmp_path: Path) -> None:
    dem = read_hgt(write_hgt(tmp_path / "s34w071.hgt", tile_samples(-34, -71, 1201)))
    assert dem.bounds_deg == pytest.approx((-34.0, -33.0, -71.0, -70.0))


@pytest.mark.parametrize(
    "n_bytes, message",
    [(0, "empty"), (2 * 1201 * 1201 - 2, "truncated"), (2 * 1201 * 600, "truncated"),
     (2 * 3601 * 3601 - 7202, "wrong file size"), (2 * 1201 * 1201 + 1, "wrong file size")],
)
def test_wrong_sizes(tmp_path: Path, n_bytes: int, message: str) -> None:
    path = tmp_path / "N10E010.hgt"
    path.write_bytes(b"\x00" * n_bytes)
    with pytest.raises(TerrainError, match=message) as info:
        read_hgt(path)
    assert "N10E010.hgt" in str(info.value) and "2,884,802" in str(info.value)
    with pytest.raises(TerrainError):
        hgt_info(path)


def test_hgt_zip(tmp_path: Path) -> None:
    raw = tile_samples(43, 7, 1201)
    zpath = tmp_path / "N43E007.hgt.zip"
    with zipfile.ZipFile(zpath, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("N43E007.hgt", raw.astype(">i2").tobytes())
    dem = read_hgt(zpath)
    np.testing.assert_array_equal(dem.elevation_m, raw)
    bad = tmp_path / "N43E008.hgt.zip"
    bad.write_bytes(b"not a zip")
    with pytest.raises(TerrainError, match="zip"):
        read_hgt(bad)


def test_voids_filled_and_counted(tmp_path: Path) -> None:
    # A linear surface: harmonic interpolation reproduces it exactly inside interior voids.
    i, j = np.mgrid[0:1201, 0:1201]
    raw = (100 + 2 * i + 1 * j).astype(np.int16)
    raw[100:110, 200:230] = HGT_VOID  # 300
    raw[700, 700] = HGT_VOID  # 1
    raw[500:503, 10:12] = HGT_VOID  # 6
    dem = read_hgt(write_hgt(tmp_path / "N42E001.hgt", raw))
    assert dem.n_voids_filled == 307 == int(dem.filled_mask.sum())
    assert dem.filled_mask[105, 210] and not dem.filled_mask[99, 210]
    expected = (100 + 2 * i + 1 * j).astype(float)
    np.testing.assert_allclose(dem.elevation_m, expected, atol=1e-6)
    info = hgt_info(tmp_path / "N42E001.hgt")
    assert info["n_voids"] == 307 and info["n_samples"] == 1201 * 1201


def test_void_at_tile_edge_and_bounded_by_neighbours() -> None:
    rng = np.random.default_rng(3)
    raw = rng.integers(200, 300, size=(50, 60)).astype(np.int16)
    raw[0:5, 0:7] = HGT_VOID  # touches two edges
    raw[20:30, 30:33] = HGT_VOID
    filled, mask = fill_voids(raw)
    assert mask.sum() == 35 + 30
    # Harmonic interpolation obeys the maximum principle.
    assert filled[mask].min() >= 200 and filled[mask].max() <= 299
    np.testing.assert_array_equal(filled[~mask], raw[~mask])


def test_large_void_region_uses_nearest(monkeypatch: pytest.MonkeyPatch) -> None:
    import envs.terrain.dem as dem_mod

    monkeypatch.setattr(dem_mod, "LAPLACE_MAX_VOID_CELLS", 10)
    raw = np.full((20, 20), 50, dtype=np.int16)
    raw[:, 10:] = 80
    raw[5:15, 5:15] = HGT_VOID  # 100 cells > 10: nearest valid value
    raw[0, 0] = HGT_VOID  # small region: Laplace
    filled, mask = dem_mod.fill_voids(raw)
    assert set(np.unique(filled[5:15, 5:15])) <= {50.0, 80.0}
    assert filled[0, 0] == 50.0
    assert LAPLACE_MAX_VOID_CELLS > 10  # the module constant itself is untouched


def test_all_void_tile_errors(tmp_path: Path) -> None:
    path = write_hgt(tmp_path / "N42E001.hgt", np.full((1201, 1201), HGT_VOID, dtype=np.int16))
    with pytest.raises(TerrainError, match=r"N42E001\.hgt.*void"):
        read_hgt(path)
    info = hgt_info(path)
    assert info["n_voids"] == 1201 * 1201 and info["min_m"] is None
    assert "n/a" in format_hgt_info(info)


def test_hgt_info_fields(tmp_path: Path) -> None:
    raw = tile_samples(55, -3, 1201)
    raw[3, 4] = HGT_VOID
    path = write_hgt(tmp_path / "N55W003.hgt", raw)
    info = hgt_info(path)
    valid = raw[raw != HGT_VOID].astype(float)
    assert info["format"] == "SRTM3" and info["shape"] == (1201, 1201)
    assert (info["lat_min_deg"], info["lat_max_deg"], info["lon_min_deg"], info["lon_max_deg"]) == (55, 56, -3, -2)
    assert info["resolution_arcsec"] == 3.0
    assert info["resolution_ns_m"] == pytest.approx(92.8, abs=0.5)
    assert info["resolution_ew_m"] == pytest.approx(52.4, abs=0.5)
    assert info["n_voids"] == 1 and info["size_bytes"] == 2 * 1201 * 1201
    assert info["min_m"] == valid.min() and info["max_m"] == valid.max()
    assert info["mean_m"] == pytest.approx(valid.mean())
    text = format_hgt_info(info)
    assert "SRTM3" in text and "1 of 1,442,401" in text


# --------------------------------------------------------------------------------------------
# mosaic
# --------------------------------------------------------------------------------------------


def test_mosaic_across_tile_edges(tmp_path: Path) -> None:
    paths = []
    for lat, lon, name in [(55, -3, "N55W003.hgt"), (55, -2, "N55W002.hgt"), (54, -3, "N54W003.hgt"), (54, -2, "N54W002.hgt")]:
        raw = tile_samples(lat, lon, 1201)
        if name == "N55W002.hgt":
            raw[600, 0] = HGT_VOID  # on the shared edge with N55W003: taken from the neighbour
        paths.append(write_hgt(tmp_path / name, raw))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        dem = mosaic_hgt(paths)
    assert dem.shape == (2401, 2401)
    assert dem.bounds_deg == pytest.approx((54.0, 56.0, -3.0, -1.0))
    assert dem.n_voids_filled == 0  # the edge void had a valid twin
    i = np.arange(2401)[:, None]
    j = np.arange(2401)[None, :]
    expected = np.rint(smooth_field(56 - i / 1200, -3 + j / 1200))
    np.testing.assert_array_equal(dem.elevation_m, expected)
    # Shared edge samples agree with each tile read alone.
    west, east = read_hgt(paths[0]), read_hgt(paths[1])
    np.testing.assert_array_equal(dem.elevation_m[:1201, 1200], west.elevation_m[:, -1])
    np.testing.assert_array_equal(np.delete(east.elevation_m[:, 0], 600), np.delete(dem.elevation_m[:1201, 1200], 600))
    lat, lon = 55.0 + 1 / 2400, -2.0 - 1 / 2400  # bilinear across the corner of four tiles
    assert float(dem.sample(lat, lon)) == pytest.approx(float(np.mean(expected[1199:1201, 1199:1201])))


def test_mosaic_errors_and_mismatch_warning(tmp_path: Path) -> None:
    a = write_hgt(tmp_path / "N55W003.hgt", tile_samples(55, -3, 1201))
    with pytest.raises(TerrainError, match="no tiles"):
        mosaic_hgt([])
    d = tmp_path / "sub"
    d.mkdir()
    c = write_hgt(d / "N54W002.hgt", tile_samples(54, -2, 1201))
    with pytest.raises(TerrainError, match="missing"):
        mosaic_hgt([a, c])
    with pytest.raises(TerrainError, match="same tile"):
        mosaic_hgt([a, write_hgt(d / "n55w003.hgt", tile_samples(55, -3, 1201))])
    with pytest.raises(TerrainError, match="resolution"):
        mosaic_hgt([a, write_hgt(tmp_path / "N55W002.hgt", tile_samples(55, -2, 3601))])
    raw = tile_samples(55, -2, 1201)
    raw[:, 0] += 3
    b = write_hgt(tmp_path / "N55W002.hgt", raw)
    with pytest.warns(UserWarning, match="differ"):
        dem = mosaic_hgt([a, b])
    assert dem.shape == (1201, 2401)


# --------------------------------------------------------------------------------------------
# GeoTIFF
# --------------------------------------------------------------------------------------------


def test_geotiff_without_rasterio_names_the_extra(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setitem(sys.modules, "rasterio", None)
    (tmp_path / "x.tif").write_bytes(b"II*\x00")
    with pytest.raises(ImportError, match=r"x\.tif: .*skyrelay\[geotiff\]"):
        read_geotiff(tmp_path / "x.tif")
    with pytest.raises(TerrainError, match=r"missing\.tif: no such file"):
        read_geotiff(tmp_path / "missing.tif")


@pytest.mark.skipif(not HAS_RASTERIO, reason="rasterio not installed (optional 'geotiff' extra)")
def test_geotiff_round_trip(tmp_path: Path) -> None:
    import rasterio
    from rasterio.transform import from_origin

    raw = tile_samples(55, -3, 1201)[:100, :120].astype(np.float32)
    raw[10, 10] = -9999
    step = 1 / 1200
    path = tmp_path / "dem.tif"
    # Pixel-is-area transform whose pixel centres are the SRTM sample points.
    transform = from_origin(-3 - step / 2, 56 + step / 2, step, step)
    with rasterio.open(path, "w", driver="GTiff", height=100, width=120, count=1, dtype="float32",
                       crs="EPSG:4326", transform=transform, nodata=-9999) as ds:
        ds.write(raw, 1)
    dem = read_geotiff(path)
    assert dem.shape == (100, 120) and dem.n_voids_filled == 1
    assert dem.lat_north_deg == pytest.approx(56.0) and dem.lon_west_deg == pytest.approx(-3.0)
    assert dem.spacing_deg == pytest.approx((step, step))
    ok = raw != -9999
    np.testing.assert_allclose(dem.elevation_m[ok], raw[ok])
    # The same data stored south-up (positive pixel height) reads identically.
    from affine import Affine

    south_up = Affine(step, 0.0, -3 - step / 2, 0.0, step, 56 + step / 2 - 100 * step)
    with rasterio.open(tmp_path / "flip.tif", "w", driver="GTiff", height=100, width=120, count=1, dtype="float32",
                       crs="EPSG:4326", transform=south_up, nodata=-9999) as ds:
        ds.write(raw[::-1], 1)
    flipped = read_geotiff(tmp_path / "flip.tif")
    assert flipped.lat_north_deg == pytest.approx(56.0)
    np.testing.assert_allclose(flipped.elevation_m, dem.elevation_m)
    with rasterio.open(tmp_path / "utm.tif", "w", driver="GTiff", height=10, width=10, count=1, dtype="float32",
                       crs="EPSG:32630", transform=from_origin(500000, 6200000, 30, 30)) as ds:
        ds.write(np.zeros((10, 10), np.float32), 1)
    with pytest.raises(TerrainError, match="geographic"):
        read_geotiff(tmp_path / "utm.tif")


# --------------------------------------------------------------------------------------------
# DEM
# --------------------------------------------------------------------------------------------


def small_dem() -> DEM:
    z = np.arange(20 * 30, dtype=float).reshape(20, 30)
    return DEM(z, lat_north_deg=45.0, lon_west_deg=7.0, spacing_deg=(0.01, 0.02), sources=("test",))


def test_dem_crop_and_sample() -> None:
    dem = small_dem()
    assert dem.bounds_deg == pytest.approx((44.81, 45.0, 7.0, 7.58))
    c = dem.crop(44.905, 44.955, 7.11, 7.19)
    s, n, w, e = c.bounds_deg
    assert s <= 44.905 and n >= 44.955 and w <= 7.11 and e >= 7.19
    assert c.shape == (7, 6)  # rows 4..10, cols 5..10
    np.testing.assert_array_equal(c.elevation_m, dem.elevation_m[4:11, 5:11])
    exact = dem.crop(44.9, 44.95, 7.1, 7.2)  # on sample lines: no extra samples
    assert exact.shape == (6, 6)
    with pytest.raises(TerrainError, match="outside the DEM"):
        dem.crop(44.5, 44.9, 7.1, 7.2)
    with pytest.raises(TerrainError, match="empty"):
        dem.crop(44.9, 44.9, 7.1, 7.2)
    # Bilinear: exact at samples, linear in between (the field is linear in i and j).
    assert float(dem.sample(45.0 - 3 * 0.01, 7.0 + 4 * 0.02)) == 3 * 30 + 4
    assert float(dem.sample(45.0 - 3.5 * 0.01, 7.0 + 4.25 * 0.02)) == pytest.approx(3.5 * 30 + 4.25)
    with pytest.raises(TerrainError, match="outside"):
        dem.sample(46.0, 7.1)
    with pytest.raises(TerrainError, match="2-D"):
        DEM(np.zeros(5), 45.0, 7.0, (0.01, 0.01))
    with pytest.raises(TerrainError, match="NaN"):
        DEM(np.full((3, 3), np.nan), 45.0, 7.0, (0.01, 0.01))


# --------------------------------------------------------------------------------------------
# embedded crops
# --------------------------------------------------------------------------------------------

EXPECTED_CROPS = ["N42E001_pyrenees", "N43E007_riviera", "N44W072_white_mountains", "N55W003_lothian"]


def test_embedded_names_and_loading() -> None:
    assert embedded_terrain_names() == EXPECTED_CROPS
    for name in EXPECTED_CROPS:
        dem = load_embedded_dem(name)
        info = embedded_crop_info(name)
        assert dem.shape == info["shape"]
        assert dem.n_voids_filled == info["n_voids"]
        s, n, w, e = dem.bounds_deg
        assert (n - s) >= 0.2 and (e - w) * np.cos(np.radians(n)) >= 0.2  # room for many 7 km windows
        assert "NASA/NGA/USGS" in dem.sources[0]
    assert embedded_crop_info("N42E001_pyrenees")["n_voids"] == 1670
    assert embedded_crop_info("N55W003_lothian")["n_voids"] == 0
    with pytest.raises(TerrainError, match="unknown embedded terrain"):
        load_embedded_dem("N63E010_trondheim")
    total = sum((Path(__file__).resolve().parents[1] / "envs" / "data" / "terrain" / f"{n}.npz").stat().st_size
                for n in EXPECTED_CROPS)
    assert total < 1_200_000


@pytest.mark.skipif(not SHARED_TILES.is_dir(), reason="source tiles not available")
@pytest.mark.parametrize("spec", CROPS, ids=lambda s: s.name)
def test_embedded_crops_match_source_tiles(spec) -> None:  # type: ignore[no-untyped-def]
    tile = SHARED_TILES / spec.tile
    raw = np.fromfile(tile, dtype=">i2").reshape(1201, 1201)
    (r0, r1), (c0, c1) = spec.rows, spec.cols
    src = raw[r0 : r1 + 1, c0 : c1 + 1]
    dem = load_embedded_dem(spec.name)
    info = embedded_crop_info(spec.name)
    assert info["source_sha256"] == spec.sha256
    void = src == HGT_VOID
    np.testing.assert_array_equal(dem.filled_mask, void)
    np.testing.assert_array_equal(dem.elevation_m[~void], src[~void])
    full = read_hgt(tile)
    assert dem.lat_north_deg == pytest.approx(full.lats_deg[r0], abs=1e-12)
    assert dem.lon_west_deg == pytest.approx(full.lons_deg[c0], abs=1e-12)
    # Filling the crop alone and the whole tile give close values inside big crops.
    np.testing.assert_allclose(dem.elevation_m[void], full.elevation_m[r0 : r1 + 1, c0 : c1 + 1][void], atol=60)


# --------------------------------------------------------------------------------------------
# Terrain
# --------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def lothian() -> DEM:
    return load_embedded_dem("N55W003_lothian")


@pytest.fixture(scope="module")
def default_terrain() -> Terrain:
    return load_default_terrain()


def test_terrain_from_dem_grid(lothian: DEM, default_terrain: Terrain) -> None:
    t = default_terrain
    assert t.resolution_m == 30.0
    assert t.x_m[0] == 0.0 and t.y_m[0] == 0.0 and t.x_m[-1] >= 7000.0 and t.y_m[-1] >= 7000.0
    assert t.shape == (t.y_m.size, t.x_m.size) == (235, 235)
    assert np.all(np.diff(t.x_m) == 30.0) and np.all(np.diff(t.y_m) == 30.0)
    assert t.area_m == (0.0, 7000.0, 0.0, 7000.0)
    assert t.origin == Origin(DEFAULT_WINDOW["origin_lat_deg"], DEFAULT_WINDOW["origin_lon_deg"], 0.0)
    # Grid values are the DEM sampled at the grid points' geodetic positions (rows = north index).
    for iy, ix in [(0, 0), (10, 200), (234, 3), (120, 120)]:
        lat, lon, _ = enu_to_geodetic(t.x_m[ix], t.y_m[iy], 0.0, t.origin)  # type: ignore[arg-type]
        assert t.elevation_m[iy, ix] == pytest.approx(float(lothian.sample(lat, lon)), abs=1e-9)
    # With a margin the grid grows on every side.
    tm = Terrain.from_dem(lothian, t.origin, (0, 7000), (0, 7000), resolution_m=50.0, margin_m=500.0)  # type: ignore[arg-type]
    assert tm.bounds_m == (-500.0, 7500.0, -500.0, 7500.0) and tm.area_m == (0.0, 7000.0, 0.0, 7000.0)
    s = t.stats()
    assert s["shape"] == (235, 235) and s["n_voids_filled"] == 0 and s["min_m"] <= s["mean_m"] <= s["max_m"]


def test_terrain_window_errors(lothian: DEM) -> None:
    with pytest.raises(TerrainError, match="outside the DEM"):
        Terrain.from_dem(lothian, Origin(55.99, -2.3), (0, 7000), (0, 7000))
    with pytest.raises(TerrainError, match="outside the DEM"):
        Terrain.from_dem(lothian, Origin(40.0, -2.3), (0, 7000), (0, 7000))
    with pytest.raises(TerrainError, match="empty window"):
        Terrain.from_dem(lothian, Origin(55.9, -2.3), (0, 0), (0, 7000))
    raw = np.full((200, 200), 100, dtype=np.int16)
    raw[20:180, 20:180] = HGT_VOID
    filled, mask = fill_voids(raw)
    dem = DEM(filled, 56.0, -3.0, (1 / 1200, 1 / 1200), int(mask.sum()), ("holey",), mask)
    with pytest.raises(TerrainError, match="entirely in voids"):
        Terrain.from_dem(dem, Origin(55.95, -2.95), (0, 1000), (0, 1000))
    ok = Terrain.from_dem(dem, Origin(55.845, -2.99), (0, 2000), (0, 1000))  # partly real data
    assert ok.n_voids_filled == int(mask.sum()) and 0 < ok.n_voids_filled_in_window < ok.n_voids_filled


def test_terrain_on_voided_crop(default_terrain: Terrain) -> None:
    dem = load_embedded_dem("N42E001_pyrenees")
    t = Terrain.from_dem(dem, Origin(42.65, 1.35), (0, 7000), (0, 7000), resolution_m=60.0)
    assert t.n_voids_filled == 1670 and t.n_voids_filled_in_window > 0
    assert np.isfinite(t.elevation_m).all() and 1000 < t.elevation_m.max() < 3200


def test_height_exact_at_grid_points_and_clamped(default_terrain: Terrain) -> None:
    t = default_terrain
    yy, xx = np.meshgrid(t.y_m, t.x_m, indexing="ij")
    np.testing.assert_array_equal(t.height(xx, yy), t.elevation_m)
    # Outside the grid: clamped to the edge.
    assert float(t.height(-100.0, 0.0)) == t.elevation_m[0, 0]
    assert float(t.height(1e6, 1e6)) == t.elevation_m[-1, -1]
    assert float(t.height(50.0, -30.0)) == float(t.height(50.0, 0.0))
    np.testing.assert_array_equal(t.contains([-1.0, 0.0, 7020.0, 7020.1], [0.0, 0.0, 7020.0, 5.0]), [False, True, True, False])
    assert t.height(np.zeros((2, 3)), 5.0).shape == (2, 3) and np.ndim(t.height(1.0, 2.0)) == 0
    with pytest.raises(ValueError, match="finite"):
        t.height(np.nan, 0.0)


@settings(max_examples=60, deadline=None)
@given(ix=st.integers(0, 9), iy=st.integers(0, 7), fx=st.floats(0, 1), fy=st.floats(0, 1),
       seed=st.integers(0, 2**31 - 1))
def test_bilinear_hypothesis(ix: int, iy: int, fx: float, fy: float, seed: int) -> None:
    z = np.random.default_rng(seed).normal(0, 100, size=(8, 10))
    t = Terrain.from_array(z, resolution_m=25.0, x0_m=-100.0, y0_m=300.0)
    assert float(t.height(t.x_m[ix], t.y_m[iy])) == z[iy, ix]
    x = -100.0 + 25.0 * min(ix + fx, 9)
    y = 300.0 + 25.0 * min(iy + fy, 7)
    h = float(t.height(x, y))
    i0, j0 = min(ix, 8), min(iy, 6)
    cell = z[j0 : j0 + 2, i0 : i0 + 2]
    assert cell.min() - 1e-9 <= h <= cell.max() + 1e-9


def test_profile_pfl_layout(default_terrain: Terrain) -> None:
    t = default_terrain
    a, b = np.array([6000.0, 1000.0]), np.array([2000.0, 6000.0])
    p = t.profile(a, b)
    dist = float(np.hypot(*(b - a)))
    n = int(np.ceil(dist / 30.0))
    assert p[0] == n and p[1] == pytest.approx(dist / n) and p.size == n + 3
    assert p[2] == float(t.height(*a)) and p[-1] == float(t.height(*b))
    k = 37
    assert p[2 + k] == pytest.approx(float(t.height(*(a + (b - a) * k / n))), abs=1e-9)
    p10 = t.profile(a, b, step_m=10.0)
    assert p10[0] == int(np.ceil(dist / 10.0))
    z = t.profile(a, a)
    assert z[0] == 1 and z[1] == 0.0 and z[2] == z[3] == float(t.height(*a))
    short = t.profile(a, a + [1.0, 0.0])
    assert short[0] == 1 and short[1] == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(coords=st.lists(st.floats(-500, 7500), min_size=4, max_size=4), step=st.one_of(st.none(), st.floats(1.0, 500.0)))
def test_profile_terminals_hypothesis(default_terrain: Terrain, coords: list[float], step: float | None) -> None:
    t = default_terrain
    a, b = np.array(coords[:2]), np.array(coords[2:])
    p = t.profile(a, b, step_m=step)
    assert p[2] == float(t.height(*a)) and p[-1] == float(t.height(*b))
    n = int(p[0])
    assert n >= 1 and p.size == n + 3
    assert p[1] * n == pytest.approx(float(np.hypot(*(b - a))), abs=1e-6)
    assert p[1] <= (step if step is not None else t.resolution_m) + 1e-9


def test_profiles_batch(default_terrain: Terrain) -> None:
    t = default_terrain
    rng = np.random.default_rng(7)
    a = rng.uniform(0, 7000, (50, 2))
    b = rng.uniform(0, 7000, (50, 2))
    b[3] = a[3]  # zero-length hop
    elev, n_pts, step = t.profiles(a, b)
    assert elev.shape == (50, int(n_pts.max())) and n_pts.dtype == np.int64
    assert n_pts[3] == 2 and step[3] == 0.0
    for k in (0, 3, 17, 49):
        p = t.profile(a[k], b[k])
        np.testing.assert_array_equal(elev[k, : n_pts[k]], p[2:])
        assert n_pts[k] - 1 == p[0] and step[k] == p[1]
        assert np.all(np.isnan(elev[k, n_pts[k]:]))
    par = t.profiles(a, b, parallel=True)
    for x, y in zip(par, (elev, n_pts, step)):
        np.testing.assert_array_equal(x, y)
    capped, n_cap, step_cap = t.profiles(a, b, max_points=20)
    assert capped.shape == (50, 20) and n_cap.max() <= 20
    long = int(np.argmax(n_pts))
    assert n_cap[long] == 20 and step_cap[long] == pytest.approx(np.hypot(*(b[long] - a[long])) / 19)
    assert capped[long, 0] == elev[long, 0] and capped[long, 19] == elev[long, n_pts[long] - 1]
    per_link = t.profiles(a[:3], b[:3], step_m=np.array([10.0, 50.0, 100.0]))[1]
    d = np.hypot(*(b[:3] - a[:3]).T)
    np.testing.assert_array_equal(per_link - 1, np.maximum(1, np.ceil(d / [10.0, 50.0, 100.0] - 1e-9)))
    empty = t.profiles(np.zeros((0, 2)), np.zeros((0, 2)))
    assert empty[0].shape == (0, 2) and empty[1].shape == (0,)
    with pytest.raises(ValueError, match="finite"):
        t.profiles([[0.0, np.nan]], [[1.0, 1.0]])
    with pytest.raises(ValueError, match="step_m"):
        t.profiles(a, b, step_m=0.0)
    with pytest.raises(ValueError, match="max_points"):
        t.profiles(a, b, max_points=1)
    with pytest.raises(ValueError, match="shape"):
        t.profiles(a, b[:3])


def test_line_of_sight_obstruction() -> None:
    z = np.zeros((11, 41))
    z[:, 20] = 50.0  # a ridge across the middle
    t = Terrain.from_array(z, resolution_m=10.0)
    blocked = t.los_obstruction_m([0.0, 50.0, 10.0], [400.0, 50.0, 10.0])
    assert blocked.shape == (1,) and blocked[0] == pytest.approx(40.0)
    clear = t.los_obstruction_m([[0.0, 50.0, 100.0]], [[400.0, 50.0, 100.0]])
    assert clear[0] == pytest.approx(-50.0)
    bulge = t.los_obstruction_m([0.0, 50.0, 100.0], [400.0, 50.0, 100.0], effective_earth_radius_m=1000.0)
    assert bulge[0] == pytest.approx(-50.0 + 200.0 * 200.0 / 2000.0)


def test_slope_hillshade_and_from_array_validation() -> None:
    x = np.arange(20) * 10.0
    z = np.tile(x * 0.5, (15, 1))  # rises eastwards, 0.5 m per m
    t = Terrain.from_array(z, resolution_m=10.0)
    np.testing.assert_allclose(t.slope_deg(), np.degrees(np.arctan(0.5)))
    flat = Terrain.from_array(np.zeros((5, 5)), resolution_m=10.0)
    np.testing.assert_allclose(flat.hillshade(altitude_deg=45.0), np.sin(np.radians(45.0)))
    hs = t.hillshade(azimuth_deg=270.0, altitude_deg=90.0 - np.degrees(np.arctan(0.5)))
    np.testing.assert_allclose(hs, 1.0)  # the sun stands perpendicular to the west-facing slope
    assert t.hillshade(azimuth_deg=90.0, altitude_deg=10.0).max() == 0.0  # sun behind the slope
    with pytest.raises(TerrainError):
        Terrain(np.arange(3.0), np.arange(3.0), np.zeros((2, 3)), 1.0)
    with pytest.raises(TerrainError, match="spacing"):
        Terrain(np.array([0.0, 1.0, 3.0]), np.arange(2.0), np.zeros((2, 3)), 1.0)


# --------------------------------------------------------------------------------------------
# the default window
# --------------------------------------------------------------------------------------------


def test_default_window_meets_the_scenario_criteria(default_terrain: Terrain) -> None:
    assert DEFAULT_WINDOW["dem"] == "N55W003_lothian"
    with pytest.raises(TypeError):
        DEFAULT_WINDOW["dem"] = "x"  # type: ignore[index]
    m = window_metrics(default_terrain)
    # (a) flight feasible: terrain + 100 m clearance under the 500 m ceiling; UAV starts low.
    assert m["area_max_m"] < 380.0 - 100.0
    assert m["uav_start_ground_m"] < 150.0
    # (b) hills clearly block the base-target line (10 m masts).
    assert m["obstruction_m"] > 100.0
    # (c) both stations on land.
    assert m["base_min_ground_100m_m"] > 100.0 and m["target_min_ground_100m_m"] > 20.0
    assert 0.05 < m["sea_fraction"] < 0.4  # coast and hills
    # Stable under a finer grid.
    fine = window_metrics(load_default_terrain(resolution_m=15.0))
    assert abs(fine["obstruction_m"] - m["obstruction_m"]) < 5.0
