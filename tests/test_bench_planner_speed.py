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


def _results_file(path: Path, trees: dict, runs: list[tuple[str, str, dict]], note: str | None = None) -> Path:
    import json

    data = {"command": f"python bench/bench_planner_speed.py --out {path.stem}", "date": "2026-12-25T10:00Z",
            "machine": "2 cores", "trees": trees, "busy": 0,
            "runs": [{"case": c, "tree": t, "load_before": [1.0], "load_after": [1.0], "result": r} for c, t, r in runs]}
    if note:
        data["note"] = note
    path.write_text(json.dumps(data))
    return path


def test_merge_joins_files_under_common_tree_names(tmp_path, capsys):
    import json

    a = _results_file(tmp_path / "a.json", {"issue": "9244247", "new": "abc1234"},
                      [("k2", "issue", _run(300.0, [_it(0, 10.0, 8.0, 280.0, 279.0)], 0)),
                       ("k2", "new", _run(60.0, [_it(0, 4.0, 3.0, 50.0, 49.0, 1.0)], 0))])
    b = _results_file(tmp_path / "b.json", {"9244247": "9244247", "new": "def5678"},
                      [("k3", "9244247", _run(100.0, [_it(0, 10.0, 8.0, 80.0, 79.0)], 40)),
                       ("k3", "new", _run(20.0, [_it(0, 4.0, 3.0, 10.0, 9.0, 1.0)], 39))], note="a label fixed")
    out = tmp_path / "joined"
    assert main(["--merge", f"{a},{b}", "--as", "old,new", "--out", str(out)]) == 0
    joined = json.loads(out.with_suffix(".json").read_text())
    assert joined["trees"] == {"old": "9244247", "new": "abc1234, def5678"}
    assert [(r["case"], r["tree"]) for r in joined["runs"]] == [("k2", "old"), ("k2", "new"), ("k3", "old"), ("k3", "new")]
    text = out.with_suffix(".md").read_text()
    summary = [c.strip() for c in [ln for ln in text.splitlines() if ln.startswith("| new |")][0].strip("|").split("|")]
    assert summary[1] == "2" and summary[2] == "40.0" and summary[-1] == "k3"  # median of 60 and 20; k3 has fewer
    assert "a label fixed" in text and "`a.json`" in text and "`b.json`" in text
    busy = json.loads(b.read_text())
    busy["busy"] = 1
    b.write_text(json.dumps(busy))
    assert main(["--merge", f"{a},{b}", "--as", "old,new", "--out", str(out)]) == 0
    assert "1 other process(es) keeping a core busy" in out.with_suffix(".md").read_text()  # a busy part says so


def test_merge_refuses_what_would_mislead_or_overwrite(tmp_path, capsys):
    a = _results_file(tmp_path / "a.json", {"x": "1", "y": "2"}, [("k2", "x", _run(1.0, [_it(0, 0.1, 0.1, 0.5, 0.5)], 0))])
    b = _results_file(tmp_path / "b.json", {"x": "1", "y": "3"}, [("k2", "x", _run(1.0, [_it(0, 0.1, 0.1, 0.5, 0.5)], 0))])
    c = _results_file(tmp_path / "c.json", {"x": "1"}, [])
    bad = tmp_path / "bad.json"
    bad.write_text("not json")
    for args, message in [
        (["--merge", f"{a},{b}", "--as", "old,new", "--out", str(tmp_path / "o")], "is in an earlier file too"),
        (["--merge", f"{a},{c}", "--as", "old,new", "--out", str(tmp_path / "o")], "has 1 trees"),
        (["--merge", f"{bad}", "--as", "old,new", "--out", str(tmp_path / "o")], "not a results file"),
        (["--merge", f"{a}", "--out", str(tmp_path / "o")], "--merge needs --as"),
        (["--merge", f"{a}", "--as", "old,new", "--out", str(tmp_path / "a")], "is one of the files merged"),
    ]:
        before = a.read_text()
        with pytest.raises(SystemExit) as exc:
            main(args)
        assert exc.value.code == 2 and message in capsys.readouterr().err
        assert a.read_text() == before
