"""The reach check before the first solve: whether any chain can close at all (a free-space bound
on the span of the chain, ITM at candidate relay placements, the straight-line relay heuristic),
and the free-space reach of a link that also sets the initial radii (``free_space_radii``)."""

from __future__ import annotations

import numpy as np

from envs.core.chain import directed_hops
from envs.mission.placement import free_space_reach_m

from .state import Problem

__all__ = ["FREE_SPACE_ALLOWANCE_DB", "free_space_reach_m", "link_reach_m", "no_chain_reason",
           "straight_line_chain_steps"]


def no_chain_reason(problem: Problem) -> str:
    """Why the run plans without a chain from the start, or "" (the usual loop).

    Off for a receding-horizon window and when ``settings.no_chain_check`` is false. A chain is
    ruled out when it cannot close even in free space (:func:`_free_space_reach_km`: a proof), or
    when ITM closes it nowhere among :func:`_candidate_chains` (relays about the stations' line and
    at random over the area) and the straight-line relay heuristic never has it up (a search: a
    chain that only rare placements close could be missed; the message says which test decided).
    """
    if problem.i0 != 0 or not problem.settings.no_chain_check:
        return ""
    sc = problem.world.scenario
    st = problem.world.stations_m
    span_km = float(np.hypot(*(st[1, :2] - st[0, :2]))) / 1000.0
    reach_km = _free_space_reach_km(problem)
    if reach_km < span_km:
        return (
            f"no chain can close: at {sc.radio.itm.f_mhz:g} MHz its {sc.n_uavs + 1} links reach at most "
            f"{reach_km:.2f} km in all even in free space (+{FREE_SPACE_ALLOWANCE_DB:g} dB), the stations are "
            f"{span_km:.2f} km apart"
        )
    cands = _candidate_chains(problem)
    if _any_chain_closes(problem, cands):
        return ""
    line = straight_line_chain_steps(problem)
    if not line.startswith("0 "):
        return ""
    pl = problem.world.placement
    if pl.found:
        return ""
    return (
        f"no chain found under ITM: none of {cands.shape[0]} relay placements (about the stations' line and "
        f"at random over the area) closes it, the relay heuristic has it up at {line}, and the placement "
        f"search found no placement ({pl.links_evaluated} ITM links over {pl.lattice_points} lattice points)"
    )


FREE_SPACE_ALLOWANCE_DB = 10.0
"""How far below free space (dB) :func:`_free_space_reach_km` lets ITM's loss fall on any link."""


def link_reach_m(l_max_db: np.ndarray, f_mhz: float, n_p: int, allowance_db: float = 0.0) -> np.ndarray:
    """Per directed hop ``(n_hops,)``, the free-space reach (m) of its link: the smaller of its
    own and its reverse's (a chain needs both directions of every link)."""
    reach = free_space_reach_m(l_max_db, f_mhz, allowance_db)
    hops = directed_hops(n_p)
    index = {h: j for j, h in enumerate(hops)}
    return np.array([min(reach[j], reach[index[(q, p)]]) for j, (p, q) in enumerate(hops)])


def _free_space_reach_km(problem: Problem) -> float:
    """An upper bound on the horizontal span of a chain that closes, km.

    Every link of the chain (base - UAV 1 - ... - target) must close its budget both ways, so its
    length is at most its free-space reach with :data:`FREE_SPACE_ALLOWANCE_DB` (which covers
    ITM's line-of-sight losses below free space); the sum over the links bounds the span.
    """
    sc = problem.world.scenario
    reach = link_reach_m(problem.link.l_max_db, float(sc.radio.itm.f_mhz), sc.n_uavs, FREE_SPACE_ALLOWANCE_DB)
    return float(reach.sum()) / 2000.0  # each link appears as two directed hops


def _candidate_chains(problem: Problem, n_random: int = 4000) -> np.ndarray:
    """Chain placements to try under ITM, ``(m, n_p + 2, 3)`` node positions (m), base first.

    Structured ones: relays at fractions ``t_j^g`` of the way from base to target (``t_j = j /
    (n_p + 1)``, ``g`` in 0.8, 1, 1.25), bowed sideways by ``b sin(pi t_j)`` (``b`` in 0, +-0.2,
    +-0.4 of the stations' distance), at the ceiling less 1 m; then ``n_random`` placements drawn
    (seeded, so the check is deterministic) uniformly over the area, each relay between
    ``ground + d_TIN`` and the ceiling less 1 m. Clipped into the area.
    """
    sc = problem.world.scenario
    st = problem.world.stations_m
    a = sc.area
    n_p = sc.n_uavs
    z_top = a.z_max - 1.0
    d = st[1, :2] - st[0, :2]
    side = np.array([-d[1], d[0]])
    t = np.arange(1, n_p + 1) / (n_p + 1)
    xy = []
    for g in (0.8, 1.0, 1.25):
        for b in (0.0, 0.2, -0.2, 0.4, -0.4):
            tj = t**g
            xy.append(st[0, :2][None, :] + tj[:, None] * d[None, :] + (b * np.sin(np.pi * tj))[:, None] * side[None, :])
    rng = np.random.default_rng(0)
    xy = np.concatenate([np.stack(xy), rng.uniform([a.x_min, a.y_min], [a.x_max, a.y_max], size=(n_random, n_p, 2))])
    xy[..., 0] = np.clip(xy[..., 0], a.x_min, a.x_max)
    xy[..., 1] = np.clip(xy[..., 1], a.y_min, a.y_max)
    ground = problem.world.terrain.height(xy[..., 0].ravel(), xy[..., 1].ravel()).reshape(xy.shape[:2])
    z = np.full(xy.shape[:2], z_top)
    lo = np.minimum(ground[-n_random:] + float(sc.safety.d_tin_m), z_top)
    z[-n_random:] = rng.uniform(lo, z_top)
    m = xy.shape[0]
    relays = np.concatenate([xy, z[..., None]], axis=2)
    return np.concatenate([np.repeat(st[None, :1], m, 0), relays, np.repeat(st[None, 1:], m, 0)], axis=1)


def _any_chain_closes(problem: Problem, nodes_m: np.ndarray, batch: int = 1000) -> bool:
    """Whether ITM closes every directed hop of some placement ``nodes_m (m, n_p + 2, 3)``,
    evaluated ``batch`` placements at a time (stops at the first that closes)."""
    for i in range(0, nodes_m.shape[0], batch):
        if np.any(problem.link.evaluate(nodes_m[i : i + batch]).chain_up):
            return True
    return False


def straight_line_chain_steps(problem: Problem) -> str:
    """Steps with the chain up under ITM when the relay heuristic (the better of the placement
    flight and the straight line) flies the mission (``"k of N"``; not run for a receding-horizon
    window)."""
    if problem.i0 != 0:
        return "(not run for a window)"
    f = problem.flight
    return f"{f.steps_chain_up_itm} of {f.chain_up_itm.shape[0]} steps"
