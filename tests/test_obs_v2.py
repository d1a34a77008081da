"""Observation version 2: one fixed size for every fleet, fields that decode to what
docs/environment.md and envs.observation say, version 1 kept; the single-agent wrapper and the SB3
vec env take both."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pettingzoo.test import parallel_api_test

from envs.mission.world import World
from envs.relay_env import (
    MAX_FLEET,
    NEIGHBOURS,
    RelayEnv,
    env_v1,
    env_v2,
    observation_size,
    parallel_env,
    parallel_env_v1,
    parallel_env_v2,
)
from envs.scenario.model import default_scenario, scenario_from_dict
from envs.wrappers import CentralisedRelayEnv

FAST = {"link_mode": "proxy", "itm_diagnostics": False}


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def _fleet(base, n):
    """The paper scenario with ``n`` copies of its first UAV, started in a row 400 m apart."""
    d = copy.deepcopy(base.to_dict())
    tpl = d["uavs"][0]
    starts = [(3500.0 + 400.0 * k, 6000.0 + 150.0 * (k % 2), 320.0) for k in range(n)]
    d["uavs"] = [dict(copy.deepcopy(tpl), name=f"uav_{k}", start_m=list(s)) for k, s in enumerate(starts)]
    return scenario_from_dict(d)


def _walk(e, seed, steps):
    rng = np.random.default_rng(seed)
    obs, infos = e.reset(seed=seed)
    out = [(obs, infos)]
    for _ in range(steps):
        if not e.agents:
            break
        obs, _, _, _, infos = e.step({a: rng.uniform(-1, 1, 3) for a in e.agents})
        out.append((obs, infos))
    return out


@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 6])
def test_v2_has_one_size_for_every_fleet_and_stays_in_its_space(paper, n):
    e = parallel_env(scenario=_fleet(paper, n), **FAST)
    assert e.obs_version == 2
    d = observation_size(n, 3)
    assert d == observation_size(1, 3) == 48 + 3 == 51
    lay = e.observation_layout
    assert sum(s.stop - s.start for s in lay.values()) == d and max(s.stop for s in lay.values()) == d
    for a in e.possible_agents:
        assert e.observation_space(a).shape == (d,)
    for obs, _ in _walk(e, seed=n, steps=12):
        for a, o in obs.items():
            assert o.shape == (d,) and o.dtype == np.float32 and e.observation_space(a).contains(o)
            mask = o[lay["near_mask"]]
            assert mask.sum() == min(NEIGHBOURS, n - 1)
            assert np.all(mask[: int(mask.sum())] == 1)  # filled slots first
            empty = ~mask.astype(bool)
            assert np.all(o[lay["near_pos"]].reshape(NEIGHBOURS, 3)[empty] == 0)
            assert np.all(o[lay["near_vel"]].reshape(NEIGHBOURS, 3)[empty] == 0)
            assert o[lay["fleet_size"]][0] == np.float32(n / MAX_FLEET)


def test_v2_fields_decode(paper):
    sc = _fleet(paper, 5)
    e = parallel_env(scenario=sc, **FAST)
    lay = e.observation_layout
    (obs, infos) = _walk(e, seed=3, steps=5)[-1]
    w = World(sc)
    lo, hi = sc.area.lower, sc.area.upper
    ext = np.asarray(hi) - np.asarray(lo)
    st = w.stations_m
    p = infos["uav_0"]["positions_m"]
    v = infos["uav_0"]["velocities_mps"]
    vmax = sc.uav_array("v_max_mps")
    n = 5
    for k, a in enumerate(e.possible_agents):
        o = obs[a].astype(np.float64)
        np.testing.assert_allclose(o[lay["position"]], np.clip(2 * (p[k] - lo) / ext - 1, -2, 2), atol=1e-6)
        np.testing.assert_allclose(o[lay["velocity"]], v[k] / vmax[k], atol=1e-6)
        prev = st[0] if k == 0 else p[k - 1]
        nxt = st[1] if k == n - 1 else p[k + 1]
        np.testing.assert_allclose(o[lay["to_prev"]], (prev - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["to_next"]], (nxt - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["to_base"]], (st[0] - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["to_target"]], (st[1] - p[k]) / ext, atol=1e-6)
        others = [j for j in range(n) if j != k]
        near = sorted(others, key=lambda j: (float(np.linalg.norm(p[j] - p[k])), j))[:NEIGHBOURS]
        np.testing.assert_allclose(o[lay["near_pos"]].reshape(-1, 3), (p[near] - p[k]) / ext, atol=1e-6)
        np.testing.assert_allclose(o[lay["near_vel"]].reshape(-1, 3), np.clip((v[near] - v[k]) / vmax[k], -2, 2),
                                   atol=1e-6)
        np.testing.assert_allclose(o[lay["height_agl"]], infos[a]["clearance_m"][k] / ext[2], atol=1e-6)
        m = np.clip(infos[a]["proxy_margin_db"][2 * k : 2 * k + 4], -40, 40) / 40
        np.testing.assert_allclose(o[lay["margins"]], m, atol=1e-6)
        assert o[lay["chain_up"]][0] == float(infos[a]["chain_up"])
        assert o[lay["chain_index"]][0] == pytest.approx(k / (n - 1))
        np.testing.assert_allclose(o[lay["time_left"]], (e.n_steps - 5) / e.n_steps, atol=1e-7)


def test_v1_is_kept_and_versioned_constructors(paper):
    v1, v1b = parallel_env_v1(**FAST), parallel_env(obs_version=1, **FAST)
    assert v1.obs_version == 1 and v1.observation_space("uav_0").shape == (26,) == (observation_size(2, 3, 1),)
    assert "to_others" in v1.observation_layout and "near_pos" not in v1.observation_layout
    for (oa, _), (ob, _) in zip(_walk(v1, 0, 6), _walk(v1b, 0, 6)):
        for a in oa:
            np.testing.assert_array_equal(oa[a], ob[a])
    v2 = parallel_env_v2(**FAST)
    assert v2.obs_version == 2 and v2.observation_space("uav_0").shape == (51,)
    assert "near_pos" in v2.observation_layout and "to_others" not in v2.observation_layout
    # the fields both versions share carry the same values
    (o1, _), (o2, _) = _walk(v1, 0, 4)[-1], _walk(v2, 0, 4)[-1]
    for f in ("position", "velocity", "to_prev", "to_next", "height_agl", "lookahead", "margins", "chain_up",
              "time_left", "chain_index"):
        np.testing.assert_array_equal(o1["uav_1"][v1.observation_layout[f]], o2["uav_1"][v2.observation_layout[f]])
    assert env_v1(**FAST).unwrapped.obs_version == 1 and env_v2(**FAST).unwrapped.obs_version == 2
    with pytest.raises(ValueError, match="obs_version"):
        parallel_env_v1(obs_version=2)
    for bad in (0, 3, True, "2"):
        with pytest.raises(ValueError, match="obs_version"):
            RelayEnv(paper, obs_version=bad)
    with pytest.raises(ValueError, match="obs_version"):
        observation_size(2, 3, obs_version=5)


def test_v2_passes_the_pettingzoo_api_test(paper):
    parallel_api_test(parallel_env(scenario=_fleet(paper, 3), **FAST), num_cycles=20)


@pytest.mark.parametrize("version", [1, 2])
def test_wrapper_and_vec_env_take_both_versions(version):
    pytest.importorskip("torch")
    from agents.learn.vec_env import sb3_vec_env

    c = CentralisedRelayEnv(obs_version=version, **FAST)
    o, _ = c.reset(seed=0)
    d = observation_size(2, 3, version)
    assert o.shape == (2 * d,) and c.observation_space.contains(o)
    o, *_ = c.step(np.zeros(6))
    assert c.observation_space.contains(o)
    for backend in ("native", "supersuit"):
        vec = sb3_vec_env(n_envs=2, seed=0, backend=backend, obs_version=version, **FAST)
        obs = vec.reset()
        assert obs.shape == (4, d) and vec.observation_space.shape == (d,)
        obs, *_ = vec.step(np.zeros((4, 3), dtype=np.float32))
        assert all(vec.observation_space.contains(row) for row in obs)
        vec.close()


def test_every_layout_field_is_documented():
    from pathlib import Path

    from envs.observation import ObservationLayout

    doc = (Path(__file__).resolve().parents[1] / "docs" / "environment.md").read_text(encoding="utf-8")
    for version in (1, 2):
        layout = ObservationLayout.build(version, 3, 3)
        assert layout.size == observation_size(3, 3, version)
        for name in layout.slices:
            assert f"| `{name}` |" in doc, (version, name)
    with pytest.raises(ValueError, match="obs_version must be 1 or 2"):
        ObservationLayout.build(3, 2, 3)
