"""The model's rows as one sparse matrix, kept in step with the PuLP problem.

PuLP stores a row as a dict of variables; checking an assignment against every row, or handing the
model to HiGHS, walks those dicts in Python (about a second for the paper scenario's 30 000 rows).
:class:`RowMatrix` reads each row once into arrays and keeps them: when Algorithm 3 changes the
radii, the link floors or the bound (46) (rows removed and added under new names or new objects),
only the new rows are read. A snapshot (:meth:`RowMatrix.snapshot`) gives the rows as a CSR matrix
``A`` with ``A x + constant (sense) 0``, in the problem's row order, over the problem's variables
in the order they first appeared (a variable added later, e.g. a ``b~`` of its own once a hop's two
radii differ, is a new last column); variable bounds and the objective are read fresh each time
(the planner changes bounds between solves).

Used for :meth:`.model.MILPModel.start_violations`, the check of a solver's values
(:func:`.solve.solve`) and the HiGHS polish model (:func:`.solve.polish_starts`), which is built
from the snapshot once per row set and reused across polish calls.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import pulp
import scipy.sparse as sp

__all__ = ["RowMatrix", "Snapshot"]

_SENSE = {pulp.LpConstraintLE: -1, pulp.LpConstraintEQ: 0, pulp.LpConstraintGE: 1}


@dataclass(frozen=True)
class Snapshot:
    """The problem's rows and columns at one moment.

    ``A (n_rows, n_cols)`` CSR, ``constant (n_rows,)``, ``sense (n_rows,)`` (-1: ``<=``, 0: ``=``,
    1: ``>=``, each against 0), ``names`` the rows, ``variables`` the columns, ``key`` identifies
    the row set (equal keys: the same rows and columns).
    """

    variables: list[pulp.LpVariable]
    names: list[str]
    A: sp.csr_matrix
    constant: np.ndarray
    sense: np.ndarray
    key: tuple[int, int]

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Column bounds ``(lower, upper)`` ``(n_cols,)`` as the variables hold them now
        (``-inf`` / ``inf`` where a variable has none)."""
        lo = np.array([-np.inf if v.lowBound is None else float(v.lowBound) for v in self.variables])
        hi = np.array([np.inf if v.upBound is None else float(v.upBound) for v in self.variables])
        return lo, hi

    def integer(self) -> np.ndarray:
        """``(n_cols,)`` bool: the column is an integer variable."""
        return np.array([v.cat == pulp.LpInteger for v in self.variables], dtype=bool)

    def values(self, assignment: dict[pulp.LpVariable, float], missing: float = np.nan) -> np.ndarray:
        """``(n_cols,)`` the assignment's values by column (``missing`` where it has none)."""
        return np.array([assignment.get(v, missing) for v in self.variables], dtype=np.float64)

    def objective(self, problem: pulp.LpProblem) -> tuple[np.ndarray, float]:
        """The objective's coefficients by column ``(n_cols,)`` and its constant."""
        col = {v.name: j for j, v in enumerate(self.variables)}
        c = np.zeros(len(self.variables))
        obj = problem.objective
        if obj is not None:
            for v, coef in obj.items():
                c[col[v.name]] += float(coef)
        return c, float(obj.constant) if obj is not None else 0.0

    def row_excess(self, x: np.ndarray) -> np.ndarray:
        """``(n_rows,)`` how far each row is violated at ``x`` (0 where it holds), in the row's units."""
        lhs = self.A @ x + self.constant
        out = np.zeros_like(lhs)
        le, ge, eq = self.sense < 0, self.sense > 0, self.sense == 0
        out[le] = np.maximum(lhs[le], 0.0)
        out[ge] = np.maximum(-lhs[ge], 0.0)
        out[eq] = np.abs(lhs[eq])
        return out

    def row_term_scale(self, x: np.ndarray) -> np.ndarray:
        """``(n_rows,)`` the largest ``|coef * x_j|`` of each row at ``x`` (0 for an empty row)."""
        if self.A.nnz == 0:
            return np.zeros(self.A.shape[0])
        terms = abs(self.A.multiply(x[np.newaxis, :]).tocsr())
        return np.asarray(terms.max(axis=1).todense()).ravel()


class RowMatrix:
    """Rows of one PuLP problem read into arrays, each row once (see the module docstring)."""

    def __init__(self, problem: pulp.LpProblem) -> None:
        self.problem = problem
        self._cols: list[pulp.LpVariable] = []
        self._col: dict[str, int] = {}
        self._rows: dict[str, tuple[Any, np.ndarray, np.ndarray, float, int]] = {}
        self._snapshot: Snapshot | None = None
        self._solver: Any = None  # a HiGHS model of the snapshot with key self._solver_key
        self._solver_key: tuple[int, int] | None = None
        self._solver_rows: list[Any] = []  # the row objects in HiGHS's row order
        self._solver_cols = 0  # HiGHS holds the first this many columns

    def _key(self) -> tuple[int, int]:
        """Changes whenever a row or column is added or removed: the columns' count and the
        identities of the row objects (a hash over them)."""
        cons = self.problem._constraints
        return len(self.problem.variables()), hash(tuple(id(c) for c in cons.values()))

    def snapshot(self) -> Snapshot:
        """The rows and columns now (cached while the problem's rows and columns stay the same)."""
        key = self._key()
        if self._snapshot is not None and self._snapshot.key == key:
            return self._snapshot
        for v in self.problem.variables():
            if v.name not in self._col:
                self._col[v.name] = len(self._cols)
                self._cols.append(v)
        names = list(self.problem._constraints.keys())
        kept: dict[str, tuple[Any, np.ndarray, np.ndarray, float, int]] = {}
        for name, c in self.problem._constraints.items():
            row = self._rows.get(name)
            if row is None or row[0] is not c:
                items = list(c.items())
                cols = np.fromiter((self._col[v.name] for v, _ in items), dtype=np.int64, count=len(items))
                coefs = np.fromiter((float(a) for _, a in items), dtype=np.float64, count=len(items))
                row = (c, cols, coefs, float(c.constant), _SENSE[c.sense])
            kept[name] = row
        self._rows = kept
        rows = list(kept.values())
        lengths = np.array([r[1].size for r in rows], dtype=np.int64)
        indptr = np.concatenate([[0], np.cumsum(lengths)])
        indices = np.concatenate([r[1] for r in rows]) if rows else np.zeros(0, dtype=np.int64)
        data = np.concatenate([r[2] for r in rows]) if rows else np.zeros(0)
        A = sp.csr_matrix((data, indices, indptr), shape=(len(rows), len(self._cols)))
        self._snapshot = Snapshot(
            variables=list(self._cols),
            names=names,
            A=A,
            constant=np.array([r[3] for r in rows], dtype=np.float64),
            sense=np.array([r[4] for r in rows], dtype=np.int8),
            key=key,
        )
        return self._snapshot

    def highs(self) -> tuple[Any, Snapshot]:
        """A ``highspy.Highs`` holding the snapshot's rows (the caller sets the column bounds,
        integrality and options of each solve). Returns it and the snapshot.

        Built once and kept: when rows were removed or added since (Algorithm 3's changes touch
        a few steps' rows), only those rows are deleted from and added to HiGHS; HiGHS's row order
        then differs from the snapshot's. New columns are appended (they are the snapshot's last
        ones)."""
        snap = self.snapshot()
        if self._solver is not None and self._solver_key == snap.key:
            return self._solver, snap
        if self._solver is not None:
            if self._update_highs(snap):
                return self._solver, snap
        self._build_highs(snap)
        return self._solver, snap

    def _build_highs(self, snap: Snapshot) -> None:
        import highspy

        lp = highspy.HighsLp()
        n_rows, n_cols = snap.A.shape
        lp.num_col_, lp.num_row_ = n_cols, n_rows
        cost, offset = snap.objective(self.problem)
        lp.col_cost_ = cost
        lp.offset_ = offset
        lo, hi = snap.bounds()
        lp.col_lower_, lp.col_upper_ = lo, hi
        row_lo, row_hi = _row_bounds(snap.constant, snap.sense)
        lp.row_lower_, lp.row_upper_ = row_lo, row_hi
        csc = snap.A.tocsc()
        lp.a_matrix_.format_ = highspy.MatrixFormat.kColwise
        lp.a_matrix_.start_ = csc.indptr.astype(np.int32)
        lp.a_matrix_.index_ = csc.indices.astype(np.int32)
        lp.a_matrix_.value_ = csc.data.astype(np.float64)
        lp.a_matrix_.num_col_, lp.a_matrix_.num_row_ = n_cols, n_rows
        lp.integrality_ = [highspy.HighsVarType.kInteger if i else highspy.HighsVarType.kContinuous
                           for i in snap.integer()]
        h = highspy.Highs()
        h.setOptionValue("output_flag", False)
        status = h.passModel(lp)
        if status != highspy.HighsStatus.kOk:
            raise RuntimeError(f"HiGHS rejected the model: {status}")
        self._solver, self._solver_key = h, snap.key
        self._solver_rows = [row[0] for row in self._rows.values()]
        self._solver_cols = n_cols

    def _update_highs(self, snap: Snapshot) -> bool:
        """Bring the kept HiGHS model to the snapshot's rows by deleting and adding rows; False
        (build anew) when more than a third of the rows changed or HiGHS refuses."""
        h = self._solver
        now = {id(row[0]): row for row in self._rows.values()}
        held = {id(c) for c in self._solver_rows}
        gone = np.array([k for k, c in enumerate(self._solver_rows) if id(c) not in now], dtype=np.int32)
        new = [row for key, row in now.items() if key not in held]
        if gone.size + len(new) > max(len(self._solver_rows), 1) // 3:
            return False
        try:
            n_cols = len(snap.variables)
            if n_cols > self._solver_cols:
                import highspy

                add = np.arange(self._solver_cols, n_cols)
                cost, _ = snap.objective(self.problem)
                lo, hi = snap.bounds()
                empty = np.zeros(add.size, dtype=np.int32)
                h.addCols(int(add.size), cost[add], lo[add], hi[add], 0, empty, np.zeros(0, dtype=np.int32), np.zeros(0))
                kinds = np.where(snap.integer()[add], int(highspy.HighsVarType.kInteger),
                                 int(highspy.HighsVarType.kContinuous)).astype(np.uint8)
                h.changeColsIntegrality(int(add.size), add.astype(np.int32), kinds)
                self._solver_cols = n_cols
            if gone.size:
                h.deleteRows(int(gone.size), gone)
            if new:
                lengths = np.array([r[1].size for r in new], dtype=np.int64)
                starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int32)
                idx = np.concatenate([r[1] for r in new]).astype(np.int32)
                val = np.concatenate([r[2] for r in new]).astype(np.float64)
                row_lo, row_hi = _row_bounds(np.array([r[3] for r in new]), np.array([r[4] for r in new]))
                h.addRows(len(new), row_lo, row_hi, int(idx.size), starts, idx, val)
        except Exception:  # noqa: BLE001 - build anew instead
            return False
        gone_set = set(gone.tolist())
        self._solver_rows = [c for k, c in enumerate(self._solver_rows) if k not in gone_set] + [r[0] for r in new]
        self._solver_key = snap.key
        return True


def _row_bounds(constant: np.ndarray, sense: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Row bounds ``(lower, upper)`` of ``a x + constant (sense) 0``."""
    rhs = -np.asarray(constant, dtype=np.float64)
    return np.where(sense >= 0, rhs, -np.inf), np.where(sense <= 0, rhs, np.inf)

