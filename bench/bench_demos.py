"""Demonstration throughput: demonstrations per hour with 1 and 2 workers, for the
full-horizon and the receding-horizon expert, and the dataset size per episode.

    python bench/bench_demos.py [--config configs/demos_reference.yaml] [--seeds 300:304]
                                [--workers 1,2] [--experts full_horizon,receding_horizon]
                                [--window 10:5] [--out bench/results/demos_throughput]

Each (expert, workers) pair generates the same sampled scenarios (the config's sampler and expert
settings, the seeds given here: outside the training seeds 0-299 and the held-out seeds 1000+)
into a fresh temporary folder with :func:`agents.demos.generate`, one pair at a time, and records
the wall time, the episodes written, their shard sizes and the load average before and after.
Per-hour figures are measured ones; the 16-core and cluster lines are extrapolated from the
1-worker run's seconds per episode (labelled as such: they assume one solve per core and no
contention).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from agents.demos.generate import generate  # noqa: E402
from agents.demos.config import load_demos_config  # noqa: E402
from agents.demos.format import read_manifest  # noqa: E402
from bench._machine import cpu_model, loadavg  # noqa: E402

DEFAULT_CONFIG = ROOT / "configs" / "demos_reference.yaml"
DEFAULT_OUT = ROOT / "bench" / "results" / "demos_throughput"


def bench_config(path: Path, seeds: range, kind: str, window: tuple[int, int]):
    """The config of ``path`` with only its first sampled block, on ``seeds``, and expert ``kind``."""
    cfg = load_demos_config(path)
    block = cfg.scenarios.sampled[0].model_copy(update={"seeds": list(seeds)})
    scen = cfg.scenarios.model_copy(update={"sampled": [block], "files": []})
    expert = cfg.expert.model_copy(update={"kind": kind, "horizon_steps": window[0], "execute_steps": window[1]})
    return cfg.model_copy(update={"scenarios": scen, "expert": expert})


def run_one(cfg: Any, workers: int) -> dict[str, Any]:
    """Generate ``cfg`` with ``workers`` processes into a temporary folder; wall time and sizes."""
    with tempfile.TemporaryDirectory(prefix="bench-demos-") as tmp:
        load_before = loadavg()
        t0 = time.perf_counter()
        summary = generate(cfg, tmp, workers=workers, backend="process", progress=False)
        wall = time.perf_counter() - t0
        entries = read_manifest(tmp)
        ok = [e for e in entries if e.get("status") == "ok"]
        sizes = [(Path(tmp) / e["shard"]).stat().st_size for e in ok]
        steps = sum(int(e.get("steps_flown", 0)) * int(e.get("n_uavs", 0)) for e in ok)
        per_key = {e["key"]: {"J_itm": float(e.get("J_itm", float("nan"))), "chain_steps_itm": int(e.get("chain_steps_itm", 0))}
                   for e in ok}
        statuses: dict[str, int] = {}
        for e in ok:
            st = (e.get("expert") or {}).get("status", "?")
            statuses[st] = statuses.get(st, 0) + 1
        return {
            "workers": workers,
            "wall_s": wall,
            "episodes_ok": len(ok),
            "episodes_failed": summary.failed,
            "demos_per_hour": 3600.0 * len(ok) / wall if wall > 0 else float("nan"),
            "agent_steps": steps,
            "bytes_per_episode": (sum(sizes) / len(sizes)) if sizes else float("nan"),
            "expert_status": statuses,
            "episodes": per_key,
            "load_before": load_before,
            "load_after": loadavg(),
        }


def markdown(rows: list[dict[str, Any]], meta: dict[str, Any]) -> str:
    lines = [
        f"machine: {meta['cpu']}; {meta['date']}; config {meta['config']}; seeds {meta['seeds']}; window {meta['window']}",
        "",
        "| expert | workers | episodes (failed) | wall [s] | demos / hour | s / episode / worker | kB / episode | expert status | load before -> after |",
        "|---|---:|---:|---:|---:|---:|---:|---|---|",
    ]
    for r in rows:
        per = r["wall_s"] * r["workers"] / max(r["episodes_ok"], 1)
        st = ", ".join(f"{k} {v}" for k, v in sorted(r["expert_status"].items()))
        lines.append(
            f"| {r['expert']} | {r['workers']} | {r['episodes_ok']} ({r['episodes_failed']}) | {r['wall_s']:.1f} | "
            f"{r['demos_per_hour']:.1f} | {per:.1f} | {r['bytes_per_episode'] / 1000:.0f} | {st} | "
            f"{r['load_before']} -> {r['load_after']} |"
        )
    lines += ["", "Per episode (the same scenarios for every row): J under ITM / steps with the chain up under ITM", ""]
    keys = sorted({k for r in rows for k in r.get("episodes", {})})
    lines += ["| expert | workers | " + " | ".join(keys) + " |", "|---|---:|" + "---:|" * len(keys)]
    for r in rows:
        cells = [f"{r['episodes'][k]['J_itm']:.1f} / {r['episodes'][k]['chain_steps_itm']}" if k in r.get("episodes", {}) else "-"
                 for k in keys]
        lines.append(f"| {r['expert']} | {r['workers']} | " + " | ".join(cells) + " |")
    lines += ["", "Extrapolated (not measured): from the 1-worker run's seconds per episode, one solve per core, no contention:"]
    for r in rows:
        if r["workers"] == 1 and r["episodes_ok"]:
            per = r["wall_s"] / r["episodes_ok"]
            lines.append(f"- {r['expert']}: 16 cores ~{16 * 3600 / per:.0f} demos/hour; 4 nodes x 16 cores ~{64 * 3600 / per:.0f} demos/hour")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(DEFAULT_CONFIG))
    ap.add_argument("--seeds", default="300:304", help="START:STOP of the sampled seeds (default 300:304)")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--experts", default="full_horizon,receding_horizon")
    ap.add_argument("--window", default="10:5", help="receding horizon HORIZON:EXECUTE steps (default 10:5)")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output stem: OUT.json and OUT.md")
    a = ap.parse_args(argv)
    try:
        start, stop = (int(x) for x in a.seeds.split(":"))
        window = tuple(int(x) for x in a.window.split(":"))
        workers = [int(w) for w in a.workers.split(",")]
    except ValueError:
        ap.error("--seeds START:STOP, --window H:E and --workers W[,W] take integers")
    if len(window) != 2 or window[1] > window[0] or min(window) < 1:
        ap.error("--window HORIZON:EXECUTE with 1 <= EXECUTE <= HORIZON")
    rows = []
    for kind in [k.strip() for k in a.experts.split(",") if k.strip()]:
        cfg = bench_config(Path(a.config), range(start, stop), kind, window)  # type: ignore[arg-type]
        for w in workers:
            print(f"# {kind}, {w} worker(s) ...", flush=True)
            row = {"expert": kind, **run_one(cfg, w)}
            print(f"#   {row['episodes_ok']} episodes in {row['wall_s']:.1f} s: {row['demos_per_hour']:.1f} / hour", flush=True)
            rows.append(row)
    meta = {"cpu": cpu_model(), "date": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime()), "config": a.config,
            "seeds": f"{start}-{stop - 1}", "window": f"{window[0]}:{window[1]}"}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "rows": rows}, indent=1))
    out.with_suffix(".md").write_text(markdown(rows, meta))
    print(markdown(rows, meta))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
