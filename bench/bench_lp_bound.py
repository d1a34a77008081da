"""Root LP relaxation bound of the Tables II/III MILP with and without the travel cuts.

    python bench/bench_lp_bound.py                 # N = 100, R = 3500, the paper scenario
    python bench/bench_lp_bound.py -N 50 -R 3500

Every binary relaxed to [0, 1], solved with HiGHS; prints J's lower bound and the chain it claims.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines.milp.model import build_model  # noqa: E402
from baselines.milp.solve import lp_relaxation_bound  # noqa: E402
from bench.paper_instance import paper_instance  # noqa: E402


def lp_bound(model) -> tuple[float, float, float]:
    """(LP bound, sum of b_chain in the LP solution, seconds)."""
    t0 = time.perf_counter()
    bound, chain = lp_relaxation_bound(model)
    return bound, float(chain.sum()), time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-steps", "-N", type=int, default=100)
    ap.add_argument("--radius", "-R", type=float, default=3500.0)
    a = ap.parse_args(argv)
    inst = paper_instance(a.n_steps, a.radius)
    print(f"N = {a.n_steps}, R = {a.radius:g} m, paper scenario, compact formulation, HiGHS LP")
    print("| travel cuts | cut rows | LP bound on J | sum b_chain (of N) | build [s] | LP [s] |")
    print("|---|---:|---:|---:|---:|---:|")
    for cuts in (False, True):
        m = build_model(inst, formulation="compact", travel_cuts=cuts)
        bound, chain, t = lp_bound(m)
        print(f"| {'on' if cuts else 'off'} | {m.n_travel_cuts} | {bound:.2f} | {chain:.1f} | {m.build_time_s:.2f} | {t:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
