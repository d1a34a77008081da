"""Link floors (baselines/link_floors.py, MILPModel.set_link_floors): the rule, the MILP rows, the
checker and the planner's use of them."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.link_floors import free_space_loss_db, hop_distances_m, obstructed, raise_floors
from baselines.milp.check import check_plan
from baselines.milp.constructive import constructive_start
from baselines.milp.instance import InstanceError
from baselines.milp.model import build_model
from baselines.milp.solve import SolverOptions, solve
from baselines.milp.synthetic import small_instance
from baselines.planner import PlannerSettings, load_planner_settings

GAP = 1e-4


def _settings(**kw):
    return load_planner_settings().link_floors.model_copy(update=kw)


def test_free_space_loss_and_obstruction():
    # 32.45 + 20 log10(1000) + 20 log10(1) = 92.45 dB at 1 km and 1000 MHz; +6 dB per doubling
    assert free_space_loss_db(1000.0, 1000.0) == pytest.approx(92.45)
    assert free_space_loss_db(2000.0, 1000.0) - free_space_loss_db(1000.0, 1000.0) == pytest.approx(6.0206, abs=1e-3)
    loss = np.array([92.45 + 5.9, 92.45 + 6.1, 92.45 + 40.0])
    np.testing.assert_array_equal(obstructed(loss, np.full(3, 1000.0), 1000.0, 6.0), [False, True, True])


def test_hop_distances_follow_the_hop_order():
    st = np.array([[0.0, 0.0, 0.0], [3000.0, 0.0, 0.0]])
    P = np.array([[[1000.0, 0.0, 0.0], [2000.0, 0.0, 0.0]]])  # (T=1, n_p=2, 3)
    d = hop_distances_m(P, st)
    # hops of 2 UAVs: (0,1), (1,0), (1,2), (2,1), (2,3), (3,2)
    np.testing.assert_allclose(d[:, 0], [1000.0] * 6)


def test_raise_floors_moves_half_way_to_the_cap_and_spreads():
    s = _settings(fraction=0.5, min_raise_m=25.0, neighbour_steps=1)
    n_p, T = 2, 6
    floors = np.zeros((n_p, T))
    pairs = np.zeros((6, T), dtype=bool)
    pairs[0, 3] = True  # base -> UAV 1 at step 4: only UAV 1 (index 0) has a floor to raise
    z = np.full((T, n_p), 500.0)
    new, again = raise_floors(floors, pairs, z, 1000.0, s)
    np.testing.assert_allclose(new[0], [0, 0, 750, 750, 750, 0])
    np.testing.assert_allclose(new[1], 0.0)
    assert not again.any()  # a first failure: floors only
    # a UAV-UAV hop raises both ends; near the cap the least raise applies, capped at the cap
    pairs[:] = False
    pairs[2, 0] = True
    z[0] = [990.0, 400.0]
    new2, again2 = raise_floors(new, pairs, z, 1000.0, s)
    assert new2[0, 0] == pytest.approx(1000.0)  # 990 + max(25, 5) capped at 1000
    assert new2[1, 0] == pytest.approx(700.0)
    assert np.all(new2 >= new)  # floors only rise
    assert not again2.any()  # UAV 2 had no floor at step 1 yet
    # failing again where both endpoints had floors: the pair gets the radius rule too
    _, again3 = raise_floors(new2, pairs, z, 1000.0, s)
    assert again3[2, 0] and again3.sum() == 1
    at_cap = np.full((n_p, T), 1000.0)
    new4, again4 = raise_floors(at_cap, pairs, z, 1000.0, s)
    assert again4[2, 0] and np.array_equal(new4, at_cap)


def test_instance_validates_floors():
    inst = small_instance(4, 3000.0)
    with pytest.raises(InstanceError, match="link_floor_m"):
        inst.replace(link_floor_m=np.zeros((3, 4)))
    assert inst.replace(link_floor_m=np.zeros((2, 4))).link_floor_m is None  # all zero: no floors


def test_floor_rows_bind_claims_and_in_place_matches_a_fresh_build():
    inst = small_instance(4, 3000.0)
    start = constructive_start(inst)
    opts = SolverOptions(solver="SCIP", rel_gap=GAP, time_limit_s=60)
    m = build_model(inst)
    free = solve(m, opts, warm_start=start)
    assert free.status == "optimal" and np.asarray(free.b_chain).sum() > 0
    z = np.asarray(free.positions_m)[1:, :, 2]  # (N, n_p)
    # floors 30 m above the free optimum's altitudes at every step: a claim now needs a climb
    floors = (z + 30.0).T.copy()
    m.set_link_floors(floors)
    got = solve(m, opts, warm_start=start)
    ref = solve(build_model(inst.replace(link_floor_m=floors)), opts, warm_start=start)
    assert got.status == ref.status == "optimal"
    assert got.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6)
    assert got.objective >= free.objective - 1e-6  # a restriction cannot lower J
    bc = np.asarray(got.b_chain) > 0.5
    zp = np.asarray(got.positions_m)[1:, :, 2]
    assert np.all(zp[bc] >= floors.T[bc] - 1e-4)
    # the checker recomputes J with the floors: the solver's J is reproduced
    chk = check_plan(m.instance, np.asarray(got.positions_m), np.asarray(got.velocities_mps))
    assert chk.objective == pytest.approx(got.objective, rel=1e-6, abs=1e-3)
    assert np.array_equal(chk.chain_up, bc)
    # removing the floors restores the free optimum
    assert m.set_link_floors(None).size == inst.n_steps
    again = solve(m, opts, warm_start=start)
    assert again.objective == pytest.approx(free.objective, rel=1e-6, abs=1e-6)


def test_start_values_respect_floors():
    inst = small_instance(4, 3000.0)
    pos, vel = constructive_start(inst)
    m = build_model(inst)
    vals = m.start_values(pos, vel)
    claimed = [vals[m.b_chain[r]] for r in range(inst.n_steps)]
    m.set_link_floors(np.full((2, inst.n_steps), float(np.max(pos[:, :, 2])) + 10.0))
    vals2 = m.start_values(pos, vel)
    assert any(claimed) and not any(vals2[m.b_chain[r]] for r in range(inst.n_steps))
    assert not m.start_violations(vals2)


def test_paper_formulation_refuses_floors():
    inst = small_instance(4, 3000.0)
    m = build_model(inst, formulation="paper")
    with pytest.raises(ValueError, match="compact"):
        m.set_link_floors(np.full((2, 4), 300.0))
    with pytest.raises(ValueError, match="compact"):
        PlannerSettings(formulation="paper")
    assert PlannerSettings(formulation="paper", link_floors={"enabled": False}, anchors={"enabled": False}).formulation == "paper"
