"""Where the time of one Algorithm 3 iteration goes outside the solver: model building, the radius
update in place, the warm starts, writing the model to the solver.

    python bench/bench_milp_build.py            # the paper scenario, N = 50, R = 4500 m (README's main job)
    python bench/bench_milp_build.py -N 100

Each figure is one run (seconds, wall clock); the radius updates are the two kinds the planner
makes: every step's radii cut at once (its first iterations) and two hop-steps cut (its last).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from typing import Any, Callable

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pulp  # noqa: E402

from baselines.milp.constructive import constructive_start  # noqa: E402
from baselines.milp.model import build_model  # noqa: E402
from baselines.milp.solve import polish_start  # noqa: E402
from bench._machine import cpu_model, loadavg  # noqa: E402
from bench.paper_instance import paper_instance  # noqa: E402


def timed(f: Callable[[], Any]) -> tuple[float, Any]:
    """(seconds, result) of one call."""
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-steps", "-N", type=int, default=50)
    ap.add_argument("--radius", "-R", type=float, default=4500.0)
    a = ap.parse_args(argv)
    inst = paper_instance(a.n_steps, a.radius)
    kw: dict[str, Any] = dict(formulation="compact", preprocess_tin=True)  # configs/planner.yaml
    r0 = inst.r_con_m - 0.01  # the planner's radius margin
    rows: list[tuple[str, float]] = []
    t, m = timed(lambda: build_model(inst.replace(r_con_m=r0), **kw))
    rows.append(("build_model (fresh; also inside the constructive start's LP polish)", t))
    r1 = r0.copy()
    r1[::2, :] -= 100.0
    t, steps = timed(lambda: m.set_radii(r1))
    rows.append((f"model.set_radii: every step's radii cut ({steps.size} steps rebuilt)", t))
    t, _ = timed(lambda: build_model(inst.replace(r_con_m=r1), **kw))
    rows.append(("build_model for the same radii (what set_radii replaces)", t))
    r2 = r1.copy()
    r2[3, 10] -= 100.0
    r2[2, 11] -= 100.0
    t, steps = timed(lambda: m.set_radii(r2))
    rows.append((f"model.set_radii: two hop-steps cut ({steps.size} steps rebuilt)", t))
    t, _ = timed(lambda: m.set_chain_bound(400.0))
    rows.append(("model.set_chain_bound", t))
    t, (pos, vel) = timed(lambda: constructive_start(inst.replace(r_con_m=r2)))
    rows.append(("constructive_start (the planner computes it every iteration)", t))
    t, vals = timed(lambda: m.start_values(pos, vel))
    rows.append(("model.start_values (one start)", t))
    t, _ = timed(lambda: m.start_violations(vals))
    rows.append(("model.start_violations (one start)", t))
    t, _ = timed(lambda: polish_start(m, vals, time_limit_s=10.0, free=m.connectivity_binaries()))
    rows.append(("carry-over: polish_start with the chain free (HiGHS build + MIP, limit 10 s)", t))
    t, _ = timed(lambda: pulp.SCIP_PY(msg=False).buildSolverModel(m.problem))
    rows.append(("writing the model to SCIP (inside each solve's time)", t))
    print(f"paper scenario, N = {a.n_steps}, R = {a.radius:g} m, compact + Algorithm 2; {m.size()}")
    print(f"machine: {cpu_model()}, {os.cpu_count()} cores, load average {loadavg()}")
    print("| step | seconds |")
    print("|---|---:|")
    for name, sec in rows:
        print(f"| {name} | {sec:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
