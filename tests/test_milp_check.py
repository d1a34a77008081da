"""The independent plan checker catches a hand-made violation of every rule."""

from __future__ import annotations

import inspect

import numpy as np
import pytest

import baselines.milp.check as check_mod
from baselines.milp.check import check_plan
from baselines.milp.constructive import constructive_start
from baselines.milp.synthetic import SimpleTIN, small_instance


@pytest.fixture(scope="module")
def base():
    inst = small_instance(6, 1950.0)
    P, V = constructive_start(inst)
    return inst, P, V


def _const_velocity_plan(inst, v):
    V = np.broadcast_to(np.asarray(v, dtype=float), (inst.n_steps, inst.n_uav, 3)).copy()
    P = np.concatenate([inst.p0_m[None], inst.p0_m[None] + np.cumsum(V * inst.dt_s, axis=0)])
    return P, V


def test_checker_is_independent_of_the_model_code():
    src = inspect.getsource(check_mod)
    assert "from .model" not in src and "baselines.milp.model" not in src


def test_feasible_plan_passes(base):
    inst, P, V = base
    chk = check_plan(inst, P, V)
    assert chk.ok, chk.summary()
    assert chk.min_tin_clearance_m >= inst.d_tin_m - 1e-6
    assert chk.cost_terms is not None and chk.objective == pytest.approx(chk.cost_terms.total)
    assert chk.chain_up.shape == (inst.n_steps,)


def test_shape(base):
    inst, P, V = base
    assert check_plan(inst, P[:-1], V).rules() == {"shape"}
    bad = P.copy()
    bad[2, 0, 0] = np.nan
    assert check_plan(inst, bad, V).rules() == {"shape"}


def test_dynamics(base):
    inst, P, V = base
    bad = P.copy()
    bad[3, 0, 0] += 5.0
    chk = check_plan(inst, bad, V)
    assert "dynamics" in chk.rules()
    assert {(v.step, v.uav) for v in chk.violations if v.rule == "dynamics"} == {(2, 0), (3, 0)}


def test_initial_position(base):
    inst, P, V = base
    chk = check_plan(inst, P + np.array([0.0, 10.0, 0.0]), V)
    assert "initial_position" in chk.rules() and "dynamics" not in chk.rules()


def test_bounds():
    inst = small_instance(6, 1950.0)
    P, V = _const_velocity_plan(inst, [25.0, 0.0, 0.0])  # heads east out of the 3 km area
    assert "bounds" in check_plan(inst, P, V).rules()


def test_speed_max_and_min():
    inst = small_instance(6, 1950.0)
    P, V = _const_velocity_plan(inst, [0.0, 0.0, 0.0])
    V[:, 0] = [40.0, 0.0, 0.0]  # too fast for both UAVs' V_max in the polyhedral norm
    V[:, 1] = [-3.0, 0.0, 0.0]  # alpha * N(v) = 3.15 < V_min
    P = np.concatenate([inst.p0_m[None], inst.p0_m[None] + np.cumsum(V * inst.dt_s, axis=0)])
    chk = check_plan(inst, P, V)
    assert {v.uav for v in chk.violations if v.rule == "speed_max"} == {0}
    assert {v.uav for v in chk.violations if v.rule == "speed_min"} == {1}
    # the polyhedral norm, not the Euclidean one: 34 m/s between two directions is allowed for UAV 1
    a = np.pi / 8
    P2, V2 = _const_velocity_plan(inst, [0.0, 0.0, 0.0])
    V2[:, 0] = [-34.0 * np.cos(a), -34.0 * np.sin(a), 0.0]
    V2[:, 1] = [-10.0, 0.0, 0.0]
    P2 = np.concatenate([inst.p0_m[None], inst.p0_m[None] + np.cumsum(V2 * inst.dt_s, axis=0)])
    assert "speed_max" not in check_plan(inst, P2, V2).rules()


def test_no_fly(base):
    inst, P, V = base
    c = P[3, 0]
    box = np.array([[c[0] - 20, c[0] + 20, c[1] - 20, c[1] + 20, c[2] - 20, c[2] + 20]])
    chk = check_plan(inst.replace(no_fly_m=box), P, V)
    assert ("no_fly", 3, 0) in {(v.rule, v.step, v.uav) for v in chk.violations}
    # on a face is allowed (the paper's non-strict inequalities)
    face = np.array([[c[0], c[0] + 40, c[1] - 20, c[1] + 20, c[2] - 20, c[2] + 20]])
    assert ("no_fly", 3, 0) not in {(v.rule, v.step, v.uav) for v in check_plan(inst.replace(no_fly_m=face), P, V).violations}


def test_collision(base):
    inst, P, V = base
    chk = check_plan(inst.replace(d_col_m=(2000.0, 2000.0, 2000.0)), P, V)
    assert "collision" in chk.rules()
    assert all(v.uav == (0, 1) for v in chk.violations if v.rule == "collision")


def test_tin_clearance_and_footprint(base):
    inst, P, V = base
    chk = check_plan(inst.replace(d_tin_m=400.0), P, V)
    assert "tin_clearance" in chk.rules()
    small = SimpleTIN(np.array([[0, 0, 10.0], [2000, 0, 10.0], [0, 2000, 10.0], [2000, 2000, 10.0]]))
    chk2 = check_plan(inst.replace(tin=small), P, V)
    assert "tin_footprint" in chk2.rules()


def test_real_terrain_is_reported_separately(base):
    inst, P, V = base

    class Peak:
        def height(self, x, y):
            return np.full(np.shape(x), 400.0)

    chk = check_plan(inst, P, V, terrain=Peak())
    assert chk.ok  # the MILP's rules still hold over the TIN
    assert not chk.ok_real_terrain
    assert chk.min_terrain_clearance_m < 0
    assert {v.rule for v in chk.real_terrain_violations} == {"terrain_clearance"}


def test_objective_comparison(base):
    inst, P, V = base
    J = check_plan(inst, P, V).objective
    assert check_plan(inst, P, V, objective=J, optimal=True).ok
    assert "objective_mismatch" in check_plan(inst, P, V, objective=J + 1.0, optimal=True).rules()
    # an incumbent may claim more than the trajectory's J (e.g. b_chain left at 0), never less
    assert check_plan(inst, P, V, objective=J + 1.0, optimal=False).ok
    assert "objective_above" in check_plan(inst, P, V, objective=J - 1.0, optimal=False).rules()


def test_chain_from_geometry(base):
    inst, P, V = base
    up = check_plan(inst, P, V).chain_up
    none = check_plan(inst.with_radius(10.0), P, V)
    assert not none.chain_up.any()
    assert none.cost_terms.chain == pytest.approx(inst.gamma_chain * inst.n_steps)
    assert check_plan(inst.with_radius(1e5), P, V).chain_up.all()
    assert up.dtype == bool


def _tin_height_one_by_one(V, tris, x, y, tol):
    """The definition, point by point and triangle by triangle: the first triangle whose smallest
    barycentric coordinate is largest; inside when that coordinate is at least -tol."""
    h, inside = np.full(len(x), np.nan), np.zeros(len(x), dtype=bool)
    for i, (px, py) in enumerate(zip(x, y)):
        best, z = -np.inf, np.nan
        for t in tris:
            a, b, c = V[t]
            det = (b[0] - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (b[1] - a[1])
            if abs(det) < 1e-12:
                continue
            l1 = ((px - a[0]) * (c[1] - a[1]) - (c[0] - a[0]) * (py - a[1])) / det
            l2 = ((b[0] - a[0]) * (py - a[1]) - (px - a[0]) * (b[1] - a[1])) / det
            l0 = 1.0 - l1 - l2
            s = min(l0, l1, l2)
            if s > best:
                best, z = s, l0 * a[2] + l1 * b[2] + l2 * c[2]
        inside[i] = best >= -tol
        h[i] = z if inside[i] else np.nan
    return h, inside


@pytest.mark.parametrize("seed", [0, 3])
def test_tin_height_is_the_definition_on_a_sampled_tin(seed):
    """check.tin_height (vectorised over points and triangles) against the definition, on a sampled
    scenario's TIN: random points inside and around it, its vertices, edge midpoints (shared by two
    triangles: the first wins), centroids and NaN coordinates; bit for bit."""
    from baselines.milp.check import tin_height
    from baselines.scenario_instance import instance_from_scenario
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    tin = instance_from_scenario(ScenarioSampler(SamplerConfig(n_uavs=2)).sample(seed)).tin_data
    V, tris = np.asarray(tin.vertices_m), np.asarray(tin.triangles)
    assert len(tris) > 50
    rng = np.random.default_rng(seed)
    lo, hi = V[:, :2].min(axis=0), V[:, :2].max(axis=0)
    P = np.concatenate([rng.uniform(lo - 300.0, hi + 300.0, size=(300, 2)), V[:, :2],
                        (V[tris[:40, 0], :2] + V[tris[:40, 1], :2]) / 2, V[tris[:40]][:, :, :2].mean(axis=1),
                        [[np.nan, lo[1]], [lo[0], np.nan]]])
    for tol in (1e-9, 1e-6):
        h, inside = tin_height(tin, P[:, 0], P[:, 1], tol=tol)
        h_ref, inside_ref = _tin_height_one_by_one(V, tris, P[:, 0], P[:, 1], tol)
        assert np.array_equal(inside, inside_ref)
        assert np.array_equal(h, h_ref, equal_nan=True)
    assert inside.sum() > 100 and (~inside).sum() > 10  # both kinds of point are there
    h, inside = tin_height(tin, np.array([]), np.array([]))
    assert h.shape == inside.shape == (0,)
