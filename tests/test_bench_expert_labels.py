"""bench/bench_expert_labels.py --suite --resume: which rows of an earlier run are kept, and the table's
provenance columns (the expert runs themselves are minutes a case: the benchmark, not the suite)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_expert_labels import _resumable_rows, _suite_table  # noqa: E402

W = "receding H=10 k=5"


def _row(case: str, expert: str = W, **kw) -> dict:
    return {"scenario": case, "expert": expert, "labels": 10, "s_per_label_median": 1.0, "s_per_label_mean": 1.0,
            "s_per_label_max": 2.0, "episode_s": 12.0, "solves": 10, "status": "not_converged",
            "time_limit_hit": False, "J_itm": -5.0, "chain_steps_itm": 3, "n_steps": 50, **kw}


def test_resume_keeps_complete_selected_cases_only(tmp_path):
    p = tmp_path / "suite.partial.jsonl"
    rows = [_row("a", commit="abc1234", load_now="1.00 1.10 1.20"), _row("b"), _row("c"),
            _row("d", expert="receding H=6 k=1")]
    p.write_text("".join(json.dumps(r) + "\n" for r in rows) + "\n")
    kept = _resumable_rows(p, {"a", "b", "d"}, {W})
    assert sorted(kept) == ["a", "b"]          # c not selected; d ran another window
    assert kept["a"][0]["commit"] == "abc1234"
    # a case needs every selected expert's row: with the full-horizon expert too, none is complete
    assert _resumable_rows(p, {"a", "b"}, {W, "full horizon"}) == {}
    assert _resumable_rows(tmp_path / "missing.partial.jsonl", {"a"}, {W}) == {}


def test_resume_refuses_a_broken_line_and_names_it(tmp_path):
    p = tmp_path / "suite.partial.jsonl"
    p.write_text(json.dumps(_row("a")) + "\n{not json\n")
    with pytest.raises(SystemExit, match=r"suite\.partial\.jsonl:2: not a JSON row"):
        _resumable_rows(p, {"a"}, {W})
    assert p.read_text().startswith('{"scenario": "a"')   # nothing was overwritten


def test_table_names_each_rows_commit_and_load():
    ref = {"a": {"j_itm": -6.0, "chain_up_itm": 4, "wall_s": 30.0}}
    lines = _suite_table([_row("a", commit="abc1234", load_now="1.50 1.10 1.20"), _row("b")], ref)
    assert lines[0].endswith("| commit | load (1 min) |")
    assert lines[2].endswith("| -6.00 | 4 | 30.0 | abc1234 | 1.50 |")
    assert lines[3].endswith("| - | - | - | ? | ? |")       # an old row without provenance says so
