"""Scenario model: loading, every validation rule, and the paper scenario on real terrain."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import pydantic
import pytest
import yaml

from envs.scenario.model import (
    Scenario,
    ScenarioError,
    TINSpec,
    default_scenario,
    default_scenario_path,
    load_scenario,
    scenario_from_dict,
)
from envs.mission.world import World, as_world

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def paper_dict() -> dict:
    return yaml.safe_load(default_scenario_path().read_text())


def _with(d: dict, path: str, value) -> dict:
    out = copy.deepcopy(d)
    node = out
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node[k]
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value
    return out


def test_configs_paper_is_the_packaged_default() -> None:
    assert (ROOT / "configs" / "paper.yaml").resolve() == default_scenario_path()


def test_paper_scenario_values(paper_dict: dict) -> None:
    sc = scenario_from_dict(paper_dict)
    assert sc.n_uavs == 2 and sc.n_steps == 50
    assert sc.uav_array("v_max_mps").tolist() == [33.0, 25.0]
    assert sc.uav_array("v_cruise_mps").tolist() == [25.0, 21.0]
    assert sc.no_fly_array.tolist() == [[3500, 5000, 3500, 5000, 0, 500]]
    assert sc.milp.gamma_chain == 60 and sc.safety.d_tin_m == 100
    assert [r.tx_power_dbm for r in sc.radios] == [37, 27, 27, 37]


def test_paper_scenario_loads_on_real_terrain() -> None:
    sc = default_scenario()
    world = World(sc)
    t, st = world.terrain, world.stations_m
    # stations stand on the ground with their masts
    for k, station in enumerate((sc.base, sc.target)):
        g = float(t.height(np.array(st[k, 0]), np.array(st[k, 1])))
        assert st[k, 2] == pytest.approx(g + station.antenna_height_m)
        assert g > 0.0, "stations must be on land"
    # UAVs start with at least d_TIN of clearance
    for u in sc.uavs:
        g = float(t.height(np.array(u.start_m[0]), np.array(u.start_m[1])))
        assert u.start_m[2] - g >= sc.safety.d_tin_m
    assert world.tin is world.tin and world.arrays is world.arrays, "derived objects are built once per world"


def test_paper_tin_is_the_coarse_one_and_admissible() -> None:
    # The paper keeps its 16-vertex upper TIN (Fig. 3b): both starts lie above TIN + d_TIN and
    # the ceiling above the TIN's top + d_TIN, so the planner's model admits them.
    sc = default_scenario()
    world = World(sc)
    tin = world.tin
    assert (tin.n_vertices, tin.bound, tin.within_tolerance) == (16, "upper", None)
    st = sc.starts_m
    assert np.all(st[:, 2] - (tin.height(st[:, 0], st[:, 1]) + sc.safety.d_tin_m) >= 50.0)
    assert float(tin.vertices_m[:, 2].max()) + sc.safety.d_tin_m < sc.area.z_max


def test_the_default_tin_spec_refines_near_the_starts_and_the_corridor(paper_dict: dict) -> None:
    d = copy.deepcopy(paper_dict)
    del d["milp"]["tin"]
    sc = scenario_from_dict(d)
    assert sc.milp.tin == TINSpec()
    world = World(sc)
    tin = world.tin
    spec = TINSpec()
    assert tin.n_vertices <= spec.max_vertices
    # the same TIN from the spec directly, and a finer one near the starts than the paper's
    again = spec.build(world.terrain, starts_xy_m=sc.starts_m[:, :2], stations_xy_m=world.stations_m[:, :2])
    np.testing.assert_array_equal(again.vertices_m, tin.vertices_m)
    st = sc.starts_m
    coarse = World(default_scenario()).tin
    assert np.all(tin.height(st[:, 0], st[:, 1]) < coarse.height(st[:, 0], st[:, 1]))


def test_round_trip_through_dict(paper_dict: dict) -> None:
    sc = scenario_from_dict(paper_dict)
    again = scenario_from_dict(sc.to_dict())
    assert again == sc


@pytest.mark.parametrize(
    "path,value,needle",
    [
        ("uavs.0.v_min_mps", 40.0, "v_min_mps (40.0) is above v_max_mps"),
        ("uavs.0.v_cruise_mps", 40.0, "v_cruise_mps"),
        ("time.horizon_s", 151.0, "multiple of time.dt_s"),
        ("time.dt_s", -1.0, "time.dt_s"),
        ("area.x_max", -5.0, "area.x_min"),
        ("radio.itm.f_mhz", 10.0, "outside ITM's range"),
        ("radio.itm.f_mhz", 30000.0, "outside ITM's range"),
        ("radio.itm.n_0", 200.0, "n_0"),
        ("radio.itm.climate", 9, "climate"),
        ("radio.itm.mdvar", 4, "mdvar"),
        ("radio.itm.time_pct", 100.0, "time_pct"),
        ("radio.itm.sigma", 0.0, "sigma"),
        ("radio.itm.epsilon", 0.5, "epsilon"),
        ("radio.itm.pol", 2, "pol"),
        ("milp.d_con", 7, "even integer"),
        ("uavs.0.start_m", [4000.0, 4000.0, 250.0], "inside no_fly[0]"),
        ("uavs.1.start_m", [6000.0, 5450.0, 250.0], "collision box"),
        ("uavs.0.start_m", [8000.0, 5500.0, 250.0], "outside the area"),
        ("base.position_m", [4200.0, 4200.0], "inside no_fly[0]"),
        ("target.position_m", [9000.0, 6000.0], "outside the area"),
        ("uavs.0.name", "uav_1", "unique"),
        ("safety.d_tin_m", -1.0, "d_tin_m"),
    ],
)
def test_validation_rules_name_field_and_reason(paper_dict: dict, path: str, value, needle: str) -> None:
    with pytest.raises(ScenarioError) as exc:
        scenario_from_dict(_with(paper_dict, path, value))
    assert needle in str(exc.value)


def test_unknown_keys_are_rejected(paper_dict: dict) -> None:
    bad = copy.deepcopy(paper_dict)
    bad["radio"]["itm"]["frequency"] = 2400
    with pytest.raises(ScenarioError, match=r"radio\.itm\.frequency"):
        scenario_from_dict(bad)
    bad = copy.deepcopy(paper_dict)
    bad["colour"] = "red"
    with pytest.raises(ScenarioError, match="colour"):
        scenario_from_dict(bad)


def test_missing_field_is_named(paper_dict: dict) -> None:
    bad = copy.deepcopy(paper_dict)
    del bad["time"]
    with pytest.raises(ScenarioError, match="time"):
        scenario_from_dict(bad)


def test_malformed_yaml_names_the_file(tmp_path: Path) -> None:
    p = tmp_path / "broken.yaml"
    p.write_text("name: x\nterrain: [unclosed\n")
    with pytest.raises(ScenarioError, match="broken.yaml: malformed YAML"):
        load_scenario(p)


def test_non_mapping_yaml(tmp_path: Path) -> None:
    p = tmp_path / "list.yaml"
    p.write_text("- 1\n- 2\n")
    with pytest.raises(ScenarioError, match="invalid scenario: expected a mapping, got list"):
        load_scenario(p)


def test_missing_file() -> None:
    with pytest.raises(ScenarioError, match="cannot read scenario file"):
        load_scenario("/nonexistent/scenario.yaml")


def test_missing_dem_file(tmp_path: Path, paper_dict: dict) -> None:
    p = tmp_path / "s.yaml"
    p.write_text(yaml.safe_dump(_with(paper_dict, "terrain.dem", "tiles/N55W003.hgt")))
    with pytest.raises(ScenarioError, match="does not exist"):
        load_scenario(p)


def test_uav_start_below_ground_or_clearance(tmp_path: Path, paper_dict: dict) -> None:
    sc = default_scenario()
    g = float(World(sc).terrain.height(np.array(6000.0), np.array(5500.0)))
    for z, needle in ((max(g - 5.0, 0.0), "below ground"), (g + 50.0, "less than safety.d_tin_m")):
        if z < 0:
            continue
        p = tmp_path / f"s{z:.0f}.yaml"
        p.write_text(yaml.safe_dump(_with(paper_dict, "uavs.0.start_m", [6000.0, 5500.0, z])))
        if needle == "below ground" and g < 5.0:
            continue
        with pytest.raises(ScenarioError, match=needle):
            load_scenario(p)


def test_area_outside_dem(tmp_path: Path, paper_dict: dict) -> None:
    p = tmp_path / "far.yaml"
    p.write_text(yaml.safe_dump(_with(paper_dict, "terrain.origin", {"lat_deg": 10.0, "lon_deg": 10.0, "h_m": 0.0})))
    with pytest.raises(ScenarioError, match="terrain"):
        load_scenario(p)


def test_scenario_is_immutable(paper_dict: dict) -> None:
    sc = scenario_from_dict(paper_dict)
    with pytest.raises(pydantic.ValidationError, match="Instance is frozen"):
        sc.name = "other"  # type: ignore[misc]
    with pytest.raises(pydantic.ValidationError, match="frozen"):
        sc.time.dt_s = 1.0  # type: ignore[misc]
    assert sc.name == paper_dict["name"] and sc.time.dt_s == paper_dict["time"]["dt_s"]


def test_scenario_is_plain_data_and_the_world_holds_what_is_derived():
    a, b = default_scenario(), default_scenario()
    wa = World(a)
    wa.arrays, wa.link_model  # derived objects live on the world, not on the scenario
    assert a == b and hash(a) == hash(b)
    assert set(a.__dict__) == set(Scenario.model_fields)  # no cache attributes on the scenario
    assert wa.arrays is wa.arrays and wa.link_model is wa.link_model  # built once per world
    assert World(b).arrays is not wa.arrays  # one world per scenario object, nothing shared
    assert as_world(wa) is wa and as_world(a) is not wa
    d = a.to_dict()
    d["name"] = "other"
    assert scenario_from_dict(d, source_dir=a.source_dir) != a
    assert a.model_copy(update={"name": "copy"}) != a
    assert a != "not a scenario"
    with pytest.raises(TypeError, match="World needs a Scenario"):
        World(d)  # type: ignore[arg-type]
