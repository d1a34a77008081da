"""An independent checker of a plan against every rule of the MILP, and its cost.

It does not import the model code (:mod:`.model` and its parts): it re-derives each rule from the
paper's equations and the instance, so that a wrong constraint in the model shows up as a
violation here. Rules (violations are reported by name, step and UAV):

- ``shape``: arrays of the wrong shape or with non-finite values (nothing else is checked then);
- ``initial_position``: ``p_0 = p0``;
- ``dynamics`` (2): ``p_{i+1} = p_i + dt v_i``;
- ``bounds`` (13)-(15), i = 1..N;
- ``speed_max`` / ``speed_min`` (4)-(7), (20) through the same polyhedral approximation:
  ``N_vel(v) <= V_max`` and ``alpha_vel N_vel(v) >= V_min``;
- ``no_fly`` (16)-(19): strictly inside a box (its faces are allowed);
- ``collision`` (31)-(34): strictly inside another UAV's box ``|dx| < d_x, |dy| < d_y, |dz| < d_z``;
- ``tin_footprint`` / ``tin_clearance`` (35)-(41): over the TIN, ``z >= h_TIN(x, y) + d_TIN``;
- ``terrain_clearance``: the same over the real terrain (``terrain.height``), if given. The TIN may
  cut under peaks, so these are reported in ``real_terrain_violations``, apart from the others;
- ``objective_mismatch`` / ``objective_above``: J recomputed with :mod:`envs.mission.cost` (V_approx from the
  velocities, the chain from the geometry: up when ``N_con(chi) <= R`` for every directed hop)
  against the solver's objective: equal within ``1e-6`` relative for an optimal solution, never
  above it for an incumbent (the recomputation can be lower: a solver may leave ``b_chain = 0``
  where the chain is geometrically up, or ``V_approx`` above its lower bounds).

Tolerances: ``tol`` is relative; positions use ``tol * L`` with L the largest magnitude of the area
bounds and extents, speeds ``tol * V_max``.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs.core.chain import chain_up as _chain_up
from envs.core.chain import directed_hops
from envs.mission.cost import CostTerms, step_costs, total_costs
from envs.core.polyhedral import direction_set as _direction_set
from envs.core.polyhedral import polyhedral_norm

from .instance import MILPInstance, TINArrays

@functools.lru_cache(maxsize=8)
def direction_set(d: int) -> np.ndarray:
    """Cached :func:`envs.core.polyhedral.direction_set` (read-only)."""
    xi = _direction_set(d)
    xi.setflags(write=False)
    return xi


__all__ = ["Violation", "PlanCheck", "check_plan", "check_solution", "tin_height"]


@dataclass(frozen=True)
class Violation:
    """One broken rule. ``step`` is the time index (positions 0..N, velocities 0..N-1), ``uav`` 0-based."""

    rule: str
    step: int | None
    uav: int | tuple[int, ...] | None
    amount: float
    detail: str = ""


@dataclass
class PlanCheck:
    """Result of :func:`check_plan`."""

    violations: list[Violation] = field(default_factory=list)
    real_terrain_violations: list[Violation] = field(default_factory=list)
    min_tin_clearance_m: float | None = None
    min_terrain_clearance_m: float | None = None
    hop_up: np.ndarray | None = None  # (n_hops, N) bool
    chain_up: np.ndarray | None = None  # (N,) bool
    cost_terms: CostTerms | None = None
    objective: float | None = None  # the recomputed J
    solver_objective: float | None = None

    @property
    def ok(self) -> bool:
        """No violation of the MILP's rules (real-terrain clearance is reported separately)."""
        return not self.violations

    @property
    def ok_real_terrain(self) -> bool:
        return not self.real_terrain_violations

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {}
        for v in self.violations + self.real_terrain_violations:
            out[v.rule] = out.get(v.rule, 0) + 1
        return out

    def rules(self) -> set[str]:
        return {v.rule for v in self.violations}

    def summary(self) -> str:
        if self.ok and self.ok_real_terrain:
            return "plan OK"
        return "violations: " + ", ".join(f"{k} x{n}" for k, n in sorted(self.counts().items()))


def tin_height(tin: TINArrays, x: np.ndarray, y: np.ndarray, tol: float = 1e-9) -> tuple[np.ndarray, np.ndarray]:
    """Height of the TIN below points, vectorised over points and triangles; ``(h, inside)``.

    Each point takes the triangle whose smallest barycentric coordinate is largest (the first such
    triangle on a tie: a point on a shared edge takes the lower-numbered one); it is inside when
    that coordinate is at least ``-tol``. Outside the TIN h is NaN. Degenerate triangles (zero
    area) are skipped."""
    x = np.asarray(x, dtype=float).ravel()
    y = np.asarray(y, dtype=float).ravel()
    V = np.asarray(tin.vertices_m, dtype=float)
    tris = np.asarray(tin.triangles, dtype=np.int64).reshape(-1, 3)
    h = np.full(x.shape, np.nan)
    best = np.full(x.shape, -np.inf)
    if tris.size == 0 or x.size == 0:
        return h, best >= -tol
    a, b, c = (V[tris[:, k]][:, :, None] for k in range(3))     # (T, 3, 1): the corners' x, y, z
    det = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (b[:, 1] - a[:, 1])  # (T, 1)
    ok = np.abs(det[:, 0]) >= 1e-12
    a, b, c, det = a[ok], b[ok], c[ok], det[ok]
    if det.size == 0:
        return h, best >= -tol
    chunk = max(1, 2_000_000 // det.shape[0])                   # bound the (T, points) arrays
    for lo in range(0, x.size, chunk):
        xs, ys = x[lo:lo + chunk][None, :], y[lo:lo + chunk][None, :]
        l1 = ((xs - a[:, 0]) * (c[:, 1] - a[:, 1]) - (c[:, 0] - a[:, 0]) * (ys - a[:, 1])) / det
        l2 = ((b[:, 0] - a[:, 0]) * (ys - a[:, 1]) - (xs - a[:, 0]) * (b[:, 1] - a[:, 1])) / det
        l0 = 1.0 - l1 - l2
        score = np.minimum(np.minimum(l0, l1), l2)
        score = np.where(np.isnan(score), -np.inf, score)       # a NaN point is in no triangle
        k = np.argmax(score, axis=0)                             # the first triangle of the largest score
        cols = np.arange(k.size)
        s_best = score[k, cols]
        found = s_best > -np.inf
        z = l0[k, cols] * a[k, 2, 0] + l1[k, cols] * b[k, 2, 0] + l2[k, cols] * c[k, 2, 0]
        h[lo:lo + chunk] = np.where(found, z, np.nan)
        best[lo:lo + chunk] = s_best
    inside = best >= -tol
    h = np.where(inside, h, np.nan)
    return h, inside


def check_plan(
    instance: MILPInstance,
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    *,
    terrain: Any = None,
    tol: float = 1e-6,
    objective: float | None = None,
    optimal: bool = False,
) -> PlanCheck:
    """Check a plan against every rule; optionally compare J with a solver's ``objective``.

    Steps: shapes; the start and the dynamics (2); the area (13)-(15); the speed set (4)-(7), (20);
    the no-fly boxes (16)-(19); the collision boxes (31)-(34); the clearance over the TIN (35)-(41)
    and, separately, over the real terrain; the chain (21)-(29) from the geometry (with link floors,
    and anchored claims where every UAV is in its anchor box, if the instance has them); J (45) with
    :mod:`envs.mission.cost`, and its comparison with the solver's.

    Args:
        positions_m: ``(N+1, n_p, 3)``; velocities_mps: ``(N, n_p, 3)``.
        terrain: object with ``height(x, y)`` (vectorised), the real terrain; optional.
        tol: relative tolerance; lengths are compared to ``tol`` times the area's size (m) and
            speeds to ``tol`` times the largest V_max.
        objective: the solver's J for this plan; ``optimal`` says whether it was proved optimal.
    """
    inst = instance
    res = PlanCheck(solver_objective=objective)
    P = np.asarray(positions_m, dtype=float)
    V = np.asarray(velocities_mps, dtype=float)
    bad_shape = _shape_violation(inst, P, V)
    if bad_shape is not None:
        res.violations.append(bad_shape)
        return res
    L = float(max(np.max(np.abs(inst.area_min_m)), np.max(np.abs(inst.area_max_m)), np.max(inst.area_max_m - inst.area_min_m)))
    tp = tol * L
    res.violations += _start_and_dynamics(inst, P, V, tp)
    res.violations += _area(inst, P, tp)
    res.violations += _speeds(inst, V, tol * float(np.max(inst.v_max_mps)))
    res.violations += _no_fly(inst, P, tp)
    res.violations += _collisions(inst, P, tp)
    over_tin = _tin_clearance(inst, P, tol, tp)
    res.violations += over_tin.violations
    res.min_tin_clearance_m = over_tin.min_clearance_m
    if terrain is not None:
        over_terrain = _terrain_clearance(inst, P, terrain, tp)
        res.real_terrain_violations += over_terrain.violations
        res.min_terrain_clearance_m = over_terrain.min_clearance_m
    res.hop_up = _hops_up(inst, P, tp)
    res.chain_up = _chain_up(res.hop_up.T)
    if inst.link_floor_m is not None:  # a claim needs every UAV at or above its link floor
        res.chain_up &= np.all(P[1:, :, 2] >= inst.link_floor_m.T - tp, axis=1)
    if inst.anchor_box_m is not None:  # or every UAV in its anchor box, at an allowed step (floors do not apply)
        box = inst.anchor_box_m
        inside = np.all((P[1:] >= box[None, :, 0] - tp) & (P[1:] <= box[None, :, 1] + tp), axis=(1, 2))
        allowed = inst.anchor_steps if inst.anchor_steps is not None else np.ones(inst.n_steps, dtype=bool)
        res.chain_up |= inside & allowed
    res.cost_terms = _costs(inst, P, V, res.chain_up)
    res.objective = res.cost_terms.total
    res.violations += _objective_violations(res.objective, objective, optimal)
    return res


@dataclass(frozen=True)
class _Clearance:
    """Clearance violations and the least clearance found (m; None where nothing was measured)."""

    violations: list[Violation]
    min_clearance_m: float | None


def _shape_violation(inst: MILPInstance, P: np.ndarray, V: np.ndarray) -> Violation | None:
    n, n_p = inst.n_steps, inst.n_uav
    if P.shape != (n + 1, n_p, 3) or V.shape != (n, n_p, 3):
        return Violation(
            "shape", None, None, float("nan"), f"positions {P.shape} / velocities {V.shape}, expected {(n + 1, n_p, 3)} / {(n, n_p, 3)}"
        )
    if not (np.all(np.isfinite(P)) and np.all(np.isfinite(V))):
        return Violation("shape", None, None, float("nan"), "non-finite values")
    return None


def _start_and_dynamics(inst: MILPInstance, P: np.ndarray, V: np.ndarray, tp: float) -> list[Violation]:
    """The initial position ``p_p0`` and (2) ``p_{i+1} = p_i + dt v_i``."""
    out = []
    d0 = np.max(np.abs(P[0] - inst.p0_m), axis=1)
    for q in np.nonzero(d0 > tp)[0]:
        out.append(Violation("initial_position", 0, int(q), float(d0[q])))
    err = np.max(np.abs(P[1:] - P[:-1] - inst.dt_s * V), axis=2)  # (N, n_p)
    for i, q in zip(*np.nonzero(err > tp)):
        out.append(Violation("dynamics", int(i), int(q), float(err[i, q])))
    return out


def _area(inst: MILPInstance, P: np.ndarray, tp: float) -> list[Violation]:
    """(13)-(15) at i = 1..N."""
    below = inst.area_min_m[None, None] - P[1:]
    above = P[1:] - inst.area_max_m[None, None]
    out = np.maximum(below, above).max(axis=2)
    return [Violation("bounds", int(i) + 1, int(q), float(out[i, q])) for i, q in zip(*np.nonzero(out > tp))]


def _speeds(inst: MILPInstance, V: np.ndarray, tv: float) -> list[Violation]:
    """The speed set through the polyhedral norm: ``N(v) <= V_max`` and ``alpha N(v) >= V_min``."""
    nv = polyhedral_norm(V, direction_set(inst.d_vel))  # (N, n_p)
    out = []
    hi = nv - inst.v_max_mps[None]
    for i, q in zip(*np.nonzero(hi > tv)):
        out.append(Violation("speed_max", int(i), int(q), float(hi[i, q]), f"N(v) = {nv[i, q]:.6g}"))
    lo = inst.v_min_mps[None] - inst.alpha_vel * nv
    for i, q in zip(*np.nonzero(lo > tv)):
        out.append(Violation("speed_min", int(i), int(q), float(lo[i, q]), f"N(v) = {nv[i, q]:.6g}"))
    return out


def _no_fly(inst: MILPInstance, P: np.ndarray, tp: float) -> list[Violation]:
    """(16)-(19): a violation when strictly inside a box by more than ``tp`` on every axis."""
    out = []
    for o, box in enumerate(inst.no_fly_m):
        bmin, bmax = box[0::2], box[1::2]
        depth = np.minimum(P[1:] - bmin[None, None], bmax[None, None] - P[1:]).min(axis=2)  # (N, n_p)
        for i, q in zip(*np.nonzero(depth > tp)):
            out.append(Violation("no_fly", int(i) + 1, int(q), float(depth[i, q]), f"box {o}"))
    return out


def _collisions(inst: MILPInstance, P: np.ndarray, tp: float) -> list[Violation]:
    """(31)-(34) for every pair of UAVs."""
    out = []
    for a in range(inst.n_uav):
        for b in range(a + 1, inst.n_uav):
            d = np.abs(P[1:, a] - P[1:, b])  # (N, 3)
            depth = (inst.d_col_m[None] - d).min(axis=1)
            for i in np.nonzero(depth > tp)[0]:
                out.append(Violation("collision", int(i) + 1, (a, b), float(depth[i])))
    return out


def _tin_clearance(inst: MILPInstance, P: np.ndarray, tol: float, tp: float) -> _Clearance:
    """(35)-(41): every UAV above the TIN's footprint, ``d_TIN`` over its surface."""
    n, n_p = inst.n_steps, inst.n_uav
    xy = P[1:, :, :2].reshape(-1, 2)
    h, inside = tin_height(inst.tin_data, xy[:, 0], xy[:, 1], tol=tol)
    h = h.reshape(n, n_p)
    inside = inside.reshape(n, n_p)
    out = [Violation("tin_footprint", int(i) + 1, int(q), float("nan"), "outside the TIN") for i, q in zip(*np.nonzero(~inside))]
    clear = P[1:, :, 2] - h
    least = float(np.nanmin(np.where(inside, clear, np.nan))) if np.any(inside) else None
    short = inst.d_tin_m - clear
    for i, q in zip(*np.nonzero(inside & (short > tp))):
        out.append(Violation("tin_clearance", int(i) + 1, int(q), float(short[i, q]), f"clearance {clear[i, q]:.3f} m"))
    return _Clearance(out, least)


def _terrain_clearance(inst: MILPInstance, P: np.ndarray, terrain: Any, tp: float) -> _Clearance:
    """``d_TIN`` over the real terrain (reported apart from the MILP's rules)."""
    n, n_p = inst.n_steps, inst.n_uav
    ht = np.asarray(terrain.height(P[1:, :, 0], P[1:, :, 1]), dtype=float).reshape(n, n_p)
    ct = P[1:, :, 2] - ht
    least = float(np.nanmin(ct)) if np.any(np.isfinite(ct)) else None
    st = inst.d_tin_m - ct
    out = [
        Violation("terrain_clearance", int(i) + 1, int(q), float(st[i, q]), f"clearance {ct[i, q]:.3f} m")
        for i, q in zip(*np.nonzero(np.isfinite(st) & (st > tp)))
    ]
    return _Clearance(out, least)


def _hops_up(inst: MILPInstance, P: np.ndarray, tp: float) -> np.ndarray:
    """(21)-(22) from the geometry: ``(n_hops, N)`` bool, hop inside its radius (to ``tp``)."""
    n = inst.n_steps
    xi_c = direction_set(inst.d_con)
    hops = directed_hops(inst.n_uav)
    hop_up = np.zeros((len(hops), n), dtype=bool)

    def node(k: int) -> np.ndarray:
        st = inst.node_position(k)
        return np.broadcast_to(st, (n, 3)) if st is not None else P[1:, k - 1]

    for hh, (a, b) in enumerate(hops):
        nc = polyhedral_norm(node(a) - node(b), xi_c)
        hop_up[hh] = nc <= inst.r_con_m[hh] + tp
    return hop_up


def _costs(inst: MILPInstance, P: np.ndarray, V: np.ndarray, chain_up: np.ndarray) -> CostTerms:
    """J (45) recomputed with :mod:`envs.mission.cost` (plus the step from ``v_prev``, if any)."""
    per = step_costs(
        P,
        V,
        chain_up,
        v_min_mps=inst.v_min_mps,
        v_cruise_mps=inst.v_cruise_mps,
        t_p=inst.t_p,
        r_acc=inst.r_acc,
        g_p=inst.g_p,
        gamma_chain=inst.gamma_chain,
        vel_directions=direction_set(inst.d_vel),
        gravity_sign=inst.gravity_sign,  # type: ignore[arg-type]
        gravity_last_move_free=inst.gravity_last_move_free,
    )
    ct_ = total_costs(per)
    if inst.v_prev_mps is not None:
        # receding horizon: the step from the previous velocity counts in J_acc
        prev = float(np.sum(np.abs(V[0] - inst.v_prev_mps) * inst.r_acc))
        ct_ = CostTerms(drag=ct_.drag, acceleration=ct_.acceleration + prev, gravity=ct_.gravity, chain=ct_.chain)
    return ct_


def _objective_violations(recomputed: float, objective: float | None, optimal: bool) -> list[Violation]:
    """The solver's J against the recomputed one: equal for a proved optimum, not below otherwise."""
    if objective is None:
        return []
    tj = 1e-6 * max(1.0, abs(objective))
    detail = f"recomputed {recomputed:.9g} vs solver {objective:.9g}"
    if optimal and abs(recomputed - objective) > tj:
        return [Violation("objective_mismatch", None, None, recomputed - objective, detail)]
    if not optimal and recomputed > objective + tj:
        return [Violation("objective_above", None, None, recomputed - objective, detail)]
    return []


def check_solution(instance: MILPInstance, solution: Any, *, terrain: Any = None, tol: float = 1e-6) -> PlanCheck:
    """:func:`check_plan` on a solver result (anything with status, objective, positions_m, velocities_mps)."""
    if solution.positions_m is None or solution.velocities_mps is None:
        res = PlanCheck()
        res.violations.append(Violation("shape", None, None, float("nan"), f"no plan (status {solution.status})"))
        return res
    return check_plan(
        instance,
        solution.positions_m,
        solution.velocities_mps,
        terrain=terrain,
        tol=tol,
        objective=solution.objective,
        optimal=solution.status == "optimal",
    )
