"""Connectivity (21)-(25), the chain (26)-(29) and its cost (30), the bound (46).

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


def build_connectivity(
    b: Builder,
    p: np.ndarray,
    fix: CommFixings | None,
    chain_reverse: ChainReverse = "combined",
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray, np.ndarray]:
    """Returns ``b_con_tilde (n_hops, N)``, ``b_con (n_hops, N, K)`` (paper) or None, ``b_chain (N,)``, directions."""
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    hops = directed_hops(n_p)
    xi = direction_set(inst.d_con, unique=b.compact)
    K = xi.shape[0]
    bt = np.empty((len(hops), n), dtype=object)
    bkl = np.empty((len(hops), n, K), dtype=object) if not b.compact else None
    bc = np.empty(n, dtype=object)
    eps = inst.eps_con
    big_m = np.zeros((len(hops), n, K))
    small_m = np.zeros((len(hops), n, K))

    for i in range(1, n + 1):
        r = i - 1
        bc[r] = b.var(f"b_chain_{i}", None, None, binary=True)
        if fix is not None and fix.b_chain_zero[r]:
            bc[r].upBound = 0  # Algorithm 1: some hop certainly out
        for h, (a, c) in enumerate(hops):
            R = float(inst.r_con_m[h, r])
            clo, chi_hi = _chi_bounds(b, a, c, i)
            mx = np.sum(np.maximum(xi * clo, xi * chi_hi), axis=1) - R
            mn = np.sum(np.minimum(xi * clo, xi * chi_hi), axis=1) - R
            big_m[h, r], small_m[h, r] = mx, mn
            shared = (
                b.compact and h % 2 == 1 and float(inst.r_con_m[h - 1, r]) == R
            )
            if shared:
                bt[h, r] = bt[h - 1, r]  # symmetric hop, same radius: one binary (see docstring)
                continue
            bt[h, r] = b.var(f"b_con_tilde_{a}_{c}_{i}", None, None, binary=True)
            if fix is not None and fix.b_con[h, r] >= 0:
                bt[h, r].lowBound = bt[h, r].upBound = int(fix.b_con[h, r])  # Algorithm 1
            nm = f"{a}_{c}_{i}"
            if b.compact:
                if np.any(mn > 0):
                    bt[h, r].upBound = 0  # out for every admissible chi
                    if bt[h, r].lowBound == 1:
                        bt[h, r].lowBound = 0  # cannot happen with valid fixings; let the rows decide
                    continue
                for k in range(K):
                    if mx[k] <= 0:
                        continue  # holds for every admissible chi
                    terms, const = _hop_terms(b, p, a, c, i, xi[k])
                    # (22) with b~ in place of b_pqikl: chi . xi - R <= M (1 - b~)
                    b.add(affine(terms + [(mx[k], bt[h, r])], const), pulp.LpConstraintLE, R + mx[k], f"con22_{nm}_{k}")
            else:
                for k in range(K):
                    v = b.var(f"b_con_{a}_{c}_{i}_{k}", None, None, binary=True)
                    bkl[h, r, k] = v
                    if fix is not None and fix.b_con[h, r] == 1:
                        v.lowBound = 1  # certainly in: every direction holds
                    terms, const = _hop_terms(b, p, a, c, i, xi[k])
                    # (22) chi . xi - R <= M (1 - b_pqikl)
                    b.add(affine(terms + [(mx[k], v)], const), pulp.LpConstraintLE, R + mx[k], f"con22_{nm}_{k}")
                    # (23) chi . xi - R >= eps + (m - eps) b_pqikl
                    b.add(affine(terms + [(-(mn[k] - eps), v)], const), pulp.LpConstraintGE, R + eps, f"con23_{nm}_{k}")
                    # (24) b~ <= b_pqikl
                    b.add(affine([(1.0, bt[h, r]), (-1.0, v)]), pulp.LpConstraintLE, 0.0, f"con24_{nm}_{k}")
                # (25) sum_kl b_pqikl - b~ <= K - 1
                b.add(
                    affine([(1.0, bkl[h, r, k]) for k in range(K)] + [(-1.0, bt[h, r])]),
                    pulp.LpConstraintLE,
                    K - 1,
                    f"con25_{nm}",
                )
        # (28), (29) b_chain <= b~ for every directed hop (once per shared binary)
        seen: set[int] = set()
        for h, (a, c) in enumerate(hops):
            if id(bt[h, r]) in seen:
                continue
            seen.add(id(bt[h, r]))
            b.add(affine([(1.0, bc[r]), (-1.0, bt[h, r])]), pulp.LpConstraintLE, 0.0, f"chain28_{a}_{c}_{i}")
        if not b.compact:
            if chain_reverse == "printed":
                # (26) forward hops (q = p + 1), (27) backward hops (q = p - 1), as printed
                fwd = [bt[h, r] for h in range(0, len(hops), 2)]
                bwd = [bt[h, r] for h in range(1, len(hops), 2)]
                b.add(affine([(1.0, x) for x in fwd] + [(-1.0, bc[r])]), pulp.LpConstraintLE, len(fwd) - 1, f"chain26_{i}")
                b.add(affine([(1.0, x) for x in bwd] + [(-1.0, bc[r])]), pulp.LpConstraintLE, len(bwd) - 1, f"chain27_{i}")
            elif chain_reverse == "combined":
                # (26)+(27) as intended: all directed hops up => b_chain = 1
                b.add(
                    affine([(1.0, bt[h, r]) for h in range(len(hops))] + [(-1.0, bc[r])]),
                    pulp.LpConstraintLE,
                    len(hops) - 1,
                    f"chain2627_{i}",
                )
            else:
                raise ValueError(f"chain_reverse must be 'combined' or 'printed', got {chain_reverse!r}")
    b.big_m["con_M"] = big_m
    b.big_m["con_m"] = small_m
    return bt, bkl, bc, xi
