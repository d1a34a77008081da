"""A seeded generator of varied, valid scenarios.

:class:`ScenarioSampler` draws a terrain window from any shipped crop (sea and steep mountains,
high mountains with voids, coast and hills), base and target stations on land at a minimum
separation, 0-3 no-fly boxes, 1-6 UAVs with their starts, and radio settings within ranges.
Everything else (cost weights, MILP settings, penalties) comes from a template scenario, by
default the paper's, except the MILP's TIN settings (``SamplerConfig.tin``, by default
:class:`~envs.scenario.model.TINSpec`'s defaults). The same seed gives the same scenario, and every
sample passes the full validation of :mod:`envs.scenario.model`, terrain checks included.

Every sample also satisfies the planner's own terrain model at the start: each UAV starts at
``max(TIN, ground) + d_TIN + start_clearance_m`` (the TIN of the scenario's ``milp.tin``, built as
:attr:`envs.mission.world.World.tin` builds it), so every start is at or above ``TIN(x, y) + d_TIN``
and constraint (41) can hold from the first step; and the ceiling ``z_max`` lies
``ceiling_headroom_m`` above the TIN's highest vertex + ``d_TIN``, so there is room to fly over
the whole area. Start altitudes are drawn, never moved afterwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from envs.terrain.geodesy import Origin
from envs.scenario.model import (
    Scenario,
    ScenarioError,
    TINSpec,
    check_against_terrain,
    default_scenario,
    scenario_from_dict,
)
from envs.terrain.grid import Terrain
from envs.terrain.dem import DEM, embedded_crop_info, embedded_terrain_names, load_embedded_dem

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.placement import PlacementSettings
    from envs.terrain.tin import TIN

__all__ = ["SamplerConfig", "ScenarioSampler"]


@dataclass(frozen=True)
class SamplerConfig:
    """Ranges the sampler draws from (closed intervals unless said otherwise).

    Attributes:
        terrains: embedded crop names to draw from (default: all shipped crops).
        area_size_m: side of the square area, metres.
        n_uavs: number of UAVs; an int fixes it (an environment instance needs a fixed count).
        n_no_fly: number of no-fly boxes.
        no_fly_size_m: side lengths of no-fly boxes, metres.
        min_station_separation_fraction: base-target distance, as a fraction of the area side.
        mast_height_m: station antenna heights above ground, metres.
        start_clearance_m: UAV start altitude above ``max(TIN, ground) + d_TIN``, metres.
        ceiling_headroom_m: ``z_max`` above ``max TIN + d_TIN`` (the TIN's highest vertex), metres.
        tin: the MILP's TIN settings of every sample (None: the template's).
        f_mhz_choices: carrier frequencies, MHz.
        uav_tx_power_dbm, station_tx_power_dbm: transmit powers, dBm.
        max_tries: attempts per seed before giving up (each attempt is seeded from the seed).
        task: ``"any"``: every valid draw; ``"relay"``: only draws that pose the relay task
            (:func:`envs.mission.relay_task.relay_task_verdict`: chain down at the starts, direct
            link down, a placement held by step ``N / 2``), with the relay task's chain weight
            (:func:`envs.mission.relay_task.relay_chain_weight`). ``"any"`` is the default so that
            every stored config keeps its draws; relay suites say ``task: relay``.
        placement: settings of the placement search of the relay task (None: the defaults).
    """

    terrains: tuple[str, ...] | None = None
    area_size_m: tuple[float, float] = (5000.0, 9000.0)
    n_uavs: int | tuple[int, int] = (1, 6)
    n_no_fly: tuple[int, int] = (0, 3)
    no_fly_size_m: tuple[float, float] = (500.0, 1500.0)
    min_station_separation_fraction: float = 0.55
    mast_height_m: tuple[float, float] = (5.0, 30.0)
    start_clearance_m: tuple[float, float] = (20.0, 150.0)
    ceiling_headroom_m: tuple[float, float] = (150.0, 400.0)
    f_mhz_choices: tuple[float, ...] = (433.0, 915.0, 1280.0, 2400.0)
    tin: TINSpec | None = field(default_factory=TINSpec)
    uav_tx_power_dbm: tuple[float, float] = (20.0, 30.0)
    station_tx_power_dbm: tuple[float, float] = (30.0, 40.0)
    max_tries: int = 50
    task: Literal["any", "relay"] = "any"
    placement: "PlacementSettings | None" = None

    def __post_init__(self) -> None:
        if self.task not in ("any", "relay"):
            raise ValueError(f"SamplerConfig.task must be 'any' or 'relay', got {self.task!r}")
        if not isinstance(self.max_tries, int) or isinstance(self.max_tries, bool) or self.max_tries < 1:
            raise ValueError(f"SamplerConfig.max_tries must be a positive integer, got {self.max_tries!r}")
        for name in ("area_size_m", "n_no_fly", "no_fly_size_m", "mast_height_m", "start_clearance_m",
                     "ceiling_headroom_m", "uav_tx_power_dbm", "station_tx_power_dbm"):
            lo, hi = getattr(self, name)
            if lo > hi:
                raise ValueError(f"SamplerConfig.{name}: lower bound {lo} above upper bound {hi}")
        n = (self.n_uavs, self.n_uavs) if isinstance(self.n_uavs, int) else self.n_uavs
        if not 1 <= n[0] <= n[1] <= 16:
            raise ValueError(f"SamplerConfig.n_uavs must lie in 1..16, got {self.n_uavs}")
        if not 0.0 < self.min_station_separation_fraction < 1.4:
            raise ValueError("SamplerConfig.min_station_separation_fraction must lie in (0, 1.4)")
        if not self.f_mhz_choices:
            raise ValueError("SamplerConfig.f_mhz_choices must not be empty")


@dataclass
class ScenarioSampler:
    """Draws valid scenarios from a seed: ``ScenarioSampler().sample(seed)``.

    The sampler keeps the DEMs it has loaded (per instance) so that repeated draws are fast.
    """

    config: SamplerConfig = field(default_factory=SamplerConfig)
    template: Scenario | None = None
    _dems: dict[str, DEM] = field(default_factory=dict, repr=False)
    attempts: list[dict[str, Any]] = field(default_factory=list, repr=False)
    """Every attempt of this sampler: seed, attempt, terrain, f_mhz and outcome (``"accepted"``, a
    relay-task reason of :class:`~envs.mission.relay_task.RelayTaskVerdict`, or ``"invalid"``)."""

    def __post_init__(self) -> None:
        names = embedded_terrain_names()
        chosen = self.config.terrains or tuple(names)
        unknown = [t for t in chosen if t not in names]
        if unknown:
            raise ValueError(f"SamplerConfig.terrains: unknown embedded terrain(s) {unknown}; available {names}")
        self._names = tuple(chosen)

    def _template(self) -> Scenario:
        if self.template is None:
            self.template = default_scenario()
        return self.template

    def _dem(self, name: str) -> DEM:
        if name not in self._dems:
            self._dems[name] = load_embedded_dem(name)
        return self._dems[name]

    def sample(self, seed: int) -> Scenario:
        """A scenario drawn from ``seed`` (same seed, same scenario).

        Raises:
            ScenarioError: if no valid scenario was found in ``config.max_tries`` attempts (the
                ranges are then inconsistent, e.g. the ceiling cannot clear the terrain).
        """
        return self.sample_with_tin(seed)[0]

    def sample_with_tin(self, seed: int) -> tuple[Scenario, "TIN"]:
        """:meth:`sample` and the MILP's TIN its starts were drawn above (the TIN that
        :attr:`envs.mission.world.World.tin` builds for the scenario).

        Raises:
            ScenarioError: as :meth:`sample`.
        """
        root = np.random.SeedSequence(int(seed))
        last: Exception | str | None = None
        for attempt, child in enumerate(root.spawn(self.config.max_tries)):
            rng = np.random.default_rng(child)
            row: dict[str, Any] = {"seed": int(seed), "attempt": attempt, "terrain": None, "f_mhz": None}
            try:
                data, terrain, tin = self._draw(rng, seed, attempt)
                row.update(terrain=data["terrain"]["dem"].removeprefix("embedded:"),
                           f_mhz=float(data["radio"]["itm"]["f_mhz"]))
                sc = scenario_from_dict(data)
                check_against_terrain(sc, terrain)
            except (ScenarioError, _Reject) as exc:
                last = exc
                self.attempts.append({**row, "outcome": "invalid"})
                continue
            if self.config.task == "relay":
                sc, reason = self._relay_task(sc, data)
                if sc is None:
                    last = f"attempt {attempt} does not pose the relay task ({reason})"
                    self.attempts.append({**row, "outcome": reason})
                    continue
            self.attempts.append({**row, "outcome": "accepted"})
            return sc, tin
        raise ScenarioError(f"ScenarioSampler: no valid scenario for seed {seed} in "
                            f"{self.config.max_tries} attempts (last problem: {last})")

    def _relay_task(self, sc: Scenario, data: dict[str, Any]) -> tuple[Scenario | None, str]:
        """``sc`` with the relay task's chain weight when it poses the relay task, else None; and
        the verdict's reason."""
        from envs.mission.relay_task import relay_chain_weight, relay_task_verdict
        from envs.mission.world import World

        world = World(sc)
        verdict = relay_task_verdict(world, self.config.placement)
        if not verdict.ok:
            return None, verdict.reason
        gamma = relay_chain_weight(world.arrays, sc.milp.gamma_chain)
        data = {**data, "milp": {**data["milp"], "gamma_chain": gamma},
                "description": data["description"] + f", relay task (gamma_chain {gamma:g})"}
        return scenario_from_dict(data), verdict.reason

    def rejection_rates(self) -> list[dict[str, Any]]:
        """Per terrain and carrier: attempts, accepted, and the share of each outcome among the
        attempts (from :attr:`attempts`), sorted by terrain and carrier."""
        groups: dict[tuple[str, float], list[str]] = {}
        for row in self.attempts:
            if row["terrain"] is None:
                continue
            groups.setdefault((row["terrain"], row["f_mhz"]), []).append(row["outcome"])
        out = []
        for (terrain, f), outcomes in sorted(groups.items()):
            n = len(outcomes)
            kinds = sorted(set(outcomes))
            out.append({"terrain": terrain, "f_mhz": f, "attempts": n, "accepted": outcomes.count("accepted"),
                        **{f"share_{k}": outcomes.count(k) / n for k in kinds}})
        return out

    # ------------------------------------------------------------------ the draw
    def _draw(self, rng: np.random.Generator, seed: int, attempt: int) -> tuple[dict[str, Any], Terrain, "TIN"]:
        """One attempt: the scenario's data (for :func:`~envs.scenario.model.scenario_from_dict`),
        its terrain and the MILP's TIN. The draws are taken from ``rng`` in a fixed order (terrain
        window, stations, no-fly boxes, starts, ceiling and start altitudes, UAVs, stations' radios,
        ITM settings), so a seed fixes the scenario.

        Raises:
            _Reject: the attempt gave no valid scenario (the caller draws again).
        """
        cfg = self.config
        tpl = self._template()
        name, side, origin, terrain = self._draw_window(rng)
        b, t = self._draw_stations(rng, terrain, side)
        boxes = self._draw_no_fly(rng, side, (b, t))
        n_lo, n_hi = (cfg.n_uavs, cfg.n_uavs) if isinstance(cfg.n_uavs, int) else cfg.n_uavs
        starts_xy = self._start_positions(rng, int(rng.integers(n_lo, n_hi + 1)), b, side, boxes)
        tin_spec = cfg.tin if cfg.tin is not None else tpl.milp.tin
        tin = tin_spec.build(terrain, starts_xy_m=starts_xy, stations_xy_m=np.array([b, t]))
        z_max, starts = self._draw_altitudes(rng, terrain, tin, starts_xy, boxes)
        data = tpl.to_dict()
        data["name"] = f"sampled-{seed}"
        data["description"] = f"ScenarioSampler seed {seed} (attempt {attempt}) on {name}"
        data["uavs"] = self._draw_uavs(rng, starts)
        data["terrain"] = {"dem": f"embedded:{name}", "origin": {"lat_deg": origin.lat_deg, "lon_deg": origin.lon_deg,
                                                                  "h_m": 0.0},
                           "resolution_m": tpl.terrain.resolution_m, "margin_m": tpl.terrain.margin_m}
        data["area"] = {"x_min": 0.0, "x_max": side, "y_min": 0.0, "y_max": side, "z_min": 0.0,
                        "z_max": float(z_max)}
        for key, xy in (("base", b), ("target", t)):
            data[key] = self._draw_station_radio(rng, data[key], xy)
        data["no_fly"] = boxes
        data["milp"] = {**data["milp"], "tin": tin_spec.model_dump(mode="json")}
        data["radio"] = {**data["radio"], "itm": self._draw_itm(rng, data["radio"]["itm"])}
        return data, terrain, tin

    def _draw_window(self, rng: np.random.Generator) -> tuple[str, float, Origin, Terrain]:
        """The crop's name, the area's side (m), the origin and the terrain of a square area whose
        margin fits inside the crop (0.01 deg inset on every side).

        Raises:
            _Reject: the crop is too small for the drawn side.
        """
        tpl = self._template()
        name = self._names[int(rng.integers(len(self._names)))]
        info = embedded_crop_info(name)
        side = float(rng.uniform(*self.config.area_size_m))
        margin = tpl.terrain.margin_m
        lat_span = (side + 2 * margin) / 111_000.0
        lat_lo = info["lat_min_deg"] + margin / 111_000.0 + 0.01
        lat_hi = info["lat_max_deg"] - lat_span - 0.01
        if lat_hi <= lat_lo:
            raise _Reject(f"{name}: crop too small for a {side:.0f} m area")
        lat0 = float(rng.uniform(lat_lo, lat_hi))
        m_per_deg_lon = 111_320.0 * math.cos(math.radians(lat0 + lat_span))
        lon_span = (side + 2 * margin) / m_per_deg_lon
        lon_lo = info["lon_min_deg"] + margin / m_per_deg_lon + 0.01
        lon_hi = info["lon_max_deg"] - lon_span - 0.01
        if lon_hi <= lon_lo:
            raise _Reject(f"{name}: crop too small for a {side:.0f} m area")
        lon0 = float(rng.uniform(lon_lo, lon_hi))
        origin = Origin(lat0, lon0, 0.0)
        terrain = Terrain.from_dem(self._dem(name), origin, x_range_m=(0.0, side), y_range_m=(0.0, side),
                                   resolution_m=tpl.terrain.resolution_m, margin_m=margin)
        return name, side, origin, terrain

    def _draw_stations(self, rng: np.random.Generator, terrain: Terrain, side: float) -> tuple[np.ndarray, np.ndarray]:
        """Base and target ``(2,)`` xy, m: on land (ground above 0.5 m), inside the middle 90 % of
        the area, at least ``min_station_separation_fraction x side`` apart (200 tries).

        Raises:
            _Reject: no such pair was found.
        """

        def ground(x: float, y: float) -> float:
            return float(terrain.height(np.array(x), np.array(y)))

        sep = self.config.min_station_separation_fraction * side
        for _ in range(200):
            b = rng.uniform(0.05 * side, 0.95 * side, size=2)
            t = rng.uniform(0.05 * side, 0.95 * side, size=2)
            if np.linalg.norm(b - t) >= sep and ground(*b) > 0.5 and ground(*t) > 0.5:
                return b, t
        raise _Reject("no land for the stations at the required separation")

    def _draw_no_fly(self, rng: np.random.Generator, side: float,
                     stations_xy: tuple[np.ndarray, np.ndarray]) -> list[dict[str, float]]:
        """No-fly boxes (model fields, m; ``z_max`` is set with the ceiling) that keep 200 m clear
        of both stations; a box that finds no such place in 100 tries is left out."""
        cfg = self.config
        n_o = int(rng.integers(cfg.n_no_fly[0], cfg.n_no_fly[1] + 1))
        boxes: list[dict[str, float]] = []
        for _ in range(n_o):
            for _ in range(100):
                w, h = rng.uniform(*cfg.no_fly_size_m, size=2)
                x0, y0 = rng.uniform(0.0, side - w), rng.uniform(0.0, side - h)
                box = {"x_min": float(x0), "x_max": float(x0 + w), "y_min": float(y0), "y_max": float(y0 + h),
                       "z_min": 0.0}
                if not any(_near_box(p, box, 200.0) for p in stations_xy):
                    boxes.append(box)
                    break
        return boxes

    def _draw_altitudes(self, rng: np.random.Generator, terrain: Terrain, tin: "TIN", starts_xy: np.ndarray,
                        boxes: list[dict[str, float]]) -> tuple[float, list[np.ndarray]]:
        """The ceiling ``z_max`` (m, an integer: ``ceiling_headroom_m`` above the TIN's highest
        vertex + ``d_TIN``, also every box's top, written into ``boxes``) and the ``(3,)`` starts,
        each ``start_clearance_m`` above ``max(TIN, ground) + d_TIN`` and at most ``z_max - 1``.

        Raises:
            _Reject: a start has no room between ``max(TIN, ground) + d_TIN`` and the ceiling.
        """
        d_tin = self._template().safety.d_tin_m
        z_max = math.ceil(float(tin.vertices_m[:, 2].max()) + d_tin + rng.uniform(*self.config.ceiling_headroom_m))
        for box in boxes:
            box["z_max"] = float(z_max)
        floor = np.maximum(tin.height(starts_xy[:, 0], starts_xy[:, 1]), terrain.height(starts_xy[:, 0], starts_xy[:, 1]))
        z = np.minimum(floor + d_tin + rng.uniform(*self.config.start_clearance_m, size=len(starts_xy)), z_max - 1.0)
        if np.any(z < floor + d_tin):
            raise _Reject("a start has no room between TIN + d_TIN and the ceiling")
        return z_max, [np.array([x, y, zz]) for (x, y), zz in zip(starts_xy, z)]

    def _draw_uavs(self, rng: np.random.Generator, starts: list[np.ndarray]) -> list[dict[str, Any]]:
        """One UAV's model fields per start: the template's, with ``V_max`` in 20..35 m/s,
        ``V_min`` in 4..8 m/s, the cruise speed in ``max(V_min, 0.6 V_max)..0.9 V_max`` and the
        transmit power in ``uav_tx_power_dbm``."""
        tpl_uav = self._template().uavs[0].model_dump(mode="json")
        uavs = []
        for k, p in enumerate(starts):
            v_max = float(rng.uniform(20.0, 35.0))
            v_min = float(rng.uniform(4.0, 8.0))
            v_cruise = float(rng.uniform(max(v_min, 0.6 * v_max), 0.9 * v_max))
            u = dict(tpl_uav)
            u.update(
                name=f"uav_{k}",
                start_m=[float(v) for v in p],
                v_min_mps=v_min,
                v_max_mps=v_max,
                v_cruise_mps=v_cruise,
                radio={**tpl_uav["radio"], "tx_power_dbm": float(rng.uniform(*self.config.uav_tx_power_dbm))},
            )
            uavs.append(u)
        return uavs

    def _draw_station_radio(self, rng: np.random.Generator, station: dict[str, Any], xy: np.ndarray) -> dict[str, Any]:
        """A station's model fields: the template's, at ``xy`` (m) with a mast height in
        ``mast_height_m`` and a transmit power in ``station_tx_power_dbm``."""
        st = dict(station)
        st["position_m"] = [float(xy[0]), float(xy[1])]
        st["antenna_height_m"] = float(rng.uniform(*self.config.mast_height_m))
        st["radio"] = {**st["radio"], "tx_power_dbm": float(rng.uniform(*self.config.station_tx_power_dbm))}
        return st

    def _draw_itm(self, rng: np.random.Generator, itm: dict[str, Any]) -> dict[str, Any]:
        """The template's ITM settings with a carrier from ``f_mhz_choices`` (MHz), a climate code
        1..7 and a surface refractivity ``N_0`` in 280..360 N-units."""
        out = dict(itm)
        out["f_mhz"] = float(self.config.f_mhz_choices[int(rng.integers(len(self.config.f_mhz_choices)))])
        out["climate"] = int(rng.integers(1, 8))
        out["n_0"] = float(rng.uniform(280.0, 360.0))
        return out

    def _start_positions(
        self, rng: np.random.Generator, n_p: int, base_xy: np.ndarray, side: float, boxes: list[dict[str, float]]
    ) -> np.ndarray:
        """``(n_p, 2)`` start positions scattered around the base: inside the area, 50 m clear of
        the no-fly boxes, and horizontally clear of each other's collision box (so that no start
        altitude can put two UAVs in collision)."""
        d_col = np.asarray(self._template().safety.collision_box_m)[:2]
        starts: list[np.ndarray] = []
        tries = 0
        while len(starts) < n_p:
            tries += 1
            if tries > 2000:
                raise _Reject("could not place the UAV starts")
            xy = base_xy + rng.normal(scale=0.2 * side, size=2)
            if not (0.0 <= xy[0] <= side and 0.0 <= xy[1] <= side):
                continue
            if any(_near_box(xy, box, 50.0) for box in boxes):
                continue
            if any(np.all(np.abs(xy - q) < d_col + 1.0) for q in starts):
                continue
            starts.append(xy)
        return np.array(starts)


class _Reject(Exception):
    """An attempt that did not give a valid scenario (the sampler tries again)."""


def _near_box(xy: np.ndarray, box: dict[str, float], pad_m: float) -> bool:
    return (box["x_min"] - pad_m < xy[0] < box["x_max"] + pad_m) and (box["y_min"] - pad_m < xy[1] < box["y_max"] + pad_m)
