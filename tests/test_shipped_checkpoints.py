"""The shipped checkpoints: the any-task suite's (agents/data/checkpoints/) and the relay policies
(agents/data/checkpoints/relay/) load as package data, fly the environment they were trained for,
and configs/heldout.yaml and configs/heldout_relay.yaml name exactly them."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest
import yaml

from agents.learn.policy_io import PolicyAgent
from envs.relay_env import parallel_env

ROOT = Path(__file__).resolve().parents[1]
CKPT = Path(str(files("agents.data") / "checkpoints"))
NAMES = sorted(p.name for p in CKPT.iterdir() if p.is_dir() and p.name != "relay")
RELAY = CKPT / "relay"
RELAY_NAMES = sorted(p.name for p in RELAY.iterdir() if p.is_dir())
RELAY_ALGO = {"bc_relay": ("bc", 241), "dagger_relay": ("dagger", 241), "bc_ppo_relay": ("bc_ppo", 241),
              "bc_relay_unseen": ("bc", 181)}  # name -> (algo, training scenarios of the relay set)
ALGO = {"bc": "bc", "dagger": "dagger", "dagger_sr": "dagger", "bc_ppo": "bc_ppo", "ppo": "ppo"}  # name -> algo


def test_the_headline_checkpoints_ship():
    assert NAMES == sorted(f"{a}_s{s}" for a in ALGO for s in range(3))


@pytest.mark.parametrize("name", NAMES)
def test_a_shipped_checkpoint_flies_its_env(name):
    agent = PolicyAgent.load(CKPT / name)
    assert agent.meta["obs_version"] == 2 and agent.meta["algo"] == ALGO[name.rsplit("_s", 1)[0]]
    if agent.meta["algo"] == "dagger":  # dagger_sr: its rollouts were shielded, dagger's were not
        assert agent.meta["config"]["dagger"].get("shield", False) == name.startswith("dagger_sr")
    if not name.startswith("ppo_"):  # trained on the whole reference set: 241 of its 301 scenarios (60 validate)
        assert len(agent.meta["train_scenarios"]) == 241
    env = parallel_env(**{**agent.env_kwargs, "link_mode": "proxy", "itm_diagnostics": False})
    obs, infos = env.reset(seed=0)
    agent.reset(env)
    for _ in range(3):
        act = agent.act(obs, infos)
        assert set(act) == set(env.agents)
        assert all(a.shape == (3,) and np.all(np.abs(a) <= 1.0) for a in act.values())
        obs, _, _, _, infos = env.step(act)


def test_heldout_config_names_the_shipped_checkpoints():
    cfg = yaml.safe_load((ROOT / "configs" / "heldout.yaml").read_text())
    named = [Path(c).name for m in cfg["methods"] if m.get("kind") == "policy" for c in m["checkpoints"]]
    assert sorted(set(named)) == NAMES  # each once, and once more behind the shield
    assert sorted(named) == sorted(NAMES * 2)
    for m in cfg["methods"]:
        for c in m.get("checkpoints", []):
            assert (ROOT / "configs" / c).resolve() == (CKPT / Path(c).name).resolve()


@pytest.mark.parametrize("name", NAMES)
def test_the_numpy_actor_is_the_policys_deterministic_action(name):
    agent = PolicyAgent.load(CKPT / name)
    assert agent.numpy_forward  # every shipped policy is a plain MLP actor
    rng = np.random.default_rng(0)
    lo, hi = agent.model.observation_space.low, agent.model.observation_space.high
    obs = rng.uniform(lo, hi, size=(64, agent.obs_dim)).astype(np.float32)
    want, _ = agent.model.predict(obs, deterministic=True)
    np.testing.assert_allclose(agent.act_batch(obs), np.clip(want, -1.0, 1.0), atol=1e-6, rtol=0)
    sampling = PolicyAgent.load(CKPT / name, deterministic=False)
    assert not sampling.numpy_forward  # sampling acts through predict


def test_the_numpy_actor_follows_training_in_place():
    import torch

    agent = PolicyAgent.load(CKPT / "bc_s0")
    obs = np.zeros((2, agent.obs_dim), dtype=np.float32)
    before = agent.act_batch(obs)
    with torch.no_grad():
        agent.model.policy.action_net.bias.add_(0.05)  # as an optimiser step would
    want, _ = agent.model.predict(obs, deterministic=True)
    after = agent.act_batch(obs)
    np.testing.assert_allclose(after, np.clip(want, -1.0, 1.0), atol=1e-6, rtol=0)
    assert not np.allclose(after, before)


def test_the_shield_keeps_a_shipped_policy_clear_on_a_sampled_four_uav_scenario():
    """The held-out case that found the shield's repair gap (BC+PPO seed 0 on k4_lothian-001017: two
    UAVs 39 steps inside each other's boxes, one pinned at the area's edge): behind the shield now
    no violation of any kind, and no step at which nothing was safe."""
    from agents.suites import build_scenario
    from agents.evaluate.config import load_heldout_config
    from baselines.heuristics import run_episode
    from envs.safety import ShieldedPolicy

    cfg = load_heldout_config(ROOT / "configs" / "heldout.yaml")
    task = next(t for t in cfg.tasks() if t.key == "k4_lothian-001017")
    agent = PolicyAgent.load(CKPT / "bc_ppo_s0")
    env = parallel_env(scenario=build_scenario(task), **agent.env_kwargs)
    pilot = ShieldedPolicy(agent)
    res = run_episode(env, pilot, seed=task.seed)
    assert env.world.scenario.n_uavs == 4 and res.score.n_steps == 50
    assert sum(res.score.violation_counts.values()) == 0 and pilot.n_unsafe == 0
    assert pilot.n_changed > 0  # the shield did act


def test_the_relay_checkpoints_ship_and_fly_their_env():
    assert RELAY_NAMES == sorted(f"{a}_s{s}" for a in RELAY_ALGO for s in range(3))
    for name in RELAY_NAMES:
        agent = PolicyAgent.load(RELAY / name)
        algo, n_train = RELAY_ALGO[name.rsplit("_s", 1)[0]]
        assert agent.meta["algo"] == algo and agent.meta["obs_version"] == 2
        assert agent.meta["config"]["demos"]["path"] == "../datasets/demos_relay"
        assert len(agent.meta["train_scenarios"]) == n_train
        terrains = {t["terrain"] for t in agent.meta["train_scenarios"]}
        assert ("N44W072_white_mountains" in terrains) == (not name.startswith("bc_relay_unseen")), name
        env = parallel_env(**{**agent.env_kwargs, "link_mode": "proxy", "itm_diagnostics": False})
        obs, infos = env.reset(seed=0)
        agent.reset(env)
        act = agent.act(obs, infos)
        assert set(act) == set(env.agents) and all(np.all(np.abs(a) <= 1.0) for a in act.values())


def test_the_relay_suites_name_the_shipped_relay_checkpoints():
    named = set()
    for suite in ("heldout_relay.yaml", "heldout_relay_unseen.yaml"):
        cfg = yaml.safe_load((ROOT / "configs" / suite).read_text())
        for m in cfg["methods"]:
            for c in m.get("checkpoints", []):
                assert (ROOT / "configs" / c).resolve() == (RELAY / Path(c).name).resolve(), (suite, c)
                named.add(Path(c).name)
    assert sorted(named) == RELAY_NAMES
