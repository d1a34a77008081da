"""The radius rules of Algorithm 3 (:mod:`baselines.planner`, whose module docstring argues them):
pure functions of the ``(n_hops, N)`` arrays, for testing.

- :func:`fixed_rule`: the paper's IV-D, ``R_pqi <- R_pqi - r_con`` where ITM refuted a claimed hop;
- :func:`fast_forward_steps`: how many cuts of the fixed rule one update may make without skipping
  a solve that could change the plan (ours);
- :func:`adaptive_rule`: the adaptive rule (ours).
"""

from __future__ import annotations

import numpy as np

from .settings import AdaptiveSettings

__all__ = ["fixed_rule", "fast_forward_steps", "adaptive_rule"]



def fixed_rule(r_con_m: np.ndarray, failing: np.ndarray, step_m: float) -> np.ndarray:
    """Section IV-D: ``R_pqi <- max(R_pqi - r_con, 0)`` at the failing ``(hop, step)`` pairs."""
    out = np.array(r_con_m, dtype=np.float64, copy=True)
    out[failing] = np.maximum(out[failing] - step_m, 0.0)
    return out


def fast_forward_steps(
    r_con_m: np.ndarray, failing: np.ndarray, hop_norm_m: np.ndarray, step_m: float, margin_m: float = 0.0
) -> int:
    """How many applications ``k >= 1`` of the fixed rule can be made at once without skipping a
    solve that could change the plan.

    The plan stays feasible under the next radii as long as every failing pair's planned hop length
    ``d`` (polyhedral norm, metres) is still inside its shrunken radius: ``d <= R - j r_con -
    margin``. Only the failing pairs shrink, so the feasible set shrinks while the previous plan
    stays in it: an optimal plan stays optimal (and the (46) bound, computed from the same plan, is
    the same), its ITM check is the same, and the next ``k - 1`` iterations of the paper's rule
    would repeat it. ``k`` is the first ``j`` at which some failing pair's radius drops below its
    planned length: ``k = min over failing pairs of floor((R - margin - d) / r_con) + 1``. All
    arrays ``(n_hops, N)``; ``step_m = r_con > 0``.
    """
    if step_m <= 0:
        raise ValueError(f"step_m must be > 0, got {step_m}")
    if not np.any(failing):
        return 1
    slack = np.asarray(r_con_m, dtype=np.float64)[failing] - margin_m - np.asarray(hop_norm_m, dtype=np.float64)[failing]
    k = np.floor(np.maximum(slack, 0.0) / step_m).astype(np.int64) + 1
    return int(k.min())


def adaptive_rule(
    r_con_m: np.ndarray,
    failing: np.ndarray,
    hop_norm_m: np.ndarray,
    excess_db: np.ndarray,
    known_good_m: np.ndarray,
    settings: AdaptiveSettings,
    step_m: float,
) -> np.ndarray:
    """The adaptive rule (module docstring) at the failing pairs; all arrays ``(n_hops, N)``.

    Args:
        hop_norm_m: planned polyhedral hop lengths ``d``.
        excess_db: ``L - L_max`` (> 0 where failing).
        known_good_m: largest hop length at which ITM found the hop up at that step (or a
            neighbour) in an earlier iteration, ``-inf`` where none.
    """
    out = np.array(r_con_m, dtype=np.float64, copy=True)
    if not np.any(failing):
        return out
    r = out[failing]
    d = hop_norm_m[failing]
    e = np.maximum(excess_db[failing], 0.0)
    step = step_m if settings.min_step_m is None else settings.min_step_m
    fixed = r - step
    # A hop planned within one step of its radius fails because it is too long: estimate the
    # length at which the excess loss would vanish in free space, at most a fraction below d and
    # not below a length known to work. A hop planned well inside its radius fails where it is
    # (terrain), not because of its length: cut it like the fixed rule, so that the MILP keeps the
    # freedom to move it elsewhere.
    boundary = d >= r - step
    est = d * 10.0 ** (-(e + settings.margin_db) / settings.loss_slope_db_per_decade)
    est = np.maximum(est, d * (1.0 - settings.max_shrink_fraction))
    good = known_good_m[failing]
    est = np.where(np.isfinite(good) & (good < d), np.maximum(est, good), est)
    cand = np.where(boundary, np.minimum(fixed, est), fixed)
    out[failing] = np.maximum(np.minimum(r, cand), 0.0)
    return out
