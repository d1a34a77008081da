"""Travel cuts: a valid inequality that ties the chain reward (30) to the drag (3) it costs to earn.

Why. The LP relaxation of the paper's MILP collects chain reward with fractional ``b_chain``: the
hop rows (22), ``chi . xi - R <= M (1 - b~)``, let a hop be kilometres too long when ``b~ = 0.8``, so
the relays can "half-connect" while loitering at ``V_min`` near their start. On the Tables II/III
setting (N = 100, R = 3500) the root LP bound is -4094 against plans near -2761: the relaxation
pays no drag for the flight that a connected chain needs.

The cut. For UAV q and step i let ``delta_qi`` be the least polyhedral distance ``N_vel(p - p_q0)``
from q's start to any position p that q can hold in a connected chain at step i: the minimum over
positions of all UAVs with every directed hop inside its radius (``N_con(chi_pqi) <= R_pqi``, eqs.
(21)-(22) with ``b~ = 1``), every other UAV r within its reach ``N_vel(p_r - p_r0) <= i dt V_max_r``
and every UAV inside the derived position bounds (area, TIN box, lowest admissible altitude). It is
one small LP per (q, i). If ``b_chain_i = 1`` then, by (2), the triangle inequality of the norm and
(4) (``N_vel(v) <= V_approx``)::

    delta_qi <= N_vel(p_qi - p_q0) <= dt sum_{j<i} N_vel(v_qj) <= dt sum_{j<i} V_approx_qj

so ``delta_qi b_chain_i <= dt sum_{j=0}^{i-1} V_approx_qj`` holds for every feasible point (for
``b_chain_i = 0`` the right side is >= 0): the cut removes no integer solution and cannot change the
optimum. Where the LP is infeasible no chain is possible at step i and ``b_chain_i = 0`` is fixed
(this implies Algorithm 1's chain fixings, which look at one hop at a time). Relaxing the no-fly
boxes, collisions and terrain only makes ``delta`` smaller, i.e. the cut weaker, never invalid.
Radii and reach are inflated by ``1e-6`` relative (plus 1 um) and ``delta`` deflated likewise, so
LP tolerances cannot make the cut invalid.

With anchor boxes (:func:`.model_connectivity.build_anchor`, ours) a chain may also be claimed
with every UAV in its box: ``delta`` is then the smaller of the above and the least distance from
the start to the box, and a step is impossible only if neither way is open (:func:`_with_anchors`).

They tighten the LP relaxation (the root bound and the planner's solves: README, MILP and
planner benchmarks); their price is N x n_p small LPs in the model build.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

import numpy as np
import pulp
from scipy.optimize import linprog

from envs.core.chain import directed_hops
from envs.core.polyhedral import direction_set

from .instance import MILPInstance
from .model_base import Builder, affine
from .preprocess import derived_position_bounds

__all__ = ["TravelBounds", "chain_travel_bounds", "build_travel_cuts"]

_REL = 1e-6  # relative safety margin against LP tolerances
_ABS = 1e-6  # metres


@dataclass(frozen=True)
class TravelBounds:
    """Result of :func:`chain_travel_bounds`.

    Attributes:
        delta_m: ``(N, n_p)`` least polyhedral distance (metres) UAV q must have flown from its start
            for a connected chain at step i (row i - 1); ``inf`` where no chain is possible.
        chain_impossible: ``(N,)`` bool, no chain is possible at step i (``b_chain_i = 0``).
    """

    delta_m: np.ndarray
    chain_impossible: np.ndarray

    @property
    def n_cuts(self) -> int:
        return int(np.sum(np.isfinite(self.delta_m) & (self.delta_m > 0)))


def chain_travel_bounds(
    instance: MILPInstance, *, steps: Iterable[int] | None = None, previous: TravelBounds | None = None
) -> TravelBounds:
    """``delta_qi`` for every UAV and step (module docstring): ``N x n_p`` LPs in 3 n_p + 1 variables.

    ``delta`` at step i depends only on the radii of step i, so after a radius change only the
    steps whose radii changed need their LPs: ``steps`` (1-based) with ``previous`` (the bounds
    of the other steps) computes those alone.
    """
    inst = instance
    if (steps is None) != (previous is None):
        raise ValueError("chain_travel_bounds: give both steps and previous, or neither")
    n, n_p = inst.n_steps, inst.n_uav
    xc = direction_set(inst.d_con, unique=True)
    xv = direction_set(inst.d_vel, unique=True)
    hops = directed_hops(n_p)
    lo, hi = derived_position_bounds(inst)
    nv = 3 * n_p + 1  # positions of every UAV, then t = N_vel(p_q - p_q0)

    # hop rows: xi . (pos_a - pos_c) <= R_h (stations move to the right-hand side)
    hop_rows = []
    hop_const = []
    for a, c in hops:
        for x in xc:
            row = np.zeros(nv)
            const = 0.0
            for node, sg in ((a, 1.0), (c, -1.0)):
                st = inst.node_position(node)
                if st is None:
                    row[3 * (node - 1) : 3 * node] += sg * x
                else:
                    const += sg * float(x @ st)
            hop_rows.append(row)
            hop_const.append(const)
    A_hop = np.array(hop_rows).reshape(len(hops), xc.shape[0], nv)
    c_hop = np.array(hop_const).reshape(len(hops), xc.shape[0])

    # reach rows of UAV r: xi . p_r <= reach + xi . p_r0 (other UAVs), xi . p_q - t <= xi . p_q0 (q)
    reach_rows = np.zeros((n_p, xv.shape[0], nv))
    for r in range(n_p):
        reach_rows[r, :, 3 * r : 3 * r + 3] = xv
    reach_base = np.einsum("kj,rj->rk", xv, inst.p0_m)  # (n_p, K_vel)

    bounds = [(float(lo[j % 3]), float(hi[j % 3])) for j in range(3 * n_p)] + [(0.0, None)]
    cost = np.zeros(nv)
    cost[-1] = 1.0
    delta = np.full((n, n_p), np.inf)
    impossible = np.zeros(n, dtype=bool)
    todo = range(1, n + 1) if steps is None else sorted(set(int(i) for i in steps))
    if previous is not None:
        delta[:] = previous.delta_m
        impossible[:] = previous.chain_impossible
        for i in todo:
            delta[i - 1] = np.inf
            impossible[i - 1] = False
    for i in todo:
        R = inst.r_con_m[:, i - 1]
        b_hop = (R[:, None] - c_hop + _REL * (np.abs(R[:, None]) + np.abs(c_hop)) + _ABS).ravel()
        reach = i * inst.dt_s * inst.v_max_mps * (1 + _REL) + _ABS  # (n_p,)
        for q in range(n_p):
            A_r = reach_rows.copy()
            b_r = reach_base + reach[:, None]
            A_r[q, :, -1] = -1.0
            b_r[q] = reach_base[q]
            A = np.vstack([A_hop.reshape(-1, nv), A_r.reshape(-1, nv)])
            rhs = np.concatenate([b_hop, b_r.ravel()])
            res = linprog(cost, A_ub=A, b_ub=rhs, bounds=bounds, method="highs")
            if res.status == 2:  # infeasible: no chain at step i, whatever the UAVs do
                impossible[i - 1] = True
                break
            if res.status != 0:
                delta[i - 1, q] = 0.0  # no verdict: no cut
                continue
            delta[i - 1, q] = max(0.0, float(res.fun) * (1 - _REL) - _ABS)
    delta[impossible] = np.inf
    if inst.anchor_box_m is not None:
        _with_anchors(inst, delta, impossible, todo, xv, lo, hi)
    return TravelBounds(delta_m=delta, chain_impossible=impossible)


def _with_anchors(inst: MILPInstance, delta: np.ndarray, impossible: np.ndarray, todo: Iterable[int],
                  xv: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Anchored claims (:func:`.model_connectivity.build_anchor`): at a step where every UAV can
    reach its box, a chain may also be claimed with every UAV in its box, so the cut's distance is
    the smaller of the two, ``delta_qi <- min(delta_qi, d_q)`` with ``d_q`` the least ``N_vel``
    distance from q's start to its box (one LP per UAV), and the step is no longer impossible.
    In place, for the 1-based steps ``todo``."""
    box = inst.anchor_box_m
    assert box is not None
    n_p = inst.n_uav
    allowed = inst.anchor_steps if inst.anchor_steps is not None else np.ones(inst.n_steps, dtype=bool)
    d = np.full(n_p, np.inf)
    for q in range(n_p):
        blo, bhi = np.maximum(box[q, 0], lo), np.minimum(box[q, 1], hi)
        if np.any(blo > bhi):
            return  # some box lies outside the position bounds: no anchored claim anywhere
        # min t  s.t.  xi . x - t <= xi . p_q0, x in the box
        A = np.c_[xv, -np.ones(xv.shape[0])]
        res = linprog(np.r_[0.0, 0.0, 0.0, 1.0], A_ub=A, b_ub=xv @ inst.p0_m[q],
                      bounds=[(float(blo[j]), float(bhi[j])) for j in range(3)] + [(0.0, None)], method="highs")
        d[q] = max(0.0, float(res.fun) * (1 - _REL) - _ABS) if res.status == 0 else 0.0
    for i in todo:
        reach = i * inst.dt_s * inst.v_max_mps * (1 + _REL) + _ABS
        if not allowed[i - 1] or np.any(d > reach):
            continue
        delta[i - 1] = np.minimum(delta[i - 1], d)
        impossible[i - 1] = False


def build_travel_cuts(
    b: Builder, V_approx: np.ndarray, b_chain: np.ndarray, travel: TravelBounds, steps: Iterable[int] | None = None
) -> list[str]:
    """Add ``delta_qi b_chain_i <= dt sum_{j<i} V_approx_qj`` and fix ``b_chain_i = 0`` where no chain
    is possible, for every step (or the 1-based ``steps``). Returns the names of the rows added."""
    inst = b.instance
    n, n_p = inst.n_steps, inst.n_uav
    dt = float(inst.dt_s)
    added: list[str] = []
    for i in range(1, n + 1) if steps is None else sorted(set(int(i) for i in steps)):
        bc = b_chain[i - 1]
        if travel.chain_impossible[i - 1]:
            bc.upBound = 0
            continue
        if bc.upBound == 0:
            continue
        for q in range(n_p):
            d = float(travel.delta_m[i - 1, q])
            if not d > 0:
                continue
            # (cut) delta_qi b_chain_i - dt sum_{j<i} V_approx_qj <= 0
            terms = [(d, bc)] + [(-dt, V_approx[j, q]) for j in range(i)]
            added.append(b.add(affine(terms), pulp.LpConstraintLE, 0.0, f"travel_{q + 1}_{i}"))
    return added
