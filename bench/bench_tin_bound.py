"""Does the planner's upper TIN stay above the real terrain between grid points?

    python bench/bench_tin_bound.py [--lattice 500] [--out bench/results/tin_bound.md]

For every case of the planner suite (``configs/planner_suite.yaml``): the scenario's own TIN
(``World.tin``), ``min(TIN - terrain)`` over a ``lattice x lattice`` grid of points covering the
scenario's area, edges included (the terrain is the bilinear ``Terrain.height``; negative: the
TIN lies under the terrain there), the bound the TIN module states for that residual (a quarter of
the largest cell twist of the crop), the TIN's mean absolute error at the grid points and its
vertex count. Prints a markdown table; ``--out`` also writes it.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench.bench_planner_suite import DEFAULT_SUITE, case_scenario, load_suite  # noqa: E402


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lattice", type=int, default=500, help="points per side of the lattice (default 500)")
    ap.add_argument("--out", default=None, help="also write the table to this markdown file")
    a = ap.parse_args(argv)
    from envs.mission.world import World

    lines = ["| case | vertices | min TIN - terrain [m] | stated residual bound [m] | mean abs error [m] |",
             "|---|---:|---:|---:|---:|"]
    worst = np.inf
    t0 = time.perf_counter()
    for case in load_suite(DEFAULT_SUITE)["cases"]:
        sc = case_scenario(case)
        world = World(sc)
        tin, terrain = world.tin, world.terrain
        xx, yy = np.meshgrid(np.linspace(sc.area.x_min, sc.area.x_max, a.lattice),
                             np.linspace(sc.area.y_min, sc.area.y_max, a.lattice))
        gap = float((tin.height(xx.ravel(), yy.ravel()) - terrain.height(xx.ravel(), yy.ravel())).min())
        z = terrain.elevation_m
        twist = float(np.abs(z[:-1, :-1] - z[1:, :-1] - z[:-1, 1:] + z[1:, 1:]).max()) / 4.0
        worst = min(worst, gap)
        lines.append(f"| {case['name']} | {tin.n_vertices} | {gap:.2f} | {twist:.2f} | {tin.mean_abs_error_m:.1f} |")
    lines += ["", f"worst: {worst:.2f} m over {len(lines) - 2} cases ({a.lattice} x {a.lattice} lattice each, "
              f"{time.perf_counter() - t0:.0f} s)"]
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
