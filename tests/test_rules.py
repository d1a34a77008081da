"""The margin-aware rule kernel of envs.mission.rules: each rule's depth in metres, with and
without a margin, in its compiled and its NumPy form, and its agreement with chain_rules."""

from __future__ import annotations

import numpy as np
import pytest

from envs.mission.rules import (
    VIOLATIONS,
    area_depth,
    area_depth_xyz,
    area_violation,
    chain_rules,
    collision_depth,
    collision_depth_xyz,
    collision_violation,
    ground_depth,
    ground_depth_m,
    ground_violation,
    no_fly_depth,
    no_fly_depth_xyz,
    no_fly_violation,
    pair_collision_depth,
    pair_collision_depth_xyz,
    rule_depths,
    static_depth_xyz,
    violation_flags,
)
from envs.mission.world import World
from envs.scenario.model import default_scenario

LO = np.array([0.0, 0.0, 0.0])
HI = np.array([1000.0, 1000.0, 500.0])
BOXES = np.array([[100.0, 200.0, 100.0, 200.0, 0.0, 300.0], [150.0, 400.0, 150.0, 160.0, 0.0, 300.0]])
BOX = np.array([20.0, 20.0, 10.0])


@pytest.mark.parametrize(
    ("p", "margin", "depth"),
    [
        ((500.0, 500.0, 250.0), 0.0, 0.0),     # inside
        ((0.0, 1000.0, 500.0), 0.0, 0.0),      # on the boundary: inside
        ((-3.0, 500.0, 250.0), 0.0, 3.0),      # 3 m west of the area
        ((-3.0, 1004.0, 250.0), 0.0, 7.0),     # outside on two axes: the distances add
        ((1.0, 500.0, 250.0), 2.0, 1.0),       # 1 m inside, margin 2 m: 1 m short of the shrunk area
        ((2.0, 500.0, 250.0), 2.0, 0.0),       # on the shrunk boundary
        ((500.0, 500.0, 499.5), 1.0, 0.5),     # under the ceiling by less than the margin
    ],
)
def test_area_depth(p, margin, depth):
    assert area_depth_xyz(*p, LO, HI, margin) == pytest.approx(depth, abs=1e-12)
    assert area_depth(np.array(p), LO, HI, margin) == pytest.approx(depth, abs=1e-12)
    assert bool(area_violation(np.array([p]), LO, HI, margin)[0]) == (depth > 0)


@pytest.mark.parametrize(
    ("p", "margin", "depth"),
    [
        ((50.0, 50.0, 10.0), 0.0, 0.0),        # outside both boxes
        ((100.0, 150.0, 10.0), 0.0, 0.0),      # on a face: outside
        ((110.0, 120.0, 10.0), 0.0, 10.0),     # 10 m inside the first box (nearest face x_min)
        ((97.0, 120.0, 10.0), 5.0, 2.0),       # 3 m outside, margin 5 m: 2 m inside the grown box
        ((95.0, 120.0, 10.0), 5.0, 0.0),       # on the grown face
        ((170.0, 155.0, 100.0), 0.0, 30.0 + 5.0),  # inside both: 30 m (first) + 5 m (second)
        ((150.0, 120.0, 305.0), 10.0, 5.0),    # above the top by 5 m, margin 10 m
    ],
)
def test_no_fly_depth(p, margin, depth):
    assert no_fly_depth_xyz(*p, BOXES, margin) == pytest.approx(depth, abs=1e-12)
    assert no_fly_depth(np.array(p), BOXES, margin) == pytest.approx(depth, abs=1e-12)
    assert bool(no_fly_violation(np.array([p]), BOXES, margin)[0]) == (depth > 0)


def test_no_fly_depth_without_boxes_is_zero():
    assert no_fly_depth_xyz(1.0, 2.0, 3.0, np.zeros((0, 6)), 5.0) == 0.0
    assert no_fly_depth(np.ones((4, 2, 3)), np.zeros((0, 6)), 5.0).shape == (4, 2)
    assert not no_fly_violation(np.ones((4, 2, 3)), np.zeros((0, 6))).any()


@pytest.mark.parametrize(
    ("clearance", "d_tin", "margin", "depth"),
    [(100.0, 30.0, 0.0, 0.0), (30.0, 30.0, 0.0, 0.0), (25.0, 30.0, 0.0, 5.0), (35.0, 30.0, 10.0, 5.0),
     (-4.0, 30.0, 0.0, 34.0), (40.0, 30.0, 10.0, 0.0)],
)
def test_ground_depth(clearance, d_tin, margin, depth):
    assert ground_depth_m(clearance, d_tin, margin) == pytest.approx(depth, abs=1e-12)
    assert ground_depth(np.array([clearance]), d_tin, margin)[0] == pytest.approx(depth, abs=1e-12)
    assert bool(ground_violation(np.array([clearance]), d_tin, margin)[0]) == (depth > 0)


@pytest.mark.parametrize(
    ("d", "margin", "depth"),
    [
        ((30.0, 0.0, 0.0), 0.0, 0.0),         # clear in x
        ((20.0, 0.0, 0.0), 0.0, 0.0),         # on the box: clear
        ((15.0, 5.0, 2.0), 0.0, 5.0),         # inside: the nearest way out is x (5 m), z has 8 m
        ((15.0, 5.0, 9.0), 0.0, 1.0),         # ... now z is nearest (1 m)
        ((22.0, 0.0, 0.0), 3.0, 1.0),         # 2 m outside, margin 3 m: 1 m inside the grown box
    ],
)
def test_pair_collision_depth(d, margin, depth):
    p, q = np.array([100.0, 100.0, 100.0]), np.array([100.0, 100.0, 100.0]) + d
    assert pair_collision_depth_xyz(*p, *q, BOX, margin) == pytest.approx(depth, abs=1e-12)
    assert pair_collision_depth(p, q, BOX, margin) == pytest.approx(depth, abs=1e-12)
    assert pair_collision_depth(q, p, BOX, margin) == pytest.approx(depth, abs=1e-12)  # symmetric


def test_collision_depth_sums_over_the_others_and_counts_both_of_a_pair():
    p = np.array([[0.0, 0.0, 0.0], [15.0, 0.0, 0.0], [0.0, 0.0, 8.0], [500.0, 0.0, 0.0]])
    d = collision_depth(p, BOX)
    # UAV 0: 5 m inside UAV 1's box (x) and 2 m inside UAV 2's (z); UAVs 1 and 2: 2 m (z, the
    # nearest way out of x 15 m / z 8 m apart); UAV 3 is clear of all
    np.testing.assert_allclose(d, [5.0 + 2.0, 5.0 + 2.0, 2.0 + 2.0, 0.0], atol=1e-12)
    assert collision_depth_xyz(*p[0], p[1:], BOX, 0.0) == pytest.approx(7.0)
    np.testing.assert_array_equal(collision_violation(p, BOX), [True, True, True, False])
    # UAV 3 is 485 m from UAV 1 in x: a margin reaches it once d_x + margin = 20 m + margin > 485 m
    assert collision_violation(p, BOX, 466.0)[3]
    assert collision_depth(p, BOX, 466.0)[3] == pytest.approx(1.0)
    assert not collision_violation(p, BOX, 464.0)[3]
    assert collision_depth(p[:1], BOX).tolist() == [0.0]  # one UAV alone


def test_static_depth_is_ground_plus_area_plus_no_fly():
    # 10 m west of the area, 5 m inside a box grown by 20 m, 7 m short of d_TIN + 10 m
    x, y, z, ground = -10.0, 150.0, 40.0, 7.0
    boxes = np.array([[5.0, 300.0, 100.0, 200.0, 0.0, 300.0]])
    d = static_depth_xyz(x, y, z, ground, LO, HI, boxes, 30.0, 20.0, 10.0)
    parts = (ground_depth_m(z - ground, 30.0, 10.0), area_depth_xyz(x, y, z, LO, HI, 20.0),
             no_fly_depth_xyz(x, y, z, boxes, 20.0))
    assert parts == pytest.approx((7.0, 30.0, 5.0))
    assert d == pytest.approx(sum(parts), abs=1e-12)
    assert static_depth_xyz(500.0, 500.0, 250.0, 0.0, LO, HI, boxes, 30.0, 20.0, 10.0) == 0.0


def test_compiled_and_numpy_forms_agree_on_random_points():
    rng = np.random.default_rng(3)
    p = rng.uniform(-50.0, 1050.0, size=(200, 3))
    for m in (0.0, 7.5):
        np.testing.assert_allclose(area_depth(p, LO, HI, m), [area_depth_xyz(*q, LO, HI, m) for q in p], atol=1e-9)
        np.testing.assert_allclose(no_fly_depth(p, BOXES, m), [no_fly_depth_xyz(*q, BOXES, m) for q in p], atol=1e-9)
        q = p[:6] * 0.05  # close together: some collide
        np.testing.assert_allclose(collision_depth(q, BOX, m),
                                   [collision_depth_xyz(*q[k], np.delete(q, k, axis=0), BOX, m) for k in range(6)],
                                   atol=1e-9)


def test_depths_without_margin_are_exactly_the_violations_of_chain_rules():
    w = World(default_scenario())
    arr = w.arrays
    rng = np.random.default_rng(0)
    lo, hi = arr.area_lo, arr.area_hi
    p = rng.uniform(lo - 200.0, hi + 200.0, size=(300, arr.n_uavs, 3))
    p[::7, 1] = p[::7, 0] + rng.uniform(-5.0, 5.0, size=(p[::7].shape[0], 3))  # some collisions
    if arr.no_fly.size:
        b = arr.no_fly[0]
        p[::5, 0] = rng.uniform(b[0::2], b[1::2], size=(p[::5].shape[0], 3))  # some inside a box
    ground = w.terrain.height(p[..., 0], p[..., 1])
    r = np.full((p.shape[0], arr.n_hops), arr.r_con_default)
    found = chain_rules(p, ground, arr, r)
    depths = rule_depths(p, found["clearance_m"], arr)
    flags = violation_flags(p, found["clearance_m"], arr)
    for kind in VIOLATIONS:
        np.testing.assert_array_equal(found["violations"][kind], depths[kind] > 0.0, err_msg=kind)
        np.testing.assert_array_equal(flags[kind], found["violations"][kind], err_msg=kind)
        assert np.all(depths[kind] >= 0.0)
    assert all(found["violations"][k].any() for k in ("area", "collision", "ground", "crash"))
    # margins only ever make the depth larger
    wider = rule_depths(p, found["clearance_m"], arr, margin_m=5.0, ground_margin_m=5.0)
    for kind in VIOLATIONS:
        assert np.all(wider[kind] >= depths[kind]), kind
