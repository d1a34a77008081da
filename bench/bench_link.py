"""Benchmark of the link model (envs/radio/link.py) on the paper scenario.

Measures
  1. ``LinkModel.evaluate`` end to end (hop end points, one batched profile extraction, the
     two-direction ITM batch, budget check), random UAV positions, batches of T = 1 and
     T = 1000 steps: median microseconds per directed hop (6 per step for 2 UAVs).
  2. Terrain profile extraction (``Terrain.profiles``) + ``itm_p2p_batch`` per link, for random
     segments on the paper terrain with the step chosen to give exactly 100, 300 and 600 points.

Prints a Markdown table and the machine. Run from the repository root:

    python bench/bench_link.py [--repeats N]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model, loadavg  # noqa: E402

from envs.radio.itm import itm_p2p_batch  # noqa: E402
from envs.mission.world import World  # noqa: E402
from envs.radio.link import LinkModel  # noqa: E402
from envs.scenario.model import load_scenario  # noqa: E402


def random_nodes(world: World, rng: np.random.Generator, t: int) -> np.ndarray:
    """(t, n_nodes, 3): stations fixed, UAVs uniform over the area at 100 m AGL .. ceiling."""
    sc = world.scenario
    terrain = world.terrain
    st = world.stations_m
    n_p = sc.n_uavs
    a = sc.area
    out = np.empty((t, n_p + 2, 3))
    out[:, 0] = st[0]
    out[:, -1] = st[1]
    xy = np.stack(
        [rng.uniform(a.x_min, a.x_max, (t, n_p)), rng.uniform(a.y_min, a.y_max, (t, n_p))], axis=-1
    )
    g = terrain.height(xy[..., 0], xy[..., 1])
    lo = g + sc.safety.d_tin_m
    out[:, 1:-1, :2] = xy
    out[:, 1:-1, 2] = lo + rng.uniform(0.0, 1.0, (t, n_p)) * np.maximum(a.z_max - lo, 0.0)
    return out


def time_calls(fn, n_calls: int, repeats: int) -> list[float]:
    """Seconds per call, one sample per repeat (each repeat runs ``n_calls`` calls)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(n_calls):
            fn()
        out.append((time.perf_counter() - t0) / n_calls)
    return out


def bench_evaluate(world: World, lm: LinkModel, t: int, repeats: int, rng) -> tuple[float, float, int]:
    pool = [random_nodes(world, rng, t) for _ in range(16 if t == 1 else 4)]
    lm.evaluate(pool[0])  # compile / warm up
    it = iter(range(10**12))

    def call():
        lm.evaluate(pool[next(it) % len(pool)])

    n_calls = 2000 if t == 1 else 5
    samples = time_calls(call, n_calls, repeats)
    per_hop = [s / (t * lm.n_hops) * 1e6 for s in samples]
    return statistics.median(per_hop), min(per_hop), t * lm.n_hops


def bench_profiles_itm(world: World, lm: LinkModel, n_points: int, n_links: int, repeats: int, rng):
    terrain = world.terrain
    a = world.scenario.area
    lo = np.array([a.x_min, a.y_min])
    hi = np.array([a.x_max, a.y_max])
    a_xy = rng.uniform(lo, hi, (n_links, 2))
    b_xy = rng.uniform(lo, hi, (n_links, 2))
    d = np.linalg.norm(b_xy - a_xy, axis=1)
    keep = d > 500.0
    a_xy, b_xy, d = a_xy[keep], b_xy[keep], d[keep]
    n = a_xy.shape[0]
    step = d / (n_points - 1) * (1.0 + 1e-9)  # exactly n_points - 1 intervals
    h_tx = rng.uniform(10.0, 400.0, n)
    h_rx = rng.uniform(10.0, 400.0, n)
    params = lm.itm_params
    elev, npts, st = terrain.profiles(a_xy, b_xy, step)
    assert np.all(npts == n_points), np.unique(npts)
    itm_p2p_batch(elev, npts, st, h_tx, h_rx, params)  # warm up

    itm_p2p_batch(elev, npts, st, h_tx, h_rx, params, parallel=False)

    prof, full, serial = [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        elev, npts, st = terrain.profiles(a_xy, b_xy, step)
        t1 = time.perf_counter()
        itm_p2p_batch(elev, npts, st, h_tx, h_rx, params)
        t2 = time.perf_counter()
        itm_p2p_batch(elev, npts, st, h_tx, h_rx, params, parallel=False)
        t3 = time.perf_counter()
        prof.append((t1 - t0) / n * 1e6)
        full.append((t2 - t0) / n * 1e6)
        serial.append((t1 - t0 + t3 - t2) / n * 1e6)
    return statistics.median(prof), statistics.median(full), statistics.median(serial), n


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--scenario", default=str(ROOT / "configs" / "paper.yaml"))
    args = ap.parse_args(argv)
    rng = np.random.default_rng(20240924)
    load0 = loadavg()

    world = World(load_scenario(args.scenario, check_terrain=False))
    sc, lm = world.scenario, world.link_model

    print(f"# bench_link: {Path(args.scenario).name}, {sc.n_uavs} UAVs, {lm.n_hops} directed hops, "
          f"profile step {lm.profile_step_m:g} m, f = {lm.f_mhz:g} MHz\n")
    print("| what | batch | median us | min us | per |")
    print("|---|---|---:|---:|---|")
    for t in (1, 1000):
        med, mn, n = bench_evaluate(world, lm, t, args.repeats, rng)
        print(f"| LinkModel.evaluate, random UAVs | T = {t} ({n} directed hops) | {med:.2f} | {mn:.2f} | directed hop |")
    for n_points in (100, 300, 600):
        prof, full, serial, n = bench_profiles_itm(world, lm, n_points, 1000, args.repeats, rng)
        print(f"| Terrain.profiles, {n_points} points | {n} links | {prof:.2f} | | link |")
        print(f"| Terrain.profiles + itm_p2p_batch (default: threaded), {n_points} points | {n} links | {full:.2f} | | link |")
        print(f"| Terrain.profiles + itm_p2p_batch(parallel=False), {n_points} points | {n} links | {serial:.2f} | | link |")

    import numba

    print(
        f"\nMachine: {platform.system()} {platform.machine()}, nproc = {os.cpu_count()}, CPU: {cpu_model()}, "
        f"Python {platform.python_version()}, numpy {np.__version__}, numba {numba.__version__} "
        f"(threads {numba.get_num_threads()}), load average before/after {load0} / {loadavg()}. "
        f"Medians over {args.repeats} repeats; times include Python call overhead."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
