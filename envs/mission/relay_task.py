"""The relay task: which scenarios pose it, and a chain weight that makes relaying pay (ours).

A scenario poses the *relay task* (:func:`relay_task_verdict`) when

- the chain is down at the starts (hovering does not relay),
- the direct base-target link is down (no relay is needed for the stations to talk), and
- :func:`~envs.mission.placement.relay_placement` finds a placement the fleet can hold by step
  ``N / 2`` (so a relay flight can keep the chain up on at least half the mission).

**Chain weight** (:func:`relay_chain_weight`). At the paper's weights one chain step
(``gamma_chain = 60``) is worth less than the drag of flying to where the chain closes, so the
J-optimal plan of most sampled scenarios has no chain. The rule: ``Delta`` is the largest
difference in cost (45) that the whole fleet can make in one step, over every pair of velocity
histories the speed set allows,

    ``Delta = sum_p [ 2 t_p Vc_p (V_max_p - V_min_p)        (drag (3): V_approx in [V_min, V_max])
                     + 2 s_p sum_j r_pj                      (acceleration (9): |dv_j| <= 2 s_p)
                     + g_p s_p dt ]``                        (gravity (12): |dz| <= s_p dt)

with ``s_p`` the largest Euclidean speed of the speed set
(:func:`~envs.mission.placement.max_speed_mps`). A flight that holds the chain from step ``N / 2``
to ``N`` gains at least ``gamma (N / 2)`` over one that never holds it and can lose at most
``N Delta`` in the other terms, so ``gamma_chain = 2 Delta`` makes every such flight cheaper than
hovering without the chain. The rule never lowers the template's weight.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from envs.mission.placement import PlacementSettings, RelayPlacement, max_speed_mps, relay_placement, start_links

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.rules import ScenarioArrays
    from envs.mission.world import World

__all__ = ["RelayTaskVerdict", "relay_task_verdict", "relay_chain_weight", "step_cost_spread"]


def step_cost_spread(arrays: "ScenarioArrays") -> float:
    """``Delta`` of the module docstring: the largest one-step difference in drag, acceleration and
    gravity cost the whole fleet can make (the objective's units)."""
    w = arrays
    s = max_speed_mps(w.v_max, w.vel_dirs)
    drag = 2.0 * w.t_p * w.v_cruise * (w.v_max - w.v_min)
    acc = 2.0 * s * w.r_acc.sum(axis=1)
    grav = w.g_p * s * w.dt_s
    return float(np.sum(drag + acc + grav))


def relay_chain_weight(arrays: "ScenarioArrays", template_gamma: float) -> float:
    """``max(template_gamma, 2 Delta)`` (module docstring), rounded up to a whole number."""
    return float(max(float(template_gamma), float(np.ceil(2.0 * step_cost_spread(arrays)))))


@dataclass(frozen=True)
class RelayTaskVerdict:
    """Whether a scenario poses the relay task, why not, and the placement it rests on."""

    ok: bool
    reason: str
    placement: RelayPlacement | None
    """None when a cheap test (chain up at the starts, direct link up) decided without a search."""


def relay_task_verdict(world: "World", settings: PlacementSettings | None = None,
                       placement: RelayPlacement | None = None) -> RelayTaskVerdict:
    """The relay-task test of the module docstring on ``world`` (``placement``: one already
    computed for it, else searched with ``settings``)."""
    if placement is None:
        chain_up0, direct_up = start_links(world)
        if chain_up0:
            return RelayTaskVerdict(False, "chain_up_at_start", None)
        if direct_up:
            return RelayTaskVerdict(False, "direct_link_up", None)
    pl = placement if placement is not None else relay_placement(world, settings)
    half = world.scenario.n_steps // 2
    if pl.chain_up_at_start:
        return RelayTaskVerdict(False, "chain_up_at_start", pl)
    if pl.direct_link_up:
        return RelayTaskVerdict(False, "direct_link_up", pl)
    if not pl.found:
        return RelayTaskVerdict(False, "no_placement", pl)
    if pl.hold_step is None or pl.hold_step > half:
        return RelayTaskVerdict(False, "placement_late", pl)
    return RelayTaskVerdict(True, "relay_task", pl)
