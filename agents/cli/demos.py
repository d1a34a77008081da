"""``skyrelay demos CONFIG --out DIR``: generate (or resume) an expert-demonstration dataset.

Options: ``--workers N`` and ``--backend process|ray`` override the config's (checked by the
config's rules: 1 to 1024 workers); ``--retry-failed`` runs again the scenarios the manifest
records as failed (by default they are skipped, like the finished ones); ``--limit K`` (K >= 1)
stops after K new results; ``--minari ID`` exports the single-agent view as a Minari dataset
afterwards (``demos`` extra); ``--no-progress`` hides the bar.

Every input is checked before anything is created or generated: the config, the options, the
extras (``ray`` for ``--backend ray``, ``minari`` for ``--minari``) and ``--out`` (empty, new, or a
dataset of this config). On resume every finished episode's shard is verified against the
manifest; one that fails is named on stderr (``skyrelay: warning: ...``) and generated again.

Exit status (:data:`EXIT_OK`, :data:`EXIT_FAILED`, :data:`EXIT_USAGE`, :func:`exit_status`):

- 0: no scenario of the config is recorded as failed (all done, or all that ``--limit`` reached);
- 1: at least one scenario is recorded as failed, by this run or an earlier one whose failures
  were skipped (each listed on stderr; the other episodes are written, and exported with
  ``--minari``);
- 2: bad input (a bad config or option, a folder that is not a dataset of this config, a missing
  extra, a corrupt dataset), one line ``skyrelay: error: ...`` on stderr, nothing written;
- 130 / 143: stopped by SIGINT / SIGTERM (the finished episodes stay; a rerun continues).
"""

from __future__ import annotations

import argparse
import sys
from typing import Any

__all__ = ["add_parser", "run", "exit_status", "EXIT_OK", "EXIT_FAILED", "EXIT_USAGE"]

EXIT_OK = 0
"""No scenario of the config recorded as failed."""
EXIT_FAILED = 1
"""Some scenario recorded as failed (this run's or an earlier, skipped one)."""
EXIT_USAGE = 2
"""Bad input; nothing written."""


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``demos`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("demos", help="expert demonstrations: run the planner, replay, write a dataset",
                              description=__doc__.split("\n\n")[0])
    p.add_argument("config", help="demonstrations config YAML, e.g. configs/demos_tiny.yaml")
    p.add_argument("--out", required=True, help="dataset folder (created; rerun to resume)")
    p.add_argument("--workers", type=int, default=None, help="parallel scenarios (default: the config's)")
    p.add_argument("--backend", choices=["process", "ray"], default=None, help="default: the config's")
    p.add_argument("--retry-failed", action="store_true", help="run again the scenarios recorded as failed")
    p.add_argument("--limit", type=_positive_int, default=None, help="stop after this many new results (>= 1)")
    p.add_argument("--minari", metavar="ID", default=None,
                   help="afterwards export the centralised view as Minari dataset ID (needs the demos extra)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)
    return p


def exit_status(summary: Any) -> int:
    """The exit status of a generation (:class:`agents.demos.generate.GenerationSummary`): see the
    module docstring."""
    return EXIT_FAILED if summary.any_failed else EXIT_OK


def run(args: argparse.Namespace) -> int:
    """The ``demos`` subcommand; returns the exit status."""
    from agents.demos.config import DemosConfigError, load_demos_config
    from agents.demos.format import DatasetError
    from agents.demos.generate import generate

    err = sys.stderr
    try:
        cfg = load_demos_config(args.config).with_overrides(workers=args.workers, backend=args.backend)
        if args.minari:
            from agents.demos.minari_export import import_minari

            import_minari()
        summary = generate(cfg, args.out, retry_failed=args.retry_failed, progress=not args.no_progress,
                           limit=args.limit)
    except (DemosConfigError, DatasetError, ImportError, FileNotFoundError) as exc:
        print(f"skyrelay: error: {exc}", file=err)
        return EXIT_USAGE
    for key, reason in summary.failed_before:
        print(f"failed earlier: {key}: {reason}", file=err)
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
            return EXIT_USAGE
        print(f"minari: {args.minari}: {ds.total_episodes} episodes, {ds.total_steps} steps")
    return exit_status(summary)
