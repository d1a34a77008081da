"""The scenario: everything the environment and the planner need, validated.

A scenario is a YAML file (see ``configs/paper.yaml``) loaded into :class:`Scenario`, a tree of
pydantic models that reject unknown keys and name the field and the reason for every error.
Checks that need the terrain (stations and starts above ground and inside the DEM) are
:func:`check_against_terrain`, which :class:`envs.mission.world.World` runs on the terrain grid it
builds (:func:`build_terrain`); a scenario holds no terrain.

Coordinates are local ENU metres about ``terrain.origin``; ``z`` is altitude above the DEM's
vertical datum (see :mod:`envs.terrain.grid`). Speeds are m/s, powers dBm, gains dBi, frequencies MHz.
"""

from __future__ import annotations

import hashlib
import json
import math
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Literal

import numpy as np
import yaml
from pydantic import Field, field_validator, model_validator

from envs.core.fileio import read_yaml, validate_spec
from envs.core.spec import SpecModel
from envs.radio.spec import NodeRadio, RadioSpec


if TYPE_CHECKING:  # pragma: no cover
    from envs.terrain.grid import Terrain
    from envs.terrain.tin import TIN

__all__ = [
    "ScenarioError",
    "ScenarioWarning",
    "scenario_fingerprint",
    "Origin3",
    "TerrainSpec",
    "AreaBounds",
    "TimeSpec",
    "Station",
    "UAVSpec",
    "Box",
    "SafetySpec",
    "TINSpec",
    "MILPSpec",
    "PenaltySpec",
    "Scenario",
    "load_scenario",
    "build_terrain",
    "check_against_terrain",
    "station_antennas_m",
    "scenario_from_dict",
    "default_scenario",
    "default_scenario_path",
]


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the field and the reason."""


class ScenarioWarning(UserWarning):
    """A scenario that can be used but is probably not what was meant (the message says why)."""


MAX_EXTENT_M: float = 1.0e6
"""Largest horizontal coordinate (|x|, |y|) and box size of a scenario, metres (local ENU is a
local frame: 1000 km from the origin is far beyond its use)."""

MAX_ALTITUDE_M: float = 20000.0
"""Largest |z| of a scenario's boxes, metres."""

MAX_SPEED_MPS: float = 200.0
"""Largest UAV speed limit, m/s."""

MAX_STEPS: int = 100_000
"""Largest number of time steps N."""


class Origin3(SpecModel):
    """Geodetic origin of the local ENU frame (WGS84 degrees, metres)."""

    lat_deg: float = Field(ge=-90.0, le=90.0)
    lon_deg: float = Field(ge=-180.0, le=180.0)
    h_m: float = Field(0.0, ge=-1000.0, le=10000.0)


class TerrainSpec(SpecModel):
    """Where the elevation comes from and how it is gridded.

    ``dem``: ``embedded:NAME`` (a crop shipped with the package, see
    :func:`envs.terrain.dem.embedded_terrain_names`), or paths to SRTM ``.hgt`` tiles (mosaicked) or
    one GeoTIFF, relative to the YAML file.
    """

    dem: str | list[str]
    origin: Origin3
    resolution_m: float = Field(30.0, ge=1.0, le=500.0)
    margin_m: float = Field(300.0, ge=0.0, le=5000.0)


class _AxisBox(SpecModel):
    """An axis-aligned box in metres, ``min < max`` on every axis."""

    _prefix: ClassVar[str] = "box: "

    x_min: float = Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)
    x_max: float = Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)
    y_min: float = Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)
    y_max: float = Field(ge=-MAX_EXTENT_M, le=MAX_EXTENT_M)
    z_min: float = Field(ge=-MAX_ALTITUDE_M, le=MAX_ALTITUDE_M)
    z_max: float = Field(ge=-MAX_ALTITUDE_M, le=MAX_ALTITUDE_M)

    @model_validator(mode="after")
    def _ordered(self) -> "_AxisBox":
        for a in ("x", "y", "z"):
            lo, hi = getattr(self, f"{a}_min"), getattr(self, f"{a}_max")
            if not lo < hi:
                p = self._prefix
                raise ValueError(f"{p}{a}_min ({lo}) must be below {p}{a}_max ({hi})")
        return self

    @property
    def lower(self) -> np.ndarray:
        """``(3,)`` (x_min, y_min, z_min)."""
        return np.array([self.x_min, self.y_min, self.z_min])

    @property
    def upper(self) -> np.ndarray:
        """``(3,)`` (x_max, y_max, z_max)."""
        return np.array([self.x_max, self.y_max, self.z_max])


class AreaBounds(_AxisBox):
    """The flight box of eqs. (13)-(15), metres."""

    _prefix: ClassVar[str] = "area."

    def contains(self, p: np.ndarray) -> np.ndarray:
        """Whether points ``(..., 3)`` lie in the box (boundaries included)."""
        p = np.asarray(p, dtype=np.float64)
        return np.all((p >= self.lower) & (p <= self.upper), axis=-1)


class TimeSpec(SpecModel):
    """Sample time ``dt`` and horizon ``T``; ``N = T / dt`` steps."""

    dt_s: float = Field(gt=0.0, le=3600.0)
    horizon_s: float = Field(gt=0.0)

    @model_validator(mode="after")
    def _multiple(self) -> "TimeSpec":
        n = self.horizon_s / self.dt_s
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError(
                f"time.horizon_s ({self.horizon_s}) must be a positive multiple of time.dt_s ({self.dt_s})"
            )
        if round(n) > MAX_STEPS:
            raise ValueError(f"time: N = horizon_s / dt_s = {round(n)} steps, more than the {MAX_STEPS} allowed")
        return self

    @property
    def n_steps(self) -> int:
        """N := T / dt."""
        return int(round(self.horizon_s / self.dt_s))


class Station(SpecModel):
    """A ground station standing on the terrain with a mast of ``antenna_height_m``."""

    name: str
    position_m: tuple[float, float]
    antenna_height_m: float = Field(gt=0.0, le=3000.0)
    radio: NodeRadio


class UAVSpec(SpecModel):
    """One UAV: start, speed limits and the cost weights of eqs. (3), (9), (12)."""

    name: str
    start_m: tuple[float, float, float]
    v_min_mps: float = Field(gt=0.0, le=MAX_SPEED_MPS)
    v_max_mps: float = Field(gt=0.0, le=MAX_SPEED_MPS)
    v_cruise_mps: float = Field(gt=0.0, le=MAX_SPEED_MPS)
    t_p: float = Field(0.1, ge=0.0, le=1e6)
    r_acc: tuple[float, float, float] = (0.01, 0.01, 0.01)
    g_p: float = Field(0.01, ge=0.0, le=1e6)
    radio: NodeRadio

    @model_validator(mode="after")
    def _speeds(self) -> "UAVSpec":
        if self.v_min_mps > self.v_max_mps:
            raise ValueError(
                f"UAV {self.name!r}: v_min_mps ({self.v_min_mps}) is above v_max_mps ({self.v_max_mps})"
            )
        if not self.v_min_mps <= self.v_cruise_mps <= self.v_max_mps:
            raise ValueError(
                f"UAV {self.name!r}: v_cruise_mps ({self.v_cruise_mps}) must lie in "
                f"[v_min_mps, v_max_mps] = [{self.v_min_mps}, {self.v_max_mps}]"
            )
        if min(self.r_acc) < 0:
            raise ValueError(f"UAV {self.name!r}: r_acc weights must be non-negative, got {self.r_acc}")
        return self


class Box(_AxisBox):
    """An axis-aligned box (a no-fly zone of eqs. (16)-(19)), metres."""

    _prefix: ClassVar[str] = "no-fly box "

    def as_array(self) -> np.ndarray:
        """``(6,)`` as (x_min, x_max, y_min, y_max, z_min, z_max)."""
        return np.array([self.x_min, self.x_max, self.y_min, self.y_max, self.z_min, self.z_max])

    def contains(self, p: np.ndarray, *, strict: bool = True) -> np.ndarray:
        """Whether points ``(..., 3)`` are inside. ``strict``: the boundary counts as outside,
        as in the MILP, where a point on a face satisfies one of the disjuncts (16)-(18)."""
        p = np.asarray(p, dtype=np.float64)
        if strict:
            return np.all((p > self.lower) & (p < self.upper), axis=-1)
        return np.all((p >= self.lower) & (p <= self.upper), axis=-1)


class SafetySpec(SpecModel):
    """Collision box ``(d_x, d_y, d_z)`` of (31)-(33) and ground clearance ``d_TIN`` of (41), metres."""

    collision_box_m: tuple[float, float, float] = (150.0, 150.0, 150.0)
    d_tin_m: float = Field(100.0, ge=0.0, le=5000.0)

    @field_validator("collision_box_m")
    @classmethod
    def _positive(cls, v: tuple[float, float, float]) -> tuple[float, float, float]:
        if min(v) < 0 or max(v) > MAX_EXTENT_M:
            raise ValueError(f"collision_box_m must lie in [0, {MAX_EXTENT_M:g}] m, got {v}")
        return v


class TINSpec(SpecModel):
    """The TIN of the MILP's terrain constraints (35)-(41) (paper Fig. 3), metres.

    Greedy refinement by vertical error (:func:`envs.terrain.tin.build_tin`) until the error is
    within ``focus_tolerance_m`` near the UAV starts and along the corridor between the stations
    (within ``focus_radius_m`` of a start or of the base-target segment) and within
    ``tolerance_m`` elsewhere, or until ``max_vertices`` vertices (the MILP's terrain binaries
    grow with the triangles, about ``2 max_vertices``, times the steps times the UAVs). With
    ``bound="upper"`` the error is the TIN's height above the terrain, so constraint (41) keeps
    the UAVs at least ``d_TIN`` above the real terrain and at most that error plus ``d_TIN``.
    Both tolerances None: the budget alone (the paper's coarse 16-vertex TIN).
    """

    max_vertices: int = Field(64, ge=4, le=2000)
    tolerance_m: float | None = Field(150.0, gt=0.0)
    focus_tolerance_m: float | None = Field(40.0, gt=0.0)
    focus_radius_m: float = Field(1000.0, ge=0.0)
    bound: Literal["none", "upper", "lower"] = "upper"

    def build(self, terrain: "Terrain", *, starts_xy_m: np.ndarray, stations_xy_m: np.ndarray) -> "TIN":
        """The TIN of this spec over ``terrain.area_m`` (snapped outward to the grid lines, :func:`build_tin`).

        Args:
            terrain: the scenario's terrain grid.
            starts_xy_m: ``(n_p, 2)`` UAV start positions ``(x, y)``, metres.
            stations_xy_m: ``(2, 2)`` base and target positions ``(x, y)``, metres.
        """
        from envs.terrain.tin import build_tin, tolerance_grid

        grid = tolerance_grid(
            terrain,
            self.tolerance_m,
            focus_tolerance_m=self.focus_tolerance_m,
            focus_points_m=np.asarray(starts_xy_m, dtype=np.float64).reshape(-1, 2),
            focus_segments_m=np.asarray(stations_xy_m, dtype=np.float64).reshape(1, 2, 2),
            focus_radius_m=self.focus_radius_m,
        )
        return build_tin(terrain, max_vertices=self.max_vertices, bound=self.bound, tolerance_grid_m=grid,
                         tolerance_m=self.tolerance_m)


class MILPSpec(SpecModel):
    """MILP parameters of Table I and section IV."""

    d_vel: int = 8
    d_con: int = 8
    alpha_vel: float = Field(1.05, gt=1.0, le=2.0)
    gamma_chain: float = Field(60.0, ge=0.0, le=1e9)
    r_con_init_m: float = Field(4500.0, gt=0.0, le=2 * MAX_EXTENT_M)
    r_con_step_m: float = Field(100.0, gt=0.0, le=2 * MAX_EXTENT_M)
    eps_con_m: float = Field(1e-3, gt=0.0)
    epsilon_chain: int | None = Field(None, ge=0)
    gravity_sign: Literal["climb", "paper"] = "climb"
    tin: TINSpec = TINSpec()

    @field_validator("d_vel", "d_con")
    @classmethod
    def _even(cls, v: int) -> int:
        if v < 4 or v % 2:
            raise ValueError(f"discretisation level must be an even integer >= 4, got {v}")
        return v


class PenaltySpec(SpecModel):
    """Environment penalties per step and per UAV (not part of the MILP's J), and which end an episode."""

    area: float = Field(100.0, ge=0.0)
    no_fly: float = Field(100.0, ge=0.0)
    collision: float = Field(100.0, ge=0.0)
    ground: float = Field(100.0, ge=0.0)
    terminate_on: tuple[Literal["area", "no_fly", "collision", "ground", "crash"], ...] = ("crash",)
    early_end_chain: bool = Field(
        True,
        description="on an early termination, charge gamma_chain for every step left up to N (the chain "
        "is down for the rest of the horizon), so that ending an episode never pays",
    )


class Scenario(SpecModel):
    """A complete, validated scenario."""

    name: str
    description: str = ""
    terrain: TerrainSpec
    area: AreaBounds
    time: TimeSpec
    base: Station
    target: Station
    uavs: tuple[UAVSpec, ...] = Field(min_length=1, max_length=16)
    no_fly: tuple[Box, ...] = ()
    safety: SafetySpec = SafetySpec()
    radio: RadioSpec
    milp: MILPSpec = MILPSpec()
    penalties: PenaltySpec = PenaltySpec()
    source_dir: str | None = Field(None, description="folder that relative DEM paths are resolved against")

    @model_validator(mode="after")
    def _geometry(self) -> "Scenario":
        names = [u.name for u in self.uavs]
        if len(set(names)) != len(names):
            raise ValueError(f"UAV names must be unique, got {names}")
        for st, label in ((self.base, "base"), (self.target, "target")):
            x, y = st.position_m
            if not (self.area.x_min <= x <= self.area.x_max and self.area.y_min <= y <= self.area.y_max):
                raise ValueError(f"{label} station {st.name!r} at ({x}, {y}) is outside the area")
        for i, u in enumerate(self.uavs):
            p = np.asarray(u.start_m)
            if not self.area.contains(p):
                raise ValueError(f"uavs[{i}] ({u.name!r}) start {u.start_m} is outside the area (13)-(15)")
        for j, b in enumerate(self.no_fly):
            for i, u in enumerate(self.uavs):
                if b.contains(np.asarray(u.start_m)):
                    raise ValueError(f"uavs[{i}] ({u.name!r}) starts inside no_fly[{j}]")
            for st, label in ((self.base, "base"), (self.target, "target")):
                x, y = st.position_m
                if b.x_min < x < b.x_max and b.y_min < y < b.y_max and b.z_min <= 0.0:
                    raise ValueError(f"{label} station {st.name!r} stands inside no_fly[{j}]")
        d = np.asarray(self.safety.collision_box_m)
        starts = np.array([u.start_m for u in self.uavs])
        for a in range(len(self.uavs)):
            for b in range(a + 1, len(self.uavs)):
                if np.all(np.abs(starts[a] - starts[b]) < d):
                    raise ValueError(
                        f"uavs[{a}] and uavs[{b}] start inside each other's collision box {tuple(d)}"
                    )
        return self

    # ----------------------------------------------------------------- derived quantities
    @property
    def n_uavs(self) -> int:
        return len(self.uavs)

    @property
    def n_steps(self) -> int:
        """N = T / dt."""
        return self.time.n_steps

    def uav_array(self, field: str) -> np.ndarray:
        """One UAV field stacked over UAVs, e.g. ``uav_array("v_max_mps")`` -> ``(n_p,)``."""
        return np.array([getattr(u, field) for u in self.uavs], dtype=np.float64)

    @property
    def starts_m(self) -> np.ndarray:
        """``(n_p, 3)`` initial positions."""
        return np.array([u.start_m for u in self.uavs], dtype=np.float64)

    @property
    def no_fly_array(self) -> np.ndarray:
        """``(n_o, 6)`` boxes as (x_min, x_max, y_min, y_max, z_min, z_max)."""
        return np.array([b.as_array() for b in self.no_fly], dtype=np.float64).reshape(-1, 6)

    @property
    def radios(self) -> list[NodeRadio]:
        """Radios of nodes ``0..n_p+1`` (base, UAVs in chain order, target)."""
        return [self.base.radio, *[u.radio for u in self.uavs], self.target.radio]

    # ----------------------------------------------------------------- terrain
    def dem_paths(self) -> list[Path] | None:
        """Resolved DEM file paths, or ``None`` for an embedded DEM."""
        spec = self.terrain.dem
        if isinstance(spec, str) and spec.startswith("embedded:"):
            return None
        items = [spec] if isinstance(spec, str) else list(spec)
        base = Path(self.source_dir) if self.source_dir else Path.cwd()
        return [p if p.is_absolute() else base / p for p in map(Path, items)]

    # ----------------------------------------------------------------- I/O
    def to_dict(self) -> dict[str, Any]:
        """Plain data (the YAML layout)."""
        d = self.model_dump(mode="json", exclude={"source_dir"})
        return d

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)


def build_terrain(sc: Scenario) -> "Terrain":
    """The scenario's terrain on its local ENU grid (DEM read, resampled to ``terrain.resolution_m``).

    Raises:
        ScenarioError: a DEM file is missing, or the area does not fit the DEM.
    """
    from envs.terrain.geodesy import Origin
    from envs.terrain.grid import Terrain
    from envs.terrain.dem import load_embedded_dem, mosaic_hgt, read_geotiff

    from envs.terrain.dem import TerrainError

    spec = sc.terrain
    paths = sc.dem_paths()
    try:
        if paths is None:
            dem = load_embedded_dem(str(spec.dem).split(":", 1)[1])
        else:
            for p in paths:
                if not p.exists():
                    raise ScenarioError(f"terrain.dem: file {p} does not exist")
            if len(paths) == 1 and paths[0].suffix.lower() in (".tif", ".tiff"):
                dem = read_geotiff(paths[0])
            else:
                dem = mosaic_hgt(paths)
    except TerrainError as exc:
        raise ScenarioError(f"terrain.dem: {exc}") from None
    origin = Origin(spec.origin.lat_deg, spec.origin.lon_deg, spec.origin.h_m)
    a = sc.area
    try:
        return Terrain.from_dem(
            dem,
            origin,
            x_range_m=(a.x_min, a.x_max),
            y_range_m=(a.y_min, a.y_max),
            resolution_m=spec.resolution_m,
            margin_m=spec.margin_m,
        )
    except ValueError as exc:
        raise ScenarioError(f"terrain: {exc}") from None


def check_against_terrain(sc: Scenario, terrain: "Terrain") -> None:
    """Check that every UAV starts at least ``d_TIN`` above the real terrain and under the
    ceiling, and that the stations have a terrain height; :class:`ScenarioError` otherwise."""
    d_tin = sc.safety.d_tin_m
    for i, u in enumerate(sc.uavs):
        x, y, z = u.start_m
        g = float(terrain.height(np.array(x), np.array(y)))
        if z < g:
            raise ScenarioError(f"uavs[{i}] ({u.name!r}) starts below ground: z = {z} m, ground {g:.1f} m")
        if z < g + d_tin:
            raise ScenarioError(
                f"uavs[{i}] ({u.name!r}) starts {z - g:.1f} m above ground, less than "
                f"safety.d_tin_m = {d_tin} m"
            )
        if g + d_tin > sc.area.z_max:
            raise ScenarioError(
                f"uavs[{i}] ({u.name!r}): ground {g:.1f} m + d_TIN leaves no room under area.z_max"
            )
    for st, label in ((sc.base, "base"), (sc.target, "target")):
        x, y = st.position_m
        g = float(terrain.height(np.array(x), np.array(y)))
        if not math.isfinite(g):
            raise ScenarioError(f"{label} station {st.name!r}: no terrain height at ({x}, {y})")
    _warn_low_ceiling(sc, terrain)


def _warn_low_ceiling(sc: Scenario, terrain: "Terrain") -> None:
    """Warn (:class:`ScenarioWarning`) when ``area.z_max`` lies below the highest terrain of the area
    plus ``d_TIN``: there the MILP's clearance (41) cannot be met and a UAV cannot pass."""
    a = sc.area
    ix = (terrain.x_m >= a.x_min) & (terrain.x_m <= a.x_max)
    iy = (terrain.y_m >= a.y_min) & (terrain.y_m <= a.y_max)
    if not (ix.any() and iy.any()):
        return
    top = float(np.max(terrain.elevation_m[np.ix_(iy, ix)]))
    d_tin = sc.safety.d_tin_m
    if a.z_max < top + d_tin:
        where = "below the highest terrain" if a.z_max < top else "below the highest terrain + safety.d_tin_m"
        warnings.warn(
            f"scenario {sc.name!r}: area.z_max = {a.z_max:g} m is {where} of the area ({top:.1f} m + "
            f"{d_tin:g} m): no UAV can fly over that terrain",
            ScenarioWarning,
            stacklevel=3,
        )


def scenario_from_dict(data: dict[str, Any], *, source_dir: str | Path | None = None) -> Scenario:
    """Validate plain data into a :class:`Scenario`; errors become :class:`ScenarioError`
    listing every field that failed and why. ``source_dir``: the folder relative DEM paths are
    resolved against (it overrides a ``source_dir`` in ``data``)."""
    payload = {**data, "source_dir": str(source_dir)} if isinstance(data, dict) and source_dir is not None else data
    return validate_spec(Scenario, payload, title="invalid scenario", error=ScenarioError, root="(scenario)")


def load_scenario(path: str | Path, *, check_terrain: bool = True) -> Scenario:
    """Load and validate a scenario YAML file.

    Args:
        path: the YAML file.
        check_terrain: also build the terrain and check the stations and starts against it.

    Raises:
        ScenarioError: unreadable or malformed YAML, unknown keys, or a rule broken; the message
            names the file, the field and the reason.
    """
    path = Path(path)
    data = read_yaml(path, what="scenario file", error=ScenarioError)
    try:
        sc = scenario_from_dict(data, source_dir=path.parent.resolve())
        if check_terrain:
            check_against_terrain(sc, build_terrain(sc))
    except ScenarioError as exc:
        raise ScenarioError(f"{path}: {exc}") from None
    return sc


def station_antennas_m(sc: Scenario, terrain: "Terrain") -> np.ndarray:
    """``(2, 3)`` antenna positions of base and target, metres: ground height + mast."""
    out = np.zeros((2, 3))
    for k, st in enumerate((sc.base, sc.target)):
        x, y = st.position_m
        out[k] = (x, y, float(terrain.height(np.array(x), np.array(y))) + st.antenna_height_m)
    return out
def scenario_fingerprint(scenario: "Scenario | dict[str, Any]") -> str:
    """A short hash (16 hex digits) of a scenario's data (:meth:`Scenario.to_dict`, or that dict):
    equal for equal scenarios, different when any field differs."""
    data = scenario.to_dict() if isinstance(scenario, Scenario) else scenario
    text = json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=True)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:16]


def default_scenario_path() -> Path:
    """The paper's section V scenario shipped with the package (``configs/paper.yaml`` links here)."""
    return Path(__file__).resolve().parents[1] / "data" / "scenarios" / "paper.yaml"


def default_scenario() -> Scenario:
    """The paper's section V scenario on the embedded terrain, validated against it."""
    return load_scenario(default_scenario_path())
