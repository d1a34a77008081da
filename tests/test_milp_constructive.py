"""The constructive warm start: feasible by the checker, a full feasible MILP assignment."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.milp.check import check_plan
from baselines.milp.constructive import ConstructiveError, constructive_plan, constructive_start
from baselines.milp.model import build_model
from baselines.milp.synthetic import HillySurface, small_instance, synthetic_instance


@pytest.mark.parametrize("r_con", [4500.0, 3500.0])
def test_stand_in_n50_is_feasible_and_a_valid_start(r_con):
    inst = synthetic_instance(50, r_con)
    plan = constructive_plan(inst)
    assert plan.check.ok, plan.check.summary()
    # real terrain (the surface the TIN was sampled from) is reported; here it is cleared too
    full = check_plan(inst, plan.positions_m, plan.velocities_mps, terrain=HillySurface())
    assert full.ok_real_terrain
    for form in ("compact", "paper"):
        m = build_model(inst, formulation=form)
        vals = m.start_values(plan.positions_m, plan.velocities_mps)
        assert m.start_violations(vals) == []
        assert m.objective_of(vals) == pytest.approx(plan.check.objective, rel=1e-9, abs=1e-9)


def test_connecting_beats_loitering_when_it_pays():
    inst = synthetic_instance(50, 3500.0)
    plan = constructive_plan(inst)
    assert plan.check.chain_up.sum() > 30  # the chain forms and stays
    loiter_j = inst.gamma_chain * inst.n_steps + float(
        np.sum(inst.n_steps * inst.t_p * (inst.v_cruise_mps**2 + 2 * inst.v_cruise_mps * (inst.v_min_mps - inst.v_cruise_mps)))
    )
    assert plan.check.objective < loiter_j


def test_large_radius_loiters_at_minimum_speed_without_acceleration():
    inst = synthetic_instance(50, 4500.0)
    raw = constructive_plan(inst, polish=False)
    assert raw.check.chain_up.all()
    # straight flight at V_min: the least drag, no acceleration
    assert raw.check.cost_terms.acceleration == pytest.approx(0.0, abs=1e-6)
    assert raw.check.cost_terms.drag == pytest.approx(-2570.0)
    # the LP polish keeps the pattern and can only lower J (here: trading a little turning for descent)
    pol = constructive_plan(inst)
    assert pol.check.ok and pol.check.objective <= raw.check.objective + 1e-9


def test_polish_lowers_j_of_a_connecting_plan():
    inst = synthetic_instance(10, 4200.0)
    raw = constructive_plan(inst, polish=False)
    pol = constructive_plan(inst)
    assert pol.check.ok
    assert pol.check.objective < raw.check.objective - 10.0  # the connecting plan now beats loitering
    assert pol.check.chain_up.sum() > raw.check.chain_up.sum()


@pytest.mark.parametrize(
    "kw",
    [
        dict(gravity_sign="paper"),
        dict(v_prev_mps=np.array([[0.0, -20.0, 0.0], [-10.0, 0.0, 0.0]])),
        dict(dt_s=1.0),
    ],
)
def test_variants_are_feasible(kw):
    inst = synthetic_instance(30, 4200.0, **kw)
    P, V = constructive_start(inst)
    assert check_plan(inst, P, V).ok


def test_three_uavs_and_one_uav():
    three = synthetic_instance(
        30,
        3500.0,
        p0_m=np.array([[6000.0, 5500.0, 250.0], [6000.0, 5000.0, 250.0], [5500.0, 5200.0, 300.0]]),
        v_min_mps=6.0,
        v_max_mps=(33.0, 25.0, 28.0),
        v_cruise_mps=(25.0, 21.0, 22.0),
    )
    assert constructive_plan(three).check.ok
    one = synthetic_instance(20, 4000.0, p0_m=np.array([[5000.0, 4000.0, 250.0]]), v_min_mps=6.0, v_max_mps=33.0, v_cruise_mps=25.0)
    assert constructive_plan(one).check.ok


def test_time_varying_and_asymmetric_radii():
    inst = small_instance(8, 1950.0)
    r = inst.r_con_m.copy()
    r[:, 4:] -= 80.0
    r[1] -= 30.0
    a = inst.with_radius(r)
    P, V = constructive_start(a)
    assert check_plan(a, P, V).ok


def test_infeasible_instance_raises_clearly():
    bad = small_instance(6, 1950.0, d_tin_m=1000.0)
    with pytest.raises(ConstructiveError, match="checker"):
        constructive_start(bad)
    plan = constructive_plan(bad, strict=False)
    assert not plan.check.ok and "tin_clearance" in plan.check.rules()
