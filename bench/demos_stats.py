"""Statistics of a demonstrations dataset (the reference set ships with its expert's statistics).

    python bench/demos_stats.py DATASET_DIR [--out DATASET_DIR/STATS.md] [--timings] [--bounds [--workers N]]

Reads only the manifest (``manifest.jsonl``, :func:`agents.demos.format.read_manifest`) and the shard
sizes: episodes by fleet size and terrain, the expert's status and termination, steps with the chain
up under ITM, J under ITM, violations, and bytes per episode. ``--timings`` also opens every shard for
its recorded wall times (``meta.timings``: expert and replay seconds per episode). ``--bounds`` also
puts the chain-up steps beside the upper bound of the relay placement search
(:func:`envs.mission.placement.relay_placement`, ``chain_bound_steps``: no flight of the scenario
holds the chain on more steps where ``bound_proved``): the search is run again for every episode's
scenario (1-3 s each, on ``--workers`` processes) and its results kept in
``DATASET_DIR/placement_bounds.json`` (keyed by the scenario's SHA-256), so a second run reads them.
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


BOUNDS_JSON = "placement_bounds.json"


def _bound_of(meta_yaml: tuple[str, str | None]) -> dict[str, object]:
    """The placement search's verdict on one scenario (a worker: the YAML and the source folder)."""
    import yaml

    from envs.mission.world import World
    from envs.scenario.model import scenario_from_dict

    text, src = meta_yaml
    pl = World(scenario_from_dict(yaml.safe_load(text), source_dir=src)).placement
    return {"chain_bound_steps": int(pl.chain_bound_steps), "bound_proved": bool(pl.bound_proved),
            "scenario_class": str(pl.scenario_class), "found": bool(pl.found), "seconds": float(pl.seconds)}


def placement_bounds(root: Path, *, workers: int = 1) -> dict[str, dict[str, object]]:
    """scenario SHA-256 -> the placement search's verdict, for every successful episode of the
    dataset (read from :data:`BOUNDS_JSON` where it holds them; the rest computed and added)."""
    import json
    from concurrent.futures import ProcessPoolExecutor

    from agents.demos.format import read_shard_meta

    f = root / BOUNDS_JSON
    have: dict[str, dict[str, object]] = json.loads(f.read_text()) if f.is_file() else {}
    todo: dict[str, tuple[str, str | None]] = {}
    for e in read_manifest(root):
        sha = str(e.get("scenario_sha256"))
        if e.get("status") != "ok" or sha in have or sha in todo:
            continue
        meta = read_shard_meta(root / e["shard"])
        todo[sha] = (meta["scenario_yaml"], str(Path(meta["path"]).parent) if meta.get("path") else None)
    if todo:
        from tqdm import tqdm

        import multiprocessing

        with ProcessPoolExecutor(max_workers=max(1, workers), mp_context=multiprocessing.get_context("spawn")) as pool:
            for sha, res in tqdm(zip(todo, pool.map(_bound_of, todo.values())), total=len(todo),
                                 desc="placement bounds", unit="scenario", file=sys.stderr):
                have[sha] = res
        tmp = f.with_suffix(".json.partial")
        tmp.write_text(json.dumps(have, indent=1, sort_keys=True), encoding="utf-8")
        tmp.replace(f)
    return have


def bounds_markdown(root: Path, bounds: dict[str, dict[str, object]]) -> str:
    """Chain-up steps as a fraction of the mission and of the placement bound, by fleet size and terrain."""
    ok = [e for e in read_manifest(root) if e.get("status") == "ok" and str(e.get("scenario_sha256")) in bounds]
    if not ok:
        return "no placement bounds\n"

    def line(name: str, es: list[dict]) -> str:
        chain = sum(int(e.get("chain_steps_itm", 0)) for e in es)
        steps = sum(int(e.get("n_steps", 0)) for e in es)
        bound = sum(int(bounds[str(e["scenario_sha256"])]["chain_bound_steps"]) for e in es)
        proved = sum(bool(bounds[str(e["scenario_sha256"])]["bound_proved"]) for e in es)
        return (f"| {name} | {len(es)} | {chain} | {100.0 * chain / max(steps, 1):.1f} % | {bound} | "
                f"{100.0 * chain / bound:.1f} % | {proved} |" if bound else f"| {name} | {len(es)} | {chain} | "
                f"{100.0 * chain / max(steps, 1):.1f} % | 0 | – | {proved} |")

    lines = ["Chain-up steps under ITM as a fraction of the mission (N steps per episode) and of the upper bound",
             "of the relay placement search (envs.mission.placement: the steps from the first at which the",
             "placement can be reached and held to the end; proved: no flight holds more, where the search",
             "proves it):", "",
             "| episodes | n | chain-up steps | of the mission | bound | of the bound | bound proved |",
             "|---|---:|---:|---:|---:|---:|---:|", line("all", ok)]
    for k in sorted({int(e["n_uavs"]) for e in ok}):
        lines.append(line(f"{k} UAVs", [e for e in ok if int(e["n_uavs"]) == k]))
    for t in sorted({str(e.get("terrain")) for e in ok}):
        lines.append(line(t, [e for e in ok if str(e.get("terrain")) == t]))
    classes = {}
    for e in ok:
        c = str(bounds[str(e["scenario_sha256"])]["scenario_class"])
        classes[c] = classes.get(c, 0) + 1
    lines += ["", "scenario classes (placement search): " + ", ".join(f"{k} {v}" for k, v in sorted(classes.items()))]
    return "\n".join(lines) + "\n"


def timings_markdown(root: Path) -> str:
    """Wall seconds per episode from the shards' ``meta.timings`` (``total_s``: the scenario's
    sampling, the expert and the replay), by fleet size, and the demonstrations per hour and worker
    that their mean gives."""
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
    lines = [f"seconds per episode (scenario sampling + expert + replay), {every.size} episodes: median {np.median(every):.1f}, "
             f"mean {every.mean():.1f}, max {every.max():.1f}"]
    lines += [f"- {k} UAVs: {len(v)} episodes, median {np.median(v):.1f} s" for k, v in sorted(per_k.items())]
    lines.append(f"demonstrations per hour and worker (from the mean): {3600.0 / every.mean():.0f}")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("dataset")
    ap.add_argument("--out", default=None, help="write the markdown here too")
    ap.add_argument("--timings", action="store_true", help="also the wall seconds per episode (opens every shard)")
    ap.add_argument("--bounds", action="store_true",
                    help=f"also the chain-up steps against the placement bound (kept in DATASET/{BOUNDS_JSON})")
    ap.add_argument("--workers", type=int, default=1, help="processes for --bounds' placement searches")
    a = ap.parse_args(argv)
    text = stats_markdown(Path(a.dataset))
    if a.bounds:
        text += "\n" + bounds_markdown(Path(a.dataset), placement_bounds(Path(a.dataset), workers=a.workers))
    if a.timings:
        text += "\n" + timings_markdown(Path(a.dataset))
    if a.out:
        Path(a.out).write_text(text, encoding="utf-8")
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
