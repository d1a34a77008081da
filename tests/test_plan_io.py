"""Plan files: exact round trip, clear errors for missing / corrupt / mismatched files, atomic saves."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from baselines.plan import PLAN_JSON, PLAN_NPZ, Plan, PlanError
from baselines.planner import PlannerSettings, plan
from envs.scenario.model import default_scenario, scenario_from_dict


@pytest.fixture(scope="module")
def a_plan():
    base = default_scenario()
    d = base.to_dict()
    d["time"]["horizon_s"] = 18.0  # N = 6
    sc = scenario_from_dict(d, source_dir=base.source_dir)
    return plan(sc, PlannerSettings(rule="adaptive", time_limit_s=30.0, rel_gap=1e-3, max_iterations=2))


def _assert_same(p: Plan, q: Plan) -> None:
    for k in Plan._ARRAYS:
        a, b = getattr(p, k), getattr(q, k)
        if a is None:
            assert b is None
            continue
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b), k
    for k in ("scenario_name", "dt_s", "step_offset", "selected_iteration", "termination", "message", "converged",
              "flags", "cost_solver", "cost_itm", "cost_proxy", "dynamics_residual_m", "total_time_s", "scenario",
              "score_itm", "score_proxy"):
        assert getattr(p, k) == getattr(q, k), k
    assert p.solver["gap"] == q.solver["gap"] and p.solver["settings"] == q.solver["settings"]
    assert len(p.history) == len(q.history)
    for r, s in zip(p.history, q.history):
        assert r.scalars() == s.scalars()
        ra, sa = r.arrays(), s.arrays()
        assert ra.keys() == sa.keys()
        for k in ra:
            assert ra[k].dtype == sa[k].dtype and np.array_equal(ra[k], sa[k]), k


def test_round_trip_is_exact(a_plan, tmp_path):
    a_plan.save(tmp_path)
    q = Plan.load(tmp_path)
    _assert_same(a_plan, q)
    assert q.scenario_object().name == a_plan.scenario_name
    # saving again over it works and stays exact
    q.save(tmp_path)
    _assert_same(a_plan, Plan.load(tmp_path))
    assert sorted(f.name for f in tmp_path.iterdir()) == [PLAN_JSON, PLAN_NPZ]


def test_missing_and_corrupt_files_give_clear_errors(a_plan, tmp_path):
    with pytest.raises(PlanError, match="no such plan folder"):
        Plan.load(tmp_path / "nope")
    a_plan.save(tmp_path)
    raw = (tmp_path / PLAN_NPZ).read_bytes()
    (tmp_path / PLAN_NPZ).write_bytes(raw[: len(raw) // 2])
    with pytest.raises(PlanError, match=r"plan\.npz: corrupt or truncated"):
        Plan.load(tmp_path)
    (tmp_path / PLAN_NPZ).write_bytes(b"not a zip file at all")
    with pytest.raises(PlanError, match="corrupt"):
        Plan.load(tmp_path)
    (tmp_path / PLAN_NPZ).unlink()
    with pytest.raises(PlanError, match=r"plan\.npz: missing"):
        Plan.load(tmp_path)
    a_plan.save(tmp_path)
    (tmp_path / PLAN_JSON).write_text("{ truncated")
    with pytest.raises(PlanError, match=r"plan\.json: corrupt"):
        Plan.load(tmp_path)


def test_files_of_different_saves_are_rejected(a_plan, tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a_plan.save(a)
    a_plan.save(b)
    os.replace(b / PLAN_NPZ, a / PLAN_NPZ)
    with pytest.raises(PlanError, match="different saves"):
        Plan.load(a)


def test_incomplete_json_is_rejected(a_plan, tmp_path):
    a_plan.save(tmp_path)
    meta = json.loads((tmp_path / PLAN_JSON).read_text())
    del meta["cost_itm"]
    (tmp_path / PLAN_JSON).write_text(json.dumps(meta))
    with pytest.raises(PlanError, match="incomplete plan"):
        Plan.load(tmp_path)


@pytest.mark.parametrize("where", ["savez", "json_write", "json_rename"])
def test_failing_save_leaves_no_partial_files_and_keeps_the_old_plan(a_plan, tmp_path, monkeypatch, where):
    import baselines.plan as plan_mod

    a_plan.save(tmp_path)
    before = {f.name: f.read_bytes() for f in tmp_path.iterdir()}
    fresh = tmp_path / "fresh"

    if where == "savez":
        def boom(*args, **kwargs):
            raise OSError("disk full (simulated)")

        monkeypatch.setattr(plan_mod.np, "savez_compressed", boom)
    elif where == "json_write":
        real_fdopen = os.fdopen

        class _Bad:
            def __init__(self, fh):
                self.fh = fh

            def __enter__(self):
                return self

            def __exit__(self, *exc):
                self.fh.close()
                return False

            def write(self, text):
                self.fh.write(text[: len(text) // 3])
                raise OSError("disk full (simulated)")

        opened = []

        def fdopen(fd, mode="r", *args, **kwargs):
            fh = real_fdopen(fd, mode, *args, **kwargs)
            if "w" in mode:
                opened.append(mode)
            # plan.npz is written first, plan.json second: the second file written per save fails
            return _Bad(fh) if "w" in mode and len(opened) % 2 == 0 else fh

        monkeypatch.setattr(plan_mod.os, "fdopen", fdopen)
    else:
        real_replace = os.replace

        def replace(src, dst):
            if str(dst).endswith(PLAN_JSON):
                raise OSError("rename failed (simulated)")
            return real_replace(src, dst)

        monkeypatch.setattr(plan_mod.os, "replace", replace)

    for target in (tmp_path, fresh):
        with pytest.raises(OSError, match="simulated"):
            a_plan.save(target)
    monkeypatch.undo()
    # the old plan is untouched, byte for byte, and still loads; nothing else was left behind
    assert {f.name: f.read_bytes() for f in tmp_path.iterdir() if f.is_file()} == before
    Plan.load(tmp_path)
    assert not fresh.exists() or not any(fresh.iterdir())


def test_to_actions(a_plan):
    sc = a_plan.scenario_object()
    acts = a_plan.to_actions(sc)
    assert len(acts) == a_plan.n_steps
    vmax = sc.uav_array("v_max_mps")
    for i, a in enumerate(acts):
        assert sorted(a) == ["uav_0", "uav_1"]
        for k in range(2):
            assert np.all(np.abs(a[f"uav_{k}"]) <= 1.0)
            assert np.allclose(a[f"uav_{k}"] * vmax[k], a_plan.velocities_mps[i, k], rtol=0, atol=1e-12)
    assert acts[0]["uav_0"].dtype == np.float64
    assert a_plan.to_actions(sc, dtype=np.float32)[0]["uav_0"].dtype == np.float32
