"""Where the time of one Algorithm 3 iteration goes outside the solver: model building, the radius
update in place, the warm starts, writing the model to the solver.

    python bench/bench_milp_build.py            # the paper scenario, N = 50, R = 4500 m (README's main job)
    python bench/bench_milp_build.py -N 100
    python bench/bench_milp_build.py --suite configs/planner_suite.yaml --case k4_s1   # a sampled case

Each figure is one run (seconds, wall clock); the radius updates are the two kinds the planner
makes: every step's radii cut at once (its first iterations) and two hop-steps cut (its last).
The routing grid's TIN heights inside the constructive start are timed apart, computed and
memoised (``TINArrays.memo``, which the instances of a planner run share). The last
rows hand the model to SCIP two ways, PuLP's (the planner's) and as an LP file written from PuLP's
rows and read by SCIP, and say whether SCIP then holds the same model (the two models written by
SCIP in its own format, compared line by line).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import pulp  # noqa: E402

from baselines.milp.constructive import _cell_max_heights, constructive_start  # noqa: E402
from baselines.milp.model import build_model  # noqa: E402
from baselines.milp.solve import polish_start  # noqa: E402
from bench._machine import cpu_model, loadavg  # noqa: E402
from bench.paper_instance import paper_instance  # noqa: E402


def timed(f: Callable[[], Any]) -> tuple[float, Any]:
    """(seconds, result) of one call."""
    t0 = time.perf_counter()
    out = f()
    return time.perf_counter() - t0, out


def write_lp_file(problem: pulp.LpProblem, path: Path) -> None:
    """``problem`` in the CPLEX LP format, every number as Python's shortest exact repr: the
    objective over every variable in PuLP's column order, the rows in PuLP's order with their terms
    in PuLP's order, the bounds, then integers with bounds within [0, 1] as binaries."""
    cols = problem.variables()
    obj = problem.objective
    sense = {pulp.LpConstraintLE: "<=", pulp.LpConstraintGE: ">=", pulp.LpConstraintEQ: "="}

    def binary(v: pulp.LpVariable) -> bool:
        return (v.cat == pulp.LpInteger and v.lowBound is not None and v.upBound is not None
                and v.lowBound >= 0 and v.upBound <= 1)

    out = ["Minimize\n obj: ", " ".join(f"+ {float(obj.get(v, 0.0))!r} {v.name}" for v in cols), "\nSubject To\n"]
    for name, c in problem._constraints.items():
        terms = " ".join(f"+ {float(a)!r} {v.name}" for v, a in c.items())
        out.append(f" {name}: {terms} {sense[c.sense]} {float(-c.constant)!r}\n")
    out.append("Bounds\n")
    for v in cols:
        if binary(v) and v.lowBound == 0 and v.upBound == 1:
            continue
        lo = "-inf" if v.lowBound is None else repr(float(v.lowBound))
        hi = "+inf" if v.upBound is None else repr(float(v.upBound))
        out.append(f" {lo} <= {v.name} <= {hi}\n")
    out.append("Binaries\n" + "".join(f" {v.name}\n" for v in cols if binary(v)))
    out.append("Generals\n" + "".join(f" {v.name}\n" for v in cols if v.cat == pulp.LpInteger and not binary(v)))
    out.append("End\n")
    path.write_text("".join(out))


def same_scip_model(a: Any, b: Any, folder: Path) -> str:
    """Whether two pyscipopt models are the same model: both written in SCIP's CIP format and
    compared line by line (the problem's name aside). ``"yes"`` or ``"no: ..."`` with the first
    differing line."""
    fa, fb = folder / "a.cip", folder / "b.cip"
    a.writeProblem(str(fa))
    b.writeProblem(str(fb))
    la, lb = fa.read_text().splitlines(), fb.read_text().splitlines()
    for k, (x, y) in enumerate(zip(la, lb)):
        if x != y and not x.strip().startswith("Problem name"):
            return f"no: line {k + 1} is `{x.strip()[:60]}` against `{y.strip()[:60]}`"
    return "yes" if len(la) == len(lb) else f"no: {len(la)} against {len(lb)} lines"


def _instance(a: argparse.Namespace) -> tuple[Any, str]:
    """The instance to measure and its description."""
    if a.case is None:
        return paper_instance(a.n_steps, a.radius), f"paper scenario, N = {a.n_steps}, R = {a.radius:g} m"
    from baselines.scenario_instance import instance_from_scenario
    from bench.bench_planner_suite import case_scenario, load_suite
    from envs.mission.world import World

    suite = load_suite(a.suite)
    case = next((c for c in suite["cases"] if c["name"] == a.case), None)
    if case is None:
        raise SystemExit(f"--case: no case {a.case!r} in {a.suite}")
    world = World(case_scenario(case, suite.get("horizon_s"), suite.get("raise_starts", False)))
    inst = instance_from_scenario(world)
    return inst, f"case {a.case} of {a.suite}, N = {inst.n_steps}, R = {float(inst.r_con_m.max()):g} m"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-steps", "-N", type=int, default=50, help="the paper scenario's horizon in steps (default 50)")
    ap.add_argument("--radius", "-R", type=float, default=4500.0, help="the paper scenario's radius, m (default 4500)")
    ap.add_argument("--suite", default="configs/planner_suite.yaml", help="planner suite of --case")
    ap.add_argument("--case", default=None, help="a case of --suite instead of the paper scenario")
    a = ap.parse_args(argv)
    from envs.core.provenance import code_version

    started = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    load_before = loadavg()
    inst, what = _instance(a)
    kw: dict[str, Any] = dict(formulation="compact", preprocess_tin=True)  # configs/planner.yaml
    r0 = inst.r_con_m - 0.01  # the planner's radius margin
    rows: list[tuple[str, str]] = []

    def row(name: str, seconds: float) -> None:
        rows.append((name, f"{seconds:.3f}"))

    t, m = timed(lambda: build_model(inst.replace(r_con_m=r0), **kw))
    row("build_model (fresh; also inside the constructive start's LP polish)", t)
    r1 = r0.copy()
    r1[::2, :] -= 100.0
    t, steps = timed(lambda: m.set_radii(r1))
    row(f"model.set_radii: every step's radii cut ({steps.size} steps rebuilt)", t)
    t, _ = timed(lambda: build_model(inst.replace(r_con_m=r1), **kw))
    row("build_model for the same radii (what set_radii replaces)", t)
    r2 = r1.copy()
    r2[3, 10] -= 100.0
    r2[2, 11] -= 100.0
    t, steps = timed(lambda: m.set_radii(r2))
    row(f"model.set_radii: two hop-steps cut ({steps.size} steps rebuilt)", t)
    t, _ = timed(lambda: m.set_chain_bound(400.0))
    row("model.set_chain_bound", t)
    t, (pos, vel) = timed(lambda: constructive_start(inst.replace(r_con_m=r2)))
    row("constructive_start (the planner computes it every iteration)", t)
    tight = inst.tightened()
    grid = dict(inst=tight, lo=tight.area_min_m[:2] + 10.0, nx=70, ny=70, cell=100.0)
    tight.tin_data.memo.clear()
    t, _ = timed(lambda: _cell_max_heights(**grid))
    row("... in it, the TIN's highest point in each cell of a 70 x 70 routing grid: computed", t)
    t, _ = timed(lambda: _cell_max_heights(**grid))
    row("... the same, memoised on the TIN (every later solve of a run; copies of an instance share its TIN arrays)", t)
    t, vals = timed(lambda: m.start_values(pos, vel))
    row("model.start_values (one start)", t)
    t, _ = timed(lambda: m.start_violations(vals))
    row("model.start_violations (one start)", t)
    t, _ = timed(lambda: polish_start(m, vals, time_limit_s=10.0, free=m.connectivity_binaries()))
    row("carry-over: polish_start with the chain free (HiGHS build + MIP, limit 10 s)", t)
    t, _ = timed(lambda: pulp.SCIP_PY(msg=False).buildSolverModel(m.problem))
    row("writing the model to SCIP through PuLP (inside each solve's time; the planner's way)", t)
    import pyscipopt

    with tempfile.TemporaryDirectory() as tmp:
        lp_path = Path(tmp) / "model.lp"
        t, _ = timed(lambda: write_lp_file(m.problem, lp_path))
        row("the same model as an LP file from PuLP's rows: writing it", t)
        from_file = pyscipopt.Model()
        from_file.hideOutput()
        t, _ = timed(lambda: from_file.readProblem(str(lp_path)))
        row("... SCIP reading it", t)
        rows.append(("... SCIP then holds the same model as through PuLP", same_scip_model(m.problem.solverModel, from_file, Path(tmp))))
    args = " ".join(argv if argv is not None else sys.argv[1:])
    print(f"`python bench/bench_milp_build.py{' ' + args if args else ''}`")
    print()
    print(f"- {what}, compact + Algorithm 2; {m.size()}")
    print(f"- code {code_version()}; started {started}; machine {cpu_model()}, {os.cpu_count()} cores;"
          f" load average {load_before} before, {loadavg()} after")
    print()
    print("| step | seconds |")
    print("|---|---:|")
    for name, value in rows:
        print(f"| {name} | {value} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
