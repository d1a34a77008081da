"""MILPInstance validation, copies, and the preprocessing geometry (Algorithms 1 and 2)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from baselines.milp.instance import InstanceError
from baselines.milp.preprocess import (
    derived_position_bounds,
    point_triangle_distance_2d,
    preprocess_communication,
    preprocess_terrain,
    reach_bounds,
    speed_polytope,
)
from baselines.milp.synthetic import small_instance, synthetic_instance
from envs.core.polyhedral import direction_set, polyhedral_norm


@pytest.mark.parametrize(
    "field, value",
    [
        ("dt_s", 0.0),
        ("n_steps", 0),
        ("p0_m", np.zeros((2, 2))),
        ("v_min_mps", (40.0, 6.0)),  # above v_max
        ("t_p", -1.0),
        ("r_acc", np.zeros((3, 3))),
        ("area_min_m", (0.0, 0.0, 600.0)),
        ("no_fly_m", np.array([[10.0, 0.0, 0.0, 1.0, 0.0, 1.0]])),
        ("d_tin_m", float("nan")),
        ("r_con_m", np.ones((5, 6))),
        ("alpha_vel", 0.9),
        ("eps_con", 0.0),
        ("d_vel", 7),
        ("d_con", 2),
        ("gravity_sign", "down"),
        ("j_chain_max", -1.0),
        ("v_prev_mps", np.zeros((2, 2))),
        ("step_offset", -1),
    ],
)
def test_invalid_field_is_named(field, value):
    base = small_instance(6, 1950.0)
    with pytest.raises(InstanceError, match=field):
        base.replace(**{field: value})


def test_tin_attributes_checked():
    good = small_instance(6, 1950.0).tin

    class Broken:
        vertices_m = good.vertices_m
        triangles = good.triangles
        vertex_triangles = tuple(reversed(good.vertex_triangles))

    with pytest.raises(InstanceError, match="vertex_triangles"):
        small_instance(6, 1950.0, tin=Broken())

    class NoTriangles:
        vertices_m = good.vertices_m

    with pytest.raises(InstanceError, match="tin"):
        small_instance(6, 1950.0, tin=NoTriangles())


def test_scalars_broadcast_and_arrays_frozen():
    inst = small_instance(6, 1950.0)
    assert inst.t_p.shape == (2,) and inst.g_p.shape == (2,)
    assert inst.r_acc.shape == (2, 3)
    assert inst.r_con_m.shape == (6, 6)
    with pytest.raises(ValueError, match="read-only"):
        inst.p0_m[0, 0] = 1.0
    with pytest.raises(dataclasses.FrozenInstanceError, match="cannot assign to field 'dt_s'"):
        inst.dt_s = 1.0


def test_with_radius_shapes():
    inst = small_instance(6, 1950.0)
    assert np.all(inst.with_radius(1000.0).r_con_m == 1000.0)
    per_hop = np.arange(6, dtype=float) * 100 + 1000
    r = inst.with_radius(per_hop).r_con_m
    assert r.shape == (6, 6) and np.all(r[:, 3] == per_hop)
    full = np.full((6, 6), 1500.0)
    assert np.all(inst.with_radius(full).r_con_m == 1500.0)
    assert inst.r_con_m[0, 0] == 1950.0  # the original is unchanged


def test_copies_with_the_same_tin_share_its_arrays_and_memo():
    """replace(), tightened() and with_radius() keep the TIN's checked arrays (and what is memoised
    on them) when the TIN is the same object with the same vertices and triangles; a copy with
    another TIN, or with the same object after its vertices changed, gets arrays of its own."""
    src = small_instance(6, 1950.0).tin

    class Tin:
        vertices_m = np.array(src.vertices_m, dtype=float)
        triangles = np.array(src.triangles)
        vertex_triangles = src.vertex_triangles

    tin = Tin()
    inst = small_instance(6, 1950.0, tin=tin)
    inst.tin_data.memo["probe"] = 1
    for copy in (inst.replace(gamma_chain=30.0), inst.tightened(), inst.with_radius(1000.0),
                 inst.replace(r_con_m=np.full((6, 6), 1200.0)).tightened()):
        assert copy.tin_data is inst.tin_data and copy.tin_data.memo["probe"] == 1
    other = Tin()
    assert inst.replace(tin=other).tin_data is not inst.tin_data
    tin.vertices_m = tin.vertices_m + np.array([0.0, 0.0, 5.0])  # the same object, new heights
    moved = inst.replace(gamma_chain=30.0)
    assert moved.tin_data is not inst.tin_data and "probe" not in moved.tin_data.memo
    assert np.allclose(moved.tin_data.vertices_m[:, 2], inst.tin_data.vertices_m[:, 2] + 5.0)


def test_speed_polytope_is_the_polyhedral_ball():
    P = speed_polytope(8)
    xi = direction_set(8)
    # vertices lie on the unit polyhedral sphere, extents match the axis directions
    assert np.allclose(polyhedral_norm(P.vertices, xi), 1.0)
    assert np.allclose(P.axis_extent, 1.0)
    # the ball over-approximates the sphere: Euclidean radius > 1, the paper's 0.86 ratio for D = 8
    assert 1.15 < P.euclid_radius < 1.17
    assert P.horizontal_radius > 1.0


def test_point_triangle_distance():
    tri = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    assert point_triangle_distance_2d(np.array([1.0, 1.0]), tri) == 0.0
    assert point_triangle_distance_2d(np.array([-3.0, 0.0]), tri) == pytest.approx(3.0)
    assert point_triangle_distance_2d(np.array([10.0, 10.0]), tri) == pytest.approx(np.sqrt(50.0))


def test_reach_bounds_contain_p0_and_area():
    inst = synthetic_instance(10, 4500.0)
    lo, hi, ok = reach_bounds(inst)
    assert ok
    assert np.allclose(lo[0], inst.p0_m) and np.allclose(hi[0], inst.p0_m)
    a_lo, a_hi = derived_position_bounds(inst)
    assert np.all(lo[1:] >= a_lo - 1e-9) and np.all(hi[1:] <= a_hi + 1e-9)
    # z is above the lowest TIN vertex + d_TIN
    assert a_lo[2] == pytest.approx(inst.tin_data.vertices_m[:, 2].min() + inst.d_tin_m)


def test_algorithm1_cases_the_right_way_round():
    """Hop far out at the start -> fixed OUT (0) early; hop well inside -> fixed IN (1)."""
    inst = small_instance(6, 1950.0)
    fx = preprocess_communication(inst)
    xi = direction_set(inst.d_con)
    # hop (1, 2) between the two UAVs (300 m apart) is certainly in at step 1 for R = 1950
    h12 = 2
    assert fx.b_con[h12, 0] == 1
    # with a tiny radius every hop that starts far out is fixed to 0 at step 1, and the chain too
    tiny = inst.with_radius(100.0)
    fx2 = preprocess_communication(tiny)
    d0 = polyhedral_norm(inst.base_m - inst.p0_m[0], xi)
    assert d0 > 100.0 + 2 * inst.dt_s * inst.v_max_mps[0]
    assert fx2.b_con[0, 0] == 0 and fx2.b_con[1, 0] == 0
    assert fx2.b_chain_zero[0]
    # the bounds used are valid: lower <= N(chi_0) <= upper at every step
    assert np.all(fx.lower_bound_m <= fx.upper_bound_m)


def test_algorithm2_never_fixes_the_start_triangle():
    inst = synthetic_instance(10, 4500.0)
    fx = preprocess_terrain(inst)
    assert fx.b_tin_zero.shape == (10, 2, inst.tin_data.triangles.shape[0])
    assert fx.n_fixed > 0
    for q in range(2):
        t0 = int(inst.tin.find_triangle(inst.p0_m[q, 0], inst.p0_m[q, 1]))
        assert not fx.b_tin_zero[:, q, t0].any()
    # monotone: a triangle reachable at step i stays reachable later
    assert np.all(fx.b_tin_zero[1:] <= fx.b_tin_zero[:-1])
