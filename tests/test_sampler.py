"""ScenarioSampler: deterministic from the seed, always valid, and varied."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from envs.scenario.sampler import SamplerConfig, ScenarioSampler
from envs.scenario.model import ScenarioError, scenario_fingerprint, scenario_from_dict
from envs.terrain.dem import embedded_terrain_names
from envs.mission.world import World


@pytest.fixture(scope="module")
def sampler() -> ScenarioSampler:
    return ScenarioSampler()


def _check_valid(sc) -> None:
    # The full model validation passes again on plain data, and the terrain checks hold.
    again = scenario_from_dict(sc.to_dict())
    assert again.to_dict() == sc.to_dict()
    t = World(sc).terrain
    for u in sc.uavs:
        g = float(t.height(np.array(u.start_m[0]), np.array(u.start_m[1])))
        assert u.start_m[2] >= g + sc.safety.d_tin_m
        assert u.start_m[2] <= sc.area.z_max
    for station in (sc.base, sc.target):
        assert float(t.height(np.array(station.position_m[0]), np.array(station.position_m[1]))) > 0.0
    sep = np.linalg.norm(np.subtract(sc.base.position_m, sc.target.position_m))
    assert sep >= SamplerConfig().min_station_separation_fraction * (sc.area.x_max - sc.area.x_min) - 1e-6
    assert 1 <= sc.n_uavs <= 6 and 0 <= len(sc.no_fly) <= 3


def test_same_seed_same_scenario(sampler: ScenarioSampler) -> None:
    a, b = sampler.sample(7), ScenarioSampler().sample(7)
    assert a.to_dict() == b.to_dict()


def test_different_seeds_differ(sampler: ScenarioSampler) -> None:
    dicts = [sampler.sample(s).to_dict() for s in range(6)]
    assert len({str(d) for d in dicts}) == 6


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(min_value=0, max_value=2**31 - 1))
def test_every_sample_is_valid(sampler: ScenarioSampler, seed: int) -> None:
    _check_valid(sampler.sample(seed))


def test_fixed_uav_count() -> None:
    s = ScenarioSampler(SamplerConfig(n_uavs=3))
    assert {s.sample(k).n_uavs for k in range(5)} == {3}


def test_bad_config_is_named() -> None:
    with pytest.raises(ValueError, match="area_size_m"):
        SamplerConfig(area_size_m=(9000.0, 5000.0))
    with pytest.raises(ValueError, match="n_uavs"):
        SamplerConfig(n_uavs=0)
    with pytest.raises(ValueError, match="unknown embedded terrain"):
        ScenarioSampler(SamplerConfig(terrains=("atlantis",)))


def test_impossible_ranges_give_a_clear_error() -> None:
    s = ScenarioSampler(SamplerConfig(area_size_m=(60000.0, 60000.0), max_tries=3))
    with pytest.raises(ScenarioError, match="no valid scenario for seed 1"):
        s.sample(1)


# ------------------------------------------------------------------ the planner's terrain model
ADMISSIBLE_SEEDS = range(34)  # x 3 UAV counts: 102 scenarios over every shipped terrain


def _admissibility(sc, tin) -> tuple[np.ndarray, float]:
    """Start altitude minus ``TIN + d_TIN`` per UAV, and the ceiling's room above the TIN's top + d_TIN."""
    st = sc.starts_m
    over = st[:, 2] - (tin.height(st[:, 0], st[:, 1]) + sc.safety.d_tin_m)
    return over, sc.area.z_max - (float(tin.vertices_m[:, 2].max()) + sc.safety.d_tin_m)


@pytest.mark.parametrize("n_uavs", [2, 3, 4])
def test_every_start_satisfies_the_planners_terrain_model(n_uavs: int) -> None:
    # Constraint (41) z >= TIN + d_TIN can hold at the first step: every start is at or above it
    # (by the sampler's start clearance), under the ceiling, and the ceiling clears the whole TIN;
    # the samples cover every shipped terrain.
    cfg = SamplerConfig(n_uavs=n_uavs)
    s = ScenarioSampler(cfg)
    terrains = set()
    for seed in ADMISSIBLE_SEEDS:
        sc, tin = s.sample_with_tin(seed)
        over, room = _admissibility(sc, tin)
        assert np.all(over >= cfg.start_clearance_m[0] - 1e-6), (seed, over)
        assert np.all(sc.starts_m[:, 2] <= sc.area.z_max), seed
        assert room >= cfg.ceiling_headroom_m[0] - 1e-6, (seed, room)
        assert sc.milp.tin == cfg.tin
        terrains.add(sc.terrain.dem)
    assert terrains == {f"embedded:{n}" for n in embedded_terrain_names()}


@pytest.mark.parametrize(("n_uavs", "seed"), [(2, 1), (3, 1), (4, 5)])
def test_the_samplers_tin_is_the_planners(n_uavs: int, seed: int) -> None:
    # the TIN the starts were drawn above is the one World (and so the MILP instance) builds
    sc, tin = ScenarioSampler(SamplerConfig(n_uavs=n_uavs)).sample_with_tin(seed)
    np.testing.assert_array_equal(World(sc).tin.vertices_m, tin.vertices_m)
    np.testing.assert_array_equal(World(sc).tin.triangles, tin.triangles)


def test_the_template_tin_can_be_kept() -> None:
    # tin=None: the template's TIN settings (the paper's 16 vertices), and the starts above that TIN
    s = ScenarioSampler(SamplerConfig(n_uavs=2, tin=None))
    sc, tin = s.sample_with_tin(1)
    assert sc.milp.tin == s.template.milp.tin and tin.n_vertices == 16
    over, room = _admissibility(sc, tin)
    assert np.all(over >= 0.0) and room > 0.0


def _fingerprint(sc) -> str:
    """The first 16 hex digits of the SHA-256 of the scenario's data as sorted-key JSON (floats
    written with their exact repr, so any change of any draw changes it)."""
    import hashlib
    import json

    return hashlib.sha256(json.dumps(sc.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


@pytest.mark.parametrize(
    ("config", "seed", "expected"),
    [
        ({}, 0, "c5be161ae0581050"),
        ({}, 3, "c20f88634f4ce34d"),
        ({}, 11, "fa0a6f7e0d3ebe94"),
        ({}, 2024, "9c9e76a56d119fe7"),
        ({"n_uavs": 4}, 1, "f43fe8a11c978f9a"),
        ({"n_uavs": 4}, 5, "5c24b7f84082c49d"),
        ({"n_uavs": 6, "n_no_fly": (3, 3)}, 2, "187132e4a37e8310"),
        ({"n_uavs": 6, "n_no_fly": (3, 3)}, 9, "6274571c733ee5d4"),
    ],
)
def test_sampled_scenarios_are_fixed_by_their_seed(config, seed, expected) -> None:
    # every draw of the sampler (terrain, window, stations, boxes, starts, speeds, radio) is pinned:
    # the same config and seed give the same scenario, bit for bit
    assert _fingerprint(ScenarioSampler(SamplerConfig(**config)).sample(seed)) == expected


# ---------------------------------------------------------------------------------------- relay task


def _relay_checks(sampler, seeds, verify):
    from envs.mission.relay_task import relay_chain_weight, relay_task_verdict
    from envs.mission.world import World

    for seed in seeds:
        sc = sampler.sample(seed)
        assert sc.description.endswith(f"relay task (gamma_chain {sc.milp.gamma_chain:g})")
        if seed in verify:
            world = World(sc)
            v = relay_task_verdict(world)
            assert v.ok, (seed, v.reason)
            assert not v.placement.chain_up_at_start and not v.placement.direct_link_up
            assert v.placement.hold_step <= sc.n_steps // 2
            assert sc.milp.gamma_chain == relay_chain_weight(world.arrays, 60.0) > 60.0


def test_relay_task_draws_pose_the_relay_task():
    s = ScenarioSampler(SamplerConfig(n_uavs=(2, 4), task="relay"))
    _relay_checks(s, seeds=[0, 5, 6], verify={0, 5})
    accepted = [r for r in s.attempts if r["outcome"] == "accepted"]
    assert [r["seed"] for r in accepted] == [0, 5, 6]
    rates = s.rejection_rates()
    assert sum(r["attempts"] for r in rates) == sum(1 for r in s.attempts if r["terrain"] is not None)
    assert all(abs(sum(v for k, v in r.items() if k.startswith("share_")) - 1.0) < 1e-9 for r in rates)
    rejected = {r["outcome"] for r in s.attempts} - {"accepted"}
    assert rejected <= {"invalid", "chain_up_at_start", "direct_link_up", "no_placement", "placement_late"}
    assert rejected  # seeds 5 and 6 are accepted at their third and fourth attempts


def test_relay_task_is_deterministic_and_differs_from_any():
    a = ScenarioSampler(SamplerConfig(n_uavs=2, task="relay")).sample(3)
    b = ScenarioSampler(SamplerConfig(n_uavs=2, task="relay")).sample(3)
    assert scenario_fingerprint(a) == scenario_fingerprint(b)
    c = ScenarioSampler(SamplerConfig(n_uavs=2, task="any")).sample(3)
    assert c.milp.gamma_chain == 60.0 and a.milp.gamma_chain > 60.0


def test_sampler_task_is_checked():
    with pytest.raises(ValueError, match="task must be 'any' or 'relay', got 'relays'"):
        SamplerConfig(task="relays")
    with pytest.raises(ValueError, match="max_tries must be a positive integer"):
        SamplerConfig(max_tries=0)


@pytest.mark.slow
def test_relay_task_over_many_seeds():
    for n in (2, 3, 4):
        s = ScenarioSampler(SamplerConfig(n_uavs=n, task="relay"))
        _relay_checks(s, seeds=range(100, 120), verify=set(range(100, 120)))
