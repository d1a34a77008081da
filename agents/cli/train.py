"""``skyrelay train [CONFIG]``: train a relay policy (:func:`agents.learn.runner.train`).

``CONFIG`` is a train config with an ``algo`` key (``bc | dagger | ppo | bc_ppo``,
:class:`agents.learn.config.LearnConfig`); without one, the shipped PPO config
(``configs/ppo.yaml``, package data ``agents/data/ppo.yaml``). ``--output-dir`` and ``--seed``
replace the config's; ``--no-progress`` hides the bars. Rerunning a command resumes its run.

Exit status: 0 done, 2 bad input (one line ``skyrelay train: error: ...`` on stderr, nothing
written).
"""

from __future__ import annotations

import argparse
import contextlib
import sys
from pathlib import Path
from typing import Any

__all__ = ["DESCRIPTION", "add_arguments", "add_parser", "run"]

DESCRIPTION = "Train a relay policy: algo bc | dagger | ppo | bc_ppo (one YAML config per run)."


def _seed(text: str) -> int:
    """``--seed``: :func:`agents.learn.config.parse_seed`, as argparse's error (exit 2, naming the value)."""
    from agents.learn.config import parse_seed

    try:
        return parse_seed(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_arguments(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of ``skyrelay train``."""
    p.add_argument("config", nargs="?", default=None, metavar="CONFIG",
                   help="train YAML with an algo key (configs/bc.yaml, dagger.yaml, bc_ppo.yaml, ppo.yaml); "
                        "default: the shipped configs/ppo.yaml")
    p.add_argument("--output-dir", default=None, help="override output_dir")
    p.add_argument("--seed", type=_seed, default=None, help="override seed (an integer, 0 <= SEED < 2**32)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    p.add_argument("--config", dest="config_option", default=None, help=argparse.SUPPRESS)
    return p


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``train`` subcommand to an ``argparse`` subparsers object."""
    p = subparsers.add_parser("train", help="train a relay policy: CONFIG with algo bc | dagger | ppo | bc_ppo",
                              description=DESCRIPTION)
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def _summary_line(cfg: Any, report: dict[str, Any]) -> str:
    """The policy's folder and its mean evaluation (chain-up steps, J_itm), beside the random policy's."""
    ev = report["evaluation"]["mean"]
    line = f"{cfg.algo}: policy in {Path(cfg.output_dir) / 'policy.zip'}"
    with contextlib.suppress(KeyError, TypeError):
        line += (f"; evaluation ({cfg.link_mode}): chain up {ev['policy']['steps_chain_up_itm']:.1f} steps, "
                 f"J_itm {ev['policy']['J_itm']:.1f}")
        if "random" in ev:
            line += (f" (random: chain up {ev['random']['steps_chain_up_itm']:.1f}, "
                     f"J_itm {ev['random']['J_itm']:.1f})")
    return line


def run(args: argparse.Namespace) -> int:
    """``skyrelay train [CONFIG]``: exit 0 done, 2 bad input (one line on stderr)."""
    from agents.demos.config import DemosConfigError
    from agents.demos.format import DatasetError
    from agents.learn.config import LearnConfigError, load_learn_config
    from agents.learn.policy_io import PolicyFormatError
    from agents.learn.runner import train
    from baselines.planner import PlannerConfigError
    from envs.scenario.model import ScenarioError

    if getattr(args, "config_option", None) is not None:
        print(f"skyrelay train: error: --config is not an option; run skyrelay train {args.config_option} "
              "with a train config (algo: ppo for PPO, e.g. configs/ppo.yaml)", file=sys.stderr)
        return 2
    try:
        cfg = load_learn_config(args.config, output_dir=args.output_dir, seed=args.seed,
                                progress=False if args.no_progress else None)
        report = train(cfg)
    except (LearnConfigError, DemosConfigError, DatasetError, ScenarioError, PlannerConfigError,
            PolicyFormatError) as exc:
        print(f"skyrelay train: error: {exc}", file=sys.stderr)
        return 2
    out = Path(cfg.output_dir)
    print(_summary_line(cfg, report))
    print(f"wrote {out / 'report.json'}, {out / 'learning_curve.png'}")
    return 0
