"""A constructive feasible plan, used as the first warm start: the solvers' own heuristics rarely
find a first plan for this MILP (the one-of-many binary groups are tied together by the dynamics),
so a feasible start is what lets a time-limited solve return a plan at all (bench/bench_milp.py).

The idea is the brief's: fly at (near) full speed until the hops are within R, then loiter at
minimum speed. Raw candidates:

1. loiter at the start (always feasible when the start is safe);
2. relay points from a small LP that trades drag (distance in the speed norm, which is what (3)
   charges) against the chain's arrival time, with every hop inside its polyhedral ball (linear)
   and each relay on a chosen side of every no-fly box (the best few face choices are tried),
   altitudes raised until the straight climb/descent clears the TIN; straight flights (all arriving
   together) or grid routes around the boxes; collisions repaired by departure delays;
3. altitude layers separated by ``d_z`` plus a margin (above all terrain when that fits, else from
   the ceiling down with the too-high terrain as an obstacle), shortest 8-connected grid paths
   around the no-fly boxes, to the LP relays or to relays equally spaced on the base-target segment.

Travel is at Euclidean ``0.98 V_max`` (the polyhedral norm never exceeds the Euclidean one and is at
least 0.86 of it for D = 8, far above V_min). Each raw plan is cut at its best step ("stop when the
chain is up"): from there every UAV loiters, back and forth by ``V_min dt`` along a horizontal
direction of the speed set (polyhedral speed exactly V_min), then the loiter is straightened into
a constant-velocity flight at V_min where that stays feasible (no acceleration cost). Every plan is
verified with :func:`baselines.milp.check.check_plan`. Finally the best few are polished: an LP with
their binaries fixed re-optimises the continuous part (:func:`baselines.milp.solve.polish_starts`).
The lowest J wins.

Cost: about 0.4 s without polish and 1 s with it at N = 50 (2 UAVs, 2-core machine), 3 s at N = 100.
The start must be safe (clear of terrain, boxes and the other UAVs' boxes); otherwise, or for an
infeasible instance, ``strict=True`` (default) raises :class:`ConstructiveError`.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.core.polyhedral import polyhedral_norm

from .check import PlanCheck, check_plan, direction_set, tin_height
from .instance import MILPInstance


__all__ = ["constructive_start", "ConstructiveError", "ConstructivePlan", "constructive_plan"]


class ConstructiveError(RuntimeError):
    """No variant of the constructive plan passes the checker."""


@dataclass
class ConstructivePlan:
    positions_m: np.ndarray  # (N+1, n_p, 3)
    velocities_mps: np.ndarray  # (N, n_p, 3)
    check: PlanCheck
    layers_m: np.ndarray  # (n_p,)
    relay_points_m: np.ndarray  # (n_p, 3)
    variant: str


def _cell_max_heights(inst: MILPInstance, lo: np.ndarray, nx: int, ny: int, cell: float) -> np.ndarray:
    """Max TIN height over every grid cell (5 x 5 samples per cell), memoised on the TIN per grid."""
    tin = inst.tin_data
    key = ("cell_max_heights", float(lo[0]), float(lo[1]), nx, ny, float(cell))
    hit = tin.memo.get(key)
    if hit is not None:
        return hit
    xc = lo[0] + (np.arange(nx) + 0.5) * cell
    yc = lo[1] + (np.arange(ny) + 0.5) * cell
    sm = (np.linspace(-0.5, 0.5, 5)) * cell
    X = xc[:, None, None, None] + sm[None, None, :, None]
    Y = yc[None, :, None, None] + sm[None, None, None, :]
    X, Y = np.broadcast_arrays(X, Y)
    h, inside = tin_height(tin, X.ravel(), Y.ravel())
    h = np.where(inside, h, np.inf).reshape(X.shape)
    hmax = h.max(axis=(2, 3))
    hmax.setflags(write=False)
    tin.memo[key] = hmax
    return hmax


class _Grid:
    """A 2-D occupancy grid over the area for one flight altitude."""

    def __init__(self, inst: MILPInstance, z: float, margin: float, cell: float):
        lo = inst.area_min_m[:2] + margin
        hi = inst.area_max_m[:2] - margin
        self.lo = lo
        self.cell = cell
        self.nx = max(2, int(math.floor((hi[0] - lo[0]) / cell)) + 1)
        self.ny = max(2, int(math.floor((hi[1] - lo[1]) / cell)) + 1)
        # cell centres at lo + (k + 0.5) cell, clipped into the area
        self.xc = np.minimum(lo[0] + (np.arange(self.nx) + 0.5) * cell, hi[0])
        self.yc = np.minimum(lo[1] + (np.arange(self.ny) + 0.5) * cell, hi[1])
        # terrain: max TIN height over the cell (+ margin) against the layer
        blocked = _cell_max_heights(inst, lo, self.nx, self.ny, cell) + inst.d_tin_m + margin > z
        # no-fly boxes whose height range meets the layer (with margin), inflated by margin + cell/2
        for box in inst.no_fly_m:
            if box[4] - margin <= z <= box[5] + margin:
                r = margin + 0.75 * cell
                bx = (self.xc >= box[0] - r) & (self.xc <= box[1] + r)
                by = (self.yc >= box[2] - r) & (self.yc <= box[3] + r)
                blocked |= bx[:, None] & by[None, :]
        self.blocked = blocked

    def index(self, xy: np.ndarray) -> tuple[int, int]:
        i = int(np.clip(round((xy[0] - self.lo[0]) / self.cell - 0.5), 0, self.nx - 1))
        j = int(np.clip(round((xy[1] - self.lo[1]) / self.cell - 0.5), 0, self.ny - 1))
        return i, j

    def centre(self, ij: tuple[int, int]) -> np.ndarray:
        return np.array([self.xc[ij[0]], self.yc[ij[1]]])

    def nearest_free(self, ij: tuple[int, int]) -> tuple[int, int] | None:
        if not self.blocked[ij]:
            return ij
        free = np.argwhere(~self.blocked)
        if free.size == 0:
            return None
        d = np.sum((free - np.array(ij)) ** 2, axis=1)
        k = int(np.argmin(d))
        return int(free[k, 0]), int(free[k, 1])

    def segment_free(self, a: np.ndarray, b: np.ndarray, allow: set[tuple[int, int]]) -> bool:
        L = float(np.linalg.norm(b - a))
        k = max(2, int(math.ceil(L / (0.25 * self.cell))) + 1)
        for t in np.linspace(0.0, 1.0, k):
            ij = self.index(a + t * (b - a))
            if self.blocked[ij] and ij not in allow:
                return False
        return True

    def path(self, start: tuple[int, int], goal: tuple[int, int]) -> list[tuple[int, int]] | None:
        """A* over the 8-connected grid; the start cell may be blocked (the UAV is there)."""
        if start == goal:
            return [start]
        openq: list = [(0.0, 0.0, start)]
        came: dict = {start: None}
        gbest = {start: 0.0}
        nb = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if di or dj]
        while openq:
            _, g, cur = heapq.heappop(openq)
            if cur == goal:
                out = [cur]
                while came[out[-1]] is not None:
                    out.append(came[out[-1]])
                return out[::-1]
            if g > gbest.get(cur, math.inf):
                continue
            for di, dj in nb:
                nxt = (cur[0] + di, cur[1] + dj)
                if not (0 <= nxt[0] < self.nx and 0 <= nxt[1] < self.ny) or self.blocked[nxt]:
                    continue
                if di and dj and (self.blocked[cur[0] + di, cur[1]] or self.blocked[cur[0], cur[1] + dj]):
                    continue  # no corner cutting
                ng = g + math.hypot(di, dj)
                if ng < gbest.get(nxt, math.inf):
                    gbest[nxt] = ng
                    came[nxt] = cur
                    hh = math.hypot(nxt[0] - goal[0], nxt[1] - goal[1])
                    heapq.heappush(openq, (ng + hh, ng, nxt))
        return None


def _smooth(grid: _Grid, pts: list[np.ndarray], allow: set[tuple[int, int]]) -> list[np.ndarray]:
    """Line-of-sight shortcutting of a polyline."""
    out = [pts[0]]
    k = 0
    while k < len(pts) - 1:
        j = len(pts) - 1
        while j > k + 1 and not grid.segment_free(pts[k], pts[j], allow):
            j -= 1
        out.append(pts[j])
        k = j
    return out


def _loiter_dir(inst: MILPInstance) -> np.ndarray:
    """A horizontal direction of the speed set (polyhedral norm exactly 1)."""
    xi = direction_set(inst.d_vel)
    k = int(np.argmin(np.abs(xi[:, 2]) * 10 - xi[:, 0]))
    return xi[k]


def _trajectory(
    inst: MILPInstance,
    q: int,
    waypoints: list[np.ndarray],
    delay_steps: int,
    delay_at: int,
    u: np.ndarray,
) -> np.ndarray:
    """Positions (N+1, 3) along ``waypoints``, each leg in equal steps of at most 0.98 V_max dt,
    loitering ``delay_steps`` at waypoint ``delay_at`` and at the end.

    Legs shorter than ``2.5 V_min dt`` have been merged away by the caller, so every travelling step
    is at least ``min(leg, 0.49 V_max dt)`` long: its polyhedral speed is well above V_min.
    The loiter alternates ``+u V_min`` and ``-u V_min`` (polyhedral speed exactly V_min).
    """
    n, dt = inst.n_steps, inst.dt_s
    vmax, vmin = float(inst.v_max_mps[q]), float(inst.v_min_mps[q])
    pos = [np.asarray(waypoints[0], dtype=float)]

    def loiter(count: int) -> None:
        base = pos[-1].copy()
        for k in range(count):
            pos.append(base + u * vmin * dt if k % 2 == 0 else base.copy())

    step = 0.98 * vmax * dt
    for w in range(len(waypoints)):
        if len(pos) > n:
            break
        if w == delay_at and delay_steps > 0:
            loiter(delay_steps + (delay_steps % 2))  # an even count ends where it started
        if w == len(waypoints) - 1:
            break
        a, b = pos[-1].copy(), np.asarray(waypoints[w + 1], dtype=float)
        L = float(np.linalg.norm(b - a))
        K = max(1, int(math.ceil(L / step - 1e-12)))
        for k in range(1, K + 1):
            pos.append(a + (b - a) * (k / K))
    if len(pos) < n + 1:
        loiter(n + 1 - len(pos))
    return np.array(pos[: n + 1])


def _merge_short_legs(wps: list[np.ndarray], min_leg: float) -> list[np.ndarray]:
    """Drop intermediate waypoints that make a leg shorter than ``min_leg``."""
    out = [wps[0]]
    for k in range(1, len(wps)):
        last = k == len(wps) - 1
        if np.linalg.norm(wps[k] - out[-1]) >= min_leg or last:
            if last and len(out) > 1 and np.linalg.norm(wps[k] - out[-1]) < min_leg:
                out[-1] = wps[k]  # replace the previous intermediate point by the goal
            else:
                out.append(wps[k])
    if len(out) == 2 and np.linalg.norm(out[1] - out[0]) < min_leg:
        return out[:1]  # already there: loiter only
    return out


def _p0_side(p0: np.ndarray, box: np.ndarray) -> int:
    """The face of a box that a point is farthest beyond: 0 x>=x_max, 1 x<=x_min, 2/3 y, 4/5 z."""
    sep = [p0[0] - box[1], box[0] - p0[0], p0[1] - box[3], box[2] - p0[1], p0[2] - box[5], box[4] - p0[2]]
    return int(np.argmax(sep))


def _lp_size(n_p: int) -> tuple[int, int, int]:
    """The relay LP's variable count and the index of its first ``d_k`` and of ``t``: the relay
    points ``r`` (``3 n_p``), the distances ``d`` (``n_p``), the arrival time ``t``."""
    return 3 * n_p + n_p + 1, 3 * n_p, 4 * n_p


def _lp_relay_rows(
    inst: MILPInstance,
    hop_margin: float,
    box_margin: float,
    sides: np.ndarray | None,
    pair_sep: dict[int, tuple[int, float]] | None,
) -> tuple[list[np.ndarray], list[float]]:
    """The rows ``A x <= b`` of the relay LP of :func:`_lp_relays`: per UAV the distance in the speed
    norm, the arrival time and the no-fly faces; the pair separations; the undirected hops."""
    n_p = inst.n_uav
    xi_c = direction_set(inst.d_con)
    xi_v = direction_set(inst.d_vel)
    nv, iD, iT = _lp_size(n_p)
    A, b = [], []
    for k in range(n_p):
        for x in xi_v:  # x . (r_k - p0_k) <= d_k
            row = np.zeros(nv)
            row[3 * k : 3 * k + 3] = x
            row[iD + k] = -1.0
            A.append(row)
            b.append(float(x @ inst.p0_m[k]))
        row = np.zeros(nv)  # d_k <= V_max_k t
        row[iD + k] = 1.0
        row[iT] = -float(inst.v_max_mps[k])
        A.append(row)
        b.append(0.0)
        for o, box in enumerate(inst.no_fly_m):
            sd = int(sides[k, o]) if sides is not None else _p0_side(inst.p0_m[k], box)
            axis, sign = sd // 2, (1.0 if sd % 2 == 0 else -1.0)
            bound = box[2 * axis + 1] if sign > 0 else box[2 * axis]
            row = np.zeros(nv)  # sign * (r_k,axis - bound) >= box_margin
            row[3 * k + axis] = -sign
            A.append(row)
            b.append(-sign * float(bound) - box_margin)
    for k, (axis, sign) in (pair_sep or {}).items():  # keep UAVs k, k+1 apart
        row = np.zeros(nv)  # sign (r_k - r_k+1)_axis >= d + margin
        row[3 * k + axis] = -sign
        row[3 * (k + 1) + axis] = sign
        A.append(row)
        b.append(-(float(inst.d_col_m[axis]) + box_margin))
    for h in range(n_p + 1):  # undirected hop (h, h + 1)
        R = float(np.min(inst.r_con_m[2 * h : 2 * h + 2])) - hop_margin
        for x in xi_c:
            row = np.zeros(nv)
            const = 0.0
            for node, sg in ((h, 1.0), (h + 1, -1.0)):
                st = inst.node_position(node)
                if st is not None:
                    const += sg * float(x @ st)
                else:
                    row[3 * (node - 1) : 3 * node] += sg * x
            A.append(row)
            b.append(R - const)
    return A, b


def _lp_relays(
    inst: MILPInstance,
    z_lo: np.ndarray,
    z_hi: np.ndarray,
    hop_margin: float,
    xy_margin: float,
    box_margin: float,
    sides: np.ndarray | None = None,
    pair_sep: dict[int, tuple[int, float]] | None = None,
) -> tuple[np.ndarray, float] | None:
    """Relay points that trade drag against chain time, by a small LP; ``(r, objective)`` or None.

    Minimise ``sum_k w_k d_k + (gamma / dt) t`` over relay points ``r_k``, where ``d_k >= N_vel(r_k -
    p0_k)`` (the distance in the speed norm, which is what (3) charges: ``w_k = 2 t_k Vc_k / dt`` per
    metre flown fast) and ``t >= d_k / V_max_k`` (arrival time, charged at gamma per step), subject
    to every undirected hop ``xi . (pos_a - pos_b) <= R - hop_margin`` (the polyhedral ball is
    linear; R = smallest radius of the hop over both directions and all steps), ``z_lo_k <= r_kz <=
    z_hi_k``, ``r_k`` beyond face ``sides[k, o]`` of no-fly box o (default: the face p0_k is beyond)
    and, for ``pair_sep[k] = (axis, sign)``, UAVs k and k+1 separated along that axis by the collision
    box plus margin.
    """
    from scipy.optimize import linprog

    n_p = inst.n_uav
    nv, iD, iT = _lp_size(n_p)
    A, b = _lp_relay_rows(inst, hop_margin, box_margin, sides, pair_sep)
    bounds = []
    for k in range(n_p):
        for j in range(2):
            bounds.append((float(inst.area_min_m[j]) + xy_margin, float(inst.area_max_m[j]) - xy_margin))
        bounds.append((float(z_lo[k]), float(z_hi[k])))
    bounds += [(0.0, None)] * n_p + [(0.0, None)]
    c = np.zeros(nv)
    c[iD : iD + n_p] = 2.0 * inst.t_p * inst.v_cruise_mps / inst.dt_s + 1e-6
    c[iT] = inst.gamma_chain / inst.dt_s + 1e-6
    try:
        res = linprog(c, A_ub=np.array(A), b_ub=np.array(b), bounds=bounds, method="highs")
    except ValueError:
        return None
    if res.status != 0:
        return None
    return res.x[: 3 * n_p].reshape(n_p, 3), float(res.fun)


def _side_choices(inst: MILPInstance, limit: int = 64) -> list[np.ndarray]:
    """Face choices (n_p, n_o) for the relay LP: the start's faces first, then the alternatives
    (vertical faces only when the box leaves room above or below it)."""
    n_p, n_o = inst.n_uav, inst.n_obstacles
    start = np.array([[_p0_side(inst.p0_m[k], inst.no_fly_m[o]) for o in range(n_o)] for k in range(n_p)], dtype=int).reshape(n_p, n_o)
    out = [start]
    if n_o == 0:
        return out
    faces = []
    for o in range(n_o):
        f = [0, 1, 2, 3]
        if inst.no_fly_m[o, 5] < inst.area_max_m[2] - 1.0:
            f.append(4)
        if inst.no_fly_m[o, 4] > inst.area_min_m[2] + 1.0:
            f.append(5)
        faces.append(f)
    per_pair = [faces[o] for _ in range(n_p) for o in range(n_o)]
    if int(np.prod([len(f) for f in per_pair])) <= limit:
        for combo in itertools.product(*per_pair):
            c = np.array(combo, dtype=int).reshape(n_p, n_o)
            if not np.array_equal(c, start):
                out.append(c)
    else:  # one UAV-box pair changed at a time
        for k in range(n_p):
            for o in range(n_o):
                for sd in faces[o]:
                    if sd != start[k, o]:
                        c = start.copy()
                        c[k, o] = sd
                        out.append(c)
    return out


def _lp_relays_best(inst, z_lo, z_hi, hop_margin, xy_margin, box_margin, clear_margin, n_best=3):
    """The best few LP relay sets over the face choices. For each of the best, the altitude floors
    are raised until the straight line from p0 clears the TIN, and UAVs whose relays are too close
    are separated (along the axis where they are already farthest apart), re-solving each time.
    Returns ``[(objective, relays, same_side_as_start)]``, best first."""
    first = []
    for k_c, sides in enumerate(_side_choices(inst)):
        res = _lp_relays(inst, z_lo, z_hi, hop_margin, xy_margin, box_margin, sides)
        if res is not None:
            first.append((res[1], k_c, sides))
    first.sort(key=lambda t: t[0])
    out = []
    dcol = np.maximum(inst.d_col_m, 1e-9)
    for _, k_c, sides in first[:n_best]:
        zl = np.array(z_lo, dtype=float)
        sep: dict[int, tuple[int, float]] = {}
        res = None
        for _ in range(6):
            res = _lp_relays(inst, zl, z_hi, hop_margin, xy_margin, box_margin, sides, sep)
            if res is None:
                break
            r = res[0]
            need = np.array([_clearing_altitude(inst, inst.p0_m[q], r[q, :2], clear_margin) for q in range(inst.n_uav)])
            changed = False
            if np.any(r[:, 2] < need - 1e-6):
                zl = np.minimum(np.maximum(zl, need), z_hi)
                changed = True
            for k in range(inst.n_uav - 1):
                d = r[k] - r[k + 1]
                if k not in sep and np.all(np.abs(d) < inst.d_col_m + box_margin):
                    axis = int(np.argmax(np.abs(d) / dcol))
                    sep[k] = (axis, 1.0 if d[axis] >= 0 else -1.0)
                    changed = True
            if not changed:
                break
        if res is not None:
            out.append((res[1], res[0], k_c == 0))
    out.sort(key=lambda t: t[0])
    return out


def _clearing_altitude(inst: MILPInstance, p0: np.ndarray, xy: np.ndarray, margin: float) -> float:
    """Lowest end altitude z such that the straight line from p0 to (xy, z) stays ``d_TIN + margin``
    above the TIN (sampled), given that p0 itself is clear."""
    t = np.linspace(0.05, 1.0, 40)
    pts = p0[None, :2] + t[:, None] * (np.asarray(xy)[None, :] - p0[None, :2])
    h, inside = tin_height(inst.tin_data, pts[:, 0], pts[:, 1])
    h = np.where(inside, h, np.nanmax(inst.tin_data.vertices_m[:, 2]))
    req = p0[2] + (h + inst.d_tin_m + margin - p0[2]) / t
    return float(max(np.max(req), float(inst.area_min_m[2]) + margin))


def _direct(inst: MILPInstance, relays: np.ndarray, u: np.ndarray, delays: list[int] | None = None) -> np.ndarray:
    """Straight flights to the relays, all arriving at the same step (speeds in the speed norm
    between 1.01 V_min and 0.98 V_max), then loitering; optional departure delays (loitering)."""
    n, dt, n_p = inst.n_steps, inst.dt_s, inst.n_uav
    xi = direction_set(inst.d_vel)
    D = np.array([float(polyhedral_norm(relays[q] - inst.p0_m[q], xi)) for q in range(n_p)])
    K = max(1, int(math.ceil(np.max(D / (0.98 * inst.v_max_mps * dt)) - 1e-12)))
    P = np.zeros((n + 1, n_p, 3))
    for q in range(n_p):
        vmin = float(inst.v_min_mps[q])
        Kq = min(K, int(math.floor(D[q] / (1.01 * vmin * dt)))) if vmin > 0 else K
        pos = [inst.p0_m[q].copy()]
        dq = int(delays[q]) if delays is not None else 0
        for k in range(dq + dq % 2):
            pos.append(inst.p0_m[q] + u * vmin * dt if k % 2 == 0 else inst.p0_m[q].copy())
        if Kq >= 1:
            for k in range(1, Kq + 1):
                pos.append(inst.p0_m[q] + (relays[q] - inst.p0_m[q]) * (k / Kq))
        base = pos[-1].copy()
        k = 0
        while len(pos) < n + 1:
            pos.append(base + u * vmin * dt if k % 2 == 0 else base.copy())
            k += 1
        P[:, q] = np.array(pos[: n + 1])
    return P


def _routes(inst, z_of, relay_xy, margin, cell, climb):
    """Waypoints per UAV (and the waypoint index where a departure delay is spent)."""
    routes, relays = [], np.zeros((inst.n_uav, 3))
    for q in range(inst.n_uav):
        z = float(z_of[q])
        grid = _Grid(inst, z, margin, cell)
        rxy = np.asarray(relay_xy[q], dtype=float)
        g_ij = grid.nearest_free(grid.index(rxy))
        if g_ij is None:
            return None
        if grid.blocked[grid.index(rxy)]:
            rxy = grid.centre(g_ij)
        p0 = inst.p0_m[q]
        s_ij = grid.index(p0[:2])
        cells = grid.path(s_ij, g_ij)
        if cells is None:
            return None
        pts = [p0[:2].copy()] + [grid.centre(c) for c in cells[1:-1]] + [rxy]
        pts = _smooth(grid, pts, allow={s_ij})
        horiz = [np.array([x, y, z]) for x, y in pts[1:]]
        if climb == "vertical":
            wps = [p0.copy(), np.array([p0[0], p0[1], z])] + horiz
        else:  # climb on the way to the first waypoint
            wps = [p0.copy()] + horiz if horiz else [p0.copy(), np.array([p0[0], p0[1], z])]
        wps = _merge_short_legs(wps, 2.5 * float(inst.v_min_mps[q]) * inst.dt_s)
        climbed = climb == "vertical" and len(wps) > 1 and np.allclose(wps[1][:2], p0[:2]) and abs(wps[1][2] - z) < 1e-9
        routes.append((wps, 1 if climbed else 0))
        relays[q] = [rxy[0], rxy[1], z]
    return routes, relays


def _loiter_from(inst: MILPInstance, P: np.ndarray, s: int, u: np.ndarray) -> np.ndarray:
    """Copy of P where every UAV stops at step s and loiters (+u, -u at V_min) from there."""
    out = P.copy()
    for q in range(inst.n_uav):
        d = u * float(inst.v_min_mps[q]) * inst.dt_s
        for k, i in enumerate(range(s + 1, inst.n_steps + 1)):
            out[i, q] = P[s, q] + (d if k % 2 == 0 else 0.0)
    return out


def _polish(
    instance: MILPInstance, inst: MILPInstance, plans: list[ConstructivePlan], max_candidates: int,
    model: Any = None,
) -> list[ConstructivePlan]:
    """LP polish (binaries fixed, continuous part re-optimised) of the best few distinct plans;
    a polished plan replaces its original only if the checker passes it and J drops.

    ``instance`` is the instance as given (the model tightens it itself), ``inst`` the tightened
    one the plans are checked against; ``model`` the MILP to polish in (None: a compact model of
    ``instance``, built here)."""
    from .model import build_model
    from .solve import polish_starts

    if model is None:
        model = build_model(instance, formulation="compact")
    order: list[int] = []
    seen: list[float] = []
    for k, pl in sorted(enumerate(plans), key=lambda t: t[1].check.objective):
        if len(order) >= max_candidates:
            break
        if any(abs(pl.check.objective - j) < 1e-6 for j in seen):
            continue  # the same plan reached by two routes
        seen.append(pl.check.objective)
        order.append(k)
    results = polish_starts(model, [model.start_values(plans[k].positions_m, plans[k].velocities_mps) for k in order])
    out = list(plans)
    for k, res in zip(order, results):
        if res is None:
            continue
        vals, _ = res
        pl = plans[k]
        P = np.empty_like(pl.positions_m)
        P[0] = inst.p0_m
        for i in range(1, inst.n_steps + 1):
            for q in range(inst.n_uav):
                for j in range(3):
                    P[i, q, j] = vals[model.p[i, q, j]]
        V = np.array([[[vals[model.v[i, q, j]] for j in range(3)] for q in range(inst.n_uav)] for i in range(inst.n_steps)])
        chk = check_plan(inst, P, V)
        if chk.ok and chk.objective < pl.check.objective - 1e-9:
            out[k] = ConstructivePlan(P, V, chk, pl.layers_m, pl.relay_points_m, pl.variant + " polished")
    return out


@dataclass(frozen=True)
class _Layout:
    """The constructive plan's distances (metres) and loiter direction, from one instance.

    Attributes:
        margin: clearance kept from boxes, the TIN and the area's faces.
        cell: side of the routing grid's cells.
        loiter_dir: ``(3,)`` the horizontal direction of the speed set the UAVs loiter along.
        z_lo_area, z_top: lowest and highest altitudes flown (area floor / ceiling with the margin).
        h_all: an altitude above the whole TIN with d_TIN and the margin.
        spacing: vertical separation of altitude layers (d_z of the collision box plus the margin).
        hop_margin: slack left inside each radius (the loiter's reach plus 1 m).
    """

    margin: float
    cell: float
    loiter_dir: np.ndarray
    z_lo_area: float
    z_top: float
    h_all: float
    spacing: float
    hop_margin: float


def _layout(inst: MILPInstance, margin_m: float | None) -> _Layout:
    loiter_amp = float(np.max(inst.v_min_mps)) * inst.dt_s
    margin = margin_m if margin_m is not None else max(10.0, 1.5 * loiter_amp)
    extent = float(np.max(inst.area_max_m[:2] - inst.area_min_m[:2]))
    return _Layout(
        margin=margin,
        cell=max(20.0, extent / 70.0),
        loiter_dir=_loiter_dir(inst),
        z_lo_area=float(inst.area_min_m[2]) + margin,
        z_top=float(inst.area_max_m[2]) - margin,
        h_all=float(inst.tin_data.vertices_m[:, 2].max()) + inst.d_tin_m + margin,
        spacing=float(inst.d_col_m[2]) + margin,
        hop_margin=2.0 * loiter_amp + 1.0,
    )


def _candidate(inst: MILPInstance, P: np.ndarray, layers: Any, relays: Any, label: str) -> ConstructivePlan:
    """A raw plan with its velocities (by (2)) and its check."""
    V = (P[1:] - P[:-1]) / inst.dt_s
    return ConstructivePlan(P, V, check_plan(inst, P, V), np.asarray(layers, float), np.asarray(relays, float), label)


def _loiter_at_start(inst: MILPInstance) -> ConstructivePlan:
    """Candidate 1: every UAV stays at its start."""
    P0 = np.broadcast_to(inst.p0_m, (inst.n_steps + 1, inst.n_uav, 3)).copy()
    return _candidate(inst, P0, inst.p0_m[:, 2], inst.p0_m, "loiter-at-start")


def _lp_relay_candidates(inst: MILPInstance, lay: _Layout) -> list[ConstructivePlan]:
    """Candidates 2: LP relays at free altitudes (above the TIN along the straight line), for the
    best few choices of no-fly faces: straight flights when they stay on the start's side of every
    box, else grid routes at the relay's altitude; collisions repaired by departure delays."""
    n, n_p = inst.n_steps, inst.n_uav
    u, margin, cell = lay.loiter_dir, lay.margin, lay.cell
    out: list[ConstructivePlan] = []
    for _, r, same in _lp_relays_best(
        inst, np.full(n_p, lay.z_lo_area), np.full(n_p, lay.z_top), lay.hop_margin, margin + cell, margin, margin
    ):
        kinds = (["direct"] if same else []) + ["routed"]
        best_c: ConstructivePlan | None = None
        for kind in kinds:
            rr = _routes(inst, r[:, 2], r[:, :2], margin, cell, "diagonal") if kind == "routed" else None
            if kind == "routed" and rr is None:
                continue
            for delays in itertools.islice(_delay_variants(n_p, tuple(range(n_p))), 12):
                if kind == "direct":
                    P = _direct(inst, r, u, delays)
                else:
                    P = np.zeros((n + 1, n_p, 3))
                    for q in range(n_p):
                        wps, _ = rr[0][q]
                        P[:, q] = _trajectory(inst, q, wps, delays[q], 0, u)
                cand = _candidate(inst, P, r[:, 2], r, f"relays=lp-{kind} delays={delays}")
                if best_c is None or len(cand.check.violations) < len(best_c.check.violations):
                    best_c = cand
                if cand.check.ok or (cand.check.chain_up is not None and _ok_until_chain(cand)):
                    break
            if best_c is not None and best_c.check.ok:
                break
        if best_c is not None:
            out.append(best_c)
    return out


def _layer_sets(inst: MILPInstance, lay: _Layout) -> list[np.ndarray]:
    """Altitude layers, one per UAV: above all terrain when that fits, from the ceiling down, and
    spread between the ceiling and the lowest admissible altitude."""
    n_p = inst.n_uav
    sets: list[np.ndarray] = []
    if max(lay.h_all, lay.z_lo_area) + (n_p - 1) * lay.spacing <= lay.z_top:
        sets.append(max(lay.h_all, lay.z_lo_area) + lay.spacing * np.arange(n_p))
    sets.append(lay.z_top - lay.spacing * np.arange(n_p))
    if n_p > 1:
        zmin = max(lay.z_lo_area, float(inst.tin_data.vertices_m[:, 2].min()) + inst.d_tin_m + lay.margin)
        if lay.z_top > zmin:
            sets.append(np.linspace(lay.z_top, zmin, n_p))
    return sets


def _layer_orders(inst: MILPInstance) -> list[tuple[int, ...]]:
    """Which UAV takes which layer: by start altitude, its reverse, and by index."""
    n_p = inst.n_uav
    orders = [tuple(int(k) for k in np.argsort(inst.p0_m[:, 2], kind="stable"))]
    if n_p > 1:
        orders.append(tuple(reversed(orders[0])))
        orders.append(tuple(range(n_p)))
    return list(dict.fromkeys(orders))


def _layered_candidates(inst: MILPInstance, lay: _Layout) -> list[ConstructivePlan]:
    """Candidates 3: altitude layers with grid routes around obstacles, to LP relays and to relays
    equally spaced on the base-target segment; per relay mode the first variant that passes the
    checker, else the one with the fewest violations."""
    n_p = inst.n_uav
    fracs = (np.arange(n_p) + 1.0) / (n_p + 1.0)
    seg_xy = inst.base_m[None, :2] + fracs[:, None] * (inst.target_m[:2] - inst.base_m[:2])[None, :]
    layer_sets, orders = _layer_sets(inst, lay), _layer_orders(inst)
    out: list[ConstructivePlan] = []
    for relay_mode in ("lp", "segment"):
        good: ConstructivePlan | None = None
        bad: ConstructivePlan | None = None
        for layers, order in itertools.product(layer_sets, orders):
            z_of = np.empty(n_p)
            for rank, q in enumerate(order):
                z_of[q] = layers[rank]
            if relay_mode == "lp":
                best_lp = _lp_relays_best(
                    inst, z_of, z_of, lay.hop_margin, lay.margin + lay.cell, lay.margin + lay.cell, lay.margin, n_best=1
                )
                if not best_lp:
                    continue
                relay_xy = best_lp[0][1][:, :2]
            else:
                relay_xy = seg_xy
            label = f"relays={relay_mode} layers={np.round(layers, 1).tolist()} order={order}"
            good, bad = _route_variants(inst, lay, z_of, relay_xy, order, label, bad)
            if good is not None:
                break
        if good is not None or bad is not None:
            out.append(good if good is not None else bad)  # type: ignore[arg-type]
    return out


def _route_variants(
    inst: MILPInstance,
    lay: _Layout,
    z_of: np.ndarray,
    relay_xy: np.ndarray,
    order: tuple[int, ...],
    label: str,
    bad: ConstructivePlan | None,
) -> tuple[ConstructivePlan | None, ConstructivePlan | None]:
    """Grid routes to ``relay_xy`` at altitudes ``z_of`` for each climb mode and departure-delay
    variant: ``(the first that passes the checker or None, the one with the fewest violations so far)``."""
    n, n_p = inst.n_steps, inst.n_uav
    for climb in ("diagonal", "vertical"):
        rr = _routes(inst, z_of, relay_xy, lay.margin, lay.cell, climb)
        if rr is None:
            continue
        routes, relays = rr
        for delays in _delay_variants(n_p, order):
            P = np.zeros((n + 1, n_p, 3))
            for q in range(n_p):
                wps, delay_at = routes[q]
                P[:, q] = _trajectory(inst, q, wps, delays[q], delay_at, lay.loiter_dir)
            cand = _candidate(inst, P, z_of, relays, f"{label} climb={climb} delays={delays}")
            if cand.check.ok:
                return cand, bad
            if bad is None or len(cand.check.violations) < len(bad.check.violations):
                bad = cand
    return None, bad


def constructive_plan(
    instance: MILPInstance,
    *,
    strict: bool = True,
    margin_m: float | None = None,
    polish: bool = True,
    polish_candidates: int = 3,
    model: Any = None,
) -> ConstructivePlan:
    """The constructive plan with its check (see the module docstring).

    Raw candidates: loitering at the start; straight flights to relay points from a small LP
    (drag against chain time); layered grid routes to LP relays and to equally spaced relays
    (the first variant of layers, layer order, climb mode and departure delays that passes the
    checker, else the one with the fewest violations). Each is cut at its best feasible stop step
    ("fly until the chain is up, then loiter"), its loiter straightened. With ``polish`` (default)
    the best ``polish_candidates`` are then re-optimised by an LP with their binaries fixed
    (:func:`baselines.milp.solve.polish_start`; a plan at full speed keeps its route but sheds most
    of its excess drag), and re-checked. The lowest J wins. ``model``: the MILP of ``instance`` to
    polish in (:class:`~baselines.milp.model.MILPModel`, e.g. a planner's, with this instance's
    radii set: its extra rows, such as link floors, then hold for the polished plan too); None
    builds a compact one (about a second at N = 50).

    Plans are built and checked on ``instance.tightened()`` (the sets the MILP's rows describe,
    :data:`~baselines.milp.instance.TOLERANCE_MARGIN_M` inside the instance's), so that the plan
    is a start without violated rows for :func:`~baselines.milp.model.build_model`'s model.
    """
    inst = instance.tightened()
    lay = _layout(inst, margin_m)
    raw = [_loiter_at_start(inst)] + _lp_relay_candidates(inst, lay) + _layered_candidates(inst, lay)
    found = []
    for cand in raw:
        b = _best_stop(inst, cand, lay.loiter_dir)
        if b is not None:
            found.append(_straighten_loiter(inst, b))
    if found and polish:
        found = _polish(instance, inst, found, max_candidates=polish_candidates, model=model)
    if found:
        return min(found, key=lambda pl: pl.check.objective)
    worst = min(raw, key=lambda pl: len(pl.check.violations))
    if strict:
        raise ConstructiveError(
            f"no constructive plan passes the checker (the start itself may be unsafe); best: "
            f"{worst.check.summary()} ({worst.variant})"
        )
    return worst


def _ok_until_chain(plan: ConstructivePlan) -> bool:
    """No violation up to the first step at which the chain is up (a cut there can be feasible)."""
    up = np.nonzero(plan.check.chain_up)[0]
    if up.size == 0:
        return False
    first = int(up[0]) + 1
    return all(v.step is not None and v.step > first for v in plan.check.violations)


def _best_stop(inst: MILPInstance, plan: ConstructivePlan, u: np.ndarray) -> ConstructivePlan | None:
    """Cut a raw plan at step s (everybody loiters from there): the feasible cut with the lowest J.

    Candidates: s = N (the plan itself, if feasible) and the first steps at which the raw plan's
    chain is up (stopping where it is down can only lose against loitering at the start, which is
    a candidate of its own, for constant R); s = 0 for a plan whose chain is never up.
    The loiter direction is +-u or +-(the horizontal perpendicular).
    """
    n = inst.n_steps
    chain = plan.check.chain_up if plan.check.chain_up is not None else np.zeros(n, dtype=bool)
    steps = [int(i) + 1 for i in np.nonzero(chain)[0][:6]]
    if plan.variant == "loiter-at-start" or not steps:
        steps = [0]  # cutting at 0 is the loiter-at-start candidate itself: kept once
    best = plan if plan.check.ok else None
    perp = np.array([-u[1], u[0], 0.0])
    dirs = [u, -u, perp, -perp]
    for s in dict.fromkeys(steps):
        if s >= n:
            continue
        for d in dirs:
            P = _loiter_from(inst, plan.positions_m, s, d)
            V = (P[1:] - P[:-1]) / inst.dt_s
            chk = check_plan(inst, P, V)
            if chk.ok:
                if best is None or chk.objective < best.check.objective - 1e-9:
                    best = ConstructivePlan(P, V, chk, plan.layers_m, plan.relay_points_m, plan.variant + f" stop={s}")
                break
    return best


def _straighten_loiter(inst: MILPInstance, plan: ConstructivePlan) -> ConstructivePlan:
    """Replace each UAV's back-and-forth loiter by a straight flight at V_min (no acceleration cost)
    along a horizontal direction of the speed set, when that stays feasible (greedy, UAV by UAV)."""
    n, dt = inst.n_steps, inst.dt_s
    xi = direction_set(inst.d_vel)
    horiz = xi[np.abs(xi[:, 2]) < 1e-12]
    best = plan
    for q in range(inst.n_uav):
        P0 = best.positions_m
        V0 = best.velocities_mps
        # the loiter starts after the last step whose velocity is not a +-V_min loiter move
        moving = np.abs(polyhedral_norm(V0[:, q], xi) - inst.v_min_mps[q]) > 1e-9
        s = int(np.max(np.nonzero(moving)[0]) + 1) if np.any(moving) else 0
        if s >= n:
            continue
        for d in horiz:
            P = P0.copy()
            k = np.arange(1, n - s + 1, dtype=float)[:, None]
            P[s + 1 :, q] = P0[s, q][None, :] + k * d[None, :] * float(inst.v_min_mps[q]) * dt
            V = (P[1:] - P[:-1]) / dt
            chk = check_plan(inst, P, V)
            if chk.ok and chk.objective < best.check.objective - 1e-9:
                best = ConstructivePlan(P, V, chk, plan.layers_m, plan.relay_points_m, plan.variant + f" straight{q}")
    return best


def _delay_variants(n_p: int, order: tuple[int, ...]):
    """Departure delays (steps, after the climb): none, then the later UAVs of ``order`` waiting."""
    yield [0] * n_p
    for d in (2, 4, 8, 16):
        for lead in order:
            delays = [d] * n_p
            delays[lead] = 0
            yield delays
    for perm in itertools.islice(itertools.permutations(range(n_p)), 6):
        yield [4 * k for k in perm]


def constructive_start(
    instance: MILPInstance, *, strict: bool = True, polish: bool = True, model: Any = None
) -> tuple[np.ndarray, np.ndarray]:
    """A feasible plan ``(positions (N+1, n_p, 3), velocities (N, n_p, 3))``, about a second at N = 50
    (``model``: as :func:`constructive_plan`)."""
    plan = constructive_plan(instance, strict=strict, polish=polish, model=model)
    return plan.positions_m, plan.velocities_mps
