"""baselines.heuristics on the paper scenario: hover stays put, the straight-line relay closes the chain."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import yaml

from baselines.heuristics import HoverPolicy, StraightLineRelayPolicy, min_loiter_speed, run_episode
from envs.relay_env import parallel_env
from envs.scenario.model import default_scenario, default_scenario_path, scenario_from_dict
from envs.mission.world import World

SAFETY = ("no_fly", "ground", "crash", "area")


@pytest.fixture(scope="module")
def itm_env():
    return parallel_env(link_mode="itm")


@pytest.fixture(scope="module")
def hover_run(itm_env):
    pol = HoverPolicy()
    return pol, run_episode(itm_env, pol, seed=0, keep_infos=True)


@pytest.fixture(scope="module")
def line_run(itm_env):
    pol = StraightLineRelayPolicy()
    return pol, run_episode(itm_env, pol, seed=0, keep_infos=True)


def test_hover_stays_in_area_and_near_start(hover_run, itm_env):
    pol, res = hover_run
    traj, total, sc = res
    w = World(itm_env.scenario).arrays
    p = traj.positions_m
    assert sc.n_steps == itm_env.n_steps  # a whole episode
    assert np.all((p >= w.area_lo) & (p <= w.area_hi))
    r = np.array([c.radius for c in pol.circles])
    dist = np.linalg.norm(p - p[0], axis=-1).max(axis=0)
    assert np.all(dist <= 2 * r + 1e-6), dist
    assert np.all(dist < 200.0)
    # on average it stays in place: the mean position is the circle's centre, r from the start
    centre_err = np.linalg.norm(p[1:, :, :2].mean(axis=0) - np.array([c.centre for c in pol.circles]), axis=-1)
    assert np.all(centre_err < 0.5 * r)
    # slow flight inside the speed set: the env never had to project a command
    assert res.n_projected == 0
    speeds = np.linalg.norm(traj.velocities_mps, axis=-1)
    assert np.all(speeds <= 1.2 * min_loiter_speed(w))
    for k in SAFETY + ("collision",):
        assert sc.violation_counts[k] == 0, (k, sc.violation_counts)


def test_straight_line_reaches_relay_points(line_run, itm_env):
    pol, res = line_run
    traj, _, sc = res
    p = traj.positions_m
    n = itm_env.scenario.n_uavs
    st = World(itm_env.scenario).arrays.stations
    # the points: equally spaced on the base-target line (none pushed on the paper scenario)
    frac = np.arange(1, n + 1) / (n + 1)
    np.testing.assert_allclose(pol.relay_points_m[:, :2], st[0, :2] + frac[:, None] * (st[1, :2] - st[0, :2]))
    assert not pol.pushed.any() and not pol.altitude_capped
    assert np.all(pol.loitering), "every UAV reached its point within the horizon"
    # loitering on its circle around the point, at the relay altitude
    d = np.linalg.norm(p[-1, :, :2] - pol.relay_points_m[:, :2], axis=-1)
    r = np.array([leg.circle.radius for leg in pol.legs])
    np.testing.assert_allclose(d, r, atol=2.0)
    np.testing.assert_allclose(p[-1, :, 2], pol.z_relay_m, atol=1e-6)
    # the relay altitude clears the terrain under the line by d_TIN and is below the ceiling
    w = World(itm_env.scenario).arrays
    s = np.linspace(0, 1, 400)
    line = st[0, :2] + s[:, None] * (st[1, :2] - st[0, :2])
    assert pol.z_relay_m >= float(np.max(w.terrain.height(line[:, 0], line[:, 1]))) + w.d_tin
    assert pol.z_relay_m <= w.area_hi[2]


def test_straight_line_closes_the_chain(line_run):
    """Proxy: up at every step (the points are 2.1 km apart, R = 4.5 km). ITM, measured on the
    paper scenario when this was written: up from step 6 to the end (45 of 50 steps), once the UAVs
    have climbed to the transit altitude clear of the hills; asserted loosely here."""
    _, res = line_run
    sc = res.score
    assert sc.steps_chain_up_proxy >= 40
    assert sc.steps_chain_up_itm >= 1
    assert sc.chain_up_itm[-1], "chain up under ITM once both UAVs loiter at their points"


@pytest.mark.parametrize("name", ["hover", "line"])
def test_no_safety_violation_on_paper_scenario(name, hover_run, line_run):
    _, res = hover_run if name == "hover" else line_run
    sc = res.score
    for k in SAFETY + ("collision",):
        assert sc.violation_counts[k] == 0, (k, sc.violation_counts)
    assert sc.terminated_at is None and sc.complete
    assert sc.min_clearance_m >= World(default_scenario()).arrays.d_tin


def test_run_episode_total_reward_matches_score(hover_run, line_run):
    for _, res in (hover_run, line_run):
        traj, total, sc = res
        assert total == pytest.approx(sc.episode_return("itm"), rel=1e-9, abs=1e-6)
        assert len(res.infos) == sc.n_steps + 1


def test_policy_call_on_env_equals_act_on_infos():
    env = parallel_env(link_mode="proxy", itm_diagnostics=False)
    obs, infos = env.reset(seed=0)
    a, b = StraightLineRelayPolicy(), StraightLineRelayPolicy()
    a.reset(env)
    b.reset(env)
    for _ in range(5):
        x, y = a.act(obs, infos), b(env)
        for k in x:
            np.testing.assert_array_equal(x[k], y[k])
            assert x[k].shape == (3,) and np.all(np.abs(x[k]) <= 1.0)
        obs, _, _, _, infos = env.step(x)


def test_relay_point_in_no_fly_box_is_pushed_out():
    d = yaml.safe_load(default_scenario_path().read_text())
    d = copy.deepcopy(d)
    # a box over the first relay point (4667, 2667), as tall as the area
    d["no_fly"].append({"x_min": 4300.0, "x_max": 5000.0, "y_min": 2300.0, "y_max": 3000.0, "z_min": 0.0, "z_max": 500.0})
    d["name"] = "paper_box_on_relay"
    sc = scenario_from_dict(d, source_dir=default_scenario_path().parent)
    env = parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False)
    pol = StraightLineRelayPolicy()
    traj, _, score = run_episode(env, pol, seed=0)
    assert pol.pushed[0] and not pol.pushed[1]
    box = np.array([4300.0, 5000.0, 2300.0, 3000.0])
    x, y = pol.relay_points_m[0, :2]
    assert not (box[0] < x < box[1] and box[2] < y < box[3])
    for k in ("no_fly", "ground", "crash", "collision"):
        assert score.violation_counts[k] == 0, (k, score.violation_counts)


def test_random_starts_still_safe():
    env = parallel_env(link_mode="proxy", itm_diagnostics=False, randomize_starts=300.0)
    for seed in range(3):
        for pol in (HoverPolicy(), StraightLineRelayPolicy()):
            _, _, sc = run_episode(env, pol, seed=seed)
            for k in ("no_fly", "ground", "crash", "area"):
                assert sc.violation_counts[k] == 0, (type(pol).__name__, seed, k, sc.violation_counts)


def test_act_before_reset_raises():
    with pytest.raises(RuntimeError):
        HoverPolicy().act({}, {"uav_0": {"positions_m": np.zeros((2, 3))}})


def test_safe_on_sampled_scenarios():
    """Varied scenarios (envs.scenario.sampler): other terrain, 1-6 UAVs, 0-3 no-fly boxes."""
    from envs.scenario.sampler import ScenarioSampler

    sampler = ScenarioSampler()
    for seed in range(8):
        sc = sampler.sample(seed)
        env = parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False)
        for pol in (HoverPolicy(), StraightLineRelayPolicy()):
            _, _, score = run_episode(env, pol, seed=0)
            for k in ("no_fly", "ground", "crash", "area", "collision"):
                assert score.violation_counts[k] == 0, (seed, type(pol).__name__, k, score.violation_counts)


def test_heuristic_margins_are_named_and_checked():
    from baselines.heuristics import HoverPolicy, StraightLineRelayPolicy

    p = StraightLineRelayPolicy()
    assert (p.edge_margin_m, p.yield_ground_margin_m, p.separation_margin_m) == (1.0, 5.0, 15.0)
    assert HoverPolicy(edge_margin_m=3.0).edge_margin_m == 3.0
    with pytest.raises(ValueError, match="yield_ground_margin_m"):
        StraightLineRelayPolicy(yield_ground_margin_m=-1.0)
    with pytest.raises(ValueError, match="edge_margin_m"):
        HoverPolicy(edge_margin_m=float("nan"))
