"""Anchored claims (baselines/anchors.py, model_connectivity.build_anchor): the boxes, the MILP rows,
the travel cuts, the checker, link floors and the planner's use of them."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.anchors import HeuristicFlight, anchor_boxes, refuted_anchor_steps
from baselines.milp.check import check_plan
from baselines.milp.instance import InstanceError
from baselines.milp.model import build_model
from baselines.milp.solve import SolverOptions, solve
from baselines.milp.synthetic import small_instance
from baselines.planner import PlannerSettings, load_planner_settings

OPTS = SolverOptions(solver="SCIP", rel_gap=1e-4, time_limit_s=60)
# boxes about the two UAVs' starts of small_instance (2600, 2300, 250) and (2600, 2000, 250)
BOXES = np.array([
    [[2450.0, 2150.0, 200.0], [2750.0, 2450.0, 320.0]],
    [[2450.0, 1850.0, 200.0], [2750.0, 2150.0, 320.0]],
])


def _flight(pos: np.ndarray, up: np.ndarray, violations: int = 0) -> HeuristicFlight:
    n_p = pos.shape[1]
    return HeuristicFlight(positions_m=pos, velocities_mps=np.zeros((pos.shape[0] - 1, n_p, 3)), chain_up_itm=up,
                           j_itm=0.0, violations=violations)


def test_anchor_boxes_enclose_the_last_verified_configuration():
    s = load_planner_settings().anchors.model_copy(update={"pad_m": 5.0, "max_extent_m": 100.0, "max_z_extent_m": 20.0})
    T = 6
    pos = np.zeros((T + 1, 2, 3))
    pos[:, 1] = [2000.0, 0.0, 500.0]
    for i, x in enumerate([0.0, 300.0, 600.0, 900.0, 960.0, 1000.0, 1040.0]):  # UAV 1 arrives, then loiters
        pos[i, 0] = [x, 0.0, 500.0]
    pos[5, 1, 2] = 510.0
    up = np.array([True, False, True, True, True, False])  # steps 1, 3, 4, 5 verified
    box = anchor_boxes(_flight(pos, up), s)
    assert box is not None and box.shape == (2, 2, 3)
    # the last verified steps first: 5 (x 1000), 4 (960), 3 (900); step 1 (x 300) would exceed 100 m
    np.testing.assert_allclose(box[0], [[900.0 - 5, -5.0, 495.0], [1000.0 + 5, 5.0, 505.0]])
    np.testing.assert_allclose(box[1], [[1995.0, -5.0, 495.0], [2005.0, 5.0, 515.0]])
    # a vertical spread over the limit stops the window too
    s2 = s.model_copy(update={"max_z_extent_m": 5.0})
    np.testing.assert_allclose(anchor_boxes(_flight(pos, up), s2)[1], [[1995.0, -5.0, 505.0], [2005.0, 5.0, 515.0]])
    # no verified step, or a flight with violations: no anchors
    assert anchor_boxes(_flight(pos, np.zeros(T, dtype=bool)), s) is None
    assert anchor_boxes(_flight(pos, up, violations=1), s) is None


def test_refuted_anchor_steps_are_anchored_claims_with_a_failing_hop():
    b_anchor = np.array([1, 1, 0, 1], dtype=np.int8)
    b_chain = np.array([1, 1, 1, 0], dtype=np.int8)
    failing = np.zeros((6, 4), dtype=bool)
    failing[2, 1] = failing[0, 2] = failing[1, 3] = True
    np.testing.assert_array_equal(refuted_anchor_steps(b_anchor, b_chain, failing), [False, True, False, False])
    assert not refuted_anchor_steps(None, b_chain, failing).any()


def test_instance_validates_anchor_boxes():
    inst = small_instance(4, 3000.0)
    with pytest.raises(InstanceError, match="anchor_box_m"):
        inst.replace(anchor_box_m=np.zeros((3, 2, 3)))
    with pytest.raises(InstanceError, match="low corner"):
        inst.replace(anchor_box_m=BOXES[:, ::-1])
    with pytest.raises(InstanceError, match="anchor_steps"):
        inst.replace(anchor_box_m=BOXES, anchor_steps=np.ones(3, dtype=bool))


def test_anchored_claims_hold_the_chain_where_no_hop_fits_its_radius():
    # radius 0: no hop can be claimed by its length; the boxes about the starts are the only way
    inst = small_instance(4, 0.0).replace(anchor_box_m=BOXES)
    m = build_model(inst)
    sol = solve(m, OPTS)
    assert sol.status == "optimal"
    assert np.all(np.asarray(sol.b_chain) == 1) and np.all(np.asarray(sol.b_anchor) == 1)
    P = np.asarray(sol.positions_m)[1:]
    assert np.all(P >= BOXES[None, :, 0] - 1e-4) and np.all(P <= BOXES[None, :, 1] + 1e-4)
    assert sol.cost_terms.chain == pytest.approx(0.0, abs=1e-9)
    # the checker credits the anchored claims and reproduces the solver's J
    chk = check_plan(m.instance, np.asarray(sol.positions_m), np.asarray(sol.velocities_mps))
    assert chk.ok and np.all(chk.chain_up)
    assert chk.objective == pytest.approx(sol.objective, rel=1e-6, abs=1e-3)
    # the travel cuts account for the anchors: the same optimum without them
    plain = solve(build_model(inst, travel_cuts=False), OPTS)
    assert plain.objective == pytest.approx(sol.objective, rel=1e-5, abs=1e-3)
    # the solution is its own feasible warm start
    vals = m.start_values(np.asarray(sol.positions_m), np.asarray(sol.velocities_mps))
    assert not m.start_violations(vals, tol=1e-5)
    assert m.objective_of(vals) == pytest.approx(sol.objective, rel=1e-6, abs=1e-3)


def test_forbidden_anchor_steps_are_not_claimed_and_match_a_fresh_build():
    inst = small_instance(4, 0.0).replace(anchor_box_m=BOXES)
    m = build_model(inst)
    allowed = np.array([True, False, True, False])
    assert m.set_anchor_steps(allowed) == 2
    got = solve(m, OPTS)
    ref = solve(build_model(inst.replace(anchor_steps=allowed)), OPTS)
    assert got.status == ref.status == "optimal"
    np.testing.assert_array_equal(np.asarray(got.b_chain), [1, 0, 1, 0])
    assert got.objective == pytest.approx(ref.objective, rel=1e-6, abs=1e-6)
    # no anchors anywhere: the model without boxes (no claim possible at radius 0)
    m.set_anchor_steps(np.zeros(4, dtype=bool))
    none = solve(m, OPTS)
    bare = solve(build_model(small_instance(4, 0.0)), OPTS)
    assert not np.any(np.asarray(none.b_chain)) and none.objective == pytest.approx(bare.objective, rel=1e-6, abs=1e-6)


def test_link_floors_do_not_bind_anchored_claims():
    inst = small_instance(4, 0.0).replace(anchor_box_m=BOXES)
    m = build_model(inst)
    m.set_link_floors(np.full((2, 4), 450.0))  # above the boxes' tops (320 m)
    sol = solve(m, OPTS)
    assert np.all(np.asarray(sol.b_chain) == 1)  # still claimed, in the boxes, below the floors
    assert np.all(np.asarray(sol.positions_m)[1:, :, 2] <= 320.0 + 1e-4)


def test_boxes_out_of_reach_allow_no_claim():
    far = BOXES.copy()
    far[:, :, 0] -= 2400.0  # 2.4 km west: out of reach in 4 steps at these speeds for the first steps
    inst = small_instance(4, 0.0).replace(anchor_box_m=far)
    m = build_model(inst)
    assert m.anchor_reachable is not None and not m.anchor_reachable[0]
    sol = solve(m, OPTS)
    assert sol.status == "optimal" and np.asarray(sol.b_chain)[0] == 0


def test_paper_formulation_refuses_anchors():
    inst = small_instance(4, 3000.0).replace(anchor_box_m=BOXES)
    with pytest.raises(ValueError, match="compact"):
        build_model(inst, formulation="paper")
    with pytest.raises(ValueError, match="anchors.enabled needs formulation 'compact'"):
        PlannerSettings(formulation="paper", link_floors={"enabled": False})


def test_warm_start_prefers_the_heuristic_first_and_ranks_by_the_judge():
    from baselines.milp.constructive import constructive_start
    from baselines.planner.starts import best_start

    inst = small_instance(4, 3000.0).replace(anchor_box_m=BOXES)
    m = build_model(inst)
    opt = solve(m, OPTS)
    pos_c, vel_c = constructive_start(inst)
    j_c = m.objective_of(m.start_values(pos_c, vel_c))
    assert opt.objective < j_c - 1e-6  # the optimum is the better start by the MILP's J
    # a preferred candidate that violates no row is taken even with the higher J
    extra = [("heuristic", pos_c, vel_c, True)]
    _, label, _ = best_start(m, inst, opt, None, extra)
    assert label.startswith("heuristic")
    _, label, _ = best_start(m, inst, opt, None, [("heuristic", pos_c, vel_c, False)])
    assert label.startswith("previous plan")
    # a judge (the planner's: J under ITM) ranks instead of the MILP's J: here it reverses the order
    _, label, _ = best_start(m, inst, opt, None, None, judge=lambda vals: -m.objective_of(vals))
    assert label.startswith("constructive plan")


def _short_paper(horizon_s: float = 24.0, gamma_chain: float = 440.0):
    """The paper scenario cut to N = 8, with a chain weight (eq. (30)) at which the heuristic's
    late chain (steps 6-8 under ITM) pays for the flight to it, just below the relay task's weight
    (2 Delta = 442 here), so the radius-only loop runs first."""
    from envs.scenario.model import default_scenario, scenario_from_dict

    base = default_scenario()
    d = base.to_dict()
    d["time"]["horizon_s"] = horizon_s
    d["milp"]["gamma_chain"] = gamma_chain
    return scenario_from_dict(d, source_dir=base.source_dir)


def test_the_anchored_phase_finds_the_chain_the_radius_loop_cannot():
    """Radii of 100 m: no hop fits, the paper's loop claims nothing (chainless); the anchored phase
    flies to the heuristic's verified configuration and holds the chain there, ITM-verified."""
    from envs.mission.evaluate import score
    from envs.mission.world import World

    from baselines.planner import plan

    world = World(_short_paper())
    tight = dict(r_con_init_m=100.0, free_space_radii=False, time_limit_s=20.0, max_iterations=8)
    no_anchors = {**load_planner_settings().anchors.model_dump(), "enabled": False}
    off = plan(world, load_planner_settings().with_overrides(anchors=no_anchors, **tight))
    # a chain can be held (the placement search finds one), so a plan without one is "chainless"
    assert off.termination == "chainless" and off.verified_chain_steps == 0 and not off.converged
    assert "although the placement search found one held from step" in off.message
    p = plan(world, load_planner_settings().with_overrides(**tight))
    first = [r for r in p.history if r.anchor_steps_allowed == 0]
    second = [r for r in p.history if r.anchor_steps_allowed > 0]
    assert first and second and first[-1].index < second[0].index  # the radius-only loop, then the anchored one
    assert [r.index for r in p.history] == list(range(len(p.history)))
    assert "anchored phase" in p.message
    assert p.converged and p.verified_chain_steps > 0
    assert p.verified_chain_steps == p.claimed_chain_steps  # every claim ITM-verified
    assert p.history[p.selected_iteration].anchored_claims > 0
    sc = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(sc.violation_counts.values()) == 0
    assert sc.steps_chain_up_itm >= p.verified_chain_steps
    assert sc.J_itm < score(world, off.positions_m, off.velocities_mps, r_con_m=off.r_con_m).J_itm  # a better J under ITM
