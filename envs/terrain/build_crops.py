"""Rebuild the embedded terrain crops and re-run the default-window search (developer tool).

Usage (from the repository root)::

    python -m envs.terrain.build_crops crops  [SRC_DIR]   # rewrite the *.npz from the tiles
    python -m envs.terrain.build_crops scan   [SRC_DIR]   # default-window search on N55W003
    python -m envs.terrain.build_crops check              # metrics of DEFAULT_WINDOW
    python -m envs.terrain.build_crops bench              # speed of Terrain.profiles / build_tin

``SRC_DIR`` holds the four SRTM3 tiles (default ``../shared/data/terrain``, see PROVENANCE.md).
The crops are raw int16 samples (voids -32768 preserved) cut without resampling; each source tile's
sha256 is checked against the value recorded in :data:`CROPS` before cutting.
"""

from __future__ import annotations

import hashlib
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.ndimage

HERE = Path(__file__).resolve().parents[1] / "data" / "terrain"  # the embedded crops
DEFAULT_SRC = HERE.parents[2].parent / "shared" / "data" / "terrain"


@dataclass(frozen=True)
class CropSpec:
    """One embedded crop: rows/cols are inclusive index ranges into the 1201 x 1201 tile."""

    name: str
    tile: str
    sha256: str
    rows: tuple[int, int]
    cols: tuple[int, int]
    description: str


CROPS: tuple[CropSpec, ...] = (
    CropSpec(
        "N55W003_lothian", "N55W003.hgt", "10542c00a17ecd5effab17e88914fc9129e15376afeff6248def2954f5fec86e",
        (0, 300), (360, 1020),
        "East Lothian / Berwickshire coast and the eastern Lammermuir Hills (Dunbar, Cockburnspath); "
        "holds the default window",
    ),
    CropSpec(
        "N43E007_riviera", "N43E007.hgt", "10266c1825e5961f68ac06887276694c95627dcca38793547889691a6acf658c",
        (100, 400), (200, 611),
        "Cote d'Azur: Nice, Monaco, Mont Agel and the Maritime Alps foothills; coast in the south",
    ),
    CropSpec(
        "N42E001_pyrenees", "N42E001.hgt", "cba697d53fd118961001838efdc7acef2e0e4a40f1b102b2cc49ab27ef590189",
        (180, 480), (300, 708),
        "Eastern Pyrenees north of Andorra (Pica d'Estats); high mountains with SRTM voids",
    ),
    CropSpec(
        "N44W072_white_mountains", "N44W072.hgt", "893b68e241df5f8a8a89fe067c629b78591313f571c77ab610f65efe85b458fa",
        (720, 1020), (660, 1080),
        "White Mountains, New Hampshire: Presidential Range with Mount Washington",
    ),
)

# Paper section V geometry (metres in the local frame, SW corner of the area at the origin).
AREA_M = (0.0, 7000.0, 0.0, 7000.0)
BASE_XY = (6000.0, 1000.0)
TARGET_XY = (2000.0, 6000.0)
UAV_STARTS_XY = ((6000.0, 5500.0), (6000.0, 5000.0))
MAST_M = 10.0
CEILING_M = 500.0
CLEARANCE_M = 100.0


def build_crops(src_dir: Path = DEFAULT_SRC, out_dir: Path = HERE) -> list[Path]:
    """Cut every crop in :data:`CROPS` from the tiles in ``src_dir`` into ``out_dir``/NAME.npz."""
    from envs.terrain.dem import read_hgt_raw

    written = []
    for spec in CROPS:
        path = Path(src_dir) / spec.tile
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        if digest != spec.sha256:
            raise RuntimeError(f"{path}: sha256 {digest} differs from the recorded {spec.sha256}")
        raw, lat_sw, lon_sw, arcsec = read_hgt_raw(path)
        (r0, r1), (c0, c1) = spec.rows, spec.cols
        crop = np.ascontiguousarray(raw[r0 : r1 + 1, c0 : c1 + 1]).astype("<i2")
        spacing = arcsec / 3600.0
        out = Path(out_dir) / f"{spec.name}.npz"
        np.savez_compressed(
            out,
            elevation_raw=crop,
            lat_north_deg=np.float64(lat_sw + 1 - r0 * spacing),
            lon_west_deg=np.float64(lon_sw + c0 * spacing),
            spacing_deg=np.array([spacing, spacing]),
            source_tile=np.str_(spec.tile),
            source_sha256=np.str_(spec.sha256),
            rows=np.array(spec.rows, dtype=np.int64),
            cols=np.array(spec.cols, dtype=np.int64),
        )
        written.append(out)
    return written


def window_metrics(terrain: "object") -> dict[str, float]:
    """Feasibility metrics of the section V scenario on a :class:`envs.terrain.grid.Terrain` window.

    Returns ground heights at the stations and the UAV starts, the max terrain in the area, the
    obstruction of the base-target line (both antennas ``MAST_M`` above ground; max of terrain
    minus line, metres, > 0 = blocked), and the lowest ground within 100 m of each station.
    """
    t = terrain
    hb = float(t.height(*BASE_XY))  # type: ignore[attr-defined]
    ht = float(t.height(*TARGET_XY))  # type: ignore[attr-defined]
    g = np.linspace(-100.0, 100.0, 9)
    gx, gy = np.meshgrid(g, g)
    xs = np.linspace(AREA_M[0], AREA_M[1], 141)
    ys = np.linspace(AREA_M[2], AREA_M[3], 141)
    area = t.height(*np.meshgrid(xs, ys))  # type: ignore[attr-defined]
    obs = float(t.los_obstruction_m([*BASE_XY, hb + MAST_M], [*TARGET_XY, ht + MAST_M], step_m=10.0)[0])  # type: ignore[attr-defined]
    return {
        "base_ground_m": hb,
        "target_ground_m": ht,
        "base_min_ground_100m_m": float(t.height(BASE_XY[0] + gx, BASE_XY[1] + gy).min()),  # type: ignore[attr-defined]
        "target_min_ground_100m_m": float(t.height(TARGET_XY[0] + gx, TARGET_XY[1] + gy).min()),  # type: ignore[attr-defined]
        "uav_start_ground_m": max(float(t.height(*p)) for p in UAV_STARTS_XY),  # type: ignore[attr-defined]
        "area_max_m": float(area.max()),
        "area_min_m": float(area.min()),
        "sea_fraction": float((area <= 0.0).mean()),
        "obstruction_m": obs,
    }


def scan_origins(dem: "object", stride: int = 1) -> dict[str, np.ndarray]:
    """Vectorised scan of candidate origins (every ``stride``-th DEM sample as the SW corner).

    Uses a local equirectangular approximation of the frame (good to a few metres over 7 km;
    re-check the winner with :func:`window_metrics`). Returns 2-D arrays (candidate rows x
    columns, in DEM order) of lat, lon, area max, station and UAV-start ground heights,
    obstruction and sea fraction.
    """
    from envs.terrain.geodesy import meridian_radius_m, prime_vertical_radius_m

    z = dem.elevation_m  # type: ignore[attr-defined]
    dlat, dlon = dem.spacing_deg  # type: ignore[attr-defined]
    lat_c = 0.5 * (dem.lat_north_deg + dem.lat_south_deg)  # type: ignore[attr-defined]
    dy = math.radians(dlat) * float(meridian_radius_m(lat_c))  # metres per row
    dx = math.radians(dlon) * float(prime_vertical_radius_m(lat_c)) * math.cos(math.radians(lat_c))
    n_rows, n_cols = z.shape
    wr, wc = int(math.ceil(AREA_M[3] / dy)) + 1, int(math.ceil(AREA_M[1] / dx)) + 1
    r0, c0 = np.meshgrid(np.arange(wr, n_rows, stride), np.arange(0, n_cols - wc, stride), indexing="ij")
    r0, c0 = r0.astype(float), c0.astype(float)

    def sample(x: float | np.ndarray, y: float | np.ndarray) -> np.ndarray:
        r = np.clip(r0 - np.asarray(y) / dy, 0, n_rows - 1.000001)
        c = np.clip(c0 + np.asarray(x) / dx, 0, n_cols - 1.000001)
        i, j = np.floor(r).astype(int), np.floor(c).astype(int)
        tr, tc = r - i, c - j
        return (z[i, j] * (1 - tc) + z[i, j + 1] * tc) * (1 - tr) + (z[i + 1, j] * (1 - tc) + z[i + 1, j + 1] * tc) * tr

    # Window max: max filter anchored so that the window's SW corner is the candidate sample.
    wmax = scipy.ndimage.maximum_filter(z, size=(wr + 1, wc + 1), origin=(wr // 2, -(wc // 2)), mode="nearest")
    wsea = scipy.ndimage.uniform_filter((z <= 0).astype(float), size=(wr + 1, wc + 1), origin=(wr // 2, -(wc // 2)), mode="nearest")
    hb, ht = sample(*BASE_XY), sample(*TARGET_XY)
    starts = np.maximum(sample(*UAV_STARTS_XY[0]), sample(*UAV_STARTS_XY[1]))
    obs = np.full(r0.shape, -np.inf)
    for t in np.linspace(0, 1, 161)[1:-1]:
        g = sample(BASE_XY[0] + t * (TARGET_XY[0] - BASE_XY[0]), BASE_XY[1] + t * (TARGET_XY[1] - BASE_XY[1]))
        obs = np.maximum(obs, g - ((hb + MAST_M) * (1 - t) + (ht + MAST_M) * t))
    ri, ci = r0.astype(int), c0.astype(int)
    return {
        "lat_deg": dem.lat_north_deg - r0 * dlat,  # type: ignore[attr-defined]
        "lon_deg": dem.lon_west_deg + c0 * dlon,  # type: ignore[attr-defined]
        "area_max_m": wmax[ri, ci],
        "sea_fraction": wsea[ri, ci],
        "base_ground_m": hb,
        "target_ground_m": ht,
        "uav_start_ground_m": starts,
        "obstruction_m": obs,
    }


def rank_origins(scan: dict[str, np.ndarray], radius: int = 2) -> dict[str, object]:
    """Rank the candidates of :func:`scan_origins` robustly (worst case over a neighbourhood).

    Every criterion is evaluated at its worst over the (2 radius + 1)^2 neighbouring candidates
    (+-2 samples: about +-185 m north-south, +-105 m east-west at 56 N), so the choice survives
    small shifts of the origin or the resampling. Hard criteria (worst case): area max <= 360 m
    (flight at 100 m clearance under the 500 m ceiling), UAV starts over ground <= 140 m, both
    stations on land with ground >= 20 m, obstruction of the base-target line >= 50 m.
    Trondheim-like (coast and hills): sea fraction of the area between 5 % and 40 %. Order: by
    the worst-case obstruction, capped at 150 m, plus the worst-case headroom below 360 m, so a
    clear blockage with room to fly wins over a tall single peak.
    """
    size = 2 * radius + 1
    worst_max = {k: scipy.ndimage.maximum_filter(scan[k], size=size, mode="nearest")
                 for k in ("area_max_m", "uav_start_ground_m")}
    worst_min = {k: scipy.ndimage.minimum_filter(scan[k], size=size, mode="nearest")
                 for k in ("base_ground_m", "target_ground_m", "obstruction_m")}
    ok = (worst_max["area_max_m"] <= 360.0) & (worst_max["uav_start_ground_m"] <= 140.0)
    ok &= (worst_min["base_ground_m"] >= 20.0) & (worst_min["target_ground_m"] >= 20.0)
    ok &= worst_min["obstruction_m"] >= 50.0
    coastal = ok & (scan["sea_fraction"] >= 0.05) & (scan["sea_fraction"] <= 0.40)
    score = np.minimum(worst_min["obstruction_m"], 150.0) + (360.0 - worst_max["area_max_m"])
    flat = np.where(coastal, score, -np.inf).ravel()
    order = np.argsort(-flat, kind="stable")[: int(coastal.sum())]
    columns = {k: v.ravel() for k, v in scan.items()}
    columns["robust_obstruction_m"] = worst_min["obstruction_m"].ravel()
    columns["robust_area_max_m"] = worst_max["area_max_m"].ravel()
    columns["robust_target_ground_m"] = worst_min["target_ground_m"].ravel()
    columns["score"] = score.ravel()
    return {"order": order, "columns": list(columns), "n_pass": int(ok.sum()), "n_candidates": int(ok.size), **columns}


def _main(argv: list[str]) -> int:
    cmd = argv[0] if argv else "check"
    src = Path(argv[1]) if len(argv) > 1 else DEFAULT_SRC
    if cmd == "crops":
        for p in build_crops(src):
            print(f"wrote {p} ({p.stat().st_size:,} bytes)")
        return 0
    if cmd == "scan":
        from envs.terrain.dem import load_embedded_dem

        s = rank_origins(scan_origins(load_embedded_dem("N55W003_lothian")))
        print(f"{s['n_pass']} of {s['n_candidates']} candidate origins pass robustly; coastal ones, best first:")
        for k in range(min(20, len(s["order"]))):
            i = s["order"][k]
            print("  " + ", ".join(f"{name} {s[name][i]:.4f}" if name.endswith("deg") else f"{name} {s[name][i]:.1f}"
                                   for name in s["columns"]))
        return 0
    if cmd == "check":
        from envs.terrain.grid import load_default_terrain

        for k, v in window_metrics(load_default_terrain()).items():
            print(f"{k}: {v:.2f}")
        return 0
    if cmd == "bench":
        return _bench()
    print(__doc__)
    return 2


def _bench() -> int:
    """Time Terrain.profiles (100-point profiles, serial and parallel) and build_tin."""
    import os
    import platform
    import time

    from envs.terrain.grid import load_default_terrain
    from envs.terrain.tin import build_tin

    t = load_default_terrain()
    rng = np.random.default_rng(0)
    print(f"{platform.machine()}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; best of 5")
    for n in (1, 10, 100, 1000, 10000):
        a = rng.uniform(0.0, 7000.0, (n, 2))
        d = rng.normal(size=(n, 2))
        b = a + 2970.0 * d / np.linalg.norm(d, axis=1)[:, None]  # 99 intervals of 30 m: 100 points
        for parallel in (False, True):
            t.profiles(a, b, parallel=parallel)
            reps = max(3, 20000 // n)
            best = math.inf
            for _ in range(5):
                t0 = time.perf_counter()
                for _ in range(reps):
                    t.profiles(a, b, parallel=parallel)
                best = min(best, (time.perf_counter() - t0) / reps)
            print(f"profiles n={n:6d} {'parallel' if parallel else 'serial  '}: {best * 1e6:9.1f} us per call, "
                  f"{best / n * 1e6:6.3f} us per 100-point profile")
    for kw in ({"max_vertices": 16}, {"max_vertices": 16, "bound": "upper"}, {"max_vertices": 200},
               {"max_vertices": 200, "bound": "upper"}):
        build_tin(t, max_vertices=8)
        t0 = time.perf_counter()
        tin = build_tin(t, **kw)  # type: ignore[arg-type]
        print(f"build_tin {kw}: {time.perf_counter() - t0:.3f} s, {tin.n_vertices} vertices, "
              f"{tin.n_triangles} triangles, max error {tin.max_error_m:.1f} m")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
