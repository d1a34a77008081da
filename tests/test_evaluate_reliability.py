"""skyrelay evaluate on bad input, damaged caches and concurrent runs: a cache entry that is damaged
or does not replay is recomputed, a second run on one --out or --cache is refused, a held-out
scenario a checkpoint was trained on is refused (or marked with --allow-overlap), --methods that
names nothing is refused, and a method whose every run failed says so.

The tiny suite (configs/heldout_tiny.yaml) with cheap methods only: the planner and the expert are
replaced by stand-ins flying the straight-line heuristic's trajectory, so no MILP is solved here."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import textwrap
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import yaml
from test_evaluate_cmd import CONFIGS, TINY, _make_checkpoint, _tiny_config

import agents.evaluate.methods as em
from agents import cli
from agents.evaluate.config import (
    EvaluationError,
    MethodSpec,
    check_disjoint,
    checkpoint_overlaps,
    load_heldout_config,
    scenario_sha256,
)
from agents.evaluate.methods import REPLAY_TOL_M, MethodContext
from envs.core.fileio import FolderLock
from agents.suites import build_scenario
from baselines.heuristics import StraightLineRelayPolicy, run_episode
from baselines.planner import NoPlanError
from envs.core.chain import n_directed_hops
from envs.mission.world import World
from envs.scenario.model import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def tiny():
    """The tiny suite, its paper_short world and a straight-line flight of it (positions (N+1, n_p, 3)
    and velocities (N, n_p, 3)) that the environment replays exactly."""
    cfg = load_heldout_config(TINY)
    task = cfg.tasks()[1]
    world = World(build_scenario(task))
    res = run_episode(em.make_env(world), StraightLineRelayPolicy(), seed=task.seed)
    p, v = np.array(res.trajectory.positions_m), np.array(res.trajectory.velocities_mps)
    assert p.shape[0] == world.scenario.n_steps + 1
    return SimpleNamespace(cfg=cfg, task=task, world=world, positions=p, velocities=v)


def _fake_rollout(tiny, calls: list[int]):
    """A stand-in for :func:`baselines.experts.rollout`: the straight-line flight as an expert rollout."""
    n, n_p = tiny.world.scenario.n_steps, tiny.world.scenario.n_uavs

    def rollout(expert, world):
        calls.append(1)
        return SimpleNamespace(velocities_mps=tiny.velocities.copy(), positions_m=tiny.positions.copy(),
                               r_con_m=np.full((n_directed_hops(n_p), n), 4100.0),
                               labels=[SimpleNamespace(seconds=0.01)] * n,
                               status=SimpleNamespace(as_dict=lambda: {"termination": "converged"}))

    return rollout


@pytest.fixture
def receding(tiny, monkeypatch, tmp_path):
    """A cache folder holding a genuine rollout entry; ``calls`` counts the expert's rollouts."""
    calls: list[int] = []
    monkeypatch.setattr(em, "make_expert", lambda *a, **k: object())
    monkeypatch.setattr(em, "rollout", _fake_rollout(tiny, calls))
    cache = tmp_path / "cache"
    out, hit = em.cached_receding(tiny.world, tiny.cfg, cache)
    assert not hit and calls == [1]
    entry = cache / (em.receding_cache_key(tiny.world, tiny.cfg) + ".npz")
    assert entry.is_file()
    return SimpleNamespace(cache=cache, entry=entry, calls=calls)


def _ctx(tiny, cache: Path) -> MethodContext:
    return MethodContext(config=tiny.cfg, world=tiny.world, reset_seed=tiny.task.seed, cache_dir=cache)


# --------------------------------------------------------------------------------------------
# Caches
# --------------------------------------------------------------------------------------------


def test_a_truncated_or_misshapen_rollout_entry_is_a_miss_with_one_warning(tiny, receding):
    data = receding.entry.read_bytes()
    receding.entry.write_bytes(data[: len(data) // 2])  # truncated: a BadZipFile to np.load
    with pytest.warns(UserWarning, match=r"cache entry .*receding-.*\.npz is damaged \(BadZipFile") as rec:
        out, hit = em.cached_receding(tiny.world, tiny.cfg, receding.cache)
    assert not hit and len(receding.calls) == 2
    assert len(rec) == 1 and "\n" not in str(rec[0].message)
    assert em.cached_receding(tiny.world, tiny.cfg, receding.cache)[1]  # replaced by a whole entry
    with np.load(receding.entry) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["velocities_mps"] = arrays["velocities_mps"][:-1]  # readable, but not this scenario's steps
    np.savez(receding.entry, **arrays)
    with pytest.warns(UserWarning, match=r"is damaged \(velocities_mps: shape"):
        assert not em.cached_receding(tiny.world, tiny.cfg, receding.cache)[1]
    assert len(receding.calls) == 3


def test_a_damaged_plan_entry_is_a_miss_with_one_warning(tiny, tmp_path, monkeypatch):
    settings = tiny.cfg.planner.planner_settings(tiny.cfg.source_dir)
    entry = tmp_path / "cache" / em.planner_cache_key(tiny.world, settings)
    entry.mkdir(parents=True)
    (entry / "plan.json").write_text('{"format": "skyrelay-plan"')  # cut short
    (entry / "plan.npz").write_bytes(b"PK\x03\x04 not a whole zip")
    calls: list[int] = []

    def no_plan(world, s):
        calls.append(1)
        raise NoPlanError("stand-in planner", [])

    monkeypatch.setattr(em, "plan", no_plan)
    with pytest.warns(UserWarning, match=r"cache entry .*plan-.* is damaged .*: solving again") as rec:
        with pytest.raises(NoPlanError, match="stand-in"):
            em.cached_plan(tiny.world, settings, tmp_path / "cache")
    assert calls == [1] and len(rec) == 1


def test_a_rollout_entry_whose_replay_misses_its_positions_is_recomputed(tiny, receding, recwarn):
    spec = MethodSpec(name="receding", kind="receding")
    genuine = em.run_method(spec, _ctx(tiny, receding.cache))[0]
    assert genuine.meta["cache_hit"] is True and genuine.meta["replay_error_m"] <= REPLAY_TOL_M
    assert not [w for w in recwarn if "cache entry" in str(w.message)] and len(receding.calls) == 1
    with np.load(receding.entry) as z:
        arrays = {k: np.array(z[k]) for k in z.files}
    arrays["positions_m"] = arrays["positions_m"] + np.array([80.0, 0.0, 0.0])  # the shifted positions
    np.savez(receding.entry, **arrays)
    with pytest.warns(UserWarning, match=r"misses its own positions by 80 m"):
        run = em.run_method(spec, _ctx(tiny, receding.cache))[0]
    assert len(receding.calls) == 2 and run.meta["cache_hit"] is False
    assert run.meta["replay_error_m"] <= REPLAY_TOL_M
    with np.load(receding.entry) as z:
        np.testing.assert_array_equal(z["positions_m"], tiny.positions)  # the entry was replaced


def test_a_plan_entry_whose_replay_misses_its_positions_is_solved_again(tiny, tmp_path, monkeypatch):
    sc = tiny.world.scenario
    names = [f"uav_{k}" for k in range(sc.n_uavs)]
    a = em.actions_from_velocities(tiny.velocities, sc.uav_array("v_max_mps"))
    actions = [{names[k]: a[i, k].copy() for k in range(sc.n_uavs)} for i in range(a.shape[0])]
    calls: list[bool] = []

    def cached_plan(world, settings, cache_dir, *, refresh=False):
        calls.append(refresh)
        shift = 0.0 if refresh else 80.0   # the entry in the cache is shifted; a fresh solve is not
        plan = SimpleNamespace(r_con_m=None, positions_m=tiny.positions + shift, to_actions=lambda s: actions,
                               total_time_s=2.0, termination="converged", converged=True, j_itm=0.0,
                               itm_chain_steps=0)
        return plan, not refresh

    monkeypatch.setattr(em, "cached_plan", cached_plan)
    with pytest.warns(UserWarning, match=r"cache entry plan-.*misses its own positions by 80 m"):
        run = em.run_method(MethodSpec(name="planner", kind="planner"), _ctx(tiny, tmp_path))[0]
    assert calls == [False, True]
    assert run.meta["cache_hit"] is False and run.meta["replay_error_m"] <= REPLAY_TOL_M


# --------------------------------------------------------------------------------------------
# Locks
# --------------------------------------------------------------------------------------------


def _hold(lock_file: Path):
    """A process holding :class:`FolderLock` on ``lock_file`` until its stdin closes."""
    code = textwrap.dedent(f"""
        import sys
        from envs.core.fileio import FolderLock
        with FolderLock({str(lock_file)!r}, message="held"):
            print("locked", flush=True)
            sys.stdin.read()
    """)
    proc = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            cwd=ROOT, env={"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"})
    assert proc.stdout.readline().strip() == "locked"
    return proc


def test_a_second_run_on_one_out_or_cache_is_refused_naming_the_holder(tmp_path, capsys):
    cfg = _tiny_config(tmp_path, [{"name": "hover", "kind": "hover"}, {"name": "receding", "kind": "receding"}])
    out, cache = tmp_path / "out", tmp_path / "cache"
    base = ["evaluate", str(cfg), "--out", str(out), "--cache", str(cache), "--no-progress", "--max-scenarios", "1"]
    holder = _hold(tmp_path / ".out.lock")
    try:
        assert cli.main([*base, "--methods", "hover"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"skyrelay: error: --out {out}: another run (pid {holder.pid}) is writing it; wait for it "
                       f"to end or choose another folder"]
        assert not out.exists()
    finally:
        holder.communicate("")
    holder = _hold(cache / ".lock")
    try:
        assert cli.main([*base, "--methods", "receding"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == [f"skyrelay: error: --cache {cache}: another skyrelay evaluate run is using this folder "
                       f"(pid {holder.pid})"]
        assert not out.exists() and [p.name for p in cache.iterdir()] == [".lock"]   # nothing computed
        assert cli.main([*base, "--methods", "hover"]) == 0   # hover does not use the cache
    finally:
        holder.communicate("")
    assert cli.main([*base, "--methods", "hover"]) == 0   # the locks are released with their holders


def test_folder_lock_is_released_and_names_its_holder(tmp_path):
    with FolderLock(tmp_path / "d" / ".lock", message="busy", error=EvaluationError):
        with pytest.raises(EvaluationError, match=r"^busy \(pid \d+\)$"):
            FolderLock(tmp_path / "d" / ".lock", message="busy", error=EvaluationError).acquire()
    with FolderLock(tmp_path / "d" / ".lock", message="busy"):
        pass


# --------------------------------------------------------------------------------------------
# The held-out check
# --------------------------------------------------------------------------------------------


def _trained_on(ck: Path, entries: list[dict]) -> None:
    meta = json.loads((ck / "policy.json").read_text())
    (ck / "policy.json").write_text(json.dumps({**meta, "train_scenarios": entries}))


def _csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_a_checkpoint_trained_on_a_held_out_scenario_is_refused_unless_allowed(tiny, tmp_path, capsys):
    sha = scenario_sha256(tiny.world.scenario)
    ck = _make_checkpoint(tmp_path / "bc_s0", tiny.world, seed=0)
    _trained_on(ck, [{"key": "mixed-000000", "seed": 0, "source": "sampled", "scenario_sha256": "0" * 64},
                     {"key": "file-paper_short", "source": "file", "seed": 0, "scenario_sha256": sha}])
    cfg = _tiny_config(tmp_path, [{"name": "hover", "kind": "hover"}, {"name": "bc", "kind": "policy",
                                                                        "checkpoint": str(ck)}])
    out = tmp_path / "out"
    base = ["evaluate", str(cfg), "--out", str(out), "--cache", str(tmp_path / "cache"), "--no-progress"]
    assert cli.main(base) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skyrelay: error: held-out scenario file-paper_short is one "
                                               f"checkpoint {ck} was trained on (sha256 {sha[:12]}")
    assert "--allow-overlap" in err[0] and not out.exists()
    # allowed: evaluated, and the rows of that checkpoint on that scenario are marked
    assert cli.main([*base, "--allow-overlap"]) == 0
    printed = capsys.readouterr().out
    assert "train_scenarios of 1 checkpoint(s): 1 overlap(s) (allowed by --allow-overlap" in printed
    rows = {(r["scenario"], r["method"]): r for r in _csv(out / "per_scenario.csv")}
    assert rows[("file-paper_short", "bc")]["overlap"] == "trained on by bc_s0"
    assert rows[("tiny-001002", "bc")]["overlap"] == "" and rows[("file-paper_short", "hover")]["overlap"] == ""
    table = (out / "table.md").read_text()
    assert "| bc † (1 run(s) on training scenarios) |" in table and "| hover |" in table
    assert "evaluated with --allow-overlap" in table
    assert json.loads((out / "evaluation.json").read_text())["disjoint"] == {
        "ok": False, "allowed": True, "lines": json.loads((out / "evaluation.json").read_text())["disjoint"]["lines"]}


def test_a_held_out_seed_in_a_training_config_is_refused_for_learned_methods(tiny, tmp_path, capsys):
    ck = _make_checkpoint(tmp_path / "bc_s0", tiny.world, seed=0)
    demos = tmp_path / "demos_x.yaml"
    demos.write_text(yaml.safe_dump({"scenarios": {"sampled": [{"name": "a", "seeds": {"start": 1000, "stop": 1005}}]}}))
    data = yaml.safe_load(_tiny_config(tmp_path, [{"name": "hover", "kind": "hover"},
                                                  {"name": "bc", "kind": "policy", "checkpoint": str(ck)}]).read_text())
    data["training_configs"] = [str(demos)]
    cfg = tmp_path / "heldout_seed.yaml"
    cfg.write_text(yaml.safe_dump(data))
    base = ["evaluate", str(cfg), "--out", str(tmp_path / "out"), "--no-progress", "--max-scenarios", "1"]
    assert cli.main(base) == 2
    err = capsys.readouterr().err.strip()
    assert f"held-out scenario tiny-001002 uses sampler seed 1002, which training config {demos} names" in err
    # the heuristics alone are not trained: the overlap is reported, not refused
    assert cli.main([*base, "--methods", "hover"]) == 0
    assert "1 overlap(s)" in capsys.readouterr().out


def test_checkpoint_overlaps_reads_scenario_files_named_by_path(tmp_path):
    paper = load_scenario(CONFIGS / "paper.yaml")
    ck = tmp_path / "runs" / "ppo_s0"
    ck.mkdir(parents=True)
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "paper.yaml").write_text((CONFIGS / "paper.yaml").read_text())
    scen = {"file-paper": paper, "broken": None}
    for path in (str(CONFIGS / "paper.yaml"), "configs/paper.yaml"):   # absolute; relative to a parent of ck
        overlaps, notes = checkpoint_overlaps(scen, {ck: {"train_scenarios": [
            {"scenario_name": "paper", "source": "file", "path": path}]}})
        assert [(k, c) for k, c, _ in overlaps] == [("file-paper", ck)] and not notes, path
    overlaps, notes = checkpoint_overlaps(scen, {ck: {"train_scenarios": [{"source": "file", "path": "gone.yaml"},
                                                                         "tiny-000000"]}})
    assert not overlaps and notes == ["checkpoint ppo_s0: train_scenarios[0]: scenario file gone.yaml not found or "
                                      "unreadable, not compared"]


def test_training_configs_searched_in_a_folder_say_which_folder_and_how_many(tmp_path):
    lone = tmp_path / "suite"
    lone.mkdir()
    cfg = yaml.safe_load(_tiny_config(tmp_path, [{"name": "hover", "kind": "hover"}]).read_text())
    del cfg["training_configs"]
    (lone / "heldout.yaml").write_text(yaml.safe_dump(cfg))
    lines = check_disjoint(load_heldout_config(lone / "heldout.yaml")).lines()
    assert lines[0].startswith(f"held-out seeds (1, 1002..1002) against 0 training config(s) found in {lone} (none)")
    assert lines[1].startswith(f"  note: no training config in {lone} matches demos*.yaml, *train*.yaml")
    shipped = check_disjoint(load_heldout_config(TINY)).lines()[0]
    n = len(check_disjoint(load_heldout_config(TINY)).checked)
    assert f"against {n} training config(s) found in {CONFIGS} (" in shipped and n >= 3


# --------------------------------------------------------------------------------------------
# --methods and failed methods
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("methods, needle", [
    ("", "--methods names no method; known: planner, receding, straight_line, hover, random"),
    (" , ", "--methods names no method; known: planner, receding, straight_line, hover, random"),
    ("hover,bogus", "--methods: unknown method(s) bogus; known: planner, receding, straight_line, hover, random"),
])
def test_methods_naming_nothing_or_an_unknown_method_exit_2(tmp_path, capsys, methods, needle):
    out = tmp_path / "out"
    assert cli.main(["evaluate", str(TINY), "--out", str(out), "--methods", methods, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0] == f"skyrelay: error: {needle}" and not out.exists()


def test_a_method_whose_every_run_fails_says_so_and_the_exit_code_is_1(tiny, tmp_path, capsys):
    env = em.make_env(tiny.world, obs_version=1)
    d = env.observation_space(env.possible_agents[0]).shape[0]
    env.close()
    ck = _make_checkpoint(tmp_path / "k3", tiny.world, seed=0, obs_dim=d + 3)   # fits no scenario of the suite
    cfg = _tiny_config(tmp_path, [{"name": "hover", "kind": "hover"}, {"name": "bc", "kind": "policy",
                                                                        "checkpoint": str(ck)}])
    out = tmp_path / "out"
    rc = cli.main(["evaluate", str(cfg), "--out", str(out), "--cache", str(tmp_path / "cache"), "--no-progress"])
    captured = capsys.readouterr()
    assert rc == 1
    assert captured.err.count("failed: ") == 2 and "evaluate: 2 run(s) ok, 2 failed" in captured.out
    table = (out / "table.md").read_text()
    bc = next(ln for ln in table.splitlines() if ln.startswith("| bc |"))
    assert bc.startswith(f"| bc | failed (2 of 2 runs): checkpoint k3 expects observations of shape ({d + 3},)")
    assert "0 / 0 / 0 / 0 / 0" not in bc and "0.0" not in bc and bc.count("| – ") == 9
    hover = next(ln for ln in table.splitlines() if ln.startswith("| hover |"))
    assert hover.startswith("| hover | 2 (0) |")
    assert table.splitlines()[-1].endswith("| failed |")   # no chain-step total for bc
    assert json.loads((out / "manifest.json").read_text())["runs_failed"] == 2
    # every run ok: exit 0
    assert cli.main(["evaluate", str(cfg), "--out", str(out), "--methods", "hover", "--no-progress"]) == 0


def test_a_scenario_declared_shared_is_marked_not_refused(tiny, tmp_path, capsys):
    sha = scenario_sha256(tiny.world.scenario)
    ck = _make_checkpoint(tmp_path / "bc_s0", tiny.world, seed=0)
    _trained_on(ck, [{"key": "file-paper_short", "source": "file", "seed": 0, "scenario_sha256": sha}])
    cfg = _tiny_config(tmp_path, [{"name": "bc", "kind": "policy", "checkpoint": str(ck)}])
    data = yaml.safe_load(cfg.read_text())
    data["shared_scenarios"] = ["file-paper_short"]
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    out = tmp_path / "out"
    assert cli.main(["evaluate", str(cfg), "--out", str(out), "--no-progress"]) == 0
    rows = {(r["scenario"], r["method"]): r for r in _csv(out / "per_scenario.csv")}
    assert rows[("file-paper_short", "bc")]["overlap"] == "trained on by bc_s0"
    data["shared_scenarios"] = ["file-nothing"]
    cfg.write_text(yaml.safe_dump(data, sort_keys=False))
    assert cli.main(["evaluate", str(cfg), "--out", str(tmp_path / "o2"), "--no-progress"]) == 2
    assert "shared_scenarios names no scenario of the suite: file-nothing" in capsys.readouterr().err


def test_the_shipped_held_out_suites_declare_the_paper_shared():
    from agents.evaluate.config import load_heldout_config

    for name in ("heldout.yaml", "heldout_relay.yaml"):
        assert load_heldout_config(CONFIGS / name).shared_scenarios == ["file-paper"]
