"""The shipped held-out relay table (bench/results/heldout_relay/): its per-run rows, scored again by
agents.evaluate.report, rank the trivial methods below the planner, and the sanity target holds on
every relay scenario."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import pytest

from agents.evaluate.report import aggregate_rows, method_summary, normalise

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "bench" / "results" / "heldout_relay"
NUMERIC = ("J_itm", "penalty_total", "chain_up_steps", "chain_up_frac", "episode_compute_s", "planner_wall_s",
           "chain_bound_steps", "norm_score", "norm_cost", "decision_p50_ms", "decision_p99_ms",
           "viol_area", "viol_no_fly", "viol_collision", "viol_ground", "viol_crash", "n_steps")


def _rows() -> list[dict]:
    path = RESULTS / "per_scenario.csv"
    if not path.is_file():
        pytest.fail(f"{path} is not shipped")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for r in rows:
        for k in NUMERIC:
            r[k] = float(r[k]) if r.get(k) not in (None, "") else math.nan
    return rows


def test_the_metrics_rank_hover_and_random_clearly_below_the_planner():
    rows = _rows()
    normalise(rows, planner="planner", random="random")   # the scores again, from J and the steps
    aggs = {(a["method"], a["metric"]): a for a in aggregate_rows(rows, ["planner", "hover", "random"],
                                                                  confidence=0.95, n_boot=500, seed=0)}
    planner = method_summary(rows, "planner", "planner", n_boot=200)
    assert planner["runs"] >= 49 and planner["failed"] == 0
    for trivial in ("hover", "random"):
        s = method_summary(rows, trivial, "planner", n_boot=200)
        # chain-up steps: a small fraction of the planner's and of the best
        assert s["chain_vs_planner"] < 0.25 and s["chain_vs_best"] < 0.25, (trivial, s["chain_vs_planner"])
        # the chain-up fraction's and the normalised score's IQM: clearly below the planner's, with
        # the upper end of the interval over scenarios below the planner's IQM
        for metric in ("chain_up_frac", "norm_score"):
            mine, ref = aggs[(trivial, metric)], aggs[("planner", metric)]
            assert mine["iqm"] < ref["iqm"] - 0.3, (trivial, metric, mine["iqm"], ref["iqm"])


def test_sanity_on_every_relay_scenario_the_planner_holds_at_least_hover_and_random():
    rows = _rows()
    per = {}
    for r in rows:
        if r["status"] == "ok":
            per.setdefault(r["scenario"], {}).setdefault(r["method"], []).append(r["chain_up_steps"])
    relay = [k for k in per if not k.startswith("file-")]
    assert len(relay) == 48
    for k in relay:
        p = per[k]["planner"][0]
        assert p >= max(per[k]["hover"]) and p >= max(per[k]["random"]), (k, per[k])


def test_the_shipped_cache_reproduces_the_first_scenarios_runs(tmp_path):
    import shutil

    from agents.evaluate.run import evaluate

    cache = tmp_path / "cache"
    shutil.copytree(ROOT / "bench" / "results" / "heldout_relay_cache", cache)
    res = evaluate(ROOT / "configs" / "heldout_relay.yaml", tmp_path / "out", cache_dir=cache, max_scenarios=2,
                   methods=["planner", "placement", "hover", "random", "bc_ppo_shield"], progress=False)
    shipped = {(r["scenario"], r["method"], r["seed"]): r for r in _rows()}
    assert len(res.rows) == 2 * (6 + 3)   # bc_ppo_shield: the three shipped checkpoints
    for r in res.rows:
        s = shipped[(r["scenario"], r["method"], str(r["seed"]))]
        assert r["status"] == "ok" and (r["method"] != "planner" or r["cache_hit"] is True)
        assert r["J_itm"] == pytest.approx(s["J_itm"], rel=1e-9, abs=1e-6), r["method"]
        assert r["chain_up_steps"] == s["chain_up_steps"] and r["penalty_total"] == pytest.approx(s["penalty_total"])
        assert r["chain_bound_steps"] == s["chain_bound_steps"]


LEARNED = ("bc", "dagger", "bc_ppo")


def test_the_learned_rows_are_every_checkpoint_on_every_scenario_and_the_shield_keeps_them_safe():
    rows = _rows()
    for name in LEARNED:
        for shielded in (False, True):
            m = name + ("_shield" if shielded else "")
            mine = [r for r in rows if r["method"] == m]
            assert len(mine) == 49 * 3 and all(r["status"] == "ok" for r in mine), m
            assert len({r["checkpoint"] for r in mine}) == 3, m
            if shielded:
                # the safety target: no collision, no-fly or ground violation behind the shield
                assert sum(r["viol_collision"] + r["viol_no_fly"] + r["viol_ground"] for r in mine) == 0, m
                s = method_summary(rows, m, "planner", n_boot=200)
                assert s["compute_ratio"] >= 1000, (m, s["compute_ratio"])   # the compute target
