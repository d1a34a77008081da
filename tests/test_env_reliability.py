"""Bad input to the environment API: fleets the observation cannot tell apart, clipped actions,
unknown reset options (named in a warning), and seeded action / observation spaces (the same
samples in every process)."""

from __future__ import annotations

import copy
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from envs.observation import MAX_FLEET
from envs.relay_env import ResetOptionWarning, parallel_env
from envs.scenario.model import default_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def _fleet(base, n: int):
    """The paper scenario with ``n`` UAVs in a row (copies of its first UAV)."""
    d = copy.deepcopy(base.to_dict())
    tpl = d["uavs"][0]
    d["uavs"] = [dict(copy.deepcopy(tpl), name=f"uav_{k}", start_m=[4000.0 + 400.0 * k, 5000.0, 300.0])
                 for k in range(n)]
    return scenario_from_dict(d)


def _proxy_env(**kw):
    return parallel_env(link_mode="proxy", itm_diagnostics=False, **kw)


def test_version_2_refuses_a_fleet_larger_than_it_observes(paper):
    env6 = _proxy_env(scenario=_fleet(paper, MAX_FLEET))
    obs, _ = env6.reset(seed=0)
    assert obs["uav_0"][env6.observation_layout["fleet_size"]][0] == np.float32(1.0)
    with pytest.raises(ValueError, match=rf"has {MAX_FLEET + 1} UAVs; the version-2 observation .* 1 to {MAX_FLEET} "
                                         r"UAVs: use fewer UAVs or obs_version=1"):
        _proxy_env(scenario=_fleet(paper, MAX_FLEET + 1))
    # version 1 gives every other UAV its own slot, so it tells 6 and 7 apart
    e7 = _proxy_env(scenario=_fleet(paper, MAX_FLEET + 1), obs_version=1)
    e6 = _proxy_env(scenario=_fleet(paper, MAX_FLEET), obs_version=1)
    assert e7.observation_space("uav_0").shape[0] == e6.observation_space("uav_0").shape[0] + 3


@pytest.mark.parametrize("value", [5.0, 1e300, -(2.0 ** 62)])
def test_clipped_actions_are_reported_and_counted(paper, value):
    e = _proxy_env()
    _, infos = e.reset(seed=0)
    assert not infos["uav_0"]["clipped"].any() and infos["uav_0"]["clipped_steps"].tolist() == [0, 0]
    bad = {"uav_0": np.array([value, 0.0, 0.0]), "uav_1": np.array([0.5, 0.0, 0.0])}
    for step in (1, 2):
        _, _, _, _, infos = e.step(bad)
        for a in e.possible_agents:
            assert infos[a]["clipped"].tolist() == [True, False]
            assert infos[a]["clipped_steps"].tolist() == [step, 0]
    _, _, _, _, infos = e.step({"uav_0": np.array([1.0, -1.0, 0.0]), "uav_1": np.zeros(3)})
    assert infos["uav_1"]["clipped"].tolist() == [False, False]  # the bounds themselves are not clipped
    assert infos["uav_1"]["clipped_steps"].tolist() == [2, 0]
    _, infos = e.reset(seed=0)
    assert infos["uav_0"]["clipped_steps"].tolist() == [0, 0]  # counted per episode


def test_a_refused_step_does_not_count_a_clip(paper):
    e = _proxy_env()
    e.reset(seed=0)
    with pytest.raises(ValueError, match="non-finite action"):
        e.step({"uav_0": np.array([5.0, 0.0, 0.0]), "uav_1": np.array([np.nan, 0.0, 0.0])})
    _, _, _, _, infos = e.step({"uav_0": np.zeros(3), "uav_1": np.zeros(3)})
    assert infos["uav_0"]["clipped_steps"].tolist() == [0, 0]


def test_unknown_reset_options_are_named(paper):
    e = _proxy_env()
    with pytest.raises(TypeError, match="options must be a dict"):
        e.reset(seed=0, options=[("randomize_starts", 1.0)])
    assert not e.agents  # nothing was reset
    msg = r"unknown option\(s\) \['bogus'\] ignored; known options: scenario, sampler, randomize_starts"
    with pytest.warns(ResetOptionWarning, match=msg):
        _, infos = e.reset(seed=0, options={"bogus": 1, "randomize_starts": 0.0})
    np.testing.assert_array_equal(infos["uav_0"]["positions_m"], paper.starts_m)
    with warnings.catch_warnings():
        warnings.simplefilter("error", ResetOptionWarning)  # strict use: an error
        with pytest.raises(ResetOptionWarning, match=msg):
            e.reset(seed=0, options={"bogus": 1})
        e.reset(seed=0, options={"randomize_starts": 0.0})  # known keys: no warning
    assert e.agents == e.possible_agents


def test_reset_seed_seeds_every_space(paper):
    def samples(seed):
        e = _proxy_env()
        e.reset(seed=seed)
        return ([e.action_space(a).sample() for a in e.possible_agents for _ in range(3)]
                + [e.observation_space(a).sample() for a in e.possible_agents])

    a, b, c = samples(0), samples(0), samples(1)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    assert not np.array_equal(a[0], a[3])  # each agent its own stream


_SAMPLE = """
import json, sys
from envs.relay_env import ResetOptionWarning, parallel_env
env = parallel_env(link_mode="proxy", itm_diagnostics=False)
obs, infos = env.reset(seed=0)
print(json.dumps({a: env.action_space(a).sample().tolist() for a in env.agents}))
"""


def test_the_readme_example_samples_the_same_actions_in_two_processes():
    run = lambda: subprocess.run([sys.executable, "-c", _SAMPLE], capture_output=True, text=True, cwd=ROOT,
                                 env={**os.environ, "PYTHONPATH": str(ROOT)}, timeout=300)
    r1, r2 = run(), run()
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    a1, a2 = json.loads(r1.stdout.splitlines()[-1]), json.loads(r2.stdout.splitlines()[-1])
    assert a1 == a2 and set(a1) == {"uav_0", "uav_1"}


def test_the_sampler_option_draws_relay_task_scenarios_by_name():
    from envs.relay_env import RelayEnv
    from envs.scenario.model import default_scenario

    env = RelayEnv(scenario=default_scenario(), sampler="relay")
    env.reset(seed=3)
    sc = env.unwrapped.scenario
    assert sc.n_uavs == 2 and "relay task (gamma_chain" in sc.description
    env.reset(seed=3, options={"sampler": "any"})
    assert "relay task" not in env.unwrapped.scenario.description
    with pytest.raises(ValueError, match="sampler must be one of \\('relay', 'any'\\)"):
        RelayEnv(scenario=default_scenario(), sampler="relays")
