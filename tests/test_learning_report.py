"""bench/learning_report.py: the training runs' table from their report.json, the curves copied, and a
folder without a report refused before anything is written."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.learning_report import main  # noqa: E402


def _run(tmp_path: Path, name: str, **extra) -> Path:
    d = tmp_path / name
    d.mkdir()
    rep = {"algo": extra.pop("algo", "bc"), "seed": 1, "seconds": 12.3,
           "demos": {"episodes": 10, "train_episodes": 8, "val_episodes": 2},
           "bc": {"best_epoch": 4, "best_val_loss": 0.00333},
           "evaluation": {"mean": {"policy": {"J_itm": -5.0, "steps_chain_up_itm": 7.5},
                                   "random": {"J_itm": 90.0, "steps_chain_up_itm": 0.2}}}, **extra}
    (d / "report.json").write_text(json.dumps(rep))
    (d / "learning_curve.png").write_bytes(b"png")
    return d


def test_table_rows_and_curves(tmp_path):
    a = _run(tmp_path, "bc_s1")
    b = _run(tmp_path, "dagger_s1", algo="dagger", dagger={
        "calls": 6, "failed": 2, "recovery_labels": 1, "seconds_per_label": {"median": 2.04, "mean": 2.5, "max": None},
        "rounds": [{"shielded": True, "shield_changed": 3}, {"shielded": True, "shield_changed": 4}]})
    c = _run(tmp_path, "bc_s2")
    out = tmp_path / "out"
    assert main([str(a), str(b), str(c), "--out", str(out)]) == 0
    md = (out / "learning.md").read_text()
    assert "| bc_s1 | bc | 1 | 12 | 10 (8 / 2) | 4 | 0.0033 | - | - | -5.0 | 7.5 | 90.0 | 0.2 |" in md
    assert "6 (2 failed, 1 recovery), 2.0 / 2.5 / - s a label (median / mean / max), shielded (7 UAV-steps replaced)" in md
    assert sorted(p.name for p in out.glob("*.png")) == ["bc_s1_learning_curve.png", "dagger_s1_learning_curve.png"]
    (b / "bc_curves.png").write_bytes(b"png")
    (c / "bc_curves.png").write_bytes(b"png")
    assert main([str(a), str(b), str(c), "--out", str(tmp_path / "o2")]) == 0   # BC's curves once: the first run with them
    assert sorted(p.name for p in (tmp_path / "o2").glob("*.png")) == [
        "bc_s1_learning_curve.png", "dagger_s1_bc_curves.png", "dagger_s1_learning_curve.png"]


def test_a_folder_without_report_is_named_and_nothing_written(tmp_path):
    a = _run(tmp_path, "bc_s1")
    with pytest.raises(SystemExit, match="nope: no report.json"):
        main([str(a), str(tmp_path / "nope"), "--out", str(tmp_path / "out")])
    assert not (tmp_path / "out").exists()
