"""Link floors: the altitude rule of the planner (ours, not in the paper).

The paper's MILP judges a hop by its length alone (``N_con(p_p - p_q) <= R_pqi``, (21)-(29)), and
Algorithm 3 answers every hop that ITM refutes by shrinking its radius. That is the right answer
for a hop that is simply too long, but not for one that the terrain blocks: over mountains the
MILP's optimum loiters low (the drag and gravity terms of (45) reward it), ITM finds the hops in
diffraction, and shrinking the radius 100 m a solve does not lift the UAVs out of the terrain's
shadow; a shorter hop behind the same ridge fails as well.

The rule tells the two causes apart by ITM's own verdict: a failing hop whose loss exceeds the
free-space loss over its 3-D length by more than ``excess_db`` is *obstructed*; otherwise it is
*too long*. Too-long hops get the radius rule as before. At an obstructed hop, each UAV endpoint
``q`` gets a floor at that step, ``F_qi``: the MILP may then claim the chain at step ``i`` only with
``z_qi >= F_qi`` (:meth:`baselines.milp.model.MILPModel.set_link_floors`). The floor is raised
from the planned altitude ``z`` towards the ceiling cap ``z_cap``, by a fraction of the gap:
``F <- max(F, z + max(min_raise_m, fraction (z_cap - z)))``, capped at ``z_cap``, and spread to
``neighbour_steps`` steps either side (the MILP otherwise moves its claims to the next step at the
same altitude). Like the radii, floors only ever tighten, and only where ITM refuted a claim. An
obstructed hop that fails again although its UAV endpoints had floors already (or whose floors are
at the cap) gets the radius rule as well: height alone did not clear it, so the hop may be too long
for the terrain in between (with floors alone, the claims can move up and fail again solve after
solve while the radii stay where they are).

Why altitude: line of sight over terrain is bought with height.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from envs.core.chain import directed_hops
from envs.core.spec import SpecModel

__all__ = ["LinkFloorSettings", "free_space_loss_db", "obstructed", "raise_floors"]


class LinkFloorSettings(SpecModel):
    """Settings of the link-floor rule (module docstring); ``enabled: false`` restores the paper's
    radius-only loop. No field has a default here: :class:`baselines.planner.PlannerSettings` fills
    them from the shipped ``link_floors:`` block (``baselines/data/planner.yaml``)."""

    enabled: bool
    excess_db: float = Field(ge=0.0, allow_inf_nan=False)
    """A failing hop is obstructed when ITM's loss exceeds free space by more than this (dB)."""
    fraction: float = Field(gt=0.0, le=1.0, allow_inf_nan=False)
    """Share of the gap from the planned altitude to the cap that one update raises a floor by."""
    min_raise_m: float = Field(ge=0.0, allow_inf_nan=False)
    """Least raise of one update, metres."""
    neighbour_steps: int = Field(ge=0, le=50)
    """Steps either side of a refuted claim that get the same floor."""
    ceiling_margin_m: float = Field(ge=0.0, allow_inf_nan=False)
    """The cap is the area's ceiling less this, metres."""


def free_space_loss_db(distance_m: np.ndarray, f_mhz: float) -> np.ndarray:
    """Free-space basic transmission loss ``32.45 + 20 log10 f_MHz + 20 log10 d_km`` (dB) over
    distances ``distance_m`` (metres, any shape; clipped below at 1 m)."""
    d_km = np.maximum(np.asarray(distance_m, dtype=np.float64), 1.0) / 1000.0
    return 32.45 + 20.0 * np.log10(float(f_mhz)) + 20.0 * np.log10(d_km)


def hop_distances_m(positions_m: np.ndarray, stations_m: np.ndarray) -> np.ndarray:
    """3-D length of every directed hop, ``(n_hops, T)`` metres, from UAV positions
    ``(T, n_p, 3)`` (the plan's steps 1..T) and the station antennas ``(2, 3)`` (base, target)."""
    P = np.asarray(positions_m, dtype=np.float64)
    T, n_p, _ = P.shape
    nodes = np.concatenate([np.repeat(stations_m[None, :1], T, 0), P, np.repeat(stations_m[None, 1:], T, 0)], axis=1)
    hops = directed_hops(n_p)
    a = np.array([h[0] for h in hops])
    c = np.array([h[1] for h in hops])
    return np.linalg.norm(nodes[:, a] - nodes[:, c], axis=2).T


def obstructed(loss_db: np.ndarray, distance_m: np.ndarray, f_mhz: float, excess_db: float) -> np.ndarray:
    """Where ITM's loss ``loss_db`` exceeds free space over ``distance_m`` by more than
    ``excess_db`` (dB): the terrain, not the length, keeps the hop down. Same shapes in and out."""
    return np.asarray(loss_db, dtype=np.float64) - free_space_loss_db(distance_m, f_mhz) > float(excess_db)


def raise_floors(
    floors_m: np.ndarray,
    pairs: np.ndarray,
    z_planned_m: np.ndarray,
    z_cap_m: float,
    settings: LinkFloorSettings,
) -> tuple[np.ndarray, np.ndarray]:
    """The floors after an update, and which obstructed pairs could not be served by a floor.

    Args:
        floors_m: ``(n_p, T)`` current floors, metres above the datum (0: none).
        pairs: ``(n_hops, T)`` bool, the obstructed failing (hop, step) pairs.
        z_planned_m: ``(T, n_p)`` the plan's UAV altitudes at steps 1..T, metres.
        z_cap_m: the highest floor, metres (the ceiling less ``settings.ceiling_margin_m``).

    Returns:
        ``(new floors (n_p, T), again (n_hops, T))``: ``again`` marks pairs at which every UAV
        endpoint had a floor already before this update, or has its floor at the cap (they get
        the radius rule too).
    """
    out = np.array(floors_m, dtype=np.float64, copy=True)
    n_p, T = out.shape
    again = np.zeros(pairs.shape, dtype=bool)
    want = np.zeros((n_p, T))
    for h, (a, c) in enumerate(directed_hops(n_p)):
        uavs = [node - 1 for node in (a, c) if 0 < node <= n_p]
        for i in np.nonzero(pairs[h])[0]:
            again[h, i] = all(out[q, i] > 0.0 or out[q, i] >= z_cap_m - 1e-6 for q in uavs)
            for q in uavs:
                if out[q, i] >= z_cap_m - 1e-6:
                    continue
                z = float(z_planned_m[i, q])
                f = min(z_cap_m, max(out[q, i], z + max(settings.min_raise_m, settings.fraction * (z_cap_m - z))))
                want[q, i] = max(want[q, i], f)
    k = settings.neighbour_steps
    spread = want.copy()
    for s in range(1, k + 1):
        spread[:, s:] = np.maximum(spread[:, s:], want[:, :-s])
        spread[:, :-s] = np.maximum(spread[:, :-s], want[:, s:])
    return np.maximum(out, spread), again
