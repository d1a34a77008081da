"""Embedded SRTM3 terrain crops (``*.npz``, raw int16, voids preserved) and the default window.

Load the crops with :func:`envs.terrain.dem.load_embedded_dem` / :func:`envs.terrain.dem.embedded_terrain_names`;
their provenance is in ``PROVENANCE.md`` next to this file. ``_build.py`` rebuilds them from the
source tiles and re-runs the default-window search.

:data:`DEFAULT_WINDOW` places the paper's section V scenario (area x, y in [0, 7000] m; base
station at (6000, 1000), target at (2000, 6000), both on the ground with 10 m masts; no-fly box
x, y in [3500, 5000]; UAVs start at (6000, 5500) and (6000, 5000) at 250 m; 100 m clearance under
a 500 m ceiling) on the N55W003 crop. The origin is the SW corner of the area, chosen as the best
candidate of a robust, vectorised scan over all origins in the crop (``python -m
envs.terrain.build_crops scan``); see PROVENANCE.md for the numbers. Altitudes are metres above
the EGM96 geoid.
"""

from types import MappingProxyType

DEFAULT_WINDOW = MappingProxyType(
    {
        "dem": "N55W003_lothian",
        "origin_lat_deg": 55.8800,
        "origin_lon_deg": -2.3717,
        "origin_h_m": 0.0,
        "x_range_m": (0.0, 7000.0),
        "y_range_m": (0.0, 7000.0),
    }
)
"""Read-only mapping: embedded DEM name, origin (SW corner of the area; degrees, metres) and area."""

__all__ = ["DEFAULT_WINDOW"]
