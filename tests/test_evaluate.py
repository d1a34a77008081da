"""The one evaluator (envs.mission.evaluate) and the rules it shares with the environment (envs.mission.rules):
rewards of an episode equal -(J + penalties) of its trajectory in both link modes; the compiled
rules equal their reference forms; bad input is rejected clearly."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from envs.core.chain import directed_hops
from envs.mission.cost import step_costs, total_costs
from envs.mission.evaluate import score, score_trajectory
from envs.core.polyhedral import direction_set
from envs.relay_env import parallel_env
from envs.mission.rules import (
    VIOLATIONS,
    area_violation,
    chain_rules,
    collision_violation,
    no_fly_violation,
    proxy_hop_norms,
    proxy_margin_db,
    resolve_r_con,
)
from envs.scenario.model import default_scenario, scenario_from_dict
from envs.mission.trajectory import Trajectory
from envs.mission.world import World


@pytest.fixture(scope="module")
def paper():
    return default_scenario()


def _edit(base, **top):
    d = copy.deepcopy(base.to_dict())
    for key, value in top.items():
        d[key] = {**d[key], **value} if isinstance(value, dict) else value
    return scenario_from_dict(d)


def _episode(e, policy, seed=0):
    """Run one episode; return (sum of uav_0's rewards, per-step rewards, last infos)."""
    e.reset(seed=seed)
    rewards, info = [], None
    i = 0
    while e.agents:
        obs, rew, term, trunc, info = e.step(policy(i, e))
        assert len(set(rew.values())) == 1  # one team reward
        rewards.append(rew["uav_0"])
        i += 1
    return float(np.sum(rewards)), rewards, info


def _random_policy(seed):
    rng = np.random.default_rng(seed)
    return lambda i, e: {a: rng.uniform(-1.0, 1.0, 3) for a in e.agents}


def _straight_policy(i, e):
    """Both UAVs at a constant heading, a complete episode; its longest hop is over 4500 m at every
    step, so the proxy chain (and the ITM chain) is never up at the default radius."""
    return {"uav_0": np.array([-0.55, 0.1, 0.0]), "uav_1": np.array([-0.6, -0.2, 0.0])}


def _diving_policy(i, e):
    return {"uav_0": np.array([0.2, 0.3, -0.4]), "uav_1": np.array([-0.5, -0.3, 0.1])}


def _relay_policy(i, e):
    """Both UAVs at a constant heading towards their points on the base-target line, climbing for
    the first 8 steps: on the paper scenario the ITM chain is down for steps 1..21 and up from step
    22 on (the proxy chain is up throughout at 4500 m); a complete episode without violations."""
    c = 0.3 if i < 8 else 0.0
    return {"uav_0": np.array([-0.086, -0.18, c]), "uav_1": np.array([-0.194, -0.048, c])}


def _wavy_policy(i, e):
    """uav_0 towards the base, uav_1 towards the target, weaving and climbing / sinking (non-zero
    acceleration and gravity; the proxy chain is up throughout at 4500 m)."""
    s = 0.15 * np.sin(0.7 * i)
    return {"uav_0": np.array([0.05 * s, -0.3 + s, 0.2 * s]), "uav_1": np.array([-0.3, 0.05 - s, -0.15 * s])}


def _mission_radii(paper):
    """Time-varying radii ``(n_hops, N)``: 4500 m, a dip to 2500 m at steps 11..15, 4200 m after 30."""
    r = np.full((6, paper.n_steps), 4500.0)
    r[:, 10:15] = 2500.0
    r[:, 30:] = 4200.0
    return r


def _episode_infos(e, policy, seed=0):
    """Run one episode; return (sum of uav_0's rewards, uav_0's infos of every step 1..T)."""
    e.reset(seed=seed)
    rewards, infos = [], []
    i = 0
    while e.agents:
        _, rew, _, _, info = e.step(policy(i, e))
        rewards.append(rew["uav_0"])
        infos.append(info["uav_0"])
        i += 1
    return float(np.sum(rewards)), infos


def _rel(a, b):
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


# --------------------------------------------------------------------------- rewards == evaluator


@pytest.mark.parametrize("mode", ["itm", "proxy"])
@pytest.mark.parametrize("policy", ["random", "straight", "diving", "relay"])
def test_episode_return_equals_score(paper, mode, policy):
    pol = {"random": _random_policy(11), "straight": _straight_policy, "diving": _diving_policy,
           "relay": _relay_policy}[policy]
    e = parallel_env(link_mode=mode)
    total, rewards, info = _episode(e, pol, seed=3)
    tr = e.trajectory()
    s = score(paper, tr.positions_m, tr.velocities_mps)
    assert _rel(total, -(s.J(mode) + s.penalty_total)) < 1e-9
    assert _rel(total, s.episode_return(mode)) < 1e-9
    # and step by step: reward_i = -(J_i + P_i)
    per = s.per_step_itm if mode == "itm" else s.per_step_proxy
    pen = sum(s.penalty_weights[k] * s.violations[k].sum(axis=1) for k in ("area", "no_fly", "collision", "ground"))
    pen[-1] += s.penalties["early_end"]
    if s.terminated_at is not None and s.terminated_at < s.horizon_steps:
        assert s.penalties["early_end"] == pytest.approx(paper.milp.gamma_chain * (s.horizon_steps - s.terminated_at))
    else:
        assert s.penalties["early_end"] == 0.0
    np.testing.assert_allclose(rewards, -(sum(per.values()) + pen), rtol=1e-12, atol=1e-9)
    if policy == "diving":
        assert not s.complete and s.terminated_at == tr.n_steps and s.violation_counts["crash"] >= 1
    if policy == "straight":
        assert s.complete and s.terminated_at is None
    if policy == "relay":  # the chain term differs between steps in both modes' judgement
        assert s.complete and s.chain_up_itm.any() and not s.chain_up_itm.all() and s.chain_up_proxy.all()


@pytest.mark.parametrize("policy", ["random", "relay"])
def test_env_infos_match_score_arrays(paper, policy):
    e = parallel_env(link_mode="itm")
    e.reset(seed=0)
    pol = _random_policy(5) if policy == "random" else _relay_policy
    infos = []
    i = 0
    while e.agents:
        infos.append(e.step(pol(i, e))[4]["uav_1"])
        i += 1
    tr = e.trajectory()
    s = score_trajectory(paper, tr)
    for t, info in enumerate(infos):
        np.testing.assert_array_equal(info["loss_db"], s.loss_db[t])  # single-step and batched ITM agree
        np.testing.assert_array_equal(info["margin_db"], s.margin_db[t])
        np.testing.assert_array_equal(info["proxy_norm_m"], s.proxy_norm_m[t])
        np.testing.assert_array_equal(info["clearance_m"], s.clearance_m[t])
        assert info["chain_up_itm"] == s.chain_up_itm[t] and info["chain_up_proxy"] == s.chain_up_proxy[t]
        for k in VIOLATIONS:
            np.testing.assert_array_equal(info["violations"][k], s.violations[k][t])
    assert s.steps_chain_up_itm == sum(i["chain_up_itm"] for i in infos)
    assert s.steps_chain_up_proxy == sum(i["chain_up_proxy"] for i in infos)
    np.testing.assert_array_equal(s.min_margin_db, np.min([i["margin_db"] for i in infos], axis=0))
    if policy == "relay":  # both values of the ITM chain occur (the random flight's is never up)
        assert 0 < s.steps_chain_up_itm < s.n_steps
    else:  # ground violations and a crash occur
        assert s.violation_counts["ground"] > 0 and s.terminated_at == s.n_steps < s.horizon_steps


@pytest.mark.parametrize("mode", ["itm", "proxy"])
def test_paper_gravity_sign_full_and_terminated(paper, mode):
    sc = _edit(paper, milp={"gravity_sign": "paper"})
    g = sc.uav_array("g_p")
    for pol, complete in ((_wavy_policy, True), (_diving_policy, False)):
        e = parallel_env(scenario=sc, link_mode=mode, itm_diagnostics=False) if mode == "proxy" else parallel_env(scenario=sc)
        total, _, info = _episode(e, pol)
        tr = e.trajectory()
        s = score(sc, tr.positions_m, tr.velocities_mps)
        assert s.gravity_sign == "paper" and s.complete == complete
        assert _rel(total, s.episode_return(mode)) < 1e-9
        z = tr.positions_m[:, :, 2]
        if complete:
            assert np.all(z[-1] != z[-2])  # the last move climbs or sinks, and is free
            assert s.costs(mode).gravity == pytest.approx(float(np.sum(g * (z[0] - z[-2]))), rel=1e-12)
            assert s.costs(mode).gravity != pytest.approx(float(np.sum(g * (z[0] - z[-1]))), rel=1e-6)
            assert info["uav_0"]["costs"]["gravity"] == 0.0  # the move into step N is free
        else:  # terminated before N: every move is charged, the last one too
            assert s.per_step_proxy["gravity"][-1] != 0.0
            assert s.costs(mode).gravity == pytest.approx(float(np.sum(g * (z[0] - z[-1]))), rel=1e-12)


def test_time_varying_proxy_radii(paper):
    """R = 4500 m for mission steps 1..20, then 1000 m: the wavy flight's proxy chain (up
    throughout at a constant 4500 m, longest hop 3000..4500 m) is up for exactly steps 1..20, in the
    environment and in the evaluator alike."""
    nh, big_n = 6, paper.n_steps
    r = np.full((nh, big_n), 4500.0)
    r[:, 20:] = 1000.0
    allowed = np.arange(1, big_n + 1) <= 20  # (N,) mission steps whose radii let the chain hold
    e = parallel_env(link_mode="proxy", itm_diagnostics=False, r_con_m=r)
    total, infos = _episode_infos(e, _wavy_policy)
    tr = e.trajectory()
    assert tr.n_steps == big_n
    s = score(paper, tr.positions_m, tr.velocities_mps, r_con_m=r)
    assert _rel(total, s.episode_return("proxy")) < 1e-9
    # with constant radii the same flight keeps the chain up at every step ...
    s_const = score(paper, tr.positions_m, tr.velocities_mps)
    assert s_const.chain_up_proxy.all()
    # ... so the time-varying radii are what takes it down, from step 21 on, and only there
    np.testing.assert_array_equal(s.chain_up_proxy, allowed)
    np.testing.assert_array_equal([i["chain_up_proxy"] for i in infos], allowed)
    np.testing.assert_array_equal([i["r_con_m"] for i in infos], r.T)
    assert s.costs_proxy.chain == pytest.approx(paper.milp.gamma_chain * (big_n - 20), rel=1e-12)
    assert s.J_proxy - s_const.J_proxy == pytest.approx(paper.milp.gamma_chain * (big_n - 20), rel=1e-12)


def test_proxy_j_is_the_milp_objective(paper):
    """J_proxy computed from scratch with the reference forms (polyhedral norm of eqs. 21-29) and
    time-varying radii, on a flight whose proxy chain is up at some steps and down at others."""
    r = _mission_radii(paper)
    e = parallel_env(link_mode="proxy", itm_diagnostics=False, r_con_m=r)
    total, _, _ = _episode(e, _wavy_policy)
    tr = e.trajectory()
    big_n = tr.n_steps
    assert big_n == paper.n_steps
    st = World(paper).stations_m
    nodes = np.concatenate(
        (np.broadcast_to(st[0], (big_n, 1, 3)), tr.positions_m[1:], np.broadcast_to(st[1], (big_n, 1, 3))), axis=1
    )
    hops = directed_hops(2)
    norms = proxy_hop_norms(nodes, np.array([p for p, _ in hops]), np.array([q for _, q in hops]), direction_set(8))
    chain = np.all(norms <= r.T, axis=1)  # R_pqi of mission step i in column i - 1
    assert chain.any() and not chain.all()  # the chain term (30) is not the same at every step
    ref = total_costs(step_costs(
        tr.positions_m, tr.velocities_mps, chain,
        v_min_mps=paper.uav_array("v_min_mps"), v_cruise_mps=paper.uav_array("v_cruise_mps"),
        t_p=paper.uav_array("t_p"), r_acc=np.array([u.r_acc for u in paper.uavs]), g_p=paper.uav_array("g_p"),
        gamma_chain=60.0, vel_directions=direction_set(8), gravity_sign="climb",
    ))
    assert 0.0 < ref.chain < 60.0 * big_n
    s = score(paper, tr.positions_m, tr.velocities_mps, link_model=_NoITM(paper), r_con_m=r)
    np.testing.assert_array_equal(s.chain_up_proxy, chain)
    assert s.J_proxy == pytest.approx(ref.total, rel=1e-12)
    assert total == pytest.approx(-(ref.total + s.penalty_total), rel=1e-9)


class _NoITM:
    """A stand-in link model (everything up, 0 dB loss): the evaluator takes any object with evaluate()."""

    def __init__(self, sc):
        self.l_max_db = np.full(2 * (sc.n_uavs + 1), 100.0)

    def evaluate(self, nodes):
        t = nodes.shape[0] if nodes.ndim == 3 else 1
        n = self.l_max_db.size
        from types import SimpleNamespace

        z = np.zeros((t, n))
        return SimpleNamespace(loss_db=z, l_max_db=self.l_max_db, margin_db=z + 100.0, hop_up=np.ones((t, n), bool),
                               chain_up=np.ones(t, bool), warnings=np.zeros((t, n), np.int64))


def test_custom_link_model_in_env_and_score(paper):
    e = parallel_env(link_model_factory=_NoITM)
    total, _, info = _episode(e, _straight_policy)
    assert info["uav_0"]["chain_up_itm"] and info["uav_0"]["costs"]["chain"] == 0.0
    tr = e.trajectory()
    s = score(paper, tr.positions_m, tr.velocities_mps, link_model=_NoITM(paper))
    assert s.steps_chain_up_itm == 50 and _rel(total, s.episode_return("itm")) < 1e-9


# --------------------------------------------------------------------------- the rules themselves


def test_compiled_rules_equal_reference_forms(paper):
    arr = World(paper).arrays
    rng = np.random.default_rng(0)
    t, n = 400, 2
    p = rng.uniform([-200, -200, -50], [7200, 7200, 550], size=(t, n, 3))
    # exact boundary cases: area faces, no-fly faces, collision box edges
    p[0] = [[7000.0, 0.0, 500.0], [0.0, 7000.0, 0.0]]
    p[1] = [[3500.0, 4000.0, 250.0], [4000.0, 5000.0, 250.0]]
    p[2] = [[1000.0, 1000.0, 300.0], [1150.0, 1000.0, 300.0]]
    p[3] = [[1000.0, 1000.0, 300.0], [1149.999, 1000.0, 449.999]]
    p[4] = [[3500.0 + 1e-9, 4000.0, 250.0], [4000.0, 4999.999999, 1e-9]]
    ground = World(paper).terrain.height(p[..., 0], p[..., 1])
    r = rng.uniform(0, 6000, size=(t, 6))
    r[5] = 0.0
    r[6:10] = 1e5  # every hop up: the chain is up (random radii almost never allow all six hops)
    r[10] = chain_rules(p[10:11], ground[10:11], arr, r[10:11])["proxy_norm_m"][0]  # exactly on the radius: up
    out = chain_rules(p, ground, arr, r)
    v = out["violations"]
    np.testing.assert_array_equal(v["area"], area_violation(p, arr.area_lo, arr.area_hi))
    np.testing.assert_array_equal(v["no_fly"], no_fly_violation(p, arr.no_fly))
    np.testing.assert_array_equal(v["collision"], collision_violation(p, arr.collision_box))
    np.testing.assert_array_equal(out["clearance_m"], p[..., 2] - ground)
    np.testing.assert_array_equal(v["ground"], p[..., 2] - ground < 100.0)
    np.testing.assert_array_equal(v["crash"], p[..., 2] - ground < 0.0)
    assert v["area"][0].tolist() == [False, False]  # on the box boundary: inside
    assert v["no_fly"][1].tolist() == [False, False]  # on a face: outside
    assert v["collision"][2].tolist() == [False, False] and v["collision"][3].tolist() == [True, True]
    assert v["no_fly"][4].tolist() == [True, True]
    for k in VIOLATIONS:  # the random points exercise both outcomes of every rule
        assert v[k].any() and not v[k].all(), k
    nodes = arr.nodes(p)
    ref = proxy_hop_norms(nodes, arr.hop_p, arr.hop_q, arr.con_dirs)
    np.testing.assert_allclose(out["proxy_norm_m"], ref, rtol=1e-14, atol=1e-9)
    np.testing.assert_array_equal(out["hop_up_proxy"], out["proxy_norm_m"] <= r)
    np.testing.assert_array_equal(out["chain_up_proxy"], np.all(out["proxy_norm_m"] <= r, axis=1))
    assert out["chain_up_proxy"][6:11].all() and not out["chain_up_proxy"][11:].all()
    np.testing.assert_array_equal(out["proxy_margin_db"][10], np.zeros(6))
    np.testing.assert_allclose(out["proxy_margin_db"], proxy_margin_db(out["proxy_norm_m"], r), rtol=1e-12)
    assert np.all(out["proxy_margin_db"][5] == -np.inf)
    # the kernel gives bit-identical results whatever the batch size (the env evaluates one step)
    one = chain_rules(p[7:8], ground[7:8], arr, r[7:8])
    np.testing.assert_array_equal(one["proxy_norm_m"][0], out["proxy_norm_m"][7])


def test_resolve_r_con_shapes():
    assert resolve_r_con(None, 6, 5, 4500.0).shape == (6, 5)
    np.testing.assert_array_equal(resolve_r_con(3000.0, 6, 5, 4500.0), np.full((6, 5), 3000.0))
    np.testing.assert_array_equal(resolve_r_con(np.arange(6.0), 6, 2, 0.0)[:, 1], np.arange(6.0))
    for bad in (np.ones((5, 5)), np.ones((6, 4)), -1.0, np.nan):
        with pytest.raises(ValueError, match="r_con_m"):
            resolve_r_con(bad, 6, 5, 4500.0)


# --------------------------------------------------------------------------- bad input, reports


def test_score_rejects_bad_input(paper):
    p = np.repeat(paper.starts_m[None], 3, axis=0)
    v = np.zeros((2, 2, 3))
    with pytest.raises(ValueError, match="eq. \\(2\\)"):
        score(paper, p + np.arange(3)[:, None, None], v)
    with pytest.raises(ValueError, match="\\(T\\+1, 2, 3\\)"):
        score(paper, p[:, :1], v[:, :1])
    with pytest.raises(ValueError, match="finite"):
        score(paper, np.where(np.arange(3)[:, None, None] == 2, np.nan, p), v)
    long_v = np.zeros((51, 2, 3))
    with pytest.raises(ValueError, match="1..N"):
        score(paper, np.repeat(paper.starts_m[None], 52, axis=0), long_v)
    with pytest.raises(ValueError, match="gravity_sign"):
        score(paper, p, v, gravity_sign="down")
    with pytest.raises(ValueError, match="terminate_on"):
        score(paper, p, v, terminate_on=("meteor",))
    tr = Trajectory(p, v, 2.0)
    with pytest.raises(ValueError, match="dt_s"):
        score_trajectory(paper, tr)


def test_score_report(paper):
    e = parallel_env()
    _episode(e, _relay_policy)
    s = score_trajectory(paper, e.trajectory())
    d = s.to_dict(per_step=True)
    json.dumps(d)
    assert d["n_steps"] == 50 and d["complete"] and set(d["violation_counts"]) == set(VIOLATIONS)
    assert d["J_itm"] == s.costs_itm.total and d["return_proxy"] == s.episode_return("proxy")
    assert d["n_speed_infeasible"] == 0  # an environment episode always flies inside the speed set
    assert len(d["per_step"]["margin_db"]) == 50 and len(d["min_margin_db"]) == 6
    assert s.costs_itm.chain > s.costs_proxy.chain  # the ITM chain is down for 21 steps, the proxy's never
    assert s.costs_itm.drag == s.costs_proxy.drag and s.costs_itm.acceleration == s.costs_proxy.acceleration
    assert s.costs_itm.gravity == s.costs_proxy.gravity
    assert s.J_itm - s.J_proxy == pytest.approx(s.costs_itm.chain - s.costs_proxy.chain, rel=1e-12)
    assert d["steps_chain_up_itm"] == s.steps_chain_up_itm < d["steps_chain_up_proxy"] == 50
    # a velocity outside the speed set is flagged (not penalised)
    v = e.trajectory().velocities_mps.copy()
    v[0, 0] = [40.0, 0.0, 0.0]
    pos = np.concatenate((paper.starts_m[None], paper.starts_m[None] + 3.0 * np.cumsum(v, axis=0)))
    assert score(paper, pos, v).speed_infeasible[0, 0]


# --------------------------------------------------------------------------- receding-horizon windows


def _flown(sc, policy, r_con_m=None):
    """(trajectory, per-step rewards) of one proxy-mode episode."""
    e = parallel_env(scenario=sc, link_mode="proxy", itm_diagnostics=False, r_con_m=r_con_m)
    _, rewards, _ = _episode(e, policy)
    return e.trajectory(), np.asarray(rewards)


@pytest.fixture(scope="module")
def paper_sign(paper):
    return _edit(paper, milp={"gravity_sign": "paper"})


def _scenario(paper, paper_sign, sign):
    return paper if sign == "climb" else paper_sign


@pytest.mark.parametrize("sign", ["climb", "paper"])
@pytest.mark.parametrize("t_win", [12, None])  # a window ending before the mission, one reaching N
def test_window_terms_equal_cost_terms_by_hand(paper, paper_sign, sign, t_win):
    from envs.mission.cost import acceleration_per_step, chain_per_step, drag_per_step, gravity_per_step, speed_approx

    sc = _scenario(paper, paper_sign, sign)
    r = _mission_radii(sc)
    tr, _ = _flown(sc, _wavy_policy, r)
    big_n, i0 = sc.n_steps, 9
    t = big_n - i0 if t_win is None else t_win
    pw, vw, vp = tr.positions_m[i0 : i0 + t + 1], tr.velocities_mps[i0 : i0 + t], tr.velocities_mps[i0 - 1]
    s = score(sc, pw, vw, r_con_m=r, step_offset=i0, v_prev_mps=vp)

    arr = World(sc).arrays
    drag = drag_per_step(speed_approx(vw, arr.v_min, arr.vel_dirs), arr.v_cruise, arr.t_p)
    acc = acceleration_per_step(np.concatenate((vp[None], vw)), arr.r_acc)  # v_prev -> v_0 first
    if sign == "climb" or i0 + t == big_n:
        grav = gravity_per_step(pw, arr.g_p, sign)  # "paper": the mission's move into N is free
    else:
        grav = -gravity_per_step(pw, arr.g_p, "climb")  # "paper" before N: every move charged
    nodes = arr.nodes(pw[1:])
    chain = np.all(proxy_hop_norms(nodes, arr.hop_p, arr.hop_q, arr.con_dirs) <= r[:, i0 : i0 + t].T, axis=1)
    assert chain.any() and not chain.all()  # the radii dip really matters here
    expect = {"drag": drag, "acceleration": acc, "gravity": grav, "chain": chain_per_step(chain, arr.gamma_chain)}
    for k, ref in expect.items():
        np.testing.assert_allclose(s.per_step_proxy[k], ref, rtol=1e-12, atol=1e-12, err_msg=k)
        assert getattr(s.costs_proxy, k) == pytest.approx(float(np.sum(ref)), rel=1e-12, abs=1e-12)
    assert s.per_step_proxy["acceleration"][0] == pytest.approx(float(np.sum(np.abs(vw[0] - vp) * arr.r_acc)), rel=1e-12)
    assert s.per_step_proxy["acceleration"][0] > 0
    z, g = pw[:, :, 2], arr.g_p
    whole = np.sum(g * (z[-1] - z[0])) if sign == "climb" else np.sum(g * (z[0] - (z[-2] if i0 + t == big_n else z[-1])))
    assert s.costs_proxy.gravity == pytest.approx(float(whole), rel=1e-9, abs=1e-12)
    # the reported per-step fields are window-relative, with the mission steps alongside
    assert s.n_steps == t and s.step_offset == i0 and s.horizon_steps == big_n
    np.testing.assert_array_equal(s.mission_steps, np.arange(i0 + 1, i0 + t + 1))
    np.testing.assert_array_equal(s.r_con_m, r[:, i0 : i0 + t].T)
    assert s.reaches_end == (t_win is None) and not s.complete
    assert s.terminated_at is None and s.terminated_at_step is None and s.penalties["early_end"] == 0.0
    d = s.to_dict()
    assert d["step_offset"] == i0 and d["reaches_end"] == s.reaches_end and d["terminated_at_step"] is None
    # without v_prev the step into the window is not charged
    s0 = score(sc, pw, vw, r_con_m=r, step_offset=i0)
    assert s0.per_step_proxy["acceleration"][0] == 0.0
    assert s0.costs_proxy.acceleration == pytest.approx(float(np.sum(acc[1:])), rel=1e-12)


@pytest.mark.parametrize("sign", ["climb", "paper"])
def test_window_charges_what_the_environment_charges_from_that_state(paper, paper_sign, sign):
    sc = _scenario(paper, paper_sign, sign)
    r = _mission_radii(sc)
    tr, rewards = _flown(sc, _wavy_policy, r)
    for i0, t in ((9, 12), (9, sc.n_steps - 9), (1, 1), (sc.n_steps - 1, 1)):
        s = score(sc, tr.positions_m[i0 : i0 + t + 1], tr.velocities_mps[i0 : i0 + t], r_con_m=r, step_offset=i0,
                  v_prev_mps=tr.velocities_mps[i0 - 1])
        pen = sum(s.penalty_weights[k] * s.violations[k].sum(axis=1) for k in ("area", "no_fly", "collision", "ground"))
        step_cost = sum(s.per_step_proxy.values())
        np.testing.assert_allclose(-(step_cost + pen), rewards[i0 : i0 + t], rtol=1e-12, atol=1e-9)


def _cost_vector(c):
    return np.array([c.drag, c.acceleration, c.gravity, c.chain])


def _per_step(s, mode):
    return s.per_step_itm if mode == "itm" else s.per_step_proxy


@pytest.mark.parametrize("sign", ["climb", "paper"])
@pytest.mark.parametrize("policy", ["wavy", "diving"])
def test_prefix_plus_windows_equal_the_whole_trajectory(paper, paper_sign, sign, policy):
    sc = _scenario(paper, paper_sign, sign)
    r = _mission_radii(sc)
    tr, _ = _flown(sc, {"wavy": _wavy_policy, "diving": _diving_policy}[policy], r)
    p, v = tr.positions_m, tr.velocities_mps
    t_all = v.shape[0]
    whole = score(sc, p, v, r_con_m=r)
    for cuts in ((1,), (17,), (t_all - 1,), (6, 13), (5, 11, 20)):
        cuts = tuple(c for c in cuts if 0 < c < t_all)
        if not cuts:
            continue
        bounds = (0, *cuts, t_all)
        parts = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            kw = {} if a == 0 else dict(step_offset=a, v_prev_mps=v[a - 1])
            parts.append(score(sc, p[a : b + 1], v[a:b], r_con_m=r, **kw))
        for mode in ("itm", "proxy"):
            total = sum(_cost_vector(s.costs(mode)) for s in parts)
            np.testing.assert_allclose(total, _cost_vector(whole.costs(mode)), rtol=1e-12, atol=1e-9,
                                       err_msg=f"{mode}, cuts {cuts}")
            for k, ref in _per_step(whole, mode).items():  # and step by step
                got = np.concatenate([_per_step(s, mode)[k] for s in parts])
                np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-12, err_msg=f"{k}, cuts {cuts}")
        assert sum(s.penalty_total for s in parts) == pytest.approx(whole.penalty_total, rel=1e-12)
        assert [s.terminated_at_step for s in parts if s.terminated_at is not None][:1] == (
            [] if whole.terminated_at is None else [whole.terminated_at]
        )
    if policy == "diving":
        assert whole.terminated_at == t_all < sc.n_steps and whole.penalties["early_end"] > 0
        last = parts[-1]
        assert last.terminated_at == t_all - last.step_offset and last.terminated_at_step == t_all
        assert last.penalties["early_end"] == whole.penalties["early_end"]


def test_window_radii_for_the_mission_or_the_window(paper):
    r = _mission_radii(paper)
    tr, _ = _flown(paper, _wavy_policy, r)
    i0, t = 8, 10
    args = (paper, tr.positions_m[i0 : i0 + t + 1], tr.velocities_mps[i0 : i0 + t])
    kw = dict(step_offset=i0, v_prev_mps=tr.velocities_mps[i0 - 1])
    a = score(*args, r_con_m=r, **kw)
    b = score(*args, r_con_m=r[:, i0 : i0 + t], **kw)
    for k in ("r_con_m", "chain_up_proxy", "hop_up_proxy", "proxy_norm_m", "chain_up_itm", "margin_db"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k), err_msg=k)
    assert a.costs_proxy == b.costs_proxy and a.costs_itm == b.costs_itm
    assert not a.chain_up_proxy[2:7].any() and a.chain_up_proxy[:2].all()  # the dip at mission steps 11..15
    # the whole trajectory's rows of the same steps
    whole = score(paper, tr.positions_m, tr.velocities_mps, r_con_m=r)
    np.testing.assert_array_equal(a.chain_up_proxy, whole.chain_up_proxy[i0 : i0 + t])
    np.testing.assert_array_equal(a.r_con_m, whole.r_con_m[i0 : i0 + t])
    # scalar and per-hop radii, and the resolver itself
    np.testing.assert_array_equal(score(*args, r_con_m=3000.0, **kw).r_con_m, np.full((t, 6), 3000.0))
    np.testing.assert_array_equal(score(*args, r_con_m=np.arange(6.0), **kw).r_con_m[3], np.arange(6.0))
    np.testing.assert_array_equal(resolve_r_con(r, 6, 50, 0.0, step_offset=i0, window_steps=t), r[:, i0 : i0 + t])
    np.testing.assert_array_equal(resolve_r_con(r[:, :t], 6, 50, 0.0, step_offset=i0, window_steps=t), r[:, :t])
    assert resolve_r_con(None, 6, 50, 4500.0, step_offset=i0, window_steps=t).shape == (6, t)


def test_window_defaults_are_the_plain_score(paper):
    tr, _ = _flown(paper, _wavy_policy)
    a = score(paper, tr.positions_m, tr.velocities_mps)
    b = score(paper, tr.positions_m, tr.velocities_mps, step_offset=0, v_prev_mps=None)
    assert a.costs_itm == b.costs_itm and a.costs_proxy == b.costs_proxy and a.step_offset == 0
    for k in a.per_step_proxy:
        np.testing.assert_array_equal(a.per_step_proxy[k], b.per_step_proxy[k])
    assert a.per_step_proxy["acceleration"][0] == 0.0 and a.reaches_end and a.complete
    np.testing.assert_array_equal(a.mission_steps, np.arange(1, 51))


def test_window_rejects_bad_input(paper):
    tr, _ = _flown(paper, _wavy_policy)
    p, v = tr.positions_m, tr.velocities_mps
    i0, t = 40, 10
    pw, vw = p[i0 : i0 + t + 1], v[i0 : i0 + t]
    for bad in (-1, 50, 51, 2.0, True, "3", None):
        with pytest.raises(ValueError, match="step_offset"):
            score(paper, pw, vw, step_offset=bad)
    with pytest.raises(ValueError, match="step_offset") as ei:
        score(paper, p[i0 - 1 :], v[i0 - 1 :], step_offset=i0)  # 11 steps from step 40 run past N = 50
    assert "1..N - step_offset = 10" in str(ei.value)
    with pytest.raises(ValueError, match="1..N"):
        score(paper, p, v, step_offset=1)
    for bad in (np.zeros((1, 3)), np.zeros((2, 2)), np.zeros(6), np.full((2, 3), np.nan)):
        with pytest.raises(ValueError, match="v_prev_mps"):
            score(paper, pw, vw, step_offset=i0, v_prev_mps=bad)
    for bad in (np.full((6, t + 1), 4000.0), np.full((6, 49), 4000.0), np.full((5,), 4000.0), np.full((6, t), -1.0)):
        with pytest.raises(ValueError, match="r_con_m"):
            score(paper, pw, vw, step_offset=i0, r_con_m=bad)
    with pytest.raises(ValueError, match="r_con_m"):  # a window's radii for a trajectory from step 0
        score(paper, p[: t + 1], v[:t], r_con_m=np.full((6, t + 1), 4000.0))
    with pytest.raises(ValueError, match="step_offset"):
        resolve_r_con(None, 6, 50, 4500.0, step_offset=50, window_steps=1)
    with pytest.raises(ValueError, match="window_steps"):
        resolve_r_con(None, 6, 50, 4500.0, step_offset=45, window_steps=6)
    with pytest.raises(ValueError, match="window_steps"):
        resolve_r_con(None, 6, 50, 4500.0, step_offset=3)


@pytest.mark.parametrize("sign", ["climb", "paper"])
def test_window_j_is_the_milp_objective_of_the_window(paper, paper_sign, sign):
    """The MILP's J of a window (recomputed by baselines.milp.check from its instance with the
    start state, v_prev charged) equals the window's J_proxy where both charge the same moves."""
    check = pytest.importorskip("baselines.milp.check")
    from baselines.scenario_instance import instance_from_scenario

    sc = _scenario(paper, paper_sign, sign)
    r = _mission_radii(sc)
    tr, _ = _flown(sc, _wavy_policy, r)
    p, v = tr.positions_m, tr.velocities_mps
    arr = World(sc).arrays
    i0 = 9
    for t in (12, sc.n_steps - i0):
        pw, vw = p[i0 : i0 + t + 1], v[i0 : i0 + t]
        inst = instance_from_scenario(sc, r_con_m=r, n_steps=t, start_state=(p[i0], v[i0 - 1], i0))
        milp = check.check_plan(inst, pw, vw).cost_terms
        s = score(sc, pw, vw, r_con_m=r, step_offset=i0, v_prev_mps=v[i0 - 1])
        # under the printed (12) only the mission's move into step N is free: a window that ends
        # earlier is charged its last move by the MILP, the evaluator and the environment alike
        assert inst.gravity_last_move_free == (i0 + t == sc.n_steps)
        np.testing.assert_allclose(_cost_vector(s.costs_proxy), _cost_vector(milp), rtol=1e-12, atol=1e-9)
        assert s.costs_proxy.acceleration > float(np.sum(np.abs(np.diff(vw, axis=0)) * arr.r_acc)) - 1e-12
