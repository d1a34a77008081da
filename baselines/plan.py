"""The output of the iterative planner: a :class:`Plan`, with its iteration history.

A plan holds the trajectory (positions ``p_0..p_N`` and velocities ``v_0..v_{N-1}`` in the paper's
indexing, see :mod:`envs.mission.trajectory`), the MILP's connectivity binaries, the radii ``R_pqi`` the
plan was solved with, the cost terms (the solver's and those recomputed from the trajectory with
the chain judged by ITM and by the MILP's distance proxy), the solver facts, the scenario it was
planned for and one :class:`IterationRecord` per MILP solve of Algorithm 3.

Files. :meth:`Plan.save` writes ``plan.json`` (every scalar, string and setting; human-readable)
and ``plan.npz`` (every array, the history's included) into a folder. Both are written to
temporary files in that folder and then renamed over the old ones, ``plan.npz`` first and
``plan.json`` last; both carry the same random ``save_id``, which :meth:`Plan.load` checks, so an
interrupted save can never be loaded as a plan (and a failure before the renames leaves the
previous plan untouched and no temporary file behind). Floats round-trip exactly (arrays in
``.npz``; JSON floats written with Python's shortest round-trip ``repr``). ``plan.json`` also
carries the fingerprint of the plan's scenario (:func:`envs.scenario.model.scenario_fingerprint`).

Checks. :meth:`Plan.load` refuses arrays of the wrong shape, NaN / inf, positions that do not
follow eq. (2) from the velocities (:func:`validate_plan_arrays`) and a stored scenario that does
not match its fingerprint; :meth:`Plan.check_scenario` (used by :meth:`Plan.to_actions` and
:func:`baselines.plots.write_figures`) refuses a scenario the plan was not made for.

Replay. :meth:`Plan.to_actions` gives the environment actions ``a = v / V_max`` that replay the
plan; :attr:`Plan.positions_m` are the positions of eq. (2) integrated from the velocities in the
environment's own order (:func:`envs.mission.trajectory.integrate_positions`), so a float64 replay
reproduces them to rounding (the solver's own positions, which satisfy (2) only to its feasibility
tolerance, differ by :attr:`Plan.dynamics_residual_m`).
"""

from __future__ import annotations

import json
import math
import os
import uuid
import zipfile
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from envs.core.fileio import read_json, write_temp
from envs.core.command import actions_from_velocities

if TYPE_CHECKING:  # pragma: no cover
    from envs.scenario.model import Scenario

__all__ = ["PlanError", "IterationRecord", "Plan", "validate_plan_arrays", "check_plan", "verify_plan", "PLAN_JSON", "PLAN_NPZ", "FORMAT_VERSION"]

PLAN_JSON = "plan.json"
PLAN_NPZ = "plan.npz"
FORMAT_VERSION = 1


class PlanError(ValueError):
    """A plan that cannot be loaded or saved; the message names the file and the reason."""


# Array fields of an IterationRecord (None allowed: a failed solve has no trajectory).
_REC_ARRAYS = (
    "r_con_m",
    "positions_m",
    "velocities_mps",
    "b_con",
    "b_chain",
    "hop_up_itm",
    "margin_db",
    "failing",
    "hop_norm_m",
    "link_floor_m",
    "b_anchor",
)


@dataclass(eq=False)
class IterationRecord:
    """One MILP solve of Algorithm 3 and its ITM check.

    Per-hop arrays are ``(n_hops, N)`` in :func:`envs.core.chain.directed_hops` order, column ``i - 1``
    for step ``i`` (the MILP's layout).

    Attributes:
        index: 0-based iteration number.
        r_con_m: the radii ``R_pqi`` this solve used.
        status: the solver's status (optimal, feasible, infeasible, no_solution, ...).
        objective, bound, gap: the solver's J, its dual bound and the relative gap reached
            (None when unknown).
        time_limit_s, rel_gap_target: the limits the solve ran under.
        build_time_s, solve_time_s, itm_time_s: wall times (s) of the model build with its warm
            start, the solve and the ITM check; ``start_time_s``: the part of ``build_time_s``
            spent finding the warm start (constructive plan, carry-over of the previous plan);
            ``start_solver_s``: the part of ``start_time_s`` spent in HiGHS (the LP polish and
            carry-over MILPs of :func:`baselines.milp.solve.polish_starts`).
        solver_own_s, first_incumbent_s, incumbent_s: the solver's own solving time (s; the
            rest of ``solve_time_s`` is handing the model to it and reading the answer back), and
            the times from its start to its first incumbent and to the one it returned (SCIP
            only; None elsewhere). ``warm_start_accepted``: whether the solver kept the warm
            start as an incumbent (None: no start, or not known for this solver).
        cost_solver: the solver's J terms (drag, acceleration, gravity, chain, total).
        j_itm, j_proxy: J recomputed from the trajectory with the chain judged by ITM / by the
            distance proxy at these radii.
        positions_m, velocities_mps, b_con, b_chain: the MILP's plan (None if it failed).
        hop_up_itm: ITM verdict of every directed hop at every step, bool.
        margin_db: ``L_max - L`` of every hop and step (dB).
        hop_norm_m: the MILP's polyhedral hop length ``N_con(p_p - p_q)`` at every step.
        failing: hops the MILP claimed (``b~ = 1`` or the chain claimed) that fail ITM.
        n_failing: number of failing (hop, step) pairs; ``n_failing_chain`` those at steps where
            the chain is claimed (the convergence test).
        claimed_chain_steps: steps with ``b_chain = 1``; ``itm_chain_steps``: steps where ITM
            finds every hop up; ``verified_chain_steps``: claimed and ITM-verified.
        j_chain_bound: the bound (46) on J_chain in force (None: off).
        warm_start: what the solve was started from ("constructive", "previous", "previous
            (repaired: k b~ and j b_chain cleared)", "none", ...).
        n_r_changed, r_shrink_max_m: how many radii the update after this iteration changed, and
            the largest decrease.
        rule_steps: how many applications of the radius rule that update made at once (the
            planner's fast-forward; 1 = one iteration of the paper's loop).
        link_floor_m: ``(n_p, N)`` the link floors this solve used (metres above the datum; None:
            the rule was off; :mod:`baselines.link_floors`); ``n_floors_raised``,
            ``floor_raise_max_m``: how many (UAV, step) floors the update after it raised, and
            the largest rise (m).
        b_anchor: ``(N,)`` the MILP's ``b_anchor`` (None: no anchor boxes).
        anchored_claims: claimed steps at which the MILP used the anchor boxes (``b_anchor = 1``,
            :mod:`baselines.anchors`); ``anchor_steps_refuted``: those whose claim ITM refuted
            (anchored claims are forbidden there from the next solve on); ``anchor_steps_allowed``:
            steps at which this solve allowed anchored claims (0: no anchors).
        note: anything unusual (a retry without (46), a solver message).
    """

    index: int
    r_con_m: np.ndarray
    status: str
    objective: float | None = None
    bound: float | None = None
    gap: float | None = None
    time_limit_s: float | None = None
    rel_gap_target: float | None = None
    build_time_s: float = 0.0
    solve_time_s: float = 0.0
    itm_time_s: float = 0.0
    start_time_s: float = 0.0
    start_solver_s: float = 0.0
    solver_own_s: float | None = None
    first_incumbent_s: float | None = None
    incumbent_s: float | None = None
    warm_start_accepted: bool | None = None
    cost_solver: dict[str, float] = field(default_factory=dict)
    j_itm: float | None = None
    j_proxy: float | None = None
    positions_m: np.ndarray | None = None
    velocities_mps: np.ndarray | None = None
    b_con: np.ndarray | None = None
    b_chain: np.ndarray | None = None
    b_anchor: np.ndarray | None = None
    hop_up_itm: np.ndarray | None = None
    margin_db: np.ndarray | None = None
    hop_norm_m: np.ndarray | None = None
    failing: np.ndarray | None = None
    n_failing: int = 0
    n_failing_chain: int = 0
    claimed_chain_steps: int = 0
    itm_chain_steps: int = 0
    verified_chain_steps: int = 0
    j_chain_bound: float | None = None
    warm_start: str = "none"
    n_r_changed: int = 0
    r_shrink_max_m: float = 0.0
    rule_steps: int = 1
    link_floor_m: np.ndarray | None = None
    n_floors_raised: int = 0
    floor_raise_max_m: float = 0.0
    anchored_claims: int = 0
    anchor_steps_refuted: int = 0
    anchor_steps_allowed: int = 0
    note: str = ""

    @property
    def has_plan(self) -> bool:
        return self.positions_m is not None

    def scalars(self) -> dict[str, Any]:
        """The non-array fields, JSON-ready."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self) if f.name not in _REC_ARRAYS}

    def arrays(self) -> dict[str, np.ndarray]:
        return {k: getattr(self, k) for k in _REC_ARRAYS if getattr(self, k) is not None}


@dataclass(eq=False)
class Plan:
    """A planned relay mission (see the module docstring).

    Attributes:
        scenario_name: the scenario's name; ``scenario``: its full dict (``Scenario.to_dict``).
        dt_s: sample time; ``step_offset``: the mission step of ``positions_m[0]`` (0 for a full
            plan, ``i0`` for a receding-horizon replan).
        positions_m: ``(N+1, n_p, 3)``; ``velocities_mps``: ``(N, n_p, 3)``.
        b_con: ``(n_hops, N)`` the MILP's ``b~``; ``b_chain``: ``(N,)``.
        r_con_m: ``(n_hops, N)`` the radii this plan was solved with (the distance proxy's).
        r_con_next_m: the radii after the last update (what a further iteration would use).
        hop_up_itm: ``(n_hops, N)`` ITM verdict per hop and step; ``margin_db`` its margins.
        cost_solver: J terms as the solver reports them; ``cost_itm`` / ``cost_proxy``: J terms
            recomputed from the trajectory with the chain judged by ITM / by the distance proxy.
        score_itm, score_proxy: the evaluator's scores (scalars), when it could be run.
        history: one :class:`IterationRecord` per MILP solve.
        selected_iteration: which record the plan is.
        termination: reason code (converged, radius_exhausted, iteration_cap, time_budget,
            solver_failure, interrupted); ``message``: the reason in words.
        converged: every hop of every step with a claimed chain meets its budget under ITM.
        flags: what a user must know (not converged, solver failure, time limit hit, ...).
        solver: solver facts (name, formulation, settings, status, gap, bound, times).
        dynamics_residual_m: ``max |p_solver - p_integrated|``.
    """

    scenario_name: str
    scenario: dict[str, Any]
    dt_s: float
    step_offset: int
    positions_m: np.ndarray
    velocities_mps: np.ndarray
    b_con: np.ndarray
    b_chain: np.ndarray
    r_con_m: np.ndarray
    r_con_next_m: np.ndarray
    hop_up_itm: np.ndarray
    margin_db: np.ndarray
    cost_solver: dict[str, float]
    cost_itm: dict[str, float]
    cost_proxy: dict[str, float]
    history: list[IterationRecord]
    selected_iteration: int
    termination: str
    message: str
    converged: bool
    flags: list[str] = field(default_factory=list)
    solver: dict[str, Any] = field(default_factory=dict)
    score_itm: dict[str, Any] = field(default_factory=dict)
    score_proxy: dict[str, Any] = field(default_factory=dict)
    dynamics_residual_m: float = 0.0
    v_prev_mps: np.ndarray | None = None
    total_time_s: float = 0.0

    # ------------------------------------------------------------------ derived
    @property
    def n_steps(self) -> int:
        return int(self.velocities_mps.shape[0])

    @property
    def n_uavs(self) -> int:
        return int(self.velocities_mps.shape[1])

    @property
    def n_iterations(self) -> int:
        return len(self.history)

    @property
    def j_itm(self) -> float:
        """J with the chain judged by ITM (what the plan is really worth)."""
        return float(self.cost_itm["total"])

    @property
    def j_proxy(self) -> float:
        """J with the chain judged by the distance proxy at :attr:`r_con_m`."""
        return float(self.cost_proxy["total"])

    @property
    def itm_chain_steps(self) -> int:
        """Steps ``1..N`` at which ITM finds every directed hop up."""
        return int(np.sum(np.all(self.hop_up_itm, axis=0)))

    @property
    def claimed_chain_steps(self) -> int:
        return int(np.sum(self.b_chain > 0.5))

    @property
    def verified_chain_steps(self) -> int:
        """Steps where the MILP claims the chain and ITM confirms it."""
        return int(np.sum((self.b_chain > 0.5) & np.all(self.hop_up_itm, axis=0)))

    @property
    def scenario_fingerprint(self) -> str:
        """:func:`envs.scenario.model.scenario_fingerprint` of the scenario this plan was made for."""
        from envs.scenario.model import scenario_fingerprint

        return scenario_fingerprint(self.scenario)

    def check_scenario(self, scenario: "Scenario") -> None:
        """Refuse to use this plan with a scenario it was not made for.

        Raises:
            PlanError: a different scenario (fingerprint), UAV count, sample time, a step window
                beyond the scenario's N, starts (for a plan from step 0) other than the
                scenario's, or arrays of the wrong shape or with NaN / inf.
        """
        validate_plan_arrays(self, where="plan")
        from envs.scenario.model import scenario_fingerprint

        fp = scenario_fingerprint(scenario)
        if fp != self.scenario_fingerprint:
            raise PlanError(
                f"the plan was made for scenario {self.scenario_name!r} (fingerprint {self.scenario_fingerprint}), "
                f"not for {scenario.name!r} (fingerprint {fp}): a field differs"
            )
        if scenario.n_uavs != self.n_uavs:
            raise PlanError(f"the scenario has {scenario.n_uavs} UAVs, the plan {self.n_uavs}")
        if abs(float(scenario.time.dt_s) - self.dt_s) > 1e-12:
            raise PlanError(f"the scenario's dt is {scenario.time.dt_s} s, the plan's {self.dt_s} s")
        if self.step_offset + self.n_steps > scenario.n_steps:
            raise PlanError(
                f"the plan covers steps {self.step_offset}..{self.step_offset + self.n_steps}, beyond the "
                f"scenario's N = {scenario.n_steps}"
            )
        if self.step_offset == 0 and not np.allclose(self.positions_m[0], scenario.starts_m, rtol=0.0, atol=1e-6):
            raise PlanError("the plan's start positions differ from the scenario's starts")

    def scenario_object(self) -> "Scenario":
        """The scenario this plan was made for, rebuilt from :attr:`scenario`."""
        from envs.scenario.model import scenario_from_dict

        return scenario_from_dict(self.scenario)

    # ------------------------------------------------------------------ replay
    def to_actions(self, scenario: "Scenario | None" = None, *, dtype: Any = np.float64) -> list[dict[str, np.ndarray]]:
        """Environment actions that replay the plan: one dict per step, ``{agent: v / V_max}``.

        One action per planned step (steps ``step_offset .. step_offset + n_steps - 1`` of the
        mission). Raises :class:`PlanError` (a ``ValueError``) when the scenario is not the one
        the plan was made for (:meth:`check_scenario`).

        Agents are the environment's ``uav_0 .. uav_{n_p-1}`` in chain order. Use the
        default float64 (the environment's Box is float32, but it accepts float64 arrays and
        keeps their precision; float32 actions carry a relative rounding of 6e-8, about 5e-5 m
        per step at 25 m/s and 3 s). Actions are clipped to [-1, 1] (a component beyond by
        the solver's tolerance only).
        """
        sc = scenario if scenario is not None else self.scenario_object()
        self.check_scenario(sc)
        names = [f"uav_{k}" for k in range(self.n_uavs)]
        a = actions_from_velocities(self.velocities_mps, sc.uav_array("v_max_mps")).astype(dtype)
        return [{names[k]: a[i, k].copy() for k in range(self.n_uavs)} for i in range(self.n_steps)]

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        """A few headline numbers."""
        return {
            "scenario": self.scenario_name,
            "termination": self.termination,
            "converged": self.converged,
            "iterations": self.n_iterations,
            "selected_iteration": self.selected_iteration,
            "j_solver": self.cost_solver.get("total"),
            "j_itm": self.cost_itm.get("total"),
            "j_proxy": self.cost_proxy.get("total"),
            "claimed_chain_steps": self.claimed_chain_steps,
            "itm_chain_steps": self.itm_chain_steps,
            "verified_chain_steps": self.verified_chain_steps,
            "n_steps": self.n_steps,
            "total_time_s": self.total_time_s,
            "flags": list(self.flags),
        }

    # ------------------------------------------------------------------ I/O
    _ARRAYS = (
        "positions_m",
        "velocities_mps",
        "b_con",
        "b_chain",
        "r_con_m",
        "r_con_next_m",
        "hop_up_itm",
        "margin_db",
        "v_prev_mps",
    )

    def save(self, directory: str | Path) -> Path:
        """Write ``plan.json`` and ``plan.npz`` into ``directory`` (created if needed), atomically.

        Returns the folder. On any failure nothing new is left behind and an existing plan in the
        folder is untouched (see the module docstring).
        """
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        save_id = uuid.uuid4().hex
        arrays: dict[str, np.ndarray] = {"save_id": np.array(save_id)}
        for k in self._ARRAYS:
            v = getattr(self, k)
            if v is not None:
                arrays[k] = np.asarray(v)
        for rec in self.history:
            for k, v in rec.arrays().items():
                arrays[f"it{rec.index}/{k}"] = np.asarray(v)
        meta = {
            "format": "skyrelay-plan",
            "format_version": FORMAT_VERSION,
            "save_id": save_id,
            "scenario_name": self.scenario_name,
            "scenario_fingerprint": self.scenario_fingerprint,
            "dt_s": self.dt_s,
            "step_offset": self.step_offset,
            "selected_iteration": self.selected_iteration,
            "termination": self.termination,
            "message": self.message,
            "converged": self.converged,
            "flags": list(self.flags),
            "cost_solver": _plain(self.cost_solver),
            "cost_itm": _plain(self.cost_itm),
            "cost_proxy": _plain(self.cost_proxy),
            "score_itm": _plain(self.score_itm),
            "score_proxy": _plain(self.score_proxy),
            "solver": _plain(self.solver),
            "dynamics_residual_m": self.dynamics_residual_m,
            "total_time_s": self.total_time_s,
            "summary": _plain(self.summary()),
            "history": [rec.scalars() for rec in self.history],
            "scenario": _plain(self.scenario),
        }
        text = json.dumps(meta, indent=1, allow_nan=True)
        npz, js = d / PLAN_NPZ, d / PLAN_JSON
        tmp_npz = tmp_json = backup = None
        try:
            tmp_npz = write_temp(d, lambda fh: np.savez_compressed(fh, **arrays), prefix=".plan-", suffix=".npz.tmp")
            tmp_json = write_temp(d, lambda fh: fh.write(text.encode("utf-8")), prefix=".plan-", suffix=".json.tmp")
            # Both files are complete. Keep the old plan.npz reachable until plan.json is in place.
            if npz.exists():
                backup = str(d / f".plan-{save_id}.npz.bak")
                os.link(npz, backup)
            os.replace(tmp_npz, npz)
            tmp_npz = None
            try:
                os.replace(tmp_json, js)
                tmp_json = None
            except BaseException:
                # put the old plan back (or remove the orphan) so that the folder stays consistent
                if backup is not None:
                    os.replace(backup, npz)
                    backup = None
                else:
                    npz.unlink(missing_ok=True)
                raise
        finally:
            for t in (tmp_npz, tmp_json, backup):
                if t is not None:
                    try:
                        os.unlink(t)
                    except OSError:
                        pass
        return d

    @classmethod
    def load(cls, directory: str | Path, *, verify: bool = False) -> "Plan":
        """Read a plan written by :meth:`save`, checking every field (:func:`check_plan`).

        ``verify``: also fly the plan through the evaluator on its stored scenario
        (:func:`verify_plan`: the terrain is loaded and ITM run, about 2 s) and refuse an ITM
        verdict, margin or cost that differs from the recomputation.

        Raises:
            PlanError: a missing, unreadable, corrupt or mismatched ``plan.json`` / ``plan.npz``,
                or a field of the wrong type, shape or range, or one that disagrees with what the
                positions and velocities give; the message names the field.
        """
        d = Path(directory)
        jpath, npath = d / PLAN_JSON, d / PLAN_NPZ
        if not d.is_dir():
            raise PlanError(f"{d}: no such plan folder")
        for p in (jpath, npath):
            if not p.is_file():
                raise PlanError(f"{p}: missing (a plan folder holds {PLAN_JSON} and {PLAN_NPZ})")
        meta = read_json(jpath, error=PlanError, unreadable="corrupt or unreadable")
        if not isinstance(meta, dict) or meta.get("format") != "skyrelay-plan":
            raise PlanError(f"{jpath}: not a skyrelay plan file")
        if meta.get("format_version") != FORMAT_VERSION:
            raise PlanError(f"{jpath}: format version {meta.get('format_version')!r}, expected {FORMAT_VERSION}")
        try:
            with np.load(npath, allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise PlanError(f"{npath}: corrupt or truncated ({type(exc).__name__}: {exc})") from None
        if str(arrays.get("save_id", "")) != meta.get("save_id"):
            raise PlanError(
                f"{d}: {PLAN_JSON} and {PLAN_NPZ} come from different saves (an interrupted save?); re-run the planner"
            )
        try:
            history = []
            for rs in meta["history"]:
                k = int(rs["index"])
                kw = dict(rs)
                for name in _REC_ARRAYS:
                    kw[name] = arrays.get(f"it{k}/{name}")
                history.append(IterationRecord(**kw))
            plan = cls(
                scenario_name=meta["scenario_name"],
                scenario=meta["scenario"],
                dt_s=float(meta["dt_s"]),
                step_offset=int(meta["step_offset"]),
                positions_m=arrays["positions_m"],
                velocities_mps=arrays["velocities_mps"],
                b_con=arrays["b_con"],
                b_chain=arrays["b_chain"],
                r_con_m=arrays["r_con_m"],
                r_con_next_m=arrays["r_con_next_m"],
                hop_up_itm=arrays["hop_up_itm"],
                margin_db=arrays["margin_db"],
                cost_solver=meta["cost_solver"],
                cost_itm=meta["cost_itm"],
                cost_proxy=meta["cost_proxy"],
                history=history,
                selected_iteration=int(meta["selected_iteration"]),
                termination=meta["termination"],
                message=meta["message"],
                converged=bool(meta["converged"]),
                flags=list(meta["flags"]),
                solver=meta["solver"],
                score_itm=meta["score_itm"],
                score_proxy=meta["score_proxy"],
                dynamics_residual_m=float(meta["dynamics_residual_m"]),
                v_prev_mps=arrays.get("v_prev_mps"),
                total_time_s=float(meta["total_time_s"]),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanError(f"{d}: incomplete plan ({type(exc).__name__}: {exc})") from None
        if not isinstance(plan.scenario, dict):
            raise PlanError(f"{jpath}: scenario must be a mapping, got {type(plan.scenario).__name__}")
        stored = meta.get("scenario_fingerprint")
        if stored is not None and stored != plan.scenario_fingerprint:
            raise PlanError(f"{jpath}: the scenario stored in the plan does not match its fingerprint (edited?)")
        check_plan(plan, where=str(d))
        if verify:
            verify_plan(plan, where=str(d))
        return plan


def validate_plan_arrays(plan: Plan, *, where: str) -> None:
    """Check a plan's arrays: shapes (``positions (N+1, n_p, 3)``, ``velocities (N, n_p, 3)``,
    ``b_chain (N,)``, per-hop arrays ``(n_hops, N)``), finite positions, velocities and radii, and
    positions that follow eq. (2) from the velocities (to 1e-6 m plus 1e-12 relative).

    Raises:
        PlanError: naming ``where`` (a folder, or "plan") and the problem.
    """
    from envs.core.chain import n_directed_hops
    from envs.mission.trajectory import integrate_positions

    v, p = np.asarray(plan.velocities_mps), np.asarray(plan.positions_m)
    if v.ndim != 3 or v.shape[2] != 3 or v.shape[0] < 1:
        raise PlanError(f"{where}: velocities_mps must be (N, n_p, 3) with N >= 1, got shape {v.shape}")
    n, n_p = v.shape[:2]
    n_h = n_directed_hops(n_p)
    shapes = {
        "positions_m": (p.shape, (n + 1, n_p, 3)),
        "b_chain": (np.shape(plan.b_chain), (n,)),
        "b_con": (np.shape(plan.b_con), (n_h, n)),
        "r_con_m": (np.shape(plan.r_con_m), (n_h, n)),
        "hop_up_itm": (np.shape(plan.hop_up_itm), (n_h, n)),
    }
    for name, (got, want) in shapes.items():
        if got != want:
            raise PlanError(f"{where}: {name} has shape {got}, expected {want} (inconsistent arrays)")
    for name in ("positions_m", "velocities_mps", "r_con_m", "b_chain", "b_con"):
        a = np.asarray(getattr(plan, name))
        if a.dtype.kind not in "biuf" or not np.all(np.isfinite(a)):
            raise PlanError(f"{where}: {name} holds NaN, inf or non-numbers")
    if not (math.isfinite(plan.dt_s) and plan.dt_s > 0):
        raise PlanError(f"{where}: dt_s = {plan.dt_s} is not a positive number")
    again = integrate_positions(p[0], v, plan.dt_s)
    off = float(np.max(np.abs(again - p)))
    if off > 1e-6 + 1e-12 * float(np.max(np.abs(p))):
        raise PlanError(
            f"{where}: positions_m do not follow eq. (2) from velocities_mps (off by up to {off:.3g} m)"
        )


_BINARY = ("b_con", "b_chain")
_PER_HOP = ("b_con", "r_con_m", "r_con_next_m", "hop_up_itm", "margin_db")


def check_plan(plan: Plan, *, where: str) -> None:
    """Every field of a loaded plan: :func:`validate_plan_arrays`, then types and ranges (binaries
    in {0, 1}, ``hop_up_itm`` boolean and equal to ``margin_db >= 0``, finite margins and
    non-negative radii, the scalars' types, a known termination, a selected iteration that
    exists), the history's arrays, and the cost terms recomputed from the positions and
    velocities (:func:`check_plan_costs`).

    Raises:
        PlanError: naming ``where`` and the field.
    """
    validate_plan_arrays(plan, where=where)
    _check_plan_arrays(plan, where)
    _check_plan_scalars(plan, where)
    for rec in plan.history:
        _check_record(rec, plan, where)
    check_plan_costs(plan, where=where)


def _check_plan_arrays(plan: Plan, where: str) -> None:
    n, n_h = plan.n_steps, np.shape(plan.b_con)[0]
    for name in ("r_con_next_m", "margin_db"):
        got = np.shape(getattr(plan, name))
        if got != (n_h, n):
            raise PlanError(f"{where}: {name} has shape {got}, expected {(n_h, n)} (inconsistent arrays)")
    for name in _BINARY:
        a = np.asarray(getattr(plan, name))
        if not np.all((a == 0) | (a == 1)):
            raise PlanError(f"{where}: {name} must hold binaries 0 / 1, found {_first_bad(a, (a != 0) & (a != 1))}")
    up = np.asarray(plan.hop_up_itm)
    if up.dtype != np.bool_:
        raise PlanError(f"{where}: hop_up_itm must be boolean, got dtype {up.dtype}")
    for name in ("r_con_next_m", "margin_db"):
        a = np.asarray(getattr(plan, name))
        if a.dtype.kind not in "biuf" or not np.all(np.isfinite(a)):
            raise PlanError(f"{where}: {name} holds NaN, inf or non-numbers")
    for name in ("r_con_m", "r_con_next_m"):
        if np.any(np.asarray(getattr(plan, name)) < 0):
            raise PlanError(f"{where}: {name} holds a negative radius")
    if not np.array_equal(up, np.asarray(plan.margin_db) >= 0):
        raise PlanError(f"{where}: hop_up_itm disagrees with margin_db (a hop is up exactly where its margin is >= 0 dB) "
                        f"at {int(np.sum(up != (np.asarray(plan.margin_db) >= 0)))} (hop, step) pair(s)")
    if plan.v_prev_mps is not None:
        vp = np.asarray(plan.v_prev_mps)
        if vp.shape != (plan.n_uavs, 3) or vp.dtype.kind not in "biuf" or not np.all(np.isfinite(vp)):
            raise PlanError(f"{where}: v_prev_mps must be a finite ({plan.n_uavs}, 3) array, got shape {vp.shape}")


def _first_bad(a: np.ndarray, bad: np.ndarray) -> str:
    idx = tuple(int(i) for i in np.argwhere(bad)[0])
    return f"{a[idx].item()!r} at {idx}"


def _check_plan_scalars(plan: Plan, where: str) -> None:
    from baselines.planner.state import TERMINATIONS

    def real(name: str, value: Any, lo: float | None = None) -> None:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) \
                or (lo is not None and value < lo):
            raise PlanError(f"{where}: {name} must be a finite number{'' if lo is None else f' >= {lo:g}'}, got {value!r}")

    if not isinstance(plan.step_offset, int) or plan.step_offset < 0:
        raise PlanError(f"{where}: step_offset must be an integer >= 0, got {plan.step_offset!r}")
    real("dynamics_residual_m", plan.dynamics_residual_m, 0.0)
    real("total_time_s", plan.total_time_s, 0.0)
    if plan.termination not in TERMINATIONS:
        raise PlanError(f"{where}: termination {plan.termination!r} is not one of {', '.join(TERMINATIONS)}")
    for name in ("scenario_name", "message"):
        if not isinstance(getattr(plan, name), str):
            raise PlanError(f"{where}: {name} must be a string, got {type(getattr(plan, name)).__name__}")
    if not all(isinstance(f, str) for f in plan.flags):
        raise PlanError(f"{where}: flags must be a list of strings")
    for name in ("solver", "score_itm", "score_proxy"):
        if not isinstance(getattr(plan, name), dict):
            raise PlanError(f"{where}: {name} must be a mapping, got {type(getattr(plan, name)).__name__}")
    if plan.history and not 0 <= plan.selected_iteration < len(plan.history):
        raise PlanError(f"{where}: selected_iteration {plan.selected_iteration} is not an iteration of the history "
                        f"(0..{len(plan.history) - 1})")
    for cname in ("cost_solver", "cost_itm", "cost_proxy"):
        c = getattr(plan, cname)
        if not isinstance(c, dict):
            raise PlanError(f"{where}: {cname} must be a mapping of J terms, got {type(c).__name__}")
        for term in (_TERMS if cname != "cost_solver" else ()):
            if term not in c:
                raise PlanError(f"{where}: {cname}.{term} is missing")
        for term, value in c.items():
            if value is not None:
                real(f"{cname}.{term}", value)


def _check_record(rec: IterationRecord, plan: Plan, where: str) -> None:
    at = f"{where}: history[{rec.index}]"
    n, n_p, n_h = plan.n_steps, plan.n_uavs, np.shape(plan.b_con)[0]
    shapes = {"positions_m": (n + 1, n_p, 3), "velocities_mps": (n, n_p, 3), "b_chain": (n,), "b_anchor": (n,),
              "link_floor_m": (n_p, n)}
    if not isinstance(rec.status, str):
        raise PlanError(f"{at}.status must be a string")
    for name, a in rec.arrays().items():
        a = np.asarray(a)
        if a.dtype.kind not in "biuf" or not np.all(np.isfinite(a)):
            raise PlanError(f"{at}.{name} holds NaN, inf or non-numbers")
        if name in _BINARY and not np.all((a == 0) | (a == 1)):
            raise PlanError(f"{at}.{name} must hold binaries 0 / 1, found {_first_bad(a, (a != 0) & (a != 1))}")
        if name in ("hop_up_itm", "failing") and a.dtype != np.bool_:
            raise PlanError(f"{at}.{name} must be boolean, got dtype {a.dtype}")
        want = shapes.get(name, (n_h, n))
        if a.shape != want:
            raise PlanError(f"{at}.{name} has shape {a.shape}, expected {want} (inconsistent arrays)")


_TERMS = ("drag", "acceleration", "gravity", "chain", "total")


def _recomputed_costs(plan: Plan, chain_up: np.ndarray) -> dict[str, float]:
    """J terms of the plan's trajectory with the chain ``chain_up`` ``(N,)`` (what
    :func:`envs.mission.charges.step_charges` charges, from the scenario stored in the plan)."""
    from envs.core.polyhedral import direction_set
    from envs.mission.cost import acceleration_per_step, step_costs, total_costs
    from envs.scenario.model import scenario_from_dict

    sc = scenario_from_dict(plan.scenario)
    r_acc = np.array([u.r_acc for u in sc.uavs], dtype=np.float64).reshape(sc.n_uavs, 3)
    v = np.asarray(plan.velocities_mps, dtype=np.float64)
    costs = step_costs(
        np.asarray(plan.positions_m, dtype=np.float64), v, chain_up,
        v_min_mps=sc.uav_array("v_min_mps"), v_cruise_mps=sc.uav_array("v_cruise_mps"), t_p=sc.uav_array("t_p"),
        r_acc=r_acc, g_p=sc.uav_array("g_p"), gamma_chain=float(sc.milp.gamma_chain),
        vel_directions=direction_set(sc.milp.d_vel), gravity_sign=sc.milp.gravity_sign,
        gravity_last_move_free=plan.step_offset + plan.n_steps >= sc.n_steps,
    )
    if plan.v_prev_mps is not None:
        costs["acceleration"][0] = acceleration_per_step(np.array((plan.v_prev_mps, v[0])), r_acc)[0]
    out = total_costs(costs).as_dict()
    out["gamma_chain"] = float(sc.milp.gamma_chain)
    return out


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-9 * max(1.0, abs(a), abs(b))


def check_plan_costs(plan: Plan, *, where: str) -> None:
    """The stored ``cost_itm`` and ``cost_proxy`` against the J terms recomputed from the positions
    and velocities (drag, acceleration and gravity of both; the ITM chain term from
    ``hop_up_itm``; the proxy's chain term a whole number of ``gamma_chain`` steps; each total
    the sum of its terms), to a relative 1e-9.

    Raises:
        PlanError: naming the field (``cost_itm.total``, ...) and both values.
    """
    again = _recomputed_costs(plan, np.all(np.asarray(plan.hop_up_itm), axis=0))
    gamma = again.pop("gamma_chain")
    for cname in ("cost_itm", "cost_proxy"):
        c = getattr(plan, cname)
        terms = ("drag", "acceleration", "gravity", "chain") if cname == "cost_itm" else ("drag", "acceleration", "gravity")
        for term in terms:
            if not _close(float(c[term]), again[term]):
                raise PlanError(f"{where}: {cname}.{term} = {c[term]!r} does not match the trajectory "
                                f"({again[term]!r} recomputed from positions, velocities and hop_up_itm)")
        k = float(c["chain"]) / gamma if gamma > 0 else 0.0
        if gamma > 0 and (abs(k - round(k)) > 1e-9 * max(1.0, k) or not 0 <= round(k) <= plan.n_steps):
            raise PlanError(f"{where}: {cname}.chain = {c['chain']!r} is not gamma_chain ({gamma:g}) times a step count "
                            f"in 0..{plan.n_steps}")
        total = sum(float(c[t]) for t in ("drag", "acceleration", "gravity", "chain"))
        if not _close(float(c["total"]), total):
            raise PlanError(f"{where}: {cname}.total = {c['total']!r} is not the sum of its terms ({total!r})")


def verify_plan(plan: Plan, *, where: str) -> None:
    """Fly the plan through :func:`envs.mission.evaluate.score` on its stored scenario (terrain
    loaded, ITM with the scenario's default link model, the proxy at :attr:`Plan.r_con_m`) and
    refuse an ITM verdict (``hop_up_itm``), margin (``margin_db``, to 1e-6 dB) or J term
    (``cost_itm``, ``cost_proxy``, to a relative 1e-9) other than the stored one. A plan made
    with a link model other than the scenario's default does not pass.

    Raises:
        PlanError: naming ``where`` and the first field that differs.
    """
    from envs.mission.evaluate import score
    from envs.mission.world import World

    sc = score(World(plan.scenario_object()), plan.positions_m, plan.velocities_mps, r_con_m=plan.r_con_m,
               step_offset=plan.step_offset, v_prev_mps=plan.v_prev_mps, start_tol_m=None)
    up = np.asarray(sc.hop_up_itm, dtype=bool).T
    if not np.array_equal(up, plan.hop_up_itm):
        raise PlanError(f"{where}: hop_up_itm differs from ITM's verdict on the plan's positions at "
                        f"{int(np.sum(up != plan.hop_up_itm))} (hop, step) pair(s)")
    margin = np.asarray(sc.margin_db, dtype=np.float64).T
    off = float(np.max(np.abs(margin - plan.margin_db)))
    if off > 1e-6:
        raise PlanError(f"{where}: margin_db differs from ITM's margins on the plan's positions by up to {off:.3g} dB")
    for cname, mode in (("cost_itm", "itm"), ("cost_proxy", "proxy")):
        again = sc.costs(mode).as_dict()
        for term in _TERMS:
            if not _close(float(getattr(plan, cname)[term]), again[term]):
                raise PlanError(f"{where}: {cname}.{term} = {getattr(plan, cname)[term]!r} differs from the evaluator's "
                                f"{again[term]!r}")


def _plain(obj: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, small arrays to lists, dataclasses to dicts."""
    if obj is None or isinstance(obj, (str, bool)):
        return obj
    if isinstance(obj, (int, np.integer)) and not isinstance(obj, bool):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else (None if math.isnan(f) else f)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, np.ndarray):
        return [_plain(x) for x in obj.tolist()] if obj.ndim else _plain(obj.item())
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(x) for x in obj]
    if hasattr(obj, "__dataclass_fields__"):
        return {f.name: _plain(getattr(obj, f.name)) for f in fields(obj)}
    if hasattr(obj, "model_dump"):
        return _plain(obj.model_dump(mode="json"))
    return str(obj)
