"""Model structure: sizes, coefficients, big-M validity on feasible trajectories, the objective."""

from __future__ import annotations

import numpy as np
import pulp
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines.milp.check import check_plan
from baselines.milp.constructive import constructive_start
from baselines.milp.model import build_model
from baselines.milp.synthetic import small_instance, synthetic_instance
from envs.mission.cost import step_costs, total_costs
from envs.core.polyhedral import direction_set, polyhedral_norm


@pytest.fixture(scope="module")
def inst():
    return small_instance(6, 1950.0)


def test_formulation_sizes(inst):
    c = build_model(inst, formulation="compact")
    p = build_model(inst, formulation="paper")
    n, n_p, n_h = inst.n_steps, inst.n_uav, inst.n_hops
    # paper: 32 printed (k, l) pairs for the speed and for every hop, b~ per hop, b_chain
    assert p.b_vel.shape == (n, n_p, 32)
    assert p.b_con.shape == (n_h, n, 32)
    # compact: 26 distinct directions, no b_pqikl, one b~ per undirected hop (equal radii)
    assert c.b_vel.shape == (n, n_p, 26)
    assert c.b_con is None
    assert all(c.b_con_tilde[h, i] is c.b_con_tilde[h + 1, i] for h in range(0, n_h, 2) for i in range(n))
    assert c.n_binaries < p.n_binaries / 2
    assert c.n_constraints < p.n_constraints / 2
    for m in (c, p):
        names = {v.name for v in m.problem.variables()}
        assert {"p_1_1_x", "v_2_0_z", "V_approx_1_0", "b_vel_1_0_0", "b_chain_1", "lam_tin_1_1_0", "b_tin_1_1_0", "h_tin_1_1"} <= names


def test_asymmetric_radii_keep_both_directions(inst):
    r = inst.r_con_m.copy()
    r[1, :] -= 50.0  # reverse of hop (0, 1) smaller
    m = build_model(inst.with_radius(r), formulation="compact")
    assert all(m.b_con_tilde[0, i] is not m.b_con_tilde[1, i] for i in range(inst.n_steps))
    assert all(m.b_con_tilde[2, i] is m.b_con_tilde[3, i] for i in range(inst.n_steps))


def test_no_tiny_coefficients(inst):
    for form in ("compact", "paper"):
        m = build_model(inst, formulation=form)
        for c in m.problem.constraints():
            for _, coef in c.items():
                assert coef == 0 or abs(coef) >= 1e-12
        for _, coef in m.problem.objective.items():
            assert abs(coef) >= 1e-12


def test_compact_drops_impossible_disjuncts():
    """The no-fly box top is at the ceiling (kept without a tolerance margin: flying at exactly
    500 m is feasible; with the margin the box top lies 2 cm above the tightened ceiling, so the
    side is impossible and dropped); its floor at z = 0 is below every admissible z (dropped); far
    from the box no group at all."""
    inst = synthetic_instance(40, 4500.0)
    for margin, over_the_top in ((0.0, True), (0.01, False)):
        m = build_model(inst, formulation="compact", tolerance_margin_m=margin)
        obs = [g for g in m.groups if g.kind == "obs"]
        assert obs, "the box is reachable within 40 steps"
        assert min(g.step for g in obs) > 5  # out of reach for the first steps
        for g in obs:
            kinds = {(d.axis, d.sign) for d in g.disjuncts}
            assert (2, -1) not in kinds  # z <= 0 impossible (TIN clearance)
            assert ((2, +1) in kinds) == over_the_top  # z >= 500 only on the boundary
    p = build_model(inst, formulation="paper")
    assert all(len(g.disjuncts) == 6 for g in p.groups if g.kind == "obs")
    assert sum(g.kind == "obs" for g in p.groups) == inst.n_steps * inst.n_uav


def test_big_m_values_are_the_derived_ones(inst):
    p = build_model(inst, formulation="paper", tolerance_margin_m=0.0)
    alpha = inst.alpha_vel
    assert np.allclose(p.big_m["vel"], (1 + alpha) * inst.v_max_mps)
    # no-fly: x >= x_o_max - M b with M = x_o_max - x_min (area), not x_o_max - x_o_min
    box = inst.no_fly_m[0]
    g = next(g for g in p.groups if g.kind == "obs")
    d = g.disjuncts[0]
    assert (d.axis, d.sign) == (0, 1) and d.big_m == pytest.approx(box[1] - inst.area_min_m[0])
    # collision: M = extent + d
    gc = next(g for g in p.groups if g.kind == "col")
    assert gc.disjuncts[0].big_m == pytest.approx(inst.area_max_m[0] - inst.area_min_m[0] + inst.d_col_m[0])


def _objective_from_cost(inst, P, V):
    xi_c = direction_set(inst.d_con)
    from envs.core.chain import directed_hops

    up = np.ones(inst.n_steps, dtype=bool)
    for h, (a, b) in enumerate(directed_hops(inst.n_uav)):
        pa = inst.node_position(a) if inst.node_position(a) is not None else P[1:, a - 1]
        pb = inst.node_position(b) if inst.node_position(b) is not None else P[1:, b - 1]
        up &= polyhedral_norm(pa - pb, xi_c) <= inst.r_con_m[h]
    per = step_costs(
        P, V, up, v_min_mps=inst.v_min_mps, v_cruise_mps=inst.v_cruise_mps, t_p=inst.t_p, r_acc=inst.r_acc,
        g_p=inst.g_p, gamma_chain=inst.gamma_chain, vel_directions=direction_set(inst.d_vel),
        gravity_sign=inst.gravity_sign,
    )
    return total_costs(per).total


@pytest.mark.parametrize("gravity_sign", ["climb", "paper"])
def test_constructive_start_is_a_feasible_assignment(inst, gravity_sign):
    """Every big-M row holds on a feasible trajectory with the binaries set consistently, and the
    MILP objective of the assignment equals envs.mission.cost's J of the trajectory."""
    inst = inst.replace(gravity_sign=gravity_sign)
    P, V = constructive_start(inst)
    assert check_plan(inst, P, V).ok
    for form in ("compact", "paper"):
        for pre in (False, True):
            m = build_model(inst, formulation=form, preprocess_comm=pre, preprocess_tin=pre)
            vals = m.start_values(P, V)
            assert m.start_violations(vals) == []
            assert m.objective_of(vals) == pytest.approx(_objective_from_cost(inst, P, V), rel=1e-9, abs=1e-9)


# --- random feasible trajectories near a no-fly box and the other UAV --------------------------
_BOX_INST = small_instance(
    6,
    1950.0,
    no_fly_m=np.array([[2250.0, 2450.0, 1700.0, 2150.0, 0.0, 500.0]]),
    eps_con=1e-3,
)
_MODELS = {
    # the rows as given (no tolerance margin): the trajectories are feasible for the instance itself
    (form, pre): build_model(_BOX_INST, formulation=form, preprocess_comm=pre, preprocess_tin=pre, tolerance_margin_m=0.0)
    for form in ("compact", "paper")
    for pre in (False, True)
}


def _random_plan(seed: int):
    inst = _BOX_INST
    rng = np.random.default_rng(seed)
    xi = direction_set(inst.d_vel)
    n, n_p = inst.n_steps, inst.n_uav
    V = np.zeros((n, n_p, 3))
    for q in range(n_p):
        for i in range(n):
            d = rng.normal(size=3)
            d[2] *= 0.2
            d /= polyhedral_norm(d, xi)
            lo, hi = inst.v_min_mps[q] / inst.alpha_vel * 1.001, inst.v_max_mps[q] * 0.999
            V[i, q] = d * rng.uniform(lo, hi)
    P = np.concatenate([inst.p0_m[None], inst.p0_m[None] + np.cumsum(V * inst.dt_s, axis=0)])
    return P, V


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.integers(min_value=0, max_value=10**9))
def test_big_m_valid_on_random_feasible_trajectories(seed):
    inst = _BOX_INST
    P, V = _random_plan(seed)
    chk = check_plan(inst, P, V)
    if not chk.ok:
        return  # only feasible trajectories are meaningful here
    # avoid the paper's epsilon band of (23) (a 1 mm band just outside each face of the ball)
    from envs.core.chain import directed_hops

    xi_c = direction_set(inst.d_con)
    for h, (a, b) in enumerate(directed_hops(inst.n_uav)):
        pa = inst.node_position(a) if inst.node_position(a) is not None else P[1:, a - 1]
        pb = inst.node_position(b) if inst.node_position(b) is not None else P[1:, b - 1]
        proj = (pa - pb) @ xi_c.T - inst.r_con_m[h][:, None]
        if np.any((proj > 0) & (proj < 2 * inst.eps_con)):
            return
    for key, m in _MODELS.items():
        vals = m.start_values(P, V)
        bad = m.start_violations(vals)
        assert bad == [], (key, bad[:5])
        assert m.objective_of(vals) == pytest.approx(chk.objective, rel=1e-9, abs=1e-9), key


def test_random_trajectories_cover_the_disjunctions():
    """The random plans above do reach both sides of the box and the collision groups (sanity)."""
    inst = _BOX_INST
    sides = set()
    n_ok = 0
    for seed in range(200):
        P, V = _random_plan(seed)
        if not check_plan(inst, P, V).ok:
            continue
        n_ok += 1
        m = _MODELS[("paper", False)]
        vals = m.start_values(P, V)
        for g in m.groups:
            if g.kind == "obs":
                sides |= {(d.axis, d.sign) for d in g.disjuncts if vals[d.binary] == 0.0}
    assert n_ok >= 20
    assert {(0, 1), (1, 1)} <= sides  # east of the box and north of it both occur


def test_start_values_reject_wrong_shapes(inst):
    m = build_model(inst)
    with pytest.raises(ValueError, match="start trajectory"):
        m.start_values(np.zeros((3, 2, 3)), np.zeros((2, 2, 3)))


def test_objective_constant_on_fixed_variable(inst):
    m = build_model(inst)
    one = m.objective_one
    assert one.lowBound == one.upBound == 1
    assert m.problem.objective.get(one) == pytest.approx(m.objective_constant)
    assert m.problem.objective.constant == 0
    assert isinstance(m.problem, pulp.LpProblem)


def _rows(m, prefix):
    return [c for c in m.problem.constraints() if c.name.startswith(prefix)]


def test_rows_are_tightened_by_the_tolerance_margin():
    """Every set the evaluator checks exactly is TOLERANCE_MARGIN_M inside in the model's rows."""
    from baselines.milp.instance import TOLERANCE_MARGIN_M as M

    inst = synthetic_instance(40, 4500.0)
    loose = build_model(inst, formulation="paper", tolerance_margin_m=0.0)
    tight = build_model(inst, formulation="paper")
    assert M == 0.01 and tight.tolerance_margin_m == M and tight.instance is inst
    n = inst.n_steps
    for m, d in ((loose, 0.0), (tight, M)):
        # (13)-(15) area box as variable bounds, i = 1..N
        lb = np.array([[[m.p[i, q, j].lowBound for j in range(3)] for q in range(inst.n_uav)] for i in range(1, n + 1)])
        ub = np.array([[[m.p[i, q, j].upBound for j in range(3)] for q in range(inst.n_uav)] for i in range(1, n + 1)])
        np.testing.assert_allclose(lb.min(axis=(0, 1)), inst.area_min_m + d, atol=1e-12)
        np.testing.assert_allclose(ub.max(axis=(0, 1)), inst.area_max_m - d, atol=1e-12)
        # (20) speed set: not tightened (see TOLERANCE_MARGIN_M)
        va = m.V_approx[0, 0]
        assert (va.lowBound, va.upBound) == (inst.v_min_mps[0], inst.v_max_mps[0])
        # (41) clearance over the TIN
        np.testing.assert_allclose([c.constant for c in _rows(m, "tin41_")], -(inst.d_tin_m + d), atol=1e-12)
        # (16)-(18) no-fly box sides and (31)-(33) collision box sides
        box = inst.no_fly_m[0]
        grown = box + d * np.array([-1, 1, -1, 1, -1, 1])
        for g in m.groups:
            for s_ in g.disjuncts:
                if g.kind == "obs":
                    k = 2 * s_.axis + (1 if s_.sign > 0 else 0)
                    assert s_.bound == pytest.approx(grown[k], abs=1e-12)
                else:
                    assert abs(s_.bound) == pytest.approx(inst.d_col_m[s_.axis] + d, abs=1e-12)


def test_tightened_instance():
    inst = small_instance(6, 1950.0)
    assert inst.tightened(0.0) is inst
    t = inst.tightened(0.5)
    np.testing.assert_allclose(t.area_min_m, inst.area_min_m + 0.5)
    np.testing.assert_allclose(t.d_col_m, inst.d_col_m + 0.5)
    assert t.d_tin_m == inst.d_tin_m + 0.5
    np.testing.assert_array_equal(t.v_max_mps, inst.v_max_mps)
    np.testing.assert_array_equal(t.r_con_m, inst.r_con_m)
    np.testing.assert_array_equal(t.p0_m, inst.p0_m)
    with pytest.raises(ValueError, match="margin_m"):
        inst.tightened(-1.0)


def test_locate_finds_the_containing_triangle_of_every_point_and_prefers_allowed_ones(inst):
    from baselines.milp.model import _locate

    tin = inst.tin_data
    rng = np.random.default_rng(3)
    v = tin.vertices_m[:, :2]
    lo, hi = v.min(axis=0), v.max(axis=0)
    xy = rng.uniform(lo, hi, size=(200, 2))
    n_t = tin.triangles.shape[0]
    t, w = _locate(tin, xy, np.ones((xy.shape[0], n_t), dtype=bool))
    assert np.all(t >= 0) and np.allclose(w.sum(axis=1), 1.0) and np.all(w >= 0)
    corners = v[tin.triangles[t]]  # (M, 3, 2)
    assert np.allclose(np.einsum("mk,mkd->md", w, corners), xy, atol=1e-6)   # the weights give the point back
    # brute force: no triangle holds the point with a larger smallest weight
    for m in range(0, 200, 17):
        best = -np.inf
        for k, tri in enumerate(tin.triangles):
            a, b, c = v[tri]
            s = np.linalg.solve(np.column_stack([b - a, c - a]), xy[m] - a)
            best = max(best, min(1 - s[0] - s[1], s[0], s[1]))
        assert best >= -1e-9 and w[m].min() >= best - 1e-9   # inside the TIN: the chosen triangle holds it best
    # a triangle Algorithm 2 ruled out is passed over for an allowed one
    allowed = np.ones((xy.shape[0], n_t), dtype=bool)
    allowed[np.arange(xy.shape[0]), t] = False
    t2, _ = _locate(tin, xy, allowed)
    assert np.all(t2 != t) and np.all(allowed[np.arange(xy.shape[0]), t2])
