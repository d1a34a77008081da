"""Learned relay policies: BC learns, a BC policy is PPO's starting point as it is,
DAgger stays within its expert budget, checkpoints resume, the policy format, ``skyrelay train``."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from agents.learn.bc import (
    BCConfig,
    bc_loss,
    make_ppo_model,
    policy_mean,
    ppo_from_bc,
    train_bc,
)
from agents.learn.dagger import Aggregate, DAggerConfig, DAggerReport, dagger_round
from agents.learn.policy_io import (
    PolicyAgent,
    PolicyFormatError,
    load_policy,
    read_policy_meta,
    save_policy,
)
from agents.learn.config import (
    LearnConfig,
    LearnConfigError,
    load_learn_config,
)
from agents.learn.ppo import PPOHyperparameters
from baselines.heuristics import RandomPolicy, StraightLineRelayPolicy, run_episode
from envs.relay_env import parallel_env
from envs.scenario.sampler import SamplerConfig, ScenarioSampler

ROOT = Path(__file__).resolve().parents[1]
FAST = {"link_mode": "proxy", "itm_diagnostics": False}
SMALL = PPOHyperparameters(net_arch=[32, 32], log_std_init=-1.0, n_steps=32, batch_size=32, n_epochs=2)


def _scenarios(n=6):
    return [ScenarioSampler(SamplerConfig(n_uavs=2 + k % 2)).sample(k) for k in range(n)]


def _heuristic_rows(scenarios):
    """(obs, action) rows of the straight-line relay heuristic (a cheap stand-in expert), per scenario."""
    out = []
    for sc in scenarios:
        env = parallel_env(scenario=sc, **FAST)
        pol = StraightLineRelayPolicy()
        obs, infos = env.reset(seed=0)
        pol.reset(env)
        o, a = [], []
        while env.agents:
            act = pol.act(obs, infos)
            o.append(np.stack([obs[x] for x in env.possible_agents]))
            a.append(np.stack([np.clip(act[x], -1, 1) for x in env.possible_agents]))
            obs, _, _, _, infos = env.step(act)
        out.append((np.concatenate(o).astype(np.float32), np.concatenate(a)))
    return out


def _spaces(sc=None):
    e = parallel_env(scenario=sc, **FAST)
    return e.observation_space("uav_0"), e.action_space("uav_0")


@pytest.fixture(scope="module")
def heuristic_data():
    scs = _scenarios(6)
    return scs, _heuristic_rows(scs)


# ------------------------------------------------------------------------------ BC


def test_bc_learns_and_beats_random_on_its_training_scenarios(heuristic_data):
    scs, rows = heuristic_data
    tr = (np.concatenate([r[0] for r in rows[:4]]), np.concatenate([r[1] for r in rows[:4]]))
    va = (np.concatenate([r[0] for r in rows[4:]]), np.concatenate([r[1] for r in rows[4:]]))  # other scenarios
    model = make_ppo_model(SMALL, 0, observation_space=_spaces()[0], action_space=_spaces()[1])
    log_std0 = model.policy.log_std.detach().clone()
    hist = train_bc(model.policy, tr, va, BCConfig(epochs=60, batch_size=64, learning_rate=3e-3, patience=60), seed=0)
    assert hist.n_train == len(tr[0]) and hist.n_val == len(va[0]) and hist.best_epoch > 0
    # validation loss (held-out scenarios) well below the untrained network's
    assert hist.best_val_loss < 0.3 * hist.initial_val_loss, (hist.best_val_loss, hist.initial_val_loss)
    assert torch.equal(model.policy.log_std.detach(), log_std0)  # mse: log_std untouched (PPO's exploration)
    # flown on its own training scenarios, BC earns more than random actions do, and keeps the chain up longer
    agent = PolicyAgent(model)
    better = 0
    for sc in scs[:4]:
        env = parallel_env(scenario=sc, **FAST)
        bc = run_episode(env, agent, seed=0).score
        rnd = run_episode(env, RandomPolicy(0), seed=0).score
        better += bc.episode_return("proxy") > rnd.episode_return("proxy")
        assert bc.steps_chain_up_proxy >= rnd.steps_chain_up_proxy
    assert better >= 3


def test_bc_resumes_to_the_same_weights(heuristic_data):
    _, rows = heuristic_data
    tr, va = rows[0], rows[1]
    cfg = BCConfig(epochs=6, batch_size=32, patience=100)
    sp = _spaces()

    def fresh():
        return make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])

    whole = fresh()
    train_bc(whole.policy, tr, va, cfg, seed=3)
    states = []
    cut = fresh()
    train_bc(cut.policy, tr, va, cfg.model_copy(update={"epochs": 2}), seed=3, on_epoch=states.append)
    resumed = fresh()  # a new process: only the saved state
    hist = train_bc(resumed.policy, tr, va, cfg, seed=3, resume=states[-1])
    assert [r["epoch"] for r in hist.epochs] == list(range(1, 7))
    for k, v in whole.policy.state_dict().items():
        assert torch.equal(v, resumed.policy.state_dict()[k]), k


def test_bc_model_selection_by_rollouts_keeps_the_best_flying_epoch(heuristic_data):
    _, rows = heuristic_data
    tr, va = rows[0], rows[1]
    sp = _spaces()
    model = make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])
    scores = iter([0.0, 3.0, 7.0, 7.0, 5.0, 2.0, 1.0])   # epochs 0 (untrained), 2, 4, 6, 8, 10, 12
    calls = []

    def select():
        calls.append(1)
        return {"score": next(scores), "chain_up_steps": 0.0}

    states = {}
    cfg = BCConfig(epochs=20, batch_size=32, patience=7, select="rollouts", select_every=2)
    hist = train_bc(model.policy, tr, va, cfg, seed=1, select=select,
                    on_epoch=lambda st: states.setdefault(st["epoch"], {k: v.clone() for k, v in st["policy"].items()}))
    loss = {r["epoch"]: r["val_loss"] for r in hist.epochs}
    best = 4 if loss[4] <= loss[6] else 6   # a tie on the score goes to the lower validation loss
    assert hist.best_epoch == best and hist.best_score == 7.0 and hist.best_val_loss == loss[best]
    # patience: 7 epochs after the best without a better score, then stop
    assert hist.stopped_early and hist.epochs[-1]["epoch"] == best + 7
    assert [c["epoch"] for c in hist.selection] == list(range(0, best + 8, 2)) and len(calls) == len(hist.selection)
    for k, v in model.policy.state_dict().items():
        assert torch.equal(v, states[best][k]), k
    # the last epoch is always checked; without a selector the validation loss decides
    last = train_bc(make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1]).policy, tr, va,
                    cfg.model_copy(update={"epochs": 3, "patience": 10}), seed=1,
                    select=lambda: {"score": 1.0})
    assert [c["epoch"] for c in last.selection] == [0, 2, 3] and last.best_epoch == 0   # nothing beat the untrained
    plain = train_bc(make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1]).policy, tr, va,
                     cfg.model_copy(update={"epochs": 3}), seed=1)
    assert plain.selection == [] and plain.best_epoch > 0
    with pytest.raises(ValueError, match=r"patience \(3\) must be at least select_every \(5\)"):
        BCConfig(select="rollouts", select_every=5, patience=3)


def test_rollout_selector_scores_the_shielded_flight_of_the_current_weights(heuristic_data):
    from agents.learn.selection import RolloutSelector
    from envs.safety import ShieldedPolicy

    scs, _ = heuristic_data
    sp = _spaces()
    model = make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])
    sel = RolloutSelector(model, scs[:2], FAST, shield=True)
    got = sel()
    want_chain, want_viol = 0, 0
    for sc in scs[:2]:
        d = run_episode(parallel_env(scenario=sc, **FAST), ShieldedPolicy(PolicyAgent(model)), seed=0).score.to_dict()
        want_chain += d["steps_chain_up_proxy"]
        want_viol += sum(d["violation_counts"].values())
    assert got["score"] == got["chain_up_steps"] == want_chain and got["violations"] == want_viol
    with torch.no_grad():   # the selector flies the weights as they are now, not a copy from its creation
        for p in model.policy.action_net.parameters():
            p.zero_()
    hover_like = sel()
    assert hover_like["seconds"] > 0
    d = run_episode(parallel_env(scenario=scs[0], **FAST), ShieldedPolicy(PolicyAgent(model)), seed=0).score
    d1 = run_episode(parallel_env(scenario=scs[1], **FAST), ShieldedPolicy(PolicyAgent(model)), seed=0).score
    assert hover_like["chain_up_steps"] == d.steps_chain_up_proxy + d1.steps_chain_up_proxy
    sel.close()
    with pytest.raises(ValueError, match="at least one validation scenario"):
        RolloutSelector(model, [], FAST)


def test_bc_policy_in_ppo_acts_identically_before_the_first_update(heuristic_data):
    from agents.learn.vec_env import sb3_vec_env

    _, rows = heuristic_data
    sp = _spaces()
    bc = make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])
    train_bc(bc.policy, rows[0], None, BCConfig(epochs=5, batch_size=32), seed=0)
    vec = sb3_vec_env(n_envs=2, seed=0, **FAST)
    ppo = ppo_from_bc(bc, SMALL, 7, vec)
    obs = np.concatenate([r[0] for r in rows])
    a_bc, _ = bc.predict(obs, deterministic=True)
    a_ppo, _ = ppo.predict(obs, deterministic=True)
    np.testing.assert_array_equal(a_bc, a_ppo)
    t = torch.as_tensor(obs)
    act = torch.as_tensor(rows[0][1][:1].repeat(len(obs), 0), dtype=torch.float32)
    for p in (bc.policy, ppo.policy):
        p.set_training_mode(False)
    with torch.no_grad():
        v1, lp1, _ = bc.policy.evaluate_actions(t, act)
        v2, lp2, _ = ppo.policy.evaluate_actions(t, act)
    assert torch.equal(lp1, lp2) and torch.equal(v1, v2)  # the same distribution and critic
    fresh = make_ppo_model(SMALL, 7, env=vec)
    assert not np.array_equal(fresh.predict(obs, deterministic=True)[0], a_ppo)  # the copy is what made them equal
    all_act = torch.as_tensor(np.concatenate([r[1] for r in rows]), dtype=torch.float32)
    with torch.no_grad():
        assert float(bc_loss(ppo.policy, t, all_act)) == float(bc_loss(bc.policy, t, all_act))
    vec.close()


# ------------------------------------------------------------------------------ DAgger


class _CountingExpert:
    """Labels every state with a constant action; fails on every third call (as a planner may)."""

    def __init__(self):
        self.calls = 0

    def label(self, world, state):
        from baselines.experts import ExpertError

        self.calls += 1
        if self.calls % 3 == 0:
            raise ExpertError("no plan", state.step)

        class L:
            action = np.full((world.scenario.n_uavs, 3), 0.25)

        return L()


def test_dagger_stays_within_its_budget_and_aggregates():
    from envs.scenario.model import default_scenario

    sp = _spaces()
    model = make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])
    agent = PolicyAgent(model)
    cfg = DAggerConfig(rounds=3, rollouts_per_round=1, label_every=1, expert_budget=7)
    agg, rep, ex = Aggregate.empty(sp[0].shape[0]), DAggerReport(budget=7), _CountingExpert()
    r1 = dagger_round(1, agent, [default_scenario()], ex, cfg, agg, rep, env_kwargs=FAST)
    assert r1["calls"] == 7 == rep.calls == ex.calls and rep.left == 0  # the budget ends the labelling
    assert rep.failed == r1["failed"] == 2 and r1["rows"] == len(agg) == (7 - 2) * 2  # 2 agents per labelled state
    assert np.all(agg.action == 0.25) and np.all(agg.round == 1) and agg.obs.shape == (10, sp[0].shape[0])
    assert len(rep.label_seconds) == 7 and rep.summary()["seconds_per_label"]["max"] >= 0
    r2 = dagger_round(2, agent, [default_scenario()], ex, cfg, agg, rep, env_kwargs=FAST)
    assert r2["calls"] == 0 and ex.calls == 7 and len(agg) == 10  # nothing left to spend
    assert DAggerReport.from_dict(rep.as_dict()).summary() == rep.summary()
    assert rep.summary()["label_chain_fraction"] is None   # labels without window plans: nothing to measure


class _WindowExpert:
    """Labels with a window plan of 6 steps, 4 of them chain-up under ITM."""

    calls = 0

    def label(self, world, state):
        class L:
            action = np.full((world.scenario.n_uavs, 3), 0.1)
            plan = type("P", (), {"itm_chain_steps": 4})()
            record = type("R", (), {"window_steps": 6})()

        self.calls += 1
        return L()


def test_dagger_measures_how_often_its_labeller_holds_the_chain():
    from envs.scenario.model import default_scenario

    sp = _spaces()
    agent = PolicyAgent(make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1]))
    cfg = DAggerConfig(rounds=1, rollouts_per_round=1, label_every=1, expert_budget=5)
    rep = DAggerReport(budget=5)
    dagger_round(1, agent, [default_scenario()], _WindowExpert(), cfg, Aggregate.empty(sp[0].shape[0]), rep,
                 env_kwargs=FAST)
    s = rep.summary()
    assert (s["label_chain_steps"], s["label_window_steps"]) == (20, 30) and s["label_chain_fraction"] == pytest.approx(2 / 3)
    assert DAggerReport.from_dict(rep.as_dict()).summary() == s


class _DivingPilot:
    """Every UAV dives at full speed: unshielded, it reaches the ground within the mission."""

    def reset(self, env):
        self.names = list(env.possible_agents)

    def act(self, obs, infos):
        return {a: np.array([0.0, 0.0, -1.0]) for a in self.names}


class _DivingExpert:
    """Labels every state with a full-speed dive: an action the shield would replace."""

    def label(self, world, state):
        class L:
            action = np.tile([0.0, 0.0, -1.0], (world.scenario.n_uavs, 1))

        return L()


def test_dagger_behind_the_shield_labels_the_shielded_flight():
    from envs.scenario.model import default_scenario

    sc = default_scenario()
    runs = {}
    for shield in (False, True):
        cfg = DAggerConfig(rounds=1, rollouts_per_round=1, label_every=5, expert_budget=1000, shield=shield)
        agg, rep = Aggregate.empty(_spaces()[0].shape[0]), DAggerReport(budget=1000)
        runs[shield] = (dagger_round(1, _DivingPilot(), [sc], _DivingExpert(), cfg, agg, rep, env_kwargs=FAST), agg)
    plain, shielded = runs[False][0], runs[True][0]
    assert plain["calls"] < shielded["calls"] == -(-sc.n_steps // 5)  # unshielded, the dive ends the episode early
    assert plain["shield_changed"] == 0 and not plain["shielded"]
    assert shielded["shielded"] and shielded["shield_changed"] > 0  # the shield replaced the dives ...
    assert np.all(runs[True][1].action == [0.0, 0.0, -1.0])          # ... and the labels stay the expert's


# ------------------------------------------------------------------------------ policy files


def test_policy_checkpoint_round_trip_and_errors(tmp_path):
    sp = _spaces()
    model = make_ppo_model(SMALL, 0, observation_space=sp[0], action_space=sp[1])
    meta = {"algo": "bc", "obs_version": 2, "env": {"terrain_lookahead_s": [3.0, 9.0, 27.0], "link_mode": "proxy"},
            "config": {"x": 1}, "train_scenarios": [{"scenario_name": "a", "seed": 3}]}
    save_policy(model, tmp_path / "p", meta)
    assert sorted(os.listdir(tmp_path / "p")) == ["policy.json", "policy.zip"]
    loaded, m = load_policy(tmp_path / "p")
    assert m == {"format": 1, **meta}
    agent = PolicyAgent(loaded, m)
    assert agent.env_kwargs == {"terrain_lookahead_s": (3.0, 9.0, 27.0), "link_mode": "proxy", "obs_version": 2}
    env = parallel_env(**agent.env_kwargs)
    obs, infos = env.reset(seed=0)
    agent.reset(env)
    acts = agent.act(obs, infos)
    batch = agent.act_batch(np.stack([obs[a] for a in env.possible_agents]))
    assert batch.shape == (2, 3) and np.all(np.abs(batch) <= 1)
    np.testing.assert_array_equal(np.stack([acts[a] for a in env.possible_agents]), batch)
    assert agent.numpy_forward  # the NumPy actor: predict's float32 arithmetic, summed in another order
    np.testing.assert_allclose(batch, model.predict(np.stack([obs[a] for a in env.possible_agents]),
                                                    deterministic=True)[0].clip(-1, 1), atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="observations have 26 values, the policy takes 51"):
        agent.reset(parallel_env(obs_version=1, **FAST))
    for bad, msg in (({**meta, "algo": "sac"}, "algo"), ({**meta, "obs_version": 3}, "obs_version"),
                     ({**meta, "env": {"radar": 1}}, "radar"), ({k: meta[k] for k in ("algo", "env")}, "lacks")):
        with pytest.raises(PolicyFormatError, match=msg):
            save_policy(model, tmp_path / "bad", bad)
    assert not (tmp_path / "bad").exists()  # nothing written for bad metadata
    (tmp_path / "p" / "policy.json").write_text(json.dumps({"format": 9}))
    with pytest.raises(PolicyFormatError, match="format 9"):
        read_policy_meta(tmp_path / "p")
    with pytest.raises(PolicyFormatError, match="missing"):
        read_policy_meta(tmp_path / "nothing")


# ------------------------------------------------------------------------------ configs and the command


def test_ppo_trains_on_one_fleet_size_and_demo_mse_measures_the_gap():
    from agents.learn.rl import demo_mse, ppo_scenarios
    from agents.learn.stages import demo_rows
    from envs.scenario.model import load_scenario

    scs = _scenarios(5)  # fleets 2, 3, 2, 3, 2
    cfg = LearnConfig(algo="ppo")
    assert [sc.n_uavs for sc in ppo_scenarios(cfg, scs)] == [2, 2, 2]
    assert [sc.name for sc in ppo_scenarios(cfg, scs[:4])] == [scs[0].name, scs[2].name]  # tie: the smaller fleet
    paper = ROOT / "configs" / "paper.yaml"  # bc_ppo with rl.scenarios: those, whatever the demonstrations'
    over = LearnConfig(algo="bc_ppo", demos={"path": "x"}, rl={"scenarios": [str(paper)]})
    assert [sc.name for sc in ppo_scenarios(over, scs)] == [load_scenario(paper, check_terrain=False).name]

    class _Empty:
        def __len__(self):
            return 0

    o, a = demo_rows(_Empty())
    assert o.shape == (0, 1) and a.shape == (0, 3)
    model = make_ppo_model(SMALL, 0, env=None, observation_space=_space(4), action_space=_space(3))
    obs = np.random.default_rng(0).uniform(-1, 1, (16, 4)).astype(np.float32)
    with torch.no_grad():
        mean = policy_mean(model.policy, torch.as_tensor(obs)).numpy()
    assert demo_mse(model.policy, (obs, mean)) == pytest.approx(0.0, abs=1e-12)
    assert demo_mse(model.policy, (obs, mean + 0.5)) == pytest.approx(0.25, rel=1e-5)
    assert demo_mse(model.policy, None) is None and demo_mse(model.policy, (o, a)) is None


def _space(n):
    import gymnasium

    return gymnasium.spaces.Box(-1.0, 1.0, (n,), np.float32)


def test_shipped_configs_validate_and_bad_ones_are_refused(tmp_path):
    for name in ("bc", "dagger", "bc_ppo", "ppo_v2", "ppo"):
        cfg = load_learn_config(ROOT / "configs" / f"{name}.yaml")
        assert cfg.algo == name.replace("_v2", "")
    p = tmp_path / "c.yaml"
    for text, msg in (({"algo": "bc"}, "needs demonstrations"), ({"algo": "sac"}, "algo"),
                      ({"algo": "ppo", "bc": {"epocs": 3}}, "epocs"),
                      ({"algo": "bc", "demos": {"path": "a", "config": "b"}}, "exactly one")):
        p.write_text(yaml.safe_dump(text))
        with pytest.raises(LearnConfigError, match=msg):
            load_learn_config(p)


def test_train_command_reports_bad_input_in_one_line(tmp_path, capsys):
    from agents.cli import main

    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"algo": "bc", "demos": {"path": str(tmp_path / "none")},
                                 "output_dir": str(tmp_path / "out")}))
    assert main(["train", str(p)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("skyrelay train: error: ") and "Traceback" not in err and "not a demonstrations" in err
    assert not (tmp_path / "out").exists()  # nothing written for a bad input
    p.write_text(yaml.safe_dump({"algo": "bc", "demos": {"path": "x"}, "bc": {"epochs": "5"}}))
    assert main(["train", str(p)]) == 2
    err = capsys.readouterr().err
    assert "epochs" in err and "string '5'" in err
    # a CONFIG without algo is refused, naming the missing key and the unknown ones
    p.write_text(yaml.safe_dump({"total_timesteps": 10, "lerning_rate": 1e-3}))
    assert main(["train", str(p), "--output-dir", str(tmp_path / "noalgo")]) == 2
    err = capsys.readouterr().err
    assert "invalid train config" in err and "algo: Field required" in err and "lerning_rate" in err
    assert not (tmp_path / "noalgo").exists()
    assert main(["train", str(p), "--config", str(p)]) == 2
    assert "--config is not an option" in capsys.readouterr().err
    tb = {"algo": "ppo", "tensorboard": True, "output_dir": str(tmp_path / "tb")}
    p.write_text(yaml.safe_dump(tb))
    try:
        import tensorboard  # noqa: F401
    except ImportError:
        assert main(["train", str(p)]) == 2
        assert "pip install tensorboard" in capsys.readouterr().err and not (tmp_path / "tb").exists()


def _tiny_demos_config(tmp_path):
    d = yaml.safe_load((ROOT / "configs" / "demos_tiny.yaml").read_text())
    d["expert"]["planner"] = str(ROOT / "configs" / "planner.yaml")
    d["scenarios"]["files"][0]["path"] = str(ROOT / "configs" / "paper.yaml")
    p = tmp_path / "demos.yaml"
    p.write_text(yaml.safe_dump(d))
    return p, d["expert"]


def test_end_to_end_demos_bc_dagger_then_ppo_from_bc(tmp_path, capsys):
    """Tiny demonstrations generated by the run, a few BC epochs, a few DAgger labels from the
    receding-horizon expert, then ~1000 PPO timesteps from the BC policy; all through the command."""
    from agents.cli import main

    demos, _ = _tiny_demos_config(tmp_path)
    net = {"net_arch": [32, 32], "log_std_init": -1.0, "n_steps": 32, "batch_size": 64, "n_epochs": 2}
    dag = {"algo": "dagger", "output_dir": str(tmp_path / "dagger"), "demos": {"config": str(demos)},
           "ppo": net, "bc": {"epochs": 15, "batch_size": 8, "val_fraction": 0.0},
           "dagger": {"rounds": 2, "rollouts_per_round": 1, "label_every": 2, "expert_budget": 3, "retrain_epochs": 5},
           "eval": {"seeds": [0], "max_train_scenarios": 1}, "progress": False}
    p = tmp_path / "dagger.yaml"
    p.write_text(yaml.safe_dump(dag))
    assert main(["train", str(p)]) == 0
    assert "dagger: policy in" in capsys.readouterr().out
    out = tmp_path / "dagger"
    for f in ("policy.zip", "policy.json", "learning_curve.png", "bc_curves.png", "report.json", "config.yaml"):
        assert (out / f).is_file(), f
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rep = json.loads((out / "report.json").read_text())
    assert rep["demos"]["episodes"] == 2 and rep["bc"]["best_val_loss"] < rep["bc"]["initial_val_loss"]
    assert rep["dagger"]["calls"] == 3 <= rep["dagger"]["budget"] and rep["dagger"]["seconds_per_label"]["mean"] > 0
    assert rep["dagger"]["aggregated_rows"] == 2 * (3 - rep["dagger"]["failed"])
    ev = rep["evaluation"]["rows"][0]
    assert {"J_itm", "steps_chain_up_itm", "violation_counts"} <= set(ev["policy"]) and "random" in ev
    meta = read_policy_meta(out)
    assert meta["algo"] == "dagger" and meta["obs_version"] == 2 and len(meta["train_scenarios"]) == 2
    assert meta["env"] == {"terrain_lookahead_s": [3.0, 9.0, 27.0], "link_mode": "itm"}

    # PPO from the BC policy on the same demonstrations (now an existing folder), ~1000 timesteps
    ppo = {"algo": "bc_ppo", "output_dir": str(tmp_path / "bc_ppo"), "demos": {"path": str(out / "demos")},
           "ppo": net, "bc": {"epochs": 15, "batch_size": 8, "val_fraction": 0.0},
           "rl": {"total_timesteps": 1024, "n_envs": 2, "checkpoint_every": 256,
                  "anchor": {"bc_coef": 1.0, "vf_warmup_timesteps": 256}},
           "eval": {"seeds": [0], "max_train_scenarios": 1, "random_baseline": False}, "progress": False}
    p = tmp_path / "bc_ppo.yaml"
    p.write_text(yaml.safe_dump(ppo))
    assert main(["train", str(p)]) == 0
    rep = json.loads((tmp_path / "bc_ppo" / "report.json").read_text())
    r = rep["ppo"]
    assert r["from_bc"] and r["sb3_timesteps"] >= 1024 and r["n_episodes"] >= 1 and r["bc_losses"]
    assert all(b["timestep"] >= 256 for b in r["bc_losses"])  # no BC step while the actor is frozen
    assert r["demo_mse_before"] == pytest.approx(rep["bc"]["best_val_loss"], rel=1e-5)
    model, meta = load_policy(tmp_path / "bc_ppo")
    assert meta["algo"] == "bc_ppo" and model.num_timesteps >= 1024
    # a second run of the finished config resumes every stage and changes nothing
    before = (tmp_path / "bc_ppo" / "policy.zip").read_bytes()
    assert main(["train", str(p)]) == 0
    assert json.loads((tmp_path / "bc_ppo" / "report.json").read_text())["resumed"] is True
    m2, _ = load_policy(tmp_path / "bc_ppo")
    obs = np.zeros((3, model.observation_space.shape[0]), np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0], m2.predict(obs, deterministic=True)[0])
    assert len(before) > 0
    # another config in the same folder is refused
    p.write_text(yaml.safe_dump({**ppo, "seed": 5}))
    assert main(["train", str(p)]) == 2
    assert "another config" in capsys.readouterr().err

    # BC on one terrain of the same demonstrations, the epoch kept by rollouts on the validation scenario
    from agents.demos.format import read_manifest

    eps = read_manifest(out / "demos")
    terrains = sorted({e["terrain"] for e in eps})
    bc = {"algo": "bc", "output_dir": str(tmp_path / "bc_sel"), "demos": {"path": str(out / "demos"), "terrains": ["N00X000_nowhere"]},
          "ppo": net, "bc": {"epochs": 4, "batch_size": 8, "val_fraction": 0.5, "select": "rollouts", "select_every": 2,
                             "patience": 4, "select_scenarios": 1},
          "eval": {"seeds": [0], "max_train_scenarios": 1, "random_baseline": False}, "progress": False}
    p = tmp_path / "bc_sel.yaml"
    p.write_text(yaml.safe_dump(bc))
    assert main(["train", str(p)]) == 2
    err = capsys.readouterr().err
    assert "demos.terrains names ['N00X000_nowhere'], which no episode flies over" in err and terrains[0] in err
    assert not (tmp_path / "bc_sel").exists() or not (tmp_path / "bc_sel" / "policy.zip").exists()
    bc["demos"]["terrains"] = terrains   # every terrain: both scenarios, one of them validates
    bc["output_dir"] = str(tmp_path / "bc_sel2")
    p.write_text(yaml.safe_dump(bc))
    assert main(["train", str(p)]) == 0
    rep = json.loads((tmp_path / "bc_sel2" / "report.json").read_text())
    assert [c["epoch"] for c in rep["bc"]["selection"]] == [0, 2, 4]
    assert rep["bc"]["best_score"] == max(c["score"] for c in rep["bc"]["selection"])
    assert rep["demos"]["train_episodes"] == 1 and rep["demos"]["val_episodes"] == 1
    assert (tmp_path / "bc_sel2" / "bc_curves.png").is_file()


def test_a_killed_ppo_run_resumes_from_its_checkpoint(tmp_path):
    cfg = {"algo": "ppo", "output_dir": str(tmp_path / "run"), "link_mode": "proxy",
           "ppo": {"net_arch": [16], "n_steps": 16, "batch_size": 32, "n_epochs": 1},
           "rl": {"total_timesteps": 6000, "n_envs": 1, "checkpoint_every": 256, "normalize_reward": True},
           "eval": {"seeds": [0], "random_baseline": False}, "progress": False}
    p = tmp_path / "ppo.yaml"
    p.write_text(yaml.safe_dump(cfg))
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    cmd = [sys.executable, "-m", "agents.cli", "train", str(p)]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = tmp_path / "run" / "checkpoint" / "ppo.json"
    t0 = time.time()
    while time.time() - t0 < 120 and proc.poll() is None:
        if state.exists() and json.loads(state.read_text())["timesteps"] >= 512:
            break
        time.sleep(0.05)
    assert proc.poll() is None, "the run ended before it could be killed"
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    done = json.loads(state.read_text())["timesteps"]
    assert 512 <= done < 6000 and not (tmp_path / "run" / "policy.zip").exists()
    assert subprocess.run(cmd, env=env, capture_output=True, timeout=300, check=False).returncode == 0
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert rep["resumed"] and rep["ppo"]["resumed_at_timestep"] == done and rep["ppo"]["sb3_timesteps"] >= 6000
    assert rep["ppo"]["episodes"][0]["timestep"] < done  # the episode log before the kill is kept
