"""The planner benchmark suite (configs/planner_suite.yaml, bench/bench_planner_suite.py): the fixed
list covers 2 to 4 UAVs over at least 30 sampled cases and the paper scenario, and the report's table and summary say what the rows hold
(no planner run here: the suite is a benchmark, not a test)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_planner_suite import DEFAULT_SUITE, case_scenario, load_suite, summary, table  # noqa: E402


@pytest.mark.slow  # samples 33 scenarios: about a second each
def test_suite_draws_every_terrain_for_every_uav_count():
    terrains: dict[int, set[str]] = {2: set(), 3: set(), 4: set()}
    for c in load_suite(DEFAULT_SUITE)["cases"]:
        if "seed" in c:
            terrains[c["n_uavs"]].add(case_scenario(c).terrain.dem)
    assert all(len(t) == 4 for t in terrains.values()), terrains


def test_suite_lists_the_required_cases():
    suite = load_suite(DEFAULT_SUITE)
    sampled = [c for c in suite["cases"] if "seed" in c]
    assert len(sampled) >= 30 and {c["n_uavs"] for c in sampled} == {2, 3, 4}
    assert [c["name"] for c in suite["cases"] if "scenario" in c] == ["paper"]


@pytest.mark.parametrize(
    ("cases", "match"),
    [
        ("  - {name: a, n_uavs: 2, seed: 0}\n  - {name: a, n_uavs: 3, seed: 1}\n", "unique name"),
        ("  - {name: b, scenario: x.yaml, seed: 1}\n", "case b"),
    ],
)
def test_suite_file_errors_name_the_case(tmp_path, cases, match):
    p = tmp_path / "s.yaml"
    p.write_text("cases:\n" + cases)
    with pytest.raises(ValueError, match=match):
        load_suite(p)


def test_case_scenario_overrides_horizon_and_lifts_starts():
    from envs.mission.world import World

    case = {"name": "k2_s1", "n_uavs": 2, "seed": 1}
    raw = case_scenario(case)
    sc = case_scenario(case, horizon_s=30.0, raise_starts=True)
    assert sc.n_steps == round(30.0 / sc.time.dt_s) and raw.n_steps != sc.n_steps
    st, tin = sc.starts_m, World(sc).tin
    floor = tin.height(st[:, 0], st[:, 1]) + sc.safety.d_tin_m
    assert ((st[:, 2] >= floor) | (st[:, 2] == sc.area.z_max - 1.0)).all()
    assert (st[:, :2] == raw.starts_m[:, :2]).all() and (st[:, 2] >= raw.starts_m[:, 2]).all()
    weighted = case_scenario(case, gamma_chain=300.0)
    assert weighted.milp.gamma_chain == 300.0 and raw.milp.gamma_chain == 60.0
    assert (weighted.starts_m == raw.starts_m).all() and weighted.n_steps == raw.n_steps


def test_table_and_summary_report_against_the_targets():
    line = {"j_itm": 10.0, "chain_up_itm": 5, "violations": 0}
    rows = [
        {"name": "paper", "plan_found": True, "termination": "converged", "wall_s": 50.0, "chain_up_itm": 40,
         "verified_chain_steps": 40, "j_itm": -100.0, "violations": 0, "line": line},
        {"name": "k2_s0", "plan_found": True, "termination": "no_chain", "wall_s": 80.0, "chain_up_itm": 0,
         "verified_chain_steps": 0, "j_itm": 500.0, "violations": 1, "line": line},
        {"name": "k3_s1", "plan_found": False, "termination": "no_plan", "wall_s": 7.0, "message": "infeasible"},
    ]
    t = table(rows)
    assert len(t) == 2 + len(rows) and all(r["name"] in "".join(t) for r in rows)
    s = "\n".join(summary(rows))
    assert "plan found: 2 of 3" in s and "converged: 1 of 3" in s and "no chain (nothing claimed): 1 (k2_s0)" in s
    assert "ITM-verified (converged, or no chain claimed): 2 of 3 (67 %)" in s
    assert "no chain step either in 0" in s
    assert "median 50.0 s" in s and "paper 50.0 s" in s and "violations in returned plans: 1" in s
    assert "heuristic's: k2_s0" in s and "k3_s1 (infeasible)" in s


RELAY_SUITE = ROOT / "configs" / "planner_suite_relay.yaml"


def test_relay_suite_has_thirty_relay_cases_on_every_terrain_and_the_paper():
    suite = load_suite(RELAY_SUITE)
    assert suite["relay"] is True
    sampled = [c for c in suite["cases"] if "seed" in c]
    assert len(sampled) >= 30 and any(c.get("scenario") == "configs/paper.yaml" for c in suite["cases"])
    for k in (2, 3, 4):
        mine = [c for c in sampled if c["n_uavs"] == k]
        assert {t for c in mine for t in c["terrains"]} == {"N55W003_lothian", "N42E001_pyrenees",
                                                              "N44W072_white_mountains", "N43E007_riviera"}
    assert all(c["task"] == "relay" for c in sampled)


def test_relay_case_scenario_poses_the_relay_task():
    case = next(c for c in load_suite(RELAY_SUITE)["cases"] if c["name"] == "r2_lothian_s0")
    sc = case_scenario(case)
    assert sc.terrain.dem == "embedded:N55W003_lothian" and sc.n_uavs == 2
    assert "relay task" in sc.description and sc.milp.gamma_chain > 60.0


def test_relay_summary_names_every_missed_target():
    from bench.bench_planner_suite import relay_summary

    rows = [
        {"name": "a", "plan_found": True, "termination": "converged", "wall_s": 50.0, "j_itm": 10.0, "chain_up_itm": 30,
         "violations": 0, "line": {"j_itm": 20.0, "chain_up_itm": 10}, "flight": {"j_itm": 15.0, "chain_up_itm": 31},
         "placement": {"bound": 40}},
        {"name": "b", "plan_found": True, "termination": "time_budget", "wall_s": 200.0, "j_itm": 30.0,
         "chain_up_itm": 20, "violations": 0, "line": {"j_itm": 20.0, "chain_up_itm": 10},
         "flight": {"j_itm": 25.0, "chain_up_itm": 20}, "placement": {"bound": 30}},
    ]
    text = "\n".join(relay_summary(rows))
    assert "a (flight 31 > 30)" in text
    assert "b (flight 25.0 < 30.0)" in text and "b (line 20.0 < 30.0)" in text
    assert "converged: 1 of 2 (50 %" in text and "median 125.0 s" in text
    assert "planner 50, placement flight 51, straight line 20, upper bound 70 (planner 71.4 % of the bound)" in text
