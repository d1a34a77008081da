"""Travel cuts (baselines/milp/travel.py): valid on integer plans, optimum unchanged, LP bound tighter."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.milp.constructive import constructive_start
from baselines.milp.model import build_model
from baselines.milp.preprocess import preprocess_communication
from baselines.milp.solve import SolverOptions, lp_relaxation_bound, solve
from baselines.milp.synthetic import small_instance, synthetic_instance
from baselines.milp.travel import chain_travel_bounds
from envs.core.polyhedral import direction_set, polyhedral_norm


@pytest.fixture(scope="module")
def inst():
    return small_instance(6, 1950.0)


@pytest.fixture(scope="module")
def plain_opt(inst):
    m = build_model(inst, travel_cuts=False)
    sol = solve(m, SolverOptions(solver="SCIP", rel_gap=1e-7, time_limit_s=60), warm_start=constructive_start(inst))
    assert sol.status == "optimal"
    return sol


def _lp_bound(model) -> float:
    return lp_relaxation_bound(model)[0]


def test_defaults_compact_on_paper_off(inst):
    assert build_model(inst).n_travel_cuts > 0
    assert build_model(inst, formulation="paper").n_travel_cuts == 0
    assert build_model(inst, formulation="paper", travel_cuts=True).n_travel_cuts > 0
    m = build_model(inst, travel_cuts=False)
    assert m.n_travel_cuts == 0 and m.travel is None
    assert not any(c.name.startswith("travel_") for c in m.problem.constraints())


def test_delta_is_a_lower_bound_on_the_flight_of_a_connected_plan(inst, plain_opt):
    tb = chain_travel_bounds(inst)
    assert tb.delta_m.shape == (inst.n_steps, inst.n_uav)
    chain = np.asarray(plain_opt.b_chain) > 0
    assert chain.any(), "the reference case should connect"
    xv = direction_set(inst.d_vel, unique=True)
    P = np.asarray(plain_opt.positions_m)
    flown = polyhedral_norm(P[1:] - inst.p0_m[None], xv)  # (N, n_p)
    assert np.all(np.isfinite(tb.delta_m[chain]))
    assert np.all(tb.delta_m[chain] <= flown[chain] + 1e-6)
    assert np.any(tb.delta_m[chain] > 0)  # the cut bites somewhere
    assert not np.any(tb.chain_impossible[chain])


def test_cuts_hold_for_the_optimum_without_them(inst, plain_opt):
    """The integer optimum found without the cuts satisfies every cut row (validity)."""
    m = build_model(inst)
    vals = m.start_values(plain_opt.positions_m, plain_opt.velocities_mps)
    assert m.start_violations(vals) == []


def test_cuts_keep_the_optimum_and_tighten_the_lp(inst, plain_opt):
    m = build_model(inst)
    sol = solve(m, SolverOptions(solver="SCIP", rel_gap=1e-7, time_limit_s=60), warm_start=constructive_start(inst))
    assert sol.status == "optimal"
    assert sol.objective == pytest.approx(plain_opt.objective, rel=1e-5, abs=1e-4)
    lp_plain = _lp_bound(build_model(inst, travel_cuts=False))
    lp_cut = _lp_bound(build_model(inst))
    assert lp_cut > lp_plain + 1.0  # strictly tighter here
    assert lp_cut <= plain_opt.objective + 1e-6  # and still a bound


def test_impossible_chain_steps_include_algorithm_1s():
    inst = synthetic_instance(30, 3500.0)
    tb = chain_travel_bounds(inst)
    alg1 = preprocess_communication(inst).b_chain_zero
    assert alg1.any()
    assert np.all(tb.chain_impossible[alg1])  # every step Algorithm 1 rules out
    assert np.all(np.isinf(tb.delta_m[tb.chain_impossible]))
    m = build_model(inst)
    assert all(m.b_chain[i].upBound == 0 for i in np.flatnonzero(tb.chain_impossible))
    # an unreachable chain step cannot be forced: with R tiny no step can connect
    tiny = chain_travel_bounds(inst.with_radius(50.0))
    assert tiny.chain_impossible.all()


def test_travel_bounds_of_some_steps_match_a_full_computation(inst):
    full = chain_travel_bounds(inst)
    R = inst.r_con_m.copy()
    R[:, [1, 4]] -= 400.0
    new = inst.replace(r_con_m=R)
    part = chain_travel_bounds(new, steps=[2, 5], previous=full)
    ref = chain_travel_bounds(new)
    np.testing.assert_array_equal(part.delta_m, ref.delta_m)
    np.testing.assert_array_equal(part.chain_impossible, ref.chain_impossible)
    assert not np.array_equal(ref.delta_m, full.delta_m)  # the change matters
    with pytest.raises(ValueError, match="both"):
        chain_travel_bounds(new, steps=[2])
