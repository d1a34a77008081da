"""RelayEnv dynamics: eq. (2), the projection onto the MILP's speed set, the acceleration limit, and
every penalty / termination in a hand-made situation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from envs.mission.cost import step_costs
from envs.core.polyhedral import direction_set, polyhedral_norm
from envs.core.command import project_to_speed_set
from envs.relay_env import parallel_env
from envs.scenario.model import default_scenario, scenario_from_dict
from envs.mission.trajectory import integrate_positions
from envs.mission.world import World

DIRS8 = direction_set(8)


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def _edit(base, starts=None, **top):
    """The paper scenario with new UAV starts (copies of UAV 0's spec) and top-level overrides."""
    d = copy.deepcopy(base.to_dict())
    if starts is not None:
        tpl = d["uavs"][0]
        d["uavs"] = [dict(copy.deepcopy(tpl), name=f"uav_{k}", start_m=list(s)) for k, s in enumerate(starts)]
    for key, value in top.items():
        if isinstance(value, dict):
            d[key] = {**d[key], **value}
        else:
            d[key] = value
    return scenario_from_dict(d)


def _fast_env(sc, **kw):
    return parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False, **kw)


def _feasible_velocities(rng, n_steps, v_min, v_max, alpha, dirs, z_scale=1.0):
    u = rng.normal(size=(n_steps, v_min.size, 3)) * [1.0, 1.0, z_scale]
    target = rng.uniform(v_min / alpha * (1 + 1e-9), v_max * (1 - 1e-9), size=(n_steps, v_min.size))
    return u * (target / polyhedral_norm(u, dirs))[..., None]


# --------------------------------------------------------------------------- projection


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    v=st.lists(st.floats(-1e6, 1e6, allow_nan=False, allow_subnormal=True), min_size=3, max_size=3),
    scale=st.sampled_from([1.0, 1e-300, 1e-12, 1e-3, 1e3]),
    v_min=st.floats(0.1, 20.0),
    span=st.floats(0.0, 40.0),
    alpha=st.floats(1.0001, 2.0),
    d=st.sampled_from([4, 6, 8, 10]),
)
def test_projection_lands_in_the_speed_set(v, scale, v_min, span, alpha, d):
    dirs = direction_set(d)
    vv = np.array([v]) * scale
    vmin, vmax = np.array([v_min]), np.array([v_min + span])
    out, changed = project_to_speed_set(vv, vmin, vmax, alpha, dirs)
    nrm = polyhedral_norm(out, dirs)
    assert np.all(np.isfinite(out))
    assert nrm[0] <= vmax[0] * (1 + 1e-12)
    assert alpha * nrm[0] >= vmin[0] * (1 - 1e-12)
    n_in = polyhedral_norm(vv, dirs)[0]
    inside = n_in <= vmax[0] and alpha * n_in >= vmin[0]
    assert bool(changed[0]) == (not inside)
    if inside:
        np.testing.assert_array_equal(out, vv)
    elif np.any(vv):
        # scaled along its own ray: parallel, same direction
        a, b = vv[0] / np.max(np.abs(vv[0])), out[0] / np.max(np.abs(out[0]))
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)


def test_projection_zero_command_direction():
    vmin, vmax, alpha = np.array([6.0, 6.0]), np.array([33.0, 25.0]), 1.05
    out, changed = project_to_speed_set(np.zeros((2, 3)), vmin, vmax, alpha, DIRS8)
    assert changed.all()
    np.testing.assert_allclose(out, [[6.0 / 1.05, 0, 0], [6.0 / 1.05, 0, 0]])  # east
    prev = np.array([[0.0, 10.0, 0.0], [3.0, -4.0, 1.0]])
    out, _ = project_to_speed_set(np.zeros((2, 3)), vmin, vmax, alpha, DIRS8, fallback=prev)
    np.testing.assert_allclose(alpha * polyhedral_norm(out, DIRS8), vmin)
    np.testing.assert_allclose(out / np.linalg.norm(out, axis=1, keepdims=True),
                               prev / np.linalg.norm(prev, axis=1, keepdims=True), rtol=1e-12)


def test_projection_tolerance_keeps_near_boundary_plans():
    vmax = np.array([33.0])
    v = np.array([[33.0 * (1 + 1e-8), 0.0, 0.0]])
    out, ch = project_to_speed_set(v, np.array([6.0]), vmax, 1.05, DIRS8)
    assert ch[0] and out[0, 0] == 33.0
    out, ch = project_to_speed_set(v, np.array([6.0]), vmax, 1.05, DIRS8, rel_tol=1e-6)
    assert not ch[0] and out[0, 0] == v[0, 0]


# --------------------------------------------------------------------------- eq. (2) and replay


@pytest.mark.parametrize("mode", ["itm", "proxy"])
def test_replay_of_feasible_velocities_reproduces_eq2(paper, mode):
    rng = np.random.default_rng(4)
    vmin, vmax = paper.uav_array("v_min_mps"), paper.uav_array("v_max_mps")
    alpha = paper.milp.alpha_vel
    vel = _feasible_velocities(rng, 20, vmin, vmax, alpha, DIRS8, z_scale=0.05)  # roughly level
    assert np.all(polyhedral_norm(vel, DIRS8) <= vmax) and np.all(alpha * polyhedral_norm(vel, DIRS8) >= vmin)
    e = parallel_env(link_mode=mode)
    e.reset(seed=0)
    for i in range(20):
        _, _, _, _, infos = e.step(e.actions_for_velocities(vel[i]))
        assert not infos["uav_0"]["projected"].any()
        np.testing.assert_allclose(infos["uav_0"]["velocities_mps"], vel[i], rtol=1e-15, atol=0)
    tr = e.trajectory()
    expected = paper.starts_m[None] + paper.time.dt_s * np.concatenate((np.zeros((1, 2, 3)), np.cumsum(vel, axis=0)))
    np.testing.assert_allclose(tr.positions_m, expected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(tr.positions_m, integrate_positions(paper.starts_m, tr.velocities_mps, 3.0), rtol=0, atol=0)
    assert tr.dynamics_residual_m() < 1e-9


def test_infeasible_commands_are_projected(paper):
    e = _fast_env(paper)
    e.reset(seed=0)
    rng = np.random.default_rng(0)
    vmin, vmax = paper.uav_array("v_min_mps"), paper.uav_array("v_max_mps")
    for _ in range(30):
        a = {ag: rng.uniform(-1, 1, 3) * rng.choice([1e-3, 1.0]) for ag in e.agents}
        _, _, _, _, infos = e.step(a)
        v = infos["uav_0"]["velocities_mps"]
        nrm = polyhedral_norm(v, DIRS8)
        assert np.all(nrm <= vmax * (1 + 1e-12)) and np.all(1.05 * nrm >= vmin * (1 - 1e-12))


def test_zero_action_flies_east_at_minimum_speed_then_keeps_heading(paper):
    e = _fast_env(paper)
    e.reset(seed=0)
    _, _, _, _, i1 = e.step({"uav_0": np.zeros(3), "uav_1": np.zeros(3)})
    np.testing.assert_allclose(i1["uav_0"]["velocities_mps"], [[6 / 1.05, 0, 0]] * 2)
    assert i1["uav_0"]["costs"]["acceleration"] == 0.0  # the first step has no acceleration cost
    e.step({"uav_0": np.array([0.0, 0.5, 0.0]), "uav_1": np.array([0.0, -0.5, 0.0])})
    _, _, _, _, i3 = e.step({"uav_0": np.zeros(3), "uav_1": np.zeros(3)})
    v = i3["uav_0"]["velocities_mps"]
    np.testing.assert_allclose(v[0] / np.linalg.norm(v[0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(v[1] / np.linalg.norm(v[1]), [0, -1, 0], atol=1e-12)


def test_acceleration_limit(paper):
    e = _fast_env(paper, max_accel_mps2=1.0)
    e.reset(seed=0)
    rng = np.random.default_rng(2)
    prev = None
    for i in range(15):
        _, _, _, _, infos = e.step({ag: rng.uniform(-1, 1, 3) for ag in e.agents})
        v, proj = infos["uav_0"]["velocities_mps"], infos["uav_0"]["projected"]
        if prev is not None:
            dv = np.abs(v - prev).max(axis=1)
            assert np.all(dv[~proj] <= 3.0 + 1e-12)  # 1 m/s^2 x 3 s, unless the speed set overrode it
        prev = v
    with pytest.raises(ValueError, match="max_accel"):
        _fast_env(paper, max_accel_mps2=-1.0)


def test_per_step_costs_are_envs_cost_step_costs(paper):
    e = _fast_env(paper)
    e.reset(seed=0)
    rng = np.random.default_rng(9)
    terms = {k: [] for k in ("drag", "acceleration", "gravity", "chain")}
    chain = []
    while e.agents:
        _, rew, _, _, infos = e.step({ag: rng.uniform(-1, 1, 3) * [1, 1, 0.2] for ag in e.agents})
        for k in terms:
            terms[k].append(infos["uav_0"]["costs"][k])
        chain.append(infos["uav_0"]["chain_up"])
        assert rew["uav_0"] == -(infos["uav_0"]["costs"]["total"] + infos["uav_0"]["penalty_total"])
    tr = e.trajectory()
    ref = step_costs(
        tr.positions_m, tr.velocities_mps, np.array(chain),
        v_min_mps=paper.uav_array("v_min_mps"), v_cruise_mps=paper.uav_array("v_cruise_mps"),
        t_p=paper.uav_array("t_p"), r_acc=np.array([u.r_acc for u in paper.uavs]), g_p=paper.uav_array("g_p"),
        gamma_chain=paper.milp.gamma_chain, vel_directions=DIRS8, gravity_sign="climb",
    )
    for k in terms:
        np.testing.assert_allclose(terms[k], ref[k], rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- penalties


def _step_same(e, action, times=1):
    out = None
    for _ in range(times):
        out = e.step({ag: np.asarray(action[k] if isinstance(action, list) else action, dtype=np.float64)
                      for k, ag in enumerate(e.agents)})
    return out


def _only(info, kind):
    """Violation counts other than ``kind`` are zero."""
    return all(not info["violations"][k].any() for k in info["violations"] if k != kind)


def test_area_penalty(paper):
    # uav_0 at x = 6901 flies east at 33 m/s: x = 7000 (on the boundary: inside), then 7099 (outside).
    sc = _edit(paper, starts=[(6901.0, 6000.0, 250.0), (5000.0, 6500.0, 250.0)])
    e = _fast_env(sc)
    e.reset(seed=0)
    east_and_north = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    _, rew, term, _, info = _step_same(e, east_and_north)
    i = info["uav_0"]
    assert i["positions_m"][0, 0] == 7000.0 and not any(v.any() for v in i["violations"].values())
    assert i["penalty_total"] == 0.0
    _, rew, term, _, info = _step_same(e, east_and_north)
    i = info["uav_0"]
    assert i["violations"]["area"].tolist() == [True, False] and _only(i, "area")
    assert i["penalties"]["area"] == 100.0 and i["penalty_total"] == 100.0
    assert rew["uav_0"] == pytest.approx(-(i["costs"]["total"] + 100.0), rel=1e-15)
    assert not any(term.values())  # area does not end the episode by default
    e2 = _fast_env(sc, terminate_on=("area",))
    e2.reset(seed=0)
    _step_same(e2, east_and_north)
    _, _, term, _, info = _step_same(e2, east_and_north)
    assert all(term.values()) and info["uav_0"]["terminated_by"] == ("area",) and e2.agents == []


def test_no_fly_penalty_face_is_outside(paper):
    # box x, y in [3500, 5000]: uav_0 from x = 3401 east: x = 3500 (on the face: outside), then 3599 (inside).
    # Altitude: 150 m above the highest ground on the way (inside the box's 0-500 m and the area).
    xs = np.linspace(3401.0, 3599.0, 50)
    z = float(np.max(World(paper).terrain.height(xs, np.full(50, 4000.0)))) + 150.0
    assert z < 500.0
    z1 = float(World(paper).terrain.height(3000.0, 6100.0)) + 150.0
    sc = _edit(paper, starts=[(3401.0, 4000.0, z), (3000.0, 6000.0, z1)])
    e = _fast_env(sc)
    e.reset(seed=0)
    act = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]]
    _, _, _, _, info = _step_same(e, act)
    assert info["uav_0"]["positions_m"][0, 0] == 3500.0 and not info["uav_0"]["violations"]["no_fly"].any()
    _, rew, _, _, info = _step_same(e, act)
    i = info["uav_0"]
    assert i["violations"]["no_fly"].tolist() == [True, False] and _only(i, "no_fly")
    assert i["penalty_total"] == 100.0


def test_collision_penalty_is_per_uav_and_strict(paper):
    # uav_1 150 m east of uav_0: |dx| = 150 is not a collision; then they converge.
    sc = _edit(paper, starts=[(6000.0, 6000.0, 300.0), (6150.0, 6000.0, 300.0)])
    e = _fast_env(sc)
    e.reset(seed=0)
    _, _, _, _, info = _step_same(e, [[0.0, 1.0, 0.0], [0.0, 1.0, 0.0]])
    p = info["uav_0"]["positions_m"]
    assert abs(p[1, 0] - p[0, 0]) == 150.0 and p[0, 1] == p[1, 1]
    assert not info["uav_0"]["violations"]["collision"].any()
    _, rew, _, _, info = _step_same(e, [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]])
    i = info["uav_0"]
    assert i["violations"]["collision"].tolist() == [True, True] and _only(i, "collision")
    assert i["penalties"]["collision"] == 200.0 and i["penalty_total"] == 200.0


def test_ground_crash_and_termination(paper):
    # over the sea (ground 0 m): descend at 33 m/s from 250 m: 151 (clear), 52 (< d_TIN), -47 (crash).
    sc = _edit(paper, starts=[(6000.0, 6000.0, 250.0), (5000.0, 6500.0, 300.0)])
    ground = float(World(sc).terrain.height(6000.0, 6000.0))
    e = _fast_env(sc)
    e.reset(seed=0)
    act = [[0.0, 0.0, -1.0], [0.1, 0.0, 0.0]]
    _, _, term, _, info = _step_same(e, act)
    i = info["uav_0"]
    assert i["clearance_m"][0] == pytest.approx(151.0 - ground) and not any(v.any() for v in i["violations"].values())
    _, rew, term, _, info = _step_same(e, act)
    i = info["uav_0"]
    assert i["clearance_m"][0] == pytest.approx(52.0 - ground)
    assert i["violations"]["ground"].tolist() == [True, False] and _only(i, "ground")
    assert i["penalty_total"] == 100.0 and not any(term.values())
    _, rew, term, trunc, info = _step_same(e, act)
    i = info["uav_0"]
    assert i["violations"]["crash"].tolist() == [True, False] and i["violations"]["ground"][0]
    assert i["violations"]["area"][0]  # z < z_min = 0 as well
    # ground + area (a crash has no weight of its own) + the chain cost of the 47 steps not flown
    assert i["penalties"]["early_end"] == 60.0 * (50 - 3)
    assert i["penalty_total"] == 200.0 + 60.0 * (50 - 3)
    assert all(term.values()) and not any(trunc.values()) and i["terminated_by"] == ("crash",)
    assert e.agents == []
    # terminate_on overrides: end at the ground violation, or never
    e2 = _fast_env(sc, terminate_on=("ground",))
    e2.reset(seed=0)
    _step_same(e2, act)
    _, _, term, _, info = _step_same(e2, act)
    assert all(term.values()) and info["uav_0"]["terminated_by"] == ("ground",)
    assert info["uav_0"]["penalties"]["early_end"] == 60.0 * (50 - 2)
    e3 = _fast_env(sc, terminate_on=())
    e3.reset(seed=0)
    _, _, term, _, info = _step_same(e3, act, times=3)
    assert info["uav_0"]["violations"]["crash"][0] and not any(term.values()) and e3.agents


def test_no_penalties_on_a_clean_loiter(paper):
    e = _fast_env(paper)
    e.reset(seed=0)
    total = 0.0
    while e.agents:
        _, rew, _, _, info = _step_same(e, [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
        total += info["uav_0"]["penalty_total"]
        assert not any(v.any() for v in info["uav_0"]["violations"].values())
    assert total == 0.0
