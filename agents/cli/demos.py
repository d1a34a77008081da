"""``skyrelay demos CONFIG --out DIR``: generate (or resume) an expert-demonstration dataset.

Options: ``--workers N`` and ``--backend process|ray`` override the config's; ``--retry-failed``
runs again the scenarios the manifest records as failed (by default they are skipped, like the
finished ones); ``--limit K`` stops after K new results; ``--minari ID`` exports the single-agent
view as a Minari dataset afterwards (``demos`` extra); ``--no-progress`` hides the bar.

Exit status: 0 when every scenario is recorded (failed ones included: they are listed), 2 for a
user error (bad config, a folder of another config, a missing extra), 1 when nothing could be
generated because every scenario of this run failed.
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser", "run"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``demos`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("demos", help="expert demonstrations: run the planner, replay, write a dataset",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="demonstrations config YAML, e.g. configs/demos_tiny.yaml")
    p.add_argument("--out", required=True, help="dataset folder (created; rerun to resume)")
    p.add_argument("--workers", type=int, default=None, help="parallel scenarios (default: the config's)")
    p.add_argument("--backend", choices=["process", "ray"], default=None, help="default: the config's")
    p.add_argument("--retry-failed", action="store_true", help="run again the scenarios recorded as failed")
    p.add_argument("--limit", type=int, default=None, help="stop after this many new results")
    p.add_argument("--minari", metavar="ID", default=None,
                   help="afterwards export the centralised view as Minari dataset ID (needs the demos extra)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    """The ``demos`` subcommand; returns the exit status."""
    from agents.demos.generate import generate
    from agents.demos.config import DemosConfigError, load_demos_config
    from agents.demos.format import DatasetError

    err = sys.stderr
    try:
        cfg = load_demos_config(args.config)
        if args.workers is not None and args.workers < 1:
            raise DemosConfigError(f"--workers must be >= 1, got {args.workers}")
        summary = generate(cfg, args.out, workers=args.workers, backend=args.backend,
                           retry_failed=args.retry_failed, progress=not args.no_progress, limit=args.limit)
    except (DemosConfigError, DatasetError, ImportError, FileNotFoundError) as exc:
        print(f"skyrelay: error: {exc}", file=err)
        return 2
    for key, reason in summary.failures:
        print(f"failed: {key}: {reason}", file=err)
    print(summary.line())
    if args.minari:
        from agents.demos.data import DemoDataset
        from agents.demos.minari_export import export_minari

        try:
            ds = export_minari(DemoDataset.open(args.out), args.minari)
        except (ImportError, DatasetError, ValueError) as exc:
            print(f"skyrelay: error: Minari export: {exc}", file=err)
            return 2
        print(f"minari: {args.minari}: {ds.total_episodes} episodes, {ds.total_steps} steps")
    return 1 if summary.failed and not summary.ok else 0
