"""The model's rows as a sparse matrix (baselines/milp/matrix.py): the same variables as PuLP's own
walk, the same violations as a row-by-row check, and a kept HiGHS model that gives the same polish
as one built anew after Algorithm 3 changes the radii."""

from __future__ import annotations

import numpy as np
import pulp
import pytest

from baselines.milp.model import build_model
from baselines.milp.solve import _verify, polish_start


@pytest.fixture(scope="module")
def inst(small_milp):
    return small_milp[0]


@pytest.fixture(scope="module")
def start(small_milp):
    return small_milp[1]


def _asymmetric_radii(inst) -> np.ndarray:
    """Radii (n_hops, N) 10 % smaller on every forward hop and 5 % on every backward one from step
    3 on: the two directions of a hop differ, so the model gets b~ variables of their own."""
    r = np.array(inst.r_con_m, dtype=float)
    r[0::2, 2:] *= 0.90
    r[1::2, 2:] *= 0.95
    return r


def _rowwise_violations(model, values, tol=1e-6):
    """The reference: every row and bound checked one by one in Python."""
    out = []
    for c in model.problem.constraints():
        lhs = c.constant + sum(coef * values.get(var, 0.0) for var, coef in c.items())
        scale = tol * max(1.0, abs(c.constant))
        if c.sense == pulp.LpConstraintLE and lhs > scale:
            out.append((c.name, lhs))
        elif c.sense == pulp.LpConstraintGE and lhs < -scale:
            out.append((c.name, -lhs))
        elif c.sense == pulp.LpConstraintEQ and abs(lhs) > scale:
            out.append((c.name, abs(lhs)))
    for var in pulp.LpProblem.variables(model.problem):
        x = values.get(var)
        if x is None:
            out.append((f"unset:{var.name}", float("nan")))
            continue
        if var.lowBound is not None and x < var.lowBound - tol * max(1.0, abs(var.lowBound)):
            out.append((f"lb:{var.name}", var.lowBound - x))
        if var.upBound is not None and x > var.upBound + tol * max(1.0, abs(var.upBound)):
            out.append((f"ub:{var.name}", x - var.upBound))
    return out


def test_variables_are_pulps_own(inst):
    m = build_model(inst, formulation="compact")
    assert [v.name for v in m.problem.variables()] == [v.name for v in pulp.LpProblem.variables(m.problem)]
    assert "objective_constant_one" in {v.name for v in m.problem.variables()}  # only in the objective
    n0 = len(m.problem.variables())
    m.set_radii(_asymmetric_radii(inst))
    names = [v.name for v in m.problem.variables()]
    assert len(names) > n0  # separate b~ per direction
    assert names == [v.name for v in pulp.LpProblem.variables(m.problem)]


@pytest.mark.parametrize("formulation", ["compact", "paper"])
def test_start_violations_match_a_rowwise_check(inst, start, formulation):
    m = build_model(inst, formulation=formulation)
    vals = m.start_values(*start)
    assert m.start_violations(vals) == []  # the constructive start is feasible
    rng = np.random.default_rng(0)
    bad = dict(vals)
    for var in rng.choice(np.array(list(bad), dtype=object), size=40, replace=False):
        bad[var] = bad[var] + float(rng.normal(0.0, 50.0))
    del bad[m.p[3, 0, 0]]
    got = [(v.name, v.violation) for v in m.start_violations(bad)]
    want = _rowwise_violations(m, bad)
    assert [g[0] for g in got] == [w[0] for w in want] and len(got) > 10
    assert np.allclose([g[1] for g in got], [w[1] for w in want], rtol=1e-9, atol=1e-9, equal_nan=True)
    # rows changed in place by set_radii are read again
    m.set_radii(_asymmetric_radii(inst))
    vals = m.start_values(*start)
    assert [v.name for v in m.start_violations(vals)] == [w[0] for w in _rowwise_violations(m, vals)]


def test_verify_flags_what_violates(inst, start):
    m = build_model(inst, formulation="compact")
    vals = m.start_values(*start)
    for var, x in vals.items():
        var.varValue = x
    assert _verify(m) == []
    m.p[2, 1, 2].varValue += 80.0  # a UAV 80 m higher without the dynamics to get there
    bad = _verify(m)
    assert bad and all(b[1] > 0 for b in bad)
    m.p[2, 1, 2].varValue = None
    assert _verify(m)[0] == ("value:p_2_2_z", float("inf"))
    for var in m.problem.variables():
        var.varValue = None


def test_kept_highs_model_polishes_as_a_new_one(inst, start):
    kept = build_model(inst, formulation="compact")
    first = polish_start(kept, kept.start_values(*start))
    assert first is not None
    h_before = kept.rows._solver
    radii = _asymmetric_radii(inst)
    kept.set_radii(radii)
    again = polish_start(kept, kept.start_values(*start))
    assert kept.rows._solver is h_before  # rows and columns updated in place, not rebuilt
    fresh = build_model(inst.with_radius(radii), formulation="compact")
    new = polish_start(fresh, fresh.start_values(*start))
    assert again is not None and new is not None
    assert again[1] == pytest.approx(new[1], rel=1e-7, abs=1e-6)
    assert kept.start_violations(again[0]) == []
    # a carry-over (connectivity binaries free) agrees too
    a = polish_start(kept, kept.start_values(*start), free=kept.connectivity_binaries(), time_limit_s=20)
    b = polish_start(fresh, fresh.start_values(*start), free=fresh.connectivity_binaries(), time_limit_s=20)
    assert a is not None and b is not None and a[1] == pytest.approx(b[1], rel=1e-6, abs=1e-5)
