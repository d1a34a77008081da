"""Bad input and leftovers for ``skyrelay train``: an output folder with foreign files, the state a
failed run leaves, seeds out of range, flags that do not exist, damaged checkpoints, and a
``policy.json`` whose env settings do not fit its network."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

torch = pytest.importorskip("torch")
torch.set_num_threads(1)

from gymnasium import spaces  # noqa: E402

from agents.cli import main  # noqa: E402
from agents.learn.config import LearnConfig, LearnConfigError, load_learn_config, parse_seed  # noqa: E402
from agents.learn.policy_io import PolicyAgent, PolicyFormatError, save_policy  # noqa: E402
from agents.learn.stages import CHECKPOINT, TrainRun, bc_stage, dagger_stage, torch_save  # noqa: E402

PPO_CFG = {
    "algo": "ppo", "seed": 0, "link_mode": "proxy",
    "ppo": {"n_steps": 64, "batch_size": 64, "n_epochs": 1, "net_arch": [16]},
    "rl": {"total_timesteps": 128, "n_envs": 1, "checkpoint_every": 64},
    "eval": {"seeds": [0], "max_train_scenarios": 1, "random_baseline": False},
    "progress": False,
}


def _write_cfg(path: Path, **changes) -> Path:
    data = {**PPO_CFG, **changes}
    path.write_text(yaml.safe_dump(data))
    return path


def _train(capsys, cfg: Path, out: Path, *extra: str) -> tuple[int, str]:
    rc = main(["train", str(cfg), "--output-dir", str(out), "--no-progress", *extra])
    return rc, capsys.readouterr().err


def _one_error(err: str, *needles: str) -> None:
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("skyrelay train: error: ") and "Traceback" not in err, err
    for n in needles:
        assert n in lines[0], (n, err)


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _bc_cfg(tmp_path: Path, **changes) -> LearnConfig:
    data = {"algo": "bc", "demos": {"path": str(tmp_path / "demos")}, "output_dir": str(tmp_path / "run"),
            "ppo": {"net_arch": [8]}, "bc": {"epochs": 2}, "progress": False, **changes}
    return LearnConfig.model_validate(data)


def _model(cfg: LearnConfig, obs_dim: int = 51):
    from agents.learn.bc import make_ppo_model

    return make_ppo_model(cfg.ppo, cfg.seed, observation_space=spaces.Box(-2.0, 2.0, (obs_dim,), np.float32),
                          action_space=spaces.Box(-1.0, 1.0, (3,), np.float32))


def _rows(m: int = 32, d: int = 51):
    rng = np.random.default_rng(0)
    return rng.normal(size=(m, d)).astype(np.float32), rng.uniform(-1, 1, (m, 3))


# ------------------------------------------------------------------------------ the output folder


def test_a_folder_with_foreign_files_is_refused_untouched(tmp_path, capsys):
    cfg = _write_cfg(tmp_path / "ppo.yaml")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "report.json").write_text("my own report")
    (mine / "thesis.tex").write_text("precious")
    rc, err = _train(capsys, cfg, mine)
    assert rc == 2
    _one_error(err, f"output_dir {mine} holds files that are not a train run's (thesis.tex)",
               "choose a new or empty folder")
    assert _snapshot(mine) == {"report.json": b"my own report", "thesis.tex": b"precious"}


def test_a_failed_run_does_not_block_a_rerun(tmp_path, capsys):
    """A run that fails on its input (here: a batch larger than the rollout) leaves only
    ``checkpoint/run.json``; a rerun of another config takes the folder over, rather than being
    told that the folder holds a run of another config."""
    out = tmp_path / "run"
    first = _write_cfg(tmp_path / "a.yaml", ppo={**PPO_CFG["ppo"], "batch_size": 512})
    rc, err = _train(capsys, first, out)
    assert rc == 2
    _one_error(err, "ppo.batch_size (512) exceeds the rollout size")
    assert sorted(p.name for p in (out / CHECKPOINT).iterdir()) == ["run.json"]
    rc, err = _train(capsys, first, out)  # the same config again: the same error
    _one_error(err, "ppo.batch_size (512)")
    second = _write_cfg(tmp_path / "b.yaml", ppo={**PPO_CFG["ppo"], "batch_size": 256})
    rc, err = _train(capsys, second, out)
    assert rc == 2
    _one_error(err, "ppo.batch_size (256) exceeds the rollout size")  # not "holds a run of another config"
    state = json.loads((out / CHECKPOINT / "run.json").read_text())
    assert state["digest"] == load_learn_config(second).digest() and state["done"] == {}


def test_a_run_of_another_config_with_checkpoints_is_refused_with_the_way_out(tmp_path):
    cfg_a = _bc_cfg(tmp_path)
    cfg_b = _bc_cfg(tmp_path, seed=1)
    TrainRun(cfg_a).close()
    (tmp_path / "run" / CHECKPOINT / "bc.pt").write_bytes(b"epoch 3 of run a")
    before = _snapshot(tmp_path / "run")
    with pytest.raises(LearnConfigError, match=r"holds a run of another config .*; use another output_dir or "
                                               r"delete .*checkpoint to start over"):
        TrainRun(cfg_b)
    assert _snapshot(tmp_path / "run") == before
    run = TrainRun(cfg_a)  # its own config resumes
    assert run.resumed
    run.close()


def test_a_taken_over_state_is_not_reported_as_resumed(tmp_path):
    TrainRun(_bc_cfg(tmp_path)).close()
    run = TrainRun(_bc_cfg(tmp_path, seed=7))
    assert run.taken_over and not run.resumed and run.state["digest"] == _bc_cfg(tmp_path, seed=7).digest()
    run.close()


# ------------------------------------------------------------------------------ seeds and flags


@pytest.mark.parametrize("seed", ["-1", "1e20", str(2**32), "3.5", "seven"])
def test_a_seed_out_of_range_is_refused_by_argparse(tmp_path, capsys, seed):
    cfg = _write_cfg(tmp_path / "ppo.yaml")
    with pytest.raises(SystemExit) as exc:
        main(["train", str(cfg), "--output-dir", str(tmp_path / "run"), "--seed", seed])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines()[-1] == (f"skyrelay train: error: argument --seed: the seed must be an integer "
                                            f"with 0 <= seed < 2**32, got {seed!r}")
    assert "Traceback" not in err and not (tmp_path / "run").exists()


def test_seed_bounds():
    assert parse_seed("0") == 0 and parse_seed(str(2**32 - 1)) == 2**32 - 1
    with pytest.raises(ValueError, match="0 <= seed < 2"):
        parse_seed("-1")


@pytest.mark.parametrize("seed", [-1, 2**32, 1e20])
def test_a_config_seed_out_of_range_is_refused(tmp_path, seed):
    with pytest.raises(LearnConfigError, match=r"seed"):
        load_learn_config(_write_cfg(tmp_path / "ppo.yaml", seed=seed))


@pytest.mark.parametrize("flag", ["--total-timesteps", "--link-mode", "--n-envs", "--scenario"])
def test_a_flag_that_does_not_exist_is_named(tmp_path, capsys, flag):
    cfg = _write_cfg(tmp_path / "ppo.yaml")
    with pytest.raises(SystemExit) as exc:
        main(["train", str(cfg), "--output-dir", str(tmp_path / "run"), flag, "500"])
    assert exc.value.code == 2
    last = capsys.readouterr().err.strip().splitlines()[-1]
    assert last == f"skyrelay: error: unrecognized arguments: {flag} 500"
    assert not (tmp_path / "run").exists()


# ------------------------------------------------------------------------------ damaged checkpoints


@pytest.mark.parametrize("text", ["{\"digest\": ", "[1, 2]", "{\"done\": {}}", None])
def test_a_damaged_run_state_is_named_with_the_way_out(tmp_path, capsys, text):
    cfg = _write_cfg(tmp_path / "ppo.yaml")
    out = tmp_path / "run"
    (out / CHECKPOINT).mkdir(parents=True)
    digest = load_learn_config(cfg).digest()
    state = out / CHECKPOINT / "run.json"
    state.write_text(text if text is not None else json.dumps({"digest": digest, "done": []}))
    rc, err = _train(capsys, cfg, out)
    assert rc == 2
    _one_error(err, f"{state}: not a train run state (", f"delete {out / CHECKPOINT} to start the run over")


def test_checkpoints_without_a_run_state_are_not_trusted(tmp_path):
    cfg = _bc_cfg(tmp_path)
    (tmp_path / "run" / CHECKPOINT).mkdir(parents=True)
    (tmp_path / "run" / CHECKPOINT / "bc.pt").write_bytes(b"of some config")
    with pytest.raises(LearnConfigError, match=r"holds checkpoints \(bc\.pt\) but no run\.json, so no config can "
                                               r"be matched to them; delete .*checkpoint to start the run over"):
        TrainRun(cfg)
    assert sorted(p.name for p in (tmp_path / "run").rglob("*")) == ["bc.pt", CHECKPOINT]


def _bc_run(tmp_path: Path) -> tuple[LearnConfig, TrainRun, object]:
    cfg = _bc_cfg(tmp_path)
    return cfg, TrainRun(cfg), _model(cfg)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other_network", "not_a_state"])
def test_a_damaged_bc_resume_state_is_named(tmp_path, damage):
    cfg, run, model = _bc_run(tmp_path)
    path = run.ckpt / "bc.pt"
    if damage == "garbage":
        path.write_bytes(b"\x00not a torch file")
    elif damage == "truncated":
        torch_save(path, {"epoch": 1, "policy": model.policy.state_dict()})
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "other_network":
        other = _model(_bc_cfg(tmp_path, ppo={"net_arch": [4]}))
        torch_save(path, {"epoch": 1, "policy": other.policy.state_dict(), "best": other.policy.state_dict(),
                          "optimizer": {"state": {}, "param_groups": []}, "history": {}, "generator": None})
    else:
        torch_save(path, [1, 2, 3])
    try:
        with pytest.raises(LearnConfigError, match=r"bc\.pt: not a usable checkpoint \(.*\); delete it to restart "
                                                   r"behaviour cloning from epoch 0"):
            bc_stage(cfg, run, model, _rows(), None, lambda *a: None)
    finally:
        run.close()


def test_a_damaged_final_bc_policy_is_named(tmp_path):
    cfg, run, model = _bc_run(tmp_path)
    run.finish("bc", {"epochs": []})
    (run.ckpt / "bc_final.pt").write_bytes(b"PK\x03\x04 truncated zip")
    try:
        with pytest.raises(LearnConfigError, match=r"bc_final\.pt: not a usable checkpoint .*; delete it to redo "
                                                   r"behaviour cloning's end from bc\.pt"):
            bc_stage(cfg, run, model, _rows(), None, lambda *a: None)
    finally:
        run.close()


def test_a_damaged_dagger_state_is_named(tmp_path):
    cfg = _bc_cfg(tmp_path, algo="dagger")
    run, model = TrainRun(cfg), _model(cfg)
    torch_save(run.ckpt / "dagger.pt", {"round": 1, "policy": {"nope": torch.zeros(1)}})
    try:
        with pytest.raises(LearnConfigError, match=r"dagger\.pt: not a usable checkpoint .*; delete it to restart "
                                                   r"DAgger from its first round"):
            dagger_stage(cfg, run, model, _rows(), None, [], None, lambda *a: None)
    finally:
        run.close()


def test_a_damaged_ppo_checkpoint_is_named(tmp_path):
    from agents.learn.rl import ppo_stage
    from envs.scenario.model import default_scenario

    cfg = LearnConfig.model_validate({**PPO_CFG, "output_dir": str(tmp_path / "run"),
                                      "rl": {**PPO_CFG["rl"], "normalize_reward": False}})
    run = TrainRun(cfg)
    (run.ckpt / "ppo.zip").write_bytes(b"PK\x03\x04 truncated")
    (run.ckpt / "ppo.json").write_text(json.dumps({"timesteps": 64, "episodes": [], "bc_losses": [], "updates": 0}))
    try:
        with pytest.raises(LearnConfigError, match=r"ppo\.zip: not a usable checkpoint .*; delete ppo\.zip, "
                                                   r"ppo_vecnormalize\.pkl and ppo\.json to restart PPO"):
            ppo_stage(cfg, run, None, [default_scenario()], None, None, from_bc=False)
        (run.ckpt / "ppo.json").write_text("{\"episodes\": [")
        with pytest.raises(LearnConfigError, match=r"ppo\.json: not a usable checkpoint"):
            ppo_stage(cfg, run, None, [default_scenario()], None, None, from_bc=False)
    finally:
        run.close()


# ------------------------------------------------------------------------------ policy.json against policy.zip


def _saved_policy(tmp_path: Path, obs_version: int = 2, obs_dim: int = 51) -> Path:
    cfg = _bc_cfg(tmp_path)
    meta = {"algo": "bc", "obs_version": obs_version, "env": {"terrain_lookahead_s": [3.0, 9.0, 27.0]},
            "config": {}, "train_scenarios": []}
    return save_policy(_model(cfg, obs_dim), tmp_path / "policy", meta)


def _edit_meta(folder: Path, **env) -> dict:
    meta = json.loads((folder / "policy.json").read_text())
    meta["env"].update(env)
    (folder / "policy.json").write_text(json.dumps(meta))
    return meta


def test_an_edited_lookahead_is_refused_at_load(tmp_path):
    folder = _saved_policy(tmp_path)
    assert PolicyAgent.load(folder).obs_dim == 51
    meta = _edit_meta(folder, terrain_lookahead_s=[3.0, 9.0, 27.0, 81.0])
    with pytest.raises(PolicyFormatError, match=r"policy\.json: env\.terrain_lookahead_s has 4 time\(s\), so "
                                                r"obs_version 2 observations have 52 values, but the network in "
                                                r"policy\.zip takes 51 \(it was trained with 3 look-ahead"):
        PolicyAgent.load(folder)
    model = _model(_bc_cfg(tmp_path))
    with pytest.raises(PolicyFormatError, match="terrain_lookahead_s has 4"):
        PolicyAgent(model, meta)
    _edit_meta(folder, terrain_lookahead_s="3, 9")
    with pytest.raises(PolicyFormatError, match="must be a list of positive times"):
        PolicyAgent.load(folder)


def test_an_edited_lookahead_of_a_version_1_policy_is_refused(tmp_path):
    folder = _saved_policy(tmp_path, obs_version=1, obs_dim=26)  # 2 UAVs, K = 3
    assert PolicyAgent.load(folder).obs_dim == 26
    _edit_meta(folder, terrain_lookahead_s=[3.0, 9.0])
    with pytest.raises(PolicyFormatError, match=r"no fleet gives obs_version 1 observations of the 26 values"):
        PolicyAgent.load(folder)
