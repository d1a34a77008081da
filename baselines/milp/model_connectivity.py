"""Connectivity (21)-(25), the chain (26)-(29) and its cost (30), the bound (46); anchored claims (ours).

Hop geometry: ``chi_pqi = pos_p(i) - pos_q(i)`` for directed hop (p, q) of
:func:`envs.core.chain.directed_hops`, step i = 1..N; the hop is up iff ``chi . xi_kl <= R_pqi`` for every
direction of the D_con set, i.e. iff ``N_con(chi) <= R_pqi`` (the polyhedral ball over-approximates
the sphere of radius R).

Big-M of (22)-(23): ``M_pqkl = max(chi . xi - R)`` and ``m_pqkl = min(chi . xi - R)`` over the box
of admissible ``chi`` (``sum_j max/min(xi_j lo_j, xi_j hi_j) - R`` with lo/hi the bounds of the two
nodes; a station is a point). ``paper`` takes the box from the area bounds, ``compact`` from the
per-step reach bounds. Both are valid by construction; computed per hop, step and direction.

``paper``: as written, with ``b_pqikl`` for every one of the 32 printed (k, l) pairs (D = 8),
(22)-(25) (Proposition 1: ``b~ = 1`` iff all directions hold) and (26)-(29). Two printed details
must be decided:

- the epsilon of (23) makes ``0 < chi . xi - R < eps`` infeasible; it excludes a band of width
  ``eps_con`` (1 m by default) just outside each face of the ball. Negligible, but it is why the two
  formulations agree only up to that band.
- (26) and (27), taken literally, each force ``b_chain = 1`` as soon as all *forward* (respectively
  all *backward*) hops are up; with (28)-(29) that forbids positions where all forward hops are up
  but a backward one is not. That is harmless when ``R_pq = R_qp`` (then ``b~_pq = b~_qp`` by
  symmetry) but wrong once Algorithm 3 shrinks the directions of a hop differently. The intended
  "chain iff every directed hop is up" is ``sum_all b~ - b_chain <= 2 (n_p + 1) - 1``, which we use
  by default (``chain_reverse="combined"``); ``"printed"`` reproduces (26)-(27) as printed.

``compact``: removes only what cannot change the optimum.

- No ``b_pqikl``, no (23), (25), (26), (27). (30) rewards ``b_chain = 1``, and ``b_chain`` appears
  elsewhere only in (28)-(29) (and (46), which also prefers it large), so only the implications
  ``b_chain = 1 => b~ = 1 => hop inside`` matter. One ``b~`` per hop and step is bounded by (22) for
  every direction: ``chi . xi - R <= M (1 - b~)``. Any paper solution maps to a compact one with the
  same positions and J; conversely, from a compact solution set ``b_kl`` and ``b~`` to their true
  values: every ``b_chain = 1`` step still has all hops inside, so J does not increase (up to the
  eps band above).
- the 26 distinct directions only (duplicates repeat rows).
- a row with ``M <= 0`` is dropped (it holds for every admissible chi); if some direction has
  ``m > 0`` the hop is out for every admissible chi and ``b~ = 0`` is fixed (its rows dropped).
- symmetric hops share one binary: ``N_con(chi_qp) = N_con(-chi_pq) = N_con(chi_pq)`` because the
  direction set is symmetric, so when ``R_pqi = R_qpi`` the two directed hops have the same feasible
  set; the rows of (p, q) with direction xi are those of (q, p) with direction -xi (same M). Any
  solution with ``b~_pq != b~_qp`` can raise the 0 to 1 without changing anything else, so using one
  variable for both is exact. When the radii differ both variables are kept.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pulp

from envs.core.chain import directed_hops
from envs.core.polyhedral import direction_set

from .model_base import Builder, affine
from .preprocess import CommFixings, node_reach_bounds

ChainReverse = Literal["combined", "printed"]


def _hop_terms(b: Builder, p: np.ndarray, a: int, c: int, i: int, xi: np.ndarray) -> tuple[list, float]:
    """Terms of ``xi . chi_aci`` (variables) and its constant part (stations)."""
    terms: list = []
    const = 0.0
    for node, sgn in ((a, 1.0), (c, -1.0)):
        st = b.instance.node_position(node)
        for j in range(3):
            if abs(xi[j]) < 1e-12:
                continue
            if st is not None:
                const += sgn * xi[j] * float(st[j])
            else:
                terms.append((sgn * xi[j], p[i, node - 1, j]))
    return terms, const


def _chi_bounds(b: Builder, a: int, c: int, i: int) -> tuple[np.ndarray, np.ndarray]:
    lo_a, hi_a = node_reach_bounds(b.instance, b.lo, b.hi, a, i)
    lo_c, hi_c = node_reach_bounds(b.instance, b.lo, b.hi, c, i)
    return lo_a - hi_c, hi_a - lo_c


@dataclass
class Connectivity:
    """The variables of (21)-(30) and the rows of each step, so that a step can be rebuilt.

    Attributes:
        b_con_tilde: ``(n_hops, N)`` object array of ``b~`` (two entries may hold one shared variable).
        b_con: ``(n_hops, N, K)`` object array of ``b_pqikl`` (paper) or None (compact).
        b_chain: ``(N,)`` object array of ``b_chain``.
        directions: ``(K, 3)`` the D_con direction set.
        big_m, small_m: ``(n_hops, N, K)`` the big-M values ``M_pqkl`` and ``m_pqkl`` of (22)-(23), m.
        rows: per step (row ``i - 1``), the names of the rows of that step.
        chain_reverse: how the paper formulation writes (26)-(27).
        b_anchor: ``(N,)`` object array of ``b_anchor`` (anchored claims, :func:`build_anchor`), or
            None when the instance has no anchor boxes.
        anchor_reachable: ``(N,)`` bool, every UAV's box meets its position bounds at step i (an
            anchored claim is possible at all), or None.
    """

    b_con_tilde: np.ndarray
    b_con: np.ndarray | None
    b_chain: np.ndarray
    directions: np.ndarray
    big_m: np.ndarray
    small_m: np.ndarray
    rows: list[list[str]]
    chain_reverse: ChainReverse
    b_anchor: np.ndarray | None = None
    anchor_reachable: np.ndarray | None = None


def build_connectivity(
    b: Builder,
    p: np.ndarray,
    fix: CommFixings | None,
    chain_reverse: ChainReverse = "combined",
) -> Connectivity:
    """The variables and rows of (21)-(29) for every step i = 1..N (see the module docstring)."""
    inst = b.instance
    if chain_reverse not in ("combined", "printed"):
        raise ValueError(f"chain_reverse must be 'combined' or 'printed', got {chain_reverse!r}")
    n, n_p = inst.n_steps, inst.n_uav
    hops = directed_hops(n_p)
    xi = direction_set(inst.d_con, unique=b.compact)
    K = xi.shape[0]
    con = Connectivity(
        b_con_tilde=np.empty((len(hops), n), dtype=object),
        b_con=None if b.compact else np.empty((len(hops), n, K), dtype=object),
        b_chain=np.empty(n, dtype=object),
        directions=xi,
        big_m=np.zeros((len(hops), n, K)),
        small_m=np.zeros((len(hops), n, K)),
        rows=[[] for _ in range(n)],
        chain_reverse=chain_reverse,
    )
    if inst.anchor_box_m is not None:
        con.b_anchor, con.anchor_reachable = build_anchor(b, p)
    for i in range(1, n + 1):
        con.b_chain[i - 1] = b.var(f"b_chain_{i}", None, None, binary=True)
        for h, (a, c) in enumerate(hops):
            shared = b.compact and h % 2 == 1 and float(inst.r_con_m[h - 1, i - 1]) == float(inst.r_con_m[h, i - 1])
            if shared:
                con.b_con_tilde[h, i - 1] = con.b_con_tilde[h - 1, i - 1]  # symmetric hop, same radius
            else:
                con.b_con_tilde[h, i - 1] = b.var(f"b_con_tilde_{a}_{c}_{i}", None, None, binary=True)
            if con.b_con is not None:
                for k in range(K):
                    con.b_con[h, i - 1, k] = b.var(f"b_con_{a}_{c}_{i}_{k}", None, None, binary=True)
        add_connectivity_step(b, p, con, fix, i)
    b.big_m["con_M"] = con.big_m
    b.big_m["con_m"] = con.small_m
    return con


def remove_connectivity_step(b: Builder, con: Connectivity, i: int) -> None:
    """Delete the rows of step ``i`` (the variables stay), before :func:`add_connectivity_step`."""
    for name in con.rows[i - 1]:
        b.remove(name)
    con.rows[i - 1] = []


def add_connectivity_step(b: Builder, p: np.ndarray, con: Connectivity, fix: CommFixings | None, i: int) -> None:
    """The rows (22)-(29) of step ``i`` for the radii of ``b.instance``, with the variables of ``con``.

    Bounds of the step's binaries are reset to [0, 1] first and then fixed from ``fix``
    (Algorithm 1) and from the big-M values, so the step can be rebuilt after the radii change. A
    ``b~`` shared by a symmetric hop whose two radii now differ gets a variable of its own; one
    that is already separate stays separate (exact either way, see the module docstring).
    """
    inst = b.instance
    hops = directed_hops(inst.n_uav)
    xi = con.directions
    K = xi.shape[0]
    r = i - 1
    bt, bkl, bc = con.b_con_tilde, con.b_con, con.b_chain
    rows = con.rows[r]
    bc[r].lowBound, bc[r].upBound = 0, 1
    if fix is not None and fix.b_chain_zero[r] and not (con.anchor_reachable is not None and con.anchor_reachable[r]):
        bc[r].upBound = 0  # Algorithm 1: some hop certainly out (and no anchored claim possible)
    for h, (a, c) in enumerate(hops):
        R = float(inst.r_con_m[h, r])
        clo, chi_hi = _chi_bounds(b, a, c, i)
        mx = np.sum(np.maximum(xi * clo, xi * chi_hi), axis=1) - R
        mn = np.sum(np.minimum(xi * clo, xi * chi_hi), axis=1) - R
        con.big_m[h, r], con.small_m[h, r] = mx, mn
        if h % 2 == 1 and bt[h, r] is bt[h - 1, r]:
            if float(inst.r_con_m[h - 1, r]) == R:
                continue  # shared: the rows of hop h - 1 are this hop's rows (see docstring)
            bt[h, r] = b.var(f"b_con_tilde_{a}_{c}_{i}", None, None, binary=True)
        var = bt[h, r]
        var.lowBound, var.upBound = 0, 1
        if fix is not None and fix.b_con[h, r] >= 0:
            var.lowBound = var.upBound = int(fix.b_con[h, r])  # Algorithm 1
        nm = f"{a}_{c}_{i}"
        if b.compact:
            if np.any(mn > 0):
                var.upBound = 0  # out for every admissible chi
                if var.lowBound == 1:
                    var.lowBound = 0  # cannot happen with valid fixings; let the rows decide
                continue
            for k in range(K):
                if mx[k] <= 0:
                    continue  # holds for every admissible chi
                terms, const = _hop_terms(b, p, a, c, i, xi[k])
                # (22) with b~ in place of b_pqikl: chi . xi - R <= M (1 - b~)
                rows.append(b.add(affine(terms + [(mx[k], var)], const), pulp.LpConstraintLE, R + mx[k], f"con22_{nm}_{k}"))
            continue
        assert bkl is not None
        for k in range(K):
            v = bkl[h, r, k]
            v.lowBound, v.upBound = 0, 1
            if fix is not None and fix.b_con[h, r] == 1:
                v.lowBound = 1  # certainly in: every direction holds
            terms, const = _hop_terms(b, p, a, c, i, xi[k])
            # (22) chi . xi - R <= M (1 - b_pqikl)
            rows.append(b.add(affine(terms + [(mx[k], v)], const), pulp.LpConstraintLE, R + mx[k], f"con22_{nm}_{k}"))
            # (23) chi . xi - R >= eps + (m - eps) b_pqikl
            eps = inst.eps_con
            rows.append(
                b.add(affine(terms + [(-(mn[k] - eps), v)], const), pulp.LpConstraintGE, R + eps, f"con23_{nm}_{k}")
            )
            # (24) b~ <= b_pqikl
            rows.append(b.add(affine([(1.0, var), (-1.0, v)]), pulp.LpConstraintLE, 0.0, f"con24_{nm}_{k}"))
        # (25) sum_kl b_pqikl - b~ <= K - 1
        rows.append(
            b.add(
                affine([(1.0, bkl[h, r, k]) for k in range(K)] + [(-1.0, var)]),
                pulp.LpConstraintLE,
                K - 1,
                f"con25_{nm}",
            )
        )
    _add_chain_rows(b, con, i)


def add_link_floor_step(b: Builder, p: np.ndarray, b_chain: np.ndarray, floors_m: np.ndarray, i: int,
                        b_anchor: np.ndarray | None = None) -> list[str]:
    """Link floors at step ``i`` (not in the paper; :mod:`baselines.link_floors` sets them):
    ``z_qi >= F_qi b_chain_i`` for every UAV q whose floor ``F_qi`` (metres above the datum,
    ``floors_m (n_p, N)``, column ``i - 1``) lies above its altitude's lower bound at that step.

    A claimed chain then needs every UAV at or above its floor; unclaimed steps are not
    constrained (``z >= 0`` holds anyway). With anchor boxes (``b_anchor``, :func:`build_anchor`)
    the row is ``z_qi >= F_qi (b_chain_i - b_anchor_i)``: the floors answer refuted claims judged by
    hop length, and an anchored claim stands on the heuristic's ITM evidence at its own altitude
    (where it is refuted, the anchor goes instead). ``compact`` only: in ``paper`` the reverse rows
    force ``b_chain = 1`` wherever every hop is inside, so a floor would forbid positions, not
    claims. Returns the names of the rows added.
    """
    if not b.compact:
        raise ValueError("link floors need the compact formulation (see add_link_floor_step)")
    names = []
    anchor = [(1.0, b_anchor[i - 1])] if b_anchor is not None else []
    for q in range(floors_m.shape[0]):
        f = float(floors_m[q, i - 1])
        if not f > float(b.lo[i, q, 2]):
            continue  # the altitude bound already keeps the UAV above it
        terms = [(1.0, p[i, q, 2]), (-f, b_chain[i - 1])] + [(f * c, v) for c, v in anchor]
        names.append(b.add(affine(terms), pulp.LpConstraintGE, 0.0, f"floor_{q + 1}_{i}"))
    return names


def build_anchor(b: Builder, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Anchored claims (not in the paper; :mod:`baselines.anchors`): a binary ``b_anchor_i`` per
    step i = 1..N with, for every UAV q and axis j,

        ``p_qij <= hi_qj + (ub_qij - hi_qj)(1 - b_anchor_i)``,  ``p_qij >= lo_qj - (lo_qj - lb_qij)(1 - b_anchor_i)``

    (``[lo_q, hi_q]`` q's box of ``instance.anchor_box_m``, ``[lb, ub]`` the position bounds the
    big-M values derive from; a side the bounds already keep is dropped), so ``b_anchor_i = 1``
    puts every UAV in its box. (28)-(29) then read ``b_chain_i <= b~_pqi + b_anchor_i``
    (:func:`_add_chain_rows`): the chain may be claimed with every hop inside its radius, or with
    every UAV in its box. Where some box misses the bounds at step i, or ``instance.anchor_steps``
    forbids the step, ``b_anchor_i = 0`` is fixed. The rows do not depend on the radii: a radius
    change keeps them. ``compact`` only. Returns the variables ``(N,)`` and whether each step's
    boxes meet the bounds ``(N,)``.
    """
    inst = b.instance
    if not b.compact:
        raise ValueError("anchor boxes need the compact formulation")
    box = inst.anchor_box_m
    assert box is not None
    n, n_p = inst.n_steps, inst.n_uav
    allowed = inst.anchor_steps if inst.anchor_steps is not None else np.ones(n, dtype=bool)
    b_anchor = np.empty(n, dtype=object)
    reachable = np.zeros(n, dtype=bool)
    for i in range(1, n + 1):
        var = b.var(f"b_anchor_{i}", None, None, binary=True)
        b_anchor[i - 1] = var
        lb, ub = b.lo[i], b.hi[i]  # (n_p, 3)
        lo, hi = box[:, 0], box[:, 1]
        ok = bool(np.all(hi >= lb) and np.all(lo <= ub))
        reachable[i - 1] = ok
        var.upBound = 1 if ok and bool(allowed[i - 1]) else 0
        if not ok:
            continue
        for q in range(n_p):
            for j in range(3):
                m_hi = float(ub[q, j] - hi[q, j])
                if m_hi > 0:
                    # p <= hi + M (1 - b_anchor)
                    b.add(affine([(1.0, p[i, q, j]), (m_hi, var)]), pulp.LpConstraintLE, float(ub[q, j]),
                          f"anchor_hi_{q + 1}_{j}_{i}")
                m_lo = float(lo[q, j] - lb[q, j])
                if m_lo > 0:
                    # p >= lo - M (1 - b_anchor)
                    b.add(affine([(1.0, p[i, q, j]), (-m_lo, var)]), pulp.LpConstraintGE, float(lb[q, j]),
                          f"anchor_lo_{q + 1}_{j}_{i}")
    return b_anchor, reachable


def _add_chain_rows(b: Builder, con: Connectivity, i: int) -> None:
    """(28), (29) ``b_chain <= b~`` for every directed hop (once per shared binary), with
    ``+ b_anchor`` on the right when there are anchor boxes (:func:`build_anchor`); paper: (26)-(27)."""
    hops = directed_hops(b.instance.n_uav)
    r = i - 1
    bt, bc, rows = con.b_con_tilde, con.b_chain, con.rows[r]
    anchor = [(-1.0, con.b_anchor[r])] if con.b_anchor is not None else []
    seen: set[int] = set()
    for h, (a, c) in enumerate(hops):
        if id(bt[h, r]) in seen:
            continue
        seen.add(id(bt[h, r]))
        rows.append(b.add(affine([(1.0, bc[r]), (-1.0, bt[h, r])] + anchor), pulp.LpConstraintLE, 0.0, f"chain28_{a}_{c}_{i}"))
    if b.compact:
        return
    if con.chain_reverse == "printed":
        # (26) forward hops (q = p + 1), (27) backward hops (q = p - 1), as printed
        fwd = [bt[h, r] for h in range(0, len(hops), 2)]
        bwd = [bt[h, r] for h in range(1, len(hops), 2)]
        rows.append(b.add(affine([(1.0, x) for x in fwd] + [(-1.0, bc[r])]), pulp.LpConstraintLE, len(fwd) - 1, f"chain26_{i}"))
        rows.append(b.add(affine([(1.0, x) for x in bwd] + [(-1.0, bc[r])]), pulp.LpConstraintLE, len(bwd) - 1, f"chain27_{i}"))
    else:
        # (26)+(27) as intended: all directed hops up => b_chain = 1
        rows.append(
            b.add(
                affine([(1.0, bt[h, r]) for h in range(len(hops))] + [(-1.0, bc[r])]),
                pulp.LpConstraintLE,
                len(hops) - 1,
                f"chain2627_{i}",
            )
        )
