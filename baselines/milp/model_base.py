"""Shared machinery of the model builders: the builder state and linear-expression helpers.

Not part of the public API; see :mod:`baselines.milp.model`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Iterable, Literal

import numpy as np
import pulp

from .instance import MILPInstance

COEF_TOL = 1e-12  # coefficients with |c| < COEF_TOL are rounded to 0 (cos(pi/2) = 6e-17 etc.)
AXES = "xyz"

Formulation = Literal["compact", "paper"]


def affine(terms: Iterable[tuple[float, Any]], constant: float = 0.0) -> pulp.LpAffineExpression:
    """``sum c * item + constant`` where ``item`` is an LpVariable or a number.

    Repeated variables are summed; coefficients below :data:`COEF_TOL` in magnitude are dropped.
    """
    acc: dict[pulp.LpVariable, float] = {}
    const = float(constant)
    for c, item in terms:
        c = float(c)
        if isinstance(item, pulp.LpVariable):
            acc[item] = acc.get(item, 0.0) + c
        else:
            const += c * float(item)
    items = [(v, c) for v, c in acc.items() if abs(c) >= COEF_TOL]
    if abs(const) < COEF_TOL:
        const = 0.0
    return pulp.LpAffineExpression(items, constant=const)


class Problem(pulp.LpProblem):
    """A ``pulp.LpProblem`` whose rows are only added through ``addConstraint`` (which registers
    their variables) and never edited in place: :meth:`variables` returns the registered variables
    and the objective's without PuLP's walk over every row (a third of a second per call for the
    paper scenario; PuLP's solver interfaces call it on every solve). As with PuLP's own, a
    variable of a removed row stays a column."""

    def variables(self) -> list[pulp.LpVariable]:
        """The problem's variables, sorted by name (PuLP's column order)."""
        if self.objective is not None and getattr(self, "_objective_seen", None) is not self.objective:
            self._add_variables(self.objective.keys())
            self._objective_seen = self.objective
        if getattr(self, "_sorted_n", -1) != len(self._variables):
            self._variables.sort(key=lambda v: v.name)
            self._sorted_n = len(self._variables)
        return self._variables


@dataclass
class Disjunct:
    """One side of a disjunction: ``sign * (a . x - b) >= 0`` when its binary is 0 (enforced).

    For no-fly boxes ``a . x`` is a coordinate of one UAV; for collision boxes the difference of a
    coordinate of two UAVs. ``binary`` is None when the side is the only possible one (a hard
    constraint).
    """

    axis: int
    sign: int  # +1: value >= bound ; -1: value <= bound
    bound: float
    big_m: float
    binary: pulp.LpVariable | None


@dataclass
class DisjunctionGroup:
    """A no-fly group (16)-(19) or a collision group (31)-(34) at one step."""

    kind: Literal["obs", "col"]
    step: int  # i = 1..N
    uavs: tuple[int, ...]  # (p,) for obs, (p, q) for col (0-based UAV indices)
    index: int  # obstacle index o (obs) or pair index (col)
    disjuncts: list[Disjunct]


@dataclass
class Builder:
    """State shared by the constraint-family builders."""

    instance: MILPInstance
    formulation: Formulation
    problem: pulp.LpProblem
    lo: np.ndarray  # (N+1, n_p, 3) bounds used for big-M values
    hi: np.ndarray
    bounds_ok: bool
    big_m: dict[str, Any] = field(default_factory=dict)
    groups: list[DisjunctionGroup] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    _n_rows: int = 0

    @property
    def compact(self) -> bool:
        return self.formulation == "compact"

    def add(self, expr: pulp.LpAffineExpression, sense: int, rhs: float, name: str) -> str:
        """Add ``expr (sense) rhs``; sense is pulp.LpConstraintLE / GE / EQ. Returns the row's name."""
        rhs = float(rhs)
        if abs(rhs) < COEF_TOL:
            rhs = 0.0
        self.problem.addConstraint(pulp.LpConstraint(expr, sense, name=name, rhs=rhs))
        self._n_rows += 1
        return name

    def remove(self, name: str) -> None:
        """Delete the row ``name`` (PuLP 3.3 has no public call for it: its row dict is edited)."""
        self.problem._constraints.pop(name, None)
        self._n_rows -= 1

    def var(self, name: str, lb: float | None, ub: float | None, binary: bool = False) -> pulp.LpVariable:
        if binary:
            return self.problem.add_variable(name, 0, 1, cat=pulp.LpBinary)
        return self.problem.add_variable(name, lb, ub, cat=pulp.LpContinuous)
