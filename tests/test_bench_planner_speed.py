"""bench/bench_planner_speed.py: the time split of a run, the report's tables and the argument
checks (the runs themselves are the benchmark's, minutes each; not run here)."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

import bench.bench_planner_speed as bench_speed  # noqa: E402
from bench.bench_planner_speed import main, markdown, run_one, split  # noqa: E402


def _it(index: int, build: float, start: float, solve: float, own: float | None, highs: float | None = None) -> dict:
    it = {"index": index, "status": "optimal", "time_limit_s": 30.0, "build_time_s": build, "start_time_s": start,
          "solve_time_s": solve, "itm_time_s": 0.5, "solver_own_s": own, "first_incumbent_s": 0.0, "incumbent_s": 0.0,
          "warm_start_accepted": True, "n_failing_chain": 0, "warm_start": "constructive plan"}
    if highs is not None:
        it["start_solver_s"] = highs
    return it


def _run(wall: float, its: list[dict], verified: int) -> dict:
    run = {"wall_s": wall, "termination": "converged", "solves": len(its), "j_itm": -1.0, "chain_up_itm": verified,
           "verified_chain_steps": verified, "no_chain_check_s": 0.0, "iterations": its}
    run.update(split(run))
    return run


def test_split_adds_up_to_the_wall_time():
    r = _run(20.0, [_it(0, 6.0, 4.0, 8.0, 5.0, highs=1.5), _it(1, 2.0, 1.0, 3.0, 2.5, highs=0.5)], 10)
    assert r["solver_s"] == pytest.approx(7.5)
    assert r["model_s"] == pytest.approx(3.0) and r["starts_s"] == pytest.approx(5.0)
    assert r["starts_highs_s"] == pytest.approx(2.0) and r["handover_s"] == pytest.approx(3.5)
    assert r["itm_s"] == pytest.approx(1.0)
    parts = r["solver_s"] + r["model_s"] + r["starts_s"] + r["handover_s"] + r["itm_s"] + r["rest_s"]
    assert parts == pytest.approx(20.0)
    assert r["outside_share"] == pytest.approx(12.5 / 20.0)
    assert r["outside_any_share"] == pytest.approx(10.5 / 20.0)


def test_split_of_a_tree_without_solver_times():
    """An older tree reports neither the solver's own time nor the warm starts' HiGHS time: the
    solve's wall time counts as the solver's and nothing as HiGHS's."""
    r = _run(10.0, [_it(0, 3.0, 2.0, 6.0, None)], 4)
    assert r["solver_s"] == pytest.approx(6.0) and r["handover_s"] == 0.0 and r["starts_highs_s"] == 0.0


def test_markdown_compares_the_trees_case_by_case():
    res = {"command": "python bench/bench_planner_speed.py ...", "date": "2026-12-25T06:00Z", "machine": "2 cores",
           "trees": {"main": "abc", "new": "def"},
           "runs": [
               {"case": "a", "tree": "main", "load_before": [1.0], "load_after": [1.0], "result": _run(40.0, [_it(0, 10.0, 8.0, 25.0, 24.0)], 30)},
               {"case": "a", "tree": "new", "load_before": [1.0], "load_after": [1.0], "result": _run(10.0, [_it(0, 4.0, 3.0, 5.0, 4.0, 1.0)], 30)},
               {"case": "b", "tree": "main", "load_before": [1.0], "load_after": [1.0], "result": _run(50.0, [_it(0, 10.0, 8.0, 35.0, 34.0)], 20)},
               {"case": "b", "tree": "new", "load_before": [1.0], "load_after": [1.0], "result": _run(12.0, [_it(0, 4.0, 3.0, 6.0, 5.0, 1.0)], 18)},
               {"case": "c", "tree": "new", "load_before": [1.0], "load_after": [1.0], "result": {"error": "timed out after 5 s"}},
           ]}
    text = "\n".join(markdown(res))
    summary = [ln for ln in text.splitlines() if ln.startswith("| new |")][0]
    cells = [c.strip() for c in summary.strip("|").split("|")]
    assert cells[1] == "2" and cells[2] == "11.0"  # two cases ran; median of 10 and 12
    assert cells[-1] == "b"  # fewer verified chain-up steps than main on case b only
    assert [c.strip() for c in [ln for ln in text.splitlines() if ln.startswith("| main |")][0].strip("|").split("|")][-1] == "-"
    assert "timed out after 5 s" in text
    assert "| 1.0 / 3.0 (1.0) / 1.0 / 0.5 / " in text  # model / starts (in HiGHS) / handover / ITM of case a, new


@pytest.mark.parametrize("args, message", [
    (["--trees", "main"], "expected NAME=PATH"),
    (["--trees", "main=/no/such/folder"], "expected NAME=PATH"),
    (["--trees", f"main={ROOT}", "--cases", "paper,nope"], "not in"),
    (["--trees", f"main={ROOT}:/no/such.yaml"], "no such planner settings file"),
    (["--trees", f"main={ROOT}", "--busy", "-1"], "--busy: expected a number of processes >= 0"),
])
def test_bad_arguments_name_the_problem(args, message, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    assert message in capsys.readouterr().err


def test_busy_processes_run_while_the_case_runs_and_stop_after(monkeypatch, tmp_path):
    import subprocess
    from types import SimpleNamespace

    started: list[subprocess.Popen] = []
    real_popen = subprocess.Popen

    def popen(cmd, *a, **kw):
        proc = real_popen(cmd, *a, **kw)
        started.append(proc)
        return proc

    def run(cmd, **kw):
        assert len(started) == 2 and all(p.poll() is None for p in started)  # busy during the case
        return SimpleNamespace(returncode=1, stdout="", stderr="planner failed")

    monkeypatch.setattr(bench_speed.subprocess, "Popen", popen)
    monkeypatch.setattr(bench_speed.subprocess, "run", run)
    r = run_one(tmp_path, tmp_path / "suite.yaml", "paper", 30.0, None, busy=2)
    assert r["error"] == "exit 1: planner failed"
    assert all(p.poll() is not None for p in started)  # and stopped after it


def test_markdown_says_how_busy_the_machine_was():
    res = {"command": "c", "date": "d", "machine": "m", "trees": {"a": "abc"}, "busy": 1, "runs": []}
    assert "1 other process(es) keeping a core busy during every run" in markdown(res)[2]
    assert "busy" not in markdown({**res, "busy": 0})[2]
