"""What is computed from one scenario, built once and shared by the environment, the planner and
the evaluator.

A :class:`~envs.scenario.model.Scenario` is validated data only. A :class:`World` holds what is
derived from it: the terrain on the local ENU grid (built and checked against the starts when the
world is made), the station antennas, the MILP's TIN, the arrays the per-step rules read
(:class:`~envs.mission.rules.ScenarioArrays`) and the ITM link model. The TIN, arrays and link
model are built on first use and then kept on the world; a world never changes its scenario, so
none of them goes stale. Make one world per scenario and pass it around where the same scenario
is used many times (an environment, a planner run, a batch of scores).
"""

from __future__ import annotations

from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from envs.mission.rules import ScenarioArrays
from envs.radio.link import LinkModel
from envs.scenario.model import Scenario, build_terrain, check_against_terrain, station_antennas_m

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.placement import RelayPlacement
    from envs.terrain.grid import Terrain
    from envs.terrain.tin import TIN

__all__ = ["World", "as_world", "build_link_model"]


class World:
    """The derived objects of one scenario.

    Attributes:
        scenario: the validated scenario.
        terrain: its terrain grid (heights in metres above the DEM's datum).
        stations_m: ``(2, 3)`` base and target antenna positions, metres (ground + mast).

    Raises:
        ScenarioError: on construction, if the terrain cannot be built or a start or station does
            not sit correctly on it (:func:`envs.scenario.model.check_against_terrain`).
    """

    def __init__(self, scenario: Scenario) -> None:
        if not isinstance(scenario, Scenario):
            raise TypeError(f"World needs a Scenario, got {type(scenario).__name__}")
        self.scenario = scenario
        self.terrain: Terrain = build_terrain(scenario)
        check_against_terrain(scenario, self.terrain)
        self.stations_m: np.ndarray = station_antennas_m(scenario, self.terrain)
        self.stations_m.flags.writeable = False

    def __repr__(self) -> str:
        return f"World({self.scenario.name!r}, n_uavs={self.scenario.n_uavs}, N={self.scenario.n_steps})"

    @cached_property
    def tin(self) -> "TIN":
        """The MILP's TIN per ``scenario.milp.tin`` (paper Fig. 3), refined near the UAV starts
        and along the base-target corridor (:meth:`~envs.scenario.model.TINSpec.build`)."""
        sc = self.scenario
        return sc.milp.tin.build(self.terrain, starts_xy_m=sc.starts_m[:, :2], stations_xy_m=self.stations_m[:, :2])

    @cached_property
    def arrays(self) -> ScenarioArrays:
        """The scenario's numbers as read-only NumPy arrays (what the per-step rules read)."""
        return ScenarioArrays.build(self.scenario, self.terrain, self.stations_m)

    @cached_property
    def placement(self) -> "RelayPlacement":
        """The relay placement search of this scenario with the default settings
        (:func:`envs.mission.placement.relay_placement`), run on first use."""
        from envs.mission.placement import relay_placement

        return relay_placement(self)

    @cached_property
    def link_model(self) -> LinkModel:
        """The ITM link model of every directed hop (eq. 47), over this world's terrain."""
        return build_link_model(self)


def build_link_model(world: World, *, free_space_floor: bool = False) -> LinkModel:
    """A link model of ``world``'s terrain, radio block, node radios and stations
    (``free_space_floor``: see :class:`~envs.radio.link.LinkModel`)."""
    sc = world.scenario
    return LinkModel(
        world.terrain,
        sc.radio,
        sc.radios,
        profile_step_m=sc.radio.profile_step_m,
        stations_m=world.stations_m,
        free_space_floor=free_space_floor,
    )


def as_world(scenario_or_world: Scenario | World) -> World:
    """``scenario_or_world`` itself if it is a :class:`World`, else a new world of the scenario."""
    if isinstance(scenario_or_world, World):
        return scenario_or_world
    return World(scenario_or_world)
