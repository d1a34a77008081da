"""Expert policies built on the reference planner: labels for a state, and whole expert episodes.

Two experts share one small interface (:class:`Expert`):

- :class:`FullHorizonExpert`: Algorithm 3 (:func:`baselines.planner.plan`) on the whole mission,
  or from a mid-mission state on the rest of it (:func:`baselines.planner.replan` without a
  horizon). One label covers every remaining step.
- :class:`RecedingHorizonExpert`: from any state, :func:`baselines.planner.replan` on a window of
  ``horizon_steps`` steps, of which the first ``execute_steps`` are taken; then plan again from
  where they lead. It is the fast expert that labels the states a learner visits (DAgger).

``label(world, state)`` plans from one :class:`ExpertState` (positions, the velocity flown into
them, the mission step; :meth:`ExpertState.from_info` reads it from a :class:`envs.relay_env.RelayEnv`
info) and returns a :class:`Label`: the velocities and actions of the next steps, the window's
plan and the wall time it took. ``episode(world)`` (:func:`rollout`) runs an expert from the
mission start to its end by chaining labels and returns an :class:`ExpertRollout` (the flown plan, its radii, one record
per label, the expert's status). The velocities of a plan are already those the environment
applies (the planner projects them onto the speed set as the environment does), so replaying the
rollout's actions in the environment reproduces its positions to rounding.

Radii. The receding-horizon expert can carry the radii ``R_pqi`` of each window's plan over to
the next window (``carry_radii``): where ITM failed a hop in one window, the next window does not
start again from ``R_init`` at the steps both cover. :attr:`ExpertRollout.r_con_m` holds, for
every flown step, the radius the plan that flew it was solved with (what the proxy judged).

Errors. A window for which the planner returns no plan raises :class:`ExpertError` naming the
mission step and the planner's reason; a plan that is not converged is not an error but counted in
the status (:class:`ExpertStatus`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np
from pydantic import Field, model_validator

from baselines.plan import Plan
from baselines.planner import NoPlanError, PlannerSettings, load_planner_settings, replan
from envs.core.chain import n_directed_hops
from envs.core.spec import SpecModel
from envs.mission.world import World

__all__ = [
    "ExpertError",
    "ExpertConfig",
    "ExpertState",
    "Label",
    "LabelRecord",
    "ExpertStatus",
    "ExpertRollout",
    "Expert",
    "FullHorizonExpert",
    "RecedingHorizonExpert",
    "make_expert",
    "rollout",
]

ExpertKind = Literal["full_horizon", "receding_horizon"]


class ExpertError(RuntimeError):
    """The expert could not produce an action (the planner returned no plan).

    Attributes:
        step: the mission step it was asked to plan from.
    """

    def __init__(self, message: str, step: int):
        super().__init__(message)
        self.step = step


class ExpertConfig(SpecModel):
    """Which expert and its settings (the ``expert:`` block of a demonstrations config).

    Attributes:
        kind: ``full_horizon`` or ``receding_horizon``.
        planner: planner settings YAML (relative paths are resolved by the caller); None: the
            repository's ``configs/planner.yaml``.
        planner_overrides: planner settings that replace those of the file (validated by
            :class:`baselines.planner.PlannerSettings`).
        horizon_steps: receding horizon: steps planned per window.
        execute_steps: receding horizon: steps taken from each window (``<= horizon_steps``).
        carry_radii: receding horizon: start each window from the radii of the previous one.
    """

    kind: ExpertKind = "receding_horizon"
    planner: str | None = None
    planner_overrides: dict[str, Any] = Field(default_factory=dict)
    horizon_steps: int = Field(10, ge=1, le=10000)
    execute_steps: int = Field(1, ge=1, le=10000)
    carry_radii: bool = True

    @model_validator(mode="after")
    def _check(self) -> "ExpertConfig":
        if self.execute_steps > self.horizon_steps:
            raise ValueError(f"execute_steps ({self.execute_steps}) must not exceed horizon_steps ({self.horizon_steps})")
        return self

    def planner_settings(self, base_dir: str | Path | None = None) -> PlannerSettings:
        """The planner settings in force: the file (relative to ``base_dir``) with the overrides.

        Raises:
            baselines.planner.PlannerConfigError: unreadable file, unknown or invalid setting.
        """
        path = None
        if self.planner is not None:
            path = Path(self.planner)
            if not path.is_absolute() and base_dir is not None:
                path = Path(base_dir) / path
        return load_planner_settings(path).with_overrides(**self.planner_overrides)


@dataclass(frozen=True)
class ExpertState:
    """Where the UAVs are: what an expert plans from.

    Attributes:
        positions_m: ``(n_p, 3)`` positions at mission step ``step``, metres (local ENU).
        v_prev_mps: ``(n_p, 3)`` the velocity flown into them (``v_{step-1}``, m/s); None at the
            mission start (no acceleration charge for the first step, as in the environment).
        step: mission step index ``i`` (0 = start).
    """

    positions_m: np.ndarray
    v_prev_mps: np.ndarray | None
    step: int

    @classmethod
    def from_info(cls, info: dict[str, Any]) -> "ExpertState":
        """The state of a :class:`envs.relay_env.RelayEnv` info dict (any agent's)."""
        step = int(info["step"])
        v = None if step == 0 else np.array(info["velocities_mps"], dtype=np.float64)
        return cls(np.array(info["positions_m"], dtype=np.float64), v, step)

    def as_tuple(self) -> tuple[np.ndarray, np.ndarray | None, int]:
        """``(positions, v_prev, step)``, the planner's ``start_state``."""
        return (self.positions_m, self.v_prev_mps, self.step)


@dataclass(frozen=True)
class LabelRecord:
    """The facts of one label (no arrays): what the status and the dataset keep.

    Attributes:
        step: mission step planned from. n_steps: steps taken from the plan. window_steps: steps
            the plan covers. iterations: MILP solves. termination, converged: the planner's.
        gap: the selected solve's relative gap (None unknown). time_limit_hit: some solve of
            this label stopped at its time limit. seconds: wall time of the planner call, s.
    """

    step: int
    n_steps: int
    window_steps: int
    iterations: int
    termination: str
    converged: bool
    gap: float | None
    time_limit_hit: bool
    seconds: float


@dataclass(frozen=True)
class Label:
    """An expert's answer for one state.

    Attributes:
        state: the state labelled.
        velocities_mps: ``(k, n_p, 3)`` the velocities of the next ``k`` steps (those the
            environment applies), m/s.
        actions: ``(k, n_p, 3)`` float64 environment actions ``v / V_max`` (in ``[-1, 1]``);
            ``actions[0]`` is the label of ``state`` for imitation.
        plan: the window's plan (covering ``record.window_steps >= k`` steps).
        record: the facts (iterations, status, seconds).
    """

    state: ExpertState
    velocities_mps: np.ndarray
    actions: np.ndarray
    plan: Plan
    record: LabelRecord

    @property
    def action(self) -> np.ndarray:
        """``(n_p, 3)``: the action for ``state``."""
        return self.actions[0]


@dataclass(frozen=True)
class ExpertStatus:
    """How an expert episode went (every label's planner outcome combined).

    Attributes:
        status: ``converged`` (every label's planner converged) or ``not_converged``.
        termination: ``converged``, else the first non-converged label's planner termination
            (``radius_exhausted``, ``iteration_cap``, ``time_budget``, ``solver_failure``).
        iterations: MILP solves over all labels. labels: planner calls.
        max_gap: the largest relative gap of a selected solve (None if none known).
        time_limit_hit: some solve stopped at its time limit (results may then vary between runs).
        budget_hit: some label stopped at its iteration cap or time budget.
    """

    status: Literal["converged", "not_converged"]
    termination: str
    iterations: int
    labels: int
    max_gap: float | None
    time_limit_hit: bool
    budget_hit: bool

    @classmethod
    def of(cls, records: list[LabelRecord]) -> "ExpertStatus":
        bad = [r for r in records if not r.converged]
        gaps = [r.gap for r in records if r.gap is not None and math.isfinite(r.gap)]
        return cls(
            status="not_converged" if bad else "converged",
            termination=bad[0].termination if bad else "converged",
            iterations=sum(r.iterations for r in records),
            labels=len(records),
            max_gap=max(gaps) if gaps else None,
            time_limit_hit=any(r.time_limit_hit for r in records),
            budget_hit=any(r.termination in ("iteration_cap", "time_budget") for r in records),
        )

    def as_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass
class ExpertRollout:
    """An expert's episode from the mission start (``N`` steps, ``n_p`` UAVs, ``H`` directed hops).

    Attributes:
        positions_m: ``(N+1, n_p, 3)``; velocities_mps, actions: ``(N, n_p, 3)`` (actions float64
            ``v / V_max``).
        r_con_m: ``(H, N)`` the radius each step was planned with, metres.
        b_con: ``(H, N)`` int8 the MILP's hop binaries; b_chain: ``(N,)`` int8 its chain claims;
            hop_up_itm: ``(H, N)`` ITM verdicts; margin_db: ``(H, N)`` ITM margins, dB
            (each step's from the plan that flew it).
        labels: one record per label. plans: the labels' plans. status: the combined status.
        seconds: wall time of the whole rollout, s.
    """

    positions_m: np.ndarray
    velocities_mps: np.ndarray
    actions: np.ndarray
    r_con_m: np.ndarray
    b_con: np.ndarray
    b_chain: np.ndarray
    hop_up_itm: np.ndarray
    margin_db: np.ndarray
    labels: list[LabelRecord]
    plans: list[Plan] = field(repr=False)
    status: ExpertStatus
    seconds: float


@runtime_checkable
class Expert(Protocol):
    """What every expert offers (see the module docstring)."""

    kind: str
    settings: PlannerSettings

    def label(self, world: World, state: ExpertState, r_con_m: np.ndarray | None = None) -> Label:
        """Plan from ``state``; ``r_con_m`` optional ``(H, N)`` mission radii to start from."""
        ...

    def episode(self, world: World) -> "ExpertRollout":
        """The expert's whole episode from the mission start (:func:`rollout`)."""
        ...


class _PlannerExpert:
    """Shared part of the two experts: one planner call from a state, turned into a label."""

    kind = "planner"

    def __init__(self, settings: PlannerSettings | None = None) -> None:
        self.settings = settings if settings is not None else PlannerSettings()

    def _window(self, world: World, state: ExpertState) -> tuple[int | None, int]:  # pragma: no cover - abstract
        raise NotImplementedError

    def label(self, world: World, state: ExpertState, r_con_m: np.ndarray | None = None) -> Label:
        """Plan from ``state`` (see :class:`Expert`).

        Raises:
            ExpertError: the planner returned no plan, or ``state.step`` is not before the end.
        """
        n_total = world.scenario.n_steps
        if not 0 <= state.step < n_total:
            raise ExpertError(f"step {state.step} is not a mission step before the end (N = {n_total})", state.step)
        horizon, take = self._window(world, state)
        t0 = time.perf_counter()
        try:
            p = replan(world, state.as_tuple(), horizon_steps=horizon, settings=self.settings, r_con_m=r_con_m)
        except NoPlanError as exc:
            raise ExpertError(f"no plan from mission step {state.step}: {exc}", state.step) from None
        seconds = time.perf_counter() - t0
        take = min(take, p.n_steps)
        vel = np.array(p.velocities_mps[:take], dtype=np.float64)
        vmax = world.scenario.uav_array("v_max_mps")
        act = np.clip(vel / vmax[None, :, None], -1.0, 1.0)
        gap = p.solver.get("gap")
        rec = LabelRecord(
            step=state.step,
            n_steps=take,
            window_steps=p.n_steps,
            iterations=p.n_iterations,
            termination=p.termination,
            converged=bool(p.converged),
            gap=None if gap is None else float(gap),
            time_limit_hit=any(r.status == "feasible" for r in p.history),
            seconds=seconds,
        )
        return Label(state=state, velocities_mps=vel, actions=act, plan=p, record=rec)

    def episode(self, world: World) -> "ExpertRollout":
        """The expert's whole episode from the mission start (:func:`rollout`)."""
        return rollout(self, world)


class FullHorizonExpert(_PlannerExpert):
    """Algorithm 3 on everything that is left of the mission (one label per episode)."""

    kind = "full_horizon"

    def _window(self, world: World, state: ExpertState) -> tuple[int | None, int]:
        return None, world.scenario.n_steps - state.step


class RecedingHorizonExpert(_PlannerExpert):
    """Plan ``horizon_steps``, take ``execute_steps``, repeat (see the module docstring)."""

    kind = "receding_horizon"

    def __init__(self, settings: PlannerSettings | None = None, *, horizon_steps: int = 10, execute_steps: int = 1,
                 carry_radii: bool = True) -> None:
        if not 1 <= execute_steps <= horizon_steps:
            raise ValueError(f"need 1 <= execute_steps <= horizon_steps, got {execute_steps} and {horizon_steps}")
        super().__init__(settings)
        self.horizon_steps = int(horizon_steps)
        self.execute_steps = int(execute_steps)
        self.carry_radii = bool(carry_radii)

    def _window(self, world: World, state: ExpertState) -> tuple[int | None, int]:
        left = world.scenario.n_steps - state.step
        return min(self.horizon_steps, left), self.execute_steps


def make_expert(config: ExpertConfig, base_dir: str | Path | None = None,
                settings: PlannerSettings | None = None) -> FullHorizonExpert | RecedingHorizonExpert:
    """The expert a config names (``settings`` replaces the planner settings of the config)."""
    s = settings if settings is not None else config.planner_settings(base_dir)
    if config.kind == "full_horizon":
        return FullHorizonExpert(s)
    return RecedingHorizonExpert(s, horizon_steps=config.horizon_steps, execute_steps=config.execute_steps,
                                 carry_radii=config.carry_radii)


def rollout(expert: Expert, world: World) -> ExpertRollout:
    """Run ``expert`` from the mission start to its end by chaining labels (see the module docstring).

    Raises:
        ExpertError: some label had no plan.
    """
    t0 = time.perf_counter()
    sc = world.scenario
    n, n_p = sc.n_steps, sc.n_uavs
    n_h = n_directed_hops(n_p)
    pos = np.empty((n + 1, n_p, 3))
    vel = np.empty((n, n_p, 3))
    act = np.empty((n, n_p, 3))
    radii = np.full((n_h, n), float(expert.settings.resolved(sc)["r_con_init_m"]))
    b_con = np.zeros((n_h, n), dtype=np.int8)
    b_chain = np.zeros(n, dtype=np.int8)
    hop_up = np.zeros((n_h, n), dtype=bool)
    margin = np.zeros((n_h, n))
    pos[0] = sc.starts_m
    carry = bool(getattr(expert, "carry_radii", False))
    records: list[LabelRecord] = []
    plans: list[Plan] = []
    i = 0
    while i < n:
        state = ExpertState(pos[i].copy(), None if i == 0 else vel[i - 1].copy(), i)
        lab = expert.label(world, state, radii if carry else None)
        k, p = lab.record.n_steps, lab.plan
        vel[i : i + k] = lab.velocities_mps
        act[i : i + k] = lab.actions
        pos[i + 1 : i + k + 1] = p.positions_m[1 : k + 1]
        w = p.n_steps
        radii[:, i : i + w] = p.r_con_m  # the flown steps' radii, and the next window's start
        b_con[:, i : i + k] = p.b_con[:, :k]
        b_chain[i : i + k] = p.b_chain[:k]
        hop_up[:, i : i + k] = p.hop_up_itm[:, :k]
        margin[:, i : i + k] = p.margin_db[:, :k]
        records.append(lab.record)
        plans.append(p)
        i += k
    return ExpertRollout(
        positions_m=pos, velocities_mps=vel, actions=act, r_con_m=radii, b_con=b_con, b_chain=b_chain,
        hop_up_itm=hop_up, margin_db=margin, labels=records, plans=plans, status=ExpertStatus.of(records),
        seconds=time.perf_counter() - t0,
    )
