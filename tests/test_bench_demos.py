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


def test_demos_stats_puts_the_chain_beside_the_placement_bound(tmp_path):
    from agents.demos.config import load_demos_config
    from agents.demos.format import read_manifest, read_shard_meta
    from agents.demos.generate import generate
    from agents.learn.stages import scenario_of
    from bench.demos_stats import BOUNDS_JSON, main as stats_main
    from envs.mission.world import World

    root = tmp_path / "ds"
    cfg = load_demos_config(ROOT / "configs" / "demos_tiny.yaml")
    generate(cfg, root, progress=False, limit=2)
    out = tmp_path / "STATS.md"
    assert stats_main([str(root), "--bounds", "--out", str(out)]) == 0
    bounds = json.loads((root / BOUNDS_JSON).read_text())
    ok = [e for e in read_manifest(root) if e["status"] == "ok"]
    assert len(ok) == 2 and set(bounds) == {e["scenario_sha256"] for e in ok}
    total_bound = total_chain = 0
    for e in ok:
        pl = World(scenario_of(read_shard_meta(root / e["shard"]))).placement
        b = bounds[e["scenario_sha256"]]
        assert (b["chain_bound_steps"], b["bound_proved"], b["scenario_class"]) == (
            pl.chain_bound_steps, pl.bound_proved, pl.scenario_class)
        total_bound += b["chain_bound_steps"]
        total_chain += e["chain_steps_itm"]
    text = out.read_text()
    steps = sum(e["n_steps"] for e in ok)
    assert f"| all | 2 | {total_chain} | {100.0 * total_chain / steps:.1f} % | {total_bound} |" in text
    # a second run reads the kept bounds (the file is not rewritten)
    before = (root / BOUNDS_JSON).stat().st_mtime_ns
    assert stats_main([str(root), "--bounds"]) == 0
    assert (root / BOUNDS_JSON).stat().st_mtime_ns == before
