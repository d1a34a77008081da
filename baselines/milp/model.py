"""The paper's MILP (eqs. 2-46) as a PuLP model, in two formulations.

``build_model(instance, formulation=...)`` returns a :class:`MILPModel`: the ``pulp.LpProblem`` and
handles to every variable under the paper's names. Constraint families live in
:mod:`.model_dynamics` ((2), (4)-(5), (7), (9)-(11), (13)-(15), (20)), :mod:`.model_safety`
((16)-(19), (31)-(41)) and :mod:`.model_connectivity` ((21)-(30), (46)); each module's docstring
derives its big-M values and states, for every ``compact`` reduction, why the optimum is unchanged.

Formulations:

- ``"paper"``: the model as printed (with its errors corrected where it is invalid: big-M of (5)
  and of (16)-(18), the chain's reverse implication; see the module docstrings), with the 32 printed
  (k, l) pairs of (6), the iff binaries ``b_pqikl`` and (22)-(29), big-M values from the area bounds.
- ``"compact"``: the same optimum with fewer binaries and rows: no reverse implications (23),
  (25)-(27), one ``b~`` per hop and step (shared by the two directions of a hop when their radii are
  equal), distinct directions only, big-M values and variable bounds from per-step reachability,
  and no disjuncts that the bounds decide.

Index conventions of the handles (all numpy object arrays): ``p (N+1, n_p, 3)`` with row 0 the
constants ``p_p0``; ``v (N, n_p, 3)``; ``V_approx (N, n_p)``; ``b_vel (N, n_p, m_vel)``;
``w_acc (N-1, n_p, 3)``; per-step families for i = 1..N stored at row ``i - 1``: ``b_obs (N, n_p, n_o,
6)``, ``b_col (N, n_pairs, 6)``, ``lam_tin (N, n_p, m)``, ``b_tin (N, n_p, T)``, ``h_tin (N, n_p)``,
``b_con_tilde (n_hops, N)``, ``b_con (n_hops, N, K)`` (paper only), ``b_chain (N,)``. Absent entries
(compact reductions) are None.

The objective (45) is ``J = J_drag + J_acc + J_gravity + J_chain``. Its constant part
(``objective_constant``) multiplies a variable fixed at 1: PuLP's solver interfaces drop an
objective's constant, and this way every solver's objective, bound and relative gap are J's own.

Deviations from the printed paper (both formulations unless stated), and why:

1. (8) has the wrong sign; M of (5) is ``(1 + alpha) V_max``, valid and tight (model_dynamics).
2. (6): 32 (k, l) pairs but 26 directions for D = 8; ``paper`` keeps the 32, ``compact`` the 26.
   (7) has its index ranges transposed relative to (4)-(5): same set, read as such.
3. (16)-(18): the printed M = x_o_max - x_o_min is too small; we use x_o_max - x_min etc.
   (model_safety). (31)-(33) index their M's inconsistently; one M per side.
4. (12) as printed rewards ending high; ``gravity_sign="climb"`` (default) charges g_p (z_N - z_0),
   ``"paper"`` reproduces g_p (z_0 - z_{N-1}).
5. (23): the epsilon band excludes ``0 < chi . xi - R < eps`` (paper only; eps_con = 1 m default).
6. (26)-(27) literally force all-backward-up whenever all-forward-up; wrong for R_pq != R_qp.
   ``paper`` uses the intended "all directed hops up => b_chain = 1" by default
   (``chain_reverse="printed"`` for the literal rows). (model_connectivity)
7. Algorithms 1 and 2 use Euclidean distances and speeds, invalid for the polyhedral model, and
   Algorithm 1 has its cases swapped; corrected in :mod:`.preprocess`.
8. Velocity bounds ``|v_j| <= V_max c_j`` (implied by (4), (20)) are added as variable bounds.
9. Optional: ``v_prev`` adds ``r . |v_0 - v_prev|`` to J_acc (receding horizon; not in the paper).
10. ``compact`` adds valid travel cuts (:mod:`.travel`, ``travel_cuts``): a chain at step i needs
    the UAVs to have flown to it, and flying costs drag. They cut off only fractional points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pulp

from envs.core.chain import directed_hops

from .instance import TOLERANCE_MARGIN_M, MILPInstance
from .matrix import RowMatrix, Snapshot
from .model_base import Builder, DisjunctionGroup, Formulation, Problem, affine
from .model_connectivity import (
    ChainReverse,
    Connectivity,
    add_connectivity_step,
    add_link_floor_step,
    build_connectivity,
    remove_connectivity_step,
)
from .model_dynamics import build_acceleration, build_positions, build_speed
from .model_safety import build_collision, build_no_fly, build_terrain
from .preprocess import (
    CommFixings,
    TerrainFixings,
    preprocess_communication,
    preprocess_terrain,
    reach_bounds,
)
from .travel import TravelBounds, build_travel_cuts, chain_travel_bounds

__all__ = ["MILPModel", "build_model", "StartViolation"]


@dataclass
class StartViolation:
    """A row of the model that a start assignment violates."""

    name: str
    violation: float


@dataclass
class MILPModel:
    """A built MILP: the PuLP problem, variable handles and bookkeeping.

    ``instance`` is the instance as given; ``solver_instance`` the one the rows are built from
    (``instance.tightened(tolerance_margin_m)``, see :func:`build_model`). Between the solves of
    Algorithm 3 one model can be kept and changed in place with :meth:`set_radii` (the radii
    ``R_pqi``) and :meth:`set_chain_bound` (the bound (46)); a warm start is passed to
    :func:`baselines.milp.solve.solve` per solve. Everything else (vehicle, boxes, terrain,
    objective) is fixed at build time.
    """

    instance: MILPInstance
    formulation: Formulation
    problem: pulp.LpProblem
    objective_constant: float
    objective_one: pulp.LpVariable
    p: np.ndarray
    v: np.ndarray
    V_approx: np.ndarray
    b_vel: np.ndarray
    w_acc: np.ndarray
    w_acc_prev: np.ndarray | None
    b_obs: np.ndarray
    b_col: np.ndarray
    col_pairs: list[tuple[int, int]]
    lam_tin: np.ndarray
    b_tin: np.ndarray
    h_tin: np.ndarray
    b_con_tilde: np.ndarray
    b_con: np.ndarray | None
    b_chain: np.ndarray
    vel_directions: np.ndarray
    con_directions: np.ndarray
    groups: list[DisjunctionGroup]
    big_m: dict[str, Any]
    comm_fixings: CommFixings | None
    terrain_fixings: TerrainFixings | None
    travel: TravelBounds | None
    n_travel_cuts: int
    chain_reverse: str
    bounds_consistent: bool
    build_time_s: float
    notes: list[str] = field(default_factory=list)
    solver_instance: MILPInstance | None = None
    tolerance_margin_m: float = 0.0
    _builder: Builder | None = field(default=None, repr=False)
    _connectivity: Connectivity | None = field(default=None, repr=False)
    _travel_rows: list[list[str]] = field(default_factory=list, repr=False)
    link_floor_m: np.ndarray | None = None
    """``(n_p, N)`` link floors in force (metres; None: none), see :meth:`set_link_floors`."""
    _floor_rows: list[list[str]] = field(default_factory=list, repr=False)
    b_anchor: np.ndarray | None = None
    """``(N,)`` the anchored-claim binaries ``b_anchor_i`` (None: no anchor boxes), see
    :func:`.model_connectivity.build_anchor` and :meth:`set_anchor_steps`."""
    anchor_reachable: np.ndarray | None = None
    """``(N,)`` bool: every UAV's anchor box meets its position bounds at step i (None: no boxes)."""

    _row_matrix: RowMatrix | None = field(default=None, repr=False)
    polish_solver_s: float = 0.0
    """Seconds HiGHS has spent in this model's polish and carry-over solves
    (:func:`.solve.polish_starts`), summed over the model's life."""

    def __post_init__(self) -> None:
        if self.solver_instance is None:
            self.solver_instance = self.instance

    @property
    def rows(self) -> RowMatrix:
        """The model's rows as arrays (:class:`.matrix.RowMatrix`), kept in step with the problem."""
        if self._row_matrix is None or self._row_matrix.problem is not self.problem:
            self._row_matrix = RowMatrix(self.problem)
        return self._row_matrix

    def snapshot(self) -> Snapshot:
        """The rows and columns now as a sparse matrix (:meth:`.matrix.RowMatrix.snapshot`)."""
        return self.rows.snapshot()

    # ------------------------------------------------------------------ changes between solves
    def set_radii(self, r_con_m: Any) -> np.ndarray:
        """Change the radii ``R_pqi`` in place, for the next solve of this model.

        ``r_con_m``: metres, a scalar, ``(n_hops,)`` per directed hop or ``(n_hops, N)`` (hop order
        of :func:`envs.core.chain.directed_hops`, column ``i - 1`` for step i): the radii the solver
        is to use (the planner passes its ``R - radius_margin_m``). Only the steps whose radii
        change are rebuilt: their rows (22)-(29), big-M values, Algorithm 1 fixings (if the model
        has them) and travel cuts (with their LPs); every other row, the variables and the
        objective stay. The result has the same optimum as :func:`build_model` on
        ``instance.with_radius(r_con_m)`` with the same options; it may differ from it in row
        order and in keeping two ``b~`` of a symmetric hop apart once their radii have differed.
        :attr:`instance` and :attr:`solver_instance` carry the new radii afterwards.

        Returns the 1-based steps that were rebuilt.
        """
        new = self.instance.with_radius(r_con_m)
        changed = np.nonzero(np.any(new.r_con_m != self.instance.r_con_m, axis=0))[0] + 1
        self.instance = new
        assert self.solver_instance is not None and self._builder is not None and self._connectivity is not None
        self.solver_instance = self.solver_instance.replace(r_con_m=new.r_con_m)
        if changed.size == 0:
            return changed
        b, con = self._builder, self._connectivity
        b.instance = self.solver_instance
        if self.comm_fixings is not None:
            self.comm_fixings = preprocess_communication(self.solver_instance)
        for i in changed:
            for name in self._travel_rows[i - 1]:
                b.remove(name)
            self._travel_rows[i - 1] = []
            remove_connectivity_step(b, con, int(i))
            add_connectivity_step(b, self.p, con, self.comm_fixings, int(i))
        if self.travel is not None:
            self.travel = chain_travel_bounds(self.solver_instance, steps=changed, previous=self.travel)
            rows = build_travel_cuts(b, self.V_approx, self.b_chain, self.travel, steps=changed)
            for i, names in enumerate(_rows_by_step(rows, self.instance.n_steps)):
                self._travel_rows[i].extend(names)
            self.n_travel_cuts = sum(len(r) for r in self._travel_rows)
        return changed

    def set_link_floors(self, floors_m: np.ndarray | None) -> np.ndarray:
        """Set the link floors ``z_qi >= F_qi b_chain_i`` in place (not in the paper; see
        :func:`.model_connectivity.add_link_floor_step` and :mod:`baselines.link_floors`).

        ``floors_m``: ``(n_p, N)`` metres above the datum (column ``i - 1`` for step i; 0 or below
        the altitude bound: no row), or None for none. Only the steps whose floors change are
        rebuilt. ``compact`` only (ValueError otherwise, unless every floor is 0). Returns the
        1-based steps rebuilt.
        """
        n, n_p = self.instance.n_steps, self.instance.n_uav
        new = np.zeros((n_p, n)) if floors_m is None else np.asarray(floors_m, dtype=np.float64)
        if new.shape != (n_p, n) or not np.all(np.isfinite(new)):
            raise ValueError(f"link floors: expected finite metres of shape {(n_p, n)}, got {np.shape(floors_m)}")
        old = self.link_floor_m if self.link_floor_m is not None else np.zeros((n_p, n))
        changed = np.nonzero(np.any(new != old, axis=0))[0] + 1
        if changed.size == 0:
            return changed  # the instances already carry these floors
        if self.formulation != "compact":
            raise ValueError("link floors need the compact formulation")
        assert self._builder is not None
        if not self._floor_rows:
            self._floor_rows = [[] for _ in range(n)]
        b = self._builder
        for i in changed:
            for name in self._floor_rows[i - 1]:
                b.remove(name)
            self._floor_rows[i - 1] = add_link_floor_step(b, self.p, self.b_chain, new, int(i), self.b_anchor)
        self.link_floor_m = None if not np.any(new > 0) else new.copy()
        self.instance = self.instance.replace(link_floor_m=self.link_floor_m)
        self.solver_instance = self.solver_instance.replace(link_floor_m=self.link_floor_m)
        b.instance = self.solver_instance
        return changed

    def set_anchor_steps(self, allowed: np.ndarray | None) -> int:
        """Allow anchored claims at the steps where ``allowed`` ``(N,)`` is True (None: every step)
        and forbid them elsewhere (``b_anchor_i = 0``), in place; steps whose boxes the UAVs cannot
        reach stay forbidden. No-op without anchor boxes. Returns the steps now allowed."""
        if self.b_anchor is None:
            return 0
        n = self.instance.n_steps
        ok = np.ones(n, dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
        if ok.shape != (n,):
            raise ValueError(f"anchor steps: expected shape {(n,)}, got {ok.shape}")
        assert self.anchor_reachable is not None and self.solver_instance is not None
        ok = ok & self.anchor_reachable
        for r in range(n):
            self.b_anchor[r].upBound = 1 if ok[r] else 0
        steps = None if allowed is None else np.asarray(allowed, dtype=bool).copy()
        self.instance = self.instance.replace(anchor_steps=steps)
        self.solver_instance = self.solver_instance.replace(anchor_steps=steps)
        return int(ok.sum())

    def set_chain_bound(self, j_chain_max: float | None) -> None:
        """Set the bound (46) ``J_chain <= j_chain_max`` (J's units; None: no bound) in place, for
        the next solve; :attr:`instance` and :attr:`solver_instance` carry it afterwards."""
        assert self.solver_instance is not None and self._builder is not None
        self.instance = self.instance.replace(j_chain_max=j_chain_max)
        self.solver_instance = self.solver_instance.replace(j_chain_max=j_chain_max)
        b = self._builder
        b.instance = self.solver_instance
        if self.problem.get_constraint_by_name(_CHAIN_BOUND_ROW) is not None:
            b.remove(_CHAIN_BOUND_ROW)
        _add_chain_bound(b, self.b_chain, self.solver_instance.j_chain_max)

    # ------------------------------------------------------------------ sizes
    @property
    def n_variables(self) -> int:
        return len(self.problem.variables())

    @property
    def n_constraints(self) -> int:
        return len(self.problem.constraints())

    def _binaries(self) -> list[pulp.LpVariable]:
        return [v for v in self.problem.variables() if v.cat == pulp.LpInteger]

    @property
    def n_binaries(self) -> int:
        """Binary variables in the model (including those fixed by preprocessing)."""
        return len(self._binaries())

    @property
    def n_free_binaries(self) -> int:
        """Binary variables not fixed by their bounds."""
        return sum(1 for v in self._binaries() if (v.upBound if v.upBound is not None else 1) > (v.lowBound or 0))

    def size(self) -> dict[str, int]:
        return {
            "variables": self.n_variables,
            "binaries": self.n_binaries,
            "free_binaries": self.n_free_binaries,
            "constraints": self.n_constraints,
        }

    def connectivity_binaries(self) -> list[pulp.LpVariable]:
        """The binaries of (21)-(29): ``b~`` (each shared one once), ``b_pqikl`` (paper), ``b_chain``
        and ``b_anchor`` (anchored claims, if any)."""
        seen: set[str] = set()
        out: list[pulp.LpVariable] = []
        arrays = [self.b_con_tilde, self.b_chain] + ([self.b_con] if self.b_con is not None else [])
        arrays += [self.b_anchor] if self.b_anchor is not None else []
        for arr in arrays:
            for var in np.asarray(arr, dtype=object).ravel():
                if var is not None and var.name not in seen:
                    seen.add(var.name)
                    out.append(var)
        return out

    # ------------------------------------------------------------------ warm starts
    def start_values(self, positions_m: np.ndarray, velocities_mps: np.ndarray) -> dict[pulp.LpVariable, float]:
        """A full assignment of every variable from a trajectory, auxiliaries set consistently.

        ``V_approx = max(N_vel(v), V_min)`` with ``b_vel`` on a maximising direction; ``w = |dv|``;
        each disjunct's binary is 0 where its side holds, else 1; ``b_tin``/``lam_tin`` from the
        triangle under the UAV (barycentric weights); ``b~`` (and ``b_pqikl``) from the geometry;
        ``b_anchor`` = every UAV in its anchor box (if the model has boxes); ``b_chain`` = all hops
        up or anchored (and every UAV at its link floor). Binaries fixed by preprocessing keep their fixed values. If the
        trajectory is feasible, so is the assignment (check with :meth:`start_violations`).
        """
        inst = self.solver_instance
        assert inst is not None
        n, n_p = inst.n_steps, inst.n_uav
        P = np.asarray(positions_m, dtype=float)
        Vv = np.asarray(velocities_mps, dtype=float)
        if P.shape != (n + 1, n_p, 3) or Vv.shape != (n, n_p, 3):
            raise ValueError(
                f"start trajectory: expected positions {(n + 1, n_p, 3)} and velocities {(n, n_p, 3)}, "
                f"got {P.shape} and {Vv.shape}"
            )
        val: dict[pulp.LpVariable, float] = {self.objective_one: 1.0}
        self._start_motion(val, P, Vv)
        self._start_disjunctions(val, P)
        self._start_terrain(val, P)
        self._start_connectivity(val, P)
        return val

    def _start_motion(self, val: dict[pulp.LpVariable, float], P: np.ndarray, Vv: np.ndarray) -> None:
        """Into ``val``: positions ``P (N+1, n_p, 3)`` m, velocities ``Vv (N, n_p, 3)`` m/s, the speed
        (4), (5), (7), (20) and acceleration (10)-(11) auxiliaries of :meth:`start_values`."""
        inst = self.solver_instance
        assert inst is not None
        n, n_p = inst.n_steps, inst.n_uav
        for i in range(1, n + 1):
            for q in range(n_p):
                for j in range(3):
                    val[self.p[i, q, j]] = P[i, q, j]
        for i in range(n):
            for q in range(n_p):
                for j in range(3):
                    val[self.v[i, q, j]] = Vv[i, q, j]
        # speed (4), (5), (7), (20)
        dots = Vv @ self.vel_directions.T  # (N, n_p, m)
        for i in range(n):
            for q in range(n_p):
                k = int(np.argmax(dots[i, q]))
                val[self.V_approx[i, q]] = max(float(dots[i, q, k]), float(inst.v_min_mps[q]))
                for kk in range(self.b_vel.shape[2]):
                    val[self.b_vel[i, q, kk]] = 1.0 if kk == k else 0.0
        # acceleration (10)-(11)
        for i in range(n - 1):
            for q in range(n_p):
                for j in range(3):
                    if self.w_acc[i, q, j] is not None:
                        val[self.w_acc[i, q, j]] = abs(Vv[i + 1, q, j] - Vv[i, q, j])
        if self.w_acc_prev is not None:
            for q in range(n_p):
                for j in range(3):
                    if self.w_acc_prev[q, j] is not None:
                        val[self.w_acc_prev[q, j]] = abs(Vv[0, q, j] - inst.v_prev_mps[q, j])

    def _start_disjunctions(self, val: dict[pulp.LpVariable, float], P: np.ndarray) -> None:
        """Into ``val``: each disjunct's binary of (16)-(19), (31)-(34), 0 where its side holds."""
        for g in self.groups:
            if g.kind == "obs":
                x = P[g.step, g.uavs[0]]
            else:
                x = P[g.step, g.uavs[0]] - P[g.step, g.uavs[1]]
            for d in g.disjuncts:
                if d.binary is None:
                    continue
                holds = (x[d.axis] >= d.bound - 1e-9) if d.sign > 0 else (x[d.axis] <= d.bound + 1e-9)
                val[d.binary] = 0.0 if holds else 1.0

    def _start_terrain(self, val: dict[pulp.LpVariable, float], P: np.ndarray) -> None:
        """Into ``val``: ``b_tin``, ``lam_tin`` and ``h_tin`` (35)-(41) from the triangle under each UAV."""
        inst = self.solver_instance
        assert inst is not None
        n, n_p = inst.n_steps, inst.n_uav
        tin = inst.tin_data
        n_t = tin.triangles.shape[0]
        allowed = np.array([[[(b.upBound is None or b.upBound > 0) for b in self.b_tin[i, q]] for q in range(n_p)]
                            for i in range(n)], dtype=bool).reshape(n * n_p, n_t)
        tri, bary = _locate(tin, P[1:, :, :2].reshape(n * n_p, 2), allowed)
        lam = np.zeros((n * n_p, tin.vertices_m.shape[0]))
        rows = np.nonzero(tri >= 0)[0]
        for c in range(3):
            np.add.at(lam, (rows, tin.triangles[tri[rows], c]), bary[rows, c])
        h = lam @ tin.vertices_m[:, 2]
        for i in range(1, n + 1):
            for q in range(n_p):
                k = (i - 1) * n_p + q
                for l, var in enumerate(self.lam_tin[i - 1, q]):
                    val[var] = float(lam[k, l])
                for tt, var in enumerate(self.b_tin[i - 1, q]):
                    val[var] = 1.0 if tt == tri[k] else 0.0
                val[self.h_tin[i - 1, q]] = float(h[k])

    def _start_connectivity(self, val: dict[pulp.LpVariable, float], P: np.ndarray) -> None:
        """Into ``val``: ``b~`` (and ``b_pqikl``) from the geometry, ``b_anchor`` and ``b_chain``
        (21)-(29) of :meth:`start_values`."""
        inst = self.solver_instance
        assert inst is not None
        n, n_p = inst.n_steps, inst.n_uav
        hops = directed_hops(n_p)
        for i in range(1, n + 1):
            r = i - 1
            all_up = True
            for h, (a, c) in enumerate(hops):
                chi = _node_pos(inst, P, a, i) - _node_pos(inst, P, c, i)
                proj = self.con_directions @ chi - inst.r_con_m[h, r]
                up = bool(np.all(proj <= 1e-7))
                var = self.b_con_tilde[h, r]
                if var.upBound == 0:
                    up_v = 0.0
                elif var.lowBound == 1:
                    up_v = 1.0
                else:
                    up_v = 1.0 if up else 0.0
                if self.b_con is not None:
                    for k in range(self.b_con.shape[2]):
                        val[self.b_con[h, r, k]] = 1.0 if proj[k] <= 1e-7 else 0.0
                    up_v = 1.0 if up else 0.0
                # a shared binary gets the same value from both directions
                val[var] = min(val.get(var, 1.0), up_v) if var in val else up_v
                all_up = all_up and up_v == 1.0
            if self.b_anchor is not None:
                # anchored claim: every UAV in its box (and the step allowed)
                box = inst.anchor_box_m
                inside = bool(np.all(P[i] >= box[:, 0] - 1e-9) and np.all(P[i] <= box[:, 1] + 1e-9))
                anc = 1.0 if inside and self.b_anchor[r].upBound != 0 else 0.0
                val[self.b_anchor[r]] = anc
                all_up = all_up or anc == 1.0
            if self.link_floor_m is not None and not (self.b_anchor is not None and val[self.b_anchor[r]] == 1.0):
                all_up = all_up and bool(np.all(P[i, :, 2] >= self.link_floor_m[:, r] - 1e-9))
            bc = self.b_chain[r]
            val[bc] = 0.0 if bc.upBound == 0 else (1.0 if all_up else 0.0)

    def set_start(self, values: dict[pulp.LpVariable, float]) -> None:
        """``setInitialValue`` on every variable, integers rounded and all values clipped to bounds."""
        for var, x in values.items():
            var.setInitialValue(clean_start_value(var, x))

    def start_violations(self, values: dict[pulp.LpVariable, float], tol: float = 1e-6) -> list[StartViolation]:
        """Rows violated by an assignment by more than ``tol * max(1, |rhs|)`` (and bound violations,
        and ``unset:`` for a variable without a value), rows in the problem's order."""
        snap = self.snapshot()
        x = snap.values(values)
        unset = np.isnan(x)
        excess = snap.row_excess(np.where(unset, 0.0, x))
        scale = tol * np.maximum(1.0, np.abs(snap.constant))
        out = [StartViolation(snap.names[r], float(excess[r])) for r in np.nonzero(excess > scale)[0]]
        lo, hi = snap.bounds()
        with np.errstate(invalid="ignore"):
            below = lo - x > tol * np.maximum(1.0, np.abs(lo))
            above = x - hi > tol * np.maximum(1.0, np.abs(hi))
        for j in np.nonzero(unset | below | above)[0]:
            if unset[j]:
                out.append(StartViolation(f"unset:{snap.variables[j].name}", float("nan")))
                continue
            if below[j]:
                out.append(StartViolation(f"lb:{snap.variables[j].name}", float(lo[j] - x[j])))
            if above[j]:
                out.append(StartViolation(f"ub:{snap.variables[j].name}", float(x[j] - hi[j])))
        return out

    def objective_of(self, values: dict[pulp.LpVariable, float]) -> float:
        """J of an assignment (including the constant)."""
        obj = self.problem.objective
        return float(obj.constant + sum(c * values.get(v, 0.0) for v, c in obj.items()))


def clean_start_value(var: pulp.LpVariable, x: float) -> float:
    """A start value the solver accepts: integers rounded, then clipped to the variable's bounds."""
    x = float(x)
    if var.cat == pulp.LpInteger:
        x = float(round(x))
    if var.lowBound is not None:
        x = max(x, float(var.lowBound))
    if var.upBound is not None:
        x = min(x, float(var.upBound))
    return x


def _node_pos(inst: MILPInstance, P: np.ndarray, node: int, i: int) -> np.ndarray:
    st = inst.node_position(node)
    return st if st is not None else P[i, node - 1]


def _locate(tin, xy: np.ndarray, allowed: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Triangle containing each point ``xy (M, 2)`` (metres) and its barycentric weights ``(M, 3)``:
    of the triangles ``allowed (M, T)`` for the point if any, the one with the largest smallest
    weight (the first such on ties; degenerate triangles never); -1 where there is none."""
    v = tin.vertices_m[tin.triangles][:, :, :2]  # (T, 3, 2)
    a, e1, e2 = v[:, 0], v[:, 1] - v[:, 0], v[:, 2] - v[:, 0]
    det = e1[:, 0] * e2[:, 1] - e2[:, 0] * e1[:, 1]  # (T,)
    good = np.abs(det) >= 1e-12
    safe = np.where(good, det, 1.0)
    dx = xy[:, None, 0] - a[None, :, 0]
    dy = xy[:, None, 1] - a[None, :, 1]
    s0 = (e2[None, :, 1] * dx - e2[None, :, 0] * dy) / safe  # Cramer's rule, (M, T)
    s1 = (e1[None, :, 0] * dy - e1[None, :, 1] * dx) / safe
    bary = np.stack([1.0 - s0 - s1, s0, s1], axis=-1)  # (M, T, 3)
    score = np.where(good[None, :], bary.min(axis=-1), -np.inf)
    ok = allowed & good[None, :]
    # lexicographic (allowed, score): an allowed triangle beats any other
    key = np.where(ok, score, -np.inf)
    has_ok = ok.any(axis=1)
    t = np.where(has_ok, np.argmax(key, axis=1), np.argmax(score, axis=1))
    t = np.where(good.any(), t, -1)
    m = np.arange(xy.shape[0])
    w = np.clip(bary[m, np.maximum(t, 0)], 0.0, None)
    w = w / np.where(w.sum(axis=1, keepdims=True) > 0, w.sum(axis=1, keepdims=True), 1.0)
    return t, w


@dataclass
class _Objective:
    """The objective (45) as ``sum c * var + constant``: ``terms`` ``[(c, var)]``, ``constant`` in J's units."""

    terms: list[tuple[float, pulp.LpVariable]]
    constant: float


def build_model(
    instance: MILPInstance,
    *,
    formulation: Formulation = "compact",
    preprocess_comm: bool = False,
    preprocess_tin: bool = False,
    chain_reverse: ChainReverse = "combined",
    travel_cuts: bool | None = None,
    tolerance_margin_m: float = TOLERANCE_MARGIN_M,
    name: str = "skyrelay_milp",
) -> MILPModel:
    """Build the MILP of ``instance``.

    Steps, top to bottom: the instance tightened by ``tolerance_margin_m``; the position bounds
    that big-M values derive from; the optional Algorithm 1 / 2 fixings; one constraint family after
    another in the paper's order; the travel cuts; the objective (45); the bound (46).

    Args:
        formulation: ``"compact"`` (default) or ``"paper"``; same optimum (see module docstring).
        preprocess_comm: apply Algorithm 1 fixings (``b~``, ``b_chain``) as bounds.
        preprocess_tin: apply Algorithm 2 fixings (``b_tin = 0``) as bounds.
        chain_reverse: paper formulation only: ``"combined"`` (default, the intended logic) or
            ``"printed"`` (26)-(27) as printed; see :mod:`.model_connectivity`.
        travel_cuts: add the valid travel cuts of :mod:`.travel` (chain reward needs the drag of the
            flight to the chain); None: on for ``compact``, off for ``paper`` (the model as printed).
        tolerance_margin_m: the rows are those of ``instance.tightened(tolerance_margin_m)``
            (:data:`~baselines.milp.instance.TOLERANCE_MARGIN_M`, 1 cm: area, no-fly and collision
            boxes and d_TIN moved inward) so that a plan the solver accepts within
            its feasibility tolerance still passes the evaluator's exact checks; 0: the rows as
            given.
    """
    if formulation not in ("compact", "paper"):
        raise ValueError(f"formulation must be 'compact' or 'paper', got {formulation!r}")
    t0 = time.perf_counter()
    inst = instance.tightened(tolerance_margin_m)
    b = _builder(inst, formulation, name)
    comm_fix = preprocess_communication(inst) if preprocess_comm else None
    tin_fix = preprocess_terrain(inst) if preprocess_tin else None

    # (2), (13)-(15)
    p, v = build_positions(b)
    # (4), (5), (7), (20)
    V, bvel, xi_vel = build_speed(b, v)
    # (9)-(11)
    w, w_prev = build_acceleration(b, v)
    # (16)-(19)
    b_obs = build_no_fly(b, p)
    # (31)-(34)
    b_col, pairs = build_collision(b, p)
    # (35)-(41)
    lam, btin, h = build_terrain(b, p, tin_fix)
    # (21)-(29), and anchored claims (ours) if the instance has anchor boxes
    con = build_connectivity(b, p, comm_fix, chain_reverse)
    travel, travel_rows = _travel_cuts(b, inst, formulation, travel_cuts, V, con.b_chain)
    obj, one = _set_objective(b, inst, p, V, w, w_prev, con.b_chain)
    floor_rows = _link_floor_rows(b, inst, p, con)

    return MILPModel(
        instance=instance,
        formulation=formulation,
        problem=b.problem,
        objective_constant=float(obj.constant),
        objective_one=one,
        p=p,
        v=v,
        V_approx=V,
        b_vel=bvel,
        w_acc=w,
        w_acc_prev=w_prev,
        b_obs=b_obs,
        b_col=b_col,
        col_pairs=pairs,
        lam_tin=lam,
        b_tin=btin,
        h_tin=h,
        b_con_tilde=con.b_con_tilde,
        b_con=con.b_con,
        b_chain=con.b_chain,
        vel_directions=xi_vel,
        con_directions=con.directions,
        groups=b.groups,
        big_m=b.big_m,
        comm_fixings=comm_fix,
        terrain_fixings=tin_fix,
        travel=travel,
        n_travel_cuts=len(travel_rows),
        chain_reverse=chain_reverse if formulation == "paper" else "n/a",
        bounds_consistent=b.bounds_ok,
        build_time_s=time.perf_counter() - t0,
        notes=b.notes,
        solver_instance=inst,
        tolerance_margin_m=float(tolerance_margin_m),
        _builder=b,
        _connectivity=con,
        _travel_rows=_rows_by_step(travel_rows, inst.n_steps),
        link_floor_m=inst.link_floor_m,
        _floor_rows=floor_rows,
        b_anchor=con.b_anchor,
        anchor_reachable=con.anchor_reachable,
    )


def _travel_cuts(b: Builder, inst: MILPInstance, formulation: Formulation, travel_cuts: bool | None,
                 V: np.ndarray, b_chain: np.ndarray) -> tuple[TravelBounds | None, list]:
    """The valid travel cuts (not in the paper: chain at step i => the drag of the flight to the
    chain), when on (None: on for ``compact``); returns the bounds and the rows (empty when off)."""
    use_travel = (formulation == "compact") if travel_cuts is None else bool(travel_cuts)
    travel = chain_travel_bounds(inst) if use_travel else None
    return travel, build_travel_cuts(b, V, b_chain, travel) if travel is not None else []


def _set_objective(b: Builder, inst: MILPInstance, p: np.ndarray, V: np.ndarray, w: np.ndarray,
                   w_prev: np.ndarray | None, b_chain: np.ndarray) -> tuple[_Objective, pulp.LpVariable]:
    """Set the objective (45), J = J_drag + J_acc + J_gravity + J_chain, and add the bound (46)
    J_chain <= J_chain_prev + gamma eps_chain (given as ``j_chain_max``). Returns the objective and
    the variable fixed at 1 that carries its constant: PuLP's solver interfaces drop an objective
    constant, and on the variable every solver sees the true J (reported objectives, bounds and
    relative gaps are J's)."""
    obj = _objective(inst, p, V, w, w_prev, b_chain)
    one = b.problem.add_variable("objective_constant_one", 1, 1)
    b.problem.setObjective(affine(obj.terms + [(obj.constant, one)]))
    _add_chain_bound(b, b_chain, inst.j_chain_max)
    return obj, one


def _link_floor_rows(b: Builder, inst: MILPInstance, p: np.ndarray, con: Any) -> list[list]:
    """The link-floor rows per step (not in the paper: a claimed chain needs every UAV at or above
    its floor); empty lists when the instance has no floors."""
    if inst.link_floor_m is None:
        return [[] for _ in range(inst.n_steps)]
    return [add_link_floor_step(b, p, con.b_chain, inst.link_floor_m, i, con.b_anchor) for i in range(1, inst.n_steps + 1)]


def _builder(inst: MILPInstance, formulation: Formulation, name: str) -> Builder:
    """The builder state: an empty problem and the position bounds the big-M values derive from
    (``compact``: per-step reach; ``paper``: the area (13)-(15) for i >= 1, ``p_p0`` at i = 0)."""
    prob = Problem(name, pulp.LpMinimize)
    if formulation == "compact":
        lo, hi, ok = reach_bounds(inst, use_derived=True)
    else:
        n = inst.n_steps
        lo = np.broadcast_to(inst.area_min_m, (n + 1, inst.n_uav, 3)).copy()
        hi = np.broadcast_to(inst.area_max_m, (n + 1, inst.n_uav, 3)).copy()
        lo[0] = hi[0] = inst.p0_m
        ok = True
    b = Builder(instance=inst, formulation=formulation, problem=prob, lo=lo, hi=hi, bounds_ok=ok)
    if not ok:
        b.notes.append("reach bounds empty somewhere: the instance is infeasible")
    return b


def _objective(
    inst: MILPInstance,
    p: np.ndarray,
    V: np.ndarray,
    w: np.ndarray,
    w_prev: np.ndarray | None,
    bc: np.ndarray,
) -> _Objective:
    """(45): the terms of (3), (9), (12) per UAV and of (30), with J's constant part."""
    n, n_p = inst.n_steps, inst.n_uav
    terms: list = []
    const = 0.0
    for q in range(n_p):
        tp, vc = float(inst.t_p[q]), float(inst.v_cruise_mps[q])
        for i in range(n):
            # (3) t_p (Vc^2 + 2 Vc (V_approx - Vc)) = 2 t_p Vc V_approx - t_p Vc^2
            terms.append((2.0 * tp * vc, V[i, q]))
            const -= tp * vc * vc
        for j in range(3):
            rj = float(inst.r_acc[q, j])
            # (9) r_p . w_acc
            for i in range(n - 1):
                if w[i, q, j] is not None:
                    terms.append((rj, w[i, q, j]))
            if w_prev is not None and w_prev[q, j] is not None:
                terms.append((rj, w_prev[q, j]))
        g = float(inst.g_p[q])
        z0 = float(inst.p0_m[q, 2])
        if inst.gravity_sign == "climb":
            # (12), sign the text means: g_p (z_pN - z_p0)
            terms.append((g, p[n, q, 2]))
            const -= g * z0
        else:
            # (12) as printed: g_p (z_p0 - z_p(N-1)); a window that ends before the mission's end
            # charges its last move too: g_p (z_p0 - z_pN)
            terms.append((-g, p[n - 1 if inst.gravity_last_move_free else n, q, 2]))
            const += g * z0
    # (30) J_chain = gamma sum_i (1 - b_chain_i)
    gam = inst.gamma_chain
    terms.extend((-gam, bc[r]) for r in range(n))
    const += gam * n
    return _Objective(terms=terms, constant=const)


_CHAIN_BOUND_ROW = "jchain46"


def _add_chain_bound(b: Builder, bc: np.ndarray, j_chain_max: float | None) -> None:
    """(46) ``J_chain = gamma sum_i (1 - b_chain_i) <= j_chain_max`` (nothing for None)."""
    if j_chain_max is None:
        return
    gam, n = b.instance.gamma_chain, b.instance.n_steps
    b.add(affine([(-gam, bc[r]) for r in range(n)]), pulp.LpConstraintLE, j_chain_max - gam * n, _CHAIN_BOUND_ROW)


def _rows_by_step(names: list[str], n_steps: int) -> list[list[str]]:
    """Travel-cut row names ``travel_{q}_{i}`` grouped by step (row ``i - 1``)."""
    out: list[list[str]] = [[] for _ in range(n_steps)]
    for nm in names:
        out[int(nm.rsplit("_", 1)[1]) - 1].append(nm)
    return out
