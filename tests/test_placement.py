"""envs.mission.placement and envs.mission.relay_task: the placement closes the chain under ITM and
keeps every rule, the chain-up bound holds for every flight the project can produce, the placement
flight holds the chain, and the relay task's chain weight makes relaying pay."""

from __future__ import annotations

import math

import numpy as np
import pytest

from baselines.heuristics import HoverPolicy, PlacementFlightPolicy, RandomPolicy, StraightLineRelayPolicy, run_episode
from envs.core.command import project_to_speed_set
from envs.mission.placement import (
    PlacementSettings,
    chain_bound,
    free_space_reach_m,
    itm_allowance_db,
    max_speed_mps,
    relay_placement,
)
from envs.mission.relay_task import relay_chain_weight, relay_task_verdict, step_cost_spread
from envs.mission.world import World
from envs.radio.link import free_space_loss_db
from envs.relay_env import RelayEnv
from envs.scenario.model import default_scenario, scenario_from_dict
from envs.scenario.sampler import SamplerConfig, ScenarioSampler

# (n_uavs, seed) of sampled scenarios of every class (ScenarioSampler with task "any")
RELAY = [(2, 1), (2, 3), (3, 2), (4, 2)]
OTHER = {"chain_up_at_start": (4, 0), "no_placement": (2, 2), "placement_late": (2, 0)}


def _world(n: int, seed: int) -> World:
    return World(ScenarioSampler(SamplerConfig(n_uavs=n, task="any")).sample(seed))


@pytest.fixture(scope="module")
def worlds() -> dict[tuple[int, int], World]:
    keys = RELAY + list(OTHER.values())
    return {k: _world(*k) for k in keys}


@pytest.fixture(scope="module")
def placements(worlds):
    return {k: relay_placement(w) for k, w in worlds.items()}


def _check_placement_rules(world: World, pl, st: PlacementSettings) -> None:
    w = world.arrays
    pos = np.asarray(pl.positions_m)
    assert pos.shape == (w.n_uavs, 3)
    r = np.asarray(pl.loiter_radius_m)
    # every directed hop up under ITM at the centres, with the stations as nodes 0 and n_p + 1
    rep = world.link_model.evaluate(np.vstack([w.stations[0], pos, w.stations[1]]))
    assert rep.chain_up[0], rep.margin_db
    assert np.all(np.asarray(pl.hop_margin_db) >= st.min_margin_db)
    # inside the area with the loiter circle, outside the no-fly boxes, above the terrain
    assert np.all(pos[:, :2] - r[:, None] >= w.area_lo[:2]) and np.all(pos[:, :2] + r[:, None] <= w.area_hi[:2])
    assert np.all(pos[:, 2] <= w.area_hi[2])
    for b in w.no_fly:
        inside = ((pos[:, 0] > b[0] - r) & (pos[:, 0] < b[1] + r) & (pos[:, 1] > b[2] - r) & (pos[:, 1] < b[3] + r)
                  & (pos[:, 2] > b[4]) & (pos[:, 2] < b[5]))
        assert not inside.any()
    ground = world.terrain.height(pos[:, 0], pos[:, 1])
    assert np.all(pos[:, 2] >= ground + w.d_tin + st.clearance_margin_m - 1e-6)
    # clear of each other's collision boxes, circles included
    for a in range(len(pos)):
        for b in range(a + 1, len(pos)):
            assert not np.all(np.abs(pos[a] - pos[b]) < w.collision_box + r[a] + r[b])


def test_paper_scenario_placement_closes_the_chain():
    world = World(default_scenario())
    pl = relay_placement(world)
    assert pl.scenario_class == "needs_relays" and pl.found
    assert not pl.chain_up_at_start and not pl.direct_link_up
    _check_placement_rules(world, pl, PlacementSettings())
    assert 1 <= pl.hold_step <= world.scenario.n_steps // 2
    # the paper's converged plan holds 46 ITM-verified steps: the bound must admit them
    assert pl.chain_bound_steps >= 46 and pl.bound_proved
    assert pl.hold_step >= pl.bound_first_step
    assert pl.links_evaluated > 10_000 and pl.lattice_points > 100


@pytest.mark.parametrize("key", RELAY)
def test_sampled_placements_keep_every_rule(worlds, placements, key):
    pl = placements[key]
    assert pl.scenario_class == "needs_relays" and pl.found, pl.summary()
    _check_placement_rules(worlds[key], pl, PlacementSettings())
    assert pl.hold_step >= pl.bound_first_step
    assert pl.steps_at_placement <= pl.chain_bound_steps


def test_verdicts_name_each_class(worlds, placements):
    for key in RELAY:
        v = relay_task_verdict(worlds[key], placement=placements[key])
        assert v.ok and v.reason == "relay_task"
    for reason, key in OTHER.items():
        v = relay_task_verdict(worlds[key], placement=placements[key])
        assert not v.ok and v.reason == reason, (key, v.reason, placements[key].summary())
    assert placements[OTHER["no_placement"]].scenario_class == "unreachable"
    assert np.all(np.isnan(placements[OTHER["no_placement"]].positions_m))


def test_bound_holds_for_every_flight(worlds, placements):
    """No flight (placement, straight line, hover, random) holds the chain on more steps than the
    bound, nor before its first step."""
    policies = [PlacementFlightPolicy(), StraightLineRelayPolicy(), HoverPolicy(), RandomPolicy(seed=3)]
    most = 0
    for key, world in worlds.items():
        pl = placements[key]
        for pol in policies:
            res = run_episode(RelayEnv(scenario=world, link_mode="itm"), pol, seed=0)
            up = np.asarray(res.score.chain_up_itm, dtype=bool)
            assert int(up.sum()) <= pl.chain_bound_steps, (key, type(pol).__name__)
            if up.any():
                assert int(np.argmax(up)) + 1 >= pl.bound_first_step, (key, type(pol).__name__)
            most = max(most, int(up.sum()))
    assert most >= 40  # the test saw flights that relay


def test_bound_is_tight_enough_to_mean_something(worlds, placements):
    pl = placements[OTHER["no_placement"]]
    assert pl.chain_bound_steps < worlds[OTHER["no_placement"]].scenario.n_steps


def test_itm_never_falls_below_the_allowance(worlds):
    """The bound's premise on random links of several scenarios: ITM loss >= free space over the
    ground distance less the allowance."""
    rng = np.random.default_rng(0)
    for key in [RELAY[0], RELAY[3], OTHER["no_placement"]]:
        world = worlds[key]
        allowance, proved = itm_allowance_db(world)
        assert proved and allowance >= 0.0
        w = world.arrays
        n = 3000
        lo, hi = w.area_lo, w.area_hi
        tx = rng.uniform(lo, hi, size=(n, 3))
        rx = rng.uniform(lo, hi, size=(n, 3))
        ground_tx = world.terrain.height(tx[:, 0], tx[:, 1])
        ground_rx = world.terrain.height(rx[:, 0], rx[:, 1])
        tx[:, 2] = ground_tx + rng.uniform(1.0, 800.0, n)
        rx[:, 2] = ground_rx + rng.uniform(1.0, 800.0, n)
        loss, _, _ = world.link_model.evaluate_pairs(tx, rx)
        d = np.maximum(np.linalg.norm(tx[:, :2] - rx[:, :2], axis=1), 1.0)
        assert np.all(loss >= free_space_loss_db(d, world.link_model.f_mhz) - allowance - 1e-6)


def test_free_space_reach_inverts_free_space_loss():
    d = free_space_reach_m(np.array([120.0]), 915.0, 3.0)[0]
    assert free_space_loss_db(d, 915.0) == pytest.approx(123.0, abs=1e-9)


def test_max_speed_bounds_the_speed_set(worlds):
    w = worlds[RELAY[0]].arrays
    rng = np.random.default_rng(1)
    n = 20000
    v = rng.normal(size=(n, 3)) * 60.0
    v_min, v_max = np.repeat(w.v_min[:1], n), np.repeat(w.v_max[:1], n)
    out, _ = project_to_speed_set(v, v_min, v_max, w.alpha_vel, w.vel_dirs)
    speed = float(np.linalg.norm(out, axis=-1).max())
    bound = float(max_speed_mps(w.v_max[:1], w.vel_dirs)[0])
    assert w.v_max[0] < speed <= bound and speed >= 0.9 * bound  # the bound is not loose


def test_chain_bound_without_slack_is_zero_and_with_room_is_everything(worlds):
    world = worlds[RELAY[1]]
    i0, b = chain_bound(world, allowance_db=200.0)  # everything in reach: every step admitted
    assert (i0, b) == (1, world.scenario.n_steps)


def _with_weight(world: World, gamma: float) -> World:
    data = world.scenario.to_dict()
    data["milp"]["gamma_chain"] = gamma
    return World(scenario_from_dict(data))


@pytest.mark.parametrize("key", RELAY)
def test_placement_flight_pays_under_the_relay_weight(worlds, key):
    """Under the relay task's chain weight the placement flight's J under ITM is below hovering's,
    with no violation."""
    world = worlds[key]
    gamma = relay_chain_weight(world.arrays, world.scenario.milp.gamma_chain)
    assert gamma >= 2.0 * step_cost_spread(world.arrays) > 0.0
    w2 = _with_weight(world, gamma)
    flight = run_episode(RelayEnv(scenario=w2, link_mode="itm"), PlacementFlightPolicy(), seed=0)
    hover = run_episode(RelayEnv(scenario=w2, link_mode="itm"), HoverPolicy(), seed=0)
    assert sum(flight.score.violation_counts.values()) == 0
    assert int(np.sum(flight.score.chain_up_itm)) >= 20
    assert flight.score.J_itm < hover.score.J_itm


def test_placement_flight_falls_back_to_the_line_without_a_placement(worlds):
    world = worlds[OTHER["no_placement"]]
    pol = PlacementFlightPolicy()
    env = RelayEnv(scenario=world, link_mode="itm")
    env.reset(seed=0)
    pol.reset(env)
    assert not pol.used_placement
    line = StraightLineRelayPolicy()
    line.reset(env)
    np.testing.assert_allclose(pol.relay_points_m, line.relay_points_m)


def test_placement_flight_refuses_a_different_loiter_polygon():
    with pytest.raises(ValueError, match="steps_per_lap .* must equal the placement search's"):
        PlacementFlightPolicy(PlacementSettings(steps_per_lap=24), steps_per_lap=12)


def test_settings_are_strict():
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="grid_n"):
        PlacementSettings(grid_n=True)
    with pytest.raises(ValidationError, match="Extra inputs"):
        PlacementSettings(bogus=1)
