"""Solving: the three solvers and both formulations agree; statuses; warm starts; J = envs.mission.cost."""

from __future__ import annotations

import json

import numpy as np
import pulp
import pytest

from baselines.milp.check import check_solution
from baselines.milp.constructive import constructive_start
from baselines.milp.model import build_model
from baselines.milp.solve import MILPSolution, SolverOptions, available_solvers, solve
from baselines.milp.synthetic import small_instance, synthetic_instance

GAP = 1e-7
REL = 1e-5  # J agreement across solvers / formulations (solver tolerances are ~1e-6 absolute)


@pytest.fixture(scope="module")
def inst():
    return small_instance(6, 1950.0)


@pytest.fixture(scope="module")
def start(inst):
    return constructive_start(inst)


_CACHE: dict = {}


def _solve(inst, start, formulation="compact", solver="SCIP", pre=False, key=None, **kw) -> MILPSolution:
    k = key or (formulation, solver, pre)
    if k not in _CACHE:
        m = build_model(inst, formulation=formulation, preprocess_comm=pre, preprocess_tin=pre, **kw)
        _CACHE[k] = solve(m, SolverOptions(solver=solver, rel_gap=GAP, time_limit_s=60), warm_start=start)
    return _CACHE[k]


def _assert_good(inst, sol):
    assert sol.status == "optimal", (sol.status, sol.message)
    chk = check_solution(inst, sol)
    assert chk.ok, chk.summary()
    # the MILP's objective is envs.mission.cost's J of its own trajectory
    assert sol.cost_terms.total == pytest.approx(sol.objective, rel=1e-9, abs=1e-6)
    assert chk.objective == pytest.approx(sol.objective, rel=1e-6, abs=1e-6)
    assert sol.positions_m.shape == (inst.n_steps + 1, 2, 3)
    assert sol.b_con.shape == (inst.n_hops, inst.n_steps) and sol.b_chain.shape == (inst.n_steps,)
    # b_chain = 1 only where every hop's b~ is 1
    assert np.all(sol.b_chain <= sol.b_con.min(axis=0))


def test_all_solvers_available():
    assert available_solvers() == {"SCIP": True, "HIGHS": True, "CBC": True}


@pytest.mark.parametrize("solver", ["SCIP", "HIGHS", "CBC"])
def test_solvers_reach_the_same_optimum(inst, start, solver):
    sol = _solve(inst, start, solver=solver)
    _assert_good(inst, sol)
    assert sol.warm_start and sol.warm_start_violations == 0
    assert sol.objective <= sol.warm_start_objective + 1e-6
    ref = _solve(inst, start, solver="SCIP")
    assert sol.objective == pytest.approx(ref.objective, rel=REL)
    assert sol.bound is not None and sol.bound <= sol.objective + 1e-6 * max(1, abs(sol.objective))


@pytest.mark.parametrize("emphasis, chain_first", [("feasibility", False), ("heuristics", True), (None, True)])
def test_scip_emphasis_and_branching_keep_the_optimum(inst, start, emphasis, chain_first):
    sol = _solve(inst, start, key=("scip-options", emphasis, chain_first))  # default options first, then these
    m = build_model(inst, formulation="compact")
    opts = SolverOptions(solver="SCIP", rel_gap=GAP, time_limit_s=60, emphasis=emphasis, branch_chain_first=chain_first)
    other = solve(m, opts, warm_start=start)
    _assert_good(inst, other)
    assert other.objective == pytest.approx(sol.objective, rel=REL)
    assert other.options["emphasis"] == emphasis and other.options["branch_chain_first"] == chain_first


def test_branch_priorities_put_the_chain_first(inst):
    from baselines.milp.solve import _branch_priorities

    m = build_model(inst, formulation="compact")
    prio = _branch_priorities(m)
    assert all(prio[b] == 2 for b in m.b_chain)
    assert {v.name for v, p in prio.items() if p == 1} == {v.name for v in m.connectivity_binaries()} - {b.name for b in m.b_chain}
    assert all(v.cat == pulp.LpInteger for v in prio)


def test_bad_emphasis_is_named():
    with pytest.raises(ValueError, match="emphasis must be one of feasibility, optimality, heuristics"):
        SolverOptions(emphasis="fast")


def test_chain_forms_in_the_reference_case(inst, start):
    sol = _solve(inst, start)
    assert sol.b_chain[0] == 0 and sol.b_chain[1:].all()  # out of range at step 1, then connected


def test_paper_and_compact_agree(inst, start):
    c = _solve(inst, start, "compact")
    p = _solve(inst, start, "paper")
    _assert_good(inst, p)
    assert p.n_binaries > 2 * c.n_binaries
    assert p.objective == pytest.approx(c.objective, rel=REL)


@pytest.mark.parametrize("formulation", ["compact", "paper"])
def test_preprocessing_keeps_the_optimum(inst, start, formulation):
    plain = _solve(inst, start, formulation)
    pre = _solve(inst, start, formulation, pre=True)
    _assert_good(inst, pre)
    assert pre.n_free_binaries < plain.n_free_binaries
    assert pre.objective == pytest.approx(plain.objective, rel=REL)


def test_asymmetric_radii(inst, start):
    """Directions of a hop with different radii (Algorithm 3 shrinks them separately)."""
    r = inst.r_con_m.copy()
    r[1, :3] -= 60.0  # base <- UAV 1 shorter on the first steps
    r[4, :] -= 40.0  # UAV 2 -> target shorter everywhere
    a = inst.with_radius(r)
    st = constructive_start(a)
    c = _solve(a, st, "compact", key="asym-c")
    p = _solve(a, st, "paper", key="asym-p")
    _assert_good(a, c)
    _assert_good(a, p)
    assert p.objective == pytest.approx(c.objective, rel=REL)
    printed = _solve(a, st, "paper", key="asym-printed", chain_reverse="printed")
    assert printed.status in ("optimal", "infeasible")
    if printed.status == "optimal":  # the printed (26)-(27) can only restrict
        assert printed.objective >= c.objective - 1e-6 * abs(c.objective)


def test_receding_horizon_previous_velocity(inst, start):
    v_prev = np.array([[-10.0, 0.0, 0.0], [0.0, 6.0, 0.0]])
    a = inst.replace(v_prev_mps=v_prev)
    sol = _solve(a, start, key="vprev")
    _assert_good(a, sol)
    base = _solve(inst, start)
    assert sol.objective >= base.objective - 1e-6  # an extra non-negative cost term


def test_printed_gravity_sign(inst, start):
    a = inst.replace(gravity_sign="paper")
    sol = _solve(a, start, key="gravity-paper")
    _assert_good(a, sol)
    # the printed sign rewards ending high: z_{N-1} is pushed up
    assert np.all(sol.positions_m[-2, :, 2] > inst.p0_m[:, 2])


def test_chain_bound_46(inst, start):
    base = _solve(inst, start)
    assert base.cost_terms.chain == pytest.approx(60.0)
    tight = _solve(inst.replace(j_chain_max=60.0), start, key="j46-60")
    assert tight.status == "optimal" and tight.objective == pytest.approx(base.objective, rel=REL)
    m = build_model(inst.replace(j_chain_max=0.0))
    sol = solve(m, SolverOptions(solver="SCIP", time_limit_s=30))
    assert sol.status == "infeasible"  # the chain cannot be up at step 1


@pytest.mark.parametrize("solver", ["SCIP", "HIGHS", "CBC"])
def test_infeasible_instance(solver):
    bad = small_instance(6, 1950.0, d_tin_m=1000.0)  # clearance above the ceiling
    for form in ("compact", "paper"):
        sol = solve(build_model(bad, formulation=form), SolverOptions(solver=solver, time_limit_s=30))
        assert sol.status == "infeasible", (form, sol.status, sol.message)
        assert sol.positions_m is None and sol.objective is None


@pytest.mark.parametrize("solver", ["SCIP", "HIGHS", "CBC"])
def test_tiny_time_limit_is_never_optimal(solver):
    hard = synthetic_instance(30, 4200.0)
    m = build_model(hard)
    sol = solve(m, SolverOptions(solver=solver, time_limit_s=1.0))
    assert sol.status in ("no_solution", "feasible"), (sol.status, sol.message)
    if sol.status == "no_solution":
        assert sol.positions_m is None and sol.objective is None
    # with the constructive start there is always an incumbent, reported with its gap; the bundled
    # CBC reads the start after its own preprocessing, which on a loaded machine can take most of a
    # second, so it gets 3 s (still far from proving this instance optimal)
    limit_s = 3.0 if solver == "CBC" else 1.0
    sol2 = solve(m, SolverOptions(solver=solver, time_limit_s=limit_s), warm_start=constructive_start(hard))
    if solver == "CBC" and sol2.status == "error":
        # the bundled CBC sometimes writes an infeasible point when its postsolve fails at a time
        # limit, or exits abnormally when stopped there (seen in a fresh-clone CI run under load:
        # PuLP's "Error while trying to execute"); solve() reports either as a CBC error and passes
        # no point on
        assert ("postsolve" in sol2.message or "CBC failed" in sol2.message) and sol2.positions_m is None
        assert sol2.objective is None
        return
    assert sol2.status == "feasible", (sol2.status, sol2.message)
    assert sol2.objective <= sol2.warm_start_objective + 1e-6
    if solver != "CBC" or sol2.bound is not None:
        assert sol2.bound is not None and sol2.gap is not None and sol2.gap > 0
    assert check_solution(hard, sol2).ok


def test_warm_start_from_previous_solution_after_radius_change(inst, start):
    """Algorithm 3: the previous plan, re-completed for the new R, is a feasible start."""
    prev = _solve(inst, start)
    smaller = inst.with_radius(1900.0)
    m = build_model(smaller)
    sol = solve(m, SolverOptions(solver="SCIP", rel_gap=GAP, time_limit_s=60), warm_start=prev)
    assert sol.warm_start_violations == 0
    _assert_good(smaller, sol)
    assert sol.objective >= prev.objective - 1e-6  # a smaller radius cannot help


def test_solver_unavailable(inst, monkeypatch):
    monkeypatch.setattr(pulp.SCIP_PY, "available", lambda self: False)
    sol = solve(build_model(inst), SolverOptions(solver="SCIP"))
    assert sol.status == "solver_unavailable" and "SCIP" in sol.message


def test_bad_warm_start_is_an_error_not_a_crash(inst):
    sol = solve(build_model(inst), SolverOptions(solver="SCIP"), warm_start=(np.zeros((2, 2, 3)), np.zeros((1, 2, 3))))
    assert sol.status == "error" and "warm start" in sol.message


def test_solver_options_validated():
    with pytest.raises(ValueError, match="solver"):
        SolverOptions(solver="GUROBI")
    for bad in (0, -1.0, float("inf"), float("nan"), True, "30"):
        with pytest.raises(ValueError, match="time_limit"):
            SolverOptions(time_limit_s=bad)
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="threads"):
            SolverOptions(threads=bad)
    assert SolverOptions(solver="highs").solver == "HIGHS"
    assert SolverOptions(time_limit_s=None).time_limit_s is None
    assert SolverOptions(time_limit_s=np.float32(2.5)).time_limit_s == 2.5


def _default_options(solver: str) -> SolverOptions:
    """The planner's default solver settings (configs/planner.yaml) with another solver."""
    from baselines.planner import load_planner_settings

    s = load_planner_settings()
    assert (s.time_limit_s, s.rel_gap, s.threads) == (30.0, 0.01, 1)
    return SolverOptions(solver=solver, time_limit_s=s.time_limit_s, rel_gap=s.rel_gap, threads=s.threads, seed=s.seed)


def _start_highs_with_two_threads(inst) -> None:
    """HiGHS's process-wide thread pool created with 2 threads by a MIP solve."""
    import highspy

    highspy.Highs.resetGlobalScheduler(True)
    m = build_model(inst)
    m.problem.solve(pulp.HiGHS(msg=False, threads=2, timeLimit=5))
    assert m.problem.solverModel.getModelStatus() != highspy.HighsModelStatus.kNotset


@pytest.mark.parametrize("solver", ["SCIP", "HIGHS", "CBC"])
def test_each_solver_runs_with_the_default_settings(inst, start, solver):
    # HiGHS has already run in this process with its default thread count (the constructive start's
    # LP polish); a HiGHS solve with threads = 1 must still run after it (HiGHS's global scheduler
    # refuses a second initialisation: "scheduler already initialized")
    _start_highs_with_two_threads(inst)
    sol = solve(build_model(inst), _default_options(solver), warm_start=start)
    assert sol.status in ("optimal", "feasible"), (sol.status, sol.message)
    ref = _solve(inst, start)
    assert sol.objective == pytest.approx(ref.objective, rel=0.011, abs=1e-6)
    assert sol.objective >= ref.objective - 1e-6


def test_a_solver_error_is_reported_in_the_solvers_words(inst, start, monkeypatch):
    # without the thread-pool reset HiGHS refuses the threads option: the message says so, not "time limit"
    import highspy

    _start_highs_with_two_threads(inst)
    monkeypatch.setattr(highspy.Highs, "resetGlobalScheduler", staticmethod(lambda blocking: None))
    sol = solve(build_model(inst), _default_options("HIGHS"), warm_start=start)
    assert sol.status == "error"
    assert "HiGHS error" in sol.message and "threads" in sol.message, sol.message
    assert "time limit" not in sol.message


def test_to_dict_is_json(inst, start):
    d = _solve(inst, start).to_dict()
    s = json.dumps(d)
    assert '"status": "optimal"' in s
    assert len(d["positions_m"]) == inst.n_steps + 1
    assert set(d["cost_terms"]) == {"drag", "acceleration", "gravity", "chain", "total"}


def test_carry_over_keeps_the_motion_pattern_and_never_loses_to_the_repair(inst, start):
    """polish_start with the connectivity binaries free: the neighbourhood MILP of Algorithm 3's
    carry-over. Its plan is feasible for the new R, keeps every motion binary, is at least as good
    as the repaired previous plan (which lies in the neighbourhood) and no better than the optimum."""
    from baselines.milp.solve import polish_start

    prev = _solve(inst, start)
    smaller = inst.with_radius(1900.0)
    m = build_model(smaller)
    repaired = m.start_values(prev.positions_m, prev.velocities_mps)
    assert m.start_violations(repaired) == []
    assert sum(repaired[b] for b in m.b_chain) == 0  # at 1900 m the repair loses the whole chain
    free = m.connectivity_binaries()
    names = {v.name for v in free}
    assert names and all(v.name.startswith(("b_con_tilde", "b_chain")) for v in free)
    res = polish_start(m, repaired, time_limit_s=30.0, free=free)
    assert res is not None
    vals, j = res
    assert m.start_violations(vals) == []
    assert j == pytest.approx(m.objective_of(vals), rel=1e-9, abs=1e-6)
    assert j <= m.objective_of(repaired) + 1e-6
    motion = [v for v in m.problem.variables() if v.cat == pulp.LpInteger and v.name not in names]
    assert all(vals[v] == round(repaired[v]) for v in motion)  # the pattern is kept
    assert sum(vals[b] for b in m.b_chain) > 0  # ... and a short move within it wins chain steps back
    best = solve(m, SolverOptions(solver="SCIP", rel_gap=GAP, time_limit_s=60), warm_start=vals)
    _assert_good(smaller, best)
    assert best.objective <= j + 1e-6
    # with everything fixed it is the LP polish: the chain pattern of the repair is kept too
    lp = polish_start(m, repaired, time_limit_s=30.0)
    assert lp is not None
    assert all(lp[0][v] == round(repaired[v]) for v in free)
    assert lp[1] >= j - 1e-6


def test_repeated_carry_over_never_loses_to_one_pass(inst, start):
    """baselines.planner.starts.carry_over: each pass starts from the plan of the one before, its
    motion binaries read anew; it stops when J stops improving, and never returns a worse plan
    than one pass."""
    from baselines.planner.starts import carry_over

    prev = _solve(inst, start)
    m = build_model(inst.with_radius(1900.0))
    repaired = m.start_values(prev.positions_m, prev.velocities_mps)
    one, n1 = carry_over(m, repaired, 60.0, max_nodes=1, passes=1)
    many, n = carry_over(m, repaired, 60.0, max_nodes=1, passes=4)
    assert one is not None and many is not None and n1 == 1 and 2 <= n <= 4
    assert many[1] <= one[1] + 1e-6
    assert m.start_violations(many[0]) == []
    assert many[1] == pytest.approx(m.objective_of(many[0]), rel=1e-9, abs=1e-6)
    again, n_again = carry_over(m, repaired, 60.0, max_nodes=1, passes=4)
    assert n_again == n and again[1] == many[1]  # a fixed amount of work: the same plan


def test_carry_over_with_a_node_limit_is_the_same_work_every_time(inst, start):
    """max_nodes=1 stops the carry-over after HiGHS's root node: a fixed amount of work, so two
    runs return the same plan; the kept HiGHS model forgets the limit for the next call."""
    from baselines.milp.solve import polish_start

    prev = _solve(inst, start)
    m = build_model(inst.with_radius(1900.0))
    repaired = m.start_values(prev.positions_m, prev.velocities_mps)
    free = m.connectivity_binaries()
    root = [polish_start(m, repaired, time_limit_s=60.0, free=free, max_nodes=1) for _ in range(2)]
    assert root[0] is not None and root[1] is not None
    assert root[0][1] == root[1][1]
    assert all(root[0][0][v] == root[1][0][v] for v in m.problem.variables())
    assert m.start_violations(root[0][0]) == [] and root[0][1] <= m.objective_of(repaired) + 1e-6
    h, _ = m.rows.highs()
    assert h.getOptionValue("mip_max_nodes")[1] == 1
    full = polish_start(m, repaired, time_limit_s=60.0, free=free)
    assert h.getOptionValue("mip_max_nodes")[1] > 10**9  # back to HiGHS's default: no node limit
    assert full is not None and full[1] <= root[0][1] + 1e-6
    # all binaries fixed (the LP polish): the node limit has nothing to limit
    lp = polish_start(m, repaired, time_limit_s=60.0, max_nodes=1)
    assert lp is not None and h.getOptionValue("mip_max_nodes")[1] > 10**9


def test_carry_over_without_sub_mips_is_valid_and_resets_the_option(inst, start):
    """sub_mips=False runs the root node without HiGHS's RINS and RENS heuristics: a plan that
    violates no row and is no worse than the start, and the kept HiGHS model has them on again for
    the next call. On this case the sub-MIPs find the better plan: the near-convergence default
    (off) is a trade-off, measured on the planner suite (docs/benchmarks.md)."""
    from baselines.milp.solve import polish_start

    prev = _solve(inst, start)
    m = build_model(inst.with_radius(1900.0))
    repaired = m.start_values(prev.positions_m, prev.velocities_mps)
    free = m.connectivity_binaries()
    h, _ = m.rows.highs()
    bare = polish_start(m, repaired, time_limit_s=60.0, free=free, max_nodes=1, sub_mips=False)
    assert h.getOptionValue("mip_heuristic_run_rins")[1] is False and h.getOptionValue("mip_heuristic_run_rens")[1] is False
    full = polish_start(m, repaired, time_limit_s=60.0, free=free, max_nodes=1)
    assert h.getOptionValue("mip_heuristic_run_rins")[1] is True and h.getOptionValue("mip_heuristic_run_rens")[1] is True
    assert bare is not None and full is not None
    assert m.start_violations(bare[0]) == [] and bare[1] <= m.objective_of(repaired) + 1e-6
    assert full[1] < bare[1] - 1.0
    # the LP polish (every binary fixed) has no sub-MIP to turn off
    polish_start(m, repaired, time_limit_s=60.0, sub_mips=False)
    assert h.getOptionValue("mip_heuristic_run_rins")[1] is True


@pytest.mark.parametrize("formulation, pre", [("compact", True), ("paper", False)])
def test_a_model_updated_in_place_has_the_optimum_of_a_fresh_build(formulation, pre):
    """set_radii / set_chain_bound (the planner's model reuse) give the optimum of build_model."""
    inst = small_instance(4, 1950.0)
    start = constructive_start(inst)
    opts = SolverOptions(solver="SCIP", rel_gap=GAP, time_limit_s=60)
    kw = dict(formulation=formulation, preprocess_comm=pre, preprocess_tin=pre)
    m = build_model(inst, **kw)
    assert solve(m, opts, warm_start=start).status == "optimal"
    # Algorithm 3's kind of change: one direction of some hops cut (unshares b~), others both ways;
    # then one radius grows back (rows that were dropped or fixed return)
    steps = []
    for change in ("cut", "grow"):
        R = m.instance.r_con_m.copy()
        if change == "cut":
            R[1, 2:] -= 300.0
            R[4:, :3] -= 200.0
            j46 = 400.0
        else:
            R[1, 3] += 600.0
            j46 = None
        steps.append(m.set_radii(R))
        m.set_chain_bound(j46)
        got = solve(m, opts, warm_start=start)
        ref = solve(build_model(inst.replace(r_con_m=R, j_chain_max=j46), **kw), opts, warm_start=start)
        assert got.status == ref.status == "optimal", (got.message, ref.message)
        assert got.objective == pytest.approx(ref.objective, rel=REL, abs=1e-6)
        np.testing.assert_array_equal(m.instance.r_con_m, R)
        assert m.instance.j_chain_max == j46 and m.solver_instance.j_chain_max == j46
    np.testing.assert_array_equal(steps[0], np.arange(1, inst.n_steps + 1))
    np.testing.assert_array_equal(steps[1], [4])
    assert m.n_travel_cuts == (0 if formulation == "paper" else len(_rows_named(m, "travel_")))
    assert m.set_radii(m.instance.r_con_m).size == 0  # nothing changed, nothing rebuilt


def _rows_named(m, prefix: str) -> list:
    return [c for c in m.problem.constraints() if c.name.startswith(prefix)]


# ------------------------------------------------------------------ SCIP: starts, timings, stall stop
class _FakeSCIP:
    """A stand-in for pyscipopt.Model: ``optimize`` runs to the time limit (or to ``end_s``), and
    incumbents appear at the scripted solving times."""

    def __init__(self, incumbents_s, end_s=1e9, first_sol_s=0.0):
        self.incumbents_s, self.end_s, self.t, self.limit, self.calls = list(incumbents_s), end_s, 0.0, None, 0
        self.first_sol_s = first_sol_s  # no solution at all before this time (0: the warm start)

    def setParam(self, name, value):  # noqa: N802 (pyscipopt's name)
        assert name == "limits/time"
        self.limit = value

    def optimize(self):
        self.calls += 1
        self.t = min(self.limit, self.end_s)

    def getSolvingTime(self):  # noqa: N802
        return self.t

    def getStatus(self):  # noqa: N802
        return "optimal" if self.t >= self.end_s else "timelimit"

    def getNSols(self):  # noqa: N802
        return 1 if self.t >= self.first_sol_s and (self.first_sol_s == 0.0 or self._found()) else 0

    def _found(self):
        return [x for x in self.incumbents_s if x <= self.t]

    def getBestSol(self):  # noqa: N802
        return max(([0.0] if self.first_sol_s == 0.0 else []) + self._found())

    def getSolTime(self, sol):  # noqa: N802
        return sol


@pytest.mark.parametrize("incumbents, end, limit, stop_s, stalled", [
    ([], 1e9, 30.0, 2.0, True),              # nothing better than the start: stops after one stall
    ([1.5, 3.0], 1e9, 30.0, 5.0, True),      # improvements at 1.5 and 3.0 s: stops 2 s after the last
    ([1.0, 2.5, 4.0, 5.5], 1e9, 6.0, 6.0, False),  # improving all along: runs to the time limit
    ([0.5], 1.2, 30.0, 1.2, False),          # optimal before it stalls
])
def test_stall_stop_resumes_while_incumbents_come_and_stops_after_a_stall(incumbents, end, limit, stop_s, stalled):
    from baselines.milp.solve import _SCIPWarm

    solver = _SCIPWarm(msg=False, timeLimit=limit, stall_s=2.0)
    lp = type("LP", (), {})()
    lp.solverModel = fake = _FakeSCIP(incumbents, end)
    solver.callSolver(lp)
    assert fake.t == pytest.approx(stop_s) and solver.stalled is stalled


def test_a_solve_without_an_incumbent_never_stalls():
    from baselines.milp.solve import _SCIPWarm

    # no start and nothing found until 7 s: it searches on, then stalls 2 s after that first plan
    solver = _SCIPWarm(msg=False, timeLimit=30.0, stall_s=2.0)
    lp = type("LP", (), {})()
    lp.solverModel = fake = _FakeSCIP([7.0], first_sol_s=7.0)
    solver.callSolver(lp)
    assert solver.stalled and fake.t == pytest.approx(9.0)   # slices end at 2, 4, 6, 8 (the plan of 7 s), 9
    # nothing found at all: it runs to the time limit
    solver = _SCIPWarm(msg=False, timeLimit=30.0, stall_s=2.0)
    lp.solverModel = fake = _FakeSCIP([], first_sol_s=1e9)
    solver.callSolver(lp)
    assert not solver.stalled and fake.t == pytest.approx(30.0)


def test_stall_stop_on_a_solve_returns_the_incumbent_with_its_gap():
    hard = synthetic_instance(30, 4200.0)
    m = build_model(hard)
    start = constructive_start(hard)
    sol = solve(m, SolverOptions(solver="SCIP", time_limit_s=60.0, rel_gap=0.0, stall_s=1.0), warm_start=start)
    assert sol.has_solution and sol.warm_start_accepted is True and sol.first_incumbent_s == 0.0
    assert sol.objective <= sol.warm_start_objective + 1e-6
    assert sol.solver_own_s is not None and sol.incumbent_s is not None and sol.incumbent_s <= sol.solver_own_s
    if sol.solver_status == "stalled":
        # stopped one stall after its last new incumbent, well before the limit, with a gap
        assert sol.status == "feasible" and "without a new incumbent" in sol.message
        assert sol.solver_own_s - sol.incumbent_s >= 1.0 - 1e-3 and sol.solver_own_s < 60.0
        assert sol.gap is not None and sol.gap > 0
    else:
        assert sol.status == "optimal" or sol.solver_own_s >= 60.0 - 1e-3, (sol.status, sol.solver_status)
    assert check_solution(hard, sol).ok


def test_an_infeasible_start_is_reported_as_not_kept(inst, start):
    m = build_model(inst)
    bad = m.start_values(*start)
    some_binary = next(v for v in m.problem.variables() if v.cat == pulp.LpInteger and v.name.startswith("b_vel"))
    bad[some_binary] = 1.0 - bad[some_binary]  # two speed directions, or none: rows (4)-(5) fail
    sol = solve(m, SolverOptions(solver="SCIP", time_limit_s=30.0, rel_gap=GAP), warm_start=bad)
    assert sol.warm_start_violations > 0
    assert sol.has_solution
    if abs(sol.objective - sol.warm_start_objective) > 1e-6 * max(1.0, abs(sol.objective)):
        assert sol.warm_start_accepted is False  # (a returned plan with the start's J could be the start)
    good = solve(m, SolverOptions(solver="SCIP", time_limit_s=30.0, rel_gap=GAP), warm_start=start)
    assert good.warm_start_accepted is True and good.first_incumbent_s == 0.0


def test_stall_s_must_be_positive_seconds():
    for bad in (0.0, -1.0, float("inf"), True, "5"):
        with pytest.raises(ValueError, match="stall_s"):
            SolverOptions(stall_s=bad)
    assert SolverOptions(stall_s=2).stall_s == 2
