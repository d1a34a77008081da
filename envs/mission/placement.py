"""Relay placement: where over the terrain the fleet closes the ordered two-way chain under ITM,
how early it can hold it, and an upper bound on the chain-up steps of any flight (ours, not in
the paper; the paper's MILP judges hops by their length only).

:func:`relay_placement` classifies a scenario and searches a placement:

1. **Lattice.** ``grid_n x grid_n`` horizontal points over the area, inset by the loiter radius
   and ``area_margin_m``, each at ``len(altitude_fractions)`` altitudes between its floor (the
   highest real terrain under the loiter disc + ``d_TIN`` + ``clearance_margin_m``) and the ceiling
   (``z_max - ceiling_margin_m``). Points whose loiter disc comes within ``no_fly_margin_m`` of a
   no-fly box are dropped.
2. **Link graph.** ITM loss of every directed link between lattice points, and between each
   point and both stations, from the scenario's own link model. Links that the free-space bound
   below proves down are not evaluated (that prefilter never drops an up link).
3. **Layered search.** UAV ``k`` (chain order) may take point ``q`` when it can be on its loiter
   circle there by step ``h_k(q) = ceil(t / dt)``, ``t`` the straight-line distance to the circle
   at ``V_max`` (no-fly detours ignored, so it is a lower bound on the step). A dynamic programme
   over the layers ``base -> uav_1 -> ... -> uav_n -> target`` finds the placement whose latest
   hold step ``max_k h_k`` is smallest, and among those the largest worst-hop margin (both are
   bottleneck objectives, so two passes are exact on the lattice). Consecutive UAVs must be clear
   of each other's collision box grown by both loiter radii; a placement whose non-consecutive
   UAVs collide, or whose hops do not stay up all around the loiter circles (``circle_points``
   points on each circle, every pair of them, both directions), has the offending choice removed
   and the search runs again.

The result's ``hold_step`` is the earliest step at which the fleet can hold that placement, and
``positions_m`` the loiter centres (with their altitudes). It is a search on a lattice: a
placement off the lattice may close the chain earlier.

**Upper bound** (:func:`chain_bound`). ITM's loss is ``A_fs(d) + A`` with ``d`` the distance
along the ground (the horizontal distance) and ``A_fs`` free-space loss. ``A_ref >= 0``
(NTIA's ``lrprop`` clamps it), and at median time, location and situation (every deviate 0) the
variability leaves ``A = a_ref - V_med(d_e)``, compressed as ``A (29 - A) / (29 - 10 A)`` when
negative, which is increasing in ``A``. So ``loss >= A_fs(d) - allowance`` with ``allowance`` the
compressed largest ``V_med`` of the scenario's climate over every effective distance the area
admits (:func:`itm_allowance_db`). A directed hop ``p -> q`` can then be up only when the
horizontal distance is at most ``D_pq``, where ``A_fs(D_pq) - allowance = L_max_pq``; a hop needs
both directions, so ``D = min(D_pq, D_qp)``. At step ``i`` UAV ``k`` is within ``V_max_k i dt``
of its start (horizontally, since a 3-D move is at least its horizontal part), where
``V_max_k`` here is the largest Euclidean speed of the speed set, ``V_max / min_|u|=1 N(u)``
(:func:`max_speed_mps`: the polyhedral norm ``N`` is below the Euclidean one). For any two nodes
``a < b`` of the chain, the triangle inequality along the hops between them asks
``|s_a - s_b| - r_a - r_b <= sum D`` (stations: ``r = 0``). If this fails for some pair at step
``i``, no configuration reachable at step ``i`` has the chain up, and the radii only grow with
``i``. The bound is ``N - i_0 + 1`` with ``i_0`` the first step where every pair passes (0 when
none does). With non-median quantiles the allowance is not proved; ``bound_proved`` says so and
``settings.allowance_db`` is used.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field

from envs.core.chain import directed_hops
from envs.core.polyhedral import polyhedral_norm
from envs.core.spec import SpecModel

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.world import World

__all__ = [
    "PlacementSettings",
    "RelayPlacement",
    "ScenarioClass",
    "relay_placement",
    "start_links",
    "chain_bound",
    "itm_allowance_db",
    "free_space_reach_m",
    "max_speed_mps",
    "loiter_speed_mps",
    "loiter_radius_m",
    "circle_points_m",
]

ScenarioClass = Literal["chain_up_at_start", "needs_relays", "unreachable"]


class PlacementSettings(SpecModel):
    """Settings of :func:`relay_placement` (module docstring); distances in metres."""

    grid_n: int = Field(17, ge=2, le=64)
    """Lattice points per horizontal axis."""
    altitude_fractions: tuple[float, ...] = (1.0, 0.45)
    """Altitudes of each lattice point, as fractions of the way from its floor to the ceiling."""
    clearance_margin_m: float = Field(20.0, ge=0.0, le=1000.0)
    """Clearance above ``d_TIN`` over the highest real terrain under the loiter disc."""
    ceiling_margin_m: float = Field(10.0, ge=0.0, le=1000.0)
    """Distance kept below ``z_max``."""
    area_margin_m: float = Field(20.0, ge=0.0, le=1000.0)
    """Distance of the loiter circle from the area's sides."""
    no_fly_margin_m: float = Field(30.0, ge=0.0, le=1000.0)
    """Distance of the loiter disc from a no-fly box."""
    separation_margin_m: float = Field(10.0, ge=0.0, le=1000.0)
    """Added to the collision box between two UAVs' loiter circles."""
    steps_per_lap: int = Field(24, ge=3, le=360)
    """Loiter polygon vertices per lap (the placement flight's circle)."""
    circle_points: int = Field(8, ge=1, le=64)
    """Points of each loiter circle at which every hop is checked."""
    min_margin_db: float = Field(0.5, ge=0.0, le=60.0)
    """Worst-hop margin a placement must keep around the loiter circles, dB."""
    allowance_db: float = Field(20.0, ge=0.0, le=200.0)
    """ITM loss below free space assumed when the quantiles are not medians (unproved), dB."""
    max_repairs: int = Field(40, ge=0, le=1000)
    """Searches run again after removing a colliding or circle-refuted choice."""
    chunk_links: int = Field(20000, ge=100, le=10_000_000)
    """Links per ITM batch (memory: profiles of this many links at once)."""


@dataclass(frozen=True)
class RelayPlacement:
    """What :func:`relay_placement` found for one scenario.

    Attributes:
        scenario_class: ``"chain_up_at_start"``; ``"needs_relays"`` (chain down at the starts and a
            placement found that the fleet can hold within the mission); ``"unreachable"``.
        chain_up_at_start: the whole chain up under ITM at the start positions.
        direct_link_up: the base-target link up in both directions.
        found: a placement was found (``hold_step <= N``).
        positions_m: ``(n_p, 3)`` loiter centres and altitudes in chain order, metres (NaN when
            nothing was found).
        loiter_radius_m: ``(n_p,)`` the loiter circles' radii the placement was checked on, metres.
        hold_step: earliest step ``i`` (1..N) at which the fleet can hold it (None: not found).
        reach_s: ``(n_p,)`` time each UAV needs to its circle at ``V_max``, seconds (NaN: not found).
        hop_margin_db: ``(2 (n_p + 1),)`` worst margin of each directed hop around the circles, dB.
        worst_margin_db: the smallest of them, dB (NaN: not found).
        chain_bound_steps: upper bound on the chain-up steps of any flight (module docstring).
        bound_first_step: ``i_0`` of the bound (N + 1 when no step passes).
        bound_proved: the bound's allowance follows from ITM (median quantiles).
        allowance_db: ITM loss below free space the bound and the prefilter admit, dB.
        links_evaluated: directed ITM links evaluated.
        lattice_points: usable lattice points.
        repairs: searches run again.
        seconds: wall time of the search, seconds.
    """

    scenario_class: ScenarioClass
    chain_up_at_start: bool
    direct_link_up: bool
    found: bool
    positions_m: np.ndarray
    loiter_radius_m: np.ndarray
    hold_step: int | None
    reach_s: np.ndarray
    hop_margin_db: np.ndarray
    worst_margin_db: float
    chain_bound_steps: int
    bound_first_step: int
    bound_proved: bool
    allowance_db: float
    links_evaluated: int
    lattice_points: int
    repairs: int
    seconds: float
    n_steps: int

    @property
    def steps_at_placement(self) -> int:
        """Chain-up steps if the placement is held from ``hold_step`` to ``N`` (0: not found)."""
        return 0 if self.hold_step is None else self.n_steps - self.hold_step + 1

    def summary(self) -> str:
        """One line: class, hold step, worst margin, bound, links and time."""
        if self.found:
            where = f"placement held from step {self.hold_step} (worst hop {self.worst_margin_db:+.1f} dB)"
        else:
            where = "no placement found"
        return (f"{self.scenario_class}: {where}; direct link {'up' if self.direct_link_up else 'down'}; "
                f"chain-up bound {self.chain_bound_steps}/{self.n_steps} steps "
                f"({'proved' if self.bound_proved else 'assumed allowance'}); "
                f"{self.links_evaluated} ITM links, {self.seconds:.2f} s")


# --------------------------------------------------------------------------------------------
# Loiter circles (the placement flight's)
# --------------------------------------------------------------------------------------------


def loiter_speed_mps(v_min_mps: np.ndarray, v_max_mps: np.ndarray, alpha_vel: float, vel_dirs: np.ndarray,
                     rel_margin: float = 0.01) -> np.ndarray:
    """``(n_p,)`` slowest Euclidean speed inside the speed set (4)-(7), (20) in every horizontal
    direction: ``V_min / (alpha_vel min_u N(u))`` times ``1 + rel_margin``, at most ``V_max``, m/s."""
    ang = np.linspace(0.0, 2.0 * np.pi, 3601)
    u = np.stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)], axis=-1)
    n_min = float(np.min(polyhedral_norm(u, vel_dirs)))
    s = np.asarray(v_min_mps, dtype=np.float64) / (alpha_vel * n_min) * (1.0 + rel_margin)
    return np.minimum(s, np.asarray(v_max_mps, dtype=np.float64))


def loiter_radius_m(speed_mps: np.ndarray, dt_s: float, steps_per_lap: int) -> np.ndarray:
    """Radius of the regular ``steps_per_lap``-gon flown one vertex a step at ``speed_mps``, metres."""
    return np.asarray(speed_mps, dtype=np.float64) * dt_s / (2.0 * math.sin(math.pi / steps_per_lap))


def circle_points_m(centre_m: np.ndarray, radius_m: float, n: int) -> np.ndarray:
    """``(n, 3)`` points on the horizontal circle about ``centre_m`` ``(3,)`` (its altitude), metres."""
    a = 2.0 * np.pi * np.arange(n) / n
    c = np.asarray(centre_m, dtype=np.float64)
    return np.c_[c[0] + radius_m * np.cos(a), c[1] + radius_m * np.sin(a), np.full(n, c[2])]


# --------------------------------------------------------------------------------------------
# The free-space bound
# --------------------------------------------------------------------------------------------


def itm_allowance_db(world: "World") -> tuple[float, bool]:
    """How far ITM's loss can fall below free space over the ground distance in this scenario, dB,
    and whether that follows from ITM (module docstring: median quantiles), else the settings'
    assumed allowance applies (returned as NaN with False)."""
    from envs.radio import _itm_kernel as k

    itm = world.scenario.radio.itm
    if not (itm.time_pct == 50.0 and itm.location_pct == 50.0 and itm.situation_pct == 50.0):
        return math.nan, False
    ic = int(itm.climate) - 1
    lo, hi = world.arrays.area_lo[:2], world.arrays.area_hi[:2]
    d_max = float(np.hypot(*(hi - lo)))
    wave_number = float(itm.f_mhz) * k.WAVE_NUMBER_PER_MHZ
    d_ex_f = (575.7e12 / wave_number) ** (1.0 / 3.0)
    # d_e = 130 km d / d_ex with d_ex >= d_ex_f while d < d_ex; beyond, d_e = 130 km + d - d_ex.
    d_e_max = 130e3 * d_max / d_ex_f if d_max < d_ex_f else 130e3 + d_max
    d_e = np.linspace(0.0, d_e_max, 20001)
    c1, c2, x1, x2, x3 = k._CV1[ic], k._CV2[ic], k._YV1[ic], k._YV2[ic], k._YV3[ic]
    r = (d_e / x1) ** 2
    v_med = (c1 + c2 / (1.0 + ((d_e - x2) / x3) ** 2)) * r / (1.0 + r)
    # grid spacing times the curve's slope bound (|dc/dd_e| <= (|c1| + 2|c2|) / min(x1, x3)), plus 0.01 dB
    slack = (abs(c1) + 2.0 * abs(c2)) / min(x1, x3) * (d_e[1] - d_e[0]) + 0.01
    a = -(float(np.max(v_med)) + slack)
    if a >= 0.0:
        return 0.0, True
    return float(-(a * (29.0 - a) / (29.0 - 10.0 * a))), True


def free_space_reach_m(l_max_db: np.ndarray, f_mhz: float, allowance_db: float = 0.0) -> np.ndarray:
    """Longest ground distance at which a hop of budget ``l_max_db`` can be up: the ``D`` with
    ``A_fs(D) - allowance = L_max``, metres (same shape as ``l_max_db``)."""
    return 1000.0 * 10.0 ** ((np.asarray(l_max_db, dtype=np.float64) + allowance_db - 32.45
                              - 20.0 * math.log10(f_mhz)) / 20.0)


def max_speed_mps(v_max_mps: np.ndarray, vel_dirs: np.ndarray, rel_tol: float = 1e-6) -> np.ndarray:
    """``(n_p,)`` an upper bound on the Euclidean speed of any velocity of the speed set
    ``N(v) <= V_max (1 + rel_tol)``: ``V_max (1 + rel_tol) / min_u N(u)``, m/s. The minimum of ``N``
    over unit vectors is bounded below by its minimum over 20,000 near-uniform directions less their
    largest angular gap (``N`` is 1-Lipschitz: a maximum of unit-normal linear functions)."""
    n = 20000
    i = np.arange(n) + 0.5
    phi = np.arccos(1.0 - 2.0 * i / n)
    theta = np.pi * (1.0 + 5.0**0.5) * i
    u = np.stack([np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)], axis=-1)
    gap = 2.0 * math.sqrt(4.0 * math.pi / n)  # covering radius of the spiral, generously
    n_min = float(np.min(polyhedral_norm(u, vel_dirs))) - gap
    if n_min <= 0.0:
        raise ValueError("the speed set's directions do not bound every direction")
    return np.asarray(v_max_mps, dtype=np.float64) * (1.0 + rel_tol) / n_min


def chain_bound(world: "World", allowance_db: float) -> tuple[int, int]:
    """``(i_0, bound)``: the first step at which the free-space relaxation admits the chain, and
    ``N - i_0 + 1`` (0 when no step of the mission does; module docstring)."""
    w = world.arrays
    n_p, n_steps = w.n_uavs, w.n_steps
    lm = world.link_model
    reach = free_space_reach_m(lm.l_max_db, lm.f_mhz, allowance_db).reshape(n_p + 1, 2).min(axis=1)
    cum = np.concatenate([[0.0], np.cumsum(reach)])  # cum[b] - cum[a]: the hops between nodes a and b
    nodes = np.vstack([w.stations[0, :2], w.starts[:, :2], w.stations[1, :2]])
    speed = np.concatenate([[0.0], max_speed_mps(w.v_max, w.vel_dirs), [0.0]])
    a_idx, b_idx = np.triu_indices(n_p + 2, k=1)
    gap = np.linalg.norm(nodes[a_idx] - nodes[b_idx], axis=1) - (cum[b_idx] - cum[a_idx])
    closing = speed[a_idx] + speed[b_idx]  # m/s the pair can close by
    # step at which each pair first passes: gap - closing * i * dt <= 0
    need = np.zeros_like(gap)
    pos = gap > 0.0
    with np.errstate(divide="ignore"):
        need[pos] = np.where(closing[pos] > 0.0, np.ceil(gap[pos] / np.maximum(closing[pos], 1e-300) / w.dt_s - 1e-12),
                             np.inf)
    first = float(np.max(need)) if need.size else 0.0
    i0 = int(max(first, 1.0)) if math.isfinite(first) else n_steps + 1
    i0 = min(i0, n_steps + 1)
    return i0, max(0, n_steps - i0 + 1)


# --------------------------------------------------------------------------------------------
# The lattice and its links
# --------------------------------------------------------------------------------------------


def _lattice(world: "World", st: PlacementSettings, r_max: float) -> np.ndarray:
    """``(M, 3)`` usable lattice points (module docstring, step 1), metres."""
    w = world.arrays
    inset = r_max + st.area_margin_m
    lo, hi = w.area_lo[:2] + inset, w.area_hi[:2] - inset
    if np.any(hi <= lo):
        return np.zeros((0, 3))
    xs = np.linspace(lo[0], hi[0], st.grid_n)
    ys = np.linspace(lo[1], hi[1], st.grid_n)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    xy = np.c_[gx.ravel(), gy.ravel()]
    floor = _disc_max_height(world, xy, r_max + 20.0) + w.d_tin + st.clearance_margin_m
    top = float(w.area_hi[2]) - st.ceiling_margin_m
    pts = []
    for f in st.altitude_fractions:
        z = floor + f * (top - floor)
        pts.append(np.c_[xy, z][floor <= top])
    p = np.unique(np.round(np.vstack(pts), 6), axis=0) if pts else np.zeros((0, 3))
    if w.no_fly.size and len(p):
        pad = r_max + st.no_fly_margin_m
        b = w.no_fly
        hit = ((p[:, None, 0] > b[None, :, 0] - pad) & (p[:, None, 0] < b[None, :, 1] + pad)
               & (p[:, None, 1] > b[None, :, 2] - pad) & (p[:, None, 1] < b[None, :, 3] + pad)
               & (p[:, None, 2] > b[None, :, 4] - st.no_fly_margin_m) & (p[:, None, 2] < b[None, :, 5] + st.no_fly_margin_m))
        p = p[~hit.any(axis=1)]
    return p


def _disc_max_height(world: "World", xy: np.ndarray, r: float, step_m: float = 15.0) -> np.ndarray:
    """``(M,)`` highest real terrain within ``r`` metres of each ``xy`` ``(M, 2)``, metres."""
    k = max(1, int(math.ceil(r / step_m)))
    g = np.linspace(-r, r, 2 * k + 1)
    ox, oy = np.meshgrid(g, g)
    keep = ox**2 + oy**2 <= r * r + 1e-9
    ox, oy = ox[keep], oy[keep]
    h = world.terrain.height(xy[:, 0:1] + ox[None, :], xy[:, 1:2] + oy[None, :])
    return np.max(h, axis=1)


def _losses(world: "World", tx: np.ndarray, rx: np.ndarray, chunk: int) -> np.ndarray:
    """ITM loss ``(n,)`` of the directed links ``tx[k] -> rx[k]`` (both ``(n, 3)``), dB, in batches."""
    lm = world.link_model
    out = np.empty(len(tx))
    for s in range(0, len(tx), chunk):
        out[s:s + chunk] = lm.evaluate_pairs(tx[s:s + chunk], rx[s:s + chunk])[0]
    return out


@dataclass
class _Graph:
    """Losses between the lattice points and to the stations (inf: proved down, not evaluated)."""

    points: np.ndarray  # (M, 3)
    loss_pp: np.ndarray  # (M, M) point a -> point b
    loss_bp: np.ndarray  # (M,) base -> point
    loss_pb: np.ndarray  # (M,) point -> base
    loss_pt: np.ndarray  # (M,) point -> target
    loss_tp: np.ndarray  # (M,) target -> point
    links: int


def _link_graph(world: "World", pts: np.ndarray, d_reach_max: float, chunk: int) -> _Graph:
    w = world.arrays
    m = len(pts)
    loss_pp = np.full((m, m), np.inf)
    a, b = np.triu_indices(m, k=1)
    near = np.linalg.norm(pts[a, :2] - pts[b, :2], axis=1) <= d_reach_max
    a, b = a[near], b[near]
    links = 0
    if len(a):
        loss_pp[a, b] = _losses(world, pts[a], pts[b], chunk)
        loss_pp[b, a] = _losses(world, pts[b], pts[a], chunk)
        links += 2 * len(a)
    st = []
    for s in (0, 1):
        sta = np.broadcast_to(w.stations[s], pts.shape)
        ok = np.linalg.norm(pts[:, :2] - w.stations[s, :2], axis=1) <= d_reach_max
        to = np.full(m, np.inf)
        fro = np.full(m, np.inf)
        if ok.any():
            fro[ok] = _losses(world, sta[ok], pts[ok], chunk)
            to[ok] = _losses(world, pts[ok], sta[ok], chunk)
            links += 2 * int(ok.sum())
        st.append((fro, to))
    return _Graph(pts, loss_pp, st[0][0], st[0][1], st[1][1], st[1][0], links)


# --------------------------------------------------------------------------------------------
# The layered search
# --------------------------------------------------------------------------------------------


def _reach_steps(w, pts: np.ndarray, radius: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(n_p, M)`` time to each point's loiter circle at ``V_max`` (seconds) and hold step."""
    dh = np.maximum(np.linalg.norm(w.starts[:, None, :2] - pts[None, :, :2], axis=2) - radius[:, None], 0.0)
    dz = np.abs(w.starts[:, None, 2] - pts[None, :, 2])
    t = np.hypot(dh, dz) / w.v_max[:, None]
    return t, np.maximum(np.ceil(t / w.dt_s - 1e-9), 1.0)


def _margins(g: _Graph, l_max: np.ndarray, n_p: int) -> list[np.ndarray]:
    """Two-way margin (the smaller direction) of each layer's links, dB: ``[(M,) base-uav_1,
    (M, M) uav_k-uav_k+1 ..., (M,) uav_n-target]``."""
    out = [np.minimum(l_max[0] - g.loss_bp, l_max[1] - g.loss_pb)]
    for h in range(1, n_p):
        out.append(np.minimum(l_max[2 * h] - g.loss_pp, l_max[2 * h + 1] - g.loss_pp.T))
    out.append(np.minimum(l_max[2 * n_p] - g.loss_pt, l_max[2 * n_p + 1] - g.loss_tp))
    return out


def _search(marg: list[np.ndarray], allowed: np.ndarray, hold: np.ndarray, clear: np.ndarray,
            need_db: float) -> list[int] | None:
    """Point index per UAV of the placement with the smallest latest hold step, then the largest
    worst margin (module docstring, step 3); None when no chain closes.

    Args:
        marg: :func:`_margins`. allowed: ``(n_p, M)`` choices left. hold: ``(n_p, M)`` hold steps.
        clear: ``(M, M)`` consecutive UAVs at these two points are clear of each other.
        need_db: a link counts as up with at least this margin.
    """
    n_p, m = hold.shape
    up = [mg >= need_db for mg in marg]
    inf = np.inf

    def best_time() -> float:
        t = np.where(allowed[0] & up[0], hold[0], inf)
        for k in range(1, n_p):
            e = up[k] & clear
            t = np.maximum(np.where(e, t[:, None], inf).min(axis=0), np.where(allowed[k], hold[k], inf))
        return float(np.where(up[n_p], t, inf).min()) if m else inf

    t_star = best_time()
    if not math.isfinite(t_star):
        return None
    ok = allowed & (hold <= t_star)
    # max-min margin over the layers, with back pointers
    val = np.where(ok[0] & up[0], marg[0], -inf)
    back = []
    for k in range(1, n_p):
        e = up[k] & clear & ok[k][None, :]
        cand = np.where(e, np.minimum(val[:, None], marg[k]), -inf)
        arg = cand.argmax(axis=0)
        val = cand[arg, np.arange(m)]
        back.append(arg)
    final = np.where(up[n_p], np.minimum(val, marg[n_p]), -inf)
    last = int(final.argmax())
    if not math.isfinite(final[last]):
        return None
    path = [last]
    for arg in reversed(back):
        path.append(int(arg[path[-1]]))
    return path[::-1]


def _circle_margins(world: "World", centres: np.ndarray, radius: np.ndarray, n_circle: int,
                    chunk: int) -> np.ndarray:
    """``(n_hops,)`` worst margin of each directed hop over every pair of points on the two
    loiter circles (a station is its antenna), dB."""
    w = world.arrays
    lm = world.link_model
    n_p = w.n_uavs
    rings = [w.stations[0][None, :]]
    rings += [circle_points_m(centres[k], float(radius[k]), n_circle) for k in range(n_p)]
    rings.append(w.stations[1][None, :])
    out = np.empty(2 * (n_p + 1))
    for j, (p, q) in enumerate(directed_hops(n_p)):
        tx = np.repeat(rings[p], len(rings[q]), axis=0)
        rx = np.tile(rings[q], (len(rings[p]), 1))
        out[j] = float(lm.l_max_db[j] - _losses(world, tx, rx, chunk).max())
    return out


def _collisions(centres: np.ndarray, box: np.ndarray) -> list[tuple[int, int]]:
    """Pairs ``(a, b)``, ``a < b``, of UAVs whose grown collision boxes overlap."""
    out = []
    for a in range(len(centres)):
        for b in range(a + 1, len(centres)):
            if np.all(np.abs(centres[a] - centres[b]) < box):
                out.append((a, b))
    return out


def _search_with_repairs(world: "World", st: PlacementSettings, pts: np.ndarray, radius: np.ndarray,
                         marg: list[np.ndarray], allowed: np.ndarray, hold: np.ndarray, clear: np.ndarray,
                         box: np.ndarray) -> tuple[list[int] | None, np.ndarray, int, int]:
    """:func:`_search`, then the checks of the module docstring (step 3): a placement whose
    non-consecutive UAVs collide, or whose hops fail somewhere on the loiter circles, loses the
    offending choice (``allowed`` is changed in place) and the search runs again, at most
    ``st.max_repairs`` times. Returns (the path or None, its hops' worst margins around the circles
    (dB), the repairs made, the ITM links the circle checks evaluated)."""
    n_p = world.arrays.n_uavs
    hops = directed_hops(n_p)
    hop_margin = np.full(2 * (n_p + 1), np.nan)
    links = 0
    for repairs in range(st.max_repairs + 1):
        path = _search(marg, allowed, hold, clear, st.min_margin_db) if len(pts) else None
        if path is None:
            return None, hop_margin, repairs, links
        centres = pts[path]
        bad = _collisions(centres, box)
        if bad:
            allowed[bad[0][1], path[bad[0][1]]] = False  # the later UAV chooses again
            continue
        hop_margin = _circle_margins(world, centres, radius, st.circle_points, st.chunk_links)
        links += sum((1 if p in (0, n_p + 1) else st.circle_points) * (1 if q in (0, n_p + 1) else st.circle_points)
                     for p, q in hops)
        worst = int(np.argmin(hop_margin))
        if hop_margin[worst] >= st.min_margin_db:
            return path, hop_margin, repairs, links
        # remove the refuted link's UAV end (the later UAV of a UAV-UAV hop)
        p, q = hops[worst]
        k = min(p, q) if max(p, q) == n_p + 1 else max(p, q)
        allowed[k - 1, path[k - 1]] = False
    return None, np.full(2 * (n_p + 1), np.nan), st.max_repairs + 1, links


# --------------------------------------------------------------------------------------------
# The entry point
# --------------------------------------------------------------------------------------------


def start_links(world: "World") -> tuple[bool, bool]:
    """``(chain up under ITM at the starts, direct base-target link up both ways)`` of ``world``."""
    w, lm = world.arrays, world.link_model
    chain_up0 = bool(lm.evaluate(np.vstack([w.stations[0], w.starts, w.stations[1]])).chain_up[0])
    return chain_up0, bool(np.all(lm.station_link().up))


def relay_placement(world: "World", settings: PlacementSettings | None = None) -> RelayPlacement:
    """Classify ``world``'s scenario, search a relay placement and bound the chain-up steps
    (module docstring).

    Args:
        world: the scenario's :class:`~envs.mission.world.World` (its link model and arrays).
        settings: search settings (default :class:`PlacementSettings`).
    """
    t0 = time.perf_counter()
    st = settings or PlacementSettings()
    w = world.arrays
    lm = world.link_model
    n_p, n_steps = w.n_uavs, w.n_steps
    chain_up0, direct_up = start_links(world)
    allowance, proved = itm_allowance_db(world)
    if not proved:
        allowance = st.allowance_db
    i0, bound = chain_bound(world, allowance)

    speed = loiter_speed_mps(w.v_min, w.v_max, w.alpha_vel, w.vel_dirs)
    radius = loiter_radius_m(speed, w.dt_s, st.steps_per_lap)
    pts = _lattice(world, st, float(radius.max()))
    d_reach = float(free_space_reach_m(lm.l_max_db, lm.f_mhz, allowance).max())
    g = _link_graph(world, pts, d_reach, st.chunk_links)
    links = g.links
    reach_t, hold = _reach_steps(w, pts, radius)
    marg = _margins(g, lm.l_max_db, n_p)
    box = w.collision_box + 2.0 * float(radius.max()) + st.separation_margin_m
    clear = ~np.all(np.abs(pts[:, None, :] - pts[None, :, :]) < box, axis=2)
    allowed = np.ones((n_p, len(pts)), dtype=bool) & (hold <= n_steps)

    path, hop_margin, repairs, more = _search_with_repairs(world, st, pts, radius, marg, allowed, hold, clear, box)
    links += more
    found = path is not None
    if found:
        positions = pts[path].copy()
        hold_step = int(max(hold[k, path[k]] for k in range(n_p)))
        reach = np.array([reach_t[k, path[k]] for k in range(n_p)])
    else:
        positions = np.full((n_p, 3), np.nan)
        hold_step, reach = None, np.full(n_p, np.nan)
        hop_margin = np.full(2 * (n_p + 1), np.nan)
    cls: ScenarioClass = "chain_up_at_start" if chain_up0 else ("needs_relays" if found else "unreachable")
    for arr in (positions, radius, reach, hop_margin):
        arr.flags.writeable = False
    return RelayPlacement(
        scenario_class=cls,
        chain_up_at_start=chain_up0,
        direct_link_up=direct_up,
        found=found,
        positions_m=positions,
        loiter_radius_m=radius,
        hold_step=hold_step,
        reach_s=reach,
        hop_margin_db=hop_margin,
        worst_margin_db=float(np.min(hop_margin)) if found else math.nan,
        chain_bound_steps=bound,
        bound_first_step=i0,
        bound_proved=proved,
        allowance_db=float(allowance),
        links_evaluated=int(links),
        lattice_points=len(pts),
        repairs=repairs,
        seconds=time.perf_counter() - t0,
        n_steps=n_steps,
    )
