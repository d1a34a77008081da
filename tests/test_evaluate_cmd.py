"""skyrelay evaluate: the held-out suite config and its seed check, the methods, the metrics and
the command end to end on the tiny suite (configs/heldout_tiny.yaml: two scenarios of N = 4)."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pytest
import yaml

import agents.evaluate.methods as em
from agents import cli
from agents.evaluate.run import evaluate, is_run_file
from agents.evaluate.config import (
    EvaluationError,
    MethodSpec,
    check_disjoint,
    load_heldout_config,
    training_config_paths,
    training_seeds,
)
from agents.evaluate.report import chain_by_scenario_markdown, method_summary, normalise
from baselines.heuristics import RandomPolicy
from baselines.plan import Plan

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
TINY = CONFIGS / "heldout_tiny.yaml"
TERRAINS = {"N55W003_lothian", "N43E007_riviera", "N42E001_pyrenees", "N44W072_white_mountains"}


# --------------------------------------------------------------------------------------------
# The suite and its seeds
# --------------------------------------------------------------------------------------------


def test_shipped_heldout_suite_is_disjoint_from_every_training_config():
    cfg = load_heldout_config(CONFIGS / "heldout.yaml")
    checked = {p.name for p in training_config_paths(cfg)}
    assert {"demos.yaml", "demos_tiny.yaml", "planner_suite.yaml"} <= checked
    # every shipped config that names seeds is checked: demos*, *train*, bc*, dagger*, the planner suite
    for pattern in ("demos*.yaml", "*train*.yaml", "bc*.yaml", "dagger*.yaml", "planner_suite*.yaml"):
        assert {p.name for p in CONFIGS.glob(pattern)} <= checked
    report = check_disjoint(cfg)
    assert report.ok, report.lines()
    train = set()
    for p in report.checked:
        train |= set(training_seeds(p).seeds)
    assert set(range(300)) <= train  # configs/demos.yaml's seeds were read
    assert not (cfg.sampled_seeds() & train)
    assert "disjoint" in report.lines()[0]
    # what the suite covers: 2-4 UAVs on all four terrains, plus the paper scenario
    blocks = cfg.scenarios.sampled
    assert {b.sampler["n_uavs"] for b in blocks} == {2, 3, 4}
    assert {t for b in blocks for t in b.sampler["terrains"]} == TERRAINS
    assert [Path(f.path).name for f in cfg.scenarios.files] == ["paper.yaml"]
    assert len(cfg.tasks()) == 25
    tiny = load_heldout_config(TINY)
    assert check_disjoint(tiny).ok


def test_shipped_relay_suites_cover_the_task_and_the_unseen_terrain_split():
    from agents.learn.config import load_learn_config

    cfg = load_heldout_config(CONFIGS / "heldout_relay.yaml")
    report = check_disjoint(cfg)
    assert report.ok, report.lines()
    assert "demos_relay.yaml" in {p.name for p in report.checked}
    blocks = cfg.scenarios.sampled
    assert all(b.sampler["task"] == "relay" and len(b.seeds) == 4 for b in blocks) and len(blocks) == 12
    assert {(b.sampler["n_uavs"], b.sampler["terrains"][0]) for b in blocks} == {
        (n, t) for n in (2, 3, 4) for t in TERRAINS}
    assert len(cfg.tasks()) == 49 and len(cfg.sampled_seeds()) == 48
    assert {m.kind for m in cfg.methods} >= {"planner", "placement", "hover", "random"}
    # the unseen-terrain suite: the White Mountains scenarios of the relay suite, the same planner
    unseen = load_heldout_config(CONFIGS / "heldout_relay_unseen.yaml")
    wm = {(t.key, t.seed) for t in cfg.tasks() if "white_mountains" in t.key}
    assert {(t.key, t.seed) for t in unseen.tasks()} == wm and len(wm) == 12
    assert unseen.planner == cfg.planner and check_disjoint(unseen).ok
    # the policies of the split never saw that terrain; the relay policies train on the relay set
    split = load_learn_config(CONFIGS / "bc_relay_unseen.yaml")
    assert set(split.demos.terrains) == TERRAINS - {"N44W072_white_mountains"}
    for name in ("bc_relay.yaml", "dagger_relay.yaml", "bc_ppo_relay.yaml", "bc_relay_unseen.yaml"):
        c = load_learn_config(CONFIGS / name)
        assert c.demos.path == "../datasets/demos_relay" and c.bc.select == "rollouts", name


def test_check_disjoint_finds_overlaps_in_any_training_config(tmp_path):
    cfg = load_heldout_config(TINY)  # sampler seed 1002
    demos = tmp_path / "demos_x.yaml"
    demos.write_text(yaml.safe_dump({"scenarios": {"sampled": [{"name": "a", "seeds": {"start": 1000, "stop": 1005}}]}}))
    bc = tmp_path / "bc_x.yaml"  # a training config that trains on another config's demonstrations
    bc.write_text(yaml.safe_dump({"algo": "bc", "seed": 1002, "demos": {"config": str(demos)}}))
    listed = tmp_path / "train_list.yaml"
    listed.write_text(yaml.safe_dump({"train_scenarios": [5, 1002], "seeds": [7]}))
    suite = tmp_path / "suite.yaml"
    suite.write_text(yaml.safe_dump({"cases": [{"name": "k2", "n_uavs": 2, "seed": 1002}]}))
    clean = tmp_path / "dagger_x.yaml"
    clean.write_text(yaml.safe_dump({"seed": 1002, "scenarios": {"sampled": [{"name": "b", "seeds": [1, 2]}]}}))
    for path in (demos, bc, listed, suite):
        rep = check_disjoint(cfg, [path])
        assert not rep.ok and [s for _, s, _ in rep.overlaps] == [1002], path.name
        assert "overlap" in rep.lines()[0] and "1002" in rep.lines()[1]
    # a training RNG seed (a single int) is not a scenario seed
    assert check_disjoint(cfg, [clean]).ok
    # a held-out scenario file shared with a training config is reported, not an overlap
    demos_tiny = check_disjoint(cfg, [CONFIGS / "demos_tiny.yaml"])
    assert demos_tiny.ok and [f.name for _, f in demos_tiny.shared_files] == ["paper.yaml"]
    # the config's own list of training configs, globs relative to its folder
    data = yaml.safe_load(TINY.read_text())
    data["scenarios"]["files"][0]["path"] = str(CONFIGS / "paper.yaml")
    data["planner"]["settings"] = data["expert"]["planner"] = str(CONFIGS / "planner.yaml")
    data["training_configs"] = ["demos_*.yaml", "suite.yaml"]
    own = tmp_path / "own.yaml"
    own.write_text(yaml.safe_dump(data))
    rep = check_disjoint(load_heldout_config(own))
    assert {p.name for p in rep.checked} == {"demos_x.yaml", "suite.yaml"} and not rep.ok


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"methods": []}, "methods"),
        ({"methods": [{"name": "a", "kind": "planner"}, {"name": "a", "kind": "hover"}]}, "duplicate"),
        ({"methods": [{"name": "p", "kind": "policy"}]}, "exactly one of checkpoint"),
        ({"methods": [{"name": "h", "kind": "hover", "checkpoint": "x"}]}, "only a policy"),
        ({"methods": [{"name": "h", "kind": "hover", "seeds": [1]}]}, "only a random"),
        ({"methods": [{"name": "p", "kind": "planner", "shield": True}]}, "shield applies"),
        ({"methods": [{"name": "h", "kind": "magic"}]}, "kind"),
        ({"stats": {"n_boot": "many"}}, "n_boot"),
        ({"trajectory_plots": True}, "trajectory_plots"),
        ({"colour": "red"}, "colour"),
        ({"planner": {"overrides": {"time_limit": 3}}}, "time_limit"),
        ({"plot_methods": ["nobody"]}, "plot_methods"),
    ],
)
def test_bad_configs_give_one_line_errors(tmp_path, change, needle):
    data = yaml.safe_load(TINY.read_text())
    data.update(change)
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(EvaluationError) as exc:
        load_heldout_config(p)
    msg = str(exc.value)
    assert needle in msg and "\n" not in msg


def test_method_spec_lists():
    assert MethodSpec(name="r", kind="random").seed_list() == [0, 1, 2]
    assert MethodSpec(name="r", kind="random", seeds=[4]).seed_list() == [4]
    assert MethodSpec(name="h", kind="hover").seed_list() == [0]
    assert MethodSpec(name="p", kind="policy", checkpoints=["a", "b"]).checkpoint_list() == ["a", "b"]
    assert MethodSpec(name="p", kind="policy", checkpoint="a").checkpoint_list() == ["a"]
    cfg = load_heldout_config(TINY)
    assert [m.name for m in cfg.selected_methods(["hover", "planner"])] == ["planner", "hover"]
    with pytest.raises(EvaluationError, match="unknown method"):
        cfg.selected_methods(["bc"])


# --------------------------------------------------------------------------------------------
# Metrics
# --------------------------------------------------------------------------------------------


BOUND = {"a": 45, "b": 20, "c": 0}


def _row(scen, method, j, pen=0.0, steps=0, comp=1.0, wall=float("nan"), status="ok"):
    return {"scenario": scen, "method": method, "status": status, "J_itm": j, "penalty_total": pen,
            "chain_up_steps": steps, "episode_compute_s": comp, "planner_wall_s": wall,
            "chain_bound_steps": BOUND[scen],
            **{f"viol_{k}": 0 for k in ("area", "no_fly", "collision", "ground", "crash")},
            "decision_p50_ms": 0.1, "decision_p99_ms": 0.2}


def test_normalised_score_and_summary_hand_computed():
    rows = [
        _row("a", "planner", -100.0, steps=40, comp=300.0, wall=300.0),
        _row("a", "random", 100.0, pen=50.0), _row("a", "random", 300.0, pen=150.0),   # J_random = 200
        _row("a", "pol", 50.0, steps=30, comp=0.01), _row("a", "pol", 110.0, steps=20, comp=0.03),
        _row("b", "planner", 0.0, steps=10, comp=100.0, wall=100.0),
        _row("b", "random", 100.0),
        _row("b", "pol", 0.0, steps=10, comp=0.02), _row("b", "pol", 0.0, status="failed"),
    ]
    normalise(rows, planner="planner", random="random")
    pol = [r for r in rows if r["method"] == "pol" and r["status"] == "ok"]
    assert pol[0]["norm_score"] == pytest.approx((200 - 50) / (200 + 100))
    assert pol[1]["norm_score"] == pytest.approx((200 - 110) / 300)
    assert pol[2]["norm_score"] == pytest.approx(1.0)
    assert rows[0]["norm_score"] == pytest.approx(1.0) and rows[1]["norm_score"] == pytest.approx(1 / 3)
    assert pol[0]["norm_cost"] == pytest.approx((300 - 50) / (300 + 100))   # cost = J + penalties
    assert pol[0]["compute_ratio"] == pytest.approx(300 / 0.01)
    assert pol[0]["planner_wall_s"] == 300.0
    s = method_summary(rows, "pol", "planner")
    assert s["runs"] == 3 and s["failed"] == 1 and s["scenarios"] == 2
    assert s["chain_vs_planner"] == pytest.approx((25 + 10) / (40 + 10))   # seeds averaged per scenario
    lo, hi = s["chain_vs_planner_ci"]   # scenarios resampled: {a, a} 25/40, {b, b} 10/10, mixed 35/50
    assert lo == pytest.approx(25 / 40) and hi == pytest.approx(1.0)
    assert s["compute_ratio"] == pytest.approx((300 + 100) / (0.02 + 0.02))
    # the best any method held: a 40 (planner; pol 25), b 10 (planner and pol, the failed run left out)
    assert [r["chain_best_steps"] for r in rows] == [40.0] * 5 + [10.0] * 4
    assert s["chain_vs_best"] == pytest.approx(35 / 50) and s["best_chain_steps"] == 50
    assert s["chain_vs_best_ci"] == pytest.approx((25 / 40, 1.0))
    assert s["chain_vs_bound"] == pytest.approx(35 / (45 + 20)) and s["bound_chain_steps"] == 65
    assert s["chain_vs_bound_ci"] == pytest.approx((10 / 20, 25 / 45))
    p = method_summary(rows, "planner", "planner")
    assert p["chain_vs_best"] == pytest.approx(1.0) and p["chain_vs_bound"] == pytest.approx(50 / 65)
    r = method_summary(rows, "random", "planner")
    assert r["chain_vs_best"] == 0.0 and r["chain_vs_planner"] == 0.0
    md = chain_by_scenario_markdown(rows, ["planner", "random", "pol"]).splitlines()
    assert md[2] == "| scenario | planner | random | pol |"
    assert md[4] == "| a | 40.0 | 0.0 | 25.0 |" and md[5] == "| b | 10.0 | 0.0 | 10.0 |"   # failed runs left out
    assert md[6] == "| all scenarios | 50.0 | 0.0 | 35.0 |"   # 35 / 50: chain_vs_planner above
    quiet = [_row("c", "planner", 1.0, steps=0), _row("c", "pol", 2.0, steps=0)]
    assert chain_by_scenario_markdown(quiet, ["planner", "pol", "gone"]).splitlines()[4:] == [
        "| all scenarios | 0.0 | 0.0 | - |"]   # no scenario row where nobody chained; no total without runs
    # no random method: undefined, not invented
    rows2 = [_row("a", "planner", 1.0), _row("a", "pol", 2.0)]
    normalise(rows2, planner="planner", random=None)
    assert math.isnan(rows2[1]["norm_score"])


# --------------------------------------------------------------------------------------------
# Checkpoints and the environment
# --------------------------------------------------------------------------------------------


def _make_checkpoint(directory: Path, world, seed: int, obs_version: int = 1, obs_dim: int | None = None) -> Path:
    """An untrained PPO whose spaces are those of the evaluation env (or ``obs_dim`` long
    observations), saved as a checkpoint."""
    import gymnasium as gym
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    torch.set_num_threads(1)
    env = em.make_env(world, obs_version=obs_version)
    agent = env.possible_agents[0]
    obs_space, act_space = env.observation_space(agent), env.action_space(agent)
    env.close()
    if obs_dim is not None:
        obs_space = gym.spaces.Box(-1.0, 1.0, (obs_dim,), np.float32)

    class Spaces(gym.Env):
        observation_space, action_space = obs_space, act_space

        def reset(self, *, seed=None, options=None):
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, True, False, {}

    model = PPO("MlpPolicy", DummyVecEnv([Spaces]), n_steps=8, batch_size=8, seed=seed, device="cpu")
    directory.mkdir(parents=True)
    model.save(str(directory / "policy.zip"))
    meta = {"format": 1, "algo": "bc", "obs_version": obs_version, "env": {"link_mode": "itm"},
            "config": {"seed": seed}, "train_scenarios": ["tiny-000000"]}
    (directory / "policy.json").write_text(json.dumps(meta))
    return directory


@pytest.fixture(scope="module")
def tiny_world():
    from agents.suites import build_scenario
    from envs.mission.world import World

    return World(build_scenario(load_heldout_config(TINY).tasks()[1]))  # paper_short, 2 UAVs


def test_load_checkpoint_errors(tmp_path, tiny_world, monkeypatch):
    with pytest.raises(EvaluationError, match="no such folder"):
        em.load_checkpoint(tmp_path / "none")
    (tmp_path / "empty").mkdir()
    with pytest.raises(EvaluationError, match="policy.zip missing"):
        em.load_checkpoint(tmp_path / "empty")
    ck = _make_checkpoint(tmp_path / "ck", tiny_world, seed=3)
    loaded = em.load_checkpoint(ck)
    assert loaded.obs_version == 1 and loaded.training_seed == 3
    meta = json.loads((ck / "policy.json").read_text())
    for bad, needle in (({**meta, "format": 2}, "format"), ({**meta, "obs_version": 7}, "obs_version must be 1 or 2")):
        (ck / "policy.json").write_text(json.dumps(bad))
        with pytest.raises(EvaluationError, match=needle):
            em.load_checkpoint(ck)
    (ck / "policy.json").write_text(json.dumps({**meta, "obs_version": 2}))
    # policy.json naming another layout than the network's is refused by the size check
    with pytest.raises(EvaluationError, match="obs_version 2 observations have .* values, but the network"):
        em.load_checkpoint(ck)
    monkeypatch.setattr(em, "env_obs_versions", lambda: (1,))
    with pytest.raises(EvaluationError, match="obs_version 2"):
        em.make_env(tiny_world, obs_version=2)
    with pytest.raises(EvaluationError, match="environment keywords"):
        em.make_env(tiny_world, env_kwargs={"no_such_keyword": 1})


def test_random_policy_is_seeded(tiny_world):
    env = em.make_env(tiny_world)
    env.reset(seed=0)
    a, b, c = RandomPolicy(5), RandomPolicy(5), RandomPolicy(6)
    for p in (a, b, c):
        p.reset(env)
    x, y, z = (p.act({}, {}) for p in (a, b, c))
    assert set(x) == set(env.possible_agents)
    np.testing.assert_array_equal(x["uav_0"], y["uav_0"])
    assert not np.array_equal(x["uav_0"], z["uav_0"])
    assert all(np.all(np.abs(v) <= 1.0) and v.shape == (3,) for v in x.values())
    env.close()


# --------------------------------------------------------------------------------------------
# End to end
# --------------------------------------------------------------------------------------------


def _tiny_config(tmp_path: Path, methods: list[dict]) -> Path:
    data = yaml.safe_load(TINY.read_text())
    data["scenarios"]["files"][0]["path"] = str(CONFIGS / "paper.yaml")
    data["planner"]["settings"] = data["expert"]["planner"] = str(CONFIGS / "planner.yaml")
    data["methods"] = methods
    data["training_configs"] = [str(CONFIGS / "demos*.yaml"), str(CONFIGS / "planner_suite.yaml")]
    p = tmp_path / "heldout_test.yaml"
    p.write_text(yaml.safe_dump(data, sort_keys=False))
    return p


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_evaluate_end_to_end_with_cheap_methods_and_a_policy(tmp_path, tiny_world, capsys):
    cks = [_make_checkpoint(tmp_path / f"bc_s{s}", tiny_world, seed=s) for s in (0, 1)]
    cfg = _tiny_config(tmp_path, [
        {"name": "straight_line", "kind": "straight_line"},
        {"name": "hover", "kind": "hover"},
        {"name": "random", "kind": "random", "seeds": [0, 1]},
        {"name": "bc", "kind": "policy", "checkpoints": [str(c) for c in cks]},
        {"name": "bc_shield", "kind": "policy", "checkpoints": [str(c) for c in cks], "shield": True},
    ])
    out = tmp_path / "out"
    rc = cli.main(["evaluate", str(cfg), "--out", str(out), "--cache", str(tmp_path / "cache"), "--no-progress"])
    printed = capsys.readouterr().out
    assert rc == 0
    assert "disjoint" in printed and "| bc |" in printed
    files = {p.name for p in out.iterdir()}
    assert {"per_scenario.csv", "aggregate.csv", "table.md", "bars.png", "evaluation.json", "manifest.json"} <= files
    assert [f for f in files if f.startswith("traj_")] == ["traj_tiny-001002.png"]
    assert all(is_run_file(f) for f in files)
    manifest = json.loads((out / "manifest.json").read_text())
    assert set(manifest["files"]) == files - {"manifest.json"} and manifest["runs_failed"] == 0
    rows = _csv(out / "per_scenario.csv")
    assert len(rows) == 2 * (1 + 1 + 2 + 2 + 2)
    shielded = [r for r in rows if r["method"] == "bc_shield"]
    assert len(shielded) == 4 and all(r["shield_changed"].isdigit() for r in shielded)
    assert all(r["shield_changed"] == r["shield_unsafe"] == "" for r in rows if r["method"] != "bc_shield")
    assert all(r["shield_unsafe"].isdigit() for r in shielded)
    assert all(sum(int(r[f"viol_{k}"]) for k in ("area", "no_fly", "collision", "ground", "crash")) == 0 for r in shielded)
    assert {(r["method"], r["seed"]) for r in rows if r["method"] in ("bc", "random")} == {
        ("bc", "0"), ("bc", "1"), ("random", "0"), ("random", "1")}
    for r in rows:
        assert r["status"] == "ok" and r["n_steps"] == "4"
        frac = float(r["chain_up_frac"])
        assert 0.0 <= frac <= 1.0 and int(r["chain_up_steps"]) == round(4 * frac)
        assert math.isfinite(float(r["J_itm"]))
        terms = sum(float(r[k]) for k in ("J_drag", "J_acceleration", "J_gravity", "J_chain"))
        assert terms == pytest.approx(float(r["J_itm"]))
        assert int(r["decisions"]) == int(r["steps_flown"]) and float(r["decision_p99_ms"]) >= float(r["decision_p50_ms"]) > 0
        assert r["norm_score"] == ""   # no planner in this run: the score is undefined, not invented
    aggs = _csv(out / "aggregate.csv")
    bc = next(a for a in aggs if a["method"] == "bc" and a["metric"] == "chain_up_frac")
    assert bc["n"] == "4" and bc["n_strata"] == "2"
    assert float(bc["iqm_lo"]) <= float(bc["iqm"]) <= float(bc["iqm_hi"])
    table = (out / "table.md").read_text()
    for m in ("straight_line", "hover", "random", "bc", "bc_shield"):
        assert f"| {m} |" in table
    by_scen = table[table.index("Chain-up steps under ITM by scenario"):].splitlines()
    assert by_scen[2] == "| scenario | straight_line | hover | random | bc | bc_shield |"
    total = {m: sum(int(r["chain_up_steps"]) for r in rows if r["method"] == m) / len({r["seed"] for r in rows if r["method"] == m})
             for m in ("straight_line", "hover", "random", "bc", "bc_shield")}
    assert by_scen[-1] == "| all scenarios | " + " | ".join(f"{v:.1f}" for v in total.values()) + " |"
    run = json.loads((out / "evaluation.json").read_text())["run"]
    assert run["wall_s"] > 0 and run["code"] and run["load_before"] and run["started_utc"] in table
    # a rerun replaces the run as a whole
    rc = cli.main(["evaluate", str(cfg), "--out", str(out), "--methods", "hover", "--max-scenarios", "1",
                   "--no-progress"])
    assert rc == 0 and {r["method"] for r in _csv(out / "per_scenario.csv")} == {"hover"}
    assert len(_csv(out / "per_scenario.csv")) == 1


def test_cli_user_errors_exit_2_and_write_nothing(tmp_path, tiny_world, capsys, monkeypatch):
    out = tmp_path / "out"
    bad = tmp_path / "bad.yaml"
    bad.write_text("methods: [\n")
    missing = _tiny_config(tmp_path, [{"name": "bc", "kind": "policy", "checkpoint": str(tmp_path / "nope")}])
    cases = [
        ([str(bad)], "malformed YAML"),
        ([str(missing)], "no such folder"),
        ([str(TINY), "--methods", "bc"], "unknown method"),
    ]
    for args, needle in cases:
        assert cli.main(["evaluate", *args, "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("skyrelay: error:") and needle in err[0], err
        assert not out.exists()
    ck = _make_checkpoint(tmp_path / "v2", tiny_world, seed=0)
    meta = json.loads((ck / "policy.json").read_text())
    (ck / "policy.json").write_text(json.dumps({**meta, "obs_version": 2}))
    monkeypatch.setattr(em, "env_obs_versions", lambda: (1,))
    v2 = _tiny_config(tmp_path, [{"name": "bc", "kind": "policy", "checkpoint": str(ck)}])
    assert cli.main(["evaluate", str(v2), "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "obs_version 2" in err[0]
    # a folder of other files is refused, and kept
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    assert cli.main(["evaluate", str(TINY), "--out", str(out), "--methods", "hover", "--no-progress"]) == 2
    assert "not a previous run's" in capsys.readouterr().err
    assert (out / "notes.txt").read_text() == "mine"


def test_planner_numbers_are_reproduced_and_the_cache_is_reused(tmp_path, monkeypatch):
    calls = {"plan": 0, "rollout": 0}
    real_plan, real_rollout = em.plan, em.rollout

    def counting_plan(*a, **k):
        calls["plan"] += 1
        return real_plan(*a, **k)

    def counting_rollout(*a, **k):
        calls["rollout"] += 1
        return real_rollout(*a, **k)

    monkeypatch.setattr(em, "plan", counting_plan)
    monkeypatch.setattr(em, "rollout", counting_rollout)
    cfg = _tiny_config(tmp_path, [{"name": "planner", "kind": "planner"}, {"name": "receding", "kind": "receding"}])
    cache = tmp_path / "cache"
    first = evaluate(cfg, tmp_path / "out1", cache_dir=cache, progress=False)
    assert calls == {"plan": 2, "rollout": 2}
    plans = sorted(cache.glob("plan-*"))
    assert len(plans) == 2
    by_fp = {p.scenario_fingerprint: p for p in map(Plan.load, plans)}
    for r in (r for r in first.rows if r["method"] == "planner"):
        assert r["status"] == "ok" and r["cache_hit"] is False
        p = by_fp[r["fingerprint"]]
        # the evaluator's replay in the environment reproduces the planner's own numbers
        assert r["J_itm"] == pytest.approx(p.score_itm["J"], abs=1e-6)
        assert r["chain_up_steps"] == p.score_itm["steps_chain_up"] == p.itm_chain_steps
        assert r["replay_error_m"] < 1e-6
        assert r["episode_compute_s"] == r["planner_wall_s"] == p.total_time_s
        assert r["norm_score"] != r["norm_score"]  # NaN: no random method in this run
    assert any(r["chain_up_steps"] > 0 for r in first.rows if r["method"] == "planner")  # not 0 == 0 only
    rec = [r for r in first.rows if r["method"] == "receding"]
    assert all(r["status"] == "ok" and r["replay_error_m"] < 1e-6 and r["decisions"] == 4 for r in rec)
    # rerun: every plan and rollout comes from the cache, with the same numbers and wall times
    second = evaluate(cfg, tmp_path / "out2", cache_dir=cache, progress=False)
    assert calls == {"plan": 2, "rollout": 2}
    assert all(r["cache_hit"] is True for r in second.rows)
    for a, b in zip(first.rows, second.rows):
        assert (a["scenario"], a["method"]) == (b["scenario"], b["method"])
        assert a["J_itm"] == b["J_itm"] and a["chain_up_steps"] == b["chain_up_steps"]
        assert a["episode_compute_s"] == b["episode_compute_s"]


def test_a_policy_for_another_observation_size_fails_its_runs_not_the_evaluation(tmp_path, tiny_world):
    n = tiny_world.scenario.n_uavs
    env = em.make_env(tiny_world, obs_version=1)  # the checkpoint's version
    d = env.observation_space(env.possible_agents[0]).shape[0]
    env.close()
    ck = _make_checkpoint(tmp_path / "k3", tiny_world, seed=0, obs_dim=d + 3)  # as a v1 policy of n + 1 UAVs
    cfg = _tiny_config(tmp_path, [{"name": "hover", "kind": "hover"}, {"name": "bc", "kind": "policy",
                                                                        "checkpoint": str(ck)}])
    res = evaluate(cfg, tmp_path / "out", cache_dir=tmp_path / "cache", max_scenarios=1, progress=False)
    bc = [r for r in res.rows if r["method"] == "bc"]
    assert len(bc) == 1 and bc[0]["status"] == "failed"
    assert f"({d + 3},)" in bc[0]["reason"] and f"({d},)" in bc[0]["reason"] and f"{n} UAVs" in bc[0]["reason"]
    assert [r["status"] for r in res.rows if r["method"] == "hover"] == ["ok"]
    assert f"| bc | failed (1 of 1 runs): checkpoint k3 expects observations of shape ({d + 3},)" in res.table
