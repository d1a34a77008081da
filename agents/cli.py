"""The ``skyrelay`` command line.

Subcommands:

- ``skyrelay scenario show CONFIG [--map PNG]``: validate a scenario, print it with terrain
  statistics, write a map.
- ``skyrelay terrain info FILE``: bounds, resolution, samples, voids and elevation statistics of
  an SRTM ``.hgt`` tile (or a GeoTIFF with the ``geotiff`` extra).
- ``skyrelay plan CONFIG --out DIR``: the paper's iterative planner (Algorithm 3).
- ``skyrelay train CONFIG``: a learned relay policy, ``algo: bc | dagger | ppo | bc_ppo``
  (``agents.train``); ``skyrelay train [--config configs/ppo.yaml ...]`` (or a CONFIG without
  ``algo``): the original shared-parameter PPO script (``agents.train_ppo``).
- ``skyrelay demos CONFIG --out DIR``: expert demonstrations (``agents.demos``, ``docs/dataset.md``).
- ``skyrelay evaluate CONFIG --out DIR``: the benchmark on a held-out suite (``agents.evaluate_cmd``).

Errors in the user's input (a missing or unreadable file, a broken or implausible tile, an invalid
scenario, an output that cannot be written) print one clear message to stderr and exit with status
2; nothing already written is touched. Warnings (e.g. a scenario whose ceiling lies below its
terrain) print as ``skyrelay: warning: ...``. ``skyrelay plan`` exits 130 / 143 after SIGINT /
SIGTERM (see :mod:`agents.plan_cmd`).
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import warnings
from pathlib import Path
from typing import Sequence, TextIO

from agents import demos_cmd, evaluate_cmd

__all__ = ["main", "build_parser"]


def _cmd_scenario_show(args: argparse.Namespace) -> int:
    from envs.core.fileio import check_output_folder
    from envs.scenario.model import load_scenario
    from envs.mission.world import World
    from envs.rendering.scenario_map import write_scenario_map

    if args.map is not None:
        check_output_folder(Path(args.map).parent, what="--map folder")
    sc = load_scenario(args.config, check_terrain=False)
    world = World(sc)
    out = Path(args.map) if args.map else Path("runs") / f"{sc.name}_map.png"
    check_output_folder(out.parent, what="map folder")
    terrain = world.terrain
    print(sc.to_yaml().rstrip())
    print("---")
    stats = terrain.stats()
    print("terrain:")
    for k, v in stats.items():
        print(f"  {k}: {v}")
    st = world.stations_m
    print("stations (antenna positions, m):")
    print(f"  {sc.base.name}: ({st[0, 0]:.1f}, {st[0, 1]:.1f}, {st[0, 2]:.1f})")
    print(f"  {sc.target.name}: ({st[1, 0]:.1f}, {st[1, 1]:.1f}, {st[1, 2]:.1f})")
    print(f"steps: N = {sc.n_steps} at dt = {sc.time.dt_s} s")
    direct = world.link_model.station_link()
    block = float(terrain.los_obstruction_m(st[0], st[1])[0])
    print(f"direct link ({sc.base.name} <-> {sc.target.name}): terrain {block:+.1f} m above the line of sight; "
          f"ITM loss {direct.loss_db[0]:.1f} / {direct.loss_db[1]:.1f} dB against budgets "
          f"{direct.l_max_db[0]:.1f} / {direct.l_max_db[1]:.1f} dB (eq. 47): "
          f"{'up' if bool(direct.up.all()) else 'DOWN'}")
    write_scenario_map(world, out)
    print(f"map: {out}")
    return 0


def _cmd_terrain_info(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if path.suffix.lower() in (".tif", ".tiff"):
        from envs.terrain.dem import read_geotiff

        dem = read_geotiff(path)
        import numpy as np

        info = {
            "file": str(path),
            "lat_north_deg": dem.lat_north_deg,
            "lon_west_deg": dem.lon_west_deg,
            "shape": list(dem.elevation_m.shape),
            "voids_filled": dem.n_voids_filled,
            "min_m": float(np.min(dem.elevation_m)),
            "max_m": float(np.max(dem.elevation_m)),
            "mean_m": float(np.mean(dem.elevation_m)),
        }
    else:
        from envs.terrain.dem import hgt_info

        info = hgt_info(path)
    if args.json:
        print(json.dumps(info, indent=2, default=str))
    else:
        width = max(len(k) for k in info)
        for k, v in info.items():
            print(f"{k:<{width}}  {v}")
    return 0


def _cmd_plan(args: argparse.Namespace) -> int:
    from agents.plan_cmd import run_plan

    return run_plan(args)


def _cmd_train(args: argparse.Namespace) -> int:
    if args.train_config is not None:
        from agents.train_config import is_learn_config

        if args.config is not None:
            print("skyrelay train: error: give CONFIG or --config, not both", file=sys.stderr)
            return 2
        if is_learn_config(args.train_config):
            from agents.train import run as run_learn

            return int(run_learn(argparse.Namespace(config=args.train_config, output_dir=args.output_dir,
                                                    seed=args.seed, no_progress=args.no_progress)) or 0)
        args.config = args.train_config
    from agents.train_ppo import run

    return int(run(args) or 0)


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (exposed for tests and documentation)."""
    p = argparse.ArgumentParser(prog="skyrelay", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)

    sc = sub.add_parser("scenario", help="scenario tools")
    sc_sub = sc.add_subparsers(dest="action", required=True)
    show = sc_sub.add_parser("show", help="validate and print a scenario, write its map")
    show.add_argument("config", help="scenario YAML, e.g. configs/paper.yaml")
    show.add_argument("--map", help="PNG path for the map (default runs/<name>_map.png)")
    show.set_defaults(func=_cmd_scenario_show)

    te = sub.add_parser("terrain", help="terrain tools")
    te_sub = te.add_subparsers(dest="action", required=True)
    info = te_sub.add_parser("info", help="statistics of an SRTM .hgt tile or GeoTIFF")
    info.add_argument("file")
    info.add_argument("--json", action="store_true", help="print JSON")
    info.set_defaults(func=_cmd_terrain_info)

    pl = sub.add_parser("plan", help="run the iterative MILP + ITM planner (Algorithm 3)")
    pl.add_argument("config", help="scenario YAML, e.g. configs/paper.yaml")
    pl.add_argument("--out", required=True, help="output folder for the plan and figures")
    pl.add_argument("--planner", default=None, help="planner settings YAML (default configs/planner.yaml)")
    pl.add_argument("--solver", default=None, choices=["SCIP", "HIGHS", "CBC"], help="override the MILP solver")
    pl.add_argument("--time-limit", type=float, default=None, help="override the per-solve time limit, s")
    pl.add_argument("--max-iterations", type=int, default=None, help="override the iteration cap")
    pl.add_argument("--rule", default=None, choices=["fixed", "adaptive"], help="radius update rule")
    pl.set_defaults(func=_cmd_plan)

    from agents.train_ppo import DESCRIPTION, add_arguments

    tr = sub.add_parser("train", help="train a relay policy: CONFIG with algo bc | dagger | ppo | bc_ppo "
                        "(agents/train.py), or --config for the PPO script (agents/train_ppo.py)",
                        description=DESCRIPTION)
    tr.add_argument("train_config", nargs="?", default=None, metavar="CONFIG",
                    help="train YAML with an algo key (configs/bc.yaml, dagger.yaml, bc_ppo.yaml, ppo_v2.yaml)")
    add_arguments(tr)
    tr.set_defaults(func=_cmd_train)
    demos_cmd.add_parser(sub)
    evaluate_cmd.add_parser(sub)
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
    from agents.plan_cmd import Interrupted, StopSignals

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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
