"""The trajectory scorer: a trajectory in, every term of the paper's objective and every violation out.

:func:`score` is used by the environment's tests, the planner, the heuristics and the learning
code, so that all of them are measured by the same rules. Those rules (proxy chain, area, no-fly,
collision, ground, crash, speed set) live in :mod:`envs.mission.rules` and what a step is charged
for them in :mod:`envs.mission.charges`; the environment applies both on each step and
:func:`score` to every step of a trajectory, so that the rewards of an episode add up to
``-(score.J(link_mode) + score.penalty_total)`` of its trajectory. The rules are judged at the arrival positions ``p_1..p_T`` (as the MILP constrains
``i = 1..N``).

Objective (45): drag (3), acceleration (9), gravity (12) and chain (30) via :mod:`envs.mission.cost`, once
with the chain judged by ITM (``J_itm``: every directed hop ``L_pqi <= L_max_pqi``, eq. (47),
:class:`envs.radio.link.LinkModel`) and once by the MILP's own distance proxy (``J_proxy``: hop
``(p, q)`` up iff ``polyhedral_norm(p_p - p_q; D_con) <= R_pqi``, eqs. (21)-(29)). Drag,
acceleration and gravity are the same in both.

Penalties (environment only, not part of J): ``scenario.penalties`` weights per UAV per step for
area, no-fly, collision and ground; a crash carries no weight of its own (it is a ground violation,
and by default ends the episode: ``penalties.terminate_on``). An episode that ends early (the
trajectory stops at its termination step ``t < N``) is charged ``gamma_chain (N - t)``
(``early_end``: the chain is down for the rest of the horizon), so that crashing never pays
(``penalties.early_end_chain``, on by default).

Gravity with ``gravity_sign = "paper"`` charges ``g (z_0 - z_{N-1})``: the move into the last step
``N`` is free. For a trajectory that stopped before the horizon (an episode that terminated) no
move is the last one, so :func:`score` charges every move (the environment does the same).

Receding-horizon windows: ``score(..., step_offset=i0, v_prev_mps=v)`` scores a trajectory that
starts at mission step ``i0`` (``p_{i0}``, flown into with velocity ``v``) and covers mission steps
``i0 + 1 .. i0 + T``, exactly as the environment charges those steps when it continues an episode
from that state: the acceleration ``v -> v_0`` is charged at the window's first step, the radii are
those of mission steps ``i0 + 1 .. i0 + T``, only the mission's move into step ``N`` is free under
``"paper"``, and an early end is charged ``gamma_chain (N - i0 - T)``. So the costs of consecutive
windows add up to those of the whole trajectory. Every per-step array of :class:`Score` is
window-relative (row ``k`` is mission step ``i0 + k + 1``; ``terminated_at`` counts from the
window's start), with :attr:`Score.step_offset` and the ``*_step`` properties for mission steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from envs.mission.charges import StepCharges, step_charges
from envs.mission.cost import CostTerms, GravitySign
from envs.mission.rules import VIOLATIONS, chain_rules, resolve_r_con, speed_feasible
from envs.mission.world import World, as_world

if TYPE_CHECKING:  # pragma: no cover
    from envs.mission.trajectory import Trajectory
    from envs.scenario.model import Scenario

__all__ = [
    # the scorer (this module)
    "LinkMode",
    "Score",
    "score",
    "check_starts",
    "score_trajectory",
]

LinkMode = Literal["itm", "proxy"]
"""How a chain is judged: ``"itm"`` (the link budget, eq. 47) or ``"proxy"`` (the MILP's radii)."""


# --------------------------------------------------------------------------------------------
# Score
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Score:
    """The evaluation of one trajectory or window of ``T`` steps.

    Every per-step array and step count is **window-relative**: row ``k`` (``0..T-1``) is the
    arrival ``p_{k+1}`` of the trajectory, i.e. mission step ``step_offset + k + 1``
    (:attr:`mission_steps`); for a whole trajectory (``step_offset = 0``) row ``i - 1`` is step ``i``.

    Attributes:
        n_steps: ``T``, the trajectory's steps. horizon_steps: the mission's ``N``.
        step_offset: ``i0``, the mission step of the trajectory's first position (0 for a
            trajectory from the mission's start).
        costs_itm / costs_proxy: the J terms (45) with the chain judged by ITM / by the proxy.
        per_step_itm / per_step_proxy: :func:`envs.mission.cost.step_costs` of each, ``(T,)`` per term.
        chain_up_itm / chain_up_proxy: ``(T,)`` bool; hop_up_itm / hop_up_proxy ``(T, n_hops)``.
        loss_db, margin_db, itm_warnings: ``(T, n_hops)`` ITM loss, ``L_max - L``, warning words.
        l_max_db: ``(n_hops,)`` budgets (47). min_margin_db: ``(n_hops,)`` worst margin per hop.
        proxy_norm_m, r_con_m: ``(T, n_hops)`` polyhedral hop length and radius.
        violations: ``(T, n_p)`` bool per kind of :data:`VIOLATIONS`; violation_counts: their sums.
        clearance_m: ``(T, n_p)`` real-terrain clearance ``z - h(x, y)`` (no TIN).
        penalties: weight x count per penalised kind; penalty_total their sum.
        terminated_at: first step ``k`` of the trajectory (``1..T``, window-relative) at which a
            ``terminate_on`` kind occurs (None if never); mission step: :attr:`terminated_at_step`.
        penalties["early_end"]: ``gamma_chain (N - i0 - T)`` if the trajectory ends at its
            termination before the mission's end (the environment's charge), else 0.
        speed_infeasible: ``(T, n_p)`` velocities outside the MILP's speed set (not penalised;
            never set for an environment episode).
    """

    scenario_name: str
    n_steps: int
    horizon_steps: int
    gravity_sign: str
    costs_itm: CostTerms
    costs_proxy: CostTerms
    per_step_itm: dict[str, np.ndarray]
    per_step_proxy: dict[str, np.ndarray]
    chain_up_itm: np.ndarray
    chain_up_proxy: np.ndarray
    hop_up_itm: np.ndarray
    hop_up_proxy: np.ndarray
    loss_db: np.ndarray
    l_max_db: np.ndarray
    margin_db: np.ndarray
    min_margin_db: np.ndarray
    itm_warnings: np.ndarray
    proxy_norm_m: np.ndarray
    r_con_m: np.ndarray
    violations: dict[str, np.ndarray]
    violation_counts: dict[str, int]
    clearance_m: np.ndarray
    penalty_weights: dict[str, float]
    penalties: dict[str, float]
    penalty_total: float
    terminate_on: tuple[str, ...]
    terminated_at: int | None
    speed_infeasible: np.ndarray = field(repr=False)
    step_offset: int = 0

    @property
    def complete(self) -> bool:
        """Whether the trajectory covers the whole mission, steps ``1..N`` (never for a window
        with ``step_offset > 0``; see :attr:`reaches_end`)."""
        return self.n_steps == self.horizon_steps

    @property
    def reaches_end(self) -> bool:
        """Whether the trajectory ends at the mission's last step ``N`` (``step_offset + T = N``)."""
        return self.step_offset + self.n_steps == self.horizon_steps

    @property
    def mission_steps(self) -> np.ndarray:
        """``(T,)`` the mission step of each row of the per-step arrays: ``i0 + 1 .. i0 + T``."""
        return np.arange(self.step_offset + 1, self.step_offset + self.n_steps + 1)

    @property
    def terminated_at_step(self) -> int | None:
        """:attr:`terminated_at` as a mission step (``step_offset + terminated_at``), None if never."""
        return None if self.terminated_at is None else self.step_offset + self.terminated_at

    @property
    def J_itm(self) -> float:
        """J (45) with the chain judged by ITM."""
        return self.costs_itm.total

    @property
    def J_proxy(self) -> float:
        """J (45) with the chain judged by the MILP's distance proxy."""
        return self.costs_proxy.total

    def J(self, link_mode: LinkMode = "itm") -> float:
        """J in a link mode (``"itm"`` or ``"proxy"``)."""
        return self.costs(link_mode).total

    def costs(self, link_mode: LinkMode = "itm") -> CostTerms:
        if link_mode == "itm":
            return self.costs_itm
        if link_mode == "proxy":
            return self.costs_proxy
        raise ValueError(f"link_mode must be 'itm' or 'proxy', got {link_mode!r}")

    def episode_return(self, link_mode: LinkMode = "itm") -> float:
        """What the environment's team reward sums to over this trajectory: ``-(J + penalties)``."""
        return -(self.J(link_mode) + self.penalty_total)

    @property
    def steps_chain_up_itm(self) -> int:
        return int(np.count_nonzero(self.chain_up_itm))

    @property
    def steps_chain_up_proxy(self) -> int:
        return int(np.count_nonzero(self.chain_up_proxy))

    @property
    def min_clearance_m(self) -> float:
        return float(np.min(self.clearance_m)) if self.clearance_m.size else math.inf

    def to_dict(self, per_step: bool = False) -> dict[str, Any]:
        """Plain data (JSON-ready). ``per_step`` adds the per-step arrays as lists."""
        d: dict[str, Any] = {
            "scenario": self.scenario_name,
            "n_steps": self.n_steps,
            "horizon_steps": self.horizon_steps,
            "step_offset": self.step_offset,
            "complete": self.complete,
            "reaches_end": self.reaches_end,
            "gravity_sign": self.gravity_sign,
            "J_itm": self.J_itm,
            "J_proxy": self.J_proxy,
            "costs_itm": self.costs_itm.as_dict(),
            "costs_proxy": self.costs_proxy.as_dict(),
            "steps_chain_up_itm": self.steps_chain_up_itm,
            "steps_chain_up_proxy": self.steps_chain_up_proxy,
            "l_max_db": self.l_max_db.tolist(),
            "min_margin_db": self.min_margin_db.tolist(),
            "n_itm_warnings": int(np.count_nonzero(self.itm_warnings)),
            "violation_counts": dict(self.violation_counts),
            "penalty_weights": dict(self.penalty_weights),
            "penalties": dict(self.penalties),
            "penalty_total": self.penalty_total,
            "terminate_on": list(self.terminate_on),
            "terminated_at": self.terminated_at,
            "terminated_at_step": self.terminated_at_step,
            "min_clearance_m": self.min_clearance_m,
            "n_speed_infeasible": int(np.count_nonzero(self.speed_infeasible)),
            "return_itm": self.episode_return("itm"),
            "return_proxy": self.episode_return("proxy"),
        }
        if per_step:
            d["per_step"] = {
                "chain_up_itm": self.chain_up_itm.tolist(),
                "chain_up_proxy": self.chain_up_proxy.tolist(),
                "margin_db": self.margin_db.tolist(),
                "loss_db": self.loss_db.tolist(),
                "proxy_norm_m": self.proxy_norm_m.tolist(),
                "r_con_m": self.r_con_m.tolist(),
                "clearance_m": self.clearance_m.tolist(),
                "costs_itm": {k: v.tolist() for k, v in self.per_step_itm.items()},
                "costs_proxy": {k: v.tolist() for k, v in self.per_step_proxy.items()},
                "violations": {k: v.tolist() for k, v in self.violations.items()},
            }
        return d


def check_starts(scenario: "Scenario", p0: np.ndarray, step_offset: int, tol_m: float | None) -> None:
    """Refuse a trajectory from mission step 0 (``step_offset == 0``) whose first positions ``p0``
    ``(n_p, 3)`` differ from ``scenario.starts_m`` by more than ``tol_m`` metres (None: no check).

    Raises:
        ValueError: naming the UAV and both positions.
    """
    if tol_m is None or step_offset != 0:
        return
    off = np.max(np.abs(np.asarray(p0, dtype=np.float64) - scenario.starts_m), axis=1)
    if np.any(off > tol_m):
        k = int(np.argmax(off))
        raise ValueError(
            f"positions_m[0] is not the scenario's start: UAV {k} starts at {tuple(np.round(p0[k], 3))}, the "
            f"scenario at {tuple(scenario.starts_m[k])} (pass start_tol_m=None for randomised starts)"
        )


def score(
    scenario: "Scenario | World",
    positions_m: np.ndarray,
    velocities_mps: np.ndarray,
    *,
    link_model: Any = None,
    r_con_m: Any = None,
    gravity_sign: GravitySign | None = None,
    terminate_on: tuple[str, ...] | None = None,
    dynamics_tol_m: float | None = 1e-3,
    step_offset: int = 0,
    v_prev_mps: np.ndarray | None = None,
    start_tol_m: float | None = 1e-6,
) -> Score:
    """Score a trajectory, or a receding-horizon window of one, by every rule of the benchmark.

    A window (``step_offset = i0 > 0``) is scored as the environment charges mission steps
    ``i0 + 1 .. i0 + T`` when it continues an episode from ``p_{i0}`` with previous velocity
    ``v_prev_mps`` (see the module docstring): its costs plus those of the trajectory up to ``i0``
    are the costs of the whole trajectory.

    Args:
        scenario: the scenario flown, or its :class:`~envs.mission.world.World` (pass the world
            when scoring many trajectories of one scenario: it is built once).
        positions_m: ``(T+1, n_p, 3)`` positions ``p_0..p_T``, metres; ``p_0`` is at mission step
            ``step_offset`` (``1 <= T <= N - step_offset``).
        velocities_mps: ``(T, n_p, 3)`` velocities ``v_0..v_{T-1}``, m/s.
        link_model: an object with ``evaluate(nodes (T, n_nodes, 3)) -> LinkReport`` and
            ``l_max_db``; default the world's :attr:`~envs.mission.world.World.link_model`.
        r_con_m: the proxy radii, metres (see :func:`resolve_r_con`): a scalar, ``(n_hops,)``,
            the whole mission's ``(n_hops, N)`` (the window's columns ``i0 .. i0 + T - 1`` are
            used) or the window's ``(n_hops, T)``; default ``milp.r_con_init_m``.
        gravity_sign: ``"climb"`` or ``"paper"``; default ``milp.gravity_sign``. Under ``"paper"``
            only the mission's move into step ``N`` is free (the window's last move only if
            ``i0 + T = N``).
        terminate_on: kinds that would end an episode (for ``terminated_at``); default
            ``penalties.terminate_on``.
        dynamics_tol_m: reject a trajectory whose positions and velocities break eq. (2) by more
            than this (metres); None skips the check.
        step_offset: ``i0``, the mission step of ``positions_m[0]`` (an int in ``0..N-1``).
        v_prev_mps: ``(n_p, 3)`` the velocity flown into ``p_0`` (``v_{i0 - 1}``), m/s. When given,
            the acceleration (9) also charges ``r_acc . |v_0 - v_prev|``, at the first step (row 0
            of ``per_step_*["acceleration"]``), as the environment does mid-episode and as the
            MILP's ``v_prev`` option does. None: no charge for the first step (the environment at
            mission step 0, whose previous velocity is zero and not charged; for a window with
            ``i0 > 0`` the step into it is then left out).
        start_tol_m: reject a trajectory from mission step 0 whose ``p_0`` lies farther than this
            (metres, any axis) from the scenario's starts; None accepts any start (an episode
            with randomised starts).

    Raises:
        ValueError: wrong shapes, non-finite values, ``step_offset`` not an int in ``0..N-1``,
            ``T`` outside ``1..N - step_offset``, a ``v_prev_mps`` that is not a finite
            ``(n_p, 3)`` array, radii of another shape, or positions that do not follow eq. (2)
            from the velocities.
    """
    world = as_world(scenario)
    arr = world.arrays
    inp = _checked_inputs(arr, positions_m, velocities_mps, step_offset, v_prev_mps, dynamics_tol_m, gravity_sign,
                          terminate_on)
    check_starts(world.scenario, inp.positions_m[0], inp.step_offset, start_tol_m)
    arrived = inp.positions_m[1:]
    itm = _itm_links(world, link_model, arr.nodes(arrived))
    r_steps, rules = _proxy_links_and_rules(arr, arrived, r_con_m, inp.step_offset)
    charge = {
        mode: step_charges(arr, inp.positions_m, inp.velocities_mps, chain, rules["violation_flags"],
                           step_offset=inp.step_offset, v_prev_mps=inp.v_prev_mps, gravity_sign=inp.gravity_sign,
                           terminate_on=inp.terminate_on)
        for mode, chain in (("itm", itm["chain_up"]), ("proxy", rules["chain_up_proxy"]))
    }
    return _assemble(world.scenario.name, arr, inp, itm, r_steps, rules, charge["itm"], charge["proxy"])


@dataclass(frozen=True)
class _Inputs:
    """The checked arguments of :func:`score` (float64 arrays; defaults filled in)."""

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    step_offset: int
    v_prev_mps: np.ndarray | None
    gravity_sign: GravitySign
    terminate_on: tuple[str, ...]


def _checked_inputs(arr, positions_m, velocities_mps, step_offset, v_prev_mps, dynamics_tol_m, gravity_sign,
                    terminate_on) -> _Inputs:
    """Step 1 of :func:`score`: shapes, finiteness, the window, eq. (2), the gravity sign and the
    terminating kinds (see :func:`score` for what raises)."""
    p = np.asarray(positions_m, dtype=np.float64)
    v = np.asarray(velocities_mps, dtype=np.float64)
    n, big_n = arr.n_uavs, arr.n_steps
    if isinstance(step_offset, bool) or not isinstance(step_offset, (int, np.integer)):
        raise ValueError(f"step_offset must be an int (the mission step of positions_m[0]), got {step_offset!r}")
    i0 = int(step_offset)
    if not 0 <= i0 < big_n:
        raise ValueError(f"step_offset must be in 0..N-1 = 0..{big_n - 1}, got {i0}")
    if v.ndim != 3 or v.shape[1:] != (n, 3) or p.shape != (v.shape[0] + 1, n, 3):
        raise ValueError(
            f"positions_m must be (T+1, {n}, 3) and velocities_mps (T, {n}, 3) for this scenario's {n} UAV(s), "
            f"got {p.shape} and {v.shape}"
        )
    t = v.shape[0]
    if not 1 <= t <= big_n - i0:
        if i0 == 0:
            raise ValueError(f"the trajectory has {t} steps; it must have 1..N = {big_n}")
        raise ValueError(
            f"the trajectory has {t} steps; from step_offset = {i0} it must have 1..N - step_offset = "
            f"{big_n - i0} (N = {big_n})"
        )
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(v))):
        raise ValueError("positions_m and velocities_mps must be finite")
    vp = None
    if v_prev_mps is not None:
        vp = np.asarray(v_prev_mps, dtype=np.float64)
        if vp.shape != (n, 3) or not np.all(np.isfinite(vp)):
            raise ValueError(f"v_prev_mps must be a finite ({n}, 3) array or None, got shape {vp.shape}")
    if dynamics_tol_m is not None:
        resid = float(np.max(np.abs(p[1:] - p[:-1] - arr.dt_s * v)))
        if resid > dynamics_tol_m:
            raise ValueError(
                f"positions do not follow eq. (2) p[i+1] = p[i] + dt v[i] (dt = {arr.dt_s} s): max residual {resid:.3g} m"
            )
    sign: GravitySign = arr.gravity_sign if gravity_sign is None else gravity_sign
    if sign not in ("climb", "paper"):
        raise ValueError(f"gravity_sign must be 'climb' or 'paper', got {sign!r}")
    stop = arr.terminate_on if terminate_on is None else tuple(terminate_on)
    unknown = set(stop) - set(VIOLATIONS)
    if unknown:
        raise ValueError(f"terminate_on: unknown kind(s) {sorted(unknown)}; choose from {VIOLATIONS}")
    return _Inputs(p, v, i0, vp, sign, stop)


def _itm_links(world: World, link_model: Any, nodes: np.ndarray) -> dict[str, np.ndarray]:
    """Step 2 of :func:`score`: ITM on every directed hop of every step, in one call.

    ``nodes``: ``(T, n_nodes, 3)``. Returns ``loss_db``, ``margin_db``, ``hop_up``, ``warnings``
    ``(T, n_hops)``, ``l_max_db`` ``(n_hops,)`` and ``chain_up`` ``(T,)``.
    """
    t, n_hops = nodes.shape[0], world.arrays.n_hops
    rep = (world.link_model if link_model is None else link_model).evaluate(nodes)
    return {
        "loss_db": np.asarray(rep.loss_db, dtype=np.float64).reshape(t, n_hops),
        "l_max_db": np.asarray(rep.l_max_db, dtype=np.float64).reshape(n_hops),
        "margin_db": np.asarray(rep.margin_db, dtype=np.float64).reshape(t, n_hops),
        "hop_up": np.asarray(rep.hop_up, dtype=bool).reshape(t, n_hops),
        "chain_up": np.asarray(rep.chain_up, dtype=bool).reshape(t),
        "warnings": np.asarray(rep.warnings, dtype=np.int64).reshape(t, n_hops),
    }


def _proxy_links_and_rules(arr, arrived: np.ndarray, r_con_m: Any, i0: int) -> tuple[np.ndarray, dict[str, Any]]:
    """Step 3 of :func:`score`: the window's radii ``(T, n_hops)`` (row ``k``: mission step
    ``i0 + k + 1``) and :func:`~envs.mission.rules.chain_rules` at the arrivals ``(T, n_p, 3)``:
    the MILP's proxy links and every violation, over the real terrain."""
    t = arrived.shape[0]
    r_win = resolve_r_con(r_con_m, arr.n_hops, arr.n_steps, arr.r_con_default, step_offset=i0, window_steps=t)
    r_steps = np.ascontiguousarray(r_win.T)
    ground = arr.terrain.height(arrived[..., 0], arrived[..., 1])
    return r_steps, chain_rules(arrived, ground, arr, r_steps)


def _assemble(name: str, arr, inp: _Inputs, itm: dict[str, np.ndarray], r_steps: np.ndarray, rules: dict[str, Any],
              charge_itm: StepCharges, charge_proxy: StepCharges) -> Score:
    """Last step of :func:`score`: the :class:`Score` of the parts (the penalties, the same under
    both charges, are taken from the ITM one)."""
    return Score(
        scenario_name=name,
        n_steps=inp.velocities_mps.shape[0],
        horizon_steps=arr.n_steps,
        gravity_sign=inp.gravity_sign,
        costs_itm=charge_itm.cost_terms,
        costs_proxy=charge_proxy.cost_terms,
        per_step_itm=charge_itm.costs,
        per_step_proxy=charge_proxy.costs,
        chain_up_itm=itm["chain_up"],
        chain_up_proxy=rules["chain_up_proxy"],
        hop_up_itm=itm["hop_up"],
        hop_up_proxy=rules["hop_up_proxy"],
        loss_db=itm["loss_db"],
        l_max_db=itm["l_max_db"],
        margin_db=itm["margin_db"],
        min_margin_db=np.min(itm["margin_db"], axis=0),
        itm_warnings=itm["warnings"],
        proxy_norm_m=rules["proxy_norm_m"],
        r_con_m=r_steps,
        violations=rules["violations"],
        violation_counts={k: int(c.sum()) for k, c in charge_itm.violation_counts.items()},
        clearance_m=rules["clearance_m"],
        penalty_weights=dict(charge_itm.penalty_weights),
        penalties=charge_itm.penalties,
        penalty_total=charge_itm.penalty_total,
        terminate_on=inp.terminate_on,
        terminated_at=charge_itm.terminated_at,
        speed_infeasible=~speed_feasible(inp.velocities_mps, arr.v_min, arr.v_max, arr.alpha_vel, arr.vel_dirs),
        step_offset=inp.step_offset,
    )


def score_trajectory(scenario: "Scenario | World", trajectory: "Trajectory", **kwargs: Any) -> Score:
    """:func:`score` of a :class:`envs.mission.trajectory.Trajectory`."""
    world = as_world(scenario)
    dt_s = float(world.scenario.time.dt_s)
    if abs(trajectory.dt_s - dt_s) > 1e-12:
        raise ValueError(f"trajectory dt_s = {trajectory.dt_s} s differs from the scenario's {dt_s} s")
    return score(world, trajectory.positions_m, trajectory.velocities_mps, **kwargs)
