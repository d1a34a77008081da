"""A safety shield: a one-step filter on any policy's actions that keeps every UAV's next position
clear of the rules the evaluator scores (area (13)-(15), no-fly boxes (16)-(19), collision boxes
(31)-(34), ground clearance (41) and crashes), and changes nothing when the action is already safe.

Why a filter and not a better policy: a learned policy (BC, DAgger, PPO) imitates an expert that flies
at its minimum clearance, so its small errors become ground, area and no-fly violations and crashes.
The filter is the standard remedy of safe reinforcement learning (a
*shield*): it sees the same state as the environment and overrides only what would break a rule.
It is ours, not the paper's; :class:`ShieldedPolicy` puts it in front of any policy with the
``reset(env)`` / ``act(observations, infos)`` protocol of :func:`baselines.heuristics.run_episode`.

The model is the environment's own. An action ``a`` becomes the applied velocity ``v`` through the
command pipeline (:func:`envs.core.command.command_step`: the action box, the optional acceleration
limit, the projection onto the speed set (4)-(7), (20)), and ``p_{i+1} = p_i + dt v`` (eq. 2). The
rules are scored at step positions only. For each UAV, in index order, a candidate action is judged
by its next position ``p'``:

1. *static*: inside the area shrunk by ``margin_m``, outside every no-fly box grown by ``margin_m``,
   and at least ``d_TIN + ground_margin_m`` above the real terrain (bilinear, as the environment):
   depth 0 in :func:`envs.mission.rules.static_depth_xyz`;
2. *recoverable*: some action of a small escape set (8 headings x climb / level / descent, plus a
   vertical climb and descent), held from ``p'`` until the acceleration limit no longer holds the
   velocity back, keeps every position on test 1 (one step without a limit; the braking steps with
   one), so the filter does not fly into a corner that the minimum speed ``V_min`` or the limit
   cannot leave;
3. *clear*: outside the collision box (31)-(34), grown by ``margin_m``, of every UAV already decided
   this step (lower index) and of the proposed next positions of the others
   (:func:`envs.mission.rules.collision_depth_xyz`).

The proposed action passes all three: it is returned unchanged (bit for bit). Otherwise the UAV's
candidates (the proposal and a grid of headings x horizontal fractions x climb fractions, in action
units, and the escape set) are tried by the distance of their applied velocity to the proposal's
(m/s), nearest first, and the first that passes all three is taken; when none does, the least unsafe
one by (how far its next position is from test 1, m: the static depth; not recoverable; depth inside the decided UAVs' collision boxes, m, then
the proposals'; distance), and the result says so. Then a repair: a UAV decided against a later
one's proposal may conflict with what that one was sent instead (the proposal replaced), so every
UAV in a conflict, and once every one that found nothing safe only because of the others, chooses
again against the others' final next positions, until no conflict is left (at most n_p rounds; a UAV
still in a conflict after them is reported unsafe). Without the repair, two UAVs can stay inside
each other's boxes for many steps when one of them is pinned at the area's edge. Both paths are
compiled (numba); loading them is paid when a shield is built.

What it does not guarantee: the look-ahead ends once an escape is established, so terrain that
rises faster than the UAV can climb for longer than that, or two UAVs boxed in by each other and a
wall, can still end in a violation; the evaluator counts every one as usual
(:func:`envs.mission.evaluate.score`). Its kernels are compiled with numba's cache, which does not
see edits to the kernels they call in other files (``command_step``, the terrain's
``height_kernel``, the rule kernels of :mod:`envs.mission.rules`): after changing those, clear the
``__pycache__`` folders.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numba
import numpy as np

from envs.core.command import command_step
from envs.mission.rules import collision_depth_xyz, collision_violation, static_depth_xyz
from envs.mission.world import World
from envs.terrain.grid import height_kernel

__all__ = ["ShieldSettings", "ShieldResult", "SafetyShield", "ShieldedPolicy"]


@dataclass(frozen=True)
class ShieldSettings:
    """Margins and candidate grids of :class:`SafetyShield`.

    Attributes:
        margin_m: distance kept inside the area, outside no-fly boxes and outside collision boxes, m.
        ground_margin_m: clearance kept above ``d_TIN`` over the real terrain, m.
        n_headings: headings of the candidate grid (evenly spaced from east).
        horizontal_fractions: horizontal action magnitudes of the grid (fractions of ``V_max``).
        climb_fractions: vertical actions of the grid (fractions of ``V_max``; negative: descend).
        escape_headings: headings of the escape set of the recoverability test.
    """

    margin_m: float = 2.0
    ground_margin_m: float = 10.0
    n_headings: int = 16
    horizontal_fractions: tuple[float, ...] = (1.0, 0.6, 0.3)
    climb_fractions: tuple[float, ...] = (1.0, 0.5, 0.0, -0.5, -1.0)
    escape_headings: int = 8

    def __post_init__(self) -> None:
        for name in ("margin_m", "ground_margin_m"):
            x = getattr(self, name)
            if not (isinstance(x, (int, float)) and math.isfinite(x) and x >= 0):
                raise ValueError(f"ShieldSettings.{name} must be a finite distance >= 0 in metres, got {x!r}")
        for name in ("n_headings", "escape_headings"):
            x = getattr(self, name)
            if not (isinstance(x, int) and not isinstance(x, bool) and x >= 4):
                raise ValueError(f"ShieldSettings.{name} must be an integer >= 4, got {x!r}")
        for name in ("horizontal_fractions", "climb_fractions"):
            xs = tuple(getattr(self, name))
            if not xs or not all(isinstance(x, (int, float)) and -1.0 <= x <= 1.0 for x in xs):
                raise ValueError(f"ShieldSettings.{name} must be a non-empty list of fractions in [-1, 1], got {xs!r}")


def _heading_grid(n_headings: int, horizontal: tuple[float, ...], climb: tuple[float, ...]) -> np.ndarray:
    """``(n_headings * len(horizontal) * len(climb) + 2, 3)`` actions: every heading x horizontal
    fraction x climb fraction, then a vertical climb and a vertical descent."""
    ang = 2.0 * np.pi * np.arange(n_headings) / n_headings
    h = np.asarray(horizontal, dtype=np.float64)
    c = np.asarray(climb, dtype=np.float64)
    a = np.empty((ang.size, h.size, c.size, 3))
    a[..., 0] = (np.cos(ang)[:, None, None] * h[None, :, None])
    a[..., 1] = (np.sin(ang)[:, None, None] * h[None, :, None])
    a[..., 2] = c[None, None, :]
    return np.concatenate([a.reshape(-1, 3), [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])


@numba.njit(cache=True)
def _badness_kernel(p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, out):
    """How far positions ``p (m, 3)`` are from passing test 1, m, written into ``out (m,)``:
    :func:`envs.mission.rules.static_depth_xyz` over the real terrain (bilinear heights from the
    grid arguments ``zp .. inv_res``), with the area and no-fly margin ``margin`` and the ground
    margin ``ground_margin``, m. 0 exactly where test 1 passes."""
    h = height_kernel(zp, nx, ny, x0, y0, inv_res, np.ascontiguousarray(p[:, 0]), np.ascontiguousarray(p[:, 1]))
    for r in range(p.shape[0]):
        out[r] = static_depth_xyz(p[r, 0], p[r, 1], p[r, 2], h[r], lo, hi, no_fly, d_tin, margin, ground_margin)


@numba.njit(cache=True)
def _static_kernel(p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, out):
    """Test 1 for positions ``p (m, 3)`` (depth 0 in :func:`_badness_kernel`), written into ``out (m,)``."""
    bad = np.empty(p.shape[0])
    _badness_kernel(p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, bad)
    for r in range(p.shape[0]):
        out[r] = bad[r] <= 0.0


@numba.njit(cache=True)
def _recoverable_one(p, v, v_min, v_max, lim_next, alpha, dirs, tol, dt, lo, hi, no_fly, d_tin, margin, ground_margin,
                     zp, nx, ny, x0, y0, inv_res, escape):
    """Test 2 for one UAV at ``p (3,)`` flown at ``v (3,)``: some ``escape`` action, held until the
    acceleration limit ``lim_next`` (m/s per step; negative: none) no longer holds the velocity
    back, keeps every position it passes through on test 1. Without a limit that is one step; with
    one, the braking steps too (at most ``2 V_max / lim + 1``, capped at 40)."""
    n_max = 1
    if lim_next > 0.0:
        n_max = min(int(np.ceil(2.0 * v_max / lim_next)) + 1, 40)
    one_a = np.empty((1, 3))
    one_prev = np.empty((1, 3))
    one_cmd = np.empty((1, 3))
    one_v = np.empty((1, 3))
    one_moved = np.empty(1, dtype=np.bool_)
    one_p = np.empty((1, 3))
    one_ok = np.empty(1, dtype=np.bool_)
    vmin1 = np.full(1, v_min)
    vmax1 = np.full(1, v_max)
    lim1 = np.full(1, lim_next)
    for q in range(escape.shape[0]):
        for a in range(3):
            one_a[0, a] = escape[q, a]
            one_prev[0, a] = v[a]
            one_p[0, a] = p[a]
        good = False
        for _ in range(n_max):
            held = False
            if lim_next >= 0.0:
                for a in range(3):
                    if abs(min(max(escape[q, a], -1.0), 1.0) * v_max - one_prev[0, a]) > lim_next:
                        held = True
            command_step(one_a, one_prev, vmin1, vmax1, alpha, dirs, lim1, tol, one_cmd, one_v, one_moved)
            for a in range(3):
                one_p[0, a] += dt * one_v[0, a]
                one_prev[0, a] = one_v[0, a]
            _static_kernel(one_p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, one_ok)
            if not one_ok[0]:
                break
            if not held:
                good = True
                break
        if good:
            return True
    return False


@numba.njit(cache=True)
def _conflict_depth(p, others, col, margin):
    """:func:`envs.mission.rules.collision_depth_xyz` of ``p (3,)`` among the rows of ``others
    (j, 3)``, collision box ``col (3,)`` grown by ``margin``, m (0: clear of every one)."""
    return collision_depth_xyz(p[0], p[1], p[2], others, col, margin)


@numba.njit(cache=True)
def _judge_kernel(acts, prev, p0, v_min, v_max, lim, lim_next, alpha, dirs, tol, dt, lo, hi, no_fly, d_tin, margin, ground_margin,
                  zp, nx, ny, x0, y0, inv_res, escape, v_out, p_out, static_out, rec_out):
    """Rows ``r``: the command pipeline on ``acts[r]`` after ``prev[r]`` (limit ``lim[r]``), the next
    position from ``p0[r]`` (eq. 2), test 1, and for rows that pass it test 2 (limit ``lim_next[r]``)."""
    m = acts.shape[0]
    cmd = np.empty((m, 3))
    moved = np.empty(m, dtype=np.bool_)
    command_step(acts, prev, v_min, v_max, alpha, dirs, lim, tol, cmd, v_out, moved)
    for r in range(m):
        for a in range(3):
            p_out[r, a] = p0[r, a] + dt * v_out[r, a]
    _static_kernel(p_out, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, static_out)
    for r in range(m):
        rec_out[r] = static_out[r] and _recoverable_one(p_out[r], v_out[r], v_min[r], v_max[r], lim_next[r], alpha, dirs,
                                                        tol, dt, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res,
                                                        escape)


@numba.njit(cache=True)
def _select_kernel(acts, prev, p0, v_min, v_max, lim, lim_next, alpha, dirs, tol, dt, lo, hi, no_fly, d_tin, margin, ground_margin,
                   zp, nx, ny, x0, y0, inv_res, escape, decided, proposed, col, v_ref, chosen_p):
    """One UAV's choice among candidate actions ``acts (M, 3)`` (row 0 the proposal) from ``p0 (3,)``
    after ``prev (3,)``: the candidates are tried by distance of their applied velocity to ``v_ref
    (3,)``, and the first that passes tests 1-3 (``decided``, ``proposed``: the other UAVs' next
    positions) is taken; when none does, the lexicographic least unsafe of all. Writes its next
    position into ``chosen_p (3,)``; returns (row, safe, blocked): ``blocked`` when nothing is safe
    but some candidate passes tests 1 and 2 (only the other UAVs stand in the way)."""
    m = acts.shape[0]
    prev_r = np.empty((m, 3))
    p0_r = np.empty((m, 3))
    for r in range(m):
        for a in range(3):
            prev_r[r, a] = prev[a]
            p0_r[r, a] = p0[a]
    cmd = np.empty((m, 3))
    v = np.empty((m, 3))
    moved = np.empty(m, dtype=np.bool_)
    command_step(acts, prev_r, np.full(m, v_min), np.full(m, v_max), alpha, dirs, np.full(m, lim), tol, cmd, v, moved)
    p = np.empty((m, 3))
    dist = np.empty(m)
    for r in range(m):
        d2 = 0.0
        for a in range(3):
            p[r, a] = p0[a] + dt * v[r, a]
            d2 += (v[r, a] - v_ref[a]) ** 2
        dist[r] = np.sqrt(d2)
    static = np.empty(m, dtype=np.bool_)
    _static_kernel(p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, static)
    order = np.argsort(dist, kind="mergesort")  # stable: the proposal first among equals
    for j in order:
        if not static[j]:
            continue
        if _conflict_depth(p[j], decided, col, margin) > 0.0 or _conflict_depth(p[j], proposed, col, margin) > 0.0:
            continue
        if _recoverable_one(p[j], v[j], v_min, v_max, lim_next, alpha, dirs, tol, dt, lo, hi, no_fly, d_tin, margin, ground_margin,
                            zp, nx, ny, x0, y0, inv_res, escape):
            for a in range(3):
                chosen_p[a] = p[j, a]
            return j, True, False
    # No candidate is safe: the least unsafe, by (how far from test 1, m; not recoverable; how deep
    # inside the decided UAVs' collision boxes, m, then the proposals'; distance). The depths, not
    # counts: two UAVs already inside each other's boxes move apart instead of flying on together.
    bad = np.empty(m)
    _badness_kernel(p, lo, hi, no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, bad)
    best = -1
    bk0, bk1, bk2, bk3, bk4 = np.inf, 2, np.inf, np.inf, np.inf
    for j in order:
        k0 = bad[j]
        k1 = 0 if (static[j] and _recoverable_one(p[j], v[j], v_min, v_max, lim_next, alpha, dirs, tol, dt, lo, hi,
                                                  no_fly, d_tin, margin, ground_margin, zp, nx, ny, x0, y0, inv_res, escape)) else 1
        k2 = _conflict_depth(p[j], decided, col, margin)
        k3 = _conflict_depth(p[j], proposed, col, margin)
        k4 = dist[j]
        if (k0, k1, k2, k3, k4) < (bk0, bk1, bk2, bk3, bk4):
            best, bk0, bk1, bk2, bk3, bk4 = j, k0, k1, k2, k3, k4
    for a in range(3):
        chosen_p[a] = p[best, a]
    return best, False, bk0 <= 0.0 and bk1 == 0


@dataclass(frozen=True)
class ShieldResult:
    """What :meth:`SafetyShield.filter` returns.

    Attributes:
        actions: ``(n_p, 3)`` the actions to send (the proposal's row where it was safe).
        changed: ``(n_p,)`` bool, whether a UAV's action was replaced.
        safe: ``(n_p,)`` bool, whether the sent action passed every test (False: no candidate did,
            the least unsafe one was sent).
    """

    actions: np.ndarray
    changed: np.ndarray
    safe: np.ndarray


class SafetyShield:
    """The one-step safety filter of the module docstring, for one world.

    Args:
        world: the scenario's world (terrain, area, no-fly boxes, collision box, ``d_TIN``, speeds).
        settings: margins and grids (default :class:`ShieldSettings`).
        accel_limit_mps: ``(n_p,)`` the environment's largest velocity change per axis and step, m/s
            (``max_accel_mps2 x dt``; negative or None: no limit). Not applied at the first step.
        speed_tolerance: the environment's ``speed_tolerance`` (see :class:`envs.relay_env.RelayEnv`).
    """

    def __init__(self, world: World, settings: ShieldSettings | None = None, *,
                 accel_limit_mps: np.ndarray | None = None, speed_tolerance: float = 0.0) -> None:
        self.settings = settings if settings is not None else ShieldSettings()
        s = self.settings
        w = world.arrays
        self._w = w
        self._terrain = world.terrain
        n = w.n_uavs
        lim = np.full(n, -1.0) if accel_limit_mps is None else np.asarray(accel_limit_mps, dtype=np.float64).reshape(n)
        self._lim = lim
        self._tol = float(speed_tolerance)
        # The rules' own arrays (writable copies: numba compiles read-only arrays apart) and margins.
        self._lo = np.array(w.area_lo, dtype=np.float64)
        self._hi = np.array(w.area_hi, dtype=np.float64)
        self._no_fly = np.array(w.no_fly, dtype=np.float64).reshape(-1, 6)
        self._col = np.array(w.collision_box, dtype=np.float64)
        self._d_tin = float(w.d_tin)
        self._margin = float(s.margin_m)
        self._ground_margin = float(s.ground_margin_m)
        self._grid = _heading_grid(s.n_headings, s.horizontal_fractions, s.climb_fractions)
        self._uavs = np.arange(n)
        self._escape = _heading_grid(s.escape_headings, (0.5,), (1.0, 0.0, -1.0))
        self._grid = np.concatenate([self._grid, self._escape])  # the escapes test 2 counts on are candidates too
        self._dirs = np.ascontiguousarray(w.vel_dirs, dtype=np.float64)
        self._grid_args = world.terrain.height_kernel_args()
        self._warm_up()

    def _warm_up(self) -> None:
        """Run both compiled paths once on the starts, so that loading (or compiling) the numba
        kernels is paid here, once per process, and not by the first timed decision."""
        w = self._w
        p = np.array(w.starts, dtype=np.float64)  # a writable copy, as the positions of a real call (numba
        k = np.zeros(1, dtype=np.int64)           # compiles read-only arrays apart)
        self._judge(np.zeros((1, 3)), k, p[:1], np.zeros((1, 3)), True)
        _conflict_depth(p[0], p[:0], self._col, self._margin)
        _select_kernel(self._grid[:2].copy(), np.zeros(3), p[0].copy(), float(w.v_min[0]), float(w.v_max[0]), -1.0,
                       float(self._lim[0]), float(w.alpha_vel), self._dirs, self._tol, float(w.dt_s), self._lo, self._hi,
                       self._no_fly, self._d_tin, self._margin, self._ground_margin, *self._grid_args, self._escape, np.zeros((0, 3)), np.zeros((0, 3)),
                       self._col, np.zeros(3), np.empty(3))

    @classmethod
    def for_env(cls, env: Any, settings: ShieldSettings | None = None) -> "SafetyShield":
        """The shield of a :class:`envs.relay_env.RelayEnv` (or a wrapper of one) for its current
        scenario, with the env's acceleration limit and speed tolerance."""
        u = getattr(env, "unwrapped", env)
        return cls(u.world, settings, accel_limit_mps=u.speed_change_limit_mps, speed_tolerance=u.speed_tolerance)

    # ---- the model --------------------------------------------------------------------------
    def _judge(self, actions: np.ndarray, uav: np.ndarray, positions: np.ndarray, v_prev: np.ndarray,
               first_step: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Rows ``r``: action ``actions[r]`` of UAV ``uav[r]`` from ``positions[r]`` after ``v_prev[r]``
        (all ``(m, 3)``). Returns the applied velocities ``(m, 3)`` m/s, the next positions ``(m, 3)``
        m, and the tests 1 (static) and 2 (recoverable), ``(m,)`` bool each."""
        w = self._w
        m = actions.shape[0]
        v = np.empty((m, 3))
        p1 = np.empty((m, 3))
        static = np.empty(m, dtype=np.bool_)
        rec = np.empty(m, dtype=np.bool_)
        lim_next = self._lim[uav]
        lim = np.full(m, -1.0) if first_step else lim_next
        _judge_kernel(np.ascontiguousarray(actions, dtype=np.float64), np.ascontiguousarray(v_prev, dtype=np.float64),
                      np.ascontiguousarray(positions, dtype=np.float64), w.v_min[uav], w.v_max[uav], lim, lim_next,
                      float(w.alpha_vel), self._dirs, self._tol, float(w.dt_s), self._lo, self._hi, self._no_fly,
                      self._d_tin, self._margin, self._ground_margin, *self._grid_args, self._escape, v, p1, static, rec)
        return v, p1, static, rec

    # ---- the filter -------------------------------------------------------------------------
    def filter(self, positions_m: np.ndarray, v_prev_mps: np.ndarray, actions: np.ndarray, *,
               first_step: bool) -> ShieldResult:
        """The safe actions for one step.

        Args:
            positions_m: ``(n_p, 3)`` the UAVs' positions now, m.
            v_prev_mps: ``(n_p, 3)`` the velocities flown in the last step, m/s (zeros at the start).
            actions: ``(n_p, 3)`` the proposed actions (environment units, ``[-1, 1]``).
            first_step: whether the next step is the episode's first (no acceleration limit).

        Returns:
            :class:`ShieldResult`.
        """
        w = self._w
        n = w.n_uavs
        p = np.asarray(positions_m, dtype=np.float64)
        vp = np.asarray(v_prev_mps, dtype=np.float64)
        a0 = np.asarray(actions, dtype=np.float64)
        for name, x in (("positions_m", p), ("v_prev_mps", vp), ("actions", a0)):
            if x.shape != (n, 3):
                raise ValueError(f"SafetyShield.filter: {name} must be ({n}, 3) for this scenario's {n} UAV(s), "
                                 f"got shape {x.shape}")
        if not np.all(np.isfinite(a0)):
            return ShieldResult(a0.copy(), np.zeros(n, dtype=bool), np.zeros(n, dtype=bool))  # the env reports it
        # The fast path: every proposal at once.
        v0, p1, static0, rec0 = self._judge(a0, self._uavs, p, vp, first_step)
        ok = static0 & rec0
        ok &= ~collision_violation(p1, self._col, self._margin)
        out = a0.copy()
        changed = np.zeros(n, dtype=bool)
        safe = ok.copy()
        if ok.all():
            return ShieldResult(out, changed, safe)
        # The slow path: UAVs in index order, each against the decided ones and the others' proposals.
        nxt = p1.copy()
        blocked = np.zeros(n, dtype=bool)
        for k in range(n):
            if ok[k] and _conflict_depth(nxt[k], nxt[:k], self._col, self._margin) <= 0.0:
                continue
            blocked[k] = self._choose(k, a0, vp, p, v0, first_step, nxt[:k], nxt[k + 1:], nxt, out, changed, safe)
        # The repair: a UAV decided against a later one's proposal may conflict with what that one
        # was then sent (the proposal was replaced), or have found nothing safe only because of the
        # others' proposals. Every UAV in a conflict (and, the first time, every such blocked one)
        # chooses again, in index order, against the others' final next positions, until no conflict is
        # left (at most n rounds).
        for rnd in range(n if n > 1 else 0):
            clash = np.flatnonzero(collision_violation(nxt, self._col, self._margin) | (blocked if rnd == 0 else False))
            if clash.size == 0:
                break
            for k in clash:
                blocked[k] = self._choose(int(k), a0, vp, p, v0, first_step, np.delete(nxt, k, axis=0),
                                          np.empty((0, 3)), nxt, out, changed, safe)
        safe &= ~collision_violation(nxt, self._col, self._margin)  # a UAV the rounds left in a conflict is not safe
        return ShieldResult(out, changed, safe)

    def _choose(self, k: int, a0: np.ndarray, vp: np.ndarray, p: np.ndarray, v0: np.ndarray, first_step: bool,
                decided: np.ndarray, proposed: np.ndarray, nxt: np.ndarray, out: np.ndarray, changed: np.ndarray,
                safe: np.ndarray) -> bool:
        """UAV ``k``'s choice (:func:`_select_kernel`) against the next positions ``decided (j, 3)`` and
        ``proposed (l, 3)``, m; writes its action, flags and next position into ``out``, ``changed``,
        ``safe`` and ``nxt`` (row ``k``); returns whether only the other UAVs made it unsafe."""
        w = self._w
        cand = np.concatenate([a0[k:k + 1], self._grid])
        chosen = np.empty(3)
        j, is_safe, is_blocked = _select_kernel(
            cand, vp[k], p[k], float(w.v_min[k]), float(w.v_max[k]), -1.0 if first_step else float(self._lim[k]),
            float(self._lim[k]), float(w.alpha_vel), self._dirs, self._tol, float(w.dt_s), self._lo, self._hi,
            self._no_fly, self._d_tin, self._margin, self._ground_margin, *self._grid_args, self._escape, np.ascontiguousarray(decided),
            np.ascontiguousarray(proposed), self._col, np.ascontiguousarray(v0[k]), chosen)
        safe[k] = bool(is_safe)
        out[k] = cand[j]
        changed[k] = j != 0
        nxt[k] = chosen
        return bool(is_blocked)


class ShieldedPolicy:
    """Any policy with the ``reset(env)`` / ``act(observations, infos)`` protocol, its actions
    passed through a :class:`SafetyShield` built for the env at every ``reset``. It reads the
    state from the ParallelEnv's infos (``positions_m``, ``velocities_mps``, ``step``), as
    :func:`baselines.heuristics.run_episode` passes them.

    Attributes:
        inner: the wrapped policy. settings: the shield's settings.
        n_changed: UAV-steps whose action the shield replaced in the current episode.
        n_unsafe: UAV-steps at which no candidate passed every test.
    """

    def __init__(self, inner: Any, settings: ShieldSettings | None = None) -> None:
        self.inner = inner
        self.settings = settings
        self.shield: SafetyShield | None = None
        self._agents: list[str] = []
        self.n_changed = 0
        self.n_unsafe = 0

    def reset(self, env: Any) -> None:
        self.inner.reset(env)
        self.shield = SafetyShield.for_env(env, self.settings)
        self._agents = list(getattr(env, "unwrapped", env).possible_agents)
        self.n_changed = self.n_unsafe = 0

    def act(self, observations: Mapping[str, np.ndarray], infos: Mapping[str, Any]) -> dict[str, np.ndarray]:
        if self.shield is None:
            raise RuntimeError("ShieldedPolicy.act before reset(env)")
        proposed = self.inner.act(observations, infos)
        info = infos[self._agents[0]]
        a = np.stack([np.asarray(proposed[name], dtype=np.float64).reshape(3) for name in self._agents])
        res = self.shield.filter(info["positions_m"], info["velocities_mps"], a, first_step=int(info["step"]) == 0)
        self.n_changed += int(np.count_nonzero(res.changed))
        self.n_unsafe += int(np.count_nonzero(~res.safe))
        return {name: (res.actions[k] if res.changed[k] else proposed[name]) for k, name in enumerate(self._agents)}
