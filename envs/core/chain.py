"""The ordered relay chain: node numbering and directed hops.

Node 0 is the base station, nodes ``1..n_p`` the UAVs in chain order, node ``n_p + 1`` the target
(paper section III-C). The chain is up at a step when every hop works in both directions
(eqs. (26)-(29)). Every module that stores per-hop data (the MILP's ``b_con`` and ``R_con``, the
link model's losses, the environment's observations) uses the order of :func:`directed_hops`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["directed_hops", "n_directed_hops", "chain_up"]


def directed_hops(n_uav: int) -> list[tuple[int, int]]:
    """Directed hops ``(p, q)`` (transmitter, receiver) of the ordered chain.

    Order: ``(0, 1), (1, 0), (1, 2), (2, 1), ..., (n_p, n_p + 1), (n_p + 1, n_p)``: hop ``2h`` is the
    forward direction of undirected hop ``h`` (towards the target), ``2h + 1`` its reverse.
    """
    if n_uav < 0:
        raise ValueError(f"number of UAVs must be >= 0, got {n_uav}")
    hops: list[tuple[int, int]] = []
    for h in range(n_uav + 1):
        hops.append((h, h + 1))
        hops.append((h + 1, h))
    return hops


def n_directed_hops(n_uav: int) -> int:
    """``2 (n_p + 1)``."""
    return 2 * (n_uav + 1)


def chain_up(hop_up: np.ndarray) -> np.ndarray:
    """Whether the two-way chain is up: all directed hops up. ``(..., n_hops) -> (...)`` bool."""
    return np.all(np.asarray(hop_up, dtype=bool), axis=-1)
