"""The ``skyrelay`` command line.

Subcommands:

- ``skyrelay scenario show CONFIG [--map PNG]``: validate a scenario, print it with terrain
  statistics, write a map.
- ``skyrelay terrain info FILE``: bounds, resolution, samples, voids and elevation statistics of
  an SRTM ``.hgt`` tile (or a GeoTIFF with the ``geotiff`` extra).
- ``skyrelay plan CONFIG --out DIR``: the paper's iterative planner (Algorithm 3).
- ``skyrelay train [--config configs/ppo.yaml ...]``: shared-parameter PPO (``agents.train_ppo``).

Errors in the user's input (a missing file, a broken tile, an invalid scenario) print one clear
message to stderr and exit with status 2; nothing already written is touched.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

__all__ = ["main", "build_parser"]


def _cmd_scenario_show(args: argparse.Namespace) -> int:
    from envs.scenario.model import load_scenario
    from envs.mission.world import World
    from envs.rendering.scenario_map import write_scenario_map

    sc = load_scenario(args.config, check_terrain=False)
    world = World(sc)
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
    out = Path(args.map) if args.map else Path("runs") / f"{sc.name}_map.png"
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
    from agents.train_ppo import main as train_main

    return int(train_main(args.train_args) or 0)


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

    tr = sub.add_parser("train", help="shared-parameter PPO on the relay environment (agents/train_ppo.py)",
                        add_help=False)
    tr.add_argument("train_args", nargs=argparse.REMAINDER, help="arguments of agents.train_ppo (see --help)")
    tr.set_defaults(func=_cmd_train)
    from agents import demos_cmd
    demos_cmd.add_parser(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``skyrelay`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv[:1] == ["train"]:  # its own parser (agents.train_ppo), --help included
        from agents.train_ppo import main as train_main

        return int(train_main(argv[1:]) or 0)
    parser = build_parser()
    args = parser.parse_args(argv)
    from envs.scenario.model import ScenarioError

    user_errors: tuple[type[BaseException], ...] = (ScenarioError, FileNotFoundError, IsADirectoryError)
    try:
        from envs.terrain.dem import TerrainError

        user_errors = user_errors + (TerrainError,)
    except ImportError:  # pragma: no cover - terrain always ships
        pass
    try:
        return int(args.func(args) or 0)
    except user_errors as exc:
        print(f"skyrelay: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
