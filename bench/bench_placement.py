"""The relay placement search (:func:`envs.mission.placement.relay_placement`) on sampled
scenarios: seconds a search, ITM links evaluated, the scenario class, the hold step and the
chain-up bound, and the relay task's rejection rates per terrain and carrier.

    python bench/bench_placement.py                       # 2, 3 and 4 UAVs, seeds 0-7 (task "any")
    python bench/bench_placement.py --seeds 0:16 --out bench/results/placement

Each search runs once in this process after one warm-up search (numba's compilation is cached on
disk, so the warm-up only loads it). Writes ``OUT.md`` and ``OUT.json`` with the machine, the code
version and the load average before and after.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model, loadavg  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", default="0:8", help="sampler seeds START:STOP per fleet size (default 0:8)")
    ap.add_argument("--uavs", default="2,3,4", help="fleet sizes (default 2,3,4)")
    ap.add_argument("--relay-seeds", default="0:6", help="seeds of the relay-task rejection count (default 0:6)")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "placement"), help="output stem")
    args = ap.parse_args(argv)
    lo, hi = (int(x) for x in args.seeds.split(":"))
    rlo, rhi = (int(x) for x in args.relay_seeds.split(":"))
    uavs = [int(x) for x in args.uavs.split(",")]

    from envs.core.provenance import code_version
    from envs.mission.placement import relay_placement
    from envs.mission.world import World
    from envs.scenario.model import default_scenario
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    load_before = loadavg()
    relay_placement(World(default_scenario()))  # warm-up: load the compiled kernels
    rows = []
    for k in uavs:
        sampler = ScenarioSampler(SamplerConfig(n_uavs=k, task="any"))
        for seed in range(lo, hi):
            sc = sampler.sample(seed)
            world = World(sc)
            world.link_model  # built outside the timing
            t0 = time.perf_counter()
            pl = relay_placement(world)
            rows.append({"n_uavs": k, "seed": seed, "terrain": sc.terrain.dem.removeprefix("embedded:"),
                         "f_mhz": sc.radio.itm.f_mhz, "class": pl.scenario_class, "hold_step": pl.hold_step,
                         "bound": pl.chain_bound_steps, "links": pl.links_evaluated, "seconds": time.perf_counter() - t0,
                         "repairs": pl.repairs, "worst_margin_db": pl.worst_margin_db})
            print(f"# k{k} s{seed}: {pl.summary()}", file=sys.stderr, flush=True)
    relay = ScenarioSampler(SamplerConfig(n_uavs=(2, 4), task="relay"))
    t0 = time.perf_counter()
    for seed in range(rlo, rhi):
        relay.sample(seed)
    relay_s = time.perf_counter() - t0
    rates = relay.rejection_rates()
    machine = {"cpu": cpu_model(), "load_before": load_before, "load_after": loadavg(), "code": code_version(),
               "date_utc": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"machine": machine, "rows": rows, "relay_rates": rates,
                                                    "relay_seconds": relay_s}, indent=1, default=str))
    md = [f"# Relay placement search (`python bench/bench_placement.py --seeds {args.seeds} --uavs {args.uavs} "
          f"--relay-seeds {args.relay_seeds}`)", "",
          f"code {machine['code']}, {machine['date_utc']}, {machine['cpu']}, load {load_before} before, "
          f"{machine['load_after']} after", "",
          "| UAVs | searches | seconds median | seconds max | ITM links median | classes |",
          "|---:|---:|---:|---:|---:|---|"]
    for k in uavs:
        mine = [r for r in rows if r["n_uavs"] == k]
        classes = {c: sum(r["class"] == c for r in mine) for c in sorted({r["class"] for r in mine})}
        md.append(f"| {k} | {len(mine)} | {statistics.median(r['seconds'] for r in mine):.2f} | "
                  f"{max(r['seconds'] for r in mine):.2f} | {statistics.median(r['links'] for r in mine):,.0f} | "
                  + ", ".join(f"{c} {n}" for c, n in classes.items()) + " |")
    md += ["", f"Relay task (`SamplerConfig(n_uavs=(2, 4), task=\"relay\")`, seeds {rlo}-{rhi - 1}): "
           f"{relay_s / max(rhi - rlo, 1):.1f} s a scenario; attempts by terrain and carrier:", "",
           "| terrain | MHz | attempts | accepted | outcomes |", "|---|---:|---:|---:|---|"]
    for r in rates:
        shares = ", ".join(f"{k.removeprefix('share_')} {v:.0%}" for k, v in r.items() if k.startswith("share_"))
        md.append(f"| {r['terrain']} | {r['f_mhz']:g} | {r['attempts']} | {r['accepted']} | {shares} |")
    out.with_suffix(".md").write_text("\n".join(md) + "\n")
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
