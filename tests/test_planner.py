"""The iterative planner (Algorithm 3), its radius rules, receding-horizon replanning, replay in the
environment and the ``skyrelay plan`` command.

Everything runs on a SHORT version of the paper scenario: horizon 24 s (N = 8), the UAVs starting
at 450 m (where the ITM margins of the paper's start area are near 0 dB) and R_init = 4100 m. At
R_init the MILP claims a chain at every step, but the UAV-target hop misses its budget by a few
hundredths of a dB and uav_0's base hop drifts into radio shadow at the last steps, so R must shrink
before a chain that ITM confirms appears: the paper's loop takes several solves, the fixed rule with
the planner's fast-forward fewer to the same plan.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import yaml

from baselines.plan import Plan
from baselines.planner import (
    TERMINATIONS,
    AdaptiveSettings,
    fast_forward_steps,
    NoPlanError,
    PlannerConfigError,
    PlannerSettings,
    adaptive_rule,
    fixed_rule,
    load_planner_settings,
    plan,
    replan,
    settings_from_dict,
)
from envs.scenario.model import default_scenario, scenario_from_dict

HORIZON_S = 24.0
STARTS = ((6000.0, 4500.0, 450.0), (6000.0, 5000.0, 450.0))
R_INIT_M = 4100.0


def _short_scenario(horizon_s: float = HORIZON_S):
    base = default_scenario()
    d = base.to_dict()
    d["time"]["horizon_s"] = horizon_s
    d["milp"]["r_con_init_m"] = R_INIT_M
    for u, s in zip(d["uavs"], STARTS):
        u["start_m"] = list(s)
    return scenario_from_dict(d, source_dir=base.source_dir)


FAST = dict(time_limit_s=30.0, rel_gap=1e-3, max_iterations=12)
NO_FLOORS = {"enabled": False}  # the paper's radius-only loop ...
NO_ANCHORS = {"enabled": False}  # ... has no anchored claims either
NO_STALL = {"enabled": False}  # every solve to its gap or time limit, as in the paper's loop


@pytest.fixture(scope="module")
def scenario():
    return _short_scenario()


@pytest.fixture(scope="module")
def fixed_plan(scenario):
    return plan(scenario, PlannerSettings(rule="fixed", **FAST))


@pytest.fixture(scope="module")
def paper_loop_plan(scenario):
    """The paper's loop as printed: one cut of r_con per solve, no carry-over start, no link floors, and
    no stall stops (a stall stop is a wall-clock limit: the two loops compared below must solve alike)."""
    return plan(scenario, PlannerSettings(rule="fixed", fast_forward=False, carry_over_s=0.0, link_floors=NO_FLOORS,
                                          anchors=NO_ANCHORS, solve_limits=NO_STALL, **FAST))


@pytest.fixture(scope="module")
def fast_forward_plan(scenario):
    """The paper's loop with fast-forward only (same starts as the paper's loop, no link floors, no stall stops)."""
    return plan(scenario, PlannerSettings(rule="fixed", fast_forward=True, carry_over_s=0.0, link_floors=NO_FLOORS,
                                          anchors=NO_ANCHORS, solve_limits=NO_STALL, **FAST))


@pytest.fixture(scope="module")
def adaptive_plan(scenario):
    return plan(scenario, PlannerSettings(rule="adaptive", **FAST))


# ------------------------------------------------------------------------------ settings


def test_settings_validate_and_load(tmp_path):
    with pytest.raises(PlannerConfigError, match="time_limit_s"):
        settings_from_dict({"time_limit_s": -1})
    with pytest.raises(PlannerConfigError, match="no_such_key"):
        settings_from_dict({"no_such_key": 1})
    p = tmp_path / "p.yaml"
    p.write_text("planner:\n  rule: fixed\n  time_limit_s: 5\n")
    s = load_planner_settings(p)
    assert s.rule == "fixed" and s.time_limit_s == 5
    p.write_text("rule: [unclosed\n")
    with pytest.raises(PlannerConfigError, match="malformed YAML"):
        load_planner_settings(p)
    assert s.with_overrides(solver="CBC", rule=None).solver == "CBC"
    # the shipped configs are valid
    root = Path(__file__).resolve().parent.parent / "configs"
    for name in ("planner.yaml", "planner_exact.yaml"):
        load_planner_settings(root / name)


# ------------------------------------------------------------------------------ radius rules


def test_radius_rules_only_shrink_failing_pairs():
    rng = np.random.default_rng(0)
    R = np.full((6, 10), 4500.0)
    failing = rng.random((6, 10)) < 0.3
    d = R - rng.uniform(0, 300, R.shape)  # about a third within r_con of the radius
    excess = rng.uniform(0.01, 12.0, R.shape)
    good = np.where(rng.random(R.shape) < 0.5, d - rng.uniform(0, 800, R.shape), -np.inf)
    rf = fixed_rule(R, failing, 100.0)
    ra = adaptive_rule(R, failing, d, excess, good, AdaptiveSettings(), 100.0)
    for r in (rf, ra):
        assert np.all(r[~failing] == R[~failing])
        assert np.all(r[failing] < R[failing])
        assert np.all(r >= 0)
    assert np.allclose(rf[failing], 4400.0)
    # the adaptive rule is never slower than the fixed one at a failing pair
    assert np.all(ra[failing] <= rf[failing] + 1e-9)
    # a hop planned well inside its radius is cut exactly like the fixed rule
    inside = failing & (d < R - 100.0)
    assert np.allclose(ra[inside], rf[inside])
    # on the boundary: never more than the fraction below d, never below a known-good length
    frac = AdaptiveSettings().max_shrink_fraction
    edge = failing & (d >= R - 100.0)
    assert np.all(ra[edge] >= np.minimum(d[edge] * (1.0 - frac), rf[edge]) - 1e-9)
    g = np.where(np.isfinite(good) & (good < d), good, -np.inf)
    assert np.all(ra[edge] >= np.minimum(g[edge], rf[edge]) - 1e-9)
    # a large excess at the boundary cuts deeper than the fixed rule
    big = edge & (excess > 3.0) & ~np.isfinite(good)
    assert big.any() and np.all(ra[big] < rf[big] - 1.0)


def test_fast_forward_counts_the_cuts_that_cannot_change_the_plan():
    R = np.full((2, 3), 4000.0)
    d = np.array([[3990.0, 3500.0, 100.0], [3000.0, 3899.0, 3950.0]])
    failing = np.array([[False, True, False], [False, True, True]])
    # the solver gets R - margin: d fits after j cuts iff d <= 4000 - 100 j - margin
    assert fast_forward_steps(R, failing, d, 100.0, margin_m=0.01) == 1  # 3950 > 3899.99 after one cut
    failing[1, 2] = False
    assert fast_forward_steps(R, failing, d, 100.0, margin_m=0.01) == 2  # 3899 fits 3899.99, not 3799.99
    failing[1, 1] = False
    assert fast_forward_steps(R, failing, d, 100.0, margin_m=0.01) == 5  # 3500 fits 3599.99, not 3499.99
    assert fast_forward_steps(R, failing, d, 100.0, margin_m=0.0) == 6  # without a margin 3500 fits 3500
    assert fast_forward_steps(R, np.zeros_like(failing), d, 100.0) == 1
    with pytest.raises(ValueError, match="step_m"):
        fast_forward_steps(R, failing, d, 0.0)
    # the k cuts leave the previous plan feasible until the last one, which removes it
    k = fast_forward_steps(R, failing, d, 100.0, margin_m=0.01)
    assert d[failing].max() <= (R - (k - 1) * 100.0)[failing].min() - 0.01
    assert np.any(d[failing] > (R - k * 100.0)[failing] - 0.01)


def test_fast_forward_returns_the_papers_plan_in_fewer_solves(fast_forward_plan, paper_loop_plan):
    """The fixed rule with fast-forward is the paper's loop with the solves that could not change
    the plan skipped: same final radii and plan, and the cuts add up to the paper's iterations."""
    ff, paper = fast_forward_plan, paper_loop_plan
    assert paper.converged and ff.converged
    assert all(r.rule_steps == 1 for r in paper.history)
    assert any(r.rule_steps > 1 for r in ff.history)
    assert ff.n_iterations < paper.n_iterations
    assert sum(r.rule_steps for r in ff.history[:-1]) == paper.n_iterations - 1
    np.testing.assert_array_equal(ff.r_con_m, paper.r_con_m)
    assert ff.cost_itm["total"] == pytest.approx(paper.cost_itm["total"], rel=1e-3)
    assert ff.verified_chain_steps == paper.verified_chain_steps


@pytest.fixture(scope="module")
def radius_only_plan(scenario):
    """The defaults without link floors: fast-forward and the carry-over start on the paper's radius rule."""
    return plan(scenario, PlannerSettings(rule="fixed", link_floors=NO_FLOORS, anchors=NO_ANCHORS, **FAST))


def test_fast_forward_and_carry_over_are_not_worse_than_the_papers_loop(radius_only_plan, paper_loop_plan):
    """Fast-forward + carry-over start: converged, fewer solves, J under ITM no worse."""
    assert radius_only_plan.converged
    assert radius_only_plan.n_iterations < paper_loop_plan.n_iterations
    j, j_paper = radius_only_plan.cost_itm["total"], paper_loop_plan.cost_itm["total"]
    assert j <= j_paper + 1e-3 * max(1.0, abs(j_paper))


def test_link_floors_rise_where_terrain_blocks_and_bind_the_claims(fixed_plan, radius_only_plan, paper_loop_plan):
    """The defaults (link floors on): on this case the first plan's refuted hops are obstructed, the
    floors rise, the loop converges in fewer solves than without them and than the paper's loop;
    the price of the fewer solves: J under ITM within 0.5 % of the paper loop's. Every claim made under
    floors has its UAVs at or above them."""
    assert fixed_plan.converged
    assert any(r.n_floors_raised > 0 for r in fixed_plan.history)
    assert fixed_plan.n_iterations < radius_only_plan.n_iterations
    assert fixed_plan.n_iterations < paper_loop_plan.n_iterations
    j, j_paper = fixed_plan.cost_itm["total"], paper_loop_plan.cost_itm["total"]
    assert j <= j_paper + 5e-3 * max(1.0, abs(j_paper))
    for r in fixed_plan.history:
        assert r.link_floor_m is not None and r.link_floor_m.shape == (fixed_plan.n_uavs, r.r_con_m.shape[1])
        claimed = r.b_chain > 0
        if r.b_anchor is not None:
            claimed &= r.b_anchor == 0  # anchored claims stand on the heuristic's ITM evidence, not on floors
        z = r.positions_m[1:, :, 2]  # (N, n_p)
        assert np.all(z[claimed] >= r.link_floor_m.T[claimed] - 1e-3)
    floors = [r.link_floor_m for r in fixed_plan.history]
    assert all(np.all(b >= a) for a, b in zip(floors, floors[1:]))  # floors only rise


# ------------------------------------------------------------------------------ the loop


@pytest.mark.parametrize("which", ["fixed", "adaptive"])
def test_loop_stops_with_a_reason_and_records_every_iteration(which, fixed_plan, adaptive_plan):
    p = fixed_plan if which == "fixed" else adaptive_plan
    assert p.termination in TERMINATIONS
    assert p.message
    assert p.n_iterations >= 1
    n, n_h = p.n_steps, 2 * (p.n_uavs + 1)
    for k, r in enumerate(p.history):
        assert r.index == k
        assert r.r_con_m.shape == (n_h, n)
        assert r.status in ("optimal", "feasible")
        assert r.time_limit_s == FAST["time_limit_s"] and r.rel_gap_target == FAST["rel_gap"]
        assert r.gap is not None and r.solve_time_s > 0
        assert r.positions_m.shape == (n + 1, p.n_uavs, 3)
        assert r.failing.shape == (n_h, n) and r.n_failing == int(r.failing.sum())
        assert set(r.cost_solver) >= {"drag", "acceleration", "gravity", "chain", "total"}
    # the reason matches the history
    last = p.history[-1]
    if p.termination == "converged":
        assert last.n_failing_chain == 0
    else:
        assert p.flags


@pytest.mark.parametrize("which", ["fixed", "adaptive"])
def test_radius_only_decreases_and_only_where_itm_failed(which, fixed_plan, adaptive_plan):
    p = fixed_plan if which == "fixed" else adaptive_plan
    for a, b in zip(p.history[:-1], p.history[1:]):
        assert np.all(b.r_con_m <= a.r_con_m)
        shrunk = b.r_con_m < a.r_con_m
        assert shrunk.any()
        assert np.all(a.failing[shrunk]), "R shrank at a hop that did not fail ITM"
        # failing = claimed by the MILP and over budget under ITM
        claimed = (a.b_con > 0) | (a.b_chain[None, :] > 0)
        assert np.all(claimed[shrunk]) and not np.any(a.hop_up_itm[shrunk])
    if which == "fixed":
        for a, b in zip(p.history[:-1], p.history[1:]):
            dr = a.r_con_m - b.r_con_m
            assert np.allclose(dr[dr > 0], 100.0 * a.rule_steps)  # k cuts of r_con = 100 m (section V-C)


def test_both_rules_converge_and_adaptive_is_not_slower(fixed_plan, adaptive_plan):
    assert fixed_plan.termination == "converged", fixed_plan.message
    assert adaptive_plan.termination == "converged", adaptive_plan.message
    assert adaptive_plan.n_iterations <= fixed_plan.n_iterations
    assert fixed_plan.n_iterations >= 2  # the case really needs R to shrink


@pytest.mark.parametrize("which", ["fixed", "adaptive"])
def test_converged_plan_claimed_chain_passes_itm(which, fixed_plan, adaptive_plan):
    p = fixed_plan if which == "fixed" else adaptive_plan
    assert p.converged
    claimed = p.b_chain > 0
    assert claimed.any(), "the converged plan should claim a chain here"
    assert np.all(p.hop_up_itm[:, claimed])
    assert p.verified_chain_steps == p.claimed_chain_steps
    # J under ITM can only be better than claimed (unclaimed steps may be up by luck)
    assert p.cost_itm["chain"] <= p.cost_proxy["chain"] + 1e-9
    # the solver's J and the proxy's agree up to the solver's tolerances
    assert abs(p.cost_solver["total"] - p.cost_proxy["total"]) <= 1e-4 * max(1.0, abs(p.cost_proxy["total"])) + 1e-3
    assert p.selected_iteration == p.n_iterations - 1
    assert not p.flags or all("time limit" in f for f in p.flags)


def test_radius_exhausted_and_iteration_cap(scenario):
    # the radius loop's own stops (anchors off: an anchored phase would follow a plan without a verified claim)
    s = PlannerSettings(rule="fixed", min_radius_m=R_INIT_M - 50.0, anchors=NO_ANCHORS, **{**FAST, "max_iterations": 5})
    p = plan(scenario, s)
    assert p.termination == "radius_exhausted" and p.n_iterations == 1
    assert "min radius" in p.message and p.flags and not p.converged
    p = plan(scenario, PlannerSettings(rule="fixed", **{**FAST, "max_iterations": 1}))
    assert p.termination == "iteration_cap" and p.n_iterations == 1
    assert np.all(p.r_con_next_m <= p.r_con_m) and np.any(p.r_con_next_m < p.r_con_m)


def test_solver_failure_mid_run_returns_best_plan_flagged(scenario, monkeypatch):
    import baselines.milp.solve as solve_mod

    real = solve_mod.solve
    calls = {"n": 0}

    def flaky(model, options=None, warm_start=None):
        calls["n"] += 1
        sol = real(model, options, warm_start)
        if calls["n"] == 2:
            sol.status, sol.message = "infeasible", "simulated"
            sol.positions_m = sol.velocities_mps = None
        return sol

    monkeypatch.setattr(solve_mod, "solve", flaky)
    # anchors off: the returned plan holds no verified claim, and an anchored phase would follow
    p = plan(scenario, PlannerSettings(rule="fixed", anchors=NO_ANCHORS, **FAST))
    assert p.termination == "solver_failure"
    assert "infeasible" in p.message
    assert p.n_iterations == 2 and p.history[1].status == "infeasible" and not p.history[1].has_plan
    assert p.selected_iteration == 0 and any("solver failure" in f for f in p.flags)

    calls["n"] = 1  # the very first solve fails: no plan at all
    with pytest.raises(NoPlanError, match="infeasible") as ei:
        plan(scenario, PlannerSettings(rule="fixed", **FAST))
    assert len(ei.value.history) == 1


def test_timed_out_solve_gives_a_clear_status(scenario):
    # a 0.05 s limit without any warm start: either nothing was found (NoPlanError naming the
    # status) or an incumbent was (status feasible, flagged)
    s = PlannerSettings(rule="fixed", time_limit_s=0.05, warm_start=False, max_iterations=1)
    try:
        p = plan(_short_scenario(60.0), s)
    except NoPlanError as exc:
        assert "no_solution" in str(exc)
    else:
        assert p.history[0].status in ("feasible", "optimal")
        if p.history[0].status == "feasible":
            assert any("time limit" in f for f in p.flags)


# ------------------------------------------------------------------------------ receding horizon


def test_replan_from_a_mid_episode_state(scenario, adaptive_plan):
    p0 = adaptive_plan
    i0 = 3
    state = (p0.positions_m[i0], p0.velocities_mps[i0 - 1], i0)
    p = replan(scenario, state, settings=PlannerSettings(rule="adaptive", **FAST), r_con_m=p0.r_con_m)
    assert p.step_offset == i0
    assert p.n_steps == scenario.n_steps - i0
    assert np.array_equal(p.positions_m[0], p0.positions_m[i0])
    assert np.array_equal(p.v_prev_mps, p0.velocities_mps[i0 - 1])
    # the radii start from the given plan's window and only shrink
    assert np.all(p.history[0].r_con_m == p0.r_con_m[:, i0:])
    # the acceleration from v_prev is charged, as in the environment
    acc = np.sum(np.abs(np.diff(p.velocities_mps, axis=0)) * 0.01) + np.sum(np.abs(p.velocities_mps[0] - state[1]) * 0.01)
    assert p.cost_proxy["acceleration"] == pytest.approx(acc, rel=1e-9, abs=1e-12)
    assert p.termination in TERMINATIONS
    with pytest.raises(ValueError):
        replan(scenario, (p0.positions_m[0], None, scenario.n_steps))
    # a shorter window than the rest of the mission
    w = replan(scenario, state, horizon_steps=3, settings=PlannerSettings(rule="adaptive", **{**FAST, "max_iterations": 1}))
    assert w.n_steps == 3 and w.step_offset == i0 and np.array_equal(w.positions_m[0], p0.positions_m[i0])


def test_chain_bound_46_from_the_second_iteration(scenario):
    s = PlannerSettings(rule="fixed", epsilon_chain=2, **{**FAST, "max_iterations": 3})
    p = plan(scenario, s)
    assert p.history[0].j_chain_bound is None
    for prev, rec in zip(p.history[:-1], p.history[1:]):
        if "retried without (46)" in rec.note:
            assert rec.j_chain_bound is None
            continue
        assert rec.j_chain_bound == pytest.approx(prev.cost_solver["chain"] + 60.0 * 2)
        assert rec.cost_solver["chain"] <= rec.j_chain_bound + 1e-6


# ------------------------------------------------------------------------------ replay


def test_plan_replays_in_the_environment(scenario, adaptive_plan):
    relay_env = pytest.importorskip("envs.relay_env")
    from envs.mission.evaluate import score

    p = adaptive_plan
    env = relay_env.parallel_env(scenario=scenario, link_mode="proxy", r_con_m=p.r_con_m)
    env.reset(seed=0)
    ret = 0.0
    for a in p.to_actions(scenario):
        assert set(a) == {"uav_0", "uav_1"} and all(x.dtype == np.float64 for x in a.values())
        _, rew, _, _, _ = env.step(a)
        ret += rew["uav_0"]
    tr = env.trajectory()
    assert np.max(np.abs(tr.positions_m - p.positions_m)) <= 1e-6
    s = score(scenario, tr.positions_m, tr.velocities_mps, r_con_m=p.r_con_m)
    assert s.J_proxy == pytest.approx(p.j_proxy, rel=1e-6)
    assert s.J_itm == pytest.approx(p.j_itm, rel=1e-6)
    assert -ret == pytest.approx(p.j_proxy + s.penalty_total, rel=1e-6)
    # float32 actions: a relative rounding of ~6e-8 per action, micrometres over the horizon
    env.reset(seed=0)
    for a in p.to_actions(scenario, dtype=np.float32):
        env.step(a)
    assert np.max(np.abs(env.trajectory().positions_m - p.positions_m)) < 1e-3


# ------------------------------------------------------------------------------ the command


def _write_inputs(tmp_path: Path, scenario, **planner) -> tuple[Path, Path]:
    sc_path = tmp_path / "short.yaml"
    sc_path.write_text(scenario.to_yaml())
    pl_path = tmp_path / "planner.yaml"
    pl_path.write_text(yaml.safe_dump({"rule": "adaptive", "time_limit_s": 30.0, "rel_gap": 1e-3,
                                       "max_iterations": 4, **planner}))
    return sc_path, pl_path


def test_cli_plan_end_to_end(tmp_path, scenario, capsys):
    from agents.cli import main
    from baselines.plots import FIGURE_FILES

    sc_path, pl_path = _write_inputs(tmp_path, scenario)
    out = tmp_path / "run"
    rc = main(["plan", str(sc_path), "--out", str(out), "--planner", str(pl_path), "--max-iterations", "3"])
    text = capsys.readouterr().out
    assert rc == 0
    assert "time limit 30 s and gap 0.001 per iteration" in text
    assert "| it |" in text and "termination" in text and "ITM-verified" in text
    p = Plan.load(out)
    assert p.n_iterations <= 3
    for name in FIGURE_FILES.values():
        assert (out / name).stat().st_size > 1000
    assert (out / "report.md").is_file()
    assert not [f for f in out.iterdir() if f.name.startswith(".")], "temporary files left behind"
    meta = json.loads((out / "plan.json").read_text())
    assert meta["solver"]["time_limit_s"] == 30.0


def test_cli_user_errors_and_no_plan(tmp_path, scenario, monkeypatch, capsys):
    from agents.cli import main

    sc_path, pl_path = _write_inputs(tmp_path, scenario)
    bad = tmp_path / "bad.yaml"
    bad.write_text("time_limit_s: -3\n")
    out = tmp_path / "run"
    assert main(["plan", str(sc_path), "--out", str(out), "--planner", str(bad)]) == 2
    assert "time_limit_s" in capsys.readouterr().err
    assert main(["plan", str(tmp_path / "missing.yaml"), "--out", str(out), "--planner", str(pl_path)]) == 2
    assert not out.exists()

    import baselines.milp.solve as solve_mod

    real = solve_mod.solve

    def nothing(model, options=None, warm_start=None):
        sol = real(model, options, warm_start)
        sol.status, sol.positions_m, sol.velocities_mps = "no_solution", None, None
        return sol

    monkeypatch.setattr(solve_mod, "solve", nothing)
    assert main(["plan", str(sc_path), "--out", str(out), "--planner", str(pl_path)]) == 1
    assert "no plan" in capsys.readouterr().err
    assert not out.exists() or not any(out.iterdir())


# ------------------------------------------------------------------------------ the returned plan


def test_returned_plan_passes_the_evaluator(scenario, fixed_plan):
    from envs.mission.evaluate import score

    p = fixed_plan
    s = score(scenario, p.positions_m, p.velocities_mps, r_con_m=p.r_con_m)
    assert sum(s.violation_counts.values()) == 0 and not np.any(s.speed_infeasible)
    assert p.score_itm["violation_counts"] == s.violation_counts
    assert not any("evaluator finds violations" in f for f in p.flags)


def test_evaluator_violations_are_flagged_and_avoided(scenario, monkeypatch):
    import dataclasses
    from types import SimpleNamespace

    import baselines.planner.verdict as verdict_mod
    from baselines.planner.result import select
    from baselines.planner.state import Run

    real = verdict_mod.score

    def with_area_violation(*args, **kwargs):
        sc = real(*args, **kwargs)
        area = sc.violations["area"].copy()
        area[0, 0] = True
        counts = {**sc.violation_counts, "area": int(area.sum())}
        return dataclasses.replace(sc, violations={**sc.violations, "area": area}, violation_counts=counts)

    monkeypatch.setattr(verdict_mod, "score", with_area_violation)
    p = plan(scenario, PlannerSettings(rule="fixed", **{**FAST, "max_iterations": 1}))
    assert any("evaluator finds violations" in f and "area 1" in f for f in p.flags)
    # when the loop does not converge, a plan the evaluator rejects is returned only if no other exists
    rec = [SimpleNamespace(j_itm=j) for j in (-10.0, -5.0, -1.0)]
    run = Run(radii=np.zeros((6, 2)), known_good=np.zeros((6, 2)), floors=np.zeros((2, 2)), history=rec,
                           verdicts=[SimpleNamespace(n_violations=n) for n in (3, 0, 0)], termination="time_budget")
    assert select(run) == 1
    run.verdicts = [SimpleNamespace(n_violations=1) for _ in rec]
    assert select(run) == 0


def test_window_gravity_agrees_between_milp_and_evaluator():
    # Under the printed gravity (12) the mission's last move is free; a receding-horizon window that
    # ends before the mission's end has no free move: the MILP charges its last one too, as the
    # environment and the evaluator do, so the three J agree.
    from baselines.scenario_instance import instance_from_scenario
    from envs.mission.evaluate import score

    d = _short_scenario().to_dict()
    d["milp"]["gravity_sign"] = "paper"
    sc = scenario_from_dict(d, source_dir=default_scenario().source_dir)
    state = (np.array(STARTS), None, 2)
    assert not instance_from_scenario(sc, start_state=state, n_steps=3).gravity_last_move_free
    assert instance_from_scenario(sc, start_state=state).gravity_last_move_free
    w = replan(sc, state, horizon_steps=3, settings=PlannerSettings(rule="fixed", **{**FAST, "max_iterations": 1}))
    s = score(sc, w.positions_m, w.velocities_mps, r_con_m=w.r_con_m, step_offset=2)
    g = np.array([u["g_p"] for u in d["uavs"]])
    charged = -float(np.sum(g * (w.positions_m[-1, :, 2] - w.positions_m[0, :, 2])))  # every move, the last one too
    assert s.costs_proxy.gravity == pytest.approx(charged, abs=1e-9)
    assert w.cost_proxy["gravity"] == pytest.approx(charged, abs=1e-9)
    assert w.cost_solver["gravity"] == pytest.approx(charged, abs=1e-5)
    assert w.cost_solver["total"] == pytest.approx(s.costs_proxy.total, abs=1e-3)


def test_a_scenario_without_any_chain_is_said_so_in_one_solve():
    d = _short_scenario().to_dict()
    for u in d["uavs"]:
        u["radio"]["tx_power_dbm"] = -30.0  # no hop from a UAV closes anywhere, not even in free space
    sc = scenario_from_dict(d, source_dir=default_scenario().source_dir)
    p = plan(sc, PlannerSettings(rule="fixed", **FAST))
    assert p.termination == "no_chain" and "no_chain" in TERMINATIONS and not p.converged
    assert p.n_iterations == 1 and p.claimed_chain_steps == 0 and np.all(p.r_con_m == 0)
    assert "no chain can close" in p.message and "relay heuristic" in p.message
    assert any(f.startswith("no chain") for f in p.flags)


def test_free_space_reach_and_initial_radii(scenario, fixed_plan):
    from baselines.planner import free_space_reach_m
    from envs.mission.world import World

    # free-space loss 32.45 + 20 log10(f / MHz) + 20 log10(d / km)
    budget = 32.45 + 20.0 * np.log10(915.0) + 20.0 * np.log10(2.5)
    assert free_space_reach_m(np.array([budget]), 915.0)[0] == pytest.approx(2500.0, rel=1e-12)
    six = 20.0 * np.log10(2.0)  # twice the distance
    assert free_space_reach_m(budget + six, 915.0) == pytest.approx(5000.0, rel=1e-12)
    assert free_space_reach_m(budget, 915.0, six) == pytest.approx(5000.0, rel=1e-12)
    # without given radii each link starts at max(R_init, its free-space reach): the base and target
    # links of the short case reach 4115 m in free space, above its R_init of 4100 m
    link = World(scenario).link_model
    reach = free_space_reach_m(link.l_max_db, 915.0)
    r0 = fixed_plan.history[0].r_con_m
    assert np.all(r0 >= R_INIT_M) and np.any(r0 > R_INIT_M)
    assert np.all(r0[:, 0] <= np.maximum(R_INIT_M, reach) + 1e-9)
    p = plan(scenario, PlannerSettings(rule="fixed", free_space_radii=False, **{**FAST, "max_iterations": 1}))
    assert np.all(p.history[0].r_con_m == R_INIT_M)


def test_one_model_per_run_when_reused(scenario, monkeypatch):
    # reuse_model: the MILP is built once and only its radii and bound (46) change between solves;
    # without it every solve builds its own. Both runs converge with every claimed step ITM-verified.
    import baselines.planner.iteration as iteration_mod

    built = []
    real = iteration_mod.build_model

    def counting(*args, **kwargs):
        built.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(iteration_mod, "build_model", counting)
    for reuse in (True, False):
        built.clear()
        p = plan(scenario, PlannerSettings(rule="fixed", reuse_model=reuse, **FAST))
        solves = len(p.history)
        assert p.converged and solves >= 2 and p.verified_chain_steps == p.claimed_chain_steps
        assert len(built) == (1 if reuse else solves)
