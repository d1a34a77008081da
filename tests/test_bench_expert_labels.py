"""bench/bench_expert_labels.py --suite --resume: which rows of an earlier run are kept, that the rows
of other cases and settings stay in the file, and the table's provenance columns (the expert runs
themselves are minutes a case: the benchmark, not the suite)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_expert_labels import _suite_table, main, read_rows, resumable  # noqa: E402

W = "receding H=10 k=5"
SET = {"suite": "planner_suite.yaml", "config": "demos_reference.yaml", "horizon_s": None}


def _row(case: str, expert: str = W, **kw) -> dict:
    return {"scenario": case, "expert": expert, "labels": 10, "s_per_label_median": 1.0, "s_per_label_mean": 1.0,
            "s_per_label_max": 2.0, "episode_s": 12.0, "solves": 10, "status": "not_converged",
            "time_limit_hit": False, "J_itm": -5.0, "chain_steps_itm": 3, "n_steps": 50, "setting": SET, **kw}


def test_resume_keeps_complete_selected_cases_of_the_same_setting(tmp_path):
    p = tmp_path / "suite.partial.jsonl"
    rows = [_row("a", commit="abc1234", load_now="1.00 1.10 1.20"), _row("b"), _row("c"),
            _row("d", expert="receding H=6 k=1"), _row("e", setting={**SET, "horizon_s": 24.0})]
    p.write_text("".join(json.dumps(r) + "\n" for r in rows) + "\n")
    got = read_rows(p)
    assert got == rows
    kept = resumable(got, {"a", "b", "d", "e"}, {W}, SET)
    assert sorted(kept) == ["a", "b"]  # c not selected; d ran another window; e cut missions
    assert kept["a"][0]["commit"] == "abc1234"
    # a case needs every selected expert's row: with the full-horizon expert too, none is complete
    assert resumable(got, {"a", "b"}, {W, "full horizon"}, SET) == {}
    assert read_rows(tmp_path / "missing.partial.jsonl") == []


def test_resume_refuses_a_broken_line_and_names_it(tmp_path):
    p = tmp_path / "suite.partial.jsonl"
    p.write_text(json.dumps(_row("a")) + "\n{not json\n")
    with pytest.raises(SystemExit, match=r"suite\.partial\.jsonl:2: not a JSON row"):
        read_rows(p)
    assert p.read_text().startswith('{"scenario": "a"')   # nothing was overwritten


def test_resume_runs_nothing_done_and_keeps_every_other_row(tmp_path):
    """Every selected case is done: nothing runs, the table holds them, and the rows of the cases not
    selected (another case, another window) are still in the file afterwards."""
    out = tmp_path / "suite"
    rows = [_row("k2_s0"), _row("k2_s1"), _row("k3_s0", expert="receding H=6 k=1")]
    out.with_suffix(".partial.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    assert main(["--suite", str(ROOT / "configs" / "planner_suite.yaml"), "--cases", "k2_s0", "--resume",
                 "--out", str(out)]) == 0
    assert read_rows(out.with_suffix(".partial.jsonl")) == rows
    res = json.loads(out.with_suffix(".json").read_text())
    assert [r["scenario"] for r in res["rows"]] == ["k2_s0"] and res["machine"]["resumed_cases"] == ["k2_s0"]
    assert "1 of 1 cases kept from an earlier run" in out.with_suffix(".md").read_text()


def test_table_names_each_rows_commit_and_load():
    ref = {"a": {"j_itm": -6.0, "chain_up_itm": 4, "wall_s": 30.0}}
    lines = _suite_table([_row("a", commit="abc1234", load_now="1.50 1.10 1.20"), _row("b")], ref)
    assert lines[0].endswith("| commit | load (1 min) |")
    assert lines[2].endswith("| -6.00 | 4 | 30.0 | abc1234 | 1.50 |")
    assert lines[3].endswith("| - | - | - | ? | ? |")       # an old row without provenance says so
