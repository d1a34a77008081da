"""``skyrelay terrain info FILE [--json]``: bounds, resolution, samples, voids and elevation
statistics of an SRTM ``.hgt`` tile (or a GeoTIFF with the ``geotiff`` extra)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "info"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``terrain`` subcommand (action ``info``) to an ``argparse`` subparsers object."""
    te = subparsers.add_parser("terrain", help="terrain tools")
    te_sub = te.add_subparsers(dest="action", required=True)
    info_p = te_sub.add_parser("info", help="statistics of an SRTM .hgt tile or GeoTIFF")
    info_p.add_argument("file")
    info_p.add_argument("--json", action="store_true", help="print JSON")
    info_p.set_defaults(func=info)
    return te


def info(args: argparse.Namespace) -> int:
    """``skyrelay terrain info``; returns the exit status."""
    path = Path(args.file)
    if path.suffix.lower() in (".tif", ".tiff"):
        from envs.terrain.dem import read_geotiff

        dem = read_geotiff(path)
        import numpy as np

        info = {
            "file": str(path),
            "lat_north_deg": dem.lat_north_deg,
            "lon_west_deg": dem.lon_west_deg,
            "shape": list(dem.elevation_m.shape),
            "voids_filled": dem.n_voids_filled,
            "min_m": float(np.min(dem.elevation_m)),
            "max_m": float(np.max(dem.elevation_m)),
            "mean_m": float(np.mean(dem.elevation_m)),
        }
    else:
        from envs.terrain.dem import hgt_info

        info = hgt_info(path)
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0
