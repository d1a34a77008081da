"""Simple hand-written policies for :class:`envs.relay_env.RelayEnv`: baselines and test fixtures.

Interface (every policy here, and the learned-policy adapter :class:`agents.learn.policy_io.PolicyAgent`)::

    obs, infos = env.reset(seed=seed)
    policy.reset(env)                      # after every env.reset(): reads the scenario and starts
    while env.agents:
        actions = policy.act(obs, infos)   # dict agent -> float64 (3,) action in [-1, 1]
        obs, rewards, terms, truncs, infos = env.step(actions)

:func:`run_episode` is that loop. ``reset(env)`` reads only public API of ``env.unwrapped``
(``scenario``, ``possible_agents``, ``render_data["positions_m"]``). ``act`` reads the current UAV
positions from ``infos[agent]["positions_m"]`` (the same ``(n_p, 3)`` array in every agent's info;
the policies ignore the observations), so it works on anything that passes RelayEnv's infos
through. ``policy(env)`` is the same as ``policy.act`` with the positions read from the env.

The actions are float64 ``v / V_max`` with every component in ``[-1, 1]``, and the policies aim for
velocities inside the MILP's speed set (``N(v) <= V_max``, ``alpha_vel N(v) >= V_min``) so that the
environment's projection rarely changes them (``infos[a]["projected"]``).

Policies
--------
:class:`HoverPolicy`
    Minimum-speed loiter: every UAV flies a horizontal regular polygon (``steps_per_lap`` steps a
    lap, one vertex a step, chord ``s dt``) at the slowest speed ``s`` the speed set allows in
    every horizontal direction (1 % above). The start is a vertex and the centre lies ``r`` towards
    the middle of the area (or the nearest of 16 directions whose circle keeps out of the no-fly
    boxes and inside the area), so the UAV stays within ``2 r`` of its start. A zero command would
    not do: the env turns it into minimum speed along the previous velocity, a straight drift. Closed loop: each step aims at the next vertex from the actual
    position. Altitude: the start's, raised if needed to clear the real terrain under the circle
    by ``d_TIN + clearance_margin_m`` (capped below ``z_max``).

:class:`StraightLineRelayPolicy`
    Relay points equally spaced on the base-target line (``k / (n_p + 1)``, ``uav_0`` nearest the
    base, as the chain order wants), all at one altitude that clears the real terrain under that
    line (and a band of the loiter radius on both sides) by ``d_TIN + clearance_margin_m``,
    capped at ``z_max - ceiling_margin_m`` (:attr:`altitude_capped` tells). A relay point inside a
    no-fly box (grown by ``no_fly_margin_m`` plus the loiter radius) is pushed out through the
    nearest face. Each UAV flies at full speed to its point along the shortest path around the
    no-fly boxes (a visibility graph over the corners of the boxes grown by ``no_fly_margin_m``),
    climbing first (vertical speed has priority) to a transit altitude that also clears the terrain
    under that path, then loiters around its point at minimum speed (the circle of
    :class:`HoverPolicy`, centred on the point). Boxes are treated as walls from the ground to the
    ceiling unless their top is below the lowest altitude flown. Deconfliction: UAV ``k`` transits
    on its own altitude layer, ``k (d_z + 10 m)`` above the common transit altitude (when the layers
    fit under the ceiling), and settles to the relay altitude on its circle (the points are far
    apart). Besides, every step the UAVs yield to each other: the one with the longest trip keeps
    its velocity, each next one takes the velocity nearest its own that stays clear of the ones
    before it over a few steps of constant-velocity look-ahead (:meth:`StraightLineRelayPolicy._deconflict`);
    a UAV pushed off its route by a yield plans its route again.

:class:`RandomPolicy`
    Uniform random actions in ``[-1, 1]^3``, seeded at every reset: the floor every evaluation
    (``skyrelay train``, ``skyrelay evaluate``) compares against.

What they achieve is measured in ``tests/test_heuristics.py`` and, beside the planner, by
``bench/bench_planner_suite.py``.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Mapping, Protocol

import numpy as np

from envs.core.command import actions_from_velocities
from envs.core.polyhedral import polyhedral_norm
from envs.mission.evaluate import Score, score
from envs.mission.placement import loiter_radius_m, loiter_speed_mps
from envs.mission.rules import ScenarioArrays, area_violation, ground_violation, pair_collision_depth
from envs.mission.trajectory import Trajectory

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.placement import PlacementSettings

__all__ = [
    "Policy",
    "HoverPolicy",
    "StraightLineRelayPolicy",
    "PlacementFlightPolicy",
    "RandomPolicy",
    "run_episode",
    "EpisodeResult",
    "min_loiter_speed",
]


class Policy(Protocol):
    """What :func:`run_episode` needs."""

    def reset(self, env: Any) -> None: ...

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, np.ndarray]: ...


# --------------------------------------------------------------------------------------------
# Geometry helpers
# --------------------------------------------------------------------------------------------


def min_loiter_speed(w: ScenarioArrays, rel_margin: float = 0.01) -> np.ndarray:
    """``(n_p,)`` slowest Euclidean speed that is inside the speed set for every horizontal
    direction: ``V_min / (alpha_vel min_u N(u))`` times ``1 + rel_margin`` (at most ``V_max``;
    :func:`envs.mission.placement.loiter_speed_mps`, whose circles the placement search checks)."""
    return loiter_speed_mps(w.v_min, w.v_max, w.alpha_vel, w.vel_dirs, rel_margin)


def _grown(boxes: np.ndarray, m: float) -> np.ndarray:
    """``(n, 4)`` xy boxes ``(x0, x1, y0, y1)`` grown by ``m`` on every side."""
    b = boxes[:, :4].copy()
    b[:, [0, 2]] -= m
    b[:, [1, 3]] += m
    return b


def _inside_xy(p: np.ndarray, b: np.ndarray) -> bool:
    return bool(b[0] < p[0] < b[1] and b[2] < p[1] < b[3])


def _segment_hits_box(a: np.ndarray, c: np.ndarray, b: np.ndarray) -> bool:
    """Whether segment ``a -> c`` passes through the open xy box ``b`` (Liang-Barsky)."""
    d = c - a
    t0, t1 = 0.0, 1.0
    for p_, q_ in ((-d[0], a[0] - b[0]), (d[0], b[1] - a[0]), (-d[1], a[1] - b[2]), (d[1], b[3] - a[1])):
        if abs(p_) < 1e-12:
            if q_ <= 0.0:
                return False
            continue
        t = q_ / p_
        if p_ < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 >= t1:
            return False
    return t1 - t0 > 1e-9


def _route(start: np.ndarray, goal: np.ndarray, walls: np.ndarray, corner_offset_m: float = 1.0) -> list[np.ndarray]:
    """Shortest xy path ``start -> goal`` around the open boxes ``walls`` (visibility graph over
    their corners, pushed out ``corner_offset_m``). Returns the waypoints after ``start`` (``goal``
    last); the straight segment if no path exists."""
    if not any(_segment_hits_box(start, goal, b) for b in walls):
        return [goal]
    corners = [np.array([x, y]) for b in _grown(np.c_[walls, np.zeros((len(walls), 2))], corner_offset_m)
               for x in b[:2] for y in b[2:]]
    corners = [c for c in corners if not any(_inside_xy(c, b) for b in walls)]
    nodes = [start, goal, *corners]

    def free(i: int, j: int) -> bool:
        return not any(_segment_hits_box(nodes[i], nodes[j], b) for b in walls)

    dist = {0: 0.0}
    prev: dict[int, int] = {}
    heap = [(0.0, 0)]
    done: set[int] = set()
    while heap:
        d, i = heapq.heappop(heap)
        if i in done:
            continue
        done.add(i)
        if i == 1:
            break
        for j in range(len(nodes)):
            if j in done or j == i or not free(i, j):
                continue
            nd = d + float(np.linalg.norm(nodes[j] - nodes[i]))
            if nd < dist.get(j, math.inf):
                dist[j] = nd
                prev[j] = i
                heapq.heappush(heap, (nd, j))
    if 1 not in prev:
        return [goal]
    path = [1]
    while path[-1] != 0:
        path.append(prev[path[-1]])
    return [nodes[i] for i in reversed(path[:-1])]


def _max_terrain_along(w: ScenarioArrays, pts_xy: list[np.ndarray], band_m: float = 0.0, step_m: float = 10.0) -> float:
    """Highest real terrain along the polyline ``pts_xy`` (and ``band_m`` to each side)."""
    best = -math.inf
    for a, b in zip(pts_xy[:-1], pts_xy[1:]):
        d = b - a
        length = float(np.linalg.norm(d))
        n = max(2, int(math.ceil(length / step_m)) + 1)
        s = np.linspace(0.0, 1.0, n)
        line = a[None, :] + s[:, None] * d[None, :]
        offsets = [0.0]
        if band_m > 0 and length > 0:
            normal = np.array([-d[1], d[0]]) / length
            k = max(1, int(math.ceil(band_m / step_m)))
            offsets = list(np.linspace(-band_m, band_m, 2 * k + 1))
        else:
            normal = np.zeros(2)
        for o in offsets:
            q = line + o * normal
            best = max(best, float(np.max(w.terrain.height(q[:, 0], q[:, 1]))))
    if len(pts_xy) == 1:
        best = float(w.terrain.height(pts_xy[0][0], pts_xy[0][1]))
    return best


def _max_terrain_disc(w: ScenarioArrays, c: np.ndarray, r: float, step_m: float = 10.0) -> float:
    k = max(1, int(math.ceil(r / step_m)))
    g = np.linspace(-r, r, 2 * k + 1)
    gx, gy = np.meshgrid(g, g)
    keep = gx**2 + gy**2 <= r * r + 1e-9
    return float(np.max(w.terrain.height(c[0] + gx[keep], c[1] + gy[keep])))


def _current_positions(env: Any) -> np.ndarray:
    return np.array(env.unwrapped.render_data["positions_m"][-1], dtype=np.float64)


def _positions_from_infos(infos: Mapping[str, Mapping[str, Any]]) -> np.ndarray:
    for info in infos.values():
        if "positions_m" in info:
            return np.asarray(info["positions_m"], dtype=np.float64)
    raise ValueError("infos carry no 'positions_m' (pass the infos RelayEnv returned)")


@dataclass
class _Circle:
    """A horizontal regular polygon flown one vertex a step."""

    centre: np.ndarray  # (2,)
    radius: float
    theta0: float
    dtheta: float
    z: float
    k: int = 0  # index of the vertex the UAV is at (or heading from)

    def vertex(self, k: int) -> np.ndarray:
        a = self.theta0 + k * self.dtheta
        return self.centre + self.radius * np.array([math.cos(a), math.sin(a)])


# --------------------------------------------------------------------------------------------
# Base class
# --------------------------------------------------------------------------------------------


class _Base:
    steps_per_lap: int
    clearance_margin_m: float
    ceiling_margin_m: float

    def __init__(self, steps_per_lap: int = 24, clearance_margin_m: float = 50.0, ceiling_margin_m: float = 5.0,
                 edge_margin_m: float = 1.0) -> None:
        if steps_per_lap < 3:
            raise ValueError(f"steps_per_lap must be >= 3, got {steps_per_lap}")
        for name, x in (("clearance_margin_m", clearance_margin_m), ("ceiling_margin_m", ceiling_margin_m),
                        ("edge_margin_m", edge_margin_m)):
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{name} must be a finite distance >= 0 in metres, got {x!r}")
        self.steps_per_lap = int(steps_per_lap)
        self.clearance_margin_m = float(clearance_margin_m)
        self.ceiling_margin_m = float(ceiling_margin_m)
        self.edge_margin_m = float(edge_margin_m)
        self._w: ScenarioArrays | None = None
        self._agents: list[str] = []

    # subclasses fill these in reset()
    def _velocities(self, p: np.ndarray) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def _bind(self, env: Any) -> np.ndarray:
        u = env.unwrapped
        self._w = u.world.arrays
        self._agents = list(u.possible_agents)
        w = self._w
        self._s_loiter = min_loiter_speed(w)
        self._v_fast = w.v_max * (1.0 - 1e-6)
        self._r_loiter = loiter_radius_m(self._s_loiter, w.dt_s, self.steps_per_lap)
        self._z_ceiling = float(w.area_hi[2]) - self.ceiling_margin_m
        return _current_positions(env)

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Mapping[str, Any]]) -> dict[str, np.ndarray]:
        if self._w is None:
            raise RuntimeError("call policy.reset(env) after env.reset()")
        return self._to_actions(self._velocities(_positions_from_infos(infos)))

    def __call__(self, env: Any) -> dict[str, np.ndarray]:
        if self._w is None:
            raise RuntimeError("call policy.reset(env) after env.reset()")
        return self._to_actions(self._velocities(_current_positions(env)))

    def _to_actions(self, v: np.ndarray) -> dict[str, np.ndarray]:
        a = actions_from_velocities(v, self._w.v_max)
        return {agent: a[k].copy() for k, agent in enumerate(self._agents)}

    def _loiter_step(self, k: int, c: _Circle, p: np.ndarray) -> np.ndarray:
        """Velocity from ``p`` to the circle's next vertex (and towards its altitude)."""
        w = self._w
        c.k += 1
        q = c.vertex(c.k)
        v = np.empty(3)
        v[:2] = (q - p[:2]) / w.dt_s
        v[2] = (c.z - p[2]) / w.dt_s
        return self._cap(k, v)

    def _cap(self, k: int, v: np.ndarray) -> np.ndarray:
        sp = float(np.linalg.norm(v))
        if sp > self._v_fast[k]:
            v = v * (self._v_fast[k] / sp)
        return v


# --------------------------------------------------------------------------------------------
# Hover
# --------------------------------------------------------------------------------------------


class HoverPolicy(_Base):
    """Minimum-speed loiter near every UAV's start (see the module docstring).

    Args:
        steps_per_lap: polygon vertices per lap (radius ``s dt / (2 sin(pi / M))``; 24 -> 72 m on
            the paper scenario).
        clearance_margin_m: extra clearance above ``d_TIN`` if the start altitude is too low.
        ceiling_margin_m: stay this far below ``z_max``, m.
        edge_margin_m: distance a loiter circle keeps from the no-fly boxes (a box counts when its
            vertical extent comes within this distance of the altitude), m.
    """

    def reset(self, env: Any) -> None:
        p0 = self._bind(env)
        w = self._w
        centre_area = 0.5 * (w.area_lo[:2] + w.area_hi[:2])
        self.circles: list[_Circle] = []
        for k in range(w.n_uavs):
            r = float(self._r_loiter[k])
            d = centre_area - p0[k, :2]
            nd = float(np.linalg.norm(d))
            a0 = math.atan2(d[1], d[0]) if nd > 1e-9 else 0.0
            # The first of 16 directions (towards the area's middle first) whose circle stays in
            # the area and out of the no-fly boxes at this altitude.
            e = self.edge_margin_m
            boxes = w.no_fly[(w.no_fly[:, 4] < p0[k, 2] + e) & (w.no_fly[:, 5] > p0[k, 2] - e)] if w.no_fly.size else w.no_fly
            grown = _grown(boxes, r + e) if len(boxes) else np.zeros((0, 4))
            u = np.array([math.cos(a0), math.sin(a0)])
            for j in range(16):
                a = a0 + (1 - 2 * (j % 2)) * ((j + 1) // 2) * (math.pi / 8)
                cand = np.array([math.cos(a), math.sin(a)])
                c = p0[k, :2] + r * cand
                inside = np.all(c - r >= w.area_lo[:2]) and np.all(c + r <= w.area_hi[:2])
                if inside and not any(_inside_xy(c, b) for b in grown):
                    u = cand
                    break
            c = p0[k, :2] + r * u
            theta0 = math.atan2(-u[1], -u[0])  # the start is vertex 0
            h = _max_terrain_disc(w, c, r + 20.0)
            z = max(float(p0[k, 2]), h + w.d_tin + self.clearance_margin_m)
            z = min(z, self._z_ceiling)
            self.circles.append(_Circle(c, r, theta0, 2.0 * math.pi / self.steps_per_lap, z))

    def _velocities(self, p: np.ndarray) -> np.ndarray:
        return np.stack([self._loiter_step(k, c, p[k]) for k, c in enumerate(self.circles)])


# --------------------------------------------------------------------------------------------
# Straight-line relay
# --------------------------------------------------------------------------------------------


@dataclass
class _Leg:
    """One UAV's plan: waypoints (xy) at ``z_transit``, then a loiter circle."""

    waypoints: list[np.ndarray]
    z_transit: float
    circle: _Circle
    wp: int = 0
    loitering: bool = False


class StraightLineRelayPolicy(_Base):
    """Relay points on the base-target line, full speed there, then loiter (module docstring).

    Args:
        clearance_margin_m: extra clearance above ``d_TIN`` over the terrain (default 50 m).
        no_fly_margin_m: distance kept from no-fly boxes in transit (default 60 m).
        layered_transit: UAV ``k`` transits ``k (d_z + 10 m)`` above the common transit altitude,
            so that crossing paths cannot collide (dropped if the layers do not fit under
            ``z_max``); each UAV settles to the common relay altitude on its loiter circle.
        deconflict: per-step yields, the UAV with the longest trip first (see :meth:`_deconflict`).
        separation_margin_m: added to the collision box in the yield test.
        lookahead_steps: steps of constant-velocity look-ahead in the yield test.
        edge_margin_m: distance kept from the area's edge and the no-fly boxes by the relay points'
            loiter circles, the route's corners and a yield's velocity (whose step may not cross a
            box grown by it), m.
        yield_ground_margin_m: clearance above ``d_TIN`` a yield's next position keeps, m.
        steps_per_lap, ceiling_margin_m: as :class:`HoverPolicy`.

    After :meth:`reset`: ``relay_points_m`` ``(n_p, 3)``, ``routes`` (xy waypoints per UAV),
    ``z_relay_m``, ``z_transit_m`` ``(n_p,)``, ``altitude_capped`` (the ceiling kept the altitude
    below the wanted clearance), ``pushed`` ``(n_p,)`` (a relay point was moved out of a box),
    ``priority`` (yield order), ``eta_s`` (route length / V_max), ``layer_spacing_m``.
    """

    def __init__(
        self,
        steps_per_lap: int = 24,
        clearance_margin_m: float = 50.0,
        no_fly_margin_m: float = 60.0,
        ceiling_margin_m: float = 5.0,
        layered_transit: bool = True,
        deconflict: bool = True,
        separation_margin_m: float = 15.0,
        lookahead_steps: int = 4,
        edge_margin_m: float = 1.0,
        yield_ground_margin_m: float = 5.0,
    ) -> None:
        super().__init__(steps_per_lap, clearance_margin_m, ceiling_margin_m, edge_margin_m)
        for name, x in (("no_fly_margin_m", no_fly_margin_m), ("separation_margin_m", separation_margin_m),
                        ("yield_ground_margin_m", yield_ground_margin_m)):
            if not (math.isfinite(x) and x >= 0):
                raise ValueError(f"{name} must be a finite distance >= 0 in metres, got {x!r}")
        self.yield_ground_margin_m = float(yield_ground_margin_m)
        self.no_fly_margin_m = float(no_fly_margin_m)
        self.layered_transit = bool(layered_transit)
        self.deconflict = bool(deconflict)
        self.separation_margin_m = float(separation_margin_m)
        self.lookahead_steps = max(1, int(lookahead_steps))

    def reset(self, env: Any) -> None:
        p0 = self._bind(env)
        pts, z_relay, z_low = self._relay_targets(env, p0)
        self._build_legs(p0, pts, z_relay, z_low)

    def _walls_below(self, z_low: float) -> np.ndarray:
        """No-fly boxes that are walls for a flight whose lowest altitude is ``z_low``."""
        boxes = self._w.no_fly
        return boxes[boxes[:, 5] + self.no_fly_margin_m > z_low] if boxes.size else np.zeros((0, 6))

    def _relay_targets(self, env: Any, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """``(n_p, 2)`` relay points, ``(n_p,)`` their altitudes (evenly on the stations' line,
        pushed out of the no-fly boxes, at one altitude: class docstring) and the lowest altitude
        flown, metres (no-fly boxes below it are no walls)."""
        w = self._w
        n = w.n_uavs
        base, target = w.stations[0, :2], w.stations[1, :2]
        frac = np.arange(1, n + 1) / (n + 1)
        pts = base[None, :] + frac[:, None] * (target - base)[None, :]
        r_max = float(np.max(self._r_loiter))

        # Altitude over the line (and a loiter-radius band), before any push.
        want = _max_terrain_along(w, [base, target], band_m=r_max) + w.d_tin + self.clearance_margin_m
        z_low = min(float(np.min(p0[:, 2])), want)
        walls_full = self._walls_below(z_low)
        # Push relay points out of boxes grown by margin + loiter radius (nearest face), inside the area.
        e = self.edge_margin_m
        push = _grown(walls_full, self.no_fly_margin_m + r_max + e) if len(walls_full) else np.zeros((0, 4))
        lo = w.area_lo[:2] + r_max + e
        hi = w.area_hi[:2] - r_max - e
        self.pushed = np.zeros(n, dtype=bool)
        for k in range(n):
            for _ in range(4 * max(1, len(push))):
                hit = [b for b in push if _inside_xy(pts[k], b)]
                if not hit:
                    break
                b = hit[0]
                x, y = pts[k]
                cand = [np.array([b[0], y]), np.array([b[1], y]), np.array([x, b[2]]), np.array([x, b[3]])]
                cand = [np.clip(c, lo, hi) for c in cand]
                cand.sort(key=lambda c: float(np.linalg.norm(c - pts[k])))
                pts[k] = cand[0]
                self.pushed[k] = True
        for k in range(n):
            want = max(want, _max_terrain_disc(w, pts[k], r_max + 20.0) + w.d_tin + self.clearance_margin_m)
        z_relay = min(want, self._z_ceiling)
        self.altitude_capped = want > self._z_ceiling
        return pts, np.full(n, z_relay), z_low

    def _build_legs(self, p0: np.ndarray, pts: np.ndarray, z_relay: np.ndarray, z_low: float) -> None:
        """Routes, transit layers and loiter circles to the relay points ``pts`` ``(n_p, 2)`` at
        altitudes ``z_relay`` ``(n_p,)``; no-fly boxes whose top is below ``z_low`` are no walls
        (class docstring)."""
        w = self._w
        n = w.n_uavs
        walls_full = self._walls_below(z_low)
        walls = _grown(walls_full, self.no_fly_margin_m) if len(walls_full) else np.zeros((0, 4))
        self._walls = _grown(walls_full, self.edge_margin_m) if len(walls_full) else np.zeros((0, 4))  # for yields
        self._route_walls = walls

        self.legs: list[_Leg] = []
        self.routes: list[list[np.ndarray]] = []
        z_tr = np.empty(n)
        routes = []
        for k in range(n):
            r = float(self._r_loiter[k])
            d = p0[k, :2] - pts[k]
            nd = float(np.linalg.norm(d))
            u = d / nd if nd > 1e-9 else np.array([1.0, 0.0])
            theta0 = math.atan2(u[1], u[0])  # enter the circle on the side we come from
            circle = _Circle(pts[k].copy(), r, theta0, 2.0 * math.pi / self.steps_per_lap, float(z_relay[k]))
            route = _route(p0[k, :2], circle.vertex(0), walls, self.edge_margin_m)
            h = _max_terrain_along(w, [p0[k, :2], *route], band_m=30.0)
            z_tr[k] = max(float(z_relay[k]), h + w.d_tin + self.clearance_margin_m)
            routes.append((route, circle))
        # Deconfliction by altitude layers: UAV k transits d_z + 10 m above UAV k-1 (if that fits
        # under the ceiling; else everybody at the highest single transit altitude).
        z_common = float(np.max(z_tr))
        spacing = float(w.collision_box[2]) + 10.0 if self.layered_transit else 0.0
        self.altitude_capped |= z_common > self._z_ceiling
        if z_common + spacing * (n - 1) > self._z_ceiling:
            spacing = 0.0
        z_tr = np.minimum(z_common + spacing * np.arange(n), self._z_ceiling)
        for k, (route, circle) in enumerate(routes):
            self.legs.append(_Leg(route, float(z_tr[k]), circle))
            self.routes.append([p0[k, :2].copy(), *route])
        self.layer_spacing_m = spacing
        # Yield priority: the longest trip (route length / V_max) first; ties in chain order.
        eta = np.array([sum(float(np.linalg.norm(b - a)) for a, b in zip(r[:-1], r[1:])) for r in self.routes]) / w.v_max
        self.priority = np.array(sorted(range(n), key=lambda k: (-round(float(eta[k]), 6), k)), dtype=np.int64)
        self.eta_s = eta
        self.relay_points_m = np.c_[pts, z_relay]
        self.z_relay_m = float(np.max(z_relay))
        self.z_transit_m = z_tr

    @property
    def loitering(self) -> np.ndarray:
        """``(n_p,)`` which UAVs have reached their point and loiter."""
        return np.array([leg.loitering for leg in self.legs], dtype=bool)

    def _velocities(self, p: np.ndarray) -> np.ndarray:
        v = np.stack([self._step(k, leg, p[k]) for k, leg in enumerate(self.legs)])
        return self._deconflict(p, v) if self.deconflict else v

    def _step(self, k: int, leg: _Leg, p: np.ndarray) -> np.ndarray:
        w = self._w
        dt = w.dt_s
        slow = float(self._s_loiter[k]) * dt  # the shortest move that needs no projection
        # Waypoints count as passed from the actual position (a yield or a projection cannot
        # skip one); one closer than a minimum-speed move is passed (corner cut < 20 m).
        while not leg.loitering and float(np.linalg.norm(leg.waypoints[leg.wp] - p[:2])) < slow:
            if leg.wp + 1 < len(leg.waypoints):
                leg.wp += 1
            else:
                leg.loitering = True  # on the circle (at vertex 0, to within one slow move)
        if leg.loitering:
            return self._loiter_step(k, leg.circle, p)
        if len(self._walls) and any(_segment_hits_box(p[:2], leg.waypoints[leg.wp], b) for b in self._walls):
            # a yield moved us off the planned route: plan again from here (with the full margin
            # unless we are already inside it)
            walls = self._route_walls
            if any(_inside_xy(p[:2], b) for b in walls):
                walls = self._walls
            leg.waypoints = _route(p[:2].copy(), leg.waypoints[-1], walls, self.edge_margin_m)
            leg.wp = 0
        vmax = float(self._v_fast[k])
        vz = float(np.clip((leg.z_transit - p[2]) / dt, -vmax, vmax))  # climbing has priority
        h_budget = math.sqrt(max(vmax * vmax - vz * vz, 0.0))
        d = leg.waypoints[leg.wp] - p[:2]
        dist = float(np.linalg.norm(d))
        v = np.zeros(3)
        v[2] = vz
        # land exactly on the waypoint when it is within reach (then it is passed next step)
        v[:2] = d / dt if dist <= h_budget * dt else d / dist * h_budget
        return v

    def _deconflict(self, p: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Priority by :attr:`priority` (the longest trip first). A UAV keeps its velocity unless,
        all flying on at constant velocity, it would come within the collision box (plus
        ``separation_margin_m``) of a UAV before it in that order in the next ``lookahead_steps``; then it takes the candidate velocity
        nearest its own (its speed x 1, 0.6, 0.3 or 1, 0.6 x V_max, heading turned by up to 180
        deg, climbing or descending) that is clear of them over that look-ahead (else over the next step only),
        inside the speed set, ``edge_margin_m`` inside the area, its step crossing no no-fly box
        grown by ``edge_margin_m``, ``d_TIN + yield_ground_margin_m`` above the terrain (the rules of
        :mod:`envs.mission.rules` with those margins)."""
        w = self._w
        dt = w.dt_s
        out = v.copy()
        t = dt * np.arange(1, self.lookahead_steps + 1)  # (H,)
        order = self.priority
        for r in range(1, len(order)):
            k, first = int(order[r]), order[:r]
            others = p[None, first, :] + t[:, None, None] * out[None, first, :]  # (H, r, 3)

            def clear(vel: np.ndarray, horizon: int) -> np.ndarray:  # (m, 3) -> (m,)
                q = p[k][None, None, :] + t[None, :horizon, None] * vel[:, None, :]  # (m, H, 3)
                depth = pair_collision_depth(q[:, :, None, :], others[None, :horizon], w.collision_box,
                                             self.separation_margin_m)  # (m, H, k), m
                return ~np.any(depth > 0.0, axis=(1, 2))

            if clear(out[k : k + 1], self.lookahead_steps)[0]:
                continue
            cand = self._candidates(k, out[k])
            q = p[k] + dt * cand
            ok = ~area_violation(q, w.area_lo, w.area_hi, self.edge_margin_m)
            ok &= ~ground_violation(q[:, 2] - w.terrain.height(q[:, 0], q[:, 1]), w.d_tin, self.yield_ground_margin_m)
            if len(self._walls):
                ok &= ~np.array([any(_segment_hits_box(p[k, :2], qq[:2], b) for b in self._walls) for qq in q])
            cost = np.sum((cand - out[k]) ** 2, axis=1)
            for horizon in (self.lookahead_steps, 1):
                good = ok & clear(cand, horizon)
                if good.any():
                    out[k] = cand[int(np.argmin(np.where(good, cost, np.inf)))]
                    break
        return out

    def _candidates(self, k: int, v: np.ndarray) -> np.ndarray:
        """Velocities near ``v`` inside the speed set (``(m, 3)``)."""
        w = self._w
        vmax = float(self._v_fast[k])
        h = v[:2]
        hs = float(np.linalg.norm(h))
        base = math.atan2(h[1], h[0]) if hs > 1e-9 else 0.0
        hs = max(hs, float(self._s_loiter[k]))
        ang = base + np.deg2rad([0, 20, -20, 45, -45, 70, -70, 90, -90, 120, -120, 150, -150, 180])
        out = []
        for sp in (hs, 0.6 * hs, 0.3 * hs, vmax, 0.6 * vmax):
            for vz in (v[2], v[2] + 0.6 * vmax, v[2] - 0.6 * vmax, 0.0):
                c = np.zeros((ang.size, 3))
                c[:, 0] = sp * np.cos(ang)
                c[:, 1] = sp * np.sin(ang)
                c[:, 2] = vz
                out.append(c)
        c = np.concatenate(out)
        nrm = polyhedral_norm(c, w.vel_dirs)
        keep = (nrm <= w.v_max[k] * (1 - 1e-9)) & (w.alpha_vel * nrm >= w.v_min[k] * (1 + 1e-6))
        return c[keep]


# --------------------------------------------------------------------------------------------
# Placement flight
# --------------------------------------------------------------------------------------------


class PlacementFlightPolicy(StraightLineRelayPolicy):
    """Fly to the relay placement that closes the chain under ITM and hold it
    (:func:`envs.mission.placement.relay_placement`), loitering at minimum speed on circles about
    the placement's points, each at its own altitude; routes, transit layers and yields as
    :class:`StraightLineRelayPolicy`. Where the search finds no placement, the straight-line relay
    points are flown instead (``used_placement`` tells).

    Args:
        placement_settings: settings of the search (its ``steps_per_lap`` is the loiter polygon's,
            so the circles flown are the ones the search checked).
        others: as :class:`StraightLineRelayPolicy`.

    After :meth:`reset`: ``placement`` (the search's result), ``used_placement``, and the
    attributes of :class:`StraightLineRelayPolicy`.
    """

    def __init__(self, placement_settings: "PlacementSettings | None" = None, **kwargs: Any) -> None:
        from envs.mission.placement import PlacementSettings

        st = placement_settings or PlacementSettings()
        kwargs.setdefault("steps_per_lap", st.steps_per_lap)
        if kwargs["steps_per_lap"] != st.steps_per_lap:
            raise ValueError(f"steps_per_lap ({kwargs['steps_per_lap']}) must equal the placement search's "
                             f"({st.steps_per_lap}): the search checks the circles this policy flies")
        super().__init__(**kwargs)
        self.placement_settings = st
        self._cache: dict[int, Any] = {}

    def reset(self, env: Any) -> None:
        from envs.mission.placement import PlacementSettings, relay_placement

        world = env.unwrapped.world
        key = id(world)
        if key not in self._cache:
            default = self.placement_settings == PlacementSettings()
            self._cache = {key: (world, world.placement if default else relay_placement(world, self.placement_settings))}
        self.placement = self._cache[key][1]
        super().reset(env)

    def _relay_targets(self, env: Any, p0: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        pl = self.placement
        self.used_placement = bool(pl.found)
        if not pl.found:
            return super()._relay_targets(env, p0)
        self.pushed = np.zeros(self._w.n_uavs, dtype=bool)
        self.altitude_capped = False
        pos = np.array(pl.positions_m, dtype=np.float64)
        z = np.minimum(pos[:, 2], self._z_ceiling)
        return pos[:, :2].copy(), z, min(float(np.min(p0[:, 2])), float(np.min(z)))


# --------------------------------------------------------------------------------------------
# Random actions
# --------------------------------------------------------------------------------------------


class RandomPolicy:
    """Uniform random actions in ``[-1, 1]^3`` per UAV and step, seeded at every :meth:`reset`
    (reproducible per seed; the observations and infos are not read)."""

    def __init__(self, seed: int = 0) -> None:
        self.seed = int(seed)
        self._rng = np.random.default_rng(self.seed)
        self._agents: list[str] = []

    def reset(self, env: Any) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._agents = list(env.unwrapped.possible_agents)

    def act(self, observations: Mapping[str, np.ndarray],
            infos: Mapping[str, Any] | None = None) -> dict[str, np.ndarray]:
        a = self._rng.uniform(-1.0, 1.0, size=(len(self._agents), 3))
        return {name: a[k] for k, name in enumerate(self._agents)}


# --------------------------------------------------------------------------------------------
# Episode runner
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EpisodeResult:
    """What :func:`run_episode` returns (also unpacks as ``(trajectory, total_reward, score)``)."""

    trajectory: Trajectory
    total_reward: float
    score: Score
    n_projected: int
    infos: list[dict[str, Any]]

    def __iter__(self):
        return iter((self.trajectory, self.total_reward, self.score))


def run_episode(env: Any, policy: Policy, seed: int | None = None, *, keep_infos: bool = False) -> EpisodeResult:
    """Run one episode of a RelayEnv ParallelEnv under ``policy`` and score it.

    Returns an :class:`EpisodeResult`, unpackable as ``trajectory, total_reward, score``:
    ``total_reward`` is the team reward summed over steps once (one agent's return), ``score``
    :func:`envs.mission.evaluate.score` of the trajectory with the radii ``R_pqi`` the env used (read
    from the infos), so ``total_reward == score.episode_return(env.link_mode)`` to rounding.
    ``n_projected`` counts UAV-steps whose command the env projected onto the speed set.
    ``keep_infos`` keeps the first agent's info of every step (reset included).
    """
    u = env.unwrapped
    obs, infos = env.reset(seed=seed)
    policy.reset(env)
    first = u.possible_agents[0]
    kept = [infos[first]] if keep_infos else []
    r_cols: list[np.ndarray] = []
    total = 0.0
    n_proj = 0
    while env.agents:
        actions = policy.act(obs, infos)
        obs, rewards, _, _, infos = env.step(actions)
        info = infos[first]
        total += float(rewards[first])
        n_proj += int(np.count_nonzero(info["projected"]))
        r_cols.append(np.asarray(info["r_con_m"], dtype=np.float64))
        if keep_infos:
            kept.append(info)
    traj = u.trajectory()
    big_n = u.n_steps
    r = np.stack(r_cols, axis=1)  # (n_hops, T)
    if r.shape[1] < big_n:
        r = np.concatenate([r, np.repeat(r[:, -1:], big_n - r.shape[1], axis=1)], axis=1)
    sc = score(u.world, traj.positions_m, traj.velocities_mps, r_con_m=r, start_tol_m=None)  # the env's own starts
    return EpisodeResult(traj, total, sc, n_proj, kept)
