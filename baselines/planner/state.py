"""What one run of the planner holds: the shared problem (:class:`Problem`), one solve
(:class:`Solved`), the ITM check of a plan (:class:`Verdict`), the loop's state (:class:`Run`),
the termination codes and :class:`NoPlanError`."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Callable

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.anchors import HeuristicFlight, fly_relay_heuristics
from baselines.milp.instance import MILPInstance
from baselines.milp.model import MILPModel
from baselines.plan import IterationRecord
from baselines.scenario_instance import StartState
from envs.mission.cost import CostTerms
from envs.mission.evaluate import Score
from envs.mission.world import World

from .settings import PlannerError, PlannerSettings

if TYPE_CHECKING:  # pragma: no cover
    from baselines.milp.diagnose import Diagnosis

__all__ = ["TERMINATIONS", "NoPlanError", "Problem", "Solved", "Verdict", "Run", "Callbacks"]


TERMINATIONS = ("converged", "no_chain", "chainless", "radius_exhausted", "iteration_cap", "time_budget", "solver_failure", "interrupted")
"""Reason codes of :attr:`Plan.termination` (``no_chain``: no claimed hop fails because the plan claims
no chain step at all; ``interrupted``: stopped on request, see ``should_stop``)."""


class NoPlanError(PlannerError):
    """The solver produced no plan at all (first iteration failed). ``history`` holds the records;
    ``diagnosis`` says why, when the first solve was infeasible (None otherwise)."""

    def __init__(self, message: str, history: list[IterationRecord], diagnosis: "Diagnosis | None" = None):
        super().__init__(message)
        self.history = history
        self.diagnosis = diagnosis


@dataclass(frozen=True)
class Problem:
    """What every iteration of one run shares: the world, the MILP instance without radii, the
    settings and their resolved values, the solver options and the link model."""

    world: World
    base: MILPInstance
    state: StartState
    settings: PlannerSettings
    resolved: dict[str, Any]
    options: milp_solve.SolverOptions
    link: Any
    models: dict[str, MILPModel] = field(default_factory=dict)
    """The run's MILP, kept between solves when ``settings.reuse_model`` (key ``"milp"``)."""
    _flight: HeuristicFlight | None = None
    polished_flight: tuple[np.ndarray, np.ndarray] | None = None
    """The heuristic's flight polished by the MILP of the run (positions, velocities), once computed
    (:func:`baselines.planner.starts.heuristic_starts`); None until then."""
    anchor_box_m: np.ndarray | None = None
    """``(n_p, 2, 3)`` the run's anchor boxes (:mod:`baselines.anchors`), None: none."""

    @property
    def flight(self) -> HeuristicFlight:
        """The better relay heuristic's whole mission under ITM, of the placement flight and the
        straight-line heuristic (:func:`baselines.anchors.fly_relay_heuristics`; flown once per run)."""
        if self._flight is None:
            object.__setattr__(self, "_flight", fly_relay_heuristics(self.world))  # a cache on a frozen record
        assert self._flight is not None
        return self._flight

    @property
    def i0(self) -> int:
        """The mission step of the plan's first position."""
        return self.state.step

    @property
    def n_steps(self) -> int:
        """The plan's horizon ``N`` (steps)."""
        return self.base.n_steps

    @property
    def step_m(self) -> float:
        """``r_con`` of the fixed rule, metres."""
        return float(self.resolved["r_con_step_m"])


@dataclass(frozen=True)
class Solved:
    """One MILP solve of an iteration: its solution, what it started from, its build time (model
    and warm start, seconds) and the part of it spent on the warm start, its note, the bound
    (46) in force (None: off) and the solve's time limit (s)."""

    solution: milp_solve.MILPSolution
    warm_start: str
    build_s: float
    start_s: float
    note: str
    j_chain_bound: float | None
    time_limit_s: float | None = None
    start_solver_s: float = 0.0
    """The part of ``start_s`` spent in HiGHS (polish and carry-over MILPs), seconds."""


@dataclass(frozen=True)
class Verdict:
    """The check of one plan by the evaluator (:func:`envs.mission.evaluate.score`), per-hop arrays
    ``(n_hops, T)`` in the MILP's layout.

    Attributes:
        positions, velocities: the plan as the environment flies it, ``(T+1, n_p, 3)`` m and
            ``(T, n_p, 3)`` m/s.
        residual_m: largest change from the solver's positions, metres.
        hop_up, margin_db, hop_norm_m: ITM verdict, ``L_max - L`` (dB) and polyhedral hop length (m).
        loss_db: ITM's basic transmission loss of every hop (dB).
        chain_itm: ``(T,)`` chain up under ITM.
        score: the evaluator's score (costs, violations) of the plan.
    """

    positions: np.ndarray
    velocities: np.ndarray
    residual_m: float
    hop_up: np.ndarray
    margin_db: np.ndarray
    hop_norm_m: np.ndarray
    chain_itm: np.ndarray
    score: Score
    loss_db: np.ndarray

    @property
    def cost_itm(self) -> CostTerms:
        return self.score.costs_itm

    @property
    def cost_proxy(self) -> CostTerms:
        return self.score.costs_proxy

    @property
    def n_violations(self) -> int:
        """UAV-steps that break a rule of the evaluator (area, no-fly, collision, ground, crash) or
        fly outside the speed set."""
        return int(sum(self.score.violation_counts.values())) + int(np.count_nonzero(self.score.speed_infeasible))


@dataclass
class Run:
    """The loop's state: one record, solution and verdict per iteration (None for a failed solve),
    the radii and link floors ``(n_p, N)`` of the next solve, the known-good hop lengths of the adaptive rule and, once the loop
    has ended, why; ``check_s``: wall time (s) of the no-chain check before the first solve."""

    radii: np.ndarray
    known_good: np.ndarray
    floors: np.ndarray
    history: list[IterationRecord] = field(default_factory=list)
    solutions: list[milp_solve.MILPSolution | None] = field(default_factory=list)
    verdicts: list[Verdict | None] = field(default_factory=list)
    termination: str = "iteration_cap"
    message: str = ""
    check_s: float = 0.0
    anchor_ok: np.ndarray | None = None
    """``(N,)`` bool: steps at which anchored claims are still allowed (None: no anchors)."""

    def last_solution(self) -> milp_solve.MILPSolution | None:
        """The latest solution with a plan (the next warm start)."""
        return next((s for s in reversed(self.solutions) if s is not None), None)

    def add(
        self, rec: IterationRecord, sol: milp_solve.MILPSolution, verdict: Verdict | None, neighbour_steps: int
    ) -> None:
        """Keep an iteration (a failed solve: ``verdict`` None) and, from its ITM verdict, the hop
        lengths at which ITM passed (the adaptive rule's known-good radii, spread over
        ``neighbour_steps`` steps either side)."""
        self.history.append(rec)
        self.solutions.append(sol if verdict is not None else None)
        self.verdicts.append(verdict)
        if verdict is not None:
            ok_len = np.where(verdict.hop_up, verdict.hop_norm_m, -np.inf)
            self.known_good = np.maximum(self.known_good, _spread(ok_len, neighbour_steps))

    def stop(self, termination: str, message: str) -> None:
        self.termination, self.message = termination, message


Callbacks = tuple[Callable[[int, np.ndarray], None] | None, Callable[[IterationRecord], None] | None, Callable[[], bool] | None]


def _spread(a: np.ndarray, k: int) -> np.ndarray:
    """Max over steps ``i - k .. i + k`` (along axis 1)."""
    if k <= 0 or a.shape[1] == 0:
        return a
    out = a.copy()
    for s in range(1, k + 1):
        out[:, s:] = np.maximum(out[:, s:], a[:, :-s])
        out[:, :-s] = np.maximum(out[:, :-s], a[:, s:])
    return out
