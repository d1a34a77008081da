"""A top-view map of a scenario (terrain, stations, UAV starts, no-fly boxes), written as a PNG.

Rendering only: nothing here changes the scenario. Uses matplotlib's Agg backend through an
explicit ``Figure`` (no pyplot state).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from envs.core.fileio import write_atomic
from envs.mission.world import World, as_world

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes

    from envs.mission.placement import RelayPlacement
    from envs.scenario.model import Scenario

__all__ = ["draw_scenario", "write_scenario_map"]


def draw_scenario(ax: "Axes", world: "World | Scenario", *, tin: bool = False, placement: "RelayPlacement | None" = None) -> None:
    """Draw the scenario's terrain and features on ``ax`` (axes in km east / north); with
    ``placement`` (:func:`envs.mission.placement.relay_placement`) its relay points, their loiter
    circles and the chain through them."""
    world = as_world(world)
    scenario = world.scenario
    from matplotlib.patches import Rectangle

    terrain = world.terrain
    x_km, y_km = terrain.x_m / 1000.0, terrain.y_m / 1000.0
    extent = (x_km[0], x_km[-1], y_km[0], y_km[-1])
    ax.imshow(terrain.hillshade(), origin="lower", extent=extent, cmap="gray", alpha=0.55, zorder=0)
    im = ax.imshow(
        terrain.elevation_m, origin="lower", extent=extent, cmap="terrain", alpha=0.55, zorder=1
    )
    cs = ax.contour(x_km, y_km, terrain.elevation_m, levels=10, colors="k", linewidths=0.3, zorder=2)
    ax.clabel(cs, fontsize=6, fmt="%.0f")
    a = scenario.area
    ax.add_patch(
        Rectangle((a.x_min / 1e3, a.y_min / 1e3), (a.x_max - a.x_min) / 1e3, (a.y_max - a.y_min) / 1e3,
                  fill=False, ec="k", lw=1.2, ls="--", zorder=3, label="area (13)-(14)")
    )
    for j, b in enumerate(scenario.no_fly):
        ax.add_patch(
            Rectangle((b.x_min / 1e3, b.y_min / 1e3), (b.x_max - b.x_min) / 1e3, (b.y_max - b.y_min) / 1e3,
                      fc="k", alpha=0.35, ec="k", zorder=3, label="no-fly (16)-(19)" if j == 0 else None)
        )
    if tin:
        t = world.tin
        v = t.vertices_m
        ax.triplot(v[:, 0] / 1e3, v[:, 1] / 1e3, t.triangles, color="tab:blue", lw=0.6, zorder=4,
                   label=f"TIN ({t.n_vertices} v, {t.n_triangles} t)")
    st = world.stations_m
    ax.plot(*(st[[0, 1], :2].T / 1e3), color="tab:red", lw=0.8, ls=":", zorder=4, label="direct link")
    ax.scatter(st[:, 0] / 1e3, st[:, 1] / 1e3, marker="D", s=60, c="k", zorder=5, label="base / target")
    ax.annotate(scenario.base.name, st[0, :2] / 1e3, xytext=(4, 4), textcoords="offset points", fontsize=8)
    ax.annotate(scenario.target.name, st[1, :2] / 1e3, xytext=(4, 4), textcoords="offset points", fontsize=8)
    s = scenario.starts_m
    ax.scatter(s[:, 0] / 1e3, s[:, 1] / 1e3, marker="D", s=40, c="tab:red", zorder=5, label="UAV starts")
    for u, p in zip(scenario.uavs, s):
        ax.annotate(u.name, p[:2] / 1e3, xytext=(4, -10), textcoords="offset points", fontsize=7)
    if placement is not None and placement.found:
        _draw_placement(ax, world, placement)
    ax.set_xlabel("east [km]")
    ax.set_ylabel("north [km]")
    ax.set_aspect("equal")
    ax.figure.colorbar(im, ax=ax, shrink=0.8, label="elevation [m]")


def _draw_placement(ax: "Axes", world: World, placement: "RelayPlacement") -> None:
    from matplotlib.patches import Circle

    st = world.stations_m
    pos = placement.positions_m
    chain = [st[0, :2], *pos[:, :2], st[1, :2]]
    xs, ys = zip(*[p / 1e3 for p in chain])
    ax.plot(xs, ys, color="tab:green", lw=1.2, zorder=6, label=f"relay chain (held from step {placement.hold_step})")
    for k, (p, r) in enumerate(zip(pos, placement.loiter_radius_m)):
        ax.add_patch(Circle(p[:2] / 1e3, r / 1e3, fill=False, ec="tab:green", lw=1.0, zorder=6))
        ax.annotate(f"{k}: {p[2]:.0f} m", p[:2] / 1e3, xytext=(4, 4), textcoords="offset points", fontsize=7,
                    color="darkgreen")
    ax.scatter(pos[:, 0] / 1e3, pos[:, 1] / 1e3, marker="o", s=25, c="tab:green", zorder=7, label="relay placement")


def write_scenario_map(world: "World | Scenario", path: str | Path, *, tin: bool = True, dpi: int = 120,
                       placement: "RelayPlacement | None" = None) -> Path:
    """Write the scenario's map to ``path`` (PNG) and return the path (``placement``: drawn too).

    The file is written to a temporary name first and renamed, so a failure never leaves a
    half-written map behind.
    """
    from matplotlib.figure import Figure

    world = as_world(world)
    scenario = world.scenario
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig = Figure(figsize=(7.5, 6.5))
    ax = fig.add_subplot(1, 1, 1)
    draw_scenario(ax, world, tin=tin, placement=placement)
    o = scenario.terrain.origin
    lat = f"{abs(o.lat_deg):.4f} {'N' if o.lat_deg >= 0 else 'S'}"
    lon = f"{abs(o.lon_deg):.4f} {'E' if o.lon_deg >= 0 else 'W'}"
    ax.set_title(f"{scenario.name}: origin {lat}, {lon}", fontsize=10)
    ax.legend(loc="lower left", fontsize=7, framealpha=0.8)
    return write_atomic(path, lambda fh: fig.savefig(fh, dpi=dpi, bbox_inches="tight", format="png"))
