"""The per-step rules of the benchmark, shared by the environment and the evaluator.

:class:`envs.relay_env.RelayEnv` applies these rules to every step it simulates and
:func:`envs.mission.evaluate.score` applies them to every step of a trajectory. Both call
:func:`chain_rules` (the environment for one step, the evaluator for all steps at once), so the two
cannot disagree about whether a hop is up, a UAV violates a rule or what the clearance is. What a
step is charged for them is :mod:`envs.mission.charges`.

Rules, all judged at one arrival position ``p_i`` per UAV (the environment at the step's new
position, the evaluator at ``p_1..p_T``, as the MILP constrains ``i = 1..N``):

* **Proxy chain** (21)-(29): directed hop ``(p, q)`` (order of :func:`envs.core.chain.directed_hops`) is
  up iff ``polyhedral_norm(p_p - p_q; D_con) <= R_pqi`` (metres; radii from
  :func:`resolve_r_con`); the chain is up iff every hop is. The margin is reported on the dB scale,
  ``20 log10(R / N)`` (:func:`proxy_margin_db`). The ITM chain (47) is
  :class:`envs.radio.link.LinkModel`'s (:attr:`envs.mission.world.World.link_model`).
* **Area** (13)-(15): outside the box ``[lower, upper]`` (the boundary is inside).
* **No-fly** (16)-(19): strictly inside a box (a point on a face is outside, as in the MILP).
* **Collision** (31)-(34): ``|dx| < d_x and |dy| < d_y and |dz| < d_z`` with any other UAV; counted
  per UAV (a colliding pair is two UAV violations).
* **Ground** (41): ``z - h(x, y) < d_TIN`` over the *real* terrain (:meth:`envs.terrain.grid.Terrain.height`,
  bilinear on the DEM grid, not the MILP's TIN). ``clearance_m = z - h(x, y)`` is reported.
* **Crash**: ``z < h(x, y)``, below the terrain itself (a crash is also a ground violation).
* **Speed set** (4)-(7), (20): :func:`speed_feasible` (reported by the evaluator, not penalised:
  the environment projects every command into the set).

Each safety rule (area, no-fly, ground, collision) is written once, as a *depth* in metres: how
far a point is on the wrong side of the rule, 0 where it holds, with a ``margin_m`` that moves the
boundary towards the safe side (area shrunk, boxes grown, clearance raised). The benchmark's rule
is margin 0 and ``depth > 0``; the safety shield (:mod:`envs.safety`) and the heuristics
(:mod:`baselines.heuristics`) keep their distances with positive margins. Two forms, the same
arithmetic:

* compiled, one point at a time, for numba callers: :func:`area_depth_xyz`,
  :func:`no_fly_depth_xyz`, :func:`ground_depth_m`, :func:`pair_collision_depth_xyz`,
  :func:`collision_depth_xyz`, and :func:`static_depth_xyz` (ground + area + no-fly);
* NumPy over any leading shape (time steps, candidates, look-ahead): :func:`area_depth`,
  :func:`no_fly_depth`, :func:`ground_depth`, :func:`pair_collision_depth`,
  :func:`collision_depth`, :func:`rule_depths`, and the ``depth > 0`` forms
  :func:`area_violation`, :func:`no_fly_violation`, :func:`ground_violation`,
  :func:`collision_violation`, :func:`violation_flags`.

The scenario's numbers are extracted once per :class:`envs.mission.world.World` into a
:class:`ScenarioArrays`, so that no hot loop touches the pydantic model. :func:`chain_rules` (all
rules and the proxy chain for ``T`` steps, compiled on the depth kernels) is what the environment
and the evaluator call; :func:`proxy_hop_norms` and :func:`proxy_margin_db` are NumPy reference
forms of its link part.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numba
import numpy as np

from envs.core.chain import directed_hops, n_directed_hops
from envs.core.polyhedral import direction_set, polyhedral_norm, polyhedral_norm_xyz
from envs.mission.cost import GravitySign

if TYPE_CHECKING:  # pragma: no cover
    from envs.scenario.model import Scenario
    from envs.terrain.grid import Terrain

__all__ = [
    "VIOLATIONS",
    "PENALISED_VIOLATIONS",
    "MARGIN_CLIP_DB",
    "ScenarioArrays",
    "resolve_r_con",
    "proxy_hop_norms",
    "proxy_margin_db",
    "area_depth_xyz",
    "no_fly_depth_xyz",
    "ground_depth_m",
    "pair_collision_depth_xyz",
    "collision_depth_xyz",
    "static_depth_xyz",
    "area_depth",
    "no_fly_depth",
    "ground_depth",
    "pair_collision_depth",
    "collision_depth",
    "area_violation",
    "no_fly_violation",
    "ground_violation",
    "collision_violation",
    "rule_depths",
    "chain_rules",
    "violation_flags",
    "speed_feasible",
]


VIOLATIONS: tuple[str, ...] = ("area", "no_fly", "collision", "ground", "crash")
"""Every violation kind, in the order used in reports."""

PENALISED_VIOLATIONS: tuple[str, ...] = ("area", "no_fly", "collision", "ground")
"""The kinds that carry a ``scenario.penalties`` weight."""

MARGIN_CLIP_DB = 40.0
"""Margins are clipped to +-40 dB where they are normalised (observations)."""


# --------------------------------------------------------------------------------------------
# Scenario numbers, extracted once (no pydantic access in any hot loop)
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class ScenarioArrays:
    """Everything numeric the rules need, as NumPy arrays (built once per scenario; read-only).

    Attributes:
        scenario, terrain: the scenario and its real-terrain grid (:attr:`envs.mission.world.World.terrain`).
        n_uavs: ``n_p``. n_hops: directed hops ``2 (n_p + 1)``. n_steps: the mission's ``N``.
        dt_s: time step, s.
        v_min, v_max, v_cruise: ``(n_p,)`` speeds, m/s. t_p, g_p: ``(n_p,)`` drag (3) and gravity
            (12) weights. r_acc: ``(n_p, 3)`` acceleration weights (9), per axis.
        alpha_vel: the speed set's ``alpha`` (20). gamma_chain: cost of a step with the chain down
            (30). gravity_sign: ``"climb"`` or ``"paper"`` (see :mod:`envs.mission.cost`).
        vel_dirs, con_dirs: ``(m, 3)`` unit directions of ``D_vel`` and ``D_con`` (eq. 6).
        area_lo, area_hi: ``(3,)`` area box corners, m. no_fly: ``(n_o, 6)`` boxes as
            (x_min, x_max, y_min, y_max, z_min, z_max), m. collision_box: ``(3,)`` ``(d_x, d_y,
            d_z)``, m. d_tin: ground clearance ``d_TIN`` (41), m.
        weights: ``(4,)`` penalty weights in :data:`PENALISED_VIOLATIONS` order, per UAV and step.
        terminate_on: kinds that end an episode. early_end_chain: charge ``gamma_chain`` for the
            steps an early end leaves out.
        stations: ``(2, 3)`` base and target antennas, m. starts: ``(n_p, 3)`` start positions, m.
        hop_p, hop_q: ``(n_hops,)`` node indices (0 = base, ``1..n_p`` the UAVs, ``n_p + 1`` =
            target) of each directed hop, :func:`envs.core.chain.directed_hops` order.
        r_con_default: ``milp.r_con_init_m``, the proxy radius when none is given, m.
    """

    scenario: "Scenario"
    terrain: "Terrain"
    n_uavs: int
    n_hops: int
    n_steps: int
    dt_s: float
    v_min: np.ndarray
    v_max: np.ndarray
    v_cruise: np.ndarray
    t_p: np.ndarray
    r_acc: np.ndarray
    g_p: np.ndarray
    alpha_vel: float
    gamma_chain: float
    gravity_sign: GravitySign
    vel_dirs: np.ndarray
    con_dirs: np.ndarray
    area_lo: np.ndarray
    area_hi: np.ndarray
    no_fly: np.ndarray
    collision_box: np.ndarray
    d_tin: float
    weights: np.ndarray
    terminate_on: tuple[str, ...]
    early_end_chain: bool
    stations: np.ndarray
    starts: np.ndarray
    hop_p: np.ndarray
    hop_q: np.ndarray
    r_con_default: float

    @classmethod
    def build(cls, sc: "Scenario", terrain: "Terrain", stations_m: np.ndarray) -> "ScenarioArrays":
        """Extract the arrays of ``sc`` on its ``terrain`` with station antennas ``stations_m``
        ``(2, 3)`` (:attr:`envs.mission.world.World.arrays` builds them once per world)."""
        n = sc.n_uavs
        hops = directed_hops(n)
        pen = sc.penalties
        arrays = dict(
            v_min=sc.uav_array("v_min_mps"),
            v_max=sc.uav_array("v_max_mps"),
            v_cruise=sc.uav_array("v_cruise_mps"),
            t_p=sc.uav_array("t_p"),
            r_acc=np.array([u.r_acc for u in sc.uavs], dtype=np.float64).reshape(n, 3),
            g_p=sc.uav_array("g_p"),
            vel_dirs=direction_set(sc.milp.d_vel),
            con_dirs=direction_set(sc.milp.d_con),
            area_lo=sc.area.lower,
            area_hi=sc.area.upper,
            no_fly=sc.no_fly_array,
            collision_box=np.asarray(sc.safety.collision_box_m, dtype=np.float64),
            weights=np.array([getattr(pen, k) for k in PENALISED_VIOLATIONS], dtype=np.float64),
            stations=np.array(stations_m, dtype=np.float64),
            starts=sc.starts_m,
            hop_p=np.array([p for p, _ in hops], dtype=np.int64),
            hop_q=np.array([q for _, q in hops], dtype=np.int64),
        )
        for a in arrays.values():
            a.flags.writeable = False
        return cls(
            scenario=sc,
            terrain=terrain,
            n_uavs=n,
            n_hops=n_directed_hops(n),
            n_steps=sc.n_steps,
            dt_s=float(sc.time.dt_s),
            alpha_vel=float(sc.milp.alpha_vel),
            gamma_chain=float(sc.milp.gamma_chain),
            gravity_sign=sc.milp.gravity_sign,
            d_tin=float(sc.safety.d_tin_m),
            terminate_on=tuple(pen.terminate_on),
            early_end_chain=bool(pen.early_end_chain),
            r_con_default=float(sc.milp.r_con_init_m),
            **arrays,
        )

    def nodes(self, uav_positions_m: np.ndarray) -> np.ndarray:
        """``(..., n_p + 2, 3)``: base antenna, the UAVs in chain order, target antenna."""
        p = np.asarray(uav_positions_m, dtype=np.float64)
        lead = p.shape[:-2]
        base = np.broadcast_to(self.stations[0], (*lead, 1, 3))
        target = np.broadcast_to(self.stations[1], (*lead, 1, 3))
        return np.concatenate((base, p, target), axis=-2)


# --------------------------------------------------------------------------------------------
# The safety rules as depths (compiled, one point at a time)
# --------------------------------------------------------------------------------------------
# Every rule is written once, here, as a *depth*: how far a point is on the wrong side of the rule,
# in metres, 0 where it holds. A ``margin_m`` moves the rule's boundary by that distance towards
# the safe side (the area shrunk, the no-fly and collision boxes grown, the ground clearance raised),
# so ``margin_m = 0`` is the benchmark's rule and ``depth > 0`` its violation. The boundaries are
# those of the MILP: a point on the area's boundary is inside it, a point on a box's face outside it.


@numba.njit(cache=True)
def _area_axis_depth(v: float, lo: float, hi: float, margin_m: float) -> float:
    """Distance of the coordinate ``v`` outside ``[lo + margin_m, hi - margin_m]``, m."""
    return max((lo + margin_m) - v, 0.0) + max(v - (hi - margin_m), 0.0)


@numba.njit(cache=True)
def area_depth_xyz(x: float, y: float, z: float, lo: np.ndarray, hi: np.ndarray, margin_m: float) -> float:
    """Area (13)-(15): the distance of ``(x, y, z)`` outside the box ``[lo, hi]`` (``(3,)`` each)
    shrunk by ``margin_m`` on every side, summed over the three axes, m (0 inside)."""
    d = _area_axis_depth(x, lo[0], hi[0], margin_m)
    d += _area_axis_depth(y, lo[1], hi[1], margin_m)
    d += _area_axis_depth(z, lo[2], hi[2], margin_m)
    return d


@numba.njit(cache=True)
def _box_depth(x: float, y: float, z: float, boxes: np.ndarray, b: int, margin_m: float) -> float:
    """Signed depth of ``(x, y, z)`` inside row ``b`` of ``boxes`` grown by ``margin_m``: the
    distance to its nearest face, m (positive strictly inside)."""
    return min(x - (boxes[b, 0] - margin_m), (boxes[b, 1] + margin_m) - x,
               y - (boxes[b, 2] - margin_m), (boxes[b, 3] + margin_m) - y,
               z - (boxes[b, 4] - margin_m), (boxes[b, 5] + margin_m) - z)


@numba.njit(cache=True)
def no_fly_depth_xyz(x: float, y: float, z: float, boxes: np.ndarray, margin_m: float) -> float:
    """No-fly (16)-(19): the depth of ``(x, y, z)`` inside the boxes ``boxes`` ``(n_o, 6)``
    (x_min, x_max, y_min, y_max, z_min, z_max), each grown by ``margin_m`` on every side, m: per box
    the distance to its nearest face, summed over the boxes the point is strictly inside (0 outside
    every box)."""
    d = 0.0
    for b in range(boxes.shape[0]):
        depth = _box_depth(x, y, z, boxes, b, margin_m)
        if depth > 0.0:
            d += depth
    return d


@numba.njit(cache=True)
def ground_depth_m(clearance_m: float, d_tin_m: float, margin_m: float) -> float:
    """Ground (41): how far the clearance ``z - h(x, y)`` (m) falls short of ``d_TIN + margin_m``,
    m (0 when it does not)."""
    return max((d_tin_m + margin_m) - clearance_m, 0.0)


@numba.njit(cache=True)
def pair_collision_depth_xyz(x: float, y: float, z: float, ox: float, oy: float, oz: float, box: np.ndarray,
                             margin_m: float) -> float:
    """Collision (31)-(34) of one pair: the depth of ``(x, y, z)`` inside the collision box
    ``box + margin_m`` (``(3,)`` half-widths ``(d_x, d_y, d_z)``) centred on ``(ox, oy, oz)``, m:
    the distance to leave it along the nearest axis (0 outside; ``|d| = box`` is outside)."""
    return max(min((box[0] + margin_m) - abs(x - ox), (box[1] + margin_m) - abs(y - oy),
                   (box[2] + margin_m) - abs(z - oz)), 0.0)


@numba.njit(cache=True)
def collision_depth_xyz(x: float, y: float, z: float, others: np.ndarray, box: np.ndarray, margin_m: float) -> float:
    """Collision (31)-(34) against many: :func:`pair_collision_depth_xyz` summed over the rows of
    ``others`` ``(j, 3)``, m (0 clear of every one)."""
    d = 0.0
    for j in range(others.shape[0]):
        d += pair_collision_depth_xyz(x, y, z, others[j, 0], others[j, 1], others[j, 2], box, margin_m)
    return d


@numba.njit(cache=True)
def static_depth_xyz(x: float, y: float, z: float, ground_m: float, lo: np.ndarray, hi: np.ndarray,
                     boxes: np.ndarray, d_tin_m: float, margin_m: float, ground_margin_m: float) -> float:
    """Every rule of one UAV alone, m: ground (terrain height ``ground_m`` under the point, margin
    ``ground_margin_m``) + area + no-fly (margin ``margin_m`` both), summed in that order. 0
    exactly where all three hold."""
    d = ground_depth_m(z - ground_m, d_tin_m, ground_margin_m)
    d += _area_axis_depth(x, lo[0], hi[0], margin_m)
    d += _area_axis_depth(y, lo[1], hi[1], margin_m)
    d += _area_axis_depth(z, lo[2], hi[2], margin_m)
    for b in range(boxes.shape[0]):
        depth = _box_depth(x, y, z, boxes, b, margin_m)
        if depth > 0.0:
            d += depth
    return d


# --------------------------------------------------------------------------------------------
# The same rules over arrays (NumPy; positions (..., n_p, 3), any leading shape)
# --------------------------------------------------------------------------------------------


def area_depth(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """:func:`area_depth_xyz` of positions ``(..., 3) -> (...)``, m."""
    p = np.asarray(p, dtype=np.float64)
    lo_m = np.asarray(lo, dtype=np.float64) + margin_m
    hi_m = np.asarray(hi, dtype=np.float64) - margin_m
    per_axis = np.maximum(lo_m - p, 0.0) + np.maximum(p - hi_m, 0.0)
    return per_axis[..., 0] + per_axis[..., 1] + per_axis[..., 2]


def no_fly_depth(p: np.ndarray, boxes: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """:func:`no_fly_depth_xyz` of positions ``(..., 3) -> (...)``, m; ``boxes`` ``(n_o, 6)``."""
    p = np.asarray(p, dtype=np.float64)
    boxes = np.asarray(boxes, dtype=np.float64).reshape(-1, 6)
    out = np.zeros(p.shape[:-1])
    for b in boxes:
        depth = np.minimum.reduce([p[..., 0] - (b[0] - margin_m), (b[1] + margin_m) - p[..., 0],
                                   p[..., 1] - (b[2] - margin_m), (b[3] + margin_m) - p[..., 1],
                                   p[..., 2] - (b[4] - margin_m), (b[5] + margin_m) - p[..., 2]])
        out += np.where(depth > 0.0, depth, 0.0)
    return out


def ground_depth(clearance_m: np.ndarray, d_tin_m: float, margin_m: float = 0.0) -> np.ndarray:
    """:func:`ground_depth_m` of clearances ``z - h(x, y)`` of any shape, m."""
    return np.maximum((d_tin_m + margin_m) - np.asarray(clearance_m, dtype=np.float64), 0.0)


def pair_collision_depth(p: np.ndarray, q: np.ndarray, box: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """:func:`pair_collision_depth_xyz` of positions ``p`` inside the collision boxes around ``q``
    (both ``(..., 3)``, broadcast against each other) ``-> (...)``, m."""
    gap = (np.asarray(box, dtype=np.float64) + margin_m) - np.abs(np.asarray(p, dtype=np.float64) - q)
    return np.maximum(np.minimum(np.minimum(gap[..., 0], gap[..., 1]), gap[..., 2]), 0.0)


def collision_depth(p: np.ndarray, box: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """Per UAV, :func:`pair_collision_depth` inside every other UAV's box, summed:
    ``(..., n_p, 3) -> (..., n_p)``, m (a colliding pair counts for both UAVs)."""
    p = np.asarray(p, dtype=np.float64)
    d = pair_collision_depth(p[..., :, None, :], p[..., None, :, :], box, margin_m)
    n = p.shape[-2]
    d = np.where(np.eye(n, dtype=bool), 0.0, d)
    return np.sum(d, axis=-1)


def area_violation(p: np.ndarray, lo: np.ndarray, hi: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """(13)-(15) broken (outside the area shrunk by ``margin_m``): ``(..., n_p, 3) -> (..., n_p)`` bool."""
    return area_depth(p, lo, hi, margin_m) > 0.0


def no_fly_violation(p: np.ndarray, boxes: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """(16)-(19) broken (strictly inside a box grown by ``margin_m``): ``(..., n_p, 3) -> (..., n_p)`` bool."""
    return no_fly_depth(p, boxes, margin_m) > 0.0


def ground_violation(clearance_m: np.ndarray, d_tin_m: float, margin_m: float = 0.0) -> np.ndarray:
    """(41) broken (clearance below ``d_TIN + margin_m``), any shape, bool."""
    return ground_depth(clearance_m, d_tin_m, margin_m) > 0.0


def collision_violation(p: np.ndarray, box: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
    """(31)-(34) broken per UAV (another UAV inside its box grown by ``margin_m``):
    ``(..., n_p, 3) -> (..., n_p)`` bool."""
    return collision_depth(p, box, margin_m) > 0.0


# --------------------------------------------------------------------------------------------
# Rules
# --------------------------------------------------------------------------------------------


def resolve_r_con(
    r_con_m: Any,
    n_hops: int,
    n_steps: int,
    default: float,
    *,
    step_offset: int = 0,
    window_steps: int | None = None,
) -> np.ndarray:
    """The proxy radii ``R_pqi`` as a read-only array, metres.

    Without ``window_steps``: ``(n_hops, N)`` for the mission steps ``i = 1..N`` (column ``i - 1``
    is step ``i``). With ``window_steps = T``: ``(n_hops, T)`` for the mission steps
    ``i0 + 1 .. i0 + T`` of a window starting at mission step ``step_offset = i0`` (column ``k`` is
    step ``i0 + k + 1``).

    Args:
        r_con_m: None (``default`` everywhere), a scalar, ``(n_hops,)`` per directed hop, or
            ``(n_hops, N)`` per hop and mission step (with a window, its columns
            ``i0 .. i0 + T - 1`` are taken); with a window also ``(n_hops, T)``, already the
            window's radii (for ``T = N`` both readings are the same).
        n_hops: number of directed hops. n_steps: the mission's ``N``. default: radius for None.
        step_offset: ``i0`` (only used with ``window_steps``).
        window_steps: ``T``, or None for the whole mission.

    Raises:
        ValueError: another shape, negative or non-finite radii (naming ``r_con_m``), or a window
            outside the mission (naming ``step_offset`` / ``window_steps``).
    """
    i0 = int(step_offset)
    if window_steps is None:
        if i0 != 0:
            raise ValueError(f"step_offset = {i0} needs window_steps (the window's length T)")
        t = n_steps
    else:
        t = int(window_steps)
        if not 0 <= i0 < n_steps:
            raise ValueError(f"step_offset must be in 0..N-1 = 0..{n_steps - 1}, got {i0}")
        if not 1 <= t <= n_steps - i0:
            raise ValueError(f"window_steps must be in 1..N - step_offset = 1..{n_steps - i0}, got {t}")
    r = np.asarray(default if r_con_m is None else r_con_m, dtype=np.float64)
    if r.ndim == 0:
        r = np.full((n_hops, t), float(r))
    elif r.shape == (n_hops,):
        r = np.repeat(r[:, None], t, axis=1)
    elif r.shape == (n_hops, n_steps):
        r = r[:, i0 : i0 + t].copy()
    elif window_steps is not None and r.shape == (n_hops, t):
        r = r.copy()
    elif window_steps is None:
        raise ValueError(
            f"r_con_m must be a scalar, ({n_hops},) or ({n_hops}, {n_steps}) (directed hops x steps 1..N), got shape {r.shape}"
        )
    else:
        raise ValueError(
            f"r_con_m must be a scalar, ({n_hops},), ({n_hops}, {n_steps}) (directed hops x mission steps 1..N) or "
            f"({n_hops}, {t}) (directed hops x the window's steps {i0 + 1}..{i0 + t}), got shape {r.shape}"
        )
    if not np.all(np.isfinite(r)) or np.any(r < 0):
        raise ValueError("r_con_m must be finite and non-negative")
    r.flags.writeable = False
    return r


def proxy_hop_norms(nodes_m: np.ndarray, hop_p: np.ndarray, hop_q: np.ndarray, con_dirs: np.ndarray) -> np.ndarray:
    """``polyhedral_norm(p_p - p_q; D_con)`` of every directed hop: ``(..., n_nodes, 3) -> (..., n_hops)``.

    Reference (NumPy) form; the environment and :func:`score` use :func:`chain_rules`, which
    computes the same quantity with a fixed summation order (bit-identical for any batch shape).
    """
    chi = nodes_m[..., hop_p, :] - nodes_m[..., hop_q, :]
    return polyhedral_norm(chi, con_dirs)


def proxy_margin_db(norms_m: np.ndarray, r_con_m: np.ndarray) -> np.ndarray:
    """The proxy's margin on the dB scale: ``20 log10(R / N(chi))`` (+inf for coincident nodes,
    -inf for ``R = 0``). Reference form (:func:`chain_rules` returns it as ``proxy_margin_db``).

    In free space a loss grows by ``20 log10`` of the distance, so this is the margin a hop at the
    edge of its polyhedral ball would have: 0 dB on the boundary, positive inside.
    """
    with np.errstate(divide="ignore", invalid="ignore"):
        out = 20.0 * (np.log10(r_con_m) - np.log10(norms_m))
    return np.where(np.asarray(norms_m) <= 0, np.inf, out)


@numba.njit(cache=True)
def _db_ratio(r: float, d: float) -> float:
    """``20 log10(r / d)`` with the limits: +inf for d = 0, -inf for r = 0 < d."""
    if d <= 0.0:
        return np.inf
    if r <= 0.0:
        return -np.inf
    return 20.0 * (math.log10(r) - math.log10(d))


@numba.njit(cache=True)
def _rules_kernel(p, ground, stations, lo, hi, boxes, colbox, d_tin, con_dirs, r, flags, clearance, norms, hop_up,
                  margin_db, chain):
    """Every per-step rule for ``T`` steps, written into the output arrays (compiled, no allocation).

    Inputs: ``p`` ``(T, n_p, 3)`` UAV positions and ``ground`` ``(T, n_p)`` terrain height under
    them, m; ``stations`` ``(2, 3)``; ``lo``, ``hi`` ``(3,)`` area box; ``boxes`` ``(n_o, 6)`` no-fly
    boxes; ``colbox`` ``(3,)`` collision box; ``d_tin`` ground clearance, m; ``con_dirs`` ``(m, 3)``;
    ``r`` ``(T, n_hops)`` proxy radii, m.
    Outputs: ``flags`` ``(5, T, n_p)`` bool in :data:`VIOLATIONS` order; ``clearance`` ``(T, n_p)``,
    m; ``norms``, ``hop_up``, ``margin_db`` ``(T, n_hops)``; ``chain`` ``(T,)`` bool.
    The environment calls it with ``T = 1`` for its step; :func:`chain_rules` wraps it.
    """
    n_t, n = p.shape[0], p.shape[1]
    for t in range(n_t):
        for k in range(n):
            x = p[t, k, 0]
            y = p[t, k, 1]
            z = p[t, k, 2]
            c = z - ground[t, k]
            clearance[t, k] = c
            flags[0, t, k] = area_depth_xyz(x, y, z, lo, hi, 0.0) > 0.0
            flags[1, t, k] = no_fly_depth_xyz(x, y, z, boxes, 0.0) > 0.0
            hit = False
            for j in range(n):
                if j != k and pair_collision_depth_xyz(x, y, z, p[t, j, 0], p[t, j, 1], p[t, j, 2], colbox, 0.0) > 0.0:
                    hit = True
                    break
            flags[2, t, k] = hit
            flags[3, t, k] = ground_depth_m(c, d_tin, 0.0) > 0.0
            flags[4, t, k] = c < 0.0  # crash: below the terrain itself
        all_up = True
        for h in range(n + 1):
            if h == 0:
                ax, ay, az = stations[0, 0], stations[0, 1], stations[0, 2]
            else:
                ax, ay, az = p[t, h - 1, 0], p[t, h - 1, 1], p[t, h - 1, 2]
            if h == n:
                bx, by, bz = stations[1, 0], stations[1, 1], stations[1, 2]
            else:
                bx, by, bz = p[t, h, 0], p[t, h, 1], p[t, h, 2]
            nf = polyhedral_norm_xyz(ax - bx, ay - by, az - bz, con_dirs)  # hop 2h: node h -> node h + 1
            nr = polyhedral_norm_xyz(bx - ax, by - ay, bz - az, con_dirs)  # hop 2h + 1: the reverse
            norms[t, 2 * h] = nf
            norms[t, 2 * h + 1] = nr
            uf = nf <= r[t, 2 * h]
            ur = nr <= r[t, 2 * h + 1]
            margin_db[t, 2 * h] = _db_ratio(r[t, 2 * h], nf)
            margin_db[t, 2 * h + 1] = _db_ratio(r[t, 2 * h + 1], nr)
            hop_up[t, 2 * h] = uf
            hop_up[t, 2 * h + 1] = ur
            all_up = all_up and uf and ur
        chain[t] = all_up


def chain_rules(p: np.ndarray, ground_m: np.ndarray, arr: "ScenarioArrays", r_con_m: np.ndarray) -> dict[str, Any]:
    """Every rule that depends on the positions alone, for ``T`` steps at once (compiled).

    Args:
        p: ``(T, n_p, 3)`` UAV positions. ground_m: ``(T, n_p)`` real-terrain height under them.
        arr: the scenario's arrays. r_con_m: ``(T, n_hops)`` proxy radii of those steps.

    Returns:
        ``violations`` (kind -> ``(T, n_p)`` bool, kinds of :data:`VIOLATIONS`), ``violation_flags``
        (the same as one ``(len(VIOLATIONS), T, n_p)`` array, in :data:`VIOLATIONS` order), ``clearance_m``
        ``(T, n_p)``, ``proxy_norm_m``, ``hop_up_proxy`` and ``proxy_margin_db`` ``(T, n_hops)``,
        ``chain_up_proxy`` ``(T,)``.
        The violations are ``depth > 0`` of the rule kernels without margins (the same as
        :func:`violation_flags`); the norms those of :func:`proxy_hop_norms`.
    """
    n_t, n = p.shape[0], p.shape[1]
    flags = np.empty((5, n_t, n), dtype=np.bool_)
    clearance = np.empty((n_t, n))
    norms = np.empty((n_t, arr.n_hops))
    hop_up = np.empty((n_t, arr.n_hops), dtype=np.bool_)
    margin = np.empty((n_t, arr.n_hops))
    chain = np.empty(n_t, dtype=np.bool_)
    _rules_kernel(p, ground_m, arr.stations, arr.area_lo, arr.area_hi, arr.no_fly, arr.collision_box, arr.d_tin,
                  arr.con_dirs, r_con_m, flags, clearance, norms, hop_up, margin, chain)
    return {
        "violations": dict(zip(VIOLATIONS, flags)),
        "violation_flags": flags,
        "clearance_m": clearance,
        "proxy_norm_m": norms,
        "hop_up_proxy": hop_up,
        "proxy_margin_db": margin,
        "chain_up_proxy": chain,
    }


def rule_depths(p: np.ndarray, clearance_m: np.ndarray, arr: ScenarioArrays, *, margin_m: float = 0.0,
                ground_margin_m: float = 0.0) -> dict[str, np.ndarray]:
    """Every rule's depth for UAV positions ``(..., n_p, 3)`` with ground clearances ``z - h(x, y)``
    ``(..., n_p)``: kind of :data:`VIOLATIONS` -> ``(..., n_p)`` m, 0 where the rule holds.

    ``margin_m`` shrinks the area and grows the no-fly and collision boxes, ``ground_margin_m``
    raises the ground clearance ``d_TIN``; the crash depth (below the terrain itself) takes no
    margin. With both margins 0, ``depth > 0`` is exactly :func:`chain_rules`' violation.
    """
    return {
        "area": area_depth(p, arr.area_lo, arr.area_hi, margin_m),
        "no_fly": no_fly_depth(p, arr.no_fly, margin_m),
        "collision": collision_depth(p, arr.collision_box, margin_m),
        "ground": ground_depth(clearance_m, arr.d_tin, ground_margin_m),
        "crash": ground_depth(clearance_m, 0.0, 0.0),
    }


def violation_flags(p: np.ndarray, clearance_m: np.ndarray, arr: ScenarioArrays) -> dict[str, np.ndarray]:
    """Every violation kind for UAV positions ``(..., n_p, 3)`` with ground clearances ``(..., n_p)``:
    kind -> ``(..., n_p)`` bool, ``depth > 0`` of :func:`rule_depths` without margins."""
    return {k: d > 0.0 for k, d in rule_depths(p, clearance_m, arr).items()}


def speed_feasible(
    v: np.ndarray, v_min: np.ndarray, v_max: np.ndarray, alpha_vel: float, vel_dirs: np.ndarray, rel_tol: float = 1e-9
) -> np.ndarray:
    """Whether velocities ``(..., n_p, 3)`` lie in the MILP's speed set (4)-(7), (20):
    ``N(v) <= V_max`` and ``alpha_vel N(v) >= V_min`` (to a relative tolerance)."""
    nrm = polyhedral_norm(v, vel_dirs)
    return (nrm <= v_max * (1.0 + rel_tol)) & (alpha_vel * nrm >= v_min * (1.0 - rel_tol))

