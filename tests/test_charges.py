"""The one step bookkeeping (envs.mission.charges.step_charges): J's share per step, the penalties,
the early end, and windows that add up to the whole trajectory."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from envs.mission.charges import StepCharges, step_charges
from envs.mission.cost import step_costs
from envs.mission.rules import VIOLATIONS
from envs.mission.world import World
from envs.scenario.model import default_scenario


@pytest.fixture(scope="module")
def arr():
    return World(default_scenario()).arrays


def _trajectory(arr, t, seed=0):
    rng = np.random.default_rng(seed)
    v = rng.uniform(-20.0, 20.0, size=(t, arr.n_uavs, 3))
    p = np.concatenate((arr.starts[None], arr.starts[None] + arr.dt_s * np.cumsum(v, axis=0)))
    return p, v


def _no_violations(arr, t):
    """``(flags (kinds, T, n_p), views by kind)``: edit the views, pass the flags."""
    flags = np.zeros((len(VIOLATIONS), t, arr.n_uavs), dtype=bool)
    return flags, {k: flags[j] for j, k in enumerate(VIOLATIONS)}


def test_costs_are_step_costs_and_penalties_weight_times_count(arr):
    p, v = _trajectory(arr, 6)
    chain = np.array([True, False, True, True, False, True])
    flags, kind = _no_violations(arr, 6)
    kind["area"][1] = [True, True]
    kind["no_fly"][4, 0] = True
    ch = step_charges(arr, p, v, chain, flags, gravity_sign="paper", terminate_on=())
    ref = step_costs(p, v, chain, v_min_mps=arr.v_min, v_cruise_mps=arr.v_cruise, t_p=arr.t_p, r_acc=arr.r_acc,
                     g_p=arr.g_p, gamma_chain=arr.gamma_chain, vel_directions=arr.vel_dirs, gravity_sign="paper",
                     gravity_last_move_free=False)  # 6 steps of 50: the mission's last move is not among them
    for k in ref:
        np.testing.assert_array_equal(ch.costs[k], ref[k])
    w = dict(zip(("area", "no_fly", "collision", "ground"), arr.weights))
    assert ch.penalties == {"area": 2 * w["area"], "no_fly": w["no_fly"], "collision": 0.0, "ground": 0.0,
                            "early_end": 0.0}
    assert ch.penalty_total == pytest.approx(2 * w["area"] + w["no_fly"], rel=1e-15)
    np.testing.assert_array_equal(ch.violation_counts["area"], [0, 2, 0, 0, 0, 0])
    assert ch.cost_terms.chain == 2 * arr.gamma_chain
    assert ch.terminated_at is None and ch.terminated_by == ()


def test_windows_add_up_to_the_whole_trajectory(arr):
    n = arr.n_steps
    p, v = _trajectory(arr, n, seed=1)
    chain = np.random.default_rng(2).random(n) < 0.5
    flags, _ = _no_violations(arr, n)
    for sign in ("climb", "paper"):
        whole = step_charges(arr, p, v, chain, flags, gravity_sign=sign)
        cut = 17
        first = step_charges(arr, p[: cut + 1], v[:cut], chain[:cut], flags[:, :cut],
                             gravity_sign=sign)
        rest = step_charges(arr, p[cut:], v[cut:], chain[cut:], flags[:, cut:],
                            step_offset=cut, v_prev_mps=v[cut - 1], gravity_sign=sign)
        for k in whole.costs:
            np.testing.assert_allclose(np.concatenate((first.costs[k], rest.costs[k])), whole.costs[k],
                                       rtol=1e-12, atol=1e-12)
        if sign == "paper":
            assert whole.costs["gravity"][-1] == 0.0 and rest.costs["gravity"][-1] == 0.0
            assert first.costs["gravity"][-1] != 0.0


def test_early_end_only_at_the_first_termination_before_the_end(arr):
    p, v = _trajectory(arr, 4, seed=3)
    chain = np.ones(4, dtype=bool)
    flags, kind = _no_violations(arr, 4)
    kind["crash"][3, 1] = True
    ch = step_charges(arr, p, v, chain, flags, step_offset=10, terminate_on=("crash", "area"))
    assert ch.terminated_at == 4 and ch.terminated_by == ("crash",)
    assert ch.early_end == arr.gamma_chain * (arr.n_steps - 14)
    assert ch.penalties["early_end"] == ch.early_end
    kind["area"][1, 0] = True  # an earlier termination: this window is not where the episode ended
    ch = step_charges(arr, p, v, chain, flags, step_offset=10, terminate_on=("crash", "area"))
    assert ch.terminated_at == 2 and ch.terminated_by == ("area",) and ch.early_end == 0.0
    kind["area"][1, 0] = False
    assert step_charges(arr, p, v, chain, flags, step_offset=10, terminate_on=()).early_end == 0.0
    off = dataclasses.replace(arr, early_end_chain=False)
    assert step_charges(off, p, v, chain, flags, step_offset=10, terminate_on=("crash",)).early_end == 0.0
    at_end = step_charges(arr, p, v, chain, flags, step_offset=arr.n_steps - 4, terminate_on=("crash",))
    assert at_end.terminated_at == 4 and at_end.early_end == 0.0  # nothing left to charge


def test_previous_velocity_is_charged_at_the_first_step(arr):
    p, v = _trajectory(arr, 3, seed=4)
    flags, _ = _no_violations(arr, 3)
    chain = np.ones(3, dtype=bool)
    free = step_charges(arr, p, v, chain, flags, step_offset=5)
    prev = v[0] + 2.0
    charged = step_charges(arr, p, v, chain, flags, step_offset=5, v_prev_mps=prev)
    assert free.costs["acceleration"][0] == 0.0
    assert charged.costs["acceleration"][0] == pytest.approx(float(np.sum(2.0 * arr.r_acc)), rel=1e-12)
    np.testing.assert_array_equal(free.costs["acceleration"][1:], charged.costs["acceleration"][1:])
    assert isinstance(charged, StepCharges)


def test_chain_rules_flags_are_its_violations_stacked(arr):
    from envs.mission.rules import chain_rules

    p, _ = _trajectory(arr, 5, seed=5)
    ground = arr.terrain.height(p[1:, :, 0], p[1:, :, 1])
    r = np.full((5, arr.n_hops), 500.0)
    out = chain_rules(p[1:], ground, arr, r)
    assert out["violation_flags"].shape == (len(VIOLATIONS), 5, arr.n_uavs)
    for j, k in enumerate(VIOLATIONS):
        np.testing.assert_array_equal(out["violation_flags"][j], out["violations"][k])
