"""Benchmark one MILP solve (a script, not a test; a solve may take many minutes).

Examples (from the repository root):

    python bench/bench_milp.py --n-steps 50 --radius 4500 --time-limit 120 --solver SCIP
    python bench/bench_milp.py --n-steps 10 --radius 4200 --formulation paper --solver HIGHS --no-warm-start
    python bench/bench_milp.py --sizes 10 50 100            # model sizes only, both formulations
    python bench/bench_milp.py --factory mypkg.scen:paper_instance --n-steps 50

It prints the configuration, model size, build time, the constructive start (time, J), the solve
status, J, best bound, gap, solve time, peak memory (``ru_maxrss``) and the independent check of the
plan, and optionally writes them as JSON (``--json``).

The scenario comes from an ``instance_factory(n_steps, r_con_m, **kwargs) -> MILPInstance``; the
default is :func:`baselines.milp.synthetic.synthetic_instance`, a stand-in for the paper's section V
scenario (7 km x 7 km, base (6000, 1000, 150), target (2000, 6000, 10), no-fly (3500, 5000, 3500,
5000, 0, 500), UAVs at (6000, 5500, 250) and (6000, 5000, 250), Table I parameters, a 16-vertex TIN
of a synthetic hilly surface), so that the script runs standalone. ``--factory module:function``
plugs in another one (e.g. the real paper scenario once the planner assembles it).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import platform
import resource
import sys
import time
from typing import Any, Callable

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from baselines.milp.check import check_solution  # noqa: E402
from baselines.milp.constructive import constructive_plan  # noqa: E402
from baselines.milp.instance import MILPInstance  # noqa: E402
from baselines.milp.model import build_model  # noqa: E402
from baselines.milp.solve import SolverOptions, solve  # noqa: E402
from baselines.milp.synthetic import synthetic_instance  # noqa: E402

InstanceFactory = Callable[..., MILPInstance]


def _peak_rss_mb() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return r / 1024.0 if sys.platform != "darwin" else r / (1024.0 * 1024.0)  # KiB on Linux, B on macOS


def load_factory(spec: str | None) -> InstanceFactory:
    """``"module:function"`` -> the function; None -> the synthetic stand-in."""
    if not spec:
        return synthetic_instance
    mod, _, fn = spec.partition(":")
    if not fn:
        raise SystemExit(f"--factory must look like module:function, got {spec!r}")
    return getattr(importlib.import_module(mod), fn)


def run(
    *,
    n_steps: int,
    radius: float,
    solver: str = "SCIP",
    formulation: str = "compact",
    time_limit_s: float | None = 120.0,
    rel_gap: float = 1e-4,
    preprocess_comm: bool = False,
    preprocess_tin: bool = False,
    travel_cuts: bool | None = None,
    warm_start: bool = True,
    seed: int | None = None,
    msg: bool = False,
    emphasis: str | None = None,
    branch_chain_first: bool = False,
    instance_factory: InstanceFactory = synthetic_instance,
    factory_kwargs: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One configuration; returns everything printed, as a dict."""
    inst = instance_factory(n_steps, radius, **(factory_kwargs or {}))
    out: dict[str, Any] = {
        "config": dict(
            n_steps=n_steps, radius=radius, solver=solver, formulation=formulation, time_limit_s=time_limit_s,
            rel_gap=rel_gap, preprocess_comm=preprocess_comm, preprocess_tin=preprocess_tin,
            travel_cuts=travel_cuts, warm_start=warm_start, j_chain_max=(factory_kwargs or {}).get("j_chain_max"),
            seed=seed, emphasis=emphasis, branch_chain_first=branch_chain_first,
            factory=getattr(instance_factory, "__name__", str(instance_factory)),
        ),
        "machine": dict(python=platform.python_version(), platform=platform.platform(), cpus=os.cpu_count()),
    }
    start = None
    if warm_start:
        t0 = time.perf_counter()
        plan = constructive_plan(inst, strict=False)
        out["constructive"] = dict(
            time_s=time.perf_counter() - t0, objective=plan.check.objective, feasible=plan.check.ok, variant=plan.variant
        )
        if plan.check.ok:
            start = (plan.positions_m, plan.velocities_mps)
    model = build_model(
        inst, formulation=formulation, preprocess_comm=preprocess_comm, preprocess_tin=preprocess_tin,  # type: ignore[arg-type]
        travel_cuts=travel_cuts,
    )
    out["model"] = dict(model.size(), build_time_s=model.build_time_s, travel_cuts=model.n_travel_cuts)
    opts = SolverOptions(solver=solver, time_limit_s=time_limit_s, rel_gap=rel_gap, seed=seed, msg=msg,
                         emphasis=emphasis, branch_chain_first=branch_chain_first)
    sol = solve(model, opts, warm_start=start)
    out["solve"] = dict(
        status=sol.status, objective=sol.objective, bound=sol.bound, gap=sol.gap, solver_gap=sol.solver_gap,
        solve_time_s=sol.solve_time_s, solver_status=sol.solver_status, message=sol.message,
        solver_own_s=sol.solver_own_s, first_incumbent_s=sol.first_incumbent_s, incumbent_s=sol.incumbent_s,
        warm_start_accepted=sol.warm_start_accepted,
        warm_start_objective=sol.warm_start_objective, warm_start_violations=sol.warm_start_violations,
        cost_terms=sol.cost_terms.as_dict() if sol.cost_terms else None,
        chain_steps=int(sol.b_chain.sum()) if sol.b_chain is not None else None,
    )
    if sol.has_solution:
        chk = check_solution(inst, sol)
        out["check"] = dict(ok=chk.ok, summary=chk.summary(), recomputed_objective=chk.objective,
                            min_tin_clearance_m=chk.min_tin_clearance_m)
    out["peak_rss_mb"] = _peak_rss_mb()
    return out


def _print(res: dict[str, Any]) -> None:
    c, m, s = res["config"], res["model"], res["solve"]
    print(f"config      : N={c['n_steps']} R={c['radius']} {c['formulation']} {c['solver']} "
          f"limit={c['time_limit_s']} s gap={c['rel_gap']} pre_comm={c['preprocess_comm']} pre_tin={c['preprocess_tin']} "
          f"travel_cuts={c.get('travel_cuts')} warm={c['warm_start']} emphasis={c.get('emphasis')} "
          f"branch_chain_first={c.get('branch_chain_first')} factory={c['factory']}")
    print(f"machine     : {res['machine']['platform']}, {res['machine']['cpus']} CPUs, Python {res['machine']['python']}")
    if "constructive" in res:
        k = res["constructive"]
        print(f"constructive: {k['time_s']:.2f} s, J = {k['objective']:.4f}, feasible={k['feasible']} ({k['variant']})")
    print(f"model       : {m['binaries']} binaries ({m['free_binaries']} free), {m['constraints']} rows, "
          f"{m['variables']} variables, {m.get('travel_cuts', 0)} travel cuts, built in {m['build_time_s']:.2f} s")
    fmt = lambda x: "None" if x is None else f"{x:.6g}"  # noqa: E731
    print(f"solve       : {s['status']} ({s['solver_status']}) J = {fmt(s['objective'])} bound = {fmt(s['bound'])} "
          f"gap = {fmt(s['gap'])} in {s['solve_time_s']:.1f} s; chain steps {s['chain_steps']}")
    if s["message"]:
        print(f"message     : {s['message']}")
    if "check" in res:
        print(f"check       : {res['check']['summary']} (recomputed J = {res['check']['recomputed_objective']:.6g})")
    print(f"peak memory : {res['peak_rss_mb']:.0f} MB (ru_maxrss)")


def _sizes(ns: list[int], radius: float, factory: InstanceFactory) -> None:
    print(f"{'N':>4} {'formulation':>11} {'pre':>4} {'binaries':>9} {'free':>7} {'rows':>7} {'vars':>7} {'build s':>8}")
    for n in ns:
        inst = factory(n, radius)
        for form in ("compact", "paper"):
            for pre in (False, True):
                m = build_model(inst, formulation=form, preprocess_comm=pre, preprocess_tin=pre)  # type: ignore[arg-type]
                z = m.size()
                print(f"{n:>4} {form:>11} {'yes' if pre else 'no':>4} {z['binaries']:>9} {z['free_binaries']:>7} "
                      f"{z['constraints']:>7} {z['variables']:>7} {m.build_time_s:>8.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n-steps", "-N", type=int, default=50)
    ap.add_argument("--radius", "-R", type=float, default=4500.0, help="R_pqi on every hop and step (m)")
    ap.add_argument("--solver", default="SCIP", choices=["SCIP", "HIGHS", "CBC"])
    ap.add_argument("--formulation", default="compact", choices=["compact", "paper"])
    ap.add_argument("--time-limit", type=float, default=120.0, help="seconds (0: none)")
    ap.add_argument("--rel-gap", type=float, default=1e-4)
    ap.add_argument("--preprocess-comm", action="store_true", help="Algorithm 1 fixings")
    ap.add_argument("--preprocess-tin", action="store_true", help="Algorithm 2 fixings")
    ap.add_argument("--travel-cuts", choices=["default", "on", "off"], default="default",
                    help="valid travel cuts (baselines/milp/travel.py); default: on for compact, off for paper")
    ap.add_argument("--no-warm-start", action="store_true", help="do not start from the constructive plan")
    ap.add_argument("--seed", type=int, default=None)
    ap.add_argument("--emphasis", choices=["feasibility", "optimality", "heuristics"], default=None,
                    help="SCIP's emphasis setting (heuristics: its aggressive primal heuristics)")
    ap.add_argument("--branch-chain-first", action="store_true", help="SCIP branches on b_chain, then b~, first")
    ap.add_argument("--msg", action="store_true", help="solver log")
    ap.add_argument("--gravity-sign", choices=["climb", "paper"], default=None)
    ap.add_argument("--factory", default=None, help="module:function returning a MILPInstance(n_steps, r_con_m, **kw)")
    ap.add_argument("--j-chain-max", type=float, default=None,
                    help="bound (46) on J_chain (the previous solve's J_chain + gamma_chain * epsilon_chain)")
    ap.add_argument("--json", default=None, help="write the result here")
    ap.add_argument("--sizes", type=int, nargs="*", default=None, help="only print model sizes for these N")
    a = ap.parse_args(argv)
    factory = load_factory(a.factory)
    if a.sizes is not None:
        _sizes(a.sizes or [10, 50], a.radius, factory)
        return 0
    kw: dict[str, Any] = {"gravity_sign": a.gravity_sign} if a.gravity_sign else {}
    if a.j_chain_max is not None:
        kw["j_chain_max"] = a.j_chain_max
    res = run(
        n_steps=a.n_steps, radius=a.radius, solver=a.solver, formulation=a.formulation,
        time_limit_s=a.time_limit if a.time_limit > 0 else None, rel_gap=a.rel_gap,
        preprocess_comm=a.preprocess_comm, preprocess_tin=a.preprocess_tin, warm_start=not a.no_warm_start,
        travel_cuts={"default": None, "on": True, "off": False}[a.travel_cuts],
        seed=a.seed, msg=a.msg, emphasis=a.emphasis, branch_chain_first=a.branch_chain_first,
        instance_factory=factory, factory_kwargs=kw,
    )
    _print(res)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2, default=float)
    return 0 if res["solve"]["status"] in ("optimal", "feasible") else 1


if __name__ == "__main__":
    raise SystemExit(main())
