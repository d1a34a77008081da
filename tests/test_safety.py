"""envs.safety: the shield keeps safe actions bit for bit, replaces the unsafe ones by actions whose
next position keeps every rule, and a shielded random policy flies whole episodes without a
violation where the unshielded one breaks rules."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.heuristics import RandomPolicy, run_episode
from envs.core.command import velocities_from_actions
from envs.relay_env import parallel_env
from envs.safety import SafetyShield, ShieldedPolicy, ShieldSettings
from envs.scenario.sampler import SamplerConfig, ScenarioSampler


@pytest.fixture(scope="module")
def env():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False)  # the paper scenario
    e.reset(seed=0)
    return e


def _applied(env, actions, v_prev, first=True):
    w = env.world.arrays
    return velocities_from_actions(actions[None], w.v_min, w.v_max, w.alpha_vel, w.vel_dirs,
                                   v_prev_mps=None if first else v_prev)[0][0]


def _state(env, xy, agl_m):
    """Positions at ``xy (n, 2)`` m, ``agl_m`` above the real terrain."""
    xy = np.asarray(xy, dtype=np.float64)
    h = env.world.terrain.height(xy[:, 0], xy[:, 1])
    return np.column_stack([xy, h + agl_m])


def test_safe_action_comes_back_unchanged(env):
    sh = SafetyShield.for_env(env)
    p = _state(env, [[1500.0, 1500.0], [1500.0, 3000.0]], 250.0)
    p[:, 2] = np.minimum(p[:, 2], 400.0)
    assert np.all(p[:, 2] - env.world.terrain.height(p[:, 0], p[:, 1]) > 150.0)  # the state is clear of the ground
    a = np.array([[0.3, 0.2, 0.0], [-0.25, 0.4, 0.0]])
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert not res.changed.any() and res.safe.all()
    assert np.array_equal(res.actions, a)


def test_a_dive_into_the_ground_is_replaced(env):
    s = ShieldSettings()
    sh = SafetyShield.for_env(env, s)
    w = env.world.arrays
    p = _state(env, [[1500.0, 1500.0], [1500.0, 3000.0]], w.d_tin + s.ground_margin_m + 5.0)
    a = np.array([[0.0, 0.0, -1.0], [0.3, 0.0, 0.0]])
    v_raw = _applied(env, a, None)
    assert (p[0, 2] + w.dt_s * v_raw[0, 2]) - env.world.terrain.height(p[0, 0] + w.dt_s * v_raw[0, 0], p[0, 1]) < w.d_tin
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert res.changed[0] and res.safe[0]
    v = _applied(env, res.actions, None)
    p1 = p + w.dt_s * v
    clear = p1[:, 2] - env.world.terrain.height(p1[:, 0], p1[:, 1])
    assert clear[0] >= w.d_tin + s.ground_margin_m
    assert np.array_equal(res.actions[1], a[1])  # the other UAV is left alone


def test_no_fly_box_and_area_ceiling(env):
    w = env.world.arrays
    box = w.no_fly[0]  # (3500, 5000) x (3500, 5000), 0-500 m on the paper scenario
    sh = SafetyShield.for_env(env)
    p = np.array([[box[0] - 40.0, 0.5 * (box[2] + box[3]), 0.0], [1500.0, 1500.0, w.area_hi[2] - 5.0]])
    p[0, 2] = min(env.world.terrain.height(p[:1, 0], p[:1, 1])[0] + 250.0, w.area_hi[2] - 60.0)
    a = np.array([[1.0, 0.0, 0.0], [0.0, 0.2, 1.0]])  # east into the box; a climb through the ceiling
    p_raw = p + w.dt_s * _applied(env, a, None)
    assert box[0] < p_raw[0, 0] < box[1] and p_raw[1, 2] > w.area_hi[2]
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert res.changed.all() and res.safe.all()
    p1 = p + w.dt_s * _applied(env, res.actions, None)
    m = sh.settings.margin_m
    assert p1[0, 0] <= box[0] - m or not (box[2] - m < p1[0, 1] < box[3] + m)
    assert p1[1, 2] <= w.area_hi[2] - m


def test_two_uavs_on_a_collision_course_stay_apart(env):
    w = env.world.arrays
    sh = SafetyShield.for_env(env)
    p = _state(env, [[2000.0, 2000.0], [2300.0, 2000.0]], 250.0)
    p[:, 2] = 400.0
    a = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]])
    p_raw = p + w.dt_s * _applied(env, a, None)
    assert np.all(np.abs(p_raw[0] - p_raw[1]) < w.collision_box)  # unshielded: inside each other's box
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert res.changed.any() and res.safe.all()
    p1 = p + w.dt_s * _applied(env, res.actions, None)
    assert not np.all(np.abs(p1[0] - p1[1]) < w.collision_box + sh.settings.margin_m)


def test_a_uav_decided_against_a_replaced_proposal_chooses_again(env):
    """UAV 0 is decided first, against UAV 1's proposal; that proposal leaves the area and is
    replaced by one that stays put in x, inside UAV 0's box. The repair has UAV 0 choose again
    against what UAV 1 is sent (held-out k4_lothian-001017: 39 steps in collision without it)."""
    w = env.world.arrays
    sh = SafetyShield.for_env(env)
    col = w.collision_box + sh.settings.margin_m
    a = np.array([[-0.8, 0.0, 0.0], [-1.0, 0.0, 0.0]])  # both west; UAV 1 is at the area's west edge
    step = w.dt_s * _applied(env, a, None)
    xb = w.area_lo[0] + sh.settings.margin_m + 1.0
    p = np.array([[xb + col[0] - step[0, 0] - 5.0, 2000.0, 450.0], [xb, 2000.0, 450.0]])
    assert np.all(p[:, 2] - env.world.terrain.height(p[:, 0], p[:, 1]) > w.d_tin + 100.0)  # clear of the ground
    p_raw = p + step
    assert p_raw[1, 0] < w.area_lo[0] and abs(p_raw[0, 0] - p_raw[1, 0]) >= col[0]  # apart from the proposal
    assert abs(p_raw[0, 0] - p[1, 0]) < col[0]  # but inside the box of UAV 1 where it stands
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert res.safe.all() and res.changed.all()
    p1 = p + w.dt_s * _applied(env, res.actions, None)
    assert not np.all(np.abs(p1[0] - p1[1]) < col)
    assert p1[1, 0] >= w.area_lo[0] + sh.settings.margin_m


def test_a_uav_blocked_only_by_a_replaced_proposal_is_safe_after_all(env):
    """UAV 0 finds nothing clear of UAV 1's proposal (10 m away, closing in) and flies away east at
    full speed; UAV 1 is then sent west. Against where UAV 1 goes, UAV 0's flight is safe: the repair
    lets it choose again, so it is not reported unsafe."""
    w = env.world.arrays
    sh = SafetyShield.for_env(env)
    p = np.array([[2000.0, 2000.0, 400.0], [2010.0, 2000.0, 400.0]])
    a = np.array([[0.1, 0.0, 0.0], [-0.1, 0.0, 0.0]])
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert res.changed.all() and res.safe.all()
    p1 = p + w.dt_s * _applied(env, res.actions, None)
    assert not np.all(np.abs(p1[0] - p1[1]) < w.collision_box + sh.settings.margin_m)


def test_uavs_inside_each_others_box_with_nothing_safe_move_apart():
    """Already inside each other's boxes, with an acceleration limit too tight to leave them in one
    step: nothing is safe, and the least unsafe candidate is the one that gets furthest out of the
    box (depth, m), not the proposal (closing in further)."""
    e = parallel_env(link_mode="proxy", itm_diagnostics=False, max_accel_mps2=2.0)  # 6 m/s a step
    e.reset(seed=0)
    w = e.world.arrays
    sh = SafetyShield.for_env(e)
    p = np.array([[2000.0, 2000.0, 400.0], [2020.0, 2000.0, 400.0]])
    a = np.array([[0.3, 0.0, 0.0], [-0.4, 0.0, 0.0]])  # closing in
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=False)
    assert not res.safe.any() and res.changed.all()
    v = velocities_from_actions(res.actions[None], w.v_min, w.v_max, w.alpha_vel, w.vel_dirs,
                                v_prev_mps=np.zeros((2, 3)), accel_lim_mps=e.speed_change_limit_mps)[0][0]
    p1 = p + w.dt_s * v
    assert np.max(np.abs(p1[1] - p1[0])) > 20.0 + w.dt_s * 6.0  # apart, along some axis


def test_the_acceleration_limit_is_the_envs():
    e = parallel_env(link_mode="proxy", itm_diagnostics=False, max_accel_mps2=2.0)
    e.reset(seed=0)
    sh = SafetyShield.for_env(e)
    np.testing.assert_allclose(e.speed_change_limit_mps, 2.0 * e.world.arrays.dt_s)
    p = np.asarray(e.world.scenario.starts_m, dtype=np.float64)
    v_prev = np.array([[10.0, 0.0, 0.0], [0.0, 10.0, 0.0]])
    a = np.array([[-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
    v, _, _, _ = sh._judge(a, np.arange(2), p, v_prev, first_step=False)
    w = e.world.arrays
    want = velocities_from_actions(a[None], w.v_min, w.v_max, w.alpha_vel, w.vel_dirs, v_prev_mps=v_prev,
                                   accel_lim_mps=e.speed_change_limit_mps)[0][0]
    np.testing.assert_allclose(v, want)


@pytest.mark.parametrize("n_uavs,seed", [(2, 1), (3, 5), (4, 2)])
def test_shielded_random_actions_keep_every_rule(n_uavs, seed):
    sc = ScenarioSampler(SamplerConfig(n_uavs=n_uavs)).sample(seed)
    raw = run_episode(parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False), RandomPolicy(0), seed=0)
    assert sum(raw.score.violation_counts.values()) > 0  # the test can fail: random actions break rules here
    pol = ShieldedPolicy(RandomPolicy(0))
    res = run_episode(parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False), pol, seed=0)
    assert res.score.violation_counts == {k: 0 for k in res.score.violation_counts}
    assert res.score.n_steps == sc.n_steps  # no crash ended it early
    assert pol.n_changed > 0 and pol.n_unsafe == 0


def test_settings_are_checked():
    with pytest.raises(ValueError, match="margin_m"):
        ShieldSettings(margin_m=-1.0)
    with pytest.raises(ValueError, match="n_headings"):
        ShieldSettings(n_headings=2)
    with pytest.raises(ValueError, match="climb_fractions"):
        ShieldSettings(climb_fractions=(2.0,))
    with pytest.raises(RuntimeError, match="reset"):
        ShieldedPolicy(RandomPolicy(0)).act({}, {})


def test_bad_shapes_are_named(env):
    sh = SafetyShield.for_env(env)
    p = np.asarray(env.world.scenario.starts_m, dtype=np.float64)
    with pytest.raises(ValueError, match=r"actions must be \(2, 3\).*got shape \(3, 3\)"):
        sh.filter(p, np.zeros((2, 3)), np.zeros((3, 3)), first_step=True)
    with pytest.raises(ValueError, match="positions_m"):
        sh.filter(p[:1], np.zeros((2, 3)), np.zeros((2, 3)), first_step=True)


class _Predicting:
    """A shielded policy that records the shield's predicted next positions of the actions it sends."""

    def __init__(self, inner):
        self.inner, self.predicted = inner, []

    def reset(self, env):
        self.inner.reset(env)

    def act(self, observations, infos):
        a = self.inner.act(observations, infos)
        info = infos["uav_0"]
        acts = np.stack([a[f"uav_{k}"] for k in range(len(a))])
        _, p1, _, _ = self.inner.shield._judge(acts, np.arange(len(a)), info["positions_m"], info["velocities_mps"],
                                               int(info["step"]) == 0)
        self.predicted.append(p1)
        return a


@pytest.mark.parametrize("n_uavs,seed,accel", [(4, 2, 1.0), (3, 5, 2.0), (2, 1, None)])
def test_the_shield_flies_what_the_env_flies_with_and_without_an_acceleration_limit(n_uavs, seed, accel):
    """Its model is the environment's (positions predicted exactly), and under an acceleration limit
    its look-ahead covers the braking: on this case a 2-step look-ahead let random actions dive at
    step 0 (no limit there) into 33 area and 11 ground violations and a crash."""
    sc = ScenarioSampler(SamplerConfig(n_uavs=n_uavs)).sample(seed)
    kw = {} if accel is None else {"max_accel_mps2": accel}
    pol = ShieldedPolicy(RandomPolicy(0))
    probe = _Predicting(pol)
    res = run_episode(parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False, **kw), probe, seed=0)
    np.testing.assert_array_equal(np.stack(probe.predicted), res.trajectory.positions_m[1:])
    assert res.score.n_steps == sc.n_steps and sum(res.score.violation_counts.values()) == 0
    assert pol.n_unsafe == 0


def test_with_no_safe_candidate_the_least_unsafe_is_sent(env):
    """A UAV on the ground cannot climb to d_TIN + margin in one step: nothing is safe, and the
    shield sends the candidate nearest to safety (a climb), not the proposal (a dive)."""
    w = env.world.arrays
    sh = SafetyShield.for_env(env)
    p = _state(env, [[1500.0, 1500.0], [1500.0, 3000.0]], 250.0)
    p[0, 2] = env.world.terrain.height(p[:1, 0], p[:1, 1])[0] + 1.0
    a = np.array([[0.0, 0.0, -1.0], [0.3, 0.0, 0.0]])
    res = sh.filter(p, np.zeros((2, 3)), a, first_step=True)
    assert not res.safe[0] and res.changed[0] and res.safe[1]
    v = _applied(env, res.actions, None)
    p1 = p + w.dt_s * v
    climb = p1[0, 2] - env.world.terrain.height(p1[:1, 0], p1[:1, 1])[0]
    best = -np.inf  # the highest clearance any candidate reaches
    for cand in np.concatenate([a[:1], sh._grid]):
        q = p[0] + w.dt_s * _applied(env, np.stack([cand, a[1]]), None)[0]
        best = max(best, q[2] - env.world.terrain.height(q[:1], q[1:2])[0])
    assert climb == pytest.approx(best, abs=1e-6) and climb > 50.0
