"""Solving a :class:`~baselines.milp.model.MILPModel`: SCIP, HiGHS or CBC through PuLP, with warm starts.

Status. PuLP's ``status`` alone is not trustworthy here: its HiGHS and SCIP interfaces report
"Optimal" when a time limit stops them with an incumbent. We read the solver's own state and report
exactly one of

- ``optimal``: the solver proved optimality within the requested relative gap ``rel_gap``;
- ``feasible``: stopped (time limit, ...) with an incumbent; ``bound`` and ``gap`` are the solver's
  best bound and the gap at that moment;
- ``infeasible``: the solver proved infeasibility;
- ``no_solution``: stopped without an incumbent (typically the time limit);
- ``solver_unavailable``: the solver cannot be run here (message says why);
- ``error``: anything else (message says what), never a partial answer.

Values (positions, ...) are filled only for ``optimal`` and ``feasible``.

Bounds and gaps: SCIP via pyscipopt (``getDualbound``), HiGHS via ``getInfo().mip_dual_bound``, CBC
by parsing its log ("Lower bound:"; when CBC proves optimality the bound is the objective). The
objective's constant sits on a variable fixed at 1 (see :mod:`.model`), so the solvers' figures
are J's. ``gap = (objective - bound) / max(1, |objective|)``
(one definition for all solvers; the solver's native figure is kept in ``solver_gap``).

CBC runs with ``timeMode="cpu"``: PuLP's default ``"elapsed"`` makes the bundled CBC 2.10 segfault
when a short time limit meets a MIP start. (CBC is single-threaded by default, so CPU time is
close to wall time.)

Warm starts. CBC and SCIP take PuLP's ``warmStart=True`` with ``var.setInitialValue`` (CBC reads a
MIP start file, SCIP a partial solution it completes and checks). PuLP 3.3's HiGHS class has no
warm start; we subclass it and pass the values to ``highspy.Highs.setSolution`` before ``run()``.
Integer values are rounded and every value clipped to its bounds.
"""

from __future__ import annotations

import math
import os
import re
import tempfile
import time
import warnings
from dataclasses import asdict, dataclass, field
from typing import Any, Iterable, Literal

import numpy as np
import pulp

from envs.mission.cost import CostTerms, chain_per_step, drag_per_step, gravity_per_step

from .model import MILPModel, clean_start_value

__all__ = [
    "SolverOptions",
    "MILPSolution",
    "solve",
    "SolveStatus",
    "available_solvers",
    "polish_start",
    "polish_starts",
    "lp_relaxation_bound",
]

SolveStatus = Literal["optimal", "feasible", "infeasible", "no_solution", "solver_unavailable", "error"]
SolverName = Literal["SCIP", "HIGHS", "CBC"]


@dataclass(frozen=True)
class SolverOptions:
    """Solver settings.

    Attributes:
        solver: ``"SCIP"`` (default; by far the best at finding plans here), ``"HIGHS"`` or ``"CBC"``.
        time_limit_s: wall-clock limit (None: none).
        rel_gap: relative optimality gap at which the solver may stop (reported as ``optimal``).
        threads: thread count (PuLP's SCIP_PY is single-threaded; ignored there).
        msg: show the solver log.
        seed: random seed passed to the solver (None: solver default).
    """

    solver: str = "SCIP"
    time_limit_s: float | None = None
    rel_gap: float = 1e-4
    threads: int | None = None
    msg: bool = False
    seed: int | None = None

    def __post_init__(self) -> None:
        s = str(self.solver).upper()
        if s not in ("SCIP", "HIGHS", "CBC"):
            raise ValueError(f"solver must be SCIP, HIGHS or CBC, got {self.solver!r}")
        object.__setattr__(self, "solver", s)
        if self.time_limit_s is not None and not (self.time_limit_s > 0):
            raise ValueError(f"time_limit_s must be > 0, got {self.time_limit_s!r}")
        if not (self.rel_gap >= 0):
            raise ValueError(f"rel_gap must be >= 0, got {self.rel_gap!r}")


@dataclass
class MILPSolution:
    """Result of :func:`solve`. Arrays are None unless ``status`` is optimal or feasible."""

    status: SolveStatus
    solver: str
    formulation: str
    objective: float | None = None
    bound: float | None = None
    gap: float | None = None
    solver_gap: float | None = None
    solve_time_s: float = 0.0
    build_time_s: float = 0.0
    n_binaries: int = 0
    n_free_binaries: int = 0
    n_constraints: int = 0
    n_variables: int = 0
    positions_m: np.ndarray | None = None
    velocities_mps: np.ndarray | None = None
    V_approx: np.ndarray | None = None
    b_con: np.ndarray | None = None
    b_chain: np.ndarray | None = None
    cost_terms: CostTerms | None = None
    solver_status: str = ""
    message: str = ""
    warm_start: bool = False
    warm_start_objective: float | None = None
    warm_start_violations: int | None = None
    options: dict[str, Any] = field(default_factory=dict)

    @property
    def has_solution(self) -> bool:
        return self.status in ("optimal", "feasible")

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly dict (arrays as nested lists)."""
        d: dict[str, Any] = {}
        for k, v in self.__dict__.items():
            if isinstance(v, np.ndarray):
                d[k] = v.tolist()
            elif isinstance(v, CostTerms):
                d[k] = v.as_dict()
            else:
                d[k] = v
        return d


def available_solvers() -> dict[str, bool]:
    """Which of the three solvers PuLP can run here."""
    out = {}
    for name in ("SCIP", "HIGHS", "CBC"):
        try:
            out[name] = _is_available(name)
        except Exception:  # noqa: BLE001 - a broken install counts as unavailable
            out[name] = False
    return out


def _is_available(name: str) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return bool(_solver_class(name)(msg=False).available())


def _solver_class(name: str):
    return {"SCIP": pulp.SCIP_PY, "HIGHS": _HiGHSWarm, "CBC": pulp.PULP_CBC_CMD}[name]


class _HiGHSWarm(pulp.HiGHS):
    """PuLP's HiGHS interface plus a MIP start through ``highspy.Highs.setSolution``."""

    def __init__(self, *args: Any, start: dict[pulp.LpVariable, float] | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._start = start

    def callSolver(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        if self._start:
            idx = np.array([v.index for v in self._start], dtype=np.int32)
            vals = np.array(list(self._start.values()), dtype=np.float64)
            lp.solverModel.setSolution(int(idx.size), idx, vals)
        lp.solverModel.run()


def _clean_start(model: MILPModel, values: dict[pulp.LpVariable, float]) -> dict[pulp.LpVariable, float]:
    return {var: clean_start_value(var, x) for var, x in values.items()}


_CBC_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|-?inf|nan)"


def _parse_cbc_log(text: str) -> dict[str, float]:
    out: dict[str, float] = {}
    for key, pat in (
        ("objective", r"Objective value:\s+" + _CBC_NUM),
        ("bound", r"Lower bound:\s+" + _CBC_NUM),
        ("gap", r"Gap:\s+" + _CBC_NUM),
    ):
        m = re.findall(pat, text)
        if m:
            try:
                out[key] = float(m[-1])
            except ValueError:
                pass
    m = re.search(r"Result - (.*)", text)
    if m:
        out["result"] = m.group(1).strip()  # type: ignore[assignment]
    return out


def solve(
    model: MILPModel,
    options: SolverOptions | None = None,
    warm_start: Any = None,
) -> MILPSolution:
    """Solve ``model``; never raises for solver trouble (see the module docstring for statuses).

    Args:
        warm_start: None; a ``(positions (N+1, n_p, 3), velocities (N, n_p, 3))`` trajectory (the
            auxiliaries are completed with :meth:`MILPModel.start_values`); a previous
            :class:`MILPSolution` with a plan (its trajectory is used, re-completed for this model,
            e.g. after R changed); or a dict ``{LpVariable: value}``.
    """
    opts = options or SolverOptions()
    sol = MILPSolution(
        status="error",
        solver=opts.solver,
        formulation=model.formulation,
        build_time_s=model.build_time_s,
        n_binaries=model.n_binaries,
        n_free_binaries=model.n_free_binaries,
        n_constraints=model.n_constraints,
        n_variables=model.n_variables,
        options=asdict(opts),
    )
    try:
        if not _is_available(opts.solver):
            sol.status = "solver_unavailable"
            sol.message = f"{opts.solver} is not available to PuLP here (missing package or binary)"
            return sol
    except Exception as exc:  # noqa: BLE001
        sol.status = "solver_unavailable"
        sol.message = f"{opts.solver} cannot be set up: {type(exc).__name__}: {exc}"
        return sol

    prob = model.problem
    for var in prob.variables():
        var.varValue = None
    start: dict[pulp.LpVariable, float] | None = None
    try:
        if warm_start is not None:
            if isinstance(warm_start, MILPSolution):
                if not warm_start.has_solution:
                    raise ValueError(f"warm start solution has status {warm_start.status!r} and no plan")
                values = model.start_values(warm_start.positions_m, warm_start.velocities_mps)
            elif isinstance(warm_start, dict):
                values = dict(warm_start)
            else:
                pos, vel = warm_start
                values = model.start_values(pos, vel)
            start = _clean_start(model, values)
            sol.warm_start = True
            sol.warm_start_objective = model.objective_of(start)
            sol.warm_start_violations = len(model.start_violations(start))
            for var, x in start.items():
                var.setInitialValue(x)
    except Exception as exc:  # noqa: BLE001
        sol.status = "error"
        sol.message = f"warm start rejected: {type(exc).__name__}: {exc}"
        return sol

    t0 = time.perf_counter()
    log_path = None
    try:
        if opts.solver == "SCIP":
            scip_opts = []
            if opts.seed is not None:
                scip_opts.append(f"randomization/randomseedshift={int(opts.seed)}")
            solver = pulp.SCIP_PY(
                msg=opts.msg,
                timeLimit=opts.time_limit_s,
                gapRel=opts.rel_gap,
                warmStart=start is not None,
                options=scip_opts,
            )
        elif opts.solver == "HIGHS":
            extra = {}
            if opts.seed is not None:
                extra["random_seed"] = int(opts.seed)
            solver = _HiGHSWarm(
                msg=opts.msg,
                timeLimit=opts.time_limit_s,
                gapRel=opts.rel_gap,
                threads=opts.threads,
                start=start,
                **extra,
            )
        else:
            fd, log_path = tempfile.mkstemp(prefix="skyrelay_cbc_", suffix=".log")
            os.close(fd)
            cbc_opts = []
            if opts.seed is not None:
                cbc_opts.append(f"randomCbcSeed {int(opts.seed)}")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DeprecationWarning)  # PULP_CBC_CMD: PuLP 4.0 notice
                solver = pulp.PULP_CBC_CMD(
                    msg=False,
                    timeLimit=opts.time_limit_s,
                    gapRel=opts.rel_gap,
                    threads=opts.threads,
                    warmStart=start is not None,
                    logPath=log_path,
                    options=cbc_opts,
                    # the bundled CBC 2.10 segfaults with "-timeMode elapsed" when a short time
                    # limit meets a MIP start (reproduced at 0.5-1 s); CPU time avoids it
                    timeMode="cpu",
                )
        prob.solve(solver)
        sol.solve_time_s = time.perf_counter() - t0
        _classify(model, opts, sol, log_path)
    except Exception as exc:  # noqa: BLE001
        sol.solve_time_s = time.perf_counter() - t0
        sol.status = "error"
        sol.message = f"{opts.solver} failed: {type(exc).__name__}: {exc}"
        return sol
    finally:
        if log_path is not None:
            try:
                if opts.msg:
                    with open(log_path) as f:
                        print(f.read())
                os.unlink(log_path)
            except OSError:
                pass

    if sol.has_solution:
        bad = _verify(model)
        if bad:
            worst = max(bad, key=lambda b: b[1])
            sol.status = "error"
            sol.message = (
                f"{opts.solver} returned values that violate {len(bad)} rows of the model (worst "
                f"{worst[0]} by {worst[1]:.3g}); not a usable plan"
                + (" (CBC postsolve failure)" if opts.solver == "CBC" else "")
            )
            sol.objective = None
            return sol
        try:
            _extract(model, sol)
        except Exception as exc:  # noqa: BLE001
            sol.status = "error"
            sol.message = f"solver reported a solution but its values are unusable: {exc}"
            for k in ("positions_m", "velocities_mps", "V_approx", "b_con", "b_chain", "cost_terms"):
                setattr(sol, k, None)
    return sol


def _verify(model: MILPModel, tol: float = 1e-5) -> list[tuple[str, float]]:
    """Rows (and bounds) that the solver's values violate by more than ``tol`` relative to the
    row's activity scale; also any variable without a value. Guards against a solver reporting
    garbage (CBC writes an infeasible point when its postsolve fails)."""
    bad: list[tuple[str, float]] = []
    for var in model.problem.variables():
        x = var.varValue
        if x is None or not math.isfinite(x):
            return [(f"value:{var.name}", float("inf"))]
        if var.lowBound is not None and x < var.lowBound - tol * max(1.0, abs(var.lowBound)):
            bad.append((f"lb:{var.name}", var.lowBound - x))
        if var.upBound is not None and x > var.upBound + tol * max(1.0, abs(var.upBound)):
            bad.append((f"ub:{var.name}", x - var.upBound))
    for c in model.problem.constraints():
        terms = [coef * var.varValue for var, coef in c.items()]
        lhs = c.constant + sum(terms)
        scale = tol * max(1.0, abs(c.constant), max((abs(t) for t in terms), default=0.0))
        if c.sense == pulp.LpConstraintLE:
            v = lhs
        elif c.sense == pulp.LpConstraintGE:
            v = -lhs
        else:
            v = abs(lhs)
        if v > scale:
            bad.append((c.name, v))
    return bad


def lp_relaxation_bound(model: MILPModel) -> tuple[float, np.ndarray]:
    """The LP relaxation of the model (every binary in [0, 1]) solved with HiGHS: a lower bound on
    J and the relaxed ``b_chain`` values ``(N,)``. The model's integrality is restored afterwards.

    Raises:
        RuntimeError: the relaxation is not solved to optimality (e.g. infeasible).
    """
    prob = model.problem
    ints = [v for v in prob.variables() if v.cat == pulp.LpInteger]
    try:
        for v in ints:
            v.cat = pulp.LpContinuous
        prob.solve(pulp.HiGHS(msg=False))
        status = pulp.LpStatus[prob.status]
        if status != "Optimal":
            raise RuntimeError(f"LP relaxation: {status}")
        chain = np.array([float(b.varValue or 0.0) for b in model.b_chain])
        return float(pulp.value(prob.objective)), chain
    finally:
        for v in ints:
            v.cat = pulp.LpInteger
        for v in prob.variables():
            v.varValue = None


def polish_starts(
    model: MILPModel,
    starts: list[dict[pulp.LpVariable, float]],
    *,
    time_limit_s: float = 30.0,
    free: Iterable[pulp.LpVariable] | None = None,
) -> list[tuple[dict[pulp.LpVariable, float], float] | None]:
    """Improve feasible starts: fix the binaries at their start values and re-optimise the rest.

    With ``free=None`` every binary is fixed and the remaining LP is solved: the positions,
    velocities and continuous auxiliaries become optimal for each start's combinatorial pattern
    (speed directions, triangles, box sides, chain steps); a constructive plan that flies at full
    speed typically sheds most of its excess drag. With ``free`` (e.g.
    :meth:`MILPModel.connectivity_binaries`) those binaries stay binary and free, and a small MILP is
    solved over the start's neighbourhood: the motion pattern is kept, the trajectory may move
    within it and the chain is re-decided (the planner uses this to carry a plan over to smaller
    radii without losing its chain where a small move restores it).

    One HiGHS model is built and only the binaries' bounds change between starts. Returns
    ``(values, J)`` per start (the best solution found within the time limit, which is optimal for
    the neighbourhood unless the limit stopped it), or None where it fails (e.g. an infeasible
    start). The PuLP model itself is not modified.
    """
    import highspy

    prob = model.problem
    variables = prob.variables()
    out: list[tuple[dict[pulp.LpVariable, float], float] | None] = []
    if not starts:
        return out
    free_set = {v.name for v in free} if free is not None else set()
    try:
        solver = pulp.HiGHS(msg=False, timeLimit=time_limit_s, mip=bool(free_set))
        solver.createAndConfigureSolver(prob)
        solver.buildSolverModel(prob)
        h = prob.solverModel
    except Exception:  # noqa: BLE001
        return [None] * len(starts)
    ints = [v for v in variables if v.cat == pulp.LpInteger and v.name not in free_set]
    idx = np.array([v.index for v in ints], dtype=np.int32)
    lo0 = np.array([0.0 if v.lowBound is None else float(v.lowBound) for v in ints])
    hi0 = np.array([1.0 if v.upBound is None else float(v.upBound) for v in ints])
    found = (highspy.HighsModelStatus.kOptimal, highspy.HighsModelStatus.kTimeLimit)
    for values in starts:
        try:
            x = np.array([float(round(values.get(v, 0.0))) for v in ints])
            x = np.minimum(np.maximum(x, lo0), hi0)
            h.changeColsBounds(int(idx.size), idx, x, x)
            h.run()
            if h.getModelStatus() not in found or h.getInfo().primal_solution_status != 2:  # 2: feasible
                out.append(None)
                continue
            col = np.asarray(h.getSolution().col_value)
            vals = {v: float(col[v.index]) for v in variables}
            for v in variables:
                if v.cat == pulp.LpInteger:
                    vals[v] = float(round(vals[v]))
            out.append((vals, float(h.getInfo().objective_function_value)))
        except Exception:  # noqa: BLE001 - a failed polish only means no improvement
            out.append(None)
    for v in variables:
        v.varValue = None
    return out


def polish_start(
    model: MILPModel,
    values: dict[pulp.LpVariable, float],
    *,
    time_limit_s: float = 30.0,
    free: Iterable[pulp.LpVariable] | None = None,
) -> tuple[dict[pulp.LpVariable, float], float] | None:
    """:func:`polish_starts` for one start."""
    return polish_starts(model, [values], time_limit_s=time_limit_s, free=free)[0]


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _classify(model: MILPModel, opts: SolverOptions, sol: MILPSolution, log_path: str | None) -> None:
    """Set status, objective, bound and gaps from the solver's own state."""
    prob = model.problem
    c = 0.0  # the constant is inside the solver's objective (fixed variable)
    if opts.solver == "SCIP":
        m = prob.solverModel
        st = str(m.getStatus())
        sol.solver_status = st
        nsols = m.getNSols()
        if st in ("optimal", "gaplimit"):
            sol.status = "optimal" if nsols > 0 else "error"
        elif st == "infeasible":
            sol.status = "infeasible"
        elif st in ("unbounded", "inforunbd"):
            sol.status = "error"
            sol.message = f"SCIP reports {st}: the model should be bounded"
        else:
            sol.status = "feasible" if nsols > 0 else "no_solution"
        if nsols > 0:
            sol.objective = _finite(m.getPrimalbound())
            sol.objective = None if sol.objective is None else sol.objective + c
        db = _finite(m.getDualbound())
        sol.bound = None if db is None else db + c
        sol.solver_gap = _finite(m.getGap())
    elif opts.solver == "HIGHS":
        import highspy

        h = prob.solverModel
        ms = h.getModelStatus()
        info = h.getInfo()
        sol.solver_status = str(h.modelStatusToString(ms))
        has = int(info.primal_solution_status) == 2  # kSolutionStatusFeasible
        S = highspy.HighsModelStatus
        if ms == S.kOptimal:
            sol.status = "optimal" if has else "error"
        elif ms == S.kInfeasible:
            sol.status = "infeasible"
        elif ms in (S.kUnbounded, S.kUnboundedOrInfeasible):
            # the model is bounded (all variables are boxed), so this means infeasible
            sol.status = "infeasible" if ms == S.kUnboundedOrInfeasible else "error"
        elif ms in (
            S.kTimeLimit,
            S.kIterationLimit,
            S.kInterrupt,
            S.kHighsInterrupt,
            S.kSolutionLimit,
            S.kObjectiveBound,
            S.kObjectiveTarget,
            S.kMemoryLimit,
        ):
            sol.status = "feasible" if has else "no_solution"
        else:
            sol.status = "error"
            sol.message = f"HiGHS model status {sol.solver_status}"
        if has:
            sol.objective = _finite(info.objective_function_value)
            sol.objective = None if sol.objective is None else sol.objective + c
        db = _finite(info.mip_dual_bound)
        sol.bound = None if db is None else db + c
        sol.solver_gap = _finite(info.mip_gap)
    else:
        st, ss = prob.status, prob.sol_status
        text = ""
        if log_path is not None:
            try:
                with open(log_path) as f:
                    text = f.read()
            except OSError:
                text = ""
        parsed = _parse_cbc_log(text)
        sol.solver_status = str(parsed.get("result", f"pulp status {st}, sol_status {ss}"))
        if st == pulp.LpStatusOptimal and ss == pulp.LpSolutionOptimal:
            sol.status = "optimal"
        elif st == pulp.LpStatusOptimal and ss == pulp.LpSolutionIntegerFeasible:
            sol.status = "feasible"
        elif st == pulp.LpStatusInfeasible:
            sol.status = "infeasible"
        elif st == pulp.LpStatusNotSolved:
            sol.status = "no_solution"
        else:
            sol.status = "error"
            sol.message = f"CBC: pulp status {pulp.LpStatus.get(st, st)}, solution status {ss}"
        if sol.has_solution:
            sol.objective = _finite(pulp.value(prob.objective))
            lo = _finite(parsed.get("objective"))
            if sol.objective is not None and lo is not None and abs(lo - sol.objective) > 1e-6 * max(1.0, abs(lo)):
                sol.status = "error"
                sol.message = (
                    f"CBC's log reports objective {lo:.9g} but its solution file gives {sol.objective:.9g} "
                    "(postsolve failure); not a usable plan"
                )
                sol.objective = None
                return
            if sol.status == "optimal":
                sol.bound = sol.objective if "bound" not in parsed else _finite(parsed["bound"]) + c  # type: ignore[operator]
            elif "bound" in parsed:
                sol.bound = _finite(parsed["bound"] + c)  # type: ignore[operator]
            else:
                sol.message = (sol.message + " CBC log had no bound").strip()
            sol.solver_gap = _finite(parsed.get("gap"))
    if sol.has_solution and sol.objective is not None and sol.bound is not None:
        sol.gap = max(0.0, (sol.objective - sol.bound) / max(1.0, abs(sol.objective)))
    if sol.has_solution and sol.objective is None:
        sol.status = "error"
        sol.message = (sol.message + " solver reported a solution without an objective value").strip()


def _val(x: Any) -> float:
    if isinstance(x, pulp.LpVariable):
        v = x.varValue
        if v is None:
            raise ValueError(f"variable {x.name} has no value")
        return float(v)
    return float(x)


def _extract(model: MILPModel, sol: MILPSolution) -> None:
    inst = model.instance
    n, n_p = inst.n_steps, inst.n_uav
    vec = np.vectorize(_val, otypes=[float])
    P = vec(model.p)
    V = vec(model.v)
    Va = vec(model.V_approx)
    bt = vec(model.b_con_tilde)
    bc = vec(model.b_chain)
    sol.positions_m, sol.velocities_mps, sol.V_approx = P, V, Va
    sol.b_con = np.round(bt).astype(np.int8)
    sol.b_chain = np.round(bc).astype(np.int8)
    acc = 0.0
    for arr in (model.w_acc, model.w_acc_prev):
        if arr is None:
            continue
        for idx in np.ndindex(arr.shape):
            if arr[idx] is not None:
                acc += float(inst.r_acc[idx[-2], idx[-1]]) * _val(arr[idx])
    sol.cost_terms = CostTerms(
        drag=float(np.sum(drag_per_step(Va, inst.v_cruise_mps, inst.t_p))),
        acceleration=acc,
        gravity=float(np.sum(gravity_per_step(
            P, inst.g_p, inst.gravity_sign, last_move_free=inst.gravity_last_move_free  # type: ignore[arg-type]
        ))),
        chain=float(np.sum(chain_per_step(bc, inst.gamma_chain))),
    )
