"""``skyrelay scenario show CONFIG [--map PNG]``: validate a scenario, print it with terrain
statistics and the direct link's budget, write a map."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

__all__ = ["add_parser", "show"]


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Add the ``scenario`` subcommand (action ``show``) to an ``argparse`` subparsers object."""
    sc = subparsers.add_parser("scenario", help="scenario tools")
    sc_sub = sc.add_subparsers(dest="action", required=True)
    show_p = sc_sub.add_parser("show", help="validate and print a scenario, write its map")
    show_p.add_argument("config", help="scenario YAML, e.g. configs/paper.yaml")
    show_p.add_argument("--map", help="PNG path for the map (default runs/<name>_map.png)")
    show_p.set_defaults(func=show)
    return sc


def show(args: argparse.Namespace) -> int:
    """``skyrelay scenario show``; returns the exit status."""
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
    pl = world.placement
    print(f"class: {_CLASS_TEXT[pl.scenario_class]} ({pl.scenario_class})")
    print(f"relay placement: {pl.summary()}")
    if pl.found:
        for u, p, r, t in zip(sc.uavs, pl.positions_m, pl.loiter_radius_m, pl.reach_s):
            print(f"  {u.name}: ({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) m, loiter radius {r:.0f} m, "
                  f"reached in {t:.0f} s at V_max")
        print(f"  worst hop margin around the loiter circles {pl.worst_margin_db:+.1f} dB; "
              f"chain up from step {pl.hold_step}: {pl.steps_at_placement} of {sc.n_steps} steps")
    print(f"chain-up bound: at most {pl.chain_bound_steps} of {sc.n_steps} steps in any flight "
          f"(first possible step {min(pl.bound_first_step, sc.n_steps + 1)}; ITM at most {pl.allowance_db:.2f} dB "
          f"below free space, {'proved for median quantiles' if pl.bound_proved else 'assumed'})")
    write_scenario_map(world, out, placement=pl)
    print(f"map: {out}")
    return 0


_CLASS_TEXT = {
    "chain_up_at_start": "the chain is up at the starts",
    "needs_relays": "needs relays, and a placement closes the chain",
    "unreachable": "no placement found that closes the chain within the mission",
}
