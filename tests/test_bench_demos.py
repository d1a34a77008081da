"""bench/bench_demos.py (the demonstrations' throughput benchmark) on the tiny config: every row is measured
(a real generation per expert and worker count) and the report says what the rows hold."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_demos import bench_config, main  # noqa: E402


def test_bench_config_keeps_the_sampler_and_sets_the_expert():
    cfg = bench_config(ROOT / "configs" / "demos_tiny.yaml", range(300, 302), "full_horizon", (2, 1))
    tasks = cfg.tasks()
    assert [t.seed for t in tasks] == [300, 301] and all(t.source == "sampled" for t in tasks)
    assert cfg.expert.kind == "full_horizon" and cfg.expert.horizon_steps == 2


def test_throughput_rows_are_measured(tmp_path):
    out = tmp_path / "tp"
    assert main(["--config", str(ROOT / "configs" / "demos_tiny.yaml"), "--seeds", "300:301", "--workers", "1",
                 "--experts", "full_horizon,receding_horizon", "--window", "2:1", "--out", str(out)]) == 0
    rows = json.loads(out.with_suffix(".json").read_text())["rows"]
    assert [r["expert"] for r in rows] == ["full_horizon", "receding_horizon"]
    for r in rows:
        assert r["episodes_ok"] == 1 and r["wall_s"] > 0
        assert abs(r["demos_per_hour"] - 3600.0 / r["wall_s"]) < 1e-6
        assert r["bytes_per_episode"] > 1000
    md = out.with_suffix(".md").read_text()
    assert "Extrapolated (not measured)" in md and "| full_horizon | 1 | 1 (0) |" in md
