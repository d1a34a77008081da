"""Expert demonstrations (``skyrelay demos``): the experts, the config, the dataset format and
its loader, resumption after SIGKILL, failures, the Minari export and the Ray backend.

Everything runs on ``configs/demos_tiny.yaml``: two scenarios of N = 4 steps with 2 UAVs (the
paper's, cut short, and one sampled draw) and the receding-horizon expert with a 2-step window
(about 10 s per scenario on 2 cores). Solves there end by their gap, not their time limit, so
two generations must give the same dataset.
"""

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

from agents.demos.generate import GenerationSpec, generate, record_episode, run_task
from agents.demos.config import DemosConfigError, load_demos_config
from agents.suites import ScenarioTask, build_scenario
from agents.demos.data import DemoDataset, episode_transitions
from agents.demos.format import DATASET_MANIFEST, DatasetError, read_shard, write_shard
from baselines.experts import (
    Expert,
    ExpertConfig,
    ExpertError,
    ExpertState,
    FullHorizonExpert,
    RecedingHorizonExpert,
    make_expert,
)

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "configs" / "demos_tiny.yaml"


@pytest.fixture(scope="module")
def tiny_cfg():
    return load_demos_config(TINY)


@pytest.fixture(scope="module")
def tiny_run(tiny_cfg, tmp_path_factory):
    out = tmp_path_factory.mktemp("demos") / "tiny"
    summary = generate(tiny_cfg, out, progress=False)
    return out, summary


def _paper_task(cfg) -> ScenarioTask:
    return next(t for t in cfg.tasks() if t.source == "file")


def _canonical(root: Path) -> list[dict]:
    return sorted(DemoDataset.open(root).entries, key=lambda e: e["key"])


# ------------------------------------------------------------------------------ config


def test_config_validation_and_digest(tmp_path, tiny_cfg):
    assert [t.key for t in tiny_cfg.tasks()] == ["tiny-000000", "file-paper_short"]
    load_demos_config(ROOT / "configs" / "demos.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"scenarios": {"sampled": [{"seeds": {"start": 5, "stop": 2}}]},
                                   "expert": {"horizon_steps": 2, "execute_steps": 3}, "wokers": 2}))
    with pytest.raises(DemosConfigError) as ei:
        load_demos_config(bad)
    msg = str(ei.value)
    assert "stop (2) must be above start (5)" in msg and "execute_steps" in msg and "wokers" in msg
    bad.write_text(yaml.safe_dump({"scenarios": {"sampled": [{"seeds": [1], "sampler": {"n_uav": 2}}]}}))
    with pytest.raises(DemosConfigError, match="n_uav"):
        load_demos_config(bad)
    bad.write_text(yaml.safe_dump({"scenarios": {"files": [{"path": "nope.yaml"}]}}))
    with pytest.raises(DemosConfigError, match="nope.yaml"):
        load_demos_config(bad)
    bad.write_text(yaml.safe_dump({"scenarios": {"files": [{"path": str(TINY.parent / "paper.yaml")}] * 2}}))
    with pytest.raises(DemosConfigError, match="duplicate"):
        load_demos_config(bad)
    # a sampled block with a template file and a seed range
    ranged = tmp_path / "ranged.yaml"
    ranged.write_text(yaml.safe_dump({"scenarios": {"sampled": [{
        "name": "r", "seeds": {"start": 3, "stop": 5}, "template": str(TINY.parent / "paper.yaml"),
        "overrides": {"time": {"horizon_s": 12.0}}, "sampler": {"n_uavs": 2, "terrains": ["N55W003_lothian"]}}]}}))
    tasks = load_demos_config(ranged).tasks()
    assert [t.key for t in tasks] == ["r-000003", "r-000004"]
    sc = build_scenario(tasks[0])
    assert (sc.n_uavs, sc.n_steps, sc.terrain.dem) == (2, 4, "embedded:N55W003_lothian")
    assert sc.to_dict() == build_scenario(tasks[0]).to_dict() != build_scenario(tasks[1]).to_dict()
    # the digest ignores seeds, workers and backend, not the expert
    data = yaml.safe_load(TINY.read_text())
    p = TINY.parent / ".test_digest.yaml"
    try:
        p.write_text(yaml.safe_dump({**data, "workers": 2, "backend": "ray",
                                     "scenarios": {**data["scenarios"], "sampled": [{**data["scenarios"]["sampled"][0], "seeds": [0, 1]}]}}))
        assert load_demos_config(p).digest() == tiny_cfg.digest()
        p.write_text(yaml.safe_dump({**data, "expert": {**data["expert"], "horizon_steps": 3}}))
        assert load_demos_config(p).digest() != tiny_cfg.digest()
    finally:
        p.unlink(missing_ok=True)


# ------------------------------------------------------------------------------ experts


def test_receding_expert_labels_an_environment_state(tiny_cfg):
    from envs.mission.world import World
    from envs.relay_env import RelayEnv

    world = World(build_scenario(_paper_task(tiny_cfg)))
    expert = make_expert(tiny_cfg.expert, tiny_cfg.source_dir)
    assert isinstance(expert, RecedingHorizonExpert) and isinstance(expert, Expert) and expert.horizon_steps == 2
    env = RelayEnv(world)
    _, infos = env.reset(seed=0)
    env.step({a: np.array([0.5, 0.0, 0.0]) for a in env.possible_agents})
    _, _, _, _, infos = env.step({a: np.array([0.5, 0.1, 0.0]) for a in env.possible_agents})
    state = ExpertState.from_info(infos["uav_0"])
    assert state.step == 2 and state.v_prev_mps is not None
    lab = expert.label(world, state)
    assert lab.action.shape == (2, 3) and np.all(np.abs(lab.actions) <= 1.0)
    assert lab.plan.step_offset == 2 and lab.record.window_steps == 2 and lab.record.n_steps == 1
    assert np.array_equal(lab.plan.positions_m[0], state.positions_m)
    assert lab.record.seconds > 0 and lab.record.iterations >= 1
    with pytest.raises(ExpertError, match="not a mission step"):
        expert.label(world, ExpertState(state.positions_m, None, world.scenario.n_steps))


def _assert_return_is_plan_score(data) -> None:
    from envs.mission.evaluate import score
    from envs.mission.world import World
    from envs.scenario.model import scenario_from_dict

    a, m = data.arrays, data.meta
    world = World(scenario_from_dict(yaml.safe_load(m["scenario_yaml"])))
    s = score(world, a["plan_positions_m"], a["plan_velocities_mps"], r_con_m=a["plan_r_con_m"])
    ret = float(np.sum(a["reward"][:, 0]))
    assert ret == pytest.approx(-(s.J_itm + s.penalty_total), rel=1e-9, abs=1e-9)
    assert np.all(a["reward"] == a["reward"][:, :1])  # the team reward, per agent
    assert m["score"]["J_itm"] == pytest.approx(s.J_itm, rel=1e-12, abs=1e-12)


def test_full_horizon_expert_episode(tiny_cfg):
    cfg = tiny_cfg.expert.model_copy(update={"kind": "full_horizon"})
    spec = GenerationSpec(cfg, tiny_cfg.expert.planner_settings(tiny_cfg.source_dir))
    assert isinstance(make_expert(cfg, settings=spec.planner), FullHorizonExpert)
    data = record_episode(_paper_task(tiny_cfg), spec)
    m = data.meta
    assert m["expert"]["kind"] == "full_horizon" and m["expert"]["labels"] == 1
    assert m["expert"]["status"] in ("converged", "not_converged") and m["expert"]["iterations"] >= 1
    assert data.arrays["label_window_steps"].tolist() == [4]
    _assert_return_is_plan_score(data)


# ------------------------------------------------------------------------------ the dataset


def test_tiny_config_generates_reloads_and_round_trips(tiny_run, tmp_path):
    out, summary = tiny_run
    assert summary.ok == 2 and summary.failed == 0 and summary.transitions == 2 * 4 * 2
    assert "2 ok, 0 failed" in summary.line()
    ds = DemoDataset.open(out)
    assert ds.keys == ["file-paper_short", "tiny-000000"] and not ds.failed
    total = 0
    for entry in ds.episodes:
        data = ds.load(entry["key"])  # checks the digest recorded before the shard was written
        a, m = data.arrays, data.meta
        t, n = m["steps_flown"], m["n_uavs"]
        assert m["obs_version"] == entry["obs_version"] == 2 and m["terrain_lookahead_s"] == [3.0, 9.0, 27.0]
        assert a["obs"].shape == (t + 1, n, 51) and a["obs"].dtype == np.float32
        assert a["action"].shape == (t, n, 3) and a["action"].dtype == np.float64
        assert a["state"].shape[0] == t + 1 and a["margin_db"].shape == (t + 1, 2 * (n + 1))
        assert a["violations"].shape == (t + 1, n, len(m["violation_kinds"]))
        assert np.array_equal(a["action"], a["plan_actions"][:t]) and a["truncated"][-1].all()
        assert m["obs_layout"]["fleet_size"] == [50, 51] and entry["terrain"] == m["terrain"]
        assert set(m["timings"]) >= {"expert_s", "label_seconds"} and len(m["timings"]["label_seconds"]) == 4
        # write and read again: every array (dtype, shape, bytes) and the metadata come back
        copy = read_shard(write_shard(tmp_path / f"{entry['key']}.npz", data))
        assert copy.meta == m and sorted(copy.arrays) == sorted(a)
        for k in a:
            assert copy.arrays[k].dtype == a[k].dtype and np.array_equal(copy.arrays[k], a[k], equal_nan=True)
        assert copy.digest() == entry["digest"]
        _assert_return_is_plan_score(data)
        total += t * n
    tr = ds.transitions()
    assert len(tr) == total and tr.obs.shape == (total, 51) and tr.keys == tuple(ds.keys) and tr.obs_version == 2
    first = episode_transitions(ds.load(ds.keys[0]))
    assert np.array_equal(tr.next_obs[: len(first)], first.next_obs) and tr.agent[:4].tolist() == [0, 1, 0, 1]
    tt = ds.transitions(torch=True)
    assert tt["obs"].shape == (total, 51) and np.array_equal(tt["reward"].numpy(), tr.reward)


def test_filter_and_split_by_scenario(tiny_run):
    ds = DemoDataset.open(tiny_run[0])
    assert len(ds.filter(n_uavs=2)) == 2 and len(ds.filter(n_uavs=[3, 4])) == 0
    assert len(ds.filter(terrain="N55W003_lothian", source="file")) == 1
    assert len(ds.filter(expert_status=["converged", "not_converged"])) == 2
    train, val = ds.split(val_fraction=0.5, seed=0)
    assert len(train) == 1 and len(val) == 1 and set(train.keys).isdisjoint(val.keys)
    assert ds.split(0.5, seed=0)[1].keys == val.keys  # deterministic
    assert len(ds.split(0.0)[1]) == 0
    with pytest.raises(KeyError):
        ds.load("nope")


def test_a_shard_that_differs_from_the_manifest_is_refused(tiny_run, tmp_path):
    import shutil

    root = tmp_path / "copy"
    shutil.copytree(tiny_run[0], root)
    ds = DemoDataset.open(root)
    key = ds.keys[0]
    data = ds.load(key)
    data.arrays["reward"] = data.arrays["reward"] + 1.0
    write_shard(root / ds.episodes[0]["shard"], data)
    with pytest.raises(DatasetError, match="digest"):
        ds.load(key)
    (root / ds.episodes[1]["shard"]).write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(DatasetError, match="corrupt or truncated"):
        ds.load(ds.keys[1])


# ------------------------------------------------------------------------------ resumption


def test_sigkill_after_the_first_shard_resumes_to_the_same_manifest(tiny_run, tmp_path):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "agents.cli", "demos", str(TINY), "--out", str(out), "--no-progress"]
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    manifest = out / DATASET_MANIFEST
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if manifest.exists() and manifest.read_bytes().count(b"\n") >= 1:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert manifest.read_bytes().count(b"\n") == 1, "the run should have been killed in its second scenario"
    # what a kill can also leave: a half-written shard under its temporary name, a cut-off line
    (out / "episodes" / ".file-paper_short.npz-x.tmp").write_bytes(b"partial")
    with open(manifest, "ab") as fh:
        fh.write(b'{"key": "file-paper_sh')
    done = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert "1 ok, 0 failed, 1 already done of 2" in done.stdout
    assert manifest.read_bytes() == (tiny_run[0] / DATASET_MANIFEST).read_bytes()
    assert not list((out / "episodes").glob(".*.tmp"))
    # a third run has nothing left to do
    again = generate(load_demos_config(TINY), out, progress=False)
    assert (again.ok, again.failed, again.skipped) == (0, 0, 2)


def test_extending_a_dataset_whose_scenarios_this_code_would_not_draw_is_refused(tiny_run, tiny_cfg, tmp_path,
                                                                                   monkeypatch):
    """The config digest does not cover the sampler's code: a sampled episode's stored scenario
    that a fresh draw of its key no longer gives (here: the draw altered, as after a change of
    the sampler or the TIN) stops the run before anything is written."""
    import shutil

    import agents.demos.generate as gen

    root = tmp_path / "copy"
    shutil.copytree(tiny_run[0], root)
    lines = [json.loads(x) for x in (root / DATASET_MANIFEST).read_text().splitlines()]
    sampled = next(e for e in lines if e["source"] == "sampled")
    paper = next(e for e in lines if e["source"] == "file")
    (root / paper["shard"]).unlink()  # so that there is something left to do
    # the intact dataset resumes (the check passes on the stored scenario) ...
    with pytest.warns(UserWarning, match="shard missing; generating episode file-paper_short again"):
        assert generate(tiny_cfg, root, progress=False, limit=0).skipped == 1

    class Drawn:
        def __init__(self, sc):
            self.sc = sc

        def to_yaml(self) -> str:
            return self.sc.to_yaml() + "# drawn by other code\n"

    real = gen.build_scenario
    monkeypatch.setattr(gen, "build_scenario", lambda task: Drawn(real(task)))
    before = (root / DATASET_MANIFEST).read_bytes()
    with pytest.warns(UserWarning, match="shard missing"), \
            pytest.raises(DatasetError, match=f"episode '{sampled['key']}' was generated from another scenario"):
        generate(tiny_cfg, root, progress=False)
    assert (root / DATASET_MANIFEST).read_bytes() == before and not (root / paper["shard"]).exists()


# ------------------------------------------------------------------------------ failures


def _failing_config(tmp_path: Path) -> Path:
    data = yaml.safe_load(TINY.read_text())
    paper = data["scenarios"]["files"][0]
    broken = {**paper, "name": "broken", "overrides": {**paper["overrides"], "time": {"dt_s": -3.0}}}
    data["scenarios"] = {"files": [{**paper, "path": str(TINY.parent / "paper.yaml")},
                                   {**broken, "path": str(TINY.parent / "paper.yaml")}]}
    data["expert"]["planner"] = str(TINY.parent / "planner.yaml")
    p = tmp_path / "failing.yaml"
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_failing_scenario_is_recorded_not_fatal(tmp_path, monkeypatch, capsys):
    import baselines.experts as experts
    from agents.cli import main
    from baselines.planner import NoPlanError

    calls = []

    def no_plan(world, *args, **kwargs):
        calls.append(world.scenario.name)
        raise NoPlanError("no plan: iteration 0: the solver returned 'infeasible'", [])

    monkeypatch.setattr(experts, "replan", no_plan)
    cfg = load_demos_config(_failing_config(tmp_path))
    out = tmp_path / "out"
    s = generate(cfg, out, progress=False)
    assert (s.ok, s.failed) == (0, 2) and calls == ["paper"]
    by_key = {e["key"]: e for e in DemoDataset.open(out).failed}
    assert by_key["file-paper_short"]["stage"] == "expert"
    assert "ExpertError: no plan from mission step 0" in by_key["file-paper_short"]["reason"]
    assert by_key["file-broken"]["stage"] == "scenario" and "dt_s" in by_key["file-broken"]["reason"]
    assert not list((out / "episodes").iterdir())
    # not retried unless asked
    s = generate(cfg, out, progress=False)
    assert (s.ok, s.failed, s.skipped) == (0, 0, 2) and calls == ["paper"]
    rc = main(["demos", str(_failing_config(tmp_path)), "--out", str(out), "--retry-failed", "--no-progress"])
    assert rc == 1 and calls == ["paper", "paper"]
    err = capsys.readouterr()
    assert "failed: file-broken: " in err.err and "0 ok, 2 failed, 0 already done of 2" in err.out
    assert len((out / DATASET_MANIFEST).read_text().splitlines()) == 4  # the latest line per key wins
    assert len(DemoDataset.open(out).failed) == 2
    part = generate(cfg, tmp_path / "limited", progress=False, limit=1)
    assert (part.ok + part.failed, part.n_tasks) == (1, 2)


def test_process_pool_records_failures_of_its_workers(tmp_path):
    data = yaml.safe_load(_failing_config(tmp_path).read_text())
    broken = data["scenarios"]["files"][1]
    data["scenarios"]["files"] = [broken, {**broken, "name": "broken2"}]
    p = tmp_path / "pool.yaml"
    p.write_text(yaml.safe_dump(data))
    s = generate(load_demos_config(p), tmp_path / "pool", workers=2, progress=False)
    assert (s.ok, s.failed) == (0, 2)
    assert {e["stage"] for e in DemoDataset.open(tmp_path / "pool").failed} == {"scenario"}


def test_cli_user_errors(tmp_path, tiny_run, capsys):
    from agents.cli import build_parser, main
    from agents.cli.demos import run

    args = build_parser().parse_args(["demos", str(TINY), "--out", "x", "--workers", "2", "--backend", "ray"])
    assert args.func is run and args.workers == 2 and args.backend == "ray" and not args.retry_failed
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenarios: {files: []}\n")
    assert main(["demos", str(bad), "--out", str(tmp_path / "o")]) == 2
    assert "name at least one" in capsys.readouterr().err
    other = tmp_path / "other.yaml"
    data = yaml.safe_load(TINY.read_text())
    data["expert"]["horizon_steps"] = 3
    data["expert"]["planner"] = str(TINY.parent / "planner.yaml")
    data["scenarios"]["files"][0]["path"] = str(TINY.parent / "paper.yaml")
    other.write_text(yaml.safe_dump(data))
    assert main(["demos", str(other), "--out", str(tiny_run[0]), "--no-progress"]) == 2
    assert "another config" in capsys.readouterr().err


# ------------------------------------------------------------------------------ interoperability


def test_minari_export_loads(tiny_run, tmp_path, monkeypatch):
    pytest.importorskip("minari", reason="the Minari export needs the demos extra (pip install -e '.[demos]')")
    pytest.importorskip("h5py", reason="Minari's storage needs h5py (the demos extra)")
    import minari

    from agents.demos.minari_export import export_minari

    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path / "minari"))
    ds = DemoDataset.open(tiny_run[0])
    export_minari(ds, "skyrelay/tiny-demos-v0")
    m = minari.load_dataset("skyrelay/tiny-demos-v0")
    assert m.total_episodes == 2 and m.total_steps == 8
    for ep, data in zip(m.iterate_episodes(), ds):
        a = data.arrays
        assert np.array_equal(ep.observations, a["obs"].reshape(5, 102))
        assert np.array_equal(ep.actions, a["action"].reshape(4, 6).astype(np.float32))
        assert np.array_equal(ep.rewards, a["reward"][:, 0]) and ep.truncations[-1]
        assert np.array_equal(ep.infos["positions_m"], a["positions_m"])
    assert m.observation_space.shape == (102,) and m.action_space.shape == (6,)
    with pytest.raises(ValueError, match="already exists"):
        export_minari(ds, "skyrelay/tiny-demos-v0")
    export_minari(ds, "skyrelay/tiny-demos-v0", overwrite=True)


def test_ray_backend_matches_the_process_pool(tiny_run, tmp_path, tiny_cfg):
    try:
        import ray  # noqa: F401
    except ImportError:
        pytest.skip("the Ray backend needs the ray extra (pip install -e '.[ray]'); not installed")
    out = tmp_path / "ray"
    ray_cfg = tiny_cfg.model_copy(update={"ray": tiny_cfg.ray.model_copy(update={"address": "local"})})
    s = generate(ray_cfg, out, backend="ray", workers=2, progress=False)
    assert (s.ok, s.failed) == (2, 0)
    assert _canonical(out) == _canonical(tiny_run[0])


def test_run_task_turns_errors_into_entries(tiny_cfg):
    task = _paper_task(tiny_cfg)
    bad = ScenarioTask(task.key, "file", 0, {**task.scenario, "time": {"dt_s": 0.0, "horizon_s": 12.0}}, {}, None)
    res = run_task(bad, GenerationSpec.of(tiny_cfg))
    assert res.data is None and res.entry["status"] == "failed" and res.entry["stage"] == "scenario"
    assert json.loads(json.dumps(res.entry)) == res.entry
    with pytest.raises(ValueError):
        ExpertConfig(horizon_steps=2, execute_steps=3)


@pytest.mark.slow
def test_process_pool_resubmits_the_tasks_of_a_killed_worker(tiny_run, tmp_path):
    import multiprocessing
    import threading

    killed: list[int] = []

    def kill_one_worker() -> None:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not killed:
            kids = [p for p in multiprocessing.active_children() if p.pid is not None]
            if len(kids) >= 2:
                time.sleep(5.0)  # both workers are busy with a scenario by now
                os.kill(kids[0].pid, signal.SIGKILL)
                killed.append(kids[0].pid)
            time.sleep(0.1)

    t = threading.Thread(target=kill_one_worker, daemon=True)
    t.start()
    s = generate(load_demos_config(TINY), tmp_path / "pool", workers=2, progress=False)
    t.join()
    assert killed and (s.ok, s.failed) == (2, 0)
    assert _canonical(tmp_path / "pool") == _canonical(tiny_run[0])


def test_interleave_blocks_round_robin_keeps_each_blocks_order():
    from agents.demos.generate import interleave_blocks
    from agents.suites import ScenarioTask

    def t(key, source="sampled"):
        return ScenarioTask(key=key, source=source, seed=0, scenario=None, overrides={}, sampler=None)

    tasks = [t("a-000000"), t("a-000001"), t("a-000002"), t("b-000010"), t("file-paper", "file"),
             t("file-other", "file")]
    keys = [x.key for x in interleave_blocks(tasks)]
    assert keys == ["a-000000", "b-000010", "file-paper", "file-other", "a-000001", "a-000002"]
    assert interleave_blocks([]) == []
