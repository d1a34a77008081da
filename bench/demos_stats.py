"""Statistics of a demonstrations dataset (the reference set ships with its expert's statistics).

    python bench/demos_stats.py DATASET_DIR [--out DATASET_DIR/STATS.md] [--timings]

Reads only the manifest (``manifest.jsonl``, :func:`agents.demos.format.read_manifest`) and the shard
sizes: episodes by fleet size and terrain, the expert's status and termination, steps with the chain
up under ITM, J under ITM, violations, and bytes per episode. ``--timings`` also opens every shard for
its recorded wall times (``meta.timings``: expert and replay seconds per episode).
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from agents.demos.format import read_manifest  # noqa: E402


def stats_markdown(root: Path) -> str:
    """The statistics of the dataset in ``root`` as markdown."""
    entries = read_manifest(root)
    ok = [e for e in entries if e.get("status") == "ok"]
    failed = [e for e in entries if e.get("status") != "ok"]
    lines = [f"# Dataset statistics: {root.name}", "",
             f"episodes: {len(ok)} written, {len(failed)} failed (recorded with their reason)", ""]
    if failed:
        lines += [f"- failed {e.get('key')}: {str(e.get('reason', ''))[:160]}" for e in failed] + [""]
    if not ok:
        return "\n".join(lines) + "\n"
    by = Counter((int(e["n_uavs"]), str(e.get("terrain", "?"))) for e in ok)
    terrains = sorted({t for _, t in by})
    lines += ["| UAVs | " + " | ".join(terrains) + " | all |", "|---:|" + "---:|" * (len(terrains) + 1)]
    for k in sorted({k for k, _ in by}):
        row = [by.get((k, t), 0) for t in terrains]
        lines.append(f"| {k} | " + " | ".join(str(x) for x in row) + f" | {sum(row)} |")
    lines.append("")
    term = Counter(str((e.get("expert") or {}).get("termination", "?")) for e in ok)
    lines.append("expert termination: " + ", ".join(f"{k} {v}" for k, v in term.most_common()))
    chain = np.array([int(e.get("chain_steps_itm", 0)) for e in ok])
    steps = np.array([int(e.get("n_steps", 0)) for e in ok])
    J = np.array([float(e.get("J_itm", np.nan)) for e in ok])
    viol = sum(int(sum((e.get("violations") or {}).values())) for e in ok)
    sizes = [(root / e["shard"]).stat().st_size for e in ok if (root / e["shard"]).is_file()]
    lines += [
        f"steps with the chain up under ITM: {int(chain.sum())} of {int(steps.sum())} "
        f"({100.0 * chain.sum() / max(steps.sum(), 1):.1f} %); episodes with any: {int((chain > 0).sum())} of {len(ok)}",
        f"J under ITM: median {np.nanmedian(J):.1f}, range {np.nanmin(J):.1f} .. {np.nanmax(J):.1f}",
        f"violations (UAV-steps, every kind): {viol}",
        f"shard size: {np.mean(sizes) / 1000:.0f} kB per episode on average, {sum(sizes) / 1e6:.1f} MB in all" if sizes else "",
        "",
    ]
    return "\n".join(lines) + "\n"


def timings_markdown(root: Path) -> str:
    """Wall seconds per episode from the shards' ``meta.timings`` (expert + replay), by fleet size,
    and the demonstrations per hour and worker that their mean gives."""
    import json

    per_k: dict[int, list[float]] = {}
    for e in read_manifest(root):
        if e.get("status") != "ok" or not (root / e["shard"]).is_file():
            continue
        with np.load(root / e["shard"], allow_pickle=False) as z:
            t = json.loads(str(z["meta"])).get("timings") or {}
        if "total_s" in t:
            per_k.setdefault(int(e["n_uavs"]), []).append(float(t["total_s"]))
    every = np.array([x for v in per_k.values() for x in v])
    if every.size == 0:
        return "no timings recorded\n"
    lines = [f"seconds per episode (expert + replay), {every.size} episodes: median {np.median(every):.1f}, "
             f"mean {every.mean():.1f}, max {every.max():.1f}"]
    lines += [f"- {k} UAVs: {len(v)} episodes, median {np.median(v):.1f} s" for k, v in sorted(per_k.items())]
    lines.append(f"demonstrations per hour and worker (from the mean): {3600.0 / every.mean():.0f}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--out", default=None, help="write the markdown here too")
    ap.add_argument("--timings", action="store_true", help="also the wall seconds per episode (opens every shard)")
    a = ap.parse_args(argv)
    text = stats_markdown(Path(a.dataset))
    if a.timings:
        text += "\n" + timings_markdown(Path(a.dataset))
    if a.out:
        Path(a.out).write_text(text, encoding="utf-8")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
