"""bench/bench_milp_build.py: the LP file written from PuLP's rows holds the model (SCIP reads back
every variable's bounds, type and objective and every row's terms and sides), the comparison of two
SCIP models, and the table on the small instance (the paper scenario's and a sampled case's figures
are the benchmark's, seconds to minutes; not run here)."""

from __future__ import annotations

import sys
from pathlib import Path

import pulp
import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from baselines.milp.model import build_model  # noqa: E402
from bench.bench_milp_build import same_scip_model, write_lp_file  # noqa: E402

pyscipopt = pytest.importorskip("pyscipopt")


def _read(path: Path):
    m = pyscipopt.Model()
    m.hideOutput()
    m.readProblem(str(path))
    return m


def test_the_lp_file_holds_the_model(small_milp, tmp_path):
    inst, _ = small_milp
    model = build_model(inst, formulation="compact")
    prob = model.problem
    path = tmp_path / "model.lp"
    write_lp_file(prob, path)
    scip = _read(path)
    by_name = {v.name: v for v in scip.getVars()}
    cols = prob.variables()
    assert len(by_name) == len(cols)
    for v in cols:
        s = by_name[v.name]
        lo = -scip.infinity() if v.lowBound is None else float(v.lowBound)
        hi = scip.infinity() if v.upBound is None else float(v.upBound)
        assert (s.getLbOriginal(), s.getUbOriginal()) == (lo, hi), v.name
        assert (s.vtype() == "CONTINUOUS") == (v.cat == pulp.LpContinuous), v.name
        assert s.getObj() == float(prob.objective.get(v, 0.0)), v.name
    conss = {c.name: c for c in scip.getConss()}
    assert len(conss) == len(prob._constraints)
    for name, c in prob._constraints.items():
        s = conss[name]
        terms = {k: a for k, a in scip.getValsLinear(s).items() if a != 0.0}
        assert terms == {v.name: float(a) for v, a in c.items() if a != 0.0}, name
        rhs = float(-c.constant)
        lhs_s, rhs_s = scip.getLhs(s), scip.getRhs(s)
        if c.sense == pulp.LpConstraintLE:
            assert rhs_s == rhs and lhs_s == -scip.infinity(), name
        elif c.sense == pulp.LpConstraintGE:
            assert lhs_s == rhs and rhs_s == scip.infinity(), name
        else:
            assert lhs_s == rhs_s == rhs, name


def test_same_scip_model_tells_a_model_from_another(small_milp, tmp_path):
    inst, _ = small_milp
    path = tmp_path / "model.lp"
    write_lp_file(build_model(inst, formulation="compact").problem, path)
    a, b = _read(path), _read(path)
    assert same_scip_model(a, b, tmp_path) == "yes"
    write_lp_file(build_model(inst.replace(r_con_m=inst.r_con_m - 50.0), formulation="compact").problem, path)
    verdict = same_scip_model(a, _read(path), tmp_path)
    assert verdict.startswith("no: ")
