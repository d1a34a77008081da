"""The planner on sampled scenarios (issue 10): short horizons plan to convergence with the shipped
defaults, every claimed chain step ITM-verified, no violation, and the chain up under ITM on at least
as many steps as the straight-line relay heuristic reaches.

The cases are sampler seeds whose UAV starts lie above the planner's TIN + d_TIN today (most
sampled starts lie below it in mountains, where iteration 0 is infeasible until the TIN is
refined); each plans in seconds on 2 cores.
"""

from __future__ import annotations

import numpy as np
import pytest

from baselines.heuristics import StraightLineRelayPolicy, run_episode
from baselines.planner import plan
from envs.mission.evaluate import score
from envs.mission.world import World
from envs.relay_env import RelayEnv
from envs.scenario.model import scenario_from_dict
from envs.scenario.sampler import SamplerConfig, ScenarioSampler

CASES = ((2, 16, 30.0), (2, 16, 60.0))
"""(n_uavs, sampler seed, horizon s)."""


def _sampled(n_uavs: int, seed: int, horizon_s: float):
    sc = ScenarioSampler(SamplerConfig(n_uavs=n_uavs)).sample(seed)
    d = sc.to_dict()
    d["time"]["horizon_s"] = horizon_s
    return scenario_from_dict(d, source_dir=sc.source_dir)


@pytest.mark.parametrize(("n_uavs", "seed", "horizon_s"), CASES)
def test_sampled_scenario_plans_to_convergence(n_uavs, seed, horizon_s):
    world = World(_sampled(n_uavs, seed, horizon_s))
    st = world.scenario.starts_m
    assert np.all(st[:, 2] >= world.tin.height(st[:, 0], st[:, 1]) + world.scenario.safety.d_tin_m)
    p = plan(world)
    assert p.termination == "converged" and p.converged
    assert p.claimed_chain_steps > 0 and p.verified_chain_steps == p.claimed_chain_steps
    s = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(s.violation_counts.values()) == 0 and not np.any(s.speed_infeasible)
    line = run_episode(RelayEnv(scenario=world), StraightLineRelayPolicy(), seed=0)
    assert s.steps_chain_up_itm >= line.score.steps_chain_up_itm
