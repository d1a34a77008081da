"""The ``skyrelay`` command line.

Subcommands (one module each):

- ``skyrelay scenario show CONFIG [--map PNG]`` (:mod:`agents.cli.scenario`): validate a scenario,
  print it with terrain statistics, write a map.
- ``skyrelay terrain info FILE`` (:mod:`agents.cli.terrain`): bounds, resolution, samples, voids
  and elevation statistics of an SRTM ``.hgt`` tile (or a GeoTIFF with the ``geotiff`` extra).
- ``skyrelay plan CONFIG --out DIR`` (:mod:`agents.cli.plan`): the paper's iterative planner
  (Algorithm 3).
- ``skyrelay train [CONFIG]`` (:mod:`agents.cli.train`): a learned relay policy,
  ``algo: bc | dagger | ppo | bc_ppo`` (:mod:`agents.learn.runner`); without CONFIG the shipped
  PPO config.
- ``skyrelay demos CONFIG --out DIR`` (:mod:`agents.cli.demos`): expert demonstrations
  (:mod:`agents.demos`, ``docs/dataset.md``).
- ``skyrelay evaluate CONFIG --out DIR`` (:mod:`agents.cli.evaluate`): the benchmark on a held-out
  suite (:mod:`agents.evaluate`).

Errors in the user's input (a missing or unreadable file, a broken or implausible tile, an invalid
scenario, an output that cannot be written) print one clear message to stderr and exit with status
2; nothing already written is touched. Warnings (e.g. a scenario whose ceiling lies below its
terrain) print as ``skyrelay: warning: ...``. Every command exits 130 / 143 after SIGINT / SIGTERM
(:mod:`agents.cli.signals`; ``skyrelay plan`` keeps the best plan so far, see :mod:`agents.cli.plan`).
"""

from __future__ import annotations

import argparse
import signal
import sys
import warnings
from typing import Sequence, TextIO

from agents.cli import demos, evaluate, plan, scenario, terrain, train
from agents.cli.signals import Interrupted, StopSignals

__all__ = ["main", "build_parser", "user_error_message"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and documentation)."""
    p = argparse.ArgumentParser(prog="skyrelay", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    for command in (scenario, terrain, plan, train, demos, evaluate):
        command.add_parser(sub)
    return p


def user_error_message(exc: BaseException) -> str | None:
    """The one-line message for an error in the user's input, or None for anything else (a bug)."""
    from baselines.plan import PlanError
    from baselines.planner import PlannerConfigError
    from envs.core.fileio import OutputError
    from envs.radio.link import LinkError
    from envs.scenario.model import ScenarioError
    from envs.terrain.dem import TerrainError

    if isinstance(exc, (ScenarioError, TerrainError, LinkError, PlanError, OutputError, PlannerConfigError)):
        return str(exc)
    if isinstance(exc, OSError):
        where = f"{exc.filename}: " if exc.filename else ""
        return f"{where}{exc.strerror or exc}"
    return None


def _show_warning(message: Warning | str, category: type[Warning], filename: str, lineno: int,
                  file: TextIO | None = None, line: str | None = None) -> None:
    print(f"skyrelay: warning: {message}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``skyrelay`` console script."""
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    with warnings.catch_warnings(), StopSignals():
        warnings.showwarning = _show_warning
        try:
            return int(args.func(args) or 0)
        except KeyboardInterrupt as exc:
            signum = exc.signum if isinstance(exc, Interrupted) else int(signal.SIGINT)
            print(f"skyrelay: {signal.Signals(signum).name}: interrupted", file=sys.stderr)
            return 128 + signum
        except Exception as exc:
            msg = user_error_message(exc)
            if msg is None:
                raise
            print(f"skyrelay: error: {msg}", file=sys.stderr)
            return 2

