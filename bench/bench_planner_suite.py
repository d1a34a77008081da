"""The planner benchmark suite: the iterative planner and the straight-line relay
heuristic on a fixed list of scenarios (``configs/planner_suite.yaml``).

    python bench/bench_planner_suite.py                              # every case, one lane
    python bench/bench_planner_suite.py --lanes 2                    # two cases at a time (one per core)
    python bench/bench_planner_suite.py --cases paper,k2_s0          # some cases
    python bench/bench_planner_suite.py --horizon 60 --raise-starts  # shorter, starts lifted to the TIN
    python bench/bench_planner_suite.py --planner configs/planner_exact.yaml --out bench/results/x
    python bench/bench_planner_suite.py --sample 2:16,3:0 --horizon 60     # sampled cases outside the suite
    python bench/bench_planner_suite.py --cases k2_s1,k3_s3 --gamma-chain 300  # another chain weight (eq. (30))

For every case, in a fresh process (so that each has its own peak memory): plan found, termination
(``converged``, ``no_chain``, ...), wall time split into the no-chain check, model build, warm
start, solve and ITM check, solves, J under ITM, steps with the chain up under ITM (and ITM-verified claimed steps),
the evaluator's violations, peak resident memory (``ru_maxrss`` after planning), and the straight-line
relay heuristic's J under ITM, chain steps and violations on the same scenario. Writes
``OUT.json`` (every number, the machine from :mod:`bench._machine` and the load average before and
after) and ``OUT.md`` (the table and a summary against the suite's targets); ``--out`` defaults to
``bench/results/planner_suite``.
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import multiprocessing as mp
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model, loadavg  # noqa: E402

DEFAULT_SUITE = ROOT / "configs" / "planner_suite.yaml"
DEFAULT_OUT = ROOT / "bench" / "results" / "planner_suite"


def load_suite(path: str | Path) -> dict[str, Any]:
    """The suite file's data: ``planner``, ``horizon_s``, ``raise_starts`` and ``cases`` (each
    with a ``name`` and either ``scenario`` (a YAML path, relative to the repository) or
    ``n_uavs`` + ``seed`` of the sampler).

    Raises:
        ValueError: a case without a name, with both or neither of the two kinds, or a name twice.
    """
    from envs.core.fileio import read_yaml

    data = read_yaml(path, what="planner suite")
    if not isinstance(data, dict) or not isinstance(data.get("cases"), list):
        raise ValueError(f"{path}: a planner suite is a mapping with a list of cases")
    seen: set[str] = set()
    for c in data["cases"]:
        name = c.get("name") if isinstance(c, dict) else None
        if not name or name in seen:
            raise ValueError(f"{path}: every case needs a unique name, got {c!r}")
        seen.add(name)
        if ("scenario" in c) == ("n_uavs" in c or "seed" in c):
            raise ValueError(f"{path}: case {name}: give either scenario or n_uavs + seed")
    return data


def case_scenario(case: dict[str, Any], horizon_s: float | None = None, raise_starts: bool = False,
                  gamma_chain: float | None = None):
    """The scenario of a case, with the horizon and the chain weight (``milp.gamma_chain``, eq. (30))
    overridden and the starts lifted if asked.

    ``raise_starts`` lifts every UAV start below the planner's TIN + d_TIN to 10 m above it (at
    most to 1 m under the ceiling): an experiment's work-around while the TIN lies above the
    starts, not a change of the suite's scenarios.
    """
    import numpy as np

    from envs.mission.world import World
    from envs.scenario.model import load_scenario, scenario_from_dict
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    if "scenario" in case:
        path = Path(case["scenario"])
        sc = load_scenario(path if path.is_absolute() else ROOT / path)
    else:
        extra: dict[str, Any] = {}
        if case.get("terrains"):
            extra["terrains"] = tuple(case["terrains"])
        if case.get("task"):
            extra["task"] = str(case["task"])
        sc = ScenarioSampler(SamplerConfig(n_uavs=int(case["n_uavs"]), **extra)).sample(int(case["seed"]))
    if horizon_s is None and not raise_starts and gamma_chain is None:
        return sc
    d = sc.to_dict()
    if horizon_s is not None:
        d["time"]["horizon_s"] = float(horizon_s)
    if gamma_chain is not None:
        d["milp"]["gamma_chain"] = float(gamma_chain)
    if raise_starts:
        tin = World(sc).tin
        floor = float(sc.safety.d_tin_m) + 10.0
        for u in d["uavs"]:
            x, y, z = u["start_m"]
            lifted = float(tin.height(np.array([x]), np.array([y]))[0]) + floor
            u["start_m"] = [x, y, max(z, min(lifted, sc.area.z_max - 1.0))]
    return scenario_from_dict(d, source_dir=sc.source_dir)


def _violations(score: Any) -> int:
    import numpy as np

    return int(sum(score.violation_counts.values())) + int(np.count_nonzero(score.speed_infeasible))


def run_case(case: dict[str, Any], planner: str | None, horizon_s: float | None, raise_starts: bool,
             overrides: dict[str, Any], gamma_chain: float | None = None) -> dict[str, Any]:
    """One case: the planner, then the straight-line heuristic (the row of the table)."""
    import numpy as np

    from baselines.heuristics import PlacementFlightPolicy, StraightLineRelayPolicy, run_episode
    from baselines.planner import NoPlanError, load_planner_settings, plan
    from envs.mission.evaluate import score
    from envs.mission.world import World
    from envs.relay_env import RelayEnv

    row: dict[str, Any] = {"name": case["name"]}
    try:
        sc = case_scenario(case, horizon_s, raise_starts, gamma_chain)
        world = World(sc)
        st = sc.starts_m
        row.update(n_uavs=sc.n_uavs, terrain=sc.terrain.dem.split(":")[-1], f_mhz=sc.radio.itm.f_mhz,
                   n_steps=sc.n_steps,
                   start_margin_m=float(np.min(st[:, 2] - world.tin.height(st[:, 0], st[:, 1]) - sc.safety.d_tin_m)))
        settings = load_planner_settings(planner).with_overrides(**overrides)
        t0 = time.perf_counter()
        try:
            p = plan(world, settings)
        except NoPlanError as exc:
            row.update(plan_found=False, termination="no_plan", message=str(exc).splitlines()[0],
                       wall_s=time.perf_counter() - t0,
                       build_s=sum(r.build_time_s - r.start_time_s for r in exc.history),
                       start_s=sum(r.start_time_s for r in exc.history),
                       solve_s=sum(r.solve_time_s for r in exc.history), itm_s=0.0, solves=len(exc.history))
        else:
            s = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
            row.update(
                plan_found=True, termination=p.termination, converged=p.converged, message=p.message,
                wall_s=time.perf_counter() - t0,
                build_s=p.solver["build_time_total_s"] - p.solver["start_time_total_s"],
                start_s=p.solver["start_time_total_s"], solve_s=p.solver["solve_time_total_s"],
                itm_s=p.solver["itm_time_total_s"], check_s=p.solver["no_chain_check_s"], solves=p.n_iterations,
                statuses=[r.status for r in p.history], j_itm=s.J_itm, chain_up_itm=s.steps_chain_up_itm,
                verified_chain_steps=p.verified_chain_steps, claimed_chain_steps=p.claimed_chain_steps,
                violations=_violations(s), violation_counts=dict(s.violation_counts), flags=p.flags,
            )
        row["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        t1 = time.perf_counter()
        line = run_episode(RelayEnv(scenario=world), StraightLineRelayPolicy(), seed=0)
        row["line"] = {"j_itm": line.score.J_itm, "chain_up_itm": line.score.steps_chain_up_itm,
                       "violations": _violations(line.score), "n_steps": line.score.n_steps,
                       "wall_s": time.perf_counter() - t1}
        t1 = time.perf_counter()
        policy = PlacementFlightPolicy()
        flight = run_episode(RelayEnv(scenario=world), policy, seed=0)
        pl = policy.placement
        row["placement"] = {"class": pl.scenario_class, "found": pl.found, "hold_step": pl.hold_step,
                            "bound": pl.chain_bound_steps, "bound_proved": pl.bound_proved,
                            "links": pl.links_evaluated, "search_s": pl.seconds,
                            "worst_margin_db": pl.worst_margin_db}
        row["flight"] = {"j_itm": flight.score.J_itm, "chain_up_itm": flight.score.steps_chain_up_itm,
                         "violations": _violations(flight.score), "wall_s": time.perf_counter() - t1}
    except Exception as exc:  # noqa: BLE001 - reported in the table
        row.update(plan_found=False, termination="error", message=" ".join(f"{type(exc).__name__}: {exc}".split()))
        row.setdefault("peak_rss_mb", resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)
    return row


def _f(x: Any, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The Markdown table of the rows."""
    out = [
        "| case | k | terrain | MHz | N | start - TIN [m] | termination | solves | wall [s] | check / build / start / solve / ITM [s] "
        "| J ITM | chain up ITM (verified) | violations | peak RSS [MB] | line: J ITM | line: chain up | line: violations "
        "| placement: hold step | flight: J ITM | flight: chain up | flight: violations | bound |",
        "|---|---:|---|---:|---:|---:|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        ln = r.get("line") or {}
        fl = r.get("flight") or {}
        pl = r.get("placement") or {}
        split = " / ".join(_f(r.get(k)) for k in ("check_s", "build_s", "start_s", "solve_s", "itm_s"))
        chain = f"{r['chain_up_itm']} ({r['verified_chain_steps']})" if "chain_up_itm" in r else "-"
        out.append(
            f"| {r['name']} | {r.get('n_uavs', '-')} | {r.get('terrain', '-')} | {_f(r.get('f_mhz'), 'g')} "
            f"| {r.get('n_steps', '-')} | {_f(r.get('start_margin_m'))} | {r['termination']} | {r.get('solves', '-')} "
            f"| {_f(r.get('wall_s'))} | {split} | {_f(r.get('j_itm'), '.2f')} | {chain} | {r.get('violations', '-')} "
            f"| {_f(r.get('peak_rss_mb'), '.0f')} | {_f(ln.get('j_itm'), '.2f')} | {ln.get('chain_up_itm', '-')} "
            f"| {ln.get('violations', '-')} | {pl.get('hold_step') or '-'} | {_f(fl.get('j_itm'), '.2f')} "
            f"| {fl.get('chain_up_itm', '-')} | {fl.get('violations', '-')} | {pl.get('bound', '-')} |"
        )
    return out


def relay_summary(rows: list[dict[str, Any]], wall_target_s: float = 120.0) -> list[str]:
    """The relay suite's targets: a plan everywhere with 0 violations; on every case at least the
    chain-up steps of the placement flight and of the straight-line heuristic and a J under ITM no
    higher than theirs; converged on >= 90 %; median wall <= ``wall_target_s``; chain-up steps
    against the bound, per case (the table) and summed."""
    found = [r for r in rows if r.get("plan_found")]
    n = len(rows)
    conv = [r for r in rows if r.get("termination") == "converged"]
    walls = [r["wall_s"] for r in rows if r.get("wall_s") is not None]
    fewer, dearer = [], []
    for r in found:
        for key in ("flight", "line"):
            other = r.get(key)
            if not other:
                continue
            if r["chain_up_itm"] < other["chain_up_itm"]:
                fewer.append(f"{r['name']} ({key} {other['chain_up_itm']} > {r['chain_up_itm']})")
            if r["j_itm"] > other["j_itm"] + 1e-6:
                dearer.append(f"{r['name']} ({key} {other['j_itm']:.1f} < {r['j_itm']:.1f})")
    chain = sum(r.get("chain_up_itm", 0) for r in found)
    bound = sum((r.get("placement") or {}).get("bound", 0) for r in found)
    flight = sum((r.get("flight") or {}).get("chain_up_itm", 0) for r in found)
    line = sum((r.get("line") or {}).get("chain_up_itm", 0) for r in found)
    return [
        f"- plan found: {len(found)} of {n} (target: all); violations in returned plans: "
        f"{sum(r.get('violations', 0) for r in found)} (target 0)",
        f"- fewer ITM chain-up steps than the placement flight or the straight line (target: none): {', '.join(fewer) or 'none'}",
        f"- higher J under ITM than the placement flight or the straight line (target: none): {', '.join(dearer) or 'none'}",
        f"- converged: {len(conv)} of {n} ({100 * len(conv) / max(n, 1):.0f} %, target >= 90 %)",
        f"- wall time: median {_f(statistics.median(walls) if walls else None)} s (target <= {wall_target_s:g} s)",
        f"- ITM chain-up steps summed: planner {chain}, placement flight {flight}, straight line {line}, "
        f"upper bound {bound} (planner {100 * chain / max(bound, 1):.1f} % of the bound)",
    ]


def summary(rows: list[dict[str, Any]]) -> list[str]:
    """The suite against its targets (plans 100 %, converged >= 90 %, median wall <= 60 s,
    paper <= 60 s, no violation, the planner's ITM chain steps >= the heuristic's)."""
    n = len(rows)
    found = [r for r in rows if r.get("plan_found")]
    conv = [r for r in rows if r.get("termination") == "converged"]
    nochain = [r for r in rows if r.get("termination") == "no_chain"]
    walls = [r["wall_s"] for r in rows if r.get("wall_s") is not None]
    paper = [r for r in rows if r["name"] == "paper" and r.get("wall_s") is not None]
    worse = [r["name"] for r in found if r.get("line") and r["chain_up_itm"] < r["line"]["chain_up_itm"]]
    nochain_both = [r for r in nochain if r.get("line") and r["line"]["chain_up_itm"] == 0]
    return [
        f"- plan found: {len(found)} of {n} (target: all)",
        f"- converged: {len(conv)} of {n} ({100 * len(conv) / max(n, 1):.0f} %, target >= 90 %); "
        f"no chain (nothing claimed): {len(nochain)} ({', '.join(r['name'] for r in nochain) or '-'})",
        f"- every claimed chain step ITM-verified (converged, or no chain claimed): "
        f"{len(conv) + len(nochain)} of {n} ({100 * (len(conv) + len(nochain)) / max(n, 1):.0f} %); of the no-chain "
        f"cases the straight-line heuristic has no chain step either in {len(nochain_both)}",
        f"- wall time: median {_f(statistics.median(walls) if walls else None)} s (target <= 60 s)"
        + (f", paper {paper[0]['wall_s']:.1f} s (target <= 60 s)" if paper else ""),
        f"- violations in returned plans: {sum(r.get('violations', 0) for r in found)} (target 0)",
        f"- cases where the planner's chain is up under ITM on fewer steps than the straight-line heuristic's: "
        f"{', '.join(worse) or 'none'}",
        f"- no plan / errors: {', '.join(r['name'] + ' (' + r.get('message', '')[:120] + ')' for r in rows if not r.get('plan_found')) or 'none'}",
    ]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default=str(DEFAULT_SUITE), help="suite YAML (default configs/planner_suite.yaml)")
    ap.add_argument("--cases", default=None, help="comma-separated case names (default: all)")
    ap.add_argument("--sample", default=None,
                    help="run sampled cases K:SEED[,K:SEED...] (n_uavs K) instead of the suite's (experiments)")
    ap.add_argument("--lanes", type=int, default=1, help="cases run at a time, each in its own process (default 1)")
    ap.add_argument("--planner", default=None, help="planner settings YAML (default: the suite's, else the shipped defaults)")
    ap.add_argument("--horizon", type=float, default=None, help="horizon (s) for every case (default: the suite's)")
    ap.add_argument("--raise-starts", action="store_true", help="lift starts under the TIN + d_TIN (experiments)")
    ap.add_argument("--gamma-chain", type=float, default=None,
                    help="chain weight gamma_chain of eq. (30) for every case (experiments; J is scored with it)")
    ap.add_argument("--time-limit", type=float, default=None, help="per-solve time limit override, s")
    ap.add_argument("--total-time-limit", type=float, default=None, help="time budget override per plan, s")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output stem: writes OUT.json and OUT.md")
    ap.add_argument("--report", default=None, metavar="PARTIAL_JSONL",
                    help="write OUT.md / OUT.json from the rows of a (stopped) run's OUT.partial.jsonl, run nothing")
    args = ap.parse_args(argv)
    if args.lanes < 1:
        ap.error("--lanes must be >= 1")

    suite = load_suite(args.suite)
    cases = suite["cases"]
    if args.sample:
        try:
            pairs = [tuple(int(x) for x in item.split(":")) for item in args.sample.split(",") if item.strip()]
            cases = [{"name": f"k{k}_s{seed}", "n_uavs": k, "seed": seed} for k, seed in pairs]
        except ValueError:
            ap.error(f"--sample: expected K:SEED[,K:SEED...], got {args.sample!r}")
    if args.cases:
        want = [c.strip() for c in args.cases.split(",") if c.strip()]
        known = {c["name"]: c for c in cases}
        missing = [w for w in want if w not in known]
        if missing:
            ap.error(f"unknown case(s) {missing}; known: {', '.join(known)}")
        cases = [known[w] for w in want]
    if args.report:
        return _report_partial(Path(args.report), cases, Path(args.out))
    planner = args.planner if args.planner is not None else suite.get("planner")
    if planner is not None and not Path(planner).is_file():
        planner = str(ROOT / planner)  # a suite file's path is relative to the repository
    horizon = args.horizon if args.horizon is not None else suite.get("horizon_s")
    raise_starts = bool(args.raise_starts or suite.get("raise_starts"))
    overrides = {"time_limit_s": args.time_limit, "total_time_limit_s": args.total_time_limit}

    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".partial.jsonl")  # one row per finished case, so a stopped run keeps its rows
    partial.write_text("")
    load_before = loadavg()
    t0 = time.perf_counter()
    rows: dict[str, dict[str, Any]] = {}
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=args.lanes, mp_context=ctx, max_tasks_per_child=1) as pool:
        futs = {pool.submit(run_case, c, planner, horizon, raise_starts, overrides, args.gamma_chain): c["name"] for c in cases}
        for fut in cf.as_completed(futs):
            r = fut.result()
            rows[r["name"]] = r
            with partial.open("a") as fh:
                fh.write(json.dumps({**r, "load_now": loadavg()}, default=str) + "\n")
            print(f"# {r['name']}: {r['termination']} in {_f(r.get('wall_s'))} s", file=sys.stderr, flush=True)
    ordered = [rows[c["name"]] for c in cases]

    import pulp

    machine = {
        "nproc": os.cpu_count(), "cpu": cpu_model(), "python": platform.python_version(), "pulp": pulp.__version__,
        "load_before": load_before, "load_after": loadavg(), "lanes": args.lanes,
        "wall_s": time.perf_counter() - t0, "date_utc": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime()),
    }
    run = {"suite": str(args.suite), "planner": planner or "shipped defaults", "horizon_s": horizon,
           "raise_starts": raise_starts, "gamma_chain": args.gamma_chain, "overrides": {k: v for k, v in overrides.items() if v is not None}}
    out.with_suffix(".json").write_text(json.dumps({"machine": machine, "run": run, "rows": ordered}, indent=1, default=str))
    md = [
        f"machine: {machine['nproc']} CPUs (nproc), {machine['cpu']}; Python {machine['python']}, PuLP {machine['pulp']}; "
        f"load {machine['load_before']} before, {machine['load_after']} after; {args.lanes} lane(s); {machine['date_utc']}",
        f"suite {run['suite']}; planner settings: {run['planner']}; horizon {horizon or 'as sampled'}; "
        f"starts raised: {raise_starts}; gamma_chain {args.gamma_chain or 'as sampled'}; overrides {run['overrides'] or 'none'}",
        "",
        *table(ordered),
        "",
        *(relay_summary(ordered) if suite.get("relay") else summary(ordered)),
        "",
    ]
    out.with_suffix(".md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


def _report_partial(partial: Path, cases: list[dict[str, Any]], out: Path) -> int:
    """The table and summary of the cases a stopped run finished (in suite order), saying how many
    of the suite's cases they are."""
    rows = {}
    for line in partial.read_text().splitlines():
        if line.strip():
            r = json.loads(line)
            rows[r["name"]] = r
    done = [rows[c["name"]] for c in cases if c["name"] in rows]
    missing = [c["name"] for c in cases if c["name"] not in rows]
    loads = [r.get("load_now") for r in done]
    head = [f"incomplete run: {len(done)} of {len(cases)} cases finished (from {partial.name}); "
            f"not run: {', '.join(missing) or 'none'}; load average when each case finished: "
            f"{', '.join(str(x) for x in loads if x)}"]
    out.with_suffix(".json").write_text(json.dumps({"partial": True, "rows": done, "missing": missing}, indent=1,
                                                    default=str))
    md = [*head, "", *table(done), "", *summary(done), "", *relay_summary(done), ""]
    out.with_suffix(".md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


if __name__ == "__main__":
    sys.exit(main())
