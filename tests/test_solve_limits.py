"""Solves that stop when they stall while Algorithm 3's loop is far from convergence
(``solve_limits``), the settings' identity (caches and dataset digests), and the planner's record
of each solve's limits and timings."""

from __future__ import annotations

from pathlib import Path

import pytest

from baselines.planner import PlannerSettings, plan
from baselines.planner.settings import PlannerConfigError, neutral_overrides, settings_from_dict
from envs.scenario.model import load_scenario, scenario_from_dict

ROOT = Path(__file__).resolve().parent.parent
OFF = {"enabled": False}


def test_limits_follow_the_loop():
    s = PlannerSettings(time_limit_s=30.0, carry_over_s=10.0,
                        solve_limits={"enabled": True, "stall_s": 4.0, "carry_over_far_s": 2.0, "near_failing_hops": 2,
                                      "near_stall_s": 8.0, "near_carry_over_nodes": None})
    assert s.limits(first=True, last_failing_chain=None) == (30.0, 2.0, 4.0, None, 1, True)    # the run's first solve is far
    assert s.limits(first=False, last_failing_chain=3) == (30.0, 2.0, 4.0, None, 1, True)     # ITM refuted 3 > 2 claimed hops
    assert s.limits(first=False, last_failing_chain=2) == (30.0, 10.0, 8.0, None, 4, False)  # near: the full carry-over, repeated, no sub-MIPs
    assert s.limits(first=False, last_failing_chain=0) == (30.0, 10.0, 8.0, None, 4, False)
    no_near_stall = s.with_overrides(solve_limits={**s.solve_limits.model_dump(), "near_stall_s": None})
    assert no_near_stall.limits(first=False, last_failing_chain=0) == (30.0, 10.0, None, None, 4, False)
    short = s.with_overrides(carry_over_s=1.0)
    assert short.limits(first=True, last_failing_chain=None).carry_over_s == 1.0    # never above carry_over_s
    off = s.with_overrides(solve_limits=OFF)
    assert off.limits(first=True, last_failing_chain=None) == (30.0, 10.0, None, None, 1, True)
    # near convergence a node limit, with its own safety limit, replaces the carry-over's wall-clock limit
    nodes = s.with_overrides(solve_limits={**s.solve_limits.model_dump(), "near_carry_over_nodes": 1,
                                           "near_carry_over_max_s": 90.0})
    assert nodes.limits(first=False, last_failing_chain=1) == (30.0, 90.0, 8.0, 1, 4, False)
    assert nodes.limits(first=False, last_failing_chain=3) == (30.0, 2.0, 4.0, None, 1, True)  # far solves keep theirs
    assert nodes.with_overrides(carry_over_s=0.0).limits(first=False, last_failing_chain=1).carry_over_s == 0.0
    assert nodes.with_overrides(solve_limits=OFF).limits(first=False, last_failing_chain=1).carry_over_nodes is None
    shipped = PlannerSettings().solve_limits
    assert shipped.near_carry_over_nodes == 1 and shipped.near_carry_over_max_s >= 60.0
    assert shipped.near_carry_over_passes == 4
    once = s.with_overrides(solve_limits={**s.solve_limits.model_dump(), "near_carry_over_passes": 1})
    assert once.limits(first=False, last_failing_chain=0).carry_over_passes == 1
    assert shipped.near_carry_over_sub_mips is False
    subs = s.with_overrides(solve_limits={**s.solve_limits.model_dump(), "near_carry_over_sub_mips": True})
    assert subs.limits(first=False, last_failing_chain=0).carry_over_sub_mips is True


def test_solve_limits_validate_with_the_shipped_defaults():
    s = settings_from_dict({"solve_limits": {"stall_s": 2.5}})
    shipped = PlannerSettings()
    assert s.solve_limits.stall_s == 2.5 and s.solve_limits.enabled == shipped.solve_limits.enabled
    assert s.solve_limits.near_failing_hops == shipped.solve_limits.near_failing_hops
    for bad in ({"stall_s": 0}, {"near_failing_hops": -1}, {"carry_over_far_s": -1.0}, {"near_stall_s": 0.0},
                {"near_carry_over_nodes": 0}, {"near_carry_over_max_s": 0.0}, {"near_carry_over_passes": 0},
                {"near_carry_over_sub_mips": "sometimes"}, {"nope": 1}):
        with pytest.raises(PlannerConfigError, match="solve_limits"):
            settings_from_dict({"solve_limits": bad})


def test_identity_leaves_out_an_option_that_is_off():
    on = PlannerSettings()
    off = on.with_overrides(solve_limits=OFF)
    assert "solve_limits" in on.identity() and "solve_limits" not in off.identity()
    assert off.identity() == {k: v for k, v in off.model_dump(mode="json").items() if k != "solve_limits"}
    assert neutral_overrides({"time_limit_s": 10.0, "solve_limits": OFF}) == {"time_limit_s": 10.0}
    assert neutral_overrides({"solve_limits": {"stall_s": 2.0}}) == {"solve_limits": {"stall_s": 2.0}}


def test_the_reference_configs_pin_the_option_off_and_keep_their_keys():
    """The held-out suites, demonstrations and DAgger labellers keep the planner their shipped
    results were made with: their planner cache keys equal those of settings without the option."""
    from agents.evaluate.config import load_heldout_config
    from agents.evaluate.methods import _digest

    for name in ("heldout.yaml", "heldout_relay.yaml", "heldout_relay_unseen.yaml"):
        c = load_heldout_config(ROOT / "configs" / name)
        s = c.planner.planner_settings(c.source_dir)
        assert s.solve_limits.enabled is False, name
        plain = {k: v for k, v in s.model_dump(mode="json").items() if k != "solve_limits"}
        assert _digest(s.identity()) == _digest(plain), name


def _short_scenario():
    sc = load_scenario(ROOT / "configs" / "paper.yaml")
    d = sc.to_dict()
    d["time"]["horizon_s"] = 45.0
    return scenario_from_dict(d, source_dir=sc.source_dir)


def test_far_solves_stop_when_they_stall_and_near_ones_get_the_full_limit():
    limits = {"enabled": True, "stall_s": 1.0, "carry_over_far_s": 1.0, "near_failing_hops": 2, "near_stall_s": None}
    p = plan(_short_scenario(), PlannerSettings(time_limit_s=20.0, rel_gap=0.0, max_iterations=6, solve_limits=limits))
    assert p.n_iterations >= 1
    prev = None
    for r in p.history:
        far = prev is None or prev.n_failing_chain > 2
        assert r.time_limit_s == 20.0
        assert r.solver_own_s is not None and r.first_incumbent_s is not None and r.incumbent_s is not None
        if "without a new incumbent" in r.note:
            assert far, (r.index, r.note)                       # only a far solve stops on a stall ...
            assert r.solver_own_s - r.incumbent_s >= 1.0 - 1e-3  # ... one stall after its last incumbent
            assert r.solver_own_s < 20.0
        prev = r
    assert p.history[0].warm_start_accepted is True
    stalled = [r.index for r in p.history if r.status == "feasible" and "without a new incumbent" in r.note]
    assert stalled  # this short mission's solves stall: the rule is exercised
    assert any(f.startswith("stopped on a stall") and str(stalled) in f for f in p.flags), p.flags
