"""The paper's figures for a :class:`~baselines.plan.Plan`: Fig. 5 (paths as R shrinks), Fig. 6 (a)-(d)
(speeds, connectivity, hop distances against R, altitude over terrain) and a convergence plot.

Every function returns a :class:`matplotlib.figure.Figure` built without pyplot (no global state,
Agg canvas); :func:`write_figures` writes them as PNG files, each to a temporary name first and then
renamed, so a failure never leaves a half-written image.

Time axes are mission time ``(step_offset + i) dt`` in seconds. Hops are labelled by their nodes:
0 is the base, ``1..n_p`` the UAVs in chain order, ``n_p + 1`` the target.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Sequence

import numpy as np

from envs.core.chain import directed_hops

from envs.core.fileio import write_atomic
from envs.mission.world import World, as_world

if TYPE_CHECKING:  # pragma: no cover
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    from envs.scenario.model import Scenario

    from .plan import Plan

__all__ = [
    "fig5_paths",
    "fig6a_speed",
    "fig6b_connectivity",
    "fig6c_distances",
    "fig6d_altitude",
    "fig_convergence",
    "write_figures",
    "FIGURE_FILES",
]

FIGURE_FILES = {
    "fig5": "fig5_paths.png",
    "fig6a": "fig6a_speed.png",
    "fig6b": "fig6b_connectivity.png",
    "fig6c": "fig6c_distances.png",
    "fig6d": "fig6d_altitude.png",
    "convergence": "convergence.png",
}

_UAV_COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:purple", "tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def _figure(w: float, h: float) -> "Figure":
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(w, h), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _times(plan: "Plan", n_points: int, first: int = 0) -> np.ndarray:
    return (plan.step_offset + first + np.arange(n_points)) * plan.dt_s


def _nodes(plan: "Plan", world: "World", positions: np.ndarray) -> np.ndarray:
    """``(T, n_p + 2, 3)`` base, UAVs, target at steps 1..T."""
    st = world.stations_m
    p = positions[1:]
    t = p.shape[0]
    return np.concatenate((np.broadcast_to(st[0], (t, 1, 3)), p, np.broadcast_to(st[1], (t, 1, 3))), axis=1)


# --------------------------------------------------------------------------------------------
# Fig. 5
# --------------------------------------------------------------------------------------------


def _background(ax: "Axes", world: "World", *, tin: bool = True) -> None:
    """Terrain hillshade and contours, TIN, area, no-fly boxes, stations, UAV starts (km)."""
    from matplotlib.patches import Rectangle

    terrain = world.terrain
    x_km, y_km = terrain.x_m / 1e3, terrain.y_m / 1e3
    extent = (x_km[0], x_km[-1], y_km[0], y_km[-1])
    ax.imshow(terrain.hillshade(), origin="lower", extent=extent, cmap="gray", alpha=0.6, zorder=0)
    ax.imshow(terrain.elevation_m, origin="lower", extent=extent, cmap="terrain", alpha=0.35, zorder=1)
    cs = ax.contour(x_km, y_km, terrain.elevation_m, levels=8, colors="k", linewidths=0.25, zorder=2)
    ax.clabel(cs, fontsize=5, fmt="%.0f")
    if tin:
        t = world.tin
        v = t.vertices_m
        ax.triplot(v[:, 0] / 1e3, v[:, 1] / 1e3, t.triangles, color="0.35", lw=0.5, zorder=3)
    a = world.scenario.area
    ax.add_patch(Rectangle((a.x_min / 1e3, a.y_min / 1e3), (a.x_max - a.x_min) / 1e3, (a.y_max - a.y_min) / 1e3,
                           fill=False, ec="k", lw=0.8, ls="--", zorder=3))
    for b in world.scenario.no_fly:
        ax.add_patch(Rectangle((b.x_min / 1e3, b.y_min / 1e3), (b.x_max - b.x_min) / 1e3, (b.y_max - b.y_min) / 1e3,
                               fc="k", alpha=0.55, ec="k", zorder=4))
    st = world.stations_m
    ax.scatter(st[:, 0] / 1e3, st[:, 1] / 1e3, marker="D", s=45, c="k", zorder=6)
    s = world.scenario.starts_m
    ax.scatter(s[:, 0] / 1e3, s[:, 1] / 1e3, marker="D", s=22, c="tab:red", ec="k", lw=0.4, zorder=6)
    ax.set_xlim(a.x_min / 1e3, a.x_max / 1e3)
    ax.set_ylim(a.y_min / 1e3, a.y_max / 1e3)
    ax.set_aspect("equal")


def _pick_iterations(plan: "Plan", n_panels: int) -> list[int]:
    with_plan = [r.index for r in plan.history if r.has_plan]
    if not with_plan:
        return []
    if len(with_plan) <= n_panels:
        picks = with_plan
    else:
        idx = np.linspace(0, len(with_plan) - 1, n_panels).round().astype(int)
        picks = [with_plan[i] for i in idx]
    if plan.selected_iteration not in picks:
        picks[-1] = plan.selected_iteration
    return sorted(set(picks))


def _draw_paths(ax: "Axes", positions: np.ndarray, b_chain: np.ndarray, chain_itm: np.ndarray) -> None:
    n_p = positions.shape[1]
    for k in range(n_p):
        c = _UAV_COLOURS[k % len(_UAV_COLOURS)]
        xy = positions[:, k, :2] / 1e3
        ax.plot(xy[:, 0], xy[:, 1], "-", color=c, lw=1.4, zorder=7, label=f"uav_{k}")
        ax.plot(xy[1:, 0], xy[1:, 1], ".", color=c, ms=2.5, zorder=7)
        ok = (b_chain > 0) & chain_itm
        bad = (b_chain > 0) & ~chain_itm
        ax.plot(xy[1:][ok, 0], xy[1:][ok, 1], "o", mfc="none", mec="tab:green", ms=3, mew=0.5, zorder=8)
        ax.plot(xy[1:][bad, 0], xy[1:][bad, 1], "x", color="tab:red", ms=3, mew=0.6, zorder=8)


def fig5_paths(plan: "Plan", world: "World | Scenario", iterations: Sequence[int] | None = None) -> "Figure":
    """Fig. 5: top views of the planned paths at a few iterations (first, intermediate, final).

    Green circles: steps where the MILP claims the chain and ITM confirms it; red crosses: claimed
    but failing ITM. Black diamonds: base (lower right in the paper) and target; red diamonds: starts.
    """
    world = as_world(world)
    its = list(iterations) if iterations is not None else _pick_iterations(plan, 4)
    n = max(1, len(its))
    cols = 2 if n > 1 else 1
    rows = int(np.ceil(n / cols))
    fig = _figure(5.2 * cols, 4.9 * rows)
    recs = {r.index: r for r in plan.history}
    for j, it in enumerate(its):
        ax = fig.add_subplot(rows, cols, j + 1)
        _background(ax, world)
        r = recs[it]
        chain_itm = np.all(r.hop_up_itm, axis=0)
        _draw_paths(ax, r.positions_m, r.b_chain, chain_itm)
        rr = r.r_con_m
        ax.set_title(
            f"({chr(97 + j)}) iteration {it}: R in [{rr.min():.0f}, {rr.max():.0f}] m\n"
            f"J_ITM = {r.j_itm:.1f}, chain claimed {r.claimed_chain_steps} / ITM-verified {r.verified_chain_steps} steps",
            fontsize=8,
        )
        ax.set_xlabel("east [km]", fontsize=8)
        ax.set_ylabel("north [km]", fontsize=8)
        ax.tick_params(labelsize=7)
        if j == 0:
            ax.legend(loc="lower left", fontsize=6, framealpha=0.8)
    fig.suptitle(f"{plan.scenario_name}: paths as R_pqi shrinks ({plan.termination})", fontsize=10)
    return fig


# --------------------------------------------------------------------------------------------
# Fig. 6
# --------------------------------------------------------------------------------------------


def fig6a_speed(plan: "Plan", world: "World | Scenario") -> "Figure":
    """Fig. 6(a): ``V_approx`` (polyhedral, black) and ``|v|`` (blue) against ``V_min``, ``V_max`` (red)."""
    world = as_world(world)
    from envs.mission.cost import speed_approx
    from envs.core.polyhedral import direction_set

    v = plan.velocities_mps
    n_p = v.shape[1]
    vmin, vmax = world.scenario.uav_array("v_min_mps"), world.scenario.uav_array("v_max_mps")
    va = speed_approx(v, vmin, direction_set(world.scenario.milp.d_vel))
    sp = np.linalg.norm(v, axis=2)
    t = _times(plan, v.shape[0])
    fig = _figure(7.0, 2.0 * n_p + 0.6)
    for k in range(n_p):
        ax = fig.add_subplot(n_p, 1, k + 1)
        ax.step(t, va[:, k], where="post", color="k", lw=1.0, label="V_approx (polyhedral)")
        ax.step(t, sp[:, k], where="post", color="tab:blue", lw=1.0, label="|v| (Euclidean)")
        ax.axhline(vmin[k], color="tab:red", lw=0.8, ls="--", label="V_min, V_max")
        ax.axhline(vmax[k], color="tab:red", lw=0.8, ls="--")
        ax.set_ylabel(f"uav_{k} [m/s]", fontsize=8)
        ax.set_ylim(0, max(vmax[k], float(sp[:, k].max())) * 1.12)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=6, loc="lower right", ncol=3)
    ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle("(a) speed: V_approx and |v| against the bounds (20)", fontsize=9)
    return fig


def fig6b_connectivity(plan: "Plan", world: "World | Scenario") -> "Figure":
    """Fig. 6(b): ``b~`` per undirected hop (dashed: towards the target, dotted: back), the ITM
    verdict of each direction, and ``b_chain`` with the ITM chain (bottom)."""
    world = as_world(world)
    n_p = plan.n_uavs
    hops = directed_hops(n_p)
    t = _times(plan, plan.n_steps, first=1)
    fig = _figure(7.0, 1.25 * (n_p + 2) + 0.6)
    rows = n_p + 2
    for h in range(n_p + 1):
        ax = fig.add_subplot(rows, 1, h + 1)
        f, r = 2 * h, 2 * h + 1
        ax.step(t, plan.b_con[f], where="mid", ls="--", color="k", lw=1.0, label=f"b~ {hops[f][0]}->{hops[f][1]}")
        ax.step(t, plan.b_con[r] * 0.94, where="mid", ls=":", color="k", lw=1.2, label=f"b~ {hops[r][0]}->{hops[r][1]}")
        ax.plot(t, plan.hop_up_itm[f] * 1.08 - 0.04, "^", color="tab:green", ms=2.5, label="ITM up (fwd)")
        ax.plot(t, plan.hop_up_itm[r] * 1.02 - 0.02, "v", color="tab:purple", ms=2.5, label="ITM up (rev)")
        ax.set_ylim(-0.2, 1.2)
        ax.set_yticks([0, 1])
        ax.set_ylabel(f"hop {h}-{h + 1}", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=5, loc="center right", ncol=2)
    ax = fig.add_subplot(rows, 1, rows)
    chain_itm = np.all(plan.hop_up_itm, axis=0)
    ax.step(t, plan.b_chain, where="mid", color="k", lw=1.2, label="b_chain (MILP)")
    ax.plot(t, chain_itm * 1.05 - 0.025, "s", color="tab:green", ms=2.5, label="chain up (ITM)")
    ax.set_ylim(-0.2, 1.2)
    ax.set_yticks([0, 1])
    ax.set_ylabel("chain", fontsize=8)
    ax.set_xlabel("time [s]", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.legend(fontsize=6, loc="center right")
    # a spacer so rows = n_p + 2 (paper: one row per undirected hop, then the chain)
    fig.suptitle("(b) connectivity b~ per directed hop, ITM verdict, and b_chain", fontsize=9)
    return fig


def fig6c_distances(plan: "Plan", world: "World | Scenario") -> "Figure":
    """Fig. 6(c): hop distances (Euclidean, blue; polyhedral, cyan) against ``R`` of both directions
    (red dotted: towards the base, dashed: towards the target) and the initial radius (grey)."""
    world = as_world(world)
    n_p = plan.n_uavs
    nodes = _nodes(plan, world, plan.positions_m)
    t = _times(plan, plan.n_steps, first=1)
    from envs.core.polyhedral import direction_set, polyhedral_norm

    dirs = direction_set(world.scenario.milp.d_con)
    r0 = plan.history[0].r_con_m if plan.history else plan.r_con_m
    fig = _figure(7.0, 1.9 * (n_p + 1) + 0.6)
    for h in range(n_p + 1):
        ax = fig.add_subplot(n_p + 1, 1, h + 1)
        chi = nodes[:, h + 1] - nodes[:, h]
        ax.plot(t, np.linalg.norm(chi, axis=1), color="tab:blue", lw=1.2, label="||p_q - p_p||")
        ax.plot(t, polyhedral_norm(chi, dirs), color="tab:cyan", lw=0.8, label="N_con (MILP)")
        ax.plot(t, plan.r_con_m[2 * h + 1], color="tab:red", ls=":", lw=1.0, marker="v", ms=2.5, label=f"R {h + 1}->{h}")
        ax.plot(t, plan.r_con_m[2 * h], color="tab:red", ls="--", lw=0.7, marker="^", ms=2.5, label=f"R {h}->{h + 1}")
        ax.plot(t, r0[2 * h], color="0.6", lw=0.6, label="R initial")
        ax.set_ylabel(f"hop {h}-{h + 1} [m]", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=5, loc="upper right", ncol=3)
    ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle("(c) hop distances against the communication radii R_pqi", fontsize=9)
    return fig


def fig6d_altitude(plan: "Plan", world: "World | Scenario") -> "Figure":
    """Fig. 6(d): flight altitude (blue) over the real terrain below (black), the TIN below (grey),
    the d_TIN clearance over the TIN (red dashed, the MILP's floor (41)) and z_min / z_max (red)."""
    world = as_world(world)
    p = plan.positions_m
    n_p = p.shape[1]
    terrain = world.terrain
    tin = world.tin
    d_tin = world.scenario.safety.d_tin_m
    t = _times(plan, p.shape[0])
    fig = _figure(7.0, 2.1 * n_p + 0.6)
    for k in range(n_p):
        ax = fig.add_subplot(n_p, 1, k + 1)
        x, y = p[:, k, 0], p[:, k, 1]
        g = terrain.height(x, y)
        th = tin.height(x, y)
        ax.fill_between(t, 0, g, color="0.8", lw=0)
        ax.plot(t, g, color="k", lw=1.0, label="terrain below")
        ax.plot(t, th, color="0.45", lw=0.8, label="TIN below")
        ax.plot(t, th + d_tin, color="tab:red", ls="--", lw=0.9, label="TIN + d_TIN (41)")
        ax.axhline(world.scenario.area.z_max, color="tab:red", lw=0.8, label="z_max")
        ax.plot(t, p[:, k, 2], color="tab:blue", lw=1.3, label="altitude")
        clear = p[1:, k, 2] - g[1:]
        ax.set_ylabel(f"uav_{k} [m]", fontsize=8)
        ax.set_title(f"min clearance over the real terrain {clear.min():.1f} m (d_TIN = {d_tin:g} m)", fontsize=7)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=5, loc="lower right", ncol=3)
    ax.set_xlabel("time [s]", fontsize=8)
    fig.suptitle("(d) altitude over the terrain", fontsize=9)
    return fig


def fig_convergence(plan: "Plan") -> "Figure":
    """J per iteration (solver, under ITM, under the proxy) and the failing hops / chain steps."""
    recs = [r for r in plan.history if r.has_plan]
    fig = _figure(7.0, 5.0)
    ax = fig.add_subplot(2, 1, 1)
    if recs:
        it = [r.index for r in recs]
        ax.plot(it, [r.cost_solver.get("total", np.nan) for r in recs], "o-", ms=3, label="J (solver)")
        ax.plot(it, [r.j_itm for r in recs], "s-", ms=3, label="J under ITM")
        ax.plot(it, [r.j_proxy for r in recs], "^--", ms=3, lw=0.8, label="J under the proxy")
        ax.axvline(plan.selected_iteration, color="0.5", lw=0.8, ls=":", label="returned plan")
    ax.set_ylabel("J", fontsize=8)
    ax.legend(fontsize=6)
    ax.tick_params(labelsize=7)
    ax2 = fig.add_subplot(2, 1, 2)
    if recs:
        ax2.plot(it, [r.n_failing for r in recs], "o-", ms=3, color="tab:red", label="failing claimed hops")
        ax2.plot(it, [r.n_failing_chain for r in recs], "x--", ms=4, color="tab:red", lw=0.8, label="... at chain steps")
        ax2.plot(it, [r.claimed_chain_steps for r in recs], "s-", ms=3, color="k", label="chain steps claimed")
        ax2.plot(it, [r.verified_chain_steps for r in recs], "^-", ms=3, color="tab:green", label="chain steps ITM-verified")
    from matplotlib.ticker import MaxNLocator

    for a in (ax, ax2):
        a.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax2.set_xlabel("iteration", fontsize=8)
    ax2.set_ylabel("count", fontsize=8)
    ax2.legend(fontsize=6)
    ax2.tick_params(labelsize=7)
    fig.suptitle(f"convergence: {plan.termination}, {plan.n_iterations} iteration(s)", fontsize=9)
    return fig


# --------------------------------------------------------------------------------------------
# Writing
# --------------------------------------------------------------------------------------------


def _write_png(fig: "Figure", path: Path, dpi: int) -> None:
    write_atomic(path, lambda fh: fig.savefig(fh, dpi=dpi, format="png"))


def write_figures(plan: "Plan", world: "World | Scenario", out_dir: str | Path, *, dpi: int = 110) -> dict[str, Path]:
    """Render every figure and write it into ``out_dir`` (names in :data:`FIGURE_FILES`).

    All figures are rendered before the first file is written, so a rendering error writes none.
    Raises :class:`baselines.plan.PlanError` if the plan was not made for ``scenario``.
    """
    world = as_world(world)
    plan.check_scenario(world.scenario)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    figs = {
        "fig5": fig5_paths(plan, world),
        "fig6a": fig6a_speed(plan, world),
        "fig6b": fig6b_connectivity(plan, world),
        "fig6c": fig6c_distances(plan, world),
        "fig6d": fig6d_altitude(plan, world),
        "convergence": fig_convergence(plan),
    }
    # draw everything first (a rendering error surfaces here, before any file is replaced)
    for f in figs.values():
        f.canvas.draw()
    paths = {}
    for k, f in figs.items():
        p = out / FIGURE_FILES[k]
        _write_png(f, p, dpi)
        paths[k] = p
    return paths
