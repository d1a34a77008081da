"""agents.train_ppo: a short shared-parameter PPO run end to end, and its config."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from agents.train_ppo import TrainConfigError, TrainConfig, evaluate_policy_on_scenario, load_config, main  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def test_shipped_config_loads():
    cfg = load_config(ROOT / "configs" / "ppo.yaml")
    assert isinstance(cfg, TrainConfig)
    assert cfg.link_mode in ("itm", "proxy") and cfg.total_timesteps > 0 and cfg.n_envs >= 1
    assert load_config(None) == cfg  # the default is that file


def test_config_rejects_unknown_and_bad_keys(tmp_path):
    p = tmp_path / "bad.yaml"
    p.write_text(yaml.safe_dump({"total_timesteps": 10, "lerning_rate": 1e-3}))
    with pytest.raises(TrainConfigError, match="lerning_rate"):
        load_config(p)
    p.write_text(yaml.safe_dump({"link_mode": "radar"}))
    with pytest.raises(TrainConfigError, match="link_mode"):
        load_config(p)
    p.write_text(yaml.safe_dump({"ppo": {"n_epochs": 0}}))
    with pytest.raises(TrainConfigError, match=r"bad\.yaml: invalid PPO config:\n  ppo\.n_epochs"):
        load_config(p)
    p.write_text("ppo: [1\n")
    with pytest.raises(TrainConfigError, match="malformed YAML"):
        load_config(p)
    p.write_text("- 1\n- 2\n")
    with pytest.raises(TrainConfigError, match="must be a mapping"):
        load_config(p)
    with pytest.raises(TrainConfigError, match="cannot read PPO config"):
        load_config(tmp_path / "missing.yaml")


def test_train_command_reports_bad_input_in_one_line(tmp_path, capsys):


    out = tmp_path / "run"
    cases = {
        "missing.yaml": None,
        "malformed.yaml": "ppo: [1\n",
        "unknown.yaml": yaml.safe_dump({"nope": 1}),
        "badscenario.yaml": yaml.safe_dump({"scenario": str(tmp_path / "no_such_scenario.yaml"), "total_timesteps": 64}),
    }
    for name, text in cases.items():
        p = tmp_path / name
        if text is not None:
            p.write_text(text)
        rc = main(["--config", str(p), "--output-dir", str(out), "--no-progress"])
        err = capsys.readouterr().err
        assert rc == 2, name
        assert err.startswith("skyrelay train: error: ") and "Traceback" not in err, (name, err)
        assert (name in err) or ("no_such_scenario" in err), (name, err)
    assert not out.exists()  # nothing was written for a bad input


def test_short_ppo_run_end_to_end(tmp_path, capsys):
    cfg = {
        "total_timesteps": 2048,
        "n_envs": 2,
        "seed": 0,
        "link_mode": "proxy",
        "ppo": {"n_steps": 128, "batch_size": 128, "n_epochs": 2, "net_arch": [32, 32]},
        "eval_seeds": [0],
        "progress": False,
        "output_dir": str(tmp_path / "ignored"),
    }
    cfg_path = tmp_path / "ppo.yaml"
    cfg_path.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "run"
    assert main(["--config", str(cfg_path), "--output-dir", str(out), "--no-progress"]) == 0
    assert "wrote" in capsys.readouterr().out

    for name in ("model.zip", "learning_curve.png", "returns.json", "config.yaml"):
        assert (out / name).is_file(), name
    assert (out / "learning_curve.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = json.loads((out / "returns.json").read_text())
    assert data["sb3_timesteps"] >= 2048 and data["slots"] == 4
    assert data["n_episodes"] == len(data["episodes"]) >= 1
    ep = data["episodes"][0]
    assert set(ep) == {"timestep", "env_step", "return", "length"} and np.isfinite(ep["return"])
    assert ep["env_step"] == ep["timestep"] // 2  # 2 UAVs: one env step = 2 SB3 timesteps
    ev = data["evaluation"]
    assert ev["link_mode"] == "itm" and len(ev["scores"]) == 1
    assert {"J_itm", "steps_chain_up_itm", "violation_counts"} <= set(ev["scores"][0])

    # the saved model loads and is scored by the same evaluator as plans and heuristics
    from stable_baselines3 import PPO

    from envs.mission.evaluate import Score
    from envs.scenario.model import default_scenario

    model = PPO.load(out / "model.zip", device="cpu")
    scores = evaluate_policy_on_scenario(model, default_scenario(), [0, 1], link_mode="proxy", itm_diagnostics=False)
    assert len(scores) == 2 and all(isinstance(s, Score) for s in scores)
    # deterministic policy, fixed starts: the same episode for both seeds
    assert scores[0].J_itm == scores[1].J_itm
