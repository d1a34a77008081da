"""The MILP's TIN: model size against vertex count, and admissibility and room on sampled scenarios.

    python bench/bench_tin.py                      # both tables
    python bench/bench_tin.py --sizes 16 64        # model sizes only for these vertex counts
    python bench/bench_tin.py --seeds 0            # skip the sampled scenarios

Model sizes: the paper scenario (N = 50, two UAVs), an upper TIN of the given vertex budget, the
``compact`` model with the planner's Algorithm 2 fixings. Sampled scenarios: ``ScenarioSampler``
seeds ``0..seeds-1`` for 2, 3 and 4 UAVs; a scenario is admissible when every start lies at or
above ``TIN + d_TIN`` (its own ``World.tin``) and under ``z_max``; the room is the TIN's height
over the real terrain within ``focus_radius_m`` of a start or the base-target segment.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines.milp.model import build_model  # noqa: E402
from baselines.scenario_instance import instance_from_scenario  # noqa: E402
from envs.mission.world import World  # noqa: E402
from envs.scenario.model import default_scenario  # noqa: E402
from envs.scenario.sampler import SamplerConfig, ScenarioSampler  # noqa: E402
from envs.terrain.tin import build_tin, tolerance_grid  # noqa: E402


def size_table(budgets: list[int]) -> None:
    """Model size and build time of the paper's N = 50 MILP per TIN vertex budget."""
    world = World(default_scenario())
    base = instance_from_scenario(world)
    print(f"## Model size against TIN vertices (paper scenario, N = {base.n_steps}, {base.n_uav} UAVs, compact)\n")
    print("| vertices | triangles | max over-estimate (m) | TIN build (s) | terrain binaries (free) "
          "| binaries (free) | rows | model build (s) |")
    print("|---|---|---|---|---|---|---|---|")
    for m in budgets:
        t0 = time.perf_counter()
        tin = build_tin(world.terrain, max_vertices=m, bound="upper")
        t_tin = time.perf_counter() - t0
        model = build_model(base.replace(tin=tin), formulation="compact", preprocess_tin=True)
        tb = [v for v in np.asarray(model.b_tin).ravel() if v is not None]
        free = sum(1 for v in tb if v.upBound is None or v.upBound > 0)
        s = model.size()
        print(f"| {tin.n_vertices} | {tin.n_triangles} | {tin.max_error_m:.0f} | {t_tin:.2f} | {len(tb)} ({free}) "
              f"| {s['binaries']} ({s['free_binaries']}) | {s['constraints']} | {model.build_time_s:.2f} |")


def sampled_table(n_seeds: int) -> None:
    """Admissibility, TIN size and room over sampled scenarios."""
    print(f"\n## Sampled scenarios (seeds 0..{n_seeds - 1}, n_uavs 2, 3, 4; the default TINSpec)\n")
    print("| n_uavs | scenarios | every start admissible | min start - (TIN + d_TIN) (m) | vertices (mean / max) "
          "| TIN over terrain near the focus, mean (m) | TIN build mean / max (s) |")
    print("|---|---|---|---|---|---|---|")
    for k in (2, 3, 4):
        sampler = ScenarioSampler(SamplerConfig(n_uavs=k))
        ok, worst, nv, over, times = 0, np.inf, [], [], []
        for seed in range(n_seeds):
            sc = sampler.sample(seed)
            world = World(sc)
            t0 = time.perf_counter()
            tin = world.tin
            times.append(time.perf_counter() - t0)
            st = sc.starts_m
            d = st[:, 2] - (tin.height(st[:, 0], st[:, 1]) + sc.safety.d_tin_m)
            ok += bool(np.all(d >= 0) and np.all(st[:, 2] <= sc.area.z_max))
            worst = min(worst, float(d.min()))
            nv.append(tin.n_vertices)
            over.append(_focus_over_estimate(world))
        print(f"| {k} | {n_seeds} | {ok} | {worst:.1f} | {np.mean(nv):.0f} / {max(nv)} | {np.mean(over):.0f} "
              f"| {np.mean(times):.2f} / {max(times):.2f} |")


def _focus_over_estimate(world: World) -> float:
    """Mean TIN height over the terrain at the grid points near the starts and the corridor, metres."""
    sc, t = world.scenario, world.terrain
    g = tolerance_grid(t, None, focus_tolerance_m=1.0, focus_points_m=sc.starts_m[:, :2],
                       focus_segments_m=world.stations_m[:, :2].reshape(1, 2, 2),
                       focus_radius_m=sc.milp.tin.focus_radius_m)
    x0, x1, y0, y1 = t.area_m
    inside = np.zeros(g.shape, dtype=bool)
    inside[np.ix_((t.y_m >= y0) & (t.y_m <= y1), (t.x_m >= x0) & (t.x_m <= x1))] = True
    near = np.isfinite(g) & inside
    gx, gy = np.meshgrid(t.x_m, t.y_m)
    return float(np.mean(world.tin.height(gx[near], gy[near]) - t.elevation_m[near]))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[16, 32, 48, 64, 96, 128])
    ap.add_argument("--seeds", type=int, default=40)
    a = ap.parse_args(argv)
    if a.sizes:
        size_table(a.sizes)
    if a.seeds > 0:
        sampled_table(a.seeds)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
