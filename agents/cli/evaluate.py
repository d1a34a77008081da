"""``skyrelay evaluate CONFIG --out DIR``: the benchmark of every method on a held-out suite.

The run itself is :func:`agents.evaluate.run.evaluate`. Options: ``--cache DIR`` (plans and receding-horizon rollouts, reused on rerun; default
``<parent of --out>/evaluate_cache``), ``--methods a,b`` (a subset of the config's methods, by
name), ``--max-scenarios N`` (the first N scenarios), ``--allow-overlap`` (evaluate learned
methods on held-out scenarios they were trained on, their rows marked, instead of refusing),
``--backend process|ray`` and ``--workers N`` (compute the planner's and the receding-horizon
expert's missing cache entries in parallel first: N processes, or Ray, on the cluster that
``RAY_ADDRESS`` names or a local instance with N CPUs; :mod:`agents.evaluate.backend`; a killed run
keeps the entries written and the same command continues), ``--no-progress``.

Exit status: 0 every run succeeded; 1 some run failed (a scenario without a plan, a policy whose
observations do not fit): the outputs are written, each failure is listed on stderr and a method
whose every run failed says so in ``table.md``; 2 bad input (a bad config, ``--methods`` naming no
or an unknown method, a missing or unusable checkpoint, an ``obs_version`` the environment lacks,
a held-out scenario a checkpoint or training config trained on without ``--allow-overlap``,
``--backend ray`` without the ray extra, ``--workers`` below 1, an output or cache folder that cannot be used or that another evaluate run holds), one line
``skyrelay: error: ...`` on stderr and nothing written to ``--out``.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser", "one_line", "run"]


def one_line(message: str) -> str:
    """A message on one line: its non-empty lines joined by "; " (a YAML error's caret line dropped)."""
    parts = [ln.strip() for ln in message.splitlines()]
    return "; ".join(p for p in parts if p and set(p) != {"^"})


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``evaluate`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("evaluate", help="benchmark the planner, experts, heuristics and learned policies "
                              "on a held-out suite", description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="held-out suite YAML, e.g. configs/heldout.yaml")
    p.add_argument("--out", required=True, help="output folder (CSV, table.md, plots, manifest)")
    p.add_argument("--cache", default=None, help="plan cache folder (default: <parent of --out>/evaluate_cache)")
    p.add_argument("--methods", default=None, help="comma-separated method names (default: all of the config's)")
    p.add_argument("--max-scenarios", type=int, default=None, help="evaluate only the first N scenarios")
    p.add_argument("--allow-overlap", action="store_true",
                   help="evaluate learned methods on held-out scenarios they were trained on (rows marked in table.md)")
    p.add_argument("--backend", choices=("process", "ray"), default="process",
                   help="where the planner and receding-horizon cache entries are computed (ray: RAY_ADDRESS or a "
                        "local instance; needs the ray extra)")
    p.add_argument("--workers", type=int, default=1,
                   help="parallel cache entries (process pool size, or the local Ray instance's CPUs; default 1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """The ``evaluate`` subcommand; returns the exit status."""
    from agents.evaluate.config import EvaluationError
    from agents.evaluate.run import evaluate
    from envs.core.fileio import OutputError

    names = None if args.methods is None else [n.strip() for n in args.methods.split(",") if n.strip()]
    try:
        summary = evaluate(args.config, args.out, cache_dir=args.cache, methods=names,
                           max_scenarios=args.max_scenarios, progress=not args.no_progress,
                           allow_overlap=args.allow_overlap, backend=args.backend, workers=args.workers)
    except (EvaluationError, OutputError, ImportError) as exc:
        print(f"skyrelay: error: {one_line(str(exc))}", file=sys.stderr)
        return 2
    for r in summary.rows:
        if r["status"] != "ok":
            print(f"failed: {r['scenario']} {r['method']} (seed {r['seed']}): {r['reason']}", file=sys.stderr)
    print(f"evaluate: {summary.n_ok} run(s) ok, {summary.n_failed} failed; wrote {summary.out}")
    return 1 if summary.n_failed else 0
