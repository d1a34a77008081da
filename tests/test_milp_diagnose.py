"""baselines.milp.diagnose: infeasible instances get the right one-line reason (group, UAV, step,
amount); the planner's NoPlanError carries it."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.milp.diagnose import (
    GROUPS,
    Diagnosis,
    Finding,
    diagnose,
    tin_min_over_rectangle,
)
from baselines.milp.instance import tin_arrays
from baselines.milp.solve import SolverOptions
from baselines.scenario_instance import instance_from_scenario
from envs.mission.world import World
from envs.scenario.model import default_scenario, scenario_from_dict

NAMES = ["uav_0", "uav_1"]


@pytest.fixture(scope="module")
def world() -> World:
    return World(default_scenario())


@pytest.fixture(scope="module")
def inst(world):
    return instance_from_scenario(world)


def _with_start(inst, q: int, p) -> object:
    p0 = inst.p0_m.copy()
    p0[q] = p
    return inst.replace(p0_m=p0)


def test_the_paper_instance_has_no_finding(inst) -> None:
    d = diagnose(inst, uav_names=NAMES)
    assert d.method == "none" and d.findings == () and d.groups == ()
    assert "no single constraint group" in d.summary()


def test_start_inside_a_no_fly_box(inst) -> None:
    # the scenario model rejects this at load; the instance is built directly
    d = diagnose(_with_start(inst, 0, [4250.0, 4250.0, 250.0]), uav_names=NAMES)
    assert d.method == "reach" and d.groups == ("no_fly",)
    f = d.findings[0]
    assert (f.uavs, f.step) == ((0,), 1)
    # 500 m to the top face (the area lets it stand there), 99 m climb in one step at 33 m/s
    assert f.shortfall == pytest.approx(250.0 - 3.0 * 33.0)
    assert d.summary().startswith("infeasible: no_fly: uav_0 starts inside no-fly box 0 and is 151.0 m short")


def test_ceiling_below_the_terrain(inst, world) -> None:
    low = inst.replace(area_max_m=np.array([7000.0, 7000.0, 140.0]), p0_m=inst.p0_m - [0.0, 0.0, 120.0])
    d = diagnose(low, uav_names=NAMES)
    assert d.method == "reach" and set(d.groups) == {"area"}
    f = d.findings[0]
    assert (f.uavs, f.step) == ((0,), 1)
    # exact: the lowest TIN + d_TIN within one step of the start, minus the ceiling
    x, y = inst.p0_m[0, :2]
    r = 3.0 * 33.0
    need = tin_min_over_rectangle(inst.tin_data, x - r, x + r, y - r, y + r) + inst.d_tin_m
    assert f.shortfall == pytest.approx(need - 140.0)
    assert "ceiling z_max = 140 m" in d.summary() and "raise area.z_max" in d.summary()


def _under_the_tin(horizon_s: float = 150.0):
    """The paper scenario with a coarse upper TIN (the corners only: a plane over every peak,
    200 m above the ground at the starts) and starts 5 m above ground + d_TIN: valid against the
    real terrain, but constraint (41) cannot hold at step 1."""
    data = default_scenario().to_dict()
    data["time"]["horizon_s"] = horizon_s
    data["milp"]["tin"] = {"max_vertices": 4, "tolerance_m": None, "focus_tolerance_m": None, "bound": "upper"}
    data["uavs"][0]["start_m"] = [6000.0, 5500.0, 105.0]
    data["uavs"][1]["start_m"] = [6000.0, 5000.0, 125.0]
    return scenario_from_dict(data, source_dir=default_scenario().source_dir)


def test_start_under_the_tin_on_a_valid_scenario() -> None:
    w = World(_under_the_tin())
    inst = instance_from_scenario(w)
    d = diagnose(inst, uav_names=NAMES)
    assert d.method == "reach" and "terrain" in d.groups
    f = next(f for f in d.findings if f.group == "terrain")
    assert f.step == 1
    q = f.uavs[0]
    x, y, z = inst.p0_m[q]
    r = 3.0 * inst.v_max_mps[q]
    need = tin_min_over_rectangle(inst.tin_data, x - r, x + r, y - r, y + r) + inst.d_tin_m
    assert f.shortfall == pytest.approx(need - (z + r)) and f.shortfall > 0
    assert f"{NAMES[q]} starts at z = {z:.1f} m" in f.message and "refine the TIN" in f.message


def test_starts_in_each_others_collision_box(inst) -> None:
    wide = _with_start(inst, 1, inst.p0_m[0] + [10.0, 0.0, 0.0]).replace(d_col_m=np.array([400.0, 400.0, 400.0]))
    d = diagnose(wide, uav_names=NAMES)
    assert d.groups == ("collision",)
    f = d.findings[0]
    # 10 m apart in x, at most 3 (33 + 25) m more after one step
    assert f.uavs == (0, 1) and f.shortfall == pytest.approx(400.0 - (10.0 + 3 * 33.0 + 3 * 25.0))
    assert "start 10.0 m apart in x" in d.summary()


def test_start_outside_the_area_and_the_chain_bound(inst) -> None:
    d = diagnose(_with_start(inst, 0, [-500.0, 5500.0, 250.0]), uav_names=NAMES)
    assert d.groups == ("area",) and d.findings[0].shortfall == pytest.approx(500.0 - 99.0)
    tight = inst.replace(j_chain_max=0.0, r_con_m=np.full_like(inst.r_con_m, 500.0))
    d = diagnose(tight)
    assert d.groups == ("chain_bound",) and d.findings[0].uavs == ()
    assert d.findings[0].shortfall > 0 and "bound (46)" in d.summary()


def test_relaxation_names_the_group_the_reach_checks_miss(inst) -> None:
    # Two UAVs 10 m apart in the area's corner at the ceiling, collision box 160 m: the reach
    # check (which ignores the area) lets them separate, but the area walls do not.
    p0 = np.array([[5.0, 5.0, 500.0], [15.0, 5.0, 500.0]])
    corner = inst.replace(p0_m=p0, d_col_m=np.array([160.0, 160.0, 160.0]), no_fly_m=np.zeros((0, 6)))
    assert diagnose(corner).method == "none"
    d = diagnose(corner, relax=True, solver_options=SolverOptions(solver="SCIP", time_limit_s=20.0))
    assert d.method == "relaxation" and "collision" in d.groups
    assert "no_fly" not in d.groups and "terrain" not in d.groups
    assert d.relaxation_status[0] == "horizon 4: infeasible"
    assert d.summary().startswith("infeasible: ")


def test_tin_min_over_rectangle_is_exact(world) -> None:
    tin = tin_arrays(world.tin)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x0, y0 = rng.uniform(0, 6000, 2)
        x1, y1 = x0 + rng.uniform(50, 1000), y0 + rng.uniform(50, 1000)
        gx, gy = np.meshgrid(np.linspace(x0, x1, 201), np.linspace(y0, y1, 201))
        sampled = world.tin.height(gx, gy).min()
        exact = tin_min_over_rectangle(tin, x0, x1, y0, y1)
        assert exact <= sampled + 1e-9 and exact >= sampled - 5.0
    assert tin_min_over_rectangle(tin, -900.0, -800.0, 0.0, 10.0) == np.inf


def test_records_and_arguments(inst) -> None:
    f = Finding("terrain", (1,), 3, 12.5, "msg")
    d = Diagnosis(findings=(f, f), method="reach")
    assert d.summary() == "infeasible: terrain: msg (+1 more)" and d.groups == ("terrain",)
    assert set(GROUPS) >= {"area", "no_fly", "collision", "terrain", "speed", "chain_bound"}
    with pytest.raises(ValueError, match="uav_names"):
        diagnose(inst, uav_names=["only one"])


def test_the_planner_raises_with_the_diagnosis() -> None:
    # the hook in baselines.planner.plan: an infeasible first solve raises NoPlanError carrying it
    from baselines import planner

    sc = _under_the_tin(horizon_s=9.0)
    with pytest.raises(planner.NoPlanError) as exc:
        planner.plan(sc, planner.PlannerSettings(rule="fixed", time_limit_s=20.0, max_iterations=1))
    diag = exc.value.diagnosis
    assert diag is not None and "terrain" in diag.groups
    assert diag.summary() in str(exc.value)


def test_cli_prints_the_diagnosis_in_one_line(tmp_path) -> None:
    import os
    import subprocess
    import sys
    from pathlib import Path

    import yaml

    sc = _under_the_tin(horizon_s=9.0)
    cfg = tmp_path / "under_tin.yaml"
    cfg.write_text(yaml.safe_dump(sc.to_dict(), sort_keys=False))  # the embedded DEM needs no source_dir
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "agents.cli", "plan", str(cfg), "--out", str(out), "--max-iterations", "1"],
                          capture_output=True, text=True, timeout=600,
                          env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("skyrelay:")]
    assert len(lines) == 1, proc.stderr
    assert "no plan, nothing written: infeasible: terrain: uav_0" in lines[0]
    assert "below TIN + d_TIN" in lines[0]
    assert not out.exists()


def test_an_area_smaller_than_one_step_at_v_min(inst) -> None:
    # an 8 m box (every axis) about uav_0's start: at v_min 6 m/s and dt 3 s it moves >= 17 m a step
    p0 = inst.p0_m.copy()
    p0[1] = p0[0] + [2.0, 2.0, 0.0]
    lo, hi = p0[0] - 4.0, p0[0] + 4.0
    small = inst.replace(p0_m=p0, area_min_m=lo, area_max_m=hi, no_fly_m=np.zeros((0, 6)),
                         d_col_m=np.zeros(3), d_tin_m=0.0)
    d = diagnose(small, uav_names=NAMES)
    assert d.method == "reach" and d.groups[0] == "speed"
    f = d.findings[0]
    need = 3.0 * 6.0 / small.alpha_vel
    assert f.uavs == (0,) and f.shortfall > 0 and f.shortfall < need
    assert "too small for uav_0's minimum speed: v_min 6 m/s moves it at least 17.1 m" in d.summary()
    # a roomy area at the same speeds: no such finding
    assert "speed" not in diagnose(inst, uav_names=NAMES).groups
