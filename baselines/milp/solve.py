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

Solver errors. A solver that fails (an option it rejects, a crash) gives ``error`` with the
solver's own words in ``message`` (HiGHS's log is read for its ERROR lines); ``error`` never
says "time limit". Every solver runs with the planner's default options (``configs/planner.yaml``:
30 s, 1 % gap, one thread).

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
import numbers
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
SOLVERS: tuple[SolverName, ...] = ("SCIP", "HIGHS", "CBC")
SCIP_EMPHASES = ("feasibility", "optimality", "heuristics")


@dataclass(frozen=True)
class SolverOptions:
    """Solver settings.

    Attributes:
        solver: ``"SCIP"`` (default; by far the best at finding plans here), ``"HIGHS"`` or ``"CBC"``.
        time_limit_s: wall-clock limit per solve, seconds: a finite number > 0, or None for no limit
            (``inf`` is rejected rather than passed on: SCIP and CBC take no infinite limit, and
            None says "no limit" in one way only).
        rel_gap: relative optimality gap at which the solver may stop (reported as ``optimal``).
        threads: thread count, an integer >= 1 or None for the solver's default (PuLP's SCIP_PY is
            single-threaded and ignores it; for HiGHS it re-creates HiGHS's process-wide thread
            pool, see :class:`_HiGHSWarm`).
        msg: show the solver log.
        seed: random seed passed to the solver (None: solver default).
        stall_s: SCIP only: stop once the solve has gone this many seconds (of SCIP's solving
            time) without a new incumbent, counted from its start (where the warm start is the
            incumbent) or its last improvement; the result is ``feasible`` with the incumbent and
            its gap, ``solver_status`` ``"stalled"``. A solve without an incumbent never stalls:
            it searches on to ``time_limit_s``. None: no such stop. The other solvers ignore it.
        emphasis: SCIP only: one of SCIP's emphasis settings, ``"feasibility"``, ``"optimality"``
            or ``"heuristics"`` (its aggressive primal heuristics), applied before the solve; None:
            SCIP's defaults. The other solvers ignore it.
        branch_chain_first: SCIP only: branch on ``b_chain`` first (priority 2), then on the
            other connectivity binaries (``b~``, ``b_pqikl``, ``b_anchor``; priority 1), then on the
            rest (SCIP's default 0). The other solvers ignore it.
    """

    solver: str = "SCIP"
    time_limit_s: float | None = None
    rel_gap: float = 1e-4
    threads: int | None = None
    msg: bool = False
    seed: int | None = None
    stall_s: float | None = None
    emphasis: str | None = None
    branch_chain_first: bool = False

    def __post_init__(self) -> None:
        s = str(self.solver).upper()
        if s not in SOLVERS:
            raise ValueError(f"solver must be SCIP, HIGHS or CBC, got {self.solver!r}")
        object.__setattr__(self, "solver", s)
        t = self.time_limit_s
        if t is not None:
            if isinstance(t, bool) or not isinstance(t, numbers.Real) or not math.isfinite(t) or not t > 0:
                raise ValueError(
                    f"time_limit_s must be a finite number of seconds > 0, or None for no limit; got {t!r}"
                )
            object.__setattr__(self, "time_limit_s", float(t))
        if not (self.rel_gap >= 0):
            raise ValueError(f"rel_gap must be >= 0, got {self.rel_gap!r}")
        st = self.stall_s
        if st is not None and (isinstance(st, bool) or not isinstance(st, numbers.Real) or not math.isfinite(st) or not st > 0):
            raise ValueError(f"stall_s must be a finite number of seconds > 0, or None; got {st!r}")
        th = self.threads
        if th is not None and (isinstance(th, bool) or not isinstance(th, numbers.Integral) or th < 1):
            raise ValueError(f"threads must be an integer >= 1 or None, got {th!r}")
        if self.emphasis is not None and self.emphasis not in SCIP_EMPHASES:
            raise ValueError(f"emphasis must be one of {', '.join(SCIP_EMPHASES)} or None, got {self.emphasis!r}")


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
    b_anchor: np.ndarray | None = None
    cost_terms: CostTerms | None = None
    solver_status: str = ""
    message: str = ""
    warm_start: bool = False
    warm_start_objective: float | None = None
    warm_start_violations: int | None = None
    warm_start_accepted: bool | None = None
    solver_own_s: float | None = None
    first_incumbent_s: float | None = None
    incumbent_s: float | None = None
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
    for name in SOLVERS:
        try:
            out[name] = _is_available(name)
        except Exception:  # noqa: BLE001 - a broken install counts as unavailable
            out[name] = False
    return out


def _is_available(name: str) -> bool:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return bool(_solver_class(name)(msg=False).available())


def _solver_class(name: str) -> type:
    return {"SCIP": pulp.SCIP_PY, "HIGHS": _HiGHSWarm, "CBC": pulp.PULP_CBC_CMD}[name]


class _HiGHSWarm(pulp.HiGHS):
    """PuLP's HiGHS interface plus a MIP start, a log file and a working ``threads`` option.

    - MIP start: the values go to ``highspy.Highs.setSolution`` before ``run()``.
    - Log: HiGHS writes its log to ``log_path`` (also to the console with ``msg``), so that an
      error HiGHS reports (e.g. a rejected option) reaches :attr:`MILPSolution.message`.
    - Threads: HiGHS runs every solve of the process on one thread pool, created by the first
      solve; a later solve that asks for another ``threads`` value fails ("the scheduler has
      already been initialized"). With ``threads`` given, the pool is reset before the solve so
      that the value takes effect (solves of this module run one at a time).
    """

    def __init__(
        self,
        *args: Any,
        start: dict[pulp.LpVariable, float] | None = None,
        log_path: str | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(*args, **kwargs)
        self._start = start
        self._log_path = log_path
        self.run_status: Any = None

    def createAndConfigureSolver(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        super().createAndConfigureSolver(lp)
        if self._log_path is not None:
            h = lp.solverModel
            h.setOptionValue("output_flag", True)
            h.setOptionValue("log_to_console", bool(self.msg))
            h.setOptionValue("log_file", self._log_path)

    def callSolver(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        import highspy

        if self.threads is not None:
            highspy.Highs.resetGlobalScheduler(True)
        if self._start:
            idx = np.array([v.index for v in self._start], dtype=np.int32)
            vals = np.array(list(self._start.values()), dtype=np.float64)
            lp.solverModel.setSolution(int(idx.size), idx, vals)
        self.run_status = lp.solverModel.run()


class _SCIPWarm(pulp.SCIP_PY):
    """PuLP's SCIP interface with the warm start given as a *complete* solution.

    PuLP hands SCIP a start as a partial solution, which SCIP completes with a sub-MIP after its
    presolve (heuristic ``completesol``); every variable has a value here, so the start goes in
    as a full solution (``createSol`` / ``addSol``), which SCIP checks against the original
    problem before presolving and, when feasible, keeps as its first incumbent at time 0.
    """

    def __init__(self, *args: Any, start: dict[pulp.LpVariable, float] | None = None, stall_s: float | None = None,
                 emphasis: str | None = None, priorities: dict[pulp.LpVariable, int] | None = None,
                 **kwargs: Any) -> None:
        super().__init__(*args, warmStart=False, **kwargs)
        self._start = start
        self._stall_s = stall_s
        self._emphasis = emphasis
        self._priorities = priorities or {}
        self.stalled = False

    def callSolver(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        """Solve; with a stall stop, in slices: SCIP stops at ``stall_s`` past its last new
        incumbent (a time limit, which SCIP honours within the root's separation rounds too),
        and resumes the same search when an incumbent came within the slice."""
        m = lp.solverModel
        if self._stall_s is None:
            m.optimize()
            return
        full = float(self.timeLimit) if self.timeLimit is not None else math.inf
        stall = float(self._stall_s)
        last = 0.0
        while True:
            m.setParam("limits/time", min(last + stall, full))
            m.optimize()
            now = float(m.getSolvingTime())
            if str(m.getStatus()) != "timelimit" or now >= full - 1e-6:
                return
            if m.getNSols() == 0:
                last = now  # no incumbent yet: nothing to stall on, search on
                continue
            last = max(last, float(m.getSolTime(m.getBestSol())))
            if now - last >= stall - 1e-6:
                self.stalled = True
                return

    def buildSolverModel(self, lp: pulp.LpProblem) -> None:  # noqa: N802 (PuLP's name)
        super().buildSolverModel(lp)
        m = lp.solverModel
        if self._emphasis is not None:
            from pyscipopt import SCIP_PARAMEMPHASIS, SCIP_PARAMSETTING

            if self._emphasis == "heuristics":
                m.setHeuristics(SCIP_PARAMSETTING.AGGRESSIVE)
            else:
                m.setEmphasis(getattr(SCIP_PARAMEMPHASIS, self._emphasis.upper()))
        for var, prio in self._priorities.items():
            sv = getattr(var, "solverVar", None)
            if sv is not None:
                m.chgVarBranchPriority(sv, int(prio))
        if self._start:
            s = m.createSol()
            for var, x in self._start.items():
                sv = getattr(var, "solverVar", None)
                if sv is not None:
                    m.setSolVal(s, sv, float(x))
            m.addSol(s, free=True)


def _scip_times(prob: pulp.LpProblem, start_objective: float | None) -> tuple[float | None, float | None, float | None, bool | None]:
    """SCIP's own solving time, the times (s from SCIP's start) of its earliest stored solution and
    of the best one, and whether the warm start was accepted: a stored solution with the start's
    objective, or a first incumbent at time 0 no worse than the start (None without a start)."""
    m = prob.solverModel
    try:
        own = float(m.getSolvingTime())
        sols = list(m.getSols())
        times = [(float(m.getSolTime(q)), float(m.getSolObjVal(q))) for q in sols]
        best = float(m.getSolTime(m.getBestSol())) if sols else None
    except Exception:  # noqa: BLE001 - timings are a report, never a failure
        return None, None, None, None
    first = min(t for t, _ in times) if times else None
    accepted = None
    if start_objective is not None:
        tol = 1e-6 * max(1.0, abs(start_objective))
        accepted = any(abs(j - start_objective) <= tol for _, j in times) or any(
            t == 0.0 and j <= start_objective + tol for t, j in times)
    return own, first, best, accepted


@dataclass
class _Outcome:
    """What one solver run reports, read from the solver's own state (see the module docstring).

    ``objective`` and ``bound`` are J values (the objective constant is inside the model);
    ``solver_gap`` is the solver's native gap figure.
    """

    status: SolveStatus
    solver_status: str
    objective: float | None = None
    bound: float | None = None
    solver_gap: float | None = None
    message: str = ""

    def finished(self) -> "_Outcome":
        """The outcome with the rule every solver shares: a solution needs an objective value."""
        if self.status in ("optimal", "feasible") and self.objective is None:
            self.status = "error"
            self.message = _join(self.message, "solver reported a solution without an objective value")
        return self


@dataclass(frozen=True)
class _CBCLog:
    """The figures CBC prints at the end of its log (NaN / None where absent)."""

    objective: float | None
    bound: float | None
    gap: float | None
    result: str | None


_CBC_NUM = r"([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|-?inf|nan)"


def _parse_cbc_log(text: str) -> _CBCLog:
    def last(label: str) -> float | None:
        found = re.findall(label + r":\s+" + _CBC_NUM, text)
        return _finite(found[-1]) if found else None

    m = re.search(r"Result - (.*)", text)
    return _CBCLog(
        objective=last("Objective value"),
        bound=last("Lower bound"),
        gap=last("Gap"),
        result=m.group(1).strip() if m else None,
    )


def solve(
    model: MILPModel,
    options: SolverOptions | None = None,
    warm_start: Any = None,
) -> MILPSolution:
    """Solve ``model``; never raises for solver trouble (see the module docstring for statuses).

    Steps: check that the solver runs here; turn the warm start into values of every variable;
    run the solver and read its own status; check the values it returns against every row; read
    the plan off the variables.

    Args:
        warm_start: None; a ``(positions (N+1, n_p, 3), velocities (N, n_p, 3))`` trajectory (the
            auxiliaries are completed with :meth:`MILPModel.start_values`); a previous
            :class:`MILPSolution` with a plan (its trajectory is used, re-completed for this model,
            e.g. after R changed); or a dict ``{LpVariable: value}``.
    """
    opts = options or SolverOptions()
    sol = _empty_solution(model, opts)
    unavailable = _unavailable_reason(opts.solver)
    if unavailable:
        sol.status, sol.message = "solver_unavailable", unavailable
        return sol
    for var in model.problem.variables():
        var.varValue = None
    try:
        start = _start_assignment(model, warm_start)
    except Exception as exc:  # noqa: BLE001
        sol.message = f"warm start rejected: {type(exc).__name__}: {exc}"
        return sol
    if start is not None:
        sol.warm_start = True
        sol.warm_start_objective = model.objective_of(start)
        sol.warm_start_violations = len(model.start_violations(start))
        for var, x in start.items():
            var.setInitialValue(x)
    t0 = time.perf_counter()
    try:
        outcome = _run_solver(model, opts, start)
    except Exception as exc:  # noqa: BLE001
        outcome = _Outcome("error", "", message=f"{opts.solver} failed: {type(exc).__name__}: {exc}")
    sol.solve_time_s = time.perf_counter() - t0
    if opts.solver == "SCIP" and getattr(model.problem, "solverModel", None) is not None:
        sol.solver_own_s, sol.first_incumbent_s, sol.incumbent_s, sol.warm_start_accepted = _scip_times(
            model.problem, sol.warm_start_objective if start is not None else None)
    _record_outcome(sol, outcome)
    if sol.has_solution:
        _accept_values(model, opts, sol)
    return sol


def _empty_solution(model: MILPModel, opts: SolverOptions) -> MILPSolution:
    """The result record before the solve: status ``error`` until the solver says otherwise."""
    return MILPSolution(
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


def _unavailable_reason(name: str) -> str:
    """Why ``name`` cannot run here ("" if it can)."""
    try:
        if _is_available(name):
            return ""
        return f"{name} is not available to PuLP here (missing package or binary)"
    except Exception as exc:  # noqa: BLE001
        return f"{name} cannot be set up: {type(exc).__name__}: {exc}"


def _start_assignment(model: MILPModel, warm_start: Any) -> dict[pulp.LpVariable, float] | None:
    """Values of every variable from a warm start (see :func:`solve`), cleaned for the solver."""
    if warm_start is None:
        return None
    if isinstance(warm_start, MILPSolution):
        if not warm_start.has_solution:
            raise ValueError(f"warm start solution has status {warm_start.status!r} and no plan")
        values = model.start_values(warm_start.positions_m, warm_start.velocities_mps)
    elif isinstance(warm_start, dict):
        values = dict(warm_start)
    else:
        pos, vel = warm_start
        values = model.start_values(pos, vel)
    return {var: clean_start_value(var, x) for var, x in values.items()}


def _run_solver(model: MILPModel, opts: SolverOptions, start: dict[pulp.LpVariable, float] | None) -> _Outcome:
    """One solve with the chosen solver; its log goes to a temporary file (printed with ``msg``
    for CBC, whose log file replaces the console) and is read for what the solver reports."""
    prob = model.problem
    if opts.solver == "SCIP":
        solver = _scip_solver(opts, start, _branch_priorities(model) if opts.branch_chain_first else None)
        prob.solve(solver)
        out = _classify_scip(prob)
        if solver.stalled and out.solver_status == "timelimit":
            out.solver_status = "stalled"
            out.message = _join(out.message, f"stopped after {opts.stall_s:g} s without a new incumbent")
        return out
    fd, log_path = tempfile.mkstemp(prefix=f"skyrelay_{opts.solver.lower()}_", suffix=".log")
    os.close(fd)
    try:
        if opts.solver == "HIGHS":
            solver = _highs_solver(opts, start, log_path)
            prob.solve(solver)
            return _classify_highs(prob, solver.run_status, _read_text(log_path))
        prob.solve(_cbc_solver(opts, warm=start is not None, log_path=log_path))
        text = _read_text(log_path)
        if opts.msg:
            print(text)
        return _classify_cbc(prob, text)
    finally:
        try:
            os.unlink(log_path)
        except OSError:
            pass


def _scip_solver(opts: SolverOptions, start: dict[pulp.LpVariable, float] | None,
                 priorities: dict[pulp.LpVariable, int] | None = None) -> _SCIPWarm:
    scip_opts = [] if opts.seed is None else [f"randomization/randomseedshift={int(opts.seed)}"]
    return _SCIPWarm(msg=opts.msg, timeLimit=opts.time_limit_s, gapRel=opts.rel_gap, start=start, stall_s=opts.stall_s,
                     emphasis=opts.emphasis, priorities=priorities, options=scip_opts)


def _branch_priorities(model: MILPModel) -> dict[pulp.LpVariable, int]:
    """SCIP branching priorities of :attr:`SolverOptions.branch_chain_first`: ``b_chain`` 2, the
    other connectivity binaries 1."""
    out = {v: 1 for v in model.connectivity_binaries()}
    out.update({v: 2 for v in model.b_chain if v is not None})
    return out


def _highs_solver(opts: SolverOptions, start: dict[pulp.LpVariable, float] | None, log_path: str) -> _HiGHSWarm:
    extra = {} if opts.seed is None else {"random_seed": int(opts.seed)}
    return _HiGHSWarm(
        msg=opts.msg,
        timeLimit=opts.time_limit_s,
        gapRel=opts.rel_gap,
        threads=opts.threads,
        start=start,
        log_path=log_path,
        **extra,
    )


def _cbc_solver(opts: SolverOptions, *, warm: bool, log_path: str) -> pulp.PULP_CBC_CMD:
    cbc_opts = [] if opts.seed is None else [f"randomCbcSeed {int(opts.seed)}"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # PULP_CBC_CMD: PuLP 4.0 notice
        return pulp.PULP_CBC_CMD(
            msg=False,
            timeLimit=opts.time_limit_s,
            gapRel=opts.rel_gap,
            threads=opts.threads,
            warmStart=warm,
            logPath=log_path,
            options=cbc_opts,
            # the bundled CBC 2.10 segfaults with "-timeMode elapsed" when a short time
            # limit meets a MIP start (reproduced at 0.5-1 s); CPU time avoids it
            timeMode="cpu",
        )


def _read_text(path: str) -> str:
    try:
        with open(path) as f:
            return f.read()
    except OSError:
        return ""


def _classify_scip(prob: pulp.LpProblem) -> _Outcome:
    """SCIP's status, primal and dual bound and gap (pyscipopt)."""
    m = prob.solverModel
    st = str(m.getStatus())
    has = m.getNSols() > 0
    out = _Outcome("error", st, message="")
    if st in ("optimal", "gaplimit"):
        out.status = "optimal" if has else "error"
    elif st == "infeasible":
        out.status = "infeasible"
    elif st in ("unbounded", "inforunbd"):
        out.message = f"SCIP reports {st}: the model should be bounded"
    else:
        out.status = "feasible" if has else "no_solution"
    out.objective = _finite(m.getPrimalbound()) if has else None
    out.bound = _finite(m.getDualbound())
    out.solver_gap = _finite(m.getGap())
    return out.finished()


def _highs_errors(log_text: str) -> str:
    """The ERROR lines of a HiGHS log, joined (what HiGHS says went wrong)."""
    lines = [ln.split("ERROR:", 1)[1].strip() for ln in log_text.splitlines() if "ERROR:" in ln]
    return "; ".join(lines)


def _classify_highs(prob: pulp.LpProblem, run_status: Any, log_text: str) -> _Outcome:
    """HiGHS's model status, objective, MIP dual bound and gap (highspy); a failed ``run()`` is
    reported with HiGHS's own error text."""
    import highspy

    h = prob.solverModel
    S = highspy.HighsModelStatus
    ms = h.getModelStatus()
    info = h.getInfo()
    out = _Outcome("error", str(h.modelStatusToString(ms)))
    has = int(info.primal_solution_status) == 2  # kSolutionStatusFeasible
    stopped = (
        S.kTimeLimit, S.kIterationLimit, S.kInterrupt, S.kHighsInterrupt,
        S.kSolutionLimit, S.kObjectiveBound, S.kObjectiveTarget, S.kMemoryLimit,
    )  # fmt: skip
    if run_status == highspy.HighsStatus.kError:
        out.message = f"HiGHS error: {_highs_errors(log_text) or 'run() failed (no message in its log)'}"
        return out
    if ms == S.kOptimal:
        out.status = "optimal" if has else "error"
    elif ms in (S.kInfeasible, S.kUnboundedOrInfeasible):
        # the model is bounded (all variables are boxed), so "unbounded or infeasible" is infeasible
        out.status = "infeasible"
    elif ms in stopped:
        out.status = "feasible" if has else "no_solution"
    else:
        out.message = f"HiGHS model status {out.solver_status}"
    out.objective = _finite(info.objective_function_value) if has else None
    out.bound = _finite(info.mip_dual_bound)
    out.solver_gap = _finite(info.mip_gap)
    return out.finished()


def _classify_cbc(prob: pulp.LpProblem, log_text: str) -> _Outcome:
    """CBC's status from PuLP's status pair; objective from the solution file, bound and gap from
    the log. A log objective that disagrees with the solution file is CBC's postsolve failure."""
    st, ss = prob.status, prob.sol_status
    log = _parse_cbc_log(log_text)
    out = _Outcome("error", log.result or f"pulp status {st}, sol_status {ss}")
    if st == pulp.LpStatusOptimal and ss == pulp.LpSolutionOptimal:
        out.status = "optimal"
    elif st == pulp.LpStatusOptimal and ss == pulp.LpSolutionIntegerFeasible:
        out.status = "feasible"
    elif st == pulp.LpStatusInfeasible:
        out.status = "infeasible"
    elif st == pulp.LpStatusNotSolved:
        out.status = "no_solution"
    else:
        out.message = f"CBC: pulp status {pulp.LpStatus.get(st, st)}, solution status {ss}"
    if out.status not in ("optimal", "feasible"):
        return out
    out.objective = _finite(pulp.value(prob.objective))
    if out.objective is not None and log.objective is not None and (
        abs(log.objective - out.objective) > 1e-6 * max(1.0, abs(log.objective))
    ):
        out.status = "error"
        out.message = (
            f"CBC's log reports objective {log.objective:.9g} but its solution file gives "
            f"{out.objective:.9g} (postsolve failure); not a usable plan"
        )
        out.objective = None
        return out
    if log.bound is not None:
        out.bound = log.bound
    elif out.status == "optimal":
        out.bound = out.objective
    else:
        out.message = "CBC log had no bound"
    out.solver_gap = log.gap
    return out.finished()


def _record_outcome(sol: MILPSolution, out: _Outcome) -> None:
    """Copy a solver outcome into the result; ``gap`` in the one definition of the module docstring."""
    sol.status, sol.solver_status, sol.message = out.status, out.solver_status, out.message
    sol.objective, sol.bound, sol.solver_gap = out.objective, out.bound, out.solver_gap
    if sol.has_solution and sol.objective is not None and sol.bound is not None:
        sol.gap = max(0.0, (sol.objective - sol.bound) / max(1.0, abs(sol.objective)))


def _accept_values(model: MILPModel, opts: SolverOptions, sol: MILPSolution) -> None:
    """Check the solver's values against every row (:func:`_verify`) and read the plan off them;
    a solution that fails either becomes an ``error`` without values."""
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
        return
    try:
        _extract(model, sol)
    except Exception as exc:  # noqa: BLE001
        sol.status = "error"
        sol.message = f"solver reported a solution but its values are unusable: {exc}"
        for k in ("positions_m", "velocities_mps", "V_approx", "b_con", "b_chain", "b_anchor", "cost_terms"):
            setattr(sol, k, None)


def _join(*parts: str) -> str:
    return " ".join(p for p in parts if p).strip()


def _verify(model: MILPModel, tol: float = 1e-5) -> list[tuple[str, float]]:
    """Rows (and bounds) that the solver's values violate by more than ``tol`` relative to the
    row's activity scale (its constant and its largest term); also any variable without a value.
    Guards against a solver reporting garbage (CBC writes an infeasible point when its postsolve
    fails)."""
    snap = model.snapshot()
    x = np.array([np.nan if v.varValue is None else float(v.varValue) for v in snap.variables])
    bad_value = ~np.isfinite(x)
    if np.any(bad_value):
        return [(f"value:{snap.variables[int(np.argmax(bad_value))].name}", float("inf"))]
    bad: list[tuple[str, float]] = []
    lo, hi = snap.bounds()
    with np.errstate(invalid="ignore"):
        below = lo - x > tol * np.maximum(1.0, np.abs(lo))
        above = x - hi > tol * np.maximum(1.0, np.abs(hi))
    for j in np.nonzero(below | above)[0]:
        if below[j]:
            bad.append((f"lb:{snap.variables[j].name}", float(lo[j] - x[j])))
        if above[j]:
            bad.append((f"ub:{snap.variables[j].name}", float(x[j] - hi[j])))
    excess = snap.row_excess(x)
    scale = tol * np.maximum(np.maximum(1.0, np.abs(snap.constant)), snap.row_term_scale(x))
    bad.extend((snap.names[r], float(excess[r])) for r in np.nonzero(excess > scale)[0])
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
    max_nodes: int | None = None,
    sub_mips: bool = True,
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

    The HiGHS model is the model's row matrix (:meth:`.matrix.RowMatrix.highs`), built once per
    row set and kept: between starts, and between calls while the rows stay, only column bounds
    and integrality change (each solve starts afresh: no basis is carried from one start's
    fixings to another's). ``max_nodes`` (with ``free``) stops each MILP after that many
    branch-and-bound nodes (1: the root node, its cuts and heuristics run to their end): a fixed
    amount of work, so the result does not depend on the machine's load as long as
    ``time_limit_s`` (then a safety limit) does not stop it first. Returns
    ``(values, J)`` per start (the best solution found within the limits, which is optimal for
    the neighbourhood unless a limit stopped it), or None where it fails (e.g. an infeasible
    start). ``sub_mips=False`` (with ``free``) turns off HiGHS's RINS and RENS heuristics, sub-MIPs
    that cost most of a root node's time on the planner's carry-overs. The PuLP model itself is not
    modified.
    """
    import highspy

    out: list[tuple[dict[pulp.LpVariable, float], float] | None] = []
    if not starts:
        return out
    free_set = {v.name for v in free} if free is not None else set()
    try:
        h, snap = model.rows.highs()
        variables = snap.variables
        integer = snap.integer()
        is_free = np.array([v.name in free_set for v in variables], dtype=bool)
        lo, hi = snap.bounds()
        fixed = integer & ~is_free
        lo_f = np.where(np.isfinite(lo[fixed]), lo[fixed], 0.0)
        hi_f = np.where(np.isfinite(hi[fixed]), hi[fixed], 1.0)
        cols = np.arange(len(variables), dtype=np.int32)
        kind = np.where(integer & is_free, int(highspy.HighsVarType.kInteger), int(highspy.HighsVarType.kContinuous))
        h.changeColsIntegrality(int(cols.size), cols, kind.astype(np.uint8))
        h.setOptionValue("time_limit", float(time_limit_s))
        # the kept model keeps its options: set the node limit on every call (HiGHS's default: none)
        h.setOptionValue("mip_max_nodes", int(max_nodes) if max_nodes is not None and free_set else highspy.kHighsIInf)
        for heuristic in ("mip_heuristic_run_rins", "mip_heuristic_run_rens"):  # HiGHS's default: on
            h.setOptionValue(heuristic, bool(sub_mips) or not free_set)
    except Exception:  # noqa: BLE001
        return [None] * len(starts)
    status = highspy.HighsModelStatus
    found = (status.kOptimal, status.kTimeLimit, status.kSolutionLimit)  # kSolutionLimit: the node limit
    fixed_vars = [v for v, f in zip(variables, fixed) if f]
    for values in starts:
        try:
            x = np.array([float(round(values.get(v, 0.0))) for v in fixed_vars])
            x = np.minimum(np.maximum(x, lo_f), hi_f)
            col_lo, col_hi = lo.copy(), hi.copy()
            col_lo[fixed], col_hi[fixed] = x, x
            h.changeColsBounds(int(cols.size), cols, col_lo, col_hi)
            h.clearSolver()  # a basis kept from another start's fixings can cost HiGHS 30x the time of a fresh one
            if free_set:
                # the start itself is the MILP's first incumbent (its binaries rounded, all values within bounds)
                x0 = np.array([float(values.get(v, 0.0)) for v in variables])
                x0 = np.where(integer, np.round(x0), x0)
                x0 = np.minimum(np.maximum(x0, col_lo), col_hi)
                h.setSolution(int(cols.size), cols, x0)
            t_run = time.perf_counter()
            try:
                h.run()
            finally:
                model.polish_solver_s += time.perf_counter() - t_run
            if h.getModelStatus() not in found or h.getInfo().primal_solution_status != 2:  # 2: feasible
                out.append(None)
                continue
            col = np.asarray(h.getSolution().col_value)
            col = np.where(integer, np.round(col), col)
            vals = dict(zip(variables, col.tolist()))
            out.append((vals, float(h.getInfo().objective_function_value)))
        except Exception:  # noqa: BLE001 - a failed polish only means no improvement
            out.append(None)
    return out


def polish_start(
    model: MILPModel,
    values: dict[pulp.LpVariable, float],
    *,
    time_limit_s: float = 30.0,
    free: Iterable[pulp.LpVariable] | None = None,
    max_nodes: int | None = None,
    sub_mips: bool = True,
) -> tuple[dict[pulp.LpVariable, float], float] | None:
    """:func:`polish_starts` for one start."""
    return polish_starts(model, [values], time_limit_s=time_limit_s, free=free, max_nodes=max_nodes,
                         sub_mips=sub_mips)[0]


def _finite(x: Any) -> float | None:
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _val(x: Any) -> float:
    if isinstance(x, pulp.LpVariable):
        v = x.varValue
        if v is None:
            raise ValueError(f"variable {x.name} has no value")
        return float(v)
    return float(x)


def _extract(model: MILPModel, sol: MILPSolution) -> None:
    """Arrays of the plan and its cost terms from the variables' values."""
    inst = model.instance
    vec = np.vectorize(_val, otypes=[float])
    P = vec(model.p)
    V = vec(model.v)
    Va = vec(model.V_approx)
    bt = vec(model.b_con_tilde)
    bc = vec(model.b_chain)
    sol.positions_m, sol.velocities_mps, sol.V_approx = P, V, Va
    sol.b_con = np.round(bt).astype(np.int8)
    sol.b_chain = np.round(bc).astype(np.int8)
    sol.b_anchor = np.round(vec(model.b_anchor)).astype(np.int8) if model.b_anchor is not None else None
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
