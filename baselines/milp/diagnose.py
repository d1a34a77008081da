"""Why a MILP instance is infeasible, in terms a user can act on.

:func:`diagnose` names the constraint group that cannot hold (the area box (13)-(15), a no-fly box
(16)-(19), a collision box (31)-(34), the terrain clearance (41) over the TIN, the speed set (4)-(7),
(20), or the chain bound (46)), the UAV(s), the step and by how much, in two stages:

1. **Reach checks** (exact, no solve). After ``i`` steps a UAV lies in the box
   ``p_0 +- i dt V_max c`` (``c``: the axis extents of the speed polytope, so the box contains every
   position the speed set allows). Each check below is a necessary condition of feasibility, so
   a failed one proves the instance infeasible:

   - area: the reach box at step 1 meets the area box;
   - area against speed: one move at the minimum speed (``dt V_min / alpha`` in the speed
     polytope's norm) fits inside the area box (its height counted above the terrain's lowest
     ``TIN + d_TIN``);
   - terrain: somewhere in the reach box (within the area and the TIN), the highest reachable
     altitude ``min(z_0 + i dt V_max c_z, z_max)`` is at least ``TIN + d_TIN`` (the TIN's minimum
     over a rectangle is attained at a vertex, a corner or an edge crossing, so it is exact);
     checked for every step until the reach covers the area;
   - no-fly: a UAV that starts inside a box can reach one of its faces by step 1 (a face the area
     allows);
   - collision: two UAVs that start inside each other's box can separate along some axis by step 1;
   - chain bound: ``J_chain_max`` is at least ``gamma`` times the steps at which some hop is out of
     reach for certain (Algorithm 1).

2. **Relaxations** (optional, when no reach check fails): the instance cut to a short horizon (its
   constraints are a subset of the full horizon's), and then the full horizon, is solved with each
   group relaxed in turn; a group whose relaxation alone makes it feasible is reported.

Steps are the instance's ``i = 1..N``; messages give the mission step ``step_offset + i``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np

from .instance import MILPInstance, TINArrays
from .preprocess import preprocess_communication, speed_polytope

__all__ = ["GROUPS", "Diagnosis", "Finding", "diagnose", "tin_min_over_rectangle"]

GROUPS = ("area", "no_fly", "collision", "terrain", "speed", "chain_bound")
"""The constraint groups a finding can name."""

_RELAX_HORIZON = 4  # steps of the short relaxation horizon


@dataclass(frozen=True)
class Finding:
    """One reason for infeasibility.

    Attributes:
        group: one of :data:`GROUPS`.
        uavs: 0-based indices of the UAVs concerned (empty for the chain bound).
        step: the instance's step ``i`` (1..N) at which the group cannot hold.
        shortfall: by how much it fails: metres (J units for ``chain_bound``; NaN when a
            relaxation found it and no amount is known).
        message: one sentence, with the numbers and what to change.
    """

    group: str
    uavs: tuple[int, ...]
    step: int
    shortfall: float
    message: str


@dataclass(frozen=True)
class Diagnosis:
    """What :func:`diagnose` found.

    Attributes:
        findings: the reasons, most direct first (reach checks, then relaxations).
        method: ``"reach"`` (a reach check failed: infeasibility proven), ``"relaxation"``
            (relaxing one group made a solve feasible), or ``"none"`` (nothing found).
        relaxation_status: for each relaxed solve, ``"horizon N / group: status"``.
    """

    findings: tuple[Finding, ...]
    method: str
    relaxation_status: tuple[str, ...] = field(default=())

    @property
    def groups(self) -> tuple[str, ...]:
        """The groups named by the findings, in order, without repeats."""
        return tuple(dict.fromkeys(f.group for f in self.findings))

    def summary(self) -> str:
        """One line: the first finding (and how many more), or that nothing was found."""
        if not self.findings:
            tried = "; ".join(self.relaxation_status) or "no relaxation was tried"
            return f"infeasible: no single constraint group explains it ({tried})"
        first = self.findings[0]
        more = f" (+{len(self.findings) - 1} more)" if len(self.findings) > 1 else ""
        return f"infeasible: {first.group}: {first.message}{more}"


# --------------------------------------------------------------------------------------------
# Geometry
# --------------------------------------------------------------------------------------------


def tin_min_over_rectangle(tin: TINArrays, x0: float, x1: float, y0: float, y1: float) -> float:
    """Exact minimum of the TIN's height (metres) over the rectangle ``[x0, x1] x [y0, y1]``
    (clipped to the TIN's bounding box); ``inf`` if the rectangle misses the TIN.

    A piecewise-linear surface takes its minimum over a rectangle at a vertex inside it, at a
    rectangle corner, or where an edge crosses the rectangle's boundary; all three are evaluated.
    """
    v, tris = tin.vertices_m, tin.triangles
    x0, x1 = max(x0, float(v[:, 0].min())), min(x1, float(v[:, 0].max()))
    y0, y1 = max(y0, float(v[:, 1].min())), min(y1, float(v[:, 1].max()))
    if x0 > x1 or y0 > y1:
        return math.inf
    cands = [v[(v[:, 0] >= x0) & (v[:, 0] <= x1) & (v[:, 1] >= y0) & (v[:, 1] <= y1), 2]]
    cands.append(_tin_heights(v, tris, np.array([x0, x1, x1, x0]), np.array([y0, y0, y1, y1])))
    edges = np.unique(np.sort(np.concatenate([tris[:, [0, 1]], tris[:, [1, 2]], tris[:, [2, 0]]]), axis=1), axis=0)
    a, b = v[edges[:, 0]], v[edges[:, 1]]
    for axis, other, lines, lo, hi in ((0, 1, (x0, x1), y0, y1), (1, 0, (y0, y1), x0, x1)):
        d = b[:, axis] - a[:, axis]
        ok = d != 0
        for c in lines:
            t = np.where(ok, (c - a[:, axis]) / np.where(ok, d, 1.0), -1.0)
            s = a[:, other] + t * (b[:, other] - a[:, other])
            hit = (t >= 0) & (t <= 1) & (s >= lo) & (s <= hi)
            cands.append(a[hit, 2] + t[hit] * (b[hit, 2] - a[hit, 2]))
    vals = np.concatenate(cands)
    return float(vals.min()) if vals.size else math.inf


def _tin_heights(v: np.ndarray, tris: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    """TIN heights at points inside its triangles (points in none are left out)."""
    p = v[tris]  # (T, 3, 3)
    e1, e2 = p[:, 1, :2] - p[:, 0, :2], p[:, 2, :2] - p[:, 0, :2]
    det = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    out = []
    for x, y in zip(xs, ys):
        dx, dy = x - p[:, 0, 0], y - p[:, 0, 1]
        with np.errstate(divide="ignore", invalid="ignore"):
            l1 = (dx * e2[:, 1] - dy * e2[:, 0]) / det
            l2 = (e1[:, 0] * dy - e1[:, 1] * dx) / det
        l0 = 1.0 - l1 - l2
        inside = np.flatnonzero((np.minimum(np.minimum(l0, l1), l2) >= -1e-9) & (det != 0))
        if inside.size:
            k = inside[0]
            out.append(l0[k] * p[k, 0, 2] + l1[k] * p[k, 1, 2] + l2[k] * p[k, 2, 2])
    return np.array(out, dtype=np.float64)


# --------------------------------------------------------------------------------------------
# Reach checks
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Reach:
    """Per-UAV reach boxes: ``p_0 +- i * step_m`` after ``i`` steps."""

    inst: MILPInstance
    names: tuple[str, ...]
    step_m: np.ndarray  # (n_p, 3) largest move per step along each axis, metres

    def box(self, q: int, i: int) -> tuple[np.ndarray, np.ndarray]:
        p0 = self.inst.p0_m[q]
        return p0 - i * self.step_m[q], p0 + i * self.step_m[q]

    def at(self, i: int) -> str:
        return f"step {self.inst.step_offset + i}"


def _check_area(r: _Reach) -> Iterator[Finding]:
    """UAVs that cannot reach the area box (13)-(15) in one step."""
    inst = r.inst
    for q in range(inst.n_uav):
        lo, hi = r.box(q, 1)
        gap = np.maximum(np.maximum(inst.area_min_m - hi, lo - inst.area_max_m), 0.0)
        if np.any(gap > 0):
            j = int(np.argmax(gap))
            msg = (f"{r.names[q]} starts at {'xyz'[j]} = {inst.p0_m[q, j]:.1f} m, {gap[j]:.1f} m farther from the "
                   f"area box [{inst.area_min_m[j]:g}, {inst.area_max_m[j]:g}] m than it can fly in one step "
                   f"({r.step_m[q, j]:.1f} m at V_max): move its start into the area")
            yield Finding("area", (q,), 1, float(gap[j]), msg)


def _check_area_speed(r: _Reach) -> Iterator[Finding]:
    """UAVs whose minimum speed takes them out of the area in one step.

    The speed set (5), (20) asks ``alpha N(v) >= V_min`` at every step, so each move
    ``p_{i+1} - p_i`` has the polyhedral norm ``N >= dt V_min / alpha``. Two positions in the area
    box differ by at most its extents ``e`` per axis (in z, the part above the terrain's lowest
    ``TIN + d_TIN``), and ``N`` over the box ``[-e, e]`` is at most ``max_k sum_j |xi_kj| e_j``:
    below the minimum move, no step of a plan of two or more steps can stay in the area."""
    inst = r.inst
    if inst.n_steps < 2:
        return
    ext = np.asarray(inst.area_max_m, dtype=np.float64) - np.asarray(inst.area_min_m, dtype=np.float64)
    tin = inst.tin_data
    floor = tin_min_over_rectangle(tin, float(inst.area_min_m[0]), float(inst.area_max_m[0]),
                                   float(inst.area_min_m[1]), float(inst.area_max_m[1])) + inst.d_tin_m
    if math.isfinite(floor):
        ext[2] = max(0.0, float(inst.area_max_m[2]) - max(float(inst.area_min_m[2]), floor))
    xi = speed_polytope(inst.d_vel).directions
    reach = float(np.max(np.abs(xi) @ np.maximum(ext, 0.0)))
    for q in range(inst.n_uav):
        need = inst.dt_s * float(inst.v_min_mps[q]) / inst.alpha_vel
        if need > reach + 1e-9:
            yield Finding("speed", (q,), 2, need - reach, (
                f"the area ({ext[0]:g} x {ext[1]:g} m, {ext[2]:g} m of height above TIN + d_TIN) is too small for "
                f"{r.names[q]}'s minimum speed: v_min {inst.v_min_mps[q]:g} m/s moves it at least "
                f"{need:.1f} m per {inst.dt_s:g} s step, and no two points of the area are that far apart in the "
                f"speed polytope's norm (at most {reach:.1f} m): enlarge the area or lower v_min"))


def _check_terrain(r: _Reach) -> Iterator[Finding]:
    """The first step at which a UAV cannot be above ``TIN + d_TIN`` anywhere it can reach."""
    inst = r.inst
    tin = inst.tin_data
    for q in range(inst.n_uav):
        for i in range(1, inst.n_steps + 1):
            lo, hi = r.box(q, i)
            lo_xy, hi_xy = np.maximum(lo[:2], inst.area_min_m[:2]), np.minimum(hi[:2], inst.area_max_m[:2])
            if np.any(lo_xy > hi_xy):
                break  # the area check reports it
            need = tin_min_over_rectangle(tin, lo_xy[0], hi_xy[0], lo_xy[1], hi_xy[1]) + inst.d_tin_m
            climb = float(hi[2])
            top = min(climb, float(inst.area_max_m[2]))
            if top < need:
                yield _terrain_finding(r, q, i, need, climb, top)
                break
            covers = np.all(lo_xy <= inst.area_min_m[:2]) and np.all(hi_xy >= inst.area_max_m[:2])
            if covers and climb >= inst.area_max_m[2]:
                break  # later steps reach no more


def _terrain_finding(r: _Reach, q: int, i: int, need: float, climb: float, top: float) -> Finding:
    inst = r.inst
    z0, z_max = float(inst.p0_m[q, 2]), float(inst.area_max_m[2])
    if climb > z_max:
        return Finding("area", (q,), i, need - top, (
            f"the ceiling z_max = {z_max:g} m lies {need - top:.1f} m below TIN + d_TIN (at least {need:.1f} m) "
            f"everywhere {r.names[q]} can reach at {r.at(i)}: raise area.z_max, lower d_TIN "
            f"({inst.d_tin_m:g} m) or refine the TIN"))
    return Finding("terrain", (q,), i, need - top, (
        f"{r.names[q]} starts at z = {z0:.1f} m and can climb to at most {top:.1f} m by {r.at(i)} "
        f"(V_max {inst.v_max_mps[q]:.1f} m/s), {need - top:.1f} m below TIN + d_TIN (at least {need:.1f} m) "
        f"everywhere it can reach: raise its start or refine the TIN (milp.tin)"))


def _check_no_fly(r: _Reach) -> Iterator[Finding]:
    """UAVs that start inside a no-fly box and cannot reach one of its faces in one step."""
    inst = r.inst
    for o, box in enumerate(inst.no_fly_m):
        b_lo, b_hi = box[0::2], box[1::2]
        for q in range(inst.n_uav):
            p0 = inst.p0_m[q]
            if not np.all((p0 > b_lo) & (p0 < b_hi)):
                continue
            lo, hi = r.box(q, 1)
            # a face can be reached if the move reaches it and the area lets the UAV stand on it
            short = []
            for j in range(3):
                if inst.area_max_m[j] >= b_hi[j]:
                    short.append((b_hi[j] - hi[j], j, "+"))
                if inst.area_min_m[j] <= b_lo[j]:
                    short.append((lo[j] - b_lo[j], j, "-"))
            best = min(short) if short else (math.inf, 0, "+")
            if best[0] > 0:
                amount, j, side = best
                yield Finding("no_fly", (q,), 1, float(amount), (
                    f"{r.names[q]} starts inside no-fly box {o} and is {amount:.1f} m short of its nearest "
                    f"face ({side}{'xyz'[j]}) after one step: move its start out of the box"))


def _check_collision(r: _Reach) -> Iterator[Finding]:
    """Pairs that start inside each other's collision box and cannot separate in one step."""
    d = r.inst.d_col_m
    inst = r.inst
    for p in range(inst.n_uav):
        for q in range(p + 1, inst.n_uav):
            delta = inst.p0_m[p] - inst.p0_m[q]
            if not np.all(np.abs(delta) < d):
                continue
            move = r.step_m[p] + r.step_m[q]
            short = d - (np.abs(delta) + move)
            if np.all(short > 0):
                j = int(np.argmin(short))
                yield Finding("collision", (p, q), 1, float(short[j]), (
                    f"{r.names[p]} and {r.names[q]} start {abs(delta[j]):.1f} m apart in {'xyz'[j]} and can "
                    f"separate to at most {abs(delta[j]) + move[j]:.1f} m by {r.at(1)}, {short[j]:.1f} m short of "
                    f"the collision box ({d[j]:g} m): move their starts apart"))


def _check_chain_bound(r: _Reach) -> list[Finding]:
    inst = r.inst
    if inst.j_chain_max is None:
        return []
    down = preprocess_communication(inst).b_chain_zero
    least = inst.gamma_chain * float(down.sum())
    if least <= inst.j_chain_max + 1e-9:
        return []
    first = int(np.flatnonzero(down)[0]) + 1
    return [Finding("chain_bound", (), first, least - inst.j_chain_max, (
        f"bound (46) asks J_chain <= {inst.j_chain_max:g}, but some hop is out of reach at {int(down.sum())} "
        f"step(s) (from {r.at(first)}), so J_chain >= {least:g}: loosen epsilon_chain or the radii"))]


# --------------------------------------------------------------------------------------------
# Relaxations
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _FlatTIN:
    """A two-triangle TIN over a rectangle at one height (the terrain relaxed)."""

    vertices_m: np.ndarray
    triangles: np.ndarray
    vertex_triangles: tuple[np.ndarray, ...]


def _relaxed(inst: MILPInstance, group: str) -> MILPInstance:
    """``inst`` with one group's constraints made slack (big enough never to bind)."""
    if group == "area":
        pad = np.array([0.0, 0.0, 1e5])
        return inst.replace(area_min_m=inst.area_min_m - pad, area_max_m=inst.area_max_m + pad)
    if group == "no_fly":
        return inst.replace(no_fly_m=np.zeros((0, 6)))
    if group == "collision":
        return inst.replace(d_col_m=np.zeros(3))
    if group == "terrain":
        v = inst.tin_data.vertices_m
        (x0, y0), (x1, y1) = v[:, :2].min(axis=0), v[:, :2].max(axis=0)
        h = min(float(inst.area_min_m[2]), float(inst.p0_m[:, 2].min())) - 1.0
        flat = _FlatTIN(
            vertices_m=np.array([[x0, y0, h], [x1, y0, h], [x1, y1, h], [x0, y1, h]]),
            triangles=np.array([[0, 1, 2], [0, 2, 3]]),
            vertex_triangles=(np.array([0, 1]), np.array([0]), np.array([0, 1]), np.array([1])),
        )
        return inst.replace(tin=flat, d_tin_m=0.0)
    if group == "speed":
        return inst.replace(v_min_mps=np.zeros(inst.n_uav), v_max_mps=10.0 * inst.v_max_mps)
    if group == "chain_bound":
        return inst.replace(j_chain_max=None)
    raise ValueError(f"unknown group {group!r}; one of {GROUPS}")


def _relaxations(inst: MILPInstance, names: tuple[str, ...], options: object) -> tuple[list[Finding], list[str]]:
    from .model import build_model
    from .solve import solve

    statuses: list[str] = []
    horizons = sorted({min(inst.n_steps, _RELAX_HORIZON), inst.n_steps})
    for n in horizons:
        cut = inst.replace(n_steps=n, r_con_m=inst.r_con_m[:, :n])
        base = solve(build_model(cut), options).status
        statuses.append(f"horizon {n}: {base}")
        if base != "infeasible":
            continue
        found = []
        for g in GROUPS:
            if g == "chain_bound" and inst.j_chain_max is None:
                continue
            st = solve(build_model(_relaxed(cut, g)), options).status
            statuses.append(f"horizon {n} without {g}: {st}")
            if st in ("optimal", "feasible"):
                uavs = tuple(range(inst.n_uav)) if g not in ("chain_bound",) else ()
                found.append(Finding(g, uavs, n, math.nan, (
                    f"the first {n} step(s) are infeasible and become feasible when the {g} constraints are "
                    f"relaxed ({', '.join(names)})")))
        return found, statuses
    return [], statuses


# --------------------------------------------------------------------------------------------
# Entry point
# --------------------------------------------------------------------------------------------


def diagnose(
    instance: MILPInstance,
    *,
    uav_names: list[str] | tuple[str, ...] | None = None,
    relax: bool = False,
    solver_options: object | None = None,
) -> Diagnosis:
    """Why ``instance`` is infeasible (see the module docstring).

    Args:
        instance: the MILP instance.
        uav_names: names for the messages, one per UAV (default ``"UAV 1"``, ...).
        relax: when no reach check fails, also solve the relaxations (MILP solves).
        solver_options: :class:`baselines.milp.solve.SolverOptions` of those solves (default
            SCIP, 20 s each).

    Returns:
        The :class:`Diagnosis`; ``method == "reach"`` proves infeasibility.
    """
    names = tuple(uav_names) if uav_names is not None else tuple(f"UAV {q + 1}" for q in range(instance.n_uav))
    if len(names) != instance.n_uav:
        raise ValueError(f"uav_names: expected {instance.n_uav} names, got {len(names)}")
    ext = speed_polytope(instance.d_vel).axis_extent
    reach = _Reach(inst=instance, names=names, step_m=instance.dt_s * instance.v_max_mps[:, None] * ext[None, :])
    findings: list[Finding] = []
    for check in (_check_area, _check_area_speed, _check_no_fly, _check_collision, _check_terrain, _check_chain_bound):
        findings.extend(check(reach))
    if findings:
        return Diagnosis(findings=tuple(findings), method="reach")
    if not relax:
        return Diagnosis(findings=(), method="none", relaxation_status=("reach checks passed; relaxations not run",))
    if solver_options is None:
        from .solve import SolverOptions

        solver_options = SolverOptions(solver="SCIP", time_limit_s=20.0)
    found, statuses = _relaxations(instance, names, solver_options)
    return Diagnosis(findings=tuple(found), method="relaxation" if found else "none", relaxation_status=tuple(statuses))
