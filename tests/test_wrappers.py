"""envs.wrappers (the centralised gymnasium view) and agents.learn.vec_env (the shared-parameter SB3 vec envs)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from envs.relay_env import parallel_env
from envs.wrappers import GYM_ID, CentralisedRelayEnv

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from agents.learn.vec_env import sb3_vec_env  # noqa: E402 - after the torch check

BACKENDS = ("native", "supersuit")
FAST = dict(link_mode="proxy", itm_diagnostics=False)
# The only warning we accept from check_env: RelayEnv's "human" mode on a machine without display.
HEADLESS = "needs a display"


def _checked(env: gymnasium.Env) -> list[str]:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    return [str(w.message) for w in caught]


# ------------------------------------------------------------------ centralised view


@pytest.mark.parametrize("observation", ["concat", "state"])
def test_check_env_passes_without_warnings(observation):
    env = gymnasium.make(GYM_ID, observation=observation, **FAST)
    msgs = _checked(env.unwrapped)
    assert [m for m in msgs if HEADLESS not in m] == []
    n = env.unwrapped.n_uavs
    assert env.action_space.shape == (3 * n,)
    env.close()


def test_check_env_itm_mode_direct_instance():
    msgs = _checked(CentralisedRelayEnv(link_mode="itm"))
    # without a registered spec gymnasium can only warn that it cannot try other render modes
    assert [m for m in msgs if "spec" not in m] == []


def test_centralised_obs_is_concat_of_agents_and_reward_is_team_reward_once():
    par = parallel_env(**FAST)
    cen = CentralisedRelayEnv(**FAST)
    obs_d, _ = par.reset(seed=3)
    obs, info = cen.reset(seed=3)
    np.testing.assert_array_equal(obs, np.concatenate([obs_d[a] for a in par.possible_agents]))
    assert "agent" not in info and "positions_m" in info
    rng = np.random.default_rng(0)
    total_c, total_p = 0.0, 0.0
    done = False
    while not done:
        a = rng.uniform(-0.3, 0.3, size=cen.action_space.shape)
        a[2::3] = 0.0  # level flight: a whole episode without a crash
        o, r, term, trunc, info = cen.step(a)
        o_d, r_d, *_ = par.step({ag: a[3 * k : 3 * k + 3] for k, ag in enumerate(par.possible_agents)})
        np.testing.assert_array_equal(o, np.concatenate([o_d[ag] for ag in par.possible_agents]))
        assert r == r_d["uav_0"] == r_d["uav_1"]
        total_c += r
        total_p += r_d["uav_0"]
        done = term or trunc
    assert trunc and cen.unwrapped.par_env.step_index == cen.unwrapped.par_env.n_steps
    assert total_c == pytest.approx(total_p, rel=1e-12)


def test_centralised_state_observation_and_bad_action():
    cen = CentralisedRelayEnv(observation="state", **FAST)
    obs, _ = cen.reset(seed=0)
    np.testing.assert_array_equal(obs, cen.par_env.state())
    with pytest.raises(ValueError, match="3 n_p"):
        cen.step(np.zeros(5, dtype=np.float32))
    with pytest.raises(ValueError):
        CentralisedRelayEnv(observation="pixels")


def test_centralised_seeding_with_random_starts():
    cen = CentralisedRelayEnv(randomize_starts=300.0, **FAST)
    a, _ = cen.reset(seed=11)
    b, _ = cen.reset(seed=11)
    c, _ = cen.reset(seed=12)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


# ------------------------------------------------------------------ SB3 vec env


@pytest.fixture(params=BACKENDS)
def backend(request):
    return request.param


def test_vec_env_shapes_and_auto_reset(backend):
    vec = sb3_vec_env(n_envs=2, seed=0, backend=backend, **FAST)
    par = parallel_env(**FAST)
    n_agents = len(par.possible_agents)
    lay = par.observation_layout
    assert vec.num_envs == 2 * n_agents
    assert vec.observation_space == par.observation_space("uav_0")
    assert vec.action_space == par.action_space("uav_0")
    obs = vec.reset()
    assert obs.shape == (vec.num_envs, *vec.observation_space.shape) and obs.dtype == np.float32
    # chain_index tells the shared policy which UAV a slot is
    np.testing.assert_allclose(obs[:, lay["chain_index"]].ravel(), np.tile(np.linspace(0, 1, n_agents), 2))
    big_n = par.n_steps
    act = np.zeros((vec.num_envs, 3), dtype=np.float32)  # minimum speed, level: no crash in an episode
    for i in range(big_n):
        obs, rew, dones, infos = vec.step(act)
        assert rew.shape == (vec.num_envs,) and dones.shape == (vec.num_envs,)
        # the team reward: the same in every slot of one copy
        np.testing.assert_array_equal(rew.reshape(2, n_agents), np.repeat(rew.reshape(2, n_agents)[:, :1], n_agents, 1))
        if i < big_n - 1:
            assert not dones.any()
    assert dones.all()
    for j, info in enumerate(infos):
        term = info["terminal_observation"]
        assert term.shape == vec.observation_space.shape
        assert term[lay["time_left"]][0] == 0.0
        assert obs[j, lay["time_left"]][0] == 1.0  # already reset
        assert "TimeLimit.truncated" not in info  # the horizon ends the task (module docstring)
    vec.close()


def test_vec_env_seeding(backend):
    kw = dict(FAST, randomize_starts=300.0)
    a = sb3_vec_env(n_envs=2, seed=7, backend=backend, **kw).reset()
    b = sb3_vec_env(n_envs=2, seed=7, backend=backend, **kw).reset()
    c = sb3_vec_env(n_envs=2, seed=8, backend=backend, **kw).reset()
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    # copies get different seeds (seed + e): their starts differ
    assert not np.array_equal(a[:2], a[2:])
    # seed() then reset(), as SB3 does
    v = sb3_vec_env(n_envs=2, backend=backend, **kw)
    seeds = v.seed(7)
    assert len(seeds) == v.num_envs
    np.testing.assert_array_equal(v.reset(), a)


def test_backends_agree():
    kw = dict(FAST, randomize_starts=300.0)
    nat = sb3_vec_env(n_envs=2, seed=5, backend="native", **kw)
    sup = sb3_vec_env(n_envs=2, seed=5, backend="supersuit", **kw)
    np.testing.assert_array_equal(nat.reset(), sup.reset())
    rng = np.random.default_rng(0)
    for _ in range(5):
        act = rng.uniform(-1, 1, (nat.num_envs, 3)).astype(np.float32)
        o1, r1, d1, _ = nat.step(act)
        o2, r2, d2, _ = sup.step(act)
        np.testing.assert_array_equal(o1, o2)
        np.testing.assert_array_equal(r1, r2)
        np.testing.assert_array_equal(d1, d2)


def test_vec_env_attr_methods(backend):
    import agents.learn.vec_env as W
    from stable_baselines3.common.vec_env import VecEnv

    vec = sb3_vec_env(n_envs=2, seed=0, backend=backend, **FAST)
    assert isinstance(vec, VecEnv)
    assert isinstance(vec, W.RelayVecEnv if backend == "native" else W.SeededSB3VecEnv)
    vec.reset()
    assert vec.get_attr("link_mode") == ["proxy"] * vec.num_envs
    assert vec.env_method("observation_space", "uav_0", indices=[0])[0] == vec.observation_space


def test_ppo_seed_constructs_and_learns(backend):
    from stable_baselines3 import PPO

    vec = sb3_vec_env(n_envs=1, backend=backend, monitor=True, **FAST)
    model = PPO("MlpPolicy", vec, seed=0, n_steps=32, batch_size=32, n_epochs=1, device="cpu")
    model.learn(total_timesteps=2 * 32 * vec.num_envs)
    assert model.num_timesteps >= 2 * 32 * vec.num_envs
    actions, _ = model.predict(vec.reset(), deterministic=True)
    assert actions.shape == (vec.num_envs, 3)


def test_ppo_same_seed_same_rollout():
    from stable_baselines3 import PPO

    def first_rollout():
        vec = sb3_vec_env(n_envs=1, randomize_starts=300.0, **FAST)
        model = PPO("MlpPolicy", vec, seed=0, n_steps=16, batch_size=32, n_epochs=1, device="cpu")
        model.learn(total_timesteps=16 * vec.num_envs)
        return model.rollout_buffer.observations.copy(), model.rollout_buffer.actions.copy()

    (o1, a1), (o2, a2) = first_rollout(), first_rollout()
    np.testing.assert_array_equal(o1, o2)
    np.testing.assert_array_equal(a1, a2)


def test_bad_arguments():
    with pytest.raises(ValueError):
        sb3_vec_env(n_envs=0)
    with pytest.raises(ValueError):
        sb3_vec_env(backend="gym")
    with pytest.raises(ValueError):
        sb3_vec_env(backend="supersuit", truncation_bootstrap=True)


def test_truncation_bootstrap_flag():
    vec = sb3_vec_env(n_envs=1, seed=0, truncation_bootstrap=True, **FAST)
    vec.reset()
    act = np.zeros((vec.num_envs, 3), dtype=np.float32)
    for _ in range(parallel_env(**FAST).n_steps):
        _, _, dones, infos = vec.step(act)
    assert dones.all() and all(info["TimeLimit.truncated"] for info in infos)
