"""The ITM check of a plan (IV-C): the solver's velocities flown as the environment flies them,
and the evaluator's score of the result (:class:`~baselines.planner.state.Verdict`)."""

from __future__ import annotations

import numpy as np

import baselines.milp.solve as milp_solve
from envs.mission.evaluate import score
from envs.mission.trajectory import flown_velocities, integrate_positions

from .state import Problem, Verdict

__all__ = ["flown", "check"]


def flown(problem: Problem, velocities_mps: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The solver's velocities ``(T, n_p, 3)`` as the environment flies them, and the positions
    ``(T+1, n_p, 3)`` integrated from them by eq. (2)."""
    vel = flown_velocities(problem.world.scenario, velocities_mps)
    return integrate_positions(problem.base.p0_m, vel, problem.base.dt_s), vel


def check(problem: Problem, sol: milp_solve.MILPSolution, radii: np.ndarray) -> Verdict:
    """Integrate the plan as the environment would, score it with the evaluator (ITM and proxy).

    The window of mission steps ``i0+1 .. i0+T`` is scored with its radii ``(n_hops, T)``; the
    step from ``v_prev`` is charged in J_acc, as the MILP (deviation 9) and the environment do,
    and the gravity (12) of a window that ends before the mission's end charges its last move in
    the MILP, the environment and the evaluator alike.
    """
    inst = problem.base
    pos, vel = flown(problem, np.asarray(sol.velocities_mps, dtype=np.float64))
    resid = float(np.max(np.abs(pos - np.asarray(sol.positions_m))))
    sc = score(problem.world, pos, vel, link_model=problem.link, r_con_m=radii, step_offset=problem.i0,
               v_prev_mps=inst.v_prev_mps)
    return Verdict(
        positions=pos,
        velocities=vel,
        residual_m=resid,
        hop_up=np.asarray(sc.hop_up_itm, dtype=bool).T.copy(),
        margin_db=np.asarray(sc.margin_db, dtype=np.float64).T.copy(),
        hop_norm_m=np.asarray(sc.proxy_norm_m, dtype=np.float64).T.copy(),
        chain_itm=np.asarray(sc.chain_up_itm, dtype=bool).copy(),
        score=sc,
        loss_db=np.asarray(sc.loss_db, dtype=np.float64).T.copy(),
    )
