"""Anchored claims: the planner's use of the straight-line relay heuristic's ITM-verified chain (ours,
not in the paper).

Why. The paper's MILP judges a hop by its length alone (``N_con(chi) <= R_pqi``), and Algorithm 3
answers a claim that ITM refutes by shrinking radii (and, ours, by link floors:
:mod:`baselines.link_floors`). Over mountains that loop can end without any ITM-verified chain
while the straight-line relay heuristic (:class:`baselines.heuristics.StraightLineRelayPolicy`:
relays evenly on the stations' line, high, loitering) holds one under ITM: the distance model
cannot see *where* over the terrain a chain closes. The heuristic's flight shows one place where
it does, verified by ITM, and the MILP given those relay positions can keep the chain there at a
lower J than the heuristic's (which transits at full speed).

What. The heuristic flies the mission once in the environment with ITM links
(:func:`fly_straight_line`). The *anchor boxes* (:func:`anchor_boxes`) are, per UAV, the bounding
box, grown by ``pad_m``, of the positions it held at the last ``m`` steps where ITM had the whole
chain up, ``m`` as large as every UAV's box stays within ``max_extent_m`` horizontally and
``max_z_extent_m`` vertically: one compact configuration of the fleet at which ITM verified the
chain (the heuristic loitering on its relay points, or the last steps of a transit). The MILP may
then claim the chain at step ``i`` either as the paper does
(every hop inside its radius) or with every UAV inside its box (``b_anchor_i = 1``,
:func:`baselines.milp.model_connectivity.build_anchor`); the travel cuts account for both
(:mod:`baselines.milp.travel`). The heuristic's flight itself is offered as a warm start of the
first solve (``warm_start``): a feasible plan of the MILP that holds those claims, which the
solver then improves (slower transit, lower drag).

When. Not in every run: in an *anchored phase* after the paper's loop (with the planner's
additions), only when that loop's plan holds no ITM-verified claim while the heuristic's flight
has the chain up under ITM, within the remaining iteration cap and time budget; the better plan of
the two phases under ITM is returned (:func:`baselines.planner.plan`). Only then, because
a first solve started from the heuristic's flight can lock the plan onto the heuristic's relay
points where the radius loop alone finds a better chain.

ITM still decides. Every claimed step is checked as before; an anchored claim that ITM refutes at
step ``i`` (a box corner the heuristic never flew, a different approach) forbids anchored claims
at that step from the next solve on (:func:`refuted_anchor_steps`; ``anchor_steps`` of the
instance), and the radius rule and link floors apply to the failing hops as usual. Anchors only
ever get fewer, like the radii, so the loop ends as before. A scenario where the heuristic never
holds the chain near its relay points has no anchors, and the planner is the one without them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from pydantic import Field

from envs.core.spec import SpecModel

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.world import World

__all__ = ["AnchorSettings", "HeuristicFlight", "anchor_boxes", "fly_straight_line", "fly_placement",
           "fly_relay_heuristics", "refuted_anchor_steps"]


class AnchorSettings(SpecModel):
    """Settings of anchored claims (module docstring); ``enabled: false`` gives the planner without
    them. No field has a default here: :class:`baselines.planner.PlannerSettings` fills them from the
    shipped ``anchors:`` block (``baselines/data/planner.yaml``)."""

    enabled: bool
    pad_m: float = Field(ge=0.0, le=1000.0, allow_inf_nan=False)
    """Margin added on every side of the box of the heuristic's verified positions, metres."""
    max_extent_m: float = Field(gt=0.0, allow_inf_nan=False)
    """Largest horizontal extent (x and y) of a UAV's box before the pad, metres."""
    max_z_extent_m: float = Field(ge=0.0, allow_inf_nan=False)
    """Largest vertical extent of a UAV's box before the pad, metres."""
    warm_start: bool
    """Offer the heuristic's flight as a warm start of the first solve of a whole mission."""


@dataclass(frozen=True)
class HeuristicFlight:
    """A relay heuristic's mission, flown in the environment with ITM links.

    Attributes:
        positions_m: ``(N+1, n_p, 3)`` metres; velocities_mps: ``(N, n_p, 3)`` m/s as flown.
        chain_up_itm: ``(N,)`` bool, the whole chain up under ITM at step i (row ``i - 1``).
        j_itm: J (45) of the flight under ITM; violations: UAV-steps breaking a rule of the evaluator.
        label: which heuristic flew it (``"straight-line heuristic"``, ``"placement flight"``).
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    chain_up_itm: np.ndarray
    j_itm: float
    violations: int
    label: str = "straight-line heuristic"

    @property
    def steps_chain_up_itm(self) -> int:
        return int(np.count_nonzero(self.chain_up_itm))

    def rank(self) -> tuple[bool, float, int]:
        """Sort key, smaller is better: a rule broken, then J under ITM, then fewer chain-up steps."""
        return (self.violations > 0, self.j_itm, -self.steps_chain_up_itm)


def _fly(world: "World", policy: Any, label: str) -> HeuristicFlight:
    from baselines.heuristics import run_episode
    from envs.relay_env import RelayEnv

    res = run_episode(RelayEnv(scenario=world, link_mode="itm"), policy, seed=0)
    sc = res.score
    return HeuristicFlight(
        positions_m=np.array(res.trajectory.positions_m),
        velocities_mps=np.array(res.trajectory.velocities_mps),
        chain_up_itm=np.asarray(sc.chain_up_itm, dtype=bool).copy(),
        j_itm=float(sc.J_itm),
        violations=int(sum(sc.violation_counts.values())),
        label=label,
    )


def fly_straight_line(world: "World") -> HeuristicFlight:
    """Fly :class:`~baselines.heuristics.StraightLineRelayPolicy` over the whole mission of
    ``world`` (ITM links, seed 0) and keep what the planner uses of it."""
    from baselines.heuristics import StraightLineRelayPolicy

    return _fly(world, StraightLineRelayPolicy(), "straight-line heuristic")


def fly_placement(world: "World") -> HeuristicFlight:
    """Fly :class:`~baselines.heuristics.PlacementFlightPolicy` (to the relay placement of
    :func:`envs.mission.placement.relay_placement`, then loiter) over the whole mission of
    ``world`` (ITM links, seed 0)."""
    from baselines.heuristics import PlacementFlightPolicy

    return _fly(world, PlacementFlightPolicy(), "placement flight")


def fly_relay_heuristics(world: "World") -> HeuristicFlight:
    """The better flight under ITM (:meth:`HeuristicFlight.rank`) of the placement flight and the
    straight-line heuristic: the anchors and the first warm start of the anchored phase."""
    return min((fly_placement(world), fly_straight_line(world)), key=HeuristicFlight.rank)


def anchor_boxes(flight: HeuristicFlight, settings: AnchorSettings) -> np.ndarray | None:
    """The anchor boxes ``(n_p, 2, 3)`` (per UAV the low and the high corner, metres; module
    docstring), or None when ITM never had the heuristic's chain up (or the flight broke a rule:
    its positions are then no evidence of a safe chain)."""
    if flight.violations > 0 or not flight.chain_up_itm.any():
        return None
    pos = flight.positions_m[1:]  # step i at row i - 1
    steps = np.nonzero(flight.chain_up_itm)[0][::-1]  # the verified steps, the last first
    lim = np.array([settings.max_extent_m, settings.max_extent_m, settings.max_z_extent_m])
    m = 1
    while m < steps.size:
        sel = pos[steps[: m + 1]]  # (m + 1, n_p, 3)
        if np.any(sel.max(axis=0) - sel.min(axis=0) > lim[None, :]):
            break
        m += 1
    sel = pos[steps[:m]]
    return np.stack([sel.min(axis=0) - settings.pad_m, sel.max(axis=0) + settings.pad_m], axis=1)


def refuted_anchor_steps(b_anchor: np.ndarray | None, b_chain: np.ndarray, failing: np.ndarray) -> np.ndarray:
    """Steps ``(N,)`` bool at which an anchored claim (``b_anchor_i = b_chain_i = 1``) has a hop
    that ITM refutes (``failing`` ``(n_hops, N)``): anchored claims there are forbidden from the
    next solve on."""
    n = np.asarray(b_chain).shape[0]
    if b_anchor is None:
        return np.zeros(n, dtype=bool)
    return (np.asarray(b_anchor) > 0) & (np.asarray(b_chain) > 0) & np.asarray(failing, dtype=bool).any(axis=0)
