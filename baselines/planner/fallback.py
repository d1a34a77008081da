"""The relay heuristic's flight as the last candidate of a whole-mission run (ours).

Algorithm 3 returns the best plan of its iterations under ITM. The relay heuristic's flight (the
better of the placement flight and the straight line, :func:`baselines.anchors.fly_relay_heuristics`)
is the anchored phase's first warm start, so a MILP solve could only lose it by claiming where ITM
refutes, or by a solve cut short before it improves the start. When the run did not converge and
that flight keeps every rule and is better under ITM than the plan the loop selected (lower J, or as low a J with more chain-up
steps), it is returned instead, as one more iteration record of status ``"heuristic"`` whose claims
are exactly its ITM-verified chain steps; the plan's flags say so. The run's termination is kept,
so a returned flight never counts as converged.
"""

from __future__ import annotations

import numpy as np

import baselines.milp.solve as milp_solve
from baselines.plan import IterationRecord

from .iteration import verify
from .state import Problem, Run

__all__ = ["HEURISTIC_STATUS", "flight_fallback"]

HEURISTIC_STATUS = "heuristic"
"""Status of the iteration record that holds the relay heuristic's flight."""


def flight_fallback(problem: Problem, run: Run, sel: int, radii: np.ndarray) -> tuple[Run, int]:
    """``run`` with the flight appended and selected when it is better under ITM than iteration
    ``sel`` (module docstring); else ``run`` and ``sel`` unchanged. Whole missions only."""
    s = problem.settings
    whole_mission = problem.i0 == 0 and problem.n_steps == problem.world.scenario.n_steps
    if not s.anchors.enabled or not whole_mission or run.termination in ("interrupted", "converged"):
        return run, sel
    f = problem.flight
    rec, v = run.history[sel], run.verdicts[sel]
    if f.violations > 0 or v is None or rec.j_itm is None:
        return run, sel
    better = (v.n_violations > 0 or f.j_itm < rec.j_itm - 1e-9
              or (f.j_itm <= rec.j_itm + 1e-9 and f.steps_chain_up_itm > rec.itm_chain_steps))
    if not better:
        return run, sel
    n_hops, n = run.radii.shape[0], problem.n_steps
    sol = milp_solve.MILPSolution(
        status="feasible", solver=HEURISTIC_STATUS, formulation=s.formulation,
        positions_m=np.array(f.positions_m), velocities_mps=np.array(f.velocities_mps),
        b_con=np.zeros((n_hops, n), dtype=np.int8), b_chain=f.chain_up_itm.astype(np.int8),
        message=f"the {f.label}'s flight",
    )
    k = len(run.history)
    new = IterationRecord(index=k, r_con_m=radii.copy(), status=HEURISTIC_STATUS, warm_start="none",
                          b_con=sol.b_con, b_chain=sol.b_chain,
                          note=f"the {f.label}'s flight, better under ITM than every plan of the loop")
    verdict = verify(problem, new, sol, radii)
    new.b_con = verdict.hop_up.astype(np.int8)  # its claims: the hops ITM has up
    sol.b_con = new.b_con
    verify(problem, new, sol, radii)
    run.add(new, sol, verdict, s.adaptive.neighbour_steps)
    run.message += (f"; returned the {f.label}'s flight (J under ITM {f.j_itm:.1f}, chain up on "
                    f"{f.steps_chain_up_itm} steps) over iteration {sel}'s plan (J {rec.j_itm:.1f}, "
                    f"{rec.itm_chain_steps} steps)")
    return run, k
