"""Algorithm 3 of the paper: the iterative MILP + ITM path planner, and a receding-horizon replanner.

The loop (:func:`plan`), one MILP solve per iteration::

    R <- R_init everywhere                                         (section V-C: 4500 m)
    preprocess (Algorithms 1, 2 as configured)                     (IV-A)
    repeat
        solve the MILP with radii R (and from the 2nd iteration the bound (46) if configured),
            warm-started from the previous plan (the first from the constructive plan)   (IV-B)
        evaluate every directed hop of the plan at steps 1..N with ITM over the terrain   (IV-C)
        failing = hops the MILP claims (b~_pqi = 1, or the chain claimed at i) with L_pqi > L_max_pqi
        if no hop fails at a step where the chain is claimed: converged (no_chain if no step is claimed)
        shrink R at the failing (hop, step) pairs                                         (IV-D)
    until converged, some R_pqi reaches the minimum radius, the iteration cap or the time budget

Two radius rules:

- ``fixed`` (the paper's IV-D): ``R_pqi <- R_pqi - r_con``.
- ``adaptive`` (ours): where the failing hop was planned on (within ``r_con`` of) its radius, the
  radius is the problem: shrink ``R_pqi`` straight to the distance ratio that would remove the
  hop's excess loss ``e = L - L_max`` in free space, ``d 10^(-(e + m)/20)`` (``d = N_con(p_p - p_q)``
  the planned polyhedral hop length, ``m`` a small margin, dB; the slope 20 dB/decade is
  configurable), but by at most a fraction of ``d`` per update and never below the largest length at
  which ITM found this hop up at this step or its neighbours in an earlier iteration (a known-good
  radius: the new radius lies between the known-good and the known-bad one, a bisection-like
  step); and always at least ``r_con``. Where the hop was planned well inside its radius, its
  length is not the cause (terrain is): the rule cuts ``r_con``, exactly like the fixed rule, so
  the MILP keeps the freedom to move the hop elsewhere (cutting those straight below ``d`` gives
  the MILP no room to route the hop around the terrain; see docs/decisions.md). So the adaptive
  radius is never above the fixed rule's at a failing pair.

Both rules only ever decrease ``R``, and only where ITM failed a claimed hop.

Fast-forward (ours, both rules, ``fast_forward``): a hop that fails because of the terrain while it
lies well inside its radius keeps failing, with the same plan, until ``R`` has shrunk below its
planned length: the paper's rule then spends one solve per ``r_con`` on a problem whose optimum has
not changed (the feasible set shrinks but keeps the previous plan). The planner applies the rule
``k`` times in one update, ``k`` the number of cuts after which the first failing hop falls outside
its radius (:func:`fast_forward_steps`). With solves to optimality this returns what the paper's
loop returns, in fewer solves; each record says how many cuts its update made (``rule_steps``).

What the paper leaves open and we decide (documented in the output):

- The paper's IV-D text reads "if L <= L_max then R <- R - r": a typo; we shrink where L > L_max.
- The radius given to the solver is ``R - radius_margin_m``: SCIP's feasibility tolerance is
  relative (1e-6), i.e. up to 4.5 mm at R = 4500 m, and the environment's proxy, like the
  evaluator's, is exact (``N_con <= R``). With the margin a plan the solver places on the ball's
  surface is inside ``R`` exactly. Recorded radii are the nominal ``R``.
- The plan's velocities are the solver's clipped to the action box and projected onto the speed
  set exactly as the environment does (:func:`envs.core.command.project_to_speed_set`), and the
  positions integrated from them by eq. (2) in the environment's order: a replay reproduces them.
  The change from the solver's positions is reported (``dynamics_residual_m``, ~1e-6 m).
- Warm starts: each solve starts from the best (lowest J under the new model, violating no row)
  of the previous plan with its ``b~`` and ``b_chain`` recomputed for the new radii (the repair:
  hops now outside their radius are marked out, and the chain with them; everything else stays
  feasible, since only R changed), the previous plan *carried over* (its motion binaries fixed, a
  small MILP over the connectivity binaries and the continuous part moves the trajectory within
  that pattern so that hops which a short move brings back inside the new R keep the chain;
  ``carry_over_s``) and the constructive plan of :mod:`baselines.milp.constructive` (which aims
  its relay stops at the current R). Without the carry-over, the repaired plan loses the chain
  wherever R shrank, the constructive plan wins, and the loop can oscillate between the two.
- A solver failure (infeasible, no solution, error) stops the loop; the plan returned is then the
  best earlier iteration by ``J`` under ITM, flagged. If (46) was in force and the solve is
  infeasible or found nothing, one retry without (46) is made first (``retry_without_chain_bound``).
- When the loop ends without converging (radius floor, iteration cap, time budget) the plan is the
  iteration with the lowest ``J`` under ITM (ties: the latest) among those the evaluator finds no
  violation in (any, if every one has a violation), flagged ``not converged``. A converged run
  returns its last iteration.
- A plan that claims no chain step has nothing that could fail ITM: its run ends as ``no_chain``,
  not ``converged``, and the message gives the steps with the chain up under ITM of the plan and of
  the straight-line relay heuristic. Before the first solve of a whole mission the planner checks
  whether any chain can close (``no_chain_check``): not even in free space, or under ITM at none
  of some thousands of placements and never along the heuristic's flight; then it plans without a
  chain (every radius 0) in one solve instead of shrinking radii until the budget is spent.
- Anchored claims (ours, ``anchors``; :mod:`baselines.anchors`): the MILP may also claim the chain
  with every UAV in a box about the straight-line relay heuristic's ITM-verified positions; the
  first solve starts from the heuristic's flight, later solves rank their starts by J under ITM,
  and an anchored claim that ITM refutes forbids anchored claims at its step from then on.
- Every plan is checked by the evaluator (:func:`envs.mission.evaluate.score`) as the environment
  would fly it; the returned plan's violations, if any, are flagged.

The package, in the order a run uses it:

- :mod:`~baselines.planner.settings`: :class:`PlannerSettings` (from YAML, the shipped defaults
  filled in) and the planner's error classes;
- :mod:`~baselines.planner.state`: what a run holds (the problem, one solve, the ITM verdict of a
  plan, the loop's state);
- :mod:`~baselines.planner.loop`: :func:`plan` and :func:`replan`, the setup, the loop and the
  anchored phase;
- :mod:`~baselines.planner.reach`: the reach check before the first solve (``no_chain_check``);
- :mod:`~baselines.planner.iteration`: one iteration, solve (the bound (46), the model, the retry
  without (46)), verify under ITM, update the link floors and the radii;
- :mod:`~baselines.planner.starts`: the warm starts of a solve;
- :mod:`~baselines.planner.verdict`: a plan flown as the environment flies it, and its score;
- :mod:`~baselines.planner.radius_rules`: the fixed and adaptive rules and fast-forward, pure functions;
- :mod:`~baselines.planner.result`: the plan to return and its flags.
"""

from __future__ import annotations

from .loop import plan, replan
from .radius_rules import adaptive_rule, fast_forward_steps, fixed_rule
from .reach import FREE_SPACE_ALLOWANCE_DB, free_space_reach_m
from .settings import (
    AdaptiveSettings,
    PlannerConfigError,
    PlannerDefaultsError,
    PlannerError,
    PlannerSettings,
    load_planner_settings,
    settings_from_dict,
    shipped_defaults,
)
from .state import TERMINATIONS, NoPlanError

__all__ = [
    "PlannerError",
    "PlannerConfigError",
    "PlannerDefaultsError",
    "NoPlanError",
    "AdaptiveSettings",
    "PlannerSettings",
    "load_planner_settings",
    "shipped_defaults",
    "settings_from_dict",
    "plan",
    "replan",
    "fixed_rule",
    "adaptive_rule",
    "fast_forward_steps",
    "free_space_reach_m",
    "FREE_SPACE_ALLOWANCE_DB",
    "TERMINATIONS",
]
