"""The planner on sampled scenarios: short horizons plan to convergence with the shipped
defaults, every claimed chain step ITM-verified, no violation, and the chain up under ITM on at least
as many steps as the straight-line relay heuristic reaches.

Every sampled start is admissible under the planner's TIN (the sampler guarantees it), so
``raise_starts`` is a no-op here. At a 30 s horizon (N = 10) most sampled scenarios cannot form a
chain at all (the relays cannot reach their positions in 10 steps: the straight-line heuristic
reaches none either); the planner must then say ``no_chain`` quickly, not spend its budget. The
cases are sampler seeds of both kinds (a chain that the planner must find, and none at all), each
planned in seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from baselines.heuristics import StraightLineRelayPolicy, run_episode
from baselines.planner import load_planner_settings, plan
from envs.mission.evaluate import score
from envs.mission.world import World
from envs.relay_env import RelayEnv

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_planner_suite import case_scenario  # noqa: E402

CASES = ((4, 0, 30.0),)
"""(n_uavs, sampler seed, horizon s) of scenarios that converge."""

NO_CHAIN = ((2, 0, 30.0), (3, 3, 30.0))
"""(n_uavs, sampler seed, horizon s) of scenarios where no chain can form within the horizon."""


@pytest.mark.parametrize(("n_uavs", "seed", "horizon_s"), CASES)
def test_sampled_scenario_plans_to_convergence(n_uavs, seed, horizon_s):
    case = {"name": f"k{n_uavs}_s{seed}", "n_uavs": n_uavs, "seed": seed}
    world = World(case_scenario(case, horizon_s=horizon_s, raise_starts=True))
    st = world.scenario.starts_m
    assert np.all(st[:, 2] >= world.tin.height(st[:, 0], st[:, 1]) + world.scenario.safety.d_tin_m)
    p = plan(world)
    assert p.termination == "converged" and p.converged
    assert p.claimed_chain_steps > 0 and p.verified_chain_steps == p.claimed_chain_steps
    s = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(s.violation_counts.values()) == 0 and not np.any(s.speed_infeasible)
    line = run_episode(RelayEnv(scenario=world), StraightLineRelayPolicy(), seed=0)
    assert s.steps_chain_up_itm >= line.score.steps_chain_up_itm


@pytest.mark.parametrize(("n_uavs", "seed", "horizon_s"), NO_CHAIN)
def test_sampled_scenario_without_a_chain_says_so(n_uavs, seed, horizon_s):
    case = {"name": f"k{n_uavs}_s{seed}", "n_uavs": n_uavs, "seed": seed}
    world = World(case_scenario(case, horizon_s=horizon_s, raise_starts=False))
    p = plan(world)
    assert p.termination == "no_chain" and not p.converged
    assert p.claimed_chain_steps == 0 and len(p.history) <= 3
    s = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(s.violation_counts.values()) == 0
    line = run_episode(RelayEnv(scenario=world), StraightLineRelayPolicy(), seed=0)
    assert line.score.steps_chain_up_itm == 0 and s.steps_chain_up_itm == 0


def test_a_relay_run_out_of_budget_returns_the_relay_flight_and_it_round_trips(tmp_path):
    """A relay-task scenario (chain weight just below the relay task's, so the radius loop runs first)
    with one short solve: the radius loop's plan holds no verified chain,
    the relay heuristic's flight does; the flight is returned (status "heuristic", flagged, not
    converged), its claims are its ITM-verified steps, and the plan saves and loads."""
    from baselines.plan import Plan
    from envs.mission.evaluate import score
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    from envs.mission.relay_task import step_cost_spread
    from envs.scenario.model import scenario_from_dict

    sc = ScenarioSampler(SamplerConfig(n_uavs=2, task="relay", terrains=("N55W003_lothian",))).sample(0)
    data = sc.to_dict()
    # just below the relay weight: the paper's order (radius loop first), and the chain still pays
    data["milp"]["gamma_chain"] = float(int(1.9 * step_cost_spread(World(sc).arrays)))
    world = World(scenario_from_dict(data))
    settings = load_planner_settings().with_overrides(time_limit_s=2.0, total_time_limit_s=1.0, max_iterations=1)
    p = plan(world, settings)
    flight = max(p.history, key=lambda r: r.index)
    assert flight.status == "heuristic" and p.selected_iteration == flight.index
    assert not p.converged and any("relay heuristic's flight is returned" in f for f in p.flags)
    sc = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(sc.violation_counts.values()) == 0 and sc.steps_chain_up_itm > 0
    assert p.claimed_chain_steps == p.verified_chain_steps == sc.steps_chain_up_itm
    first = p.history[0]
    assert sc.J_itm < first.j_itm
    p.save(tmp_path / "p")
    q = Plan.load(tmp_path / "p")
    assert q.history[q.selected_iteration].status == "heuristic"
    np.testing.assert_array_equal(q.positions_m, p.positions_m)


def test_a_relay_weighted_run_is_anchored_from_the_first_solve():
    """Under the relay task's chain weight the MILP claims only inside the anchor boxes of the relay
    heuristic's flight from the first solve on, and converges with the chain ITM-verified."""
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    world = World(ScenarioSampler(SamplerConfig(n_uavs=2, task="relay", terrains=("N55W003_lothian",))).sample(0))
    p = plan(world, load_planner_settings().with_overrides(time_limit_s=10.0, total_time_limit_s=30.0))
    assert "from the first solve" in p.message
    assert all(r.anchor_steps_allowed > 0 for r in p.history if r.status != "heuristic")
    assert np.all(p.history[0].r_con_m == 0.0)
    sc = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(sc.violation_counts.values()) == 0 and sc.steps_chain_up_itm >= 30
    assert p.verified_chain_steps == p.claimed_chain_steps > 0
