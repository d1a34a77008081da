"""Seconds per label of the receding-horizon expert, and how its episodes compare with the
full-horizon expert's, on the scenarios of a demonstrations config.

    python bench/bench_expert_labels.py                                  # configs/demos_tiny.yaml, N = 8
    python bench/bench_expert_labels.py --horizon-s 60 --windows 5:1,10:5 --json bench/results/expert_labels.json
    python bench/bench_expert_labels.py --suite configs/planner_suite.yaml --config configs/demos_reference.yaml \
        --windows 10:5 --lanes 1 --out bench/results/expert_suite          # the planner suite, whole missions

For every scenario of the config (its mission cut to ``--horizon-s``): the full-horizon expert once,
then the receding-horizon expert for each ``--windows`` entry ``H:k`` (plan H steps, take k), each
with the config's planner settings. Prints a Markdown table: labels, seconds per label (median,
mean, max), MILP solves, the expert's status, J under ITM and ITM chain steps of the flown episode,
and the machine. A quick measurement, not the throughput benchmark (``bench/bench_demos.py``).

With ``--suite``, the cases of a planner suite (``bench/bench_planner_suite.py``) instead, their whole
missions (unless ``--horizon-s``), each case in a fresh process (``--lanes`` at a time), the receding
expert only (``--full`` adds the full-horizon expert at the same settings), with the reference
planner's row of the suite's last run (``--reference``, default ``bench/results/planner_suite.json``:
the shipped planner settings, 30 s solves and a 300 s budget) beside it: how close the cheap labeller
comes to the reference plan's J and ITM chain steps. Writes ``OUT.md``, ``OUT.json`` and, row by row,
``OUT.partial.jsonl`` (each row with its setting, the commit and the load average when it finished).
``--resume`` keeps the rows already in ``OUT.partial.jsonl``: a selected case whose rows cover the
selected windows with the same suite, config and mission length is not run again, and the rows of
other cases and settings stay in the file (a run stopped part-way, or a suite finished in pieces);
without it the file starts empty.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model  # noqa: E402


def _row(name: str, window: str, ro, world) -> dict:
    from envs.mission.evaluate import score

    s = score(world, ro.positions_m, ro.velocities_mps, r_con_m=ro.r_con_m)
    secs = [r.seconds for r in ro.labels]
    return {
        "scenario": name, "expert": window, "labels": len(secs),
        "s_per_label_median": statistics.median(secs), "s_per_label_mean": statistics.fmean(secs),
        "s_per_label_max": max(secs), "episode_s": ro.seconds, "solves": ro.status.iterations,
        "status": ro.status.status, "time_limit_hit": ro.status.time_limit_hit,
        "J_itm": s.J_itm, "chain_steps_itm": s.steps_chain_up_itm, "n_steps": world.scenario.n_steps,
        "seconds": secs,
    }


def _windows(spec: str) -> list[tuple[int, int]]:
    """``"10:5,6:1"`` -> ``[(10, 5), (6, 1)]`` (plan H steps, take k)."""
    out = []
    for w in spec.split(","):
        h, k = (int(x) for x in w.split(":"))
        if not 1 <= k <= h:
            raise ValueError(f"window {w!r}: need 1 <= k <= H")
        out.append((h, k))
    return out


def run_suite_case(case: dict, config: str, windows: list[tuple[int, int]], horizon_s: float | None,
                   full: bool) -> list[dict]:
    """One suite case in this process: the receding expert for every window (and the full-horizon
    expert if ``full``) with the demonstrations config's planner settings; a window whose label
    found no plan is a row with ``status`` ``"failed"`` and the reason."""
    import torch

    torch.set_num_threads(1)
    from agents.demos.config import load_demos_config
    from baselines.experts import ExpertError, FullHorizonExpert, RecedingHorizonExpert, rollout
    from bench.bench_planner_suite import case_scenario
    from envs.mission.world import World

    cfg = load_demos_config(config)
    settings = cfg.expert.planner_settings(cfg.source_dir)
    world = World(case_scenario(case, horizon_s=horizon_s))
    world.tin, world.link_model  # built once, outside the timings
    experts = [("full horizon", FullHorizonExpert(settings))] if full else []
    experts += [(f"receding H={h} k={k}", RecedingHorizonExpert(settings, horizon_steps=h, execute_steps=k))
                for h, k in windows]
    rows = []
    for name, ex in experts:
        t0 = time.perf_counter()
        try:
            rows.append(_row(case["name"], name, rollout(ex, world), world))
        except ExpertError as e:
            rows.append({"scenario": case["name"], "expert": name, "status": "failed", "reason": str(e),
                         "episode_s": time.perf_counter() - t0, "n_steps": world.scenario.n_steps})
    return rows


def read_rows(partial: Path) -> list[dict]:
    """The rows of ``partial`` (a ``.partial.jsonl`` of an earlier run), in order; [] when it does not
    exist. A line that is not JSON is an error naming the file and line (nothing is overwritten)."""
    if not partial.is_file():
        return []
    rows = []
    for i, line in enumerate(partial.read_text().splitlines(), 1):
        if not line.strip():
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            raise SystemExit(f"{partial}:{i}: not a JSON row ({e}); fix or move the file, or run without --resume")
    return rows


def resumable(rows: list[dict], cases: set[str], experts: set[str], setting: dict) -> dict[str, list[dict]]:
    """The finished cases among ``rows``, by case: those in ``cases`` holding a row for every expert in
    ``experts`` (and none other), each row run with ``setting`` (suite, config, mission length)."""
    by: dict[str, list[dict]] = {}
    for r in rows:
        by.setdefault(r["scenario"], []).append(r)
    return {c: rs for c, rs in by.items() if c in cases and {r["expert"] for r in rs} == experts
            and len(rs) == len(experts) and all(r.get("setting") == setting for r in rs)}


def _rel(p: Path) -> str:
    """``p`` relative to the repository when inside it."""
    try:
        return str(Path(p).resolve().relative_to(ROOT))
    except ValueError:
        return str(p)


def _git_commit() -> str:
    """The short commit of the checkout this script runs from, ``-dirty`` with uncommitted changes."""
    from envs.core.provenance import code_version

    return code_version(ROOT)


def _suite_table(rows: list[dict], ref: dict[str, dict]) -> list[str]:
    out = ["| case | expert | N | labels | s/label median | max | episode [s] | status | J ITM | ITM chain steps "
           "| reference: J ITM | reference: ITM chain steps | reference: wall [s] | commit | load (1 min) |",
           "|---|---|---:|---:|---:|---:|---:|---|---:|---:|---:|---:|---:|---|---:|"]
    for r in rows:
        f = ref.get(r["scenario"], {})
        rj = f"{f['j_itm']:.2f}" if f.get("j_itm") is not None else "-"
        rc = str(f.get("chain_up_itm", "-"))
        rw = f"{f['wall_s']:.1f}" if f.get("wall_s") is not None else "-"
        prov = f"{r.get('commit', '?')} | {r['load_now'].split()[0]}" if r.get("load_now") else f"{r.get('commit', '?')} | ?"
        if r["status"] == "failed":
            out.append(f"| {r['scenario']} | {r['expert']} | {r['n_steps']} | - | - | - | {r['episode_s']:.1f} "
                       f"| failed: {r['reason'][:80]} | - | - | {rj} | {rc} | {rw} | {prov} |")
            continue
        flag = " (time limit hit)" if r["time_limit_hit"] else ""
        out.append(f"| {r['scenario']} | {r['expert']} | {r['n_steps']} | {r['labels']} | {r['s_per_label_median']:.2f} "
                   f"| {r['s_per_label_max']:.2f} | {r['episode_s']:.1f} | {r['status']}{flag} | {r['J_itm']:.2f} "
                   f"| {r['chain_steps_itm']} | {rj} | {rc} | {rw} | {prov} |")
    return out


def _suite_summary(rows: list[dict], ref: dict[str, dict]) -> list[str]:
    out = []
    for expert in dict.fromkeys(r["expert"] for r in rows):
        rs = [r for r in rows if r["expert"] == expert]
        ok = [r for r in rs if r["status"] != "failed"]
        both = [r for r in ok if r["scenario"] in ref and ref[r["scenario"]].get("j_itm") is not None]
        chain = sum(r["chain_steps_itm"] for r in both)
        chain_ref = sum(int(ref[r["scenario"]]["chain_up_itm"]) for r in both)
        d_j = [r["J_itm"] - ref[r["scenario"]]["j_itm"] for r in both]
        secs = [s for r in ok for s in r.get("seconds", [])]
        out += [
            f"- {expert}: {len(ok)} of {len(rs)} episodes flown ({len(rs) - len(ok)} failed: "
            f"{', '.join(r['scenario'] for r in rs if r['status'] == 'failed') or 'none'})",
            f"  - ITM chain steps {chain} against the reference plans' {chain_ref} on the same {len(both)} cases"
            + (f" ({100.0 * chain / chain_ref:.1f} %)" if chain_ref else ""),
            f"  - J ITM minus the reference's: median {statistics.median(d_j):+.1f}, "
            f"better (lower) on {sum(d < 0 for d in d_j)} of {len(d_j)} cases" if d_j else "  - no reference rows",
            f"  - cases with more ITM chain steps than the reference: "
            f"{', '.join(r['scenario'] for r in both if r['chain_steps_itm'] > ref[r['scenario']]['chain_up_itm']) or 'none'};"
            f" fewer: {', '.join(r['scenario'] for r in both if r['chain_steps_itm'] < ref[r['scenario']]['chain_up_itm']) or 'none'}",
        ]
        if secs:
            out.append(f"  - seconds per label: median {statistics.median(secs):.2f}, mean {statistics.fmean(secs):.2f}, "
                       f"max {max(secs):.2f} ({len(secs)} labels); seconds per episode: median "
                       f"{statistics.median(r['episode_s'] for r in ok):.1f}")
    return out


def main_suite(args: argparse.Namespace) -> int:
    """``--suite`` mode (see the module docstring)."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from bench._machine import loadavg
    from bench.bench_planner_suite import load_suite

    cases = load_suite(args.suite)["cases"]
    if args.cases:
        known = {c["name"]: c for c in cases}
        want = [w.strip() for w in args.cases.split(",") if w.strip()]
        if missing := [w for w in want if w not in known]:
            raise SystemExit(f"unknown case(s) {missing}; known: {', '.join(known)}")
        cases = [known[w] for w in want]
    ref_path = Path(args.reference)
    ref = {r["name"]: r for r in json.loads(ref_path.read_text())["rows"]} if ref_path.is_file() else {}
    if args.horizon_s is not None:
        ref = {}  # the suite's reference plans fly the whole missions: no comparison with cut ones
    ref_head = (json.loads(ref_path.read_text()).get("machine", {}) if ref else {})
    windows = _windows(args.windows)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    partial = out.with_suffix(".partial.jsonl")
    want_experts = {f"receding H={h} k={k}" for h, k in windows} | ({"full horizon"} if args.full else set())
    setting = {"suite": Path(args.suite).name, "config": Path(args.config).name, "horizon_s": args.horizon_s}
    old_rows = read_rows(partial) if args.resume else []
    kept = resumable(old_rows, {c["name"] for c in cases}, want_experts, setting)
    if kept:
        print(f"# --resume: {len(kept)} case(s) kept from {partial}: {', '.join(kept)}", file=sys.stderr, flush=True)
    to_run = {c["name"] for c in cases} - set(kept)
    # with --resume every earlier row stays but those of the cases run now (other cases, windows or
    # settings are left as they were); without it the file starts empty
    partial.write_text("".join(json.dumps(r) + "\n" for r in old_rows if r["scenario"] not in to_run))
    commit = _git_commit()
    load_before, t0 = loadavg(), time.perf_counter()
    by_case: dict[str, list[dict]] = dict(kept)
    ctx = mp.get_context("spawn")
    with cf.ProcessPoolExecutor(max_workers=args.lanes, mp_context=ctx, max_tasks_per_child=1) as pool:
        futs = {pool.submit(run_suite_case, c, args.config, windows, args.horizon_s, args.full): c["name"]
                for c in cases if c["name"] in to_run}
        for fut in cf.as_completed(futs):
            rows = [{**r, "setting": setting, "commit": commit, "load_now": loadavg()} for r in fut.result()]
            by_case[futs[fut]] = rows
            with partial.open("a") as fh:
                for r in rows:
                    fh.write(json.dumps(r) + "\n")
            print(f"# {futs[fut]}: " + "; ".join(f"{r['expert']} {r['status']} {r['episode_s']:.0f} s" for r in rows),
                  file=sys.stderr, flush=True)
    rows = [r for c in cases for r in by_case[c["name"]]]
    from agents.demos.config import load_demos_config

    cfg = load_demos_config(args.config)
    s = cfg.expert.planner_settings(cfg.source_dir)
    machine = {"nproc": os.cpu_count(), "cpu": cpu_model(), "load_before": load_before, "load_after": loadavg(),
               "lanes": args.lanes, "wall_s": time.perf_counter() - t0, "resumed_cases": list(kept),
               "date_utc": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())}
    md = [
        f"machine: {machine['nproc']} CPUs, {machine['cpu']}; load {load_before} before, {machine['load_after']} after; "
        f"{args.lanes} lane(s); {machine['wall_s'] / 60:.0f} min; {machine['date_utc']}"
        + (f"; {len(kept)} of {len(cases)} cases kept from an earlier run (--resume: each row's commit and load "
           f"are its own)" if kept else ""),
        f"suite {Path(args.suite).name}, missions {'cut to %g s' % args.horizon_s if args.horizon_s else 'whole'}; "
        f"expert settings from {Path(args.config).name}: solver {s.solver}, {s.time_limit_s:g} s and gap {s.rel_gap:g} "
        f"per solve, no new solve after {s.total_time_limit_s:g} s, at most {s.max_iterations} solves",
        f"reference: {_rel(ref_path)} (the planner suite's run of {ref_head.get('date_utc', '?')}, its own settings)",
        "",
        *_suite_table(rows, ref),
        "",
        *_suite_summary(rows, ref),
        "",
    ]
    out.with_suffix(".json").write_text(json.dumps({"machine": machine, "rows": rows}, indent=1))
    out.with_suffix(".md").write_text("\n".join(md))
    print("\n".join(md))
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None,
                    help="demonstrations config: scenarios and expert settings (default configs/demos_tiny.yaml; "
                         "with --suite configs/demos_reference.yaml, its expert settings only)")
    ap.add_argument("--horizon-s", type=float, default=None,
                    help="mission length, s (default 24, N = 8; with --suite: each case's own)")
    ap.add_argument("--windows", default=None, help="receding windows H:k, comma-separated (default 2:1,4:1,4:2; "
                                                    "with --suite 10:5)")
    ap.add_argument("--json", default=None, help="also write the rows as JSON")
    ap.add_argument("--suite", default=None, help="a planner suite YAML: run its cases instead (see above)")
    ap.add_argument("--cases", default=None, help="--suite: comma-separated case names (default all)")
    ap.add_argument("--lanes", type=int, default=1, help="--suite: cases at a time, one process each")
    ap.add_argument("--full", action="store_true", help="--suite: also the full-horizon expert at the same settings")
    ap.add_argument("--reference", default=str(ROOT / "bench" / "results" / "planner_suite.json"),
                    help="--suite: the planner suite's JSON to compare with")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "expert_suite"), help="--suite: output stem")
    ap.add_argument("--resume", action="store_true",
                    help="--suite: keep the finished cases of OUT.partial.jsonl and run the others")
    args = ap.parse_args(argv)
    if args.suite:
        args.config = args.config or str(ROOT / "configs" / "demos_reference.yaml")
        args.windows = args.windows or "10:5"
        if args.lanes < 1:
            ap.error("--lanes must be >= 1")
        return main_suite(args)
    args.config = args.config or str(ROOT / "configs" / "demos_tiny.yaml")
    args.horizon_s = 24.0 if args.horizon_s is None else args.horizon_s
    args.windows = args.windows or "2:1,4:1,4:2"

    from agents.demos.config import load_demos_config
    from agents.suites import build_scenario, deep_merge
    from baselines.experts import FullHorizonExpert, RecedingHorizonExpert, rollout
    from envs.mission.world import World

    cfg = load_demos_config(args.config)
    settings = cfg.expert.planner_settings(cfg.source_dir)
    cut = {"time": {"horizon_s": args.horizon_s}}
    rows = []
    for task in cfg.tasks():
        if task.source == "file":
            task = type(task)(**{**task.__dict__, "scenario": deep_merge(task.scenario, cut)})
        else:
            task = type(task)(**{**task.__dict__, "overrides": deep_merge(task.overrides, cut)})
        world = World(build_scenario(task))
        world.tin, world.link_model  # built once, outside the timings
        rows.append(_row(task.key, "full horizon", rollout(FullHorizonExpert(settings), world), world))
        for w in args.windows.split(","):
            h, k = (int(x) for x in w.split(":"))
            ex = RecedingHorizonExpert(settings, horizon_steps=h, execute_steps=k)
            rows.append(_row(task.key, f"receding H={h} k={k}", rollout(ex, world), world))
            print(f"{task.key} {w}: done", file=sys.stderr)

    print(f"machine: {os.cpu_count()} cores, {cpu_model()}, load {' '.join(f'{x:.2f}' for x in os.getloadavg())}, "
          f"{time.strftime('%Y-%m-%dT%H:%MZ', time.gmtime())}")
    print(f"config {Path(args.config).name}, missions cut to {args.horizon_s:g} s; planner: solver {settings.solver}, "
          f"{settings.time_limit_s:g} s and gap {settings.rel_gap:g} per solve, at most {settings.max_iterations} solves, "
          f"carry-over {settings.carry_over_s:g} s")
    print()
    print("| scenario | expert | N | labels | s/label median | mean | max | episode [s] | MILP solves | status | J ITM | ITM chain steps |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|---:|---:|")
    for r in rows:
        flag = " (time limit hit)" if r["time_limit_hit"] else ""
        print(f"| {r['scenario']} | {r['expert']} | {r['n_steps']} | {r['labels']} | {r['s_per_label_median']:.2f} "
              f"| {r['s_per_label_mean']:.2f} | {r['s_per_label_max']:.2f} | {r['episode_s']:.1f} | {r['solves']} "
              f"| {r['status']}{flag} | {r['J_itm']:.2f} | {r['chain_steps_itm']} |")
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
