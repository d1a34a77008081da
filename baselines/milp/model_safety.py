"""Safety: no-fly boxes (16)-(19), collision boxes (31)-(34), terrain over the TIN (35)-(41).

Big-M values (derivations). A disjunct ``value >= bound`` relaxed by ``M b`` must hold for every
feasible ``value`` when ``b = 1``: ``M >= bound - min(value)``; for ``value <= bound``,
``M >= max(value) - bound``. With ``[lo, hi]`` bounds on the value:

- no-fly (16)-(18): ``x >= x_o_max - M b`` needs ``M = x_o_max - lo_x``; ``x <= x_o_min + M b`` needs
  ``M = hi_x - x_o_min`` (and so on for y, z). The paper's ``M = x_o_max - x_o_min`` is too small:
  a UAV west of the box (``x < x_o_min``) would violate ``x >= x_o_max - M``.
- collision (31)-(33): the value is ``x_p - x_q`` in ``[lo_p - hi_q, hi_p - lo_q]``, so
  ``M = d_x + hi_q - lo_p`` for ``x_p - x_q >= d_x - M b`` and ``M = hi_p - lo_q + d_x`` for the
  other side. With area bounds that is the paper's ``x_max - x_min + d_x``. (The printed (31)-(33)
  index the M's inconsistently, M_pq2 twice and M_pq3 for the z side; we use one M per side.)

``paper`` uses the area bounds (13)-(15); ``compact`` uses the per-step reach bounds of
:func:`baselines.milp.preprocess.reach_bounds` (initial position +- i dt V_max per axis, within the
area, the TIN's bounding box and ``z >= min h + d_TIN``), which are implied by the constraints.

Compact reductions (the optimum is unchanged because each only drops what the bounds already
decide):

- a disjunct that no feasible point can satisfy (``hi < bound`` for ``value >= bound``) is dropped
  with its binary; (19)/(34) then require one of the remaining disjuncts;
- a group with a disjunct that every feasible point satisfies (``lo >= bound``) is dropped: the
  group holds anyway;
- a group with a single possible disjunct becomes that hard constraint, without a binary.

A disjunct that is possible only on the boundary (the no-fly box top at the flight ceiling:
``z >= 500`` with ``z <= 500``) is kept: flying over the box at exactly the ceiling is feasible in
the paper's model, so removing it could change the optimum.

Terrain (35)-(41) is the same in both formulations; Algorithm 2 fixings are applied as bounds
``b_tin = 0`` when requested.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np
import pulp

from .model_base import Builder, Disjunct, DisjunctionGroup, affine
from .preprocess import TerrainFixings

_POSSIBLE_TOL = 1e-9


def _add_group(b: Builder, group: DisjunctionGroup, values: list, names: str) -> None:
    """Rows of one disjunction group; ``values[j]`` is the expression list of axis j."""
    bins = [d.binary for d in group.disjuncts if d.binary is not None]
    for s, d in enumerate(group.disjuncts):
        terms = list(values[d.axis])
        if d.binary is not None:
            terms.append((d.sign * d.big_m, d.binary))
        sense = pulp.LpConstraintGE if d.sign > 0 else pulp.LpConstraintLE
        b.add(affine(terms), sense, d.bound, f"{names}_s{s}")
    if len(bins) >= 2:
        # (19) / (34): at least one side enforced
        b.add(affine([(1.0, x) for x in bins]), pulp.LpConstraintLE, len(bins) - 1, f"{names}_sum")
    b.groups.append(group)


def _make_group(
    b: Builder,
    kind: str,
    step: int,
    uavs: tuple[int, ...],
    index: int,
    sides: list[tuple[int, int, float]],
    lo: np.ndarray,
    hi: np.ndarray,
    name: str,
) -> DisjunctionGroup | None:
    """Decide the disjuncts of one group from value bounds ``lo, hi`` (3,); None if it is dropped."""
    cand = []
    for axis, sign, bound in sides:
        if sign > 0:
            m = bound - lo[axis]
            possible = hi[axis] >= bound - _POSSIBLE_TOL
            certain = lo[axis] >= bound
        else:
            m = hi[axis] - bound
            possible = lo[axis] <= bound + _POSSIBLE_TOL
            certain = hi[axis] <= bound
        cand.append((axis, sign, bound, max(float(m), 0.0), possible, certain))
    if b.compact:
        if any(c[5] for c in cand):
            return None  # some side always holds: the group is redundant
        kept = [c for c in cand if c[4]]
        if not kept:
            kept = cand  # no side possible: keep all, the solver proves infeasibility
    else:
        kept = cand
    disj = []
    for s, (axis, sign, bound, m, _, _) in enumerate(kept):
        binary = None
        if len(kept) > 1:
            binary = b.var(f"{name}_{s}", None, None, binary=True)
        disj.append(Disjunct(axis=axis, sign=sign, bound=float(bound), big_m=m, binary=binary))
    return DisjunctionGroup(kind=kind, step=step, uavs=uavs, index=index, disjuncts=disj)  # type: ignore[arg-type]


def build_no_fly(b: Builder, p: np.ndarray) -> np.ndarray:
    """(16)-(19) for every UAV, step i = 1..N and box. Returns b_obs ``(N, n_p, n_o, 6)`` (None where absent)."""
    inst = b.instance
    n, n_p, n_o = inst.n_steps, inst.n_uav, inst.n_obstacles
    b_obs = np.full((n, n_p, n_o, 6), None, dtype=object)
    for o in range(n_o):
        x0, x1, y0, y1, z0, z1 = (float(c) for c in inst.no_fly_m[o])
        # paper order: (16) x >= x_o_max | x <= x_o_min, (17) y ..., (18) z ...
        sides = [(0, +1, x1), (0, -1, x0), (1, +1, y1), (1, -1, y0), (2, +1, z1), (2, -1, z0)]
        for q in range(n_p):
            for i in range(1, n + 1):
                name = f"b_obs_{q + 1}_{i}_{o}"
                g = _make_group(b, "obs", i, (q,), o, sides, b.lo[i, q], b.hi[i, q], name)
                if g is None:
                    continue
                vals = [[(1.0, p[i, q, j])] for j in range(3)]
                _add_group(b, g, vals, f"obs_{q + 1}_{i}_{o}")
                for d in g.disjuncts:
                    if d.binary is not None:
                        b_obs[i - 1, q, o, sides.index((d.axis, d.sign, d.bound))] = d.binary
    return b_obs


def build_collision(b: Builder, p: np.ndarray) -> tuple[np.ndarray, list[tuple[int, int]]]:
    """(31)-(34) for every UAV pair p < q and step i = 1..N. Returns b_col ``(N, n_pairs, 6)`` and the pairs."""
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    pairs = list(combinations(range(n_p), 2))
    b_col = np.full((n, len(pairs), 6), None, dtype=object)
    dx, dy, dz = (float(c) for c in inst.d_col_m)
    sides = [(0, +1, dx), (0, -1, -dx), (1, +1, dy), (1, -1, -dy), (2, +1, dz), (2, -1, -dz)]
    for k, (q, r) in enumerate(pairs):
        for i in range(1, n + 1):
            lo = b.lo[i, q] - b.hi[i, r]
            hi = b.hi[i, q] - b.lo[i, r]
            name = f"b_col_{q + 1}_{r + 1}_{i}"
            g = _make_group(b, "col", i, (q, r), k, sides, lo, hi, name)
            if g is None:
                continue
            vals = [[(1.0, p[i, q, j]), (-1.0, p[i, r, j])] for j in range(3)]
            _add_group(b, g, vals, f"col_{q + 1}_{r + 1}_{i}")
            for d in g.disjuncts:
                if d.binary is not None:
                    b_col[i - 1, k, sides.index((d.axis, d.sign, d.bound))] = d.binary
    return b_col, pairs


def build_terrain(b: Builder, p: np.ndarray, fix: TerrainFixings | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(35)-(41) over the TIN for every UAV and step i = 1..N. Returns lam_tin, b_tin, h_tin."""
    inst = b.instance
    tin = inst.tin_data
    n, n_p = inst.n_steps, inst.n_uav
    m, T = tin.vertices_m.shape[0], tin.triangles.shape[0]
    xl, yl, hl = tin.vertices_m[:, 0], tin.vertices_m[:, 1], tin.vertices_m[:, 2]
    lam = np.empty((n, n_p, m), dtype=object)
    btin = np.empty((n, n_p, T), dtype=object)
    h = np.empty((n, n_p), dtype=object)
    for q in range(n_p):
        for i in range(1, n + 1):
            r = i - 1
            for l in range(m):
                lam[r, q, l] = b.var(f"lam_tin_{q + 1}_{i}_{l}", 0.0, 1.0)
            for t in range(T):
                btin[r, q, t] = b.var(f"b_tin_{q + 1}_{i}_{t}", None, None, binary=True)
                if fix is not None and fix.b_tin_zero[r, q, t]:
                    btin[r, q, t].upBound = 0  # Algorithm 2 fixing
            h[r, q] = b.var(f"h_tin_{q + 1}_{i}", float(hl.min()), float(hl.max()))
            lr = lam[r, q]
            nm = f"{q + 1}_{i}"
            # (35), (36) the point below the UAV is a convex combination of TIN vertices
            b.add(affine([(1.0, p[i, q, 0])] + [(-xl[l], lr[l]) for l in range(m)]), pulp.LpConstraintEQ, 0.0, f"tin35_{nm}")
            b.add(affine([(1.0, p[i, q, 1])] + [(-yl[l], lr[l]) for l in range(m)]), pulp.LpConstraintEQ, 0.0, f"tin36_{nm}")
            # (37) its height
            b.add(affine([(1.0, h[r, q])] + [(-hl[l], lr[l]) for l in range(m)]), pulp.LpConstraintEQ, 0.0, f"tin37_{nm}")
            # (38) weights sum to one
            b.add(affine([(1.0, lr[l]) for l in range(m)]), pulp.LpConstraintEQ, 1.0, f"tin38_{nm}")
            # (39) only vertices of the selected triangle carry weight
            for l in range(m):
                b.add(
                    affine([(1.0, lr[l])] + [(-1.0, btin[r, q, t]) for t in tin.vertex_triangles[l]]),
                    pulp.LpConstraintLE,
                    0.0,
                    f"tin39_{nm}_{l}",
                )
            # (40) exactly one triangle
            b.add(affine([(1.0, btin[r, q, t]) for t in range(T)]), pulp.LpConstraintEQ, 1.0, f"tin40_{nm}")
            # (41) clearance above the TIN
            b.add(affine([(1.0, p[i, q, 2]), (-1.0, h[r, q])]), pulp.LpConstraintGE, inst.d_tin_m, f"tin41_{nm}")
    return lam, btin, h
