"""RelayEnv follows PettingZoo's conventions: the official API, seed, render and state tests, plus
our determinism, spaces, reset-option and bad-action checks."""

from __future__ import annotations

import copy
import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test
from pettingzoo.test.state_test import state_test

from envs.relay_env import RelayEnv, env, observation_size, parallel_env
from envs.scenario.model import default_scenario, scenario_from_dict
from envs.mission.world import World


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def _scenario_with_uavs(base, starts):
    """The paper scenario with UAVs at ``starts`` (copies of the paper's first UAV otherwise)."""
    d = copy.deepcopy(base.to_dict())
    tpl = d["uavs"][0]
    d["uavs"] = [dict(copy.deepcopy(tpl), name=f"uav_{k}", start_m=list(s)) for k, s in enumerate(starts)]
    return scenario_from_dict(d)


def _random_actions(e, rng):
    return {a: rng.uniform(-1.0, 1.0, 3).astype(np.float32) for a in e.agents}


# --------------------------------------------------------------------------- PettingZoo's tests


def test_parallel_api_itm():
    parallel_api_test(parallel_env(), num_cycles=60)


def test_parallel_api_proxy():
    parallel_api_test(parallel_env(link_mode="proxy", itm_diagnostics=False), num_cycles=60)


def test_aec_api():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # pettingzoo's api_test warns about style choices, not errors
        api_test(env(), num_cycles=60)


def test_seed_tests():
    seed_test(env, num_cycles=60)
    parallel_seed_test(parallel_env, num_cycles=60)


def test_render_rgb_array():
    # render_test also constructs the human mode; headless it warns and returns None, as required.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        render_test(lambda render_mode=None: env(render_mode=render_mode, link_mode="proxy", itm_diagnostics=False))


def test_render_frame_shape_and_changes():
    e = parallel_env(render_mode="rgb_array", link_mode="proxy", itm_diagnostics=False)
    e.reset(seed=0)
    f0 = e.render()
    rng = np.random.default_rng(0)
    for _ in range(5):
        e.step(_random_actions(e, rng))
    f1 = e.render()
    assert f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3 and f0.shape == f1.shape
    assert np.any(f0 != f1)
    e.close()


def test_render_without_mode_warns_and_returns_none():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    e.reset(seed=0)
    with pytest.warns(UserWarning):
        assert e.render() is None


def test_state_test():
    state_test(env(), parallel_env(), num_cycles=20)


# --------------------------------------------------------------------------- spaces and metadata


def test_spaces_declared_once_and_bounded():
    e = parallel_env(obs_version=1)  # the version-1 layout (version 2: tests/test_obs_v2.py)
    assert e.possible_agents == ["uav_0", "uav_1"]
    assert e.metadata["name"] == "skyrelay_relay_v0"
    assert e.metadata["is_parallelizable"] is True
    assert set(e.metadata["render_modes"]) == {"rgb_array", "human"}
    assert e.metadata["render_fps"] > 0
    for a in e.possible_agents:
        assert e.observation_space(a) is e.observation_space(a)
        assert e.action_space(a) is e.action_space(a)
        o, s = e.observation_space(a), e.action_space(a)
        assert o.dtype == np.float32 and np.all(np.isfinite(o.low)) and np.all(np.isfinite(o.high))
        assert s.shape == (3,) and s.dtype == np.float32 and np.all(s.low == -1) and np.all(s.high == 1)
        assert o.shape == (observation_size(2, 3, obs_version=1),) == (26,)
    assert e.observation_space("uav_0") is not e.observation_space("uav_1")
    assert np.all(np.isfinite(e.state_space.low)) and np.all(np.isfinite(e.state_space.high))
    layout = e.observation_layout
    assert sum(sl.stop - sl.start for sl in layout.values()) == 26
    assert layout["margins"].stop - layout["margins"].start == 4


def test_observation_fields_decode(paper):
    e = parallel_env(obs_version=1)  # version 2 decodes in tests/test_obs_v2.py
    obs, infos = e.reset(seed=0)
    lay = e.observation_layout
    lo, hi = paper.area.lower, paper.area.upper
    ext = hi - lo
    rng = np.random.default_rng(1)
    for _ in range(4):
        obs, _, _, _, infos = e.step(_random_actions(e, rng))
    p = infos["uav_0"]["positions_m"]
    v = infos["uav_0"]["velocities_mps"]
    st = World(paper).stations_m
    vmax = paper.uav_array("v_max_mps")
    for k, a in enumerate(e.possible_agents):
        o = obs[a]
        assert e.observation_space(a).contains(o)
        np.testing.assert_allclose(o[lay["position"]], 2 * (p[k] - lo) / ext - 1, atol=1e-6)
        np.testing.assert_allclose(o[lay["velocity"]], v[k] / vmax[k], atol=1e-6)
        prev = st[0] if k == 0 else p[k - 1]
        nxt = st[1] if k == 1 else p[k + 1]
        np.testing.assert_allclose(o[lay["to_prev"]], (prev - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["to_next"]], (nxt - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["to_others"]], (p[1 - k] - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["height_agl"]], infos[a]["clearance_m"][k] / ext[2], atol=1e-6)
        m = np.clip(infos[a]["margin_db"][2 * k : 2 * k + 4], -40, 40) / 40
        np.testing.assert_allclose(o[lay["margins"]], m, atol=1e-6)
        assert o[lay["chain_up"]][0] == float(infos[a]["chain_up_itm"])
        np.testing.assert_allclose(o[lay["time_left"]], (50 - 4) / 50, atol=1e-7)
        assert o[lay["chain_index"]][0] == k
        t_look = np.array([3.0, 9.0, 27.0])
        ahead = p[k, :2] + t_look[:, None] * v[k, :2]
        g = World(paper).terrain.height(ahead[:, 0], ahead[:, 1])
        np.testing.assert_allclose(o[lay["lookahead"]], np.clip((g - p[k, 2]) / ext[2], -2, 2), atol=1e-6)


def _relay_actions(i):
    """Both UAVs towards their points on the base-target line, climbing for the first 8 steps: on
    the paper scenario the ITM chain comes up at step 22 (the proxy chain is up throughout)."""
    c = 0.3 if i < 8 else 0.0
    return {"uav_0": np.array([-0.086, -0.18, c]), "uav_1": np.array([-0.194, -0.048, c])}


def test_chain_up_observation_follows_the_itm_chain():
    """The ``chain_up`` observation is the chain judged in ``link_mode`` (ITM here), on a flight
    where that flag takes both values and differs from the proxy's."""
    e = parallel_env()
    steps = [e.reset(seed=0)]  # (obs, infos) at reset and after every step
    i = 0
    while e.agents:
        obs, _, _, _, infos = e.step(_relay_actions(i))
        steps.append((obs, infos))
        i += 1
    chain = e.observation_layout["chain_up"]
    for obs, infos in steps:
        for a in e.possible_agents:
            assert obs[a][chain][0] == float(infos[a]["chain_up_itm"]) == float(infos[a]["chain_up"])
    itm = np.array([infos["uav_0"]["chain_up_itm"] for _, infos in steps])
    proxy = np.array([infos["uav_0"]["chain_up_proxy"] for _, infos in steps])
    assert itm.any() and not itm.all()  # both values of the flag occur
    assert np.any(itm != proxy)  # and it is not the proxy's


def test_proxy_mode_margins_are_distance_ratios_in_db():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    obs, infos = e.reset(seed=0)
    info = infos["uav_0"]
    assert "loss_db" not in info and "chain_up_itm" not in info
    expected = 20 * np.log10(info["r_con_m"] / info["proxy_norm_m"])
    np.testing.assert_allclose(info["proxy_margin_db"], expected)
    np.testing.assert_allclose(obs["uav_0"][e.observation_layout["margins"]], np.clip(expected[:4], -40, 40) / 40, atol=1e-6)
    # at the paper's starts the proxy chain is up and the ITM chain is not: the flag is the proxy's
    assert info["chain_up"] and info["chain_up_proxy"]
    assert not parallel_env().reset(seed=0)[1]["uav_0"]["chain_up_itm"]
    for a in e.possible_agents:
        assert obs[a][e.observation_layout["chain_up"]][0] == 1.0


# --------------------------------------------------------------------------- episodes, dones, infos


def test_truncation_at_horizon_and_agents_removed():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    e.reset(seed=0)
    level = {a: np.array([0.0, 0.0, 0.0]) for a in e.agents}  # minimum-speed loiter eastwards
    for i in range(50):
        assert e.agents == ["uav_0", "uav_1"]
        obs, rew, term, trunc, info = e.step(level)
        assert set(obs) == set(rew) == set(term) == set(trunc) == set(info) == {"uav_0", "uav_1"}
        assert not any(term.values())
        assert all(trunc.values()) == (i == 49)
        assert rew["uav_0"] == rew["uav_1"] and isinstance(rew["uav_0"], float)
        assert info["uav_0"]["step"] == i + 1
    assert e.agents == []
    assert e.state().shape == e.state_space.shape
    with pytest.raises(RuntimeError, match="reset"):
        e.step(level)
    e.reset()
    assert e.agents == ["uav_0", "uav_1"]


def test_infos_are_separate_dicts_with_fresh_arrays():
    e = parallel_env()
    _, infos0 = e.reset(seed=0)
    rng = np.random.default_rng(0)
    _, _, _, _, infos1 = e.step(_random_actions(e, rng))
    a, b = infos1["uav_0"], infos1["uav_1"]
    assert a is not b and a["agent"] == "uav_0" and b["agent_index"] == 1
    p_before = a["positions_m"].copy()
    e.step(_random_actions(e, rng))
    np.testing.assert_array_equal(a["positions_m"], p_before)  # not a view of the env's buffers
    a["extra"] = 1  # e.g. SB3's terminal_observation: must not leak into the other agent's info
    assert "extra" not in b
    expected = {
        "step", "positions_m", "velocities_mps", "commanded_mps", "projected", "clipped", "clipped_steps",
        "chain_up", "chain_up_itm", "chain_up_proxy", "hop_up_itm", "hop_up_proxy", "loss_db", "l_max_db", "margin_db",
        "itm_warnings",
        "proxy_norm_m", "r_con_m", "proxy_margin_db", "costs", "violations", "clearance_m", "penalties",
        "penalty_total", "reward", "terminated_by", "agent", "agent_index",
    }
    assert set(infos0["uav_0"]) == expected == set(b)
    assert infos1["uav_0"]["loss_db"].shape == (6,) and infos1["uav_0"]["itm_warnings"].dtype == np.int64
    assert set(a["costs"]) == {"drag", "acceleration", "gravity", "chain", "total"}
    assert set(a["violations"]) == {"area", "no_fly", "collision", "ground", "crash"}
    assert infos0["uav_0"]["costs"]["total"] == 0.0 and infos0["uav_0"]["step"] == 0


def test_determinism_1000_steps_and_seeds():
    def run(seed, radius):
        e = parallel_env(randomize_starts=radius)
        rng = np.random.default_rng(123)
        out = []
        obs, infos = e.reset(seed=seed)
        out.append((obs, infos))
        for _ in range(1000):
            if not e.agents:
                obs, infos = e.reset()
                out.append((obs, infos))
            out.append(e.step(_random_actions(e, rng)))
        return out

    r1, r2 = run(7, 0.0), run(7, 0.0)
    assert len(r1) == len(r2)
    for x, y in zip(r1, r2):
        assert data_equivalence(x, y, exact=True)
    # randomized starts: the same seed gives the same episode, different seeds differ
    a, b, c = run(7, 300.0)[:3], run(7, 300.0)[:3], run(8, 300.0)[:3]
    assert all(data_equivalence(x, y, exact=True) for x, y in zip(a, b))
    assert not np.array_equal(a[0][1]["uav_0"]["positions_m"], c[0][1]["uav_0"]["positions_m"])


def test_randomized_starts_are_valid_and_within_radius(paper):
    e = parallel_env(link_mode="proxy", itm_diagnostics=False, randomize_starts=400.0)
    starts = []
    for seed in range(10):
        _, infos = e.reset(seed=seed)
        p = infos["uav_0"]["positions_m"]
        dist = np.linalg.norm(p - paper.starts_m, axis=1)
        assert np.all(dist <= 400.0 + 1e-9)
        assert np.all(dist > 0.0)  # every UAV really moved off its nominal start
        assert not any(infos["uav_0"]["violations"][k].any() for k in ("area", "no_fly", "collision", "ground"))
        starts.append(p)
    assert len({a.tobytes() for a in starts}) == len(starts)  # each seed its own starts
    _, infos = e.reset(seed=0, options={"randomize_starts": 0.0})
    np.testing.assert_array_equal(infos["uav_0"]["positions_m"], paper.starts_m)


# --------------------------------------------------------------------------- reset options


def test_reset_scenario_swap(paper):
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    e.reset(seed=0, options={"randomize_starts": 0.0})
    moved = _scenario_with_uavs(paper, [(5000.0, 6000.0, 300.0), (5500.0, 6500.0, 300.0)])
    _, infos = e.reset(seed=0, options={"scenario": moved})
    np.testing.assert_array_equal(infos["uav_0"]["positions_m"], moved.starts_m)
    assert e.scenario is moved
    _, infos = e.reset(seed=0)  # the swapped scenario stays
    np.testing.assert_array_equal(infos["uav_0"]["positions_m"], moved.starts_m)
    three = _scenario_with_uavs(paper, [(6000.0, 5500.0, 250.0), (6000.0, 5000.0, 250.0), (6000.0, 4500.0, 250.0)])
    with pytest.raises(ValueError, match="same number|2 UAV"):
        e.reset(options={"scenario": three})


def test_reset_sampler_uses_the_seed(paper):
    class Sampler:
        def __init__(self):
            self.seeds = []

        def sample(self, seed):
            self.seeds.append(seed)
            dx = float(seed % 5) * 100.0
            return _scenario_with_uavs(paper, [(5000.0 + dx, 6000.0, 300.0), (5500.0 + dx, 6500.0, 300.0)])

    s = Sampler()
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    _, i1 = e.reset(seed=3, options={"sampler": s})
    assert s.seeds == [3]
    assert i1["uav_0"]["positions_m"][0, 0] == 5300.0
    e2 = parallel_env(link_mode="proxy", itm_diagnostics=False, sampler=s)
    _, i2 = e2.reset(seed=3)
    assert data_equivalence(i1, i2, exact=True)
    e2.reset()  # no seed: drawn from the env's own stream
    assert len(s.seeds) == 3


# --------------------------------------------------------------------------- bad actions


def test_nan_inf_actions_raise_and_do_not_corrupt_state():
    e = parallel_env()
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    e.step(_random_actions(e, rng))
    before = (e.state().copy(), e.trajectory().positions_m.copy(), e.step_index)
    for bad in (np.nan, np.inf, -np.inf):
        a = _random_actions(e, rng)
        a["uav_1"] = np.array([0.1, bad, 0.0], dtype=np.float32)
        with pytest.raises(ValueError, match="uav_1"):
            e.step(a)
        after = (e.state(), e.trajectory().positions_m, e.step_index)
        np.testing.assert_array_equal(before[0], after[0])
        np.testing.assert_array_equal(before[1], after[1])
        assert before[2] == after[2]
    # the episode continues normally, identically to one without the bad calls
    a = {"uav_0": np.array([0.3, 0.2, 0.0]), "uav_1": np.array([-0.2, 0.5, 0.1])}
    o1 = e.step(a)
    ref = parallel_env()
    ref.reset(seed=0)
    ref.step(_random_actions(ref, np.random.default_rng(0)))
    assert data_equivalence(o1, ref.step(a), exact=True)


def test_link_error_mid_step_leaves_the_episode_unchanged(paper):
    real = World(paper).link_model

    class Flaky:
        l_max_db = real.l_max_db

        def __init__(self):
            self.fail = False

        def evaluate(self, nodes):
            if self.fail:
                raise RuntimeError("ITM cannot evaluate hop 3")
            return real.evaluate(nodes)

    flaky = Flaky()
    e = parallel_env(link_model_factory=lambda sc: flaky)
    e.reset(seed=0)
    a = {"uav_0": np.array([0.3, 0.2, 0.0]), "uav_1": np.array([-0.2, 0.5, 0.1])}
    e.step(a)
    before = (e.state().copy(), e.trajectory().positions_m.copy(), e.step_index)
    flaky.fail = True
    with pytest.raises(RuntimeError, match="hop 3"):
        e.step(a)
    np.testing.assert_array_equal(before[0], e.state())
    np.testing.assert_array_equal(before[1], e.trajectory().positions_m)
    assert e.step_index == before[2]
    flaky.fail = False
    ref = parallel_env()
    ref.reset(seed=0)
    ref.step(a)
    assert data_equivalence(e.step(a), ref.step(a), exact=True)


def test_malformed_actions_raise_value_error():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)
    e.reset(seed=0)
    with pytest.raises(ValueError, match="uav_1"):
        e.step({"uav_0": np.zeros(3)})
    with pytest.raises(ValueError, match="uav_0"):
        e.step({"uav_0": np.zeros(2), "uav_1": np.zeros(3)})
    with pytest.raises(ValueError, match="bogus"):
        e.step({"uav_0": np.zeros(3), "uav_1": np.zeros(3), "bogus": np.zeros(3)})
    assert e.step_index == 0
    # out-of-range finite values are clipped: 5 acts as 1
    o_big = e.step({"uav_0": np.array([5.0, 0.0, 0.0]), "uav_1": np.array([-7.0, 0.0, 0.0])})
    e2 = parallel_env(link_mode="proxy", itm_diagnostics=False)
    e2.reset(seed=0)
    o_one = e2.step({"uav_0": np.array([1.0, 0.0, 0.0]), "uav_1": np.array([-1.0, 0.0, 0.0])})
    assert data_equivalence(o_big[0], o_one[0], exact=True)


def test_bad_constructor_arguments(paper):
    with pytest.raises(ValueError, match="link_mode"):
        RelayEnv(paper, link_mode="splat")
    with pytest.raises(ValueError, match="render_mode"):
        RelayEnv(paper, render_mode="ansi")
    with pytest.raises(ValueError, match="terminate_on"):
        RelayEnv(paper, terminate_on=("explosion",))
    with pytest.raises(ValueError, match="r_con_m"):
        RelayEnv(paper, r_con_m=np.ones((6, 3)))


# --------------------------------------------------------------------------- other UAV counts


@pytest.mark.parametrize("n", [1, 6])
def test_other_uav_counts(paper, n):
    starts = [(6000.0, 5500.0, 250.0)] if n == 1 else [(4000.0 + 500.0 * k, 6500.0, 300.0) for k in range(n)]
    sc = _scenario_with_uavs(paper, starts)
    e = parallel_env(scenario=sc)
    assert e.possible_agents == [f"uav_{k}" for k in range(n)]
    assert e.observation_space("uav_0").shape == (observation_size(n, 3),)
    parallel_api_test(e, num_cycles=20)
    obs, infos = e.reset(seed=0)
    assert infos["uav_0"]["loss_db"].shape == (2 * (n + 1),)
    assert all(e.observation_space(a).contains(o) for a, o in obs.items())
    assert e.state_space.contains(e.state())
    json.dumps(e.trajectory().positions_m.tolist())
