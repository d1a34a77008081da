"""PPO from scratch through ``skyrelay train CONFIG`` (``algo: ppo``): the shipped config, bad input,
a short run end to end, and the refused ``--config`` option."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from agents.cli import main  # noqa: E402
from agents.learn.config import LearnConfig, LearnConfigError, load_learn_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_config_loads():
    cfg = load_learn_config(ROOT / "configs" / "ppo.yaml")
    assert isinstance(cfg, LearnConfig) and cfg.algo == "ppo"
    assert cfg.link_mode in ("itm", "proxy") and cfg.rl.total_timesteps > 0 and cfg.rl.n_envs >= 1
    assert load_learn_config(None).digest() == cfg.digest()  # the default is that file


def test_config_rejects_unknown_and_bad_keys(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"algo": "ppo", "ppo": {"lerning_rate": 1e-3}}))
    with pytest.raises(LearnConfigError, match="lerning_rate"):
        load_learn_config(p)
    p.write_text(yaml.safe_dump({"algo": "ppo", "link_mode": "radar"}))
    with pytest.raises(LearnConfigError, match="link_mode"):
        load_learn_config(p)
    p.write_text(yaml.safe_dump({"algo": "ppo", "ppo": {"n_epochs": 0}}))
    with pytest.raises(LearnConfigError, match=r"bad\.yaml: invalid train config:\n  ppo\.n_epochs"):
        load_learn_config(p)
    p.write_text(yaml.safe_dump({"total_timesteps": 10}))  # no algo
    with pytest.raises(LearnConfigError, match=r"algo: Field required"):
        load_learn_config(p)
    p.write_text("ppo: [1\n")
    with pytest.raises(LearnConfigError, match="malformed YAML"):
        load_learn_config(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(LearnConfigError, match="expected a mapping, got list"):
        load_learn_config(p)
    with pytest.raises(LearnConfigError, match="cannot read train config"):
        load_learn_config(tmp_path / "missing.yaml")


def test_train_command_reports_bad_input_in_one_line(tmp_path, capsys):
    out = tmp_path / "run"
    cases = {
        "missing.yaml": None,
        "malformed.yaml": "ppo: [1\n",
        "unknown.yaml": yaml.safe_dump({"algo": "ppo", "nope": 1}),
        "badscenario.yaml": yaml.safe_dump({"algo": "ppo", "rl": {"scenarios": [str(tmp_path / "no_such_scenario.yaml")]}}),
    }
    for name, text in cases.items():
        p = tmp_path / name
        if text is not None:
            p.write_text(text)
        rc = main(["train", str(p), "--output-dir", str(out), "--no-progress"])
        err = capsys.readouterr().err
        assert rc == 2, name
        assert err.startswith("skyrelay train: error: ") and "Traceback" not in err, (name, err)
        assert (name in err) or ("no_such_scenario" in err), (name, err)
    assert not out.exists()  # nothing was written for a bad input


def test_the_config_option_is_refused_with_what_to_run(tmp_path, capsys):
    p = tmp_path / "ppo.yaml"
    assert main(["train", "--config", str(p), "--output-dir", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("skyrelay train: error: --config is not an option")
    assert f"run skyrelay train {p}" in err and "algo: ppo" in err
    assert not (tmp_path / "run").exists()


def test_short_ppo_run_end_to_end(tmp_path, capsys):
    cfg = {
        "algo": "ppo",
        "seed": 0,
        "link_mode": "proxy",
        "ppo": {"n_steps": 128, "batch_size": 128, "n_epochs": 2, "net_arch": [32, 32]},
        "rl": {"total_timesteps": 2048, "n_envs": 2, "checkpoint_every": 1024},
        "eval": {"seeds": [0]},
        "progress": False,
        "output_dir": str(tmp_path / "ignored"),
    }
    cfg_path = tmp_path / "ppo.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert main(["train", str(cfg_path), "--output-dir", str(out), "--no-progress"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert not (tmp_path / "ignored").exists()

    for name in ("policy.zip", "policy.json", "learning_curve.png", "report.json", "config.yaml"):
        assert (out / name).is_file(), name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rep = json.loads((out / "report.json").read_text())
    r = rep["ppo"]
    assert r["sb3_timesteps"] >= 2048 and r["n_episodes"] == len(r["episodes"]) >= 1
    ep = r["episodes"][0]
    assert set(ep) == {"timestep", "env_step", "return", "length"} and np.isfinite(ep["return"])
    assert ep["env_step"] == ep["timestep"] // 2  # 2 UAVs: one env step = 2 SB3 timesteps
    ev = rep["evaluation"]
    assert ev["link_mode"] == "proxy" and len(ev["rows"]) == 1
    assert {"J_itm", "steps_chain_up_itm", "violation_counts"} <= set(ev["rows"][0]["policy"])

    # the saved policy loads and is scored by the same evaluator as plans and heuristics
    from agents.learn.policy_io import PolicyAgent
    from baselines.heuristics import run_episode
    from envs.mission.evaluate import Score
    from envs.relay_env import parallel_env
    from envs.scenario.model import default_scenario

    agent = PolicyAgent.load(out)
    env = parallel_env(scenario=default_scenario(), **agent.env_kwargs)
    scores = [run_episode(env, agent, seed=s).score for s in (0, 1)]
    env.close()
    assert len(scores) == 2 and all(isinstance(s, Score) for s in scores)
    # deterministic policy, fixed starts: the same episode for both seeds
    assert scores[0].J_itm == scores[1].J_itm
