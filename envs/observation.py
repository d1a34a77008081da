"""The agents' observation: its layouts, their bounds and the compiled kernels that fill them.

Two layouts (``obs_version``), both float32 and clipped to finite bounds; ``n = n_p`` UAVs, ``K``
terrain look-ahead points, extents ``E = area.upper - area.lower`` per axis (m):

* **version 2** (default), ``48 + K`` values for any fleet: own position, velocity, vectors to the
  chain neighbours, the base and the target, the :data:`NEIGHBOURS` nearest other UAVs (relative
  position and velocity, masked), height above the terrain, the look-ahead terrain, the four hop
  margins, ``chain_up``, ``time_left``, ``chain_index`` and ``fleet_size``;
* **version 1**, ``20 + 3 (n - 1) + K`` values: one relative-position slot per other UAV in chain
  order instead of the neighbours and stations, no ``fleet_size``.

Every field, its value and its bound: ``docs/environment.md`` (*Observation*);
:func:`layout_fields` is the same table as data. :class:`ObservationLayout` names the slices,
:func:`state_bounds` bounds the environment's global state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

__all__ = [
    "DEFAULT_LOOKAHEAD_S",
    "GEOM_CLIP",
    "MAX_FLEET",
    "NEIGHBOURS",
    "OBS_VERSIONS",
    "ObservationLayout",
    "layout_fields",
    "observation_size",
    "observe",
    "state_bounds",
]

GEOM_CLIP = 2.0
"""Bound of the geometric observation features (positions, vectors, heights; fractions of ``E``)."""

DEFAULT_LOOKAHEAD_S = (3.0, 9.0, 27.0)
"""Times ahead of the terrain look-ahead points along the last velocity, s."""

OBS_VERSIONS = (1, 2)
"""Observation layouts: 2 (default) has a fixed size for any fleet; 1 grows with the fleet."""
NEIGHBOURS = 3
"""Version 2: number of nearest other UAVs each agent sees (padded with zeros and masked)."""
MAX_FLEET = 6
"""Version 2: ``fleet_size = n_p / MAX_FLEET`` (the fleets a shared policy is meant for: 1 to 6 UAVs;
:class:`envs.relay_env.RelayEnv` refuses a larger fleet in version 2, which would look like 6)."""


def observation_size(n_uavs: int, n_lookahead: int, obs_version: int = 2) -> int:
    """Length of one agent's observation vector: ``48 + K`` in version 2 (any fleet size, with
    :data:`NEIGHBOURS` = 3), ``20 + 3 (n - 1) + K`` in version 1."""
    if obs_version == 2:
        return 27 + 7 * NEIGHBOURS + n_lookahead
    if obs_version == 1:
        return 20 + 3 * (n_uavs - 1) + n_lookahead
    raise ValueError(f"obs_version must be 1 or 2, got {obs_version!r}")


def layout_fields(obs_version: int, n_uavs: int, n_lookahead: int) -> tuple[tuple[str, int, float, float], ...]:
    """``(name, size, low, high)`` of every observation field, in order."""
    g, kk = GEOM_CLIP, n_lookahead
    if obs_version == 1:
        return (
            ("position", 3, -g, g), ("velocity", 3, -1.0, 1.0), ("to_prev", 3, -g, g), ("to_next", 3, -g, g),
            ("to_others", 3 * (n_uavs - 1), -g, g), ("height_agl", 1, -g, g), ("lookahead", kk, -g, g),
            ("margins", 4, -1.0, 1.0), ("chain_up", 1, 0.0, 1.0), ("time_left", 1, 0.0, 1.0),
            ("chain_index", 1, 0.0, 1.0),
        )
    m = NEIGHBOURS
    return (
        ("position", 3, -g, g), ("velocity", 3, -1.0, 1.0), ("to_prev", 3, -g, g), ("to_next", 3, -g, g),
        ("to_base", 3, -g, g), ("to_target", 3, -g, g), ("near_pos", 3 * m, -g, g), ("near_vel", 3 * m, -g, g),
        ("near_mask", m, 0.0, 1.0), ("height_agl", 1, -g, g), ("lookahead", kk, -g, g), ("margins", 4, -1.0, 1.0),
        ("chain_up", 1, 0.0, 1.0), ("time_left", 1, 0.0, 1.0), ("chain_index", 1, 0.0, 1.0),
        ("fleet_size", 1, 0.0, 1.0),
    )


@dataclass(frozen=True, eq=False)
class ObservationLayout:
    """One agent's observation layout for a fleet and a look-ahead.

    Attributes:
        version: 1 or 2. n_uavs: ``n_p``. n_lookahead: ``K``.
        slices: field name -> slice of the vector, in order.
        low, high: ``(D,)`` float32 bounds.
    """

    version: int
    n_uavs: int
    n_lookahead: int
    slices: dict[str, slice]
    low: np.ndarray
    high: np.ndarray

    @classmethod
    def build(cls, obs_version: int, n_uavs: int, n_lookahead: int) -> "ObservationLayout":
        """The layout of :func:`layout_fields`.

        Raises:
            ValueError: ``obs_version`` not in :data:`OBS_VERSIONS`.
        """
        size = observation_size(n_uavs, n_lookahead, obs_version)
        slices: dict[str, slice] = {}
        low: list[np.ndarray] = []
        high: list[np.ndarray] = []
        pos = 0
        for name, n, lo, hi in layout_fields(obs_version, n_uavs, n_lookahead):
            slices[name] = slice(pos, pos + n)
            low.append(np.full(n, lo))
            high.append(np.full(n, hi))
            pos += n
        if pos != size:  # pragma: no cover - the table and observation_size are written together
            raise AssertionError(f"observation layout {obs_version}: fields sum to {pos}, not {size}")
        return cls(int(obs_version), int(n_uavs), int(n_lookahead), slices,
                   np.concatenate(low).astype(np.float32), np.concatenate(high).astype(np.float32))

    @property
    def size(self) -> int:
        """``D``, the vector's length."""
        return int(self.low.size)


def state_bounds(n_uavs: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 bounds of the environment's global state: ``n`` positions and
    velocities (3 each), the two stations (3 each), the ``2 (n + 1)`` hop margins, ``n`` heights
    above the terrain, ``chain_up`` and ``time_left``."""
    n = n_uavs
    nh = 2 * (n + 1)
    g = GEOM_CLIP
    low = np.concatenate([np.full(3 * n, -g), np.full(3 * n, -1.0), np.full(6, -g), np.full(nh, -1.0),
                          np.full(n, -g), [0.0, 0.0]]).astype(np.float32)
    high = np.concatenate([np.full(3 * n, g), np.full(3 * n, 1.0), np.full(6, g), np.full(nh, 1.0),
                           np.full(n, g), [1.0, 1.0]]).astype(np.float32)
    return low, high


def observe(layout: ObservationLayout, p: np.ndarray, v: np.ndarray, v_max: np.ndarray, stations: np.ndarray,
            lo: np.ndarray, ext: np.ndarray, heights: np.ndarray, margins: np.ndarray, chain_up: bool,
            time_left: float, chain_index: np.ndarray, out: np.ndarray) -> np.ndarray:
    """Every agent's observation, written into ``out`` ``(n, D)`` float32 and returned.

    Args:
        layout: the layout (its version and bounds).
        p: ``(n, 3)`` positions, m. v: ``(n, 3)`` last applied velocities, m/s. v_max: ``(n,)``, m/s.
        stations: ``(2, 3)`` base and target antennas, m. lo: ``(3,)`` area's lower corner, m.
        ext: ``(3,)`` area extents ``E``, m.
        heights: ``(n + n K,)`` terrain height under each UAV, then each UAV's ``K`` look-ahead
            points, m.
        margins: ``(2 n + 2,)`` hop margins, dB, already clipped and divided by 40.
        chain_up: the chain (judged in the link mode). time_left: ``(N - i) / N``.
        chain_index: ``(n,)`` ``k / (n - 1)``.
    """
    n_look = layout.n_lookahead
    if layout.version == 2:
        _observe_kernel_v2(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                           min(p.shape[0] / MAX_FLEET, 1.0), NEIGHBOURS, layout.low, layout.high, out)
    else:
        _observe_kernel(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                        layout.low, layout.high, out)
    return out


@numba.njit(cache=True)
def _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index):
    """The terrain and link fields of UAV ``k``'s observation ``row``, both versions, from index
    ``c``: height_agl, lookahead (``n_look``), margins (4), chain_up, time_left, chain_index.
    ``heights (n + n n_look,)`` m: the ground under each UAV, then each UAV's lookahead points;
    ``margins (2 n + 2,)`` normalised hop margins. Returns the index after chain_index."""
    n = p.shape[0]
    row[c] = (p[k, 2] - heights[k]) / ext[2]
    c += 1
    for q in range(n_look):
        row[c] = (heights[n + k * n_look + q] - p[k, 2]) / ext[2]
        c += 1
    for q in range(4):
        row[c] = margins[2 * k + q]
        c += 1
    row[c] = 1.0 if chain_up else 0.0
    row[c + 1] = time_left
    row[c + 2] = chain_index[k]
    return c + 3


@numba.njit(cache=True)
def _clip_row(row, low, high):
    """Clips ``row (D,)`` to ``[low, high]`` in place."""
    for j in range(row.shape[0]):
        if row[j] < low[j]:
            row[j] = low[j]
        elif row[j] > high[j]:
            row[j] = high[j]


@numba.njit(cache=True)
def _observe_kernel(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                    low, high, out):
    """Version 1: fills ``out (n, D)`` in the order of :func:`layout_fields`, clipped to [low, high]."""
    n = p.shape[0]
    for k in range(n):
        row = out[k]
        c = 0
        for a in range(3):
            row[c + a] = 2.0 * (p[k, a] - lo[a]) / ext[a] - 1.0
        c += 3
        for a in range(3):
            row[c + a] = v[k, a] / v_max[k]
        c += 3
        for a in range(3):
            prev = stations[0, a] if k == 0 else p[k - 1, a]
            row[c + a] = (prev - p[k, a]) / ext[a]
        c += 3
        for a in range(3):
            nxt = stations[1, a] if k == n - 1 else p[k + 1, a]
            row[c + a] = (nxt - p[k, a]) / ext[a]
        c += 3
        for j in range(n):
            if j != k:
                for a in range(3):
                    row[c + a] = (p[j, a] - p[k, a]) / ext[a]
                c += 3
        _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index)
        _clip_row(row, low, high)


@numba.njit(cache=True)
def _observe_kernel_v2(p, v, v_max, stations, lo, ext, heights, n_look, margins, chain_up, time_left, chain_index,
                       fleet_size, n_near, low, high, out):
    """Version 2: fills ``out (n, D)`` in the order of :func:`layout_fields`, clipped to [low, high].

    The ``n_near`` nearest other UAVs (Euclidean distance in metres; ties to the lower index) fill
    the neighbour slots nearest first; empty slots stay zero with mask 0."""
    n = p.shape[0]
    taken = np.zeros(n, dtype=np.bool_)
    for k in range(n):
        row = out[k]
        row[:] = 0.0
        for a in range(3):
            row[a] = 2.0 * (p[k, a] - lo[a]) / ext[a] - 1.0
            row[3 + a] = v[k, a] / v_max[k]
            prev = stations[0, a] if k == 0 else p[k - 1, a]
            nxt = stations[1, a] if k == n - 1 else p[k + 1, a]
            row[6 + a] = (prev - p[k, a]) / ext[a]
            row[9 + a] = (nxt - p[k, a]) / ext[a]
            row[12 + a] = (stations[0, a] - p[k, a]) / ext[a]
            row[15 + a] = (stations[1, a] - p[k, a]) / ext[a]
        c_pos = 18
        c_vel = c_pos + 3 * n_near
        c_mask = c_vel + 3 * n_near
        taken[:] = False
        taken[k] = True
        for slot in range(min(n_near, n - 1)):
            best = -1
            best_d = 0.0
            for j in range(n):
                if not taken[j]:
                    d = (p[j, 0] - p[k, 0]) ** 2 + (p[j, 1] - p[k, 1]) ** 2 + (p[j, 2] - p[k, 2]) ** 2
                    if best < 0 or d < best_d:
                        best, best_d = j, d
            taken[best] = True
            for a in range(3):
                row[c_pos + 3 * slot + a] = (p[best, a] - p[k, a]) / ext[a]
                row[c_vel + 3 * slot + a] = (v[best, a] - v[k, a]) / v_max[k]
            row[c_mask + slot] = 1.0
        c = c_mask + n_near
        c = _fill_tail(row, c, k, p, ext, heights, n_look, margins, chain_up, time_left, chain_index)
        row[c] = fleet_size
        _clip_row(row, low, high)
