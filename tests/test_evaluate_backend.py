"""skyrelay evaluate's backends (agents.evaluate.backend, agents.scaleout): the planner's and the
receding-horizon expert's cache entries computed on a process pool or on a local Ray instance,
then found by the flights; failures reported once; bad backends refused; the placement method."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

import agents.evaluate.backend as eb
import agents.evaluate.methods as em
from agents import cli
from agents.evaluate.backend import CacheResult, cache_jobs, check_backend
from agents.evaluate.config import EvaluationError, load_heldout_config
from agents.evaluate.run import evaluate
from agents.suites import build_scenario
from baselines.plan import Plan

from test_evaluate_cmd import CONFIGS, _tiny_config as _config


PLANNER_AND_RECEDING = [{"name": "planner", "kind": "planner"}, {"name": "receding", "kind": "receding"}]


def _never_called(monkeypatch):
    """The flights must not compute anything: every entry comes from the backend."""
    def refuse(*a, **k):
        raise AssertionError("computed in the flights, not found in the cache")

    monkeypatch.setattr(em, "plan", refuse)
    monkeypatch.setattr(em, "rollout", refuse)


def _check_rows(rows, cache: Path, *, plans: int, recedings: int) -> None:
    by_fp = {p.scenario_fingerprint: p for p in map(Plan.load, sorted(cache.glob("plan-*")))}
    assert len(by_fp) == plans and len(list(cache.glob("receding-*.npz"))) == recedings
    assert len(rows) == plans + recedings and all(r["status"] == "ok" and r["cache_hit"] is True for r in rows)
    for r in rows:
        assert r["replay_error_m"] < 1e-6
        if r["method"] == "planner":
            assert r["J_itm"] == pytest.approx(by_fp[r["fingerprint"]].score_itm["J"], abs=1e-6)


def test_process_backend_fills_the_cache_and_the_flights_find_it(tmp_path, monkeypatch):
    cfg = _config(tmp_path, PLANNER_AND_RECEDING)
    cache = tmp_path / "cache"
    c = load_heldout_config(cfg)
    tasks = c.tasks()
    scenarios = {t.key: build_scenario(t) for t in tasks}
    jobs = cache_jobs(c, c.selected_methods(None), tasks, scenarios, cache)
    assert sorted(j.kind for j in jobs) == ["planner", "planner", "receding", "receding"]
    _never_called(monkeypatch)
    # the two scenarios' plans on two processes (the receding expert's entries: the Ray test)
    res = evaluate(cfg, tmp_path / "out", cache_dir=cache, methods=["planner"], progress=False, backend="process",
                   workers=2)
    _check_rows(res.rows, cache, plans=2, recedings=0)
    assert [j.kind for j in cache_jobs(c, c.selected_methods(None), tasks, scenarios, cache)] == [
        "receding", "receding"]   # only what was not asked for is left
    # the same command again computes nothing and gives the same numbers
    again = evaluate(cfg, tmp_path / "out", cache_dir=cache, methods=["planner"], progress=False, backend="process",
                     workers=2)
    assert [(r["method"], r["J_itm"], r["chain_up_steps"]) for r in again.rows] == [
        (r["method"], r["J_itm"], r["chain_up_steps"]) for r in res.rows]


def test_ray_backend_on_a_local_instance(tmp_path, monkeypatch):
    pytest.importorskip("ray")
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    cfg = _config(tmp_path, PLANNER_AND_RECEDING)
    cache = tmp_path / "cache"
    _never_called(monkeypatch)
    res = evaluate(cfg, tmp_path / "out", cache_dir=cache, max_scenarios=1, progress=False, backend="ray", workers=2)
    _check_rows(res.rows, cache, plans=1, recedings=1)
    import ray

    assert not ray.is_initialized()   # the local instance started for the run is shut down after it


def test_a_failed_entry_is_a_failed_run_and_is_not_computed_again(tmp_path, monkeypatch):
    cfg = _config(tmp_path, [{"name": "planner", "kind": "planner"}, {"name": "hover", "kind": "hover"}])
    seen = []

    def fake_results(jobs, c, backend, workers):
        seen.extend(jobs)
        for j in jobs:
            yield CacheResult(j, failure="no plan: infeasible for the test")

    monkeypatch.setattr(eb, "_results", fake_results)
    _never_called(monkeypatch)
    res = evaluate(cfg, tmp_path / "out", cache_dir=tmp_path / "cache", progress=False, backend="process",
                   workers=2)
    assert len(seen) == 2 and {j.kind for j in seen} == {"planner"}
    planner = [r for r in res.rows if r["method"] == "planner"]
    assert [r["status"] for r in planner] == ["failed", "failed"]
    assert all(r["reason"] == "no plan: infeasible for the test" for r in planner)
    assert all(r["status"] == "ok" for r in res.rows if r["method"] == "hover")
    assert not list((tmp_path / "cache").glob("plan-*"))   # a failure is not cached: the next run tries again
    assert "| planner | failed (2 of 2 runs): no plan: infeasible for the test" in res.table


def test_bad_backends_are_refused_before_anything_is_written(tmp_path, monkeypatch, capsys):
    with pytest.raises(EvaluationError, match="--backend must be one of"):
        check_backend("dask", 1)
    for bad in (0, -1, 1.5, True):
        with pytest.raises(EvaluationError, match="--workers must be a whole number >= 1"):
            check_backend("process", bad)
    out = tmp_path / "out"
    cfg = _config(tmp_path, [{"name": "hover", "kind": "hover"}])
    assert cli.main(["evaluate", str(cfg), "--out", str(out), "--workers", "0", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--workers must be a whole number >= 1, got 0" in err[0]

    def no_ray():
        raise ImportError("the Ray backend needs the ray extra: pip install ...")

    monkeypatch.setattr(eb, "import_ray", no_ray)
    assert cli.main(["evaluate", str(cfg), "--out", str(out), "--backend", "ray", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("skyrelay: error:") and "ray extra" in err[0]
    assert not out.exists() and not (tmp_path / "evaluate_cache").exists()


def test_placement_method_flies_the_placement_and_counts_its_search(tmp_path):
    cfg = _config(tmp_path, [{"name": "placement", "kind": "placement"}, {"name": "hover", "kind": "hover"}])
    res = evaluate(cfg, tmp_path / "out", cache_dir=tmp_path / "cache", progress=False)
    rows = [r for r in res.rows if r["method"] == "placement"]
    assert len(rows) == 2 and all(r["status"] == "ok" for r in rows)
    c = load_heldout_config(cfg)
    from envs.mission.world import World

    for task, r in zip(c.tasks(), rows):
        pl = World(build_scenario(task)).placement
        assert r["placement_search_s"] > 0.0
        assert r["episode_compute_s"] > r["placement_search_s"]   # the search's wall time is part of the work
        assert r["chain_bound_steps"] == pl.chain_bound_steps and r["scenario_class"] == pl.scenario_class
        assert r["bound_proved"] == pl.bound_proved
        assert r["chain_up_steps"] <= r["chain_bound_steps"] or not r["bound_proved"]
        assert math.isfinite(r["chain_best_steps"]) and r["chain_best_steps"] >= r["chain_up_steps"]


def test_scenarios_are_sampled_on_the_workers_as_in_one_process():
    from agents.evaluate.run import _build_scenarios
    from envs.scenario.model import scenario_fingerprint

    tasks = [t for t in load_heldout_config(CONFIGS / "heldout.yaml").tasks() if t.source == "sampled"][:3]
    serial = _build_scenarios(tasks)
    parallel = _build_scenarios(tasks, workers=2)
    assert list(parallel) == [t.key for t in tasks]   # in the suite's order, whatever order they finished in
    assert [scenario_fingerprint(parallel[k]) for k in parallel] == [scenario_fingerprint(serial[k]) for k in serial]
