"""Where the planner's time goes, side by side for several code trees (e.g. main and a change).

    python bench/bench_planner_speed.py --trees main=../main,new=. --cases paper
    python bench/bench_planner_speed.py --trees main=../main,new=. \\
        --cases paper,r2_lothian_s0,r3_pyrenees_s1 --suite configs/planner_suite_relay.yaml

Every (case, tree) pair runs in a fresh process with that tree's code (``python`` started in the
tree's folder), one at a time, the trees interleaved case by case so that both see the same load.
A case is the suite's (``--suite``, default ``configs/planner_suite_relay.yaml``: the paper
scenario and sampled relay-task scenarios) and is planned with the shipped default settings of
that tree. For each run: the planner's wall time, its split (in the solver: the solver's own
solving time where it reports one; outside it: model build, warm starts, handing the model to the
solver, ITM check, the rest), the share outside the solver, solves, termination, J under ITM and
the ITM-verified chain-up steps; and per solve: limit, in/outside the solver, time to the first and
to the returned incumbent, whether the warm start was kept. Writes ``OUT.json`` (every number,
the machine, each tree's commit, the load before and after every run) and ``OUT.md``.

``--merge A.json,B.json,... --as OLD,NEW`` runs nothing: it joins the runs of several results
files into one report, each file's trees renamed in their order (its first tree OLD, its second
NEW), with every file's commits, dates and notes kept (a suite run side by side in parts).

``--busy N`` runs every case with N other processes busy on the machine (each a Python loop that
keeps one core at 100 % for the run's length): how much a tree's plan depends on the machine's
load, which a time-limited search does and a search with a fixed amount of work does not.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from bench._machine import cpu_model  # noqa: E402

DEFAULT_SUITE = ROOT / "configs" / "planner_suite_relay.yaml"
DEFAULT_OUT = ROOT / "bench" / "results" / "planner_speed"

# Runs inside a tree's folder, with that tree's code: plan one case, print one JSON line.
CHILD = r"""
import json, sys, time
sys.path.insert(0, ".")
from bench.bench_planner_suite import case_scenario, load_suite
from baselines.planner import plan, load_planner_settings
from envs.mission.world import World
from envs.mission.evaluate import score
suite = load_suite(sys.argv[1])
case = next(c for c in suite["cases"] if c["name"] == sys.argv[2])
world = World(case_scenario(case, suite.get("horizon_s"), suite.get("raise_starts", False)))
t0 = time.perf_counter()
p = plan(world, load_planner_settings(sys.argv[3] if len(sys.argv) > 3 and sys.argv[3] else None))
wall = time.perf_counter() - t0
s = score(world, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
its = []
for r in p.history:
    its.append({k: getattr(r, k, None) for k in (
        "index", "status", "time_limit_s", "build_time_s", "start_time_s", "solve_time_s", "itm_time_s",
        "solver_own_s", "first_incumbent_s", "incumbent_s", "warm_start_accepted", "n_failing_chain", "warm_start",
        "start_solver_s")})
print(json.dumps({"wall_s": wall, "termination": p.termination, "solves": p.n_iterations, "j_itm": float(s.J_itm),
                  "chain_up_itm": int(s.steps_chain_up_itm), "verified_chain_steps": int(p.verified_chain_steps),
                  "no_chain_check_s": float(p.solver.get("no_chain_check_s", 0.0)), "iterations": its}))
"""


def _load() -> list[float]:
    return [round(x, 2) for x in os.getloadavg()]


def _commit(tree: Path) -> str:
    try:
        out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "-C", str(tree), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, check=True).stdout.strip()
        return out.stdout.strip() + ("+changes" if dirty else "")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def split(run: dict[str, Any]) -> dict[str, float]:
    """The run's wall time split (seconds): in the solver, model build, warm starts (and the part
    of them in HiGHS: polish and carry-over), handing the model to the solver, ITM, the rest; the
    share outside the solver, and outside any solver (the warm starts' HiGHS time counted in)."""
    its = run["iterations"]
    solve = sum(r["solve_time_s"] for r in its)
    own = sum(r["solver_own_s"] if r.get("solver_own_s") is not None else r["solve_time_s"] for r in its)
    build = sum(r["build_time_s"] - r["start_time_s"] for r in its)
    starts = sum(r["start_time_s"] for r in its)
    highs = sum(r.get("start_solver_s") or 0.0 for r in its)
    itm = sum(r["itm_time_s"] for r in its)
    wall = run["wall_s"]
    return {"solver_s": own, "model_s": build, "starts_s": starts, "starts_highs_s": highs, "handover_s": solve - own,
            "itm_s": itm, "rest_s": wall - own - build - starts - (solve - own) - itm,
            "outside_share": (wall - own) / wall if wall else 0.0,
            "outside_any_share": (wall - own - highs) / wall if wall else 0.0}


BUSY = "while True: pass"
"""A process that keeps one core busy until it is stopped (``--busy``)."""


def run_one(tree: Path, suite: Path, case: str, timeout_s: float, planner: str | None = None,
            busy: int = 0) -> dict[str, Any]:
    """One case planned with ``tree``'s code (and ``planner``'s settings, else its shipped defaults)
    in a fresh process, with ``busy`` other processes keeping a core each busy meanwhile."""
    py = tree / ".venv" / "bin" / "python"
    exe = str(py) if py.exists() else sys.executable
    hogs = [subprocess.Popen([sys.executable, "-c", BUSY]) for _ in range(busy)]
    t0 = time.perf_counter()
    try:
        res = subprocess.run([exe, "-c", CHILD, str(suite.resolve()), case, planner or ""], cwd=tree, capture_output=True, text=True,
                             timeout=timeout_s)
    except subprocess.TimeoutExpired:
        return {"error": f"timed out after {timeout_s:g} s"}
    finally:
        for h in hogs:
            h.kill()
            h.wait()
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
    if res.returncode != 0 or not lines:
        tail = (res.stderr or res.stdout).strip().splitlines()[-1:] or ["no output"]
        return {"error": f"exit {res.returncode}: {tail[0]}", "process_s": time.perf_counter() - t0}
    out = json.loads(lines[-1])
    out["process_s"] = time.perf_counter() - t0
    out.update(split(out))
    return out


def _f(x: Any, spec: str = ".1f") -> str:
    return "-" if x is None else format(x, spec)


def markdown(result: dict[str, Any]) -> list[str]:
    """The tables of ``result`` (:func:`main`'s JSON)."""
    trees = list(result["trees"])
    lines = [f"# The planner's time, side by side", "",
             f"`{result['command']}`; {result['date']}; {result['machine']}; "
             + "; ".join(f"{t} at {c}" for t, c in result["trees"].items())
             + (f"; {result['busy']} other process(es) keeping a core busy during every run" if result.get("busy") else ""), "",
             *([f"Note: {result['note']}", ""] if result.get("note") else []),
             *([f"- {src}" for src in result.get("sources", [])] + [""] if result.get("sources") else []),
             "| case | tree | termination | solves | wall [s] | in the solver [s] | outside [s] (share) | outside any solver | "
             "model / starts (in HiGHS) / handover / ITM / rest [s] | J ITM | chain up ITM (verified) | load before |",
             "|---|---|---|---:|---:|---:|---:|---:|---|---:|---:|---|"]
    for row in result["runs"]:
        r = row["result"]
        if "error" in r:
            lines.append(f"| {row['case']} | {row['tree']} | {r['error']} | | | | | | | | | {row['load_before']} |")
            continue
        lines.append(
            f"| {row['case']} | {row['tree']} | {r['termination']} | {r['solves']} | {r['wall_s']:.1f} | {r['solver_s']:.1f} "
            f"| {r['wall_s'] - r['solver_s']:.1f} ({100 * r['outside_share']:.0f} %) | {100 * r['outside_any_share']:.0f} % "
            f"| {r['model_s']:.1f} / {r['starts_s']:.1f} ({r['starts_highs_s']:.1f}) / {r['handover_s']:.1f} / {r['itm_s']:.1f} "
            f"/ {r['rest_s']:.1f} "
            f"| {r['j_itm']:.1f} | {r['chain_up_itm']} ({r['verified_chain_steps']}) | {row['load_before']} |")
    lines += ["", "| tree | cases | median wall [s] | summed wall [s] | summed outside share | summed outside any solver "
              "| summed ITM-verified chain-up steps | cases with fewer verified steps than the first tree |",
              "|---|---:|---:|---:|---:|---:|---:|---|"]
    by = {(row["tree"], row["case"]): row["result"] for row in result["runs"]}
    for t in trees:
        ok = [row["result"] for row in result["runs"] if row["tree"] == t and "error" not in row["result"]]
        if not ok:
            continue
        wall = sum(r["wall_s"] for r in ok)
        outside = sum(r["wall_s"] - r["solver_s"] for r in ok)
        outside_any = sum(r["wall_s"] - r["solver_s"] - r["starts_highs_s"] for r in ok)
        fewer = [c for (tt, c), r in by.items() if tt == t and "error" not in r
                 and "error" not in by.get((trees[0], c), {"error": 1})
                 and r["verified_chain_steps"] < by[(trees[0], c)]["verified_chain_steps"]]
        lines.append(f"| {t} | {len(ok)} | {statistics.median(r['wall_s'] for r in ok):.1f} | {wall:.1f} "
                     f"| {100 * outside / wall:.0f} % | {100 * outside_any / wall:.0f} % "
                     f"| {sum(r['verified_chain_steps'] for r in ok)} | "
                     + ("-" if t == trees[0] else (", ".join(fewer) if fewer else "none")) + " |")
    lines += ["", "Per solve (limit; in / outside the solver; first / returned incumbent after the solver's start; "
              "warm start kept):", ""]
    for row in result["runs"]:
        r = row["result"]
        if "error" in r:
            continue
        parts = []
        for it in r["iterations"]:
            inside = it["solver_own_s"] if it.get("solver_own_s") is not None else it["solve_time_s"]
            total = it["build_time_s"] + it["solve_time_s"] + it["itm_time_s"]
            kept = {None: "-", True: "kept", False: "not kept"}[it.get("warm_start_accepted")]
            parts.append(f"{it['index']}: {_f(it['time_limit_s'], 'g')} s; {inside:.1f} / {total - inside:.1f}; "
                         f"{_f(it.get('first_incumbent_s'))} / {_f(it.get('incumbent_s'))}; {kept}")
        lines.append(f"- {row['case']}, {row['tree']}: " + " | ".join(parts))
    return lines


def merge(paths: list[Path], names: list[str]) -> dict[str, Any]:
    """The runs of several results files as one result (:func:`main`'s JSON): each file's trees
    renamed to ``names`` in their order, each tree's commits joined, one ``sources`` line a file.

    Raises:
        ValueError: a file that is not a results file, with another number of trees than
            ``names``, or a (case, tree) pair that two files both hold.
    """
    runs: list[dict[str, Any]] = []
    commits: dict[str, list[str]] = {n: [] for n in names}
    sources, dates, machines = [], [], []
    seen: set[tuple[str, str]] = set()
    for path in paths:
        try:
            data = json.loads(Path(path).read_text())
            order = list(data["trees"])
            file_runs = data["runs"]
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise ValueError(f"{path}: not a results file of this benchmark ({type(exc).__name__}: {exc})") from None
        if len(order) != len(names):
            raise ValueError(f"{path}: has {len(order)} trees ({', '.join(order)}), --as names {len(names)}")
        rename = dict(zip(order, names))
        for t, c in data["trees"].items():
            if c not in commits[rename[t]]:
                commits[rename[t]].append(c)
        for r in file_runs:
            key = (r["case"], rename[r["tree"]])
            if key in seen:
                raise ValueError(f"{path}: case {key[0]} of tree {key[1]} is in an earlier file too")
            seen.add(key)
            runs.append({**r, "tree": rename[r["tree"]]})
        note = (f"; {data['busy']} other process(es) keeping a core busy during every run" if data.get("busy") else "") \
            + (f"; note: {data['note']}" if data.get("note") else "")
        sources.append(f"`{Path(path).name}`: `{data.get('command', '?')}`, {data.get('date', '?')}, "
                       + ", ".join(f"{rename[t]} = {c}" for t, c in data["trees"].items()) + note)
        dates.append(str(data.get("date", "?")))
        machines.append(str(data.get("machine", "?")))
    return {"command": "python bench/bench_planner_speed.py --merge " + ",".join(str(p) for p in paths)
                       + " --as " + ",".join(names),
            "date": f"{min(dates)} to {max(dates)}", "machine": "; ".join(dict.fromkeys(machines)),
            "trees": {n: ", ".join(c) for n, c in commits.items()}, "busy": 0, "sources": sources, "runs": runs}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--merge", default=None, help="A.json,B.json,...: join these results files into one report (runs nothing)")
    ap.add_argument("--as", dest="as_names", default=None, help="with --merge: the names of each file's trees, in order")
    ap.add_argument("--trees", required=False,
                    help="NAME=PATH[:PLANNER_YAML],... code trees to compare (each with its .venv or this python), each "
                         "with planner settings (default: the tree's shipped defaults)")
    ap.add_argument("--cases", default="paper", help="comma-separated case names of the suite, or all (default paper)")
    ap.add_argument("--suite", default=str(DEFAULT_SUITE), help="suite YAML (default configs/planner_suite_relay.yaml)")
    ap.add_argument("--timeout", type=float, default=1800.0, help="seconds per run (default 1800)")
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output stem: writes OUT.json and OUT.md")
    ap.add_argument("--busy", type=int, default=0,
                    help="other processes keeping a core busy during every run (default 0: the machine left alone)")
    args = ap.parse_args(argv)
    if args.merge is not None:
        if not args.as_names:
            ap.error("--merge needs --as OLD,NEW (the names of each file's trees, in order)")
        try:
            result = merge([Path(p) for p in args.merge.split(",") if p], [n for n in args.as_names.split(",") if n])
        except ValueError as exc:
            ap.error(f"--merge: {exc}")
        out = Path(args.out)
        if any(out.with_suffix(".json").resolve() == Path(p).resolve() for p in args.merge.split(",") if p):
            ap.error(f"--out: {out.with_suffix('.json')} is one of the files merged; give another stem")
        out.parent.mkdir(parents=True, exist_ok=True)
        out.with_suffix(".json").write_text(json.dumps(result, indent=1))
        out.with_suffix(".md").write_text("\n".join(markdown(result)) + "\n")
        print("\n".join(markdown(result)))
        return 0
    if not args.trees:
        ap.error("--trees is required (or --merge)")
    if args.busy < 0:
        ap.error(f"--busy: expected a number of processes >= 0, got {args.busy}")
    trees: dict[str, Path] = {}
    planners: dict[str, str | None] = {}
    for item in args.trees.split(","):
        name, sep, rest = item.partition("=")
        path, _, yaml_path = rest.partition(":")
        if not sep or not name or not Path(path).is_dir():
            ap.error(f"--trees: expected NAME=PATH[:PLANNER_YAML] with an existing folder, got {item!r}")
        if yaml_path and not Path(yaml_path).is_file():
            ap.error(f"--trees: {name}: no such planner settings file {yaml_path}")
        trees[name] = Path(path).resolve()
        planners[name] = str(Path(yaml_path).resolve()) if yaml_path else None
    suite = Path(args.suite)
    if not suite.is_file():
        ap.error(f"--suite: no such file {suite}")
    from bench.bench_planner_suite import load_suite

    known = {c["name"] for c in load_suite(suite)["cases"]}
    cases = ([c["name"] for c in load_suite(suite)["cases"]] if args.cases == "all"
             else [c for c in args.cases.split(",") if c])
    unknown = [c for c in cases if c not in known]
    if unknown:
        ap.error(f"--cases: not in {suite}: {', '.join(unknown)}")
    from tqdm import tqdm

    result: dict[str, Any] = {
        "command": "python bench/bench_planner_speed.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date": datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%MZ"),
        "machine": f"{os.cpu_count()} cores, {cpu_model()}",
        "trees": {t: _commit(p) + (f" with {Path(planners[t]).name}" if planners[t] else "") for t, p in trees.items()},
        "busy": args.busy, "runs": []}
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with tqdm(total=len(cases) * len(trees), desc="planner runs", unit="run", file=sys.stderr) as bar:
        for case in cases:
            for t, p in trees.items():
                before = _load()
                r = run_one(p, suite, case, args.timeout, planners[t], args.busy)
                result["runs"].append({"case": case, "tree": t, "load_before": before, "load_after": _load(), "result": r})
                bar.update(1)
                out.with_suffix(".json").write_text(json.dumps(result, indent=1))  # every finished run is kept
    out.with_suffix(".md").write_text("\n".join(markdown(result)) + "\n")
    print("\n".join(markdown(result)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
