"""Tests of envs.terrain.tin: greedy Delaunay TIN, exact upper/lower bounds, D_l sets, point location."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from envs.terrain.grid import Terrain, load_default_terrain
from envs.terrain.dem import TerrainError
from envs.terrain.tin import TIN, build_tin, tolerance_grid


@pytest.fixture(scope="module")
def terrain() -> Terrain:
    return load_default_terrain()


def grid_points(t: Terrain, area: tuple[float, float, float, float]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    x0, x1, y0, y1 = area
    ix = np.nonzero((t.x_m >= x0 - 1e-9) & (t.x_m <= x1 + 1e-9))[0]
    iy = np.nonzero((t.y_m >= y0 - 1e-9) & (t.y_m <= y1 + 1e-9))[0]
    yy, xx = np.meshgrid(iy, ix, indexing="ij")
    return t.x_m[xx].ravel(), t.y_m[yy].ravel(), t.elevation_m[yy, xx].ravel()


def check_structure(tin: TIN) -> None:
    """Triangles CCW and covering the area, D_l sets consistent, vertices inside the area."""
    x0, x1, y0, y1 = tin.area_m
    assert tin.triangles.shape == (tin.n_triangles, 3)
    assert tin.vertices_m.shape == (tin.n_vertices, 3)
    areas = tin.triangle_areas_m2()
    assert np.all(areas > 0)
    assert areas.sum() == pytest.approx((x1 - x0) * (y1 - y0), rel=1e-9)
    v = tin.vertices_m
    assert np.all((v[:, 0] >= x0) & (v[:, 0] <= x1) & (v[:, 1] >= y0) & (v[:, 1] <= y1))
    np.testing.assert_array_equal(v[:4, :2], [[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    assert len(np.unique(v[:, :2], axis=0)) == tin.n_vertices
    assert len(tin.vertex_triangles) == tin.n_vertices
    for vertex, d_l in enumerate(tin.vertex_triangles):
        expected = np.nonzero((tin.triangles == vertex).any(axis=1))[0]
        np.testing.assert_array_equal(d_l, expected)
        assert d_l.size >= 1
    assert sum(d.size for d in tin.vertex_triangles) == 3 * tin.n_triangles
    # Euler: T = 2 m - 2 - h for a triangulated convex polygon with h hull vertices.
    on_hull = (v[:, 0] == x0) | (v[:, 0] == x1) | (v[:, 1] == y0) | (v[:, 1] == y1)
    assert tin.n_triangles == 2 * tin.n_vertices - 2 - int(on_hull.sum())


def check_errors(tin: TIN, t: Terrain) -> None:
    x, y, z = grid_points(t, tin.area_m)
    d = tin.height(x, y) - z
    if tin.bound == "none":
        assert np.abs(d).max() == pytest.approx(tin.max_error_m, abs=1e-6)
    elif tin.bound == "upper":
        assert d.min() >= 0.0
        assert d.max() == pytest.approx(tin.max_error_m, abs=1e-6)
    else:
        assert d.max() <= 0.0
        assert (-d).min() >= 0.0 and (-d).max() == pytest.approx(tin.max_error_m, abs=1e-6)
    assert np.abs(d).mean() == pytest.approx(tin.mean_abs_error_m, abs=1e-6)


def test_default_coarse_tin_like_the_paper(terrain: Terrain) -> None:
    tin = build_tin(terrain)  # 16 vertices, like Fig. 3(b)
    assert tin.n_vertices == 16
    assert 22 <= tin.n_triangles <= 26  # the paper's has 24
    # the 7000 m area is snapped outward to the 30 m grid lines (the grid starts at -300 m)
    assert tin.bound == "none" and tin.area_m == (0.0, 7020.0, 0.0, 7020.0)
    check_structure(tin)
    check_errors(tin, terrain)
    # Vertices of an interpolating TIN lie on the terrain.
    np.testing.assert_allclose(tin.vertices_m[:, 2], terrain.height(tin.vertices_m[:, 0], tin.vertices_m[:, 1]), atol=1e-9)
    finer = build_tin(terrain, max_vertices=37)
    assert finer.max_error_m < tin.max_error_m
    check_structure(finer)


@pytest.mark.parametrize("bound", ["upper", "lower"])
def test_bounded_tins(terrain: Terrain, bound: str) -> None:
    tin = build_tin(terrain, max_vertices=16, bound=bound)  # type: ignore[arg-type]
    assert tin.bound == bound
    check_structure(tin)
    check_errors(tin, terrain)
    plain = build_tin(terrain, max_vertices=16)
    np.testing.assert_array_equal(tin.triangles, plain.triangles)  # same geometry, shifted heights
    lift = tin.vertices_m[:, 2] - plain.vertices_m[:, 2]
    assert np.all(lift >= 0) if bound == "upper" else np.all(lift <= 0)
    # Flight over the upper TIN with 100 m clearance fits under the 500 m ceiling.
    if bound == "upper":
        assert tin.vertices_m[:, 2].max() + 100.0 < 500.0


def test_tolerance_stops_early(terrain: Terrain) -> None:
    tin = build_tin(terrain, tolerance_m=40.0, max_vertices=None)
    assert tin.max_error_m <= 40.0
    assert tin.tolerance_m == 40.0
    fewer = build_tin(terrain, tolerance_m=40.0, max_vertices=10)
    assert fewer.n_vertices == 10 and fewer.max_error_m > 40.0
    upper = build_tin(terrain, tolerance_m=100.0, max_vertices=None, bound="upper")
    assert upper.max_error_m <= 100.0
    check_errors(upper, terrain)


def test_point_location_and_clamping(terrain: Terrain) -> None:
    tin = build_tin(terrain)
    rng = np.random.default_rng(5)
    x = rng.uniform(0, 7000, 500)
    y = rng.uniform(0, 7000, 500)
    tri = tin.find_triangle(x, y)
    assert tri.shape == (500,) and tri.min() >= 0
    tri2, lam = tin.barycentric(x, y)
    np.testing.assert_array_equal(tri, tri2)
    assert np.all(lam >= -1e-9) and np.allclose(lam.sum(axis=1), 1.0)
    p = tin.vertices_m[tin.triangles[tri]]
    np.testing.assert_allclose(np.einsum("nk,nkd->nd", lam, p[:, :, :2]), np.column_stack([x, y]), atol=1e-6)
    planes = tin.planes()
    np.testing.assert_allclose(tin.height(x, y), np.sum(planes[tri] * np.column_stack([x, y, np.ones(500)]), axis=1), atol=1e-6)
    # Vertices are reproduced exactly (up to rounding).
    np.testing.assert_allclose(tin.height(tin.vertices_m[:, 0], tin.vertices_m[:, 1]), tin.vertices_m[:, 2], atol=1e-9)
    # Outside the (snapped, 0-7020 m) area: find_triangle says -1, height clamps to the edge.
    np.testing.assert_array_equal(tin.find_triangle([-1.0, 3000.0, 7020.5], [10.0, 7021.0, 10.0]), [-1, -1, -1])
    assert float(tin.height(-500.0, 3000.0)) == pytest.approx(float(tin.height(0.0, 3000.0)))
    assert tin.height(np.zeros((2, 2)), 1.0).shape == (2, 2)


def test_argument_errors(terrain: Terrain) -> None:
    with pytest.raises(ValueError, match="max_vertices"):
        build_tin(terrain, max_vertices=3)
    with pytest.raises(ValueError, match="bound"):
        build_tin(terrain, bound="above")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="tolerance"):
        build_tin(terrain, max_vertices=None)
    with pytest.raises(TerrainError, match="not inside"):
        build_tin(terrain, area_m=(0.0, 9000.0, 0.0, 7000.0))
    sub = build_tin(terrain, area_m=(1000.0, 4000.0, 2000.0, 5000.0), max_vertices=8)
    check_structure(sub)
    check_errors(sub, terrain)


def test_flat_terrain_needs_only_the_corners() -> None:
    t = Terrain.from_array(np.full((10, 12), 42.0), resolution_m=30.0)
    tin = build_tin(t, max_vertices=16)
    assert tin.n_vertices == 4 and tin.n_triangles == 2 and tin.max_error_m <= 1e-9
    up = build_tin(t, max_vertices=16, bound="upper")
    assert up.max_error_m <= 1e-5


@settings(max_examples=40, deadline=None)
@given(
    nx=st.integers(2, 12), ny=st.integers(2, 12), seed=st.integers(0, 2**31 - 1),
    budget=st.integers(4, 30), bound=st.sampled_from(["none", "upper", "lower"]),
    smooth=st.booleans(), res=st.sampled_from([1.0, 30.0, 90.0]),
)
def test_random_small_terrains(nx: int, ny: int, seed: int, budget: int, bound: str, smooth: bool, res: float) -> None:
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 50, size=(ny, nx))
    if smooth:
        z = np.cumsum(np.cumsum(z, axis=0), axis=1) / 10
    if rng.random() < 0.3:
        z = np.round(z / 20) * 20  # plateaus: many equal errors and collinear candidates
    t = Terrain.from_array(z, resolution_m=res, x0_m=float(rng.uniform(-1e4, 1e4)), y0_m=float(rng.uniform(-1e4, 1e4)))
    tin = build_tin(t, max_vertices=budget, bound=bound)  # type: ignore[arg-type]
    assert tin.n_vertices <= min(budget, max(4, nx * ny + 4))
    check_structure(tin)
    check_errors(tin, t)
    if bound == "none" and tin.n_vertices < budget:
        assert tin.max_error_m <= 1e-9  # stopped because the grid is reproduced exactly


# ------------------------------------------------------------------ tolerance per grid point
def test_tolerance_grid_near_points_and_segments(terrain: Terrain) -> None:
    g = tolerance_grid(terrain, 120.0, focus_tolerance_m=30.0, focus_points_m=[[1000.0, 1000.0]],
                       focus_segments_m=[[[2000.0, 6000.0], [6000.0, 6000.0]]], focus_radius_m=300.0)
    assert g.shape == terrain.elevation_m.shape

    def at(x: float, y: float) -> float:
        return float(g[np.argmin(np.abs(terrain.y_m - y)), np.argmin(np.abs(terrain.x_m - x))])

    assert at(1000.0, 1200.0) == 30.0 and at(1000.0, 1400.0) == 120.0  # the disk
    assert at(4000.0, 6240.0) == 30.0 and at(4000.0, 6420.0) == 120.0  # along the segment
    assert at(6240.0, 6000.0) == 30.0 and at(6420.0, 6000.0) == 120.0  # beyond its end: round cap
    assert tolerance_grid(terrain, None) is None
    only_focus = tolerance_grid(terrain, None, focus_tolerance_m=30.0, focus_points_m=[[0.0, 0.0]], focus_radius_m=100.0)
    assert np.isinf(only_focus).any() and (only_focus == 30.0).any()


def test_tolerance_grid_drives_the_refinement(terrain: Terrain) -> None:
    # an upper TIN that meets 30 m near a point and 150 m elsewhere, with vertices crowding there
    centre = np.array([[5000.0, 2000.0]])
    g = tolerance_grid(terrain, 150.0, focus_tolerance_m=30.0, focus_points_m=centre, focus_radius_m=800.0)
    tin = build_tin(terrain, max_vertices=None, bound="upper", tolerance_grid_m=g)
    check_structure(tin)
    check_errors(tin, terrain)
    assert tin.within_tolerance is True
    x, y, z = grid_points(terrain, tin.area_m)
    ix = np.searchsorted(terrain.x_m, x)
    iy = np.searchsorted(terrain.y_m, y)
    assert np.all(tin.height(x, y) - z <= g[iy, ix] + 1e-6)
    near = np.hypot(tin.vertices_m[:, 0] - 5000.0, tin.vertices_m[:, 1] - 2000.0) <= 800.0
    # the focus disk is 4 % of the area and holds far more than 4 % of the vertices
    assert near.mean() > 0.15
    # a budget too small to meet it says so
    small = build_tin(terrain, max_vertices=12, bound="upper", tolerance_grid_m=g)
    assert small.n_vertices == 12 and small.within_tolerance is False
    check_errors(small, terrain)


def test_tolerance_grid_arguments(terrain: Terrain) -> None:
    with pytest.raises(ValueError, match="tolerance_grid_m"):
        build_tin(terrain, tolerance_grid_m=np.ones((3, 3)))
    with pytest.raises(ValueError, match="infinite"):
        build_tin(terrain, max_vertices=None, tolerance_grid_m=np.full(terrain.elevation_m.shape, np.inf))


# ------------------------------------------------------------------ bound between grid points
def _dense_gap(tin: TIN, t: Terrain, n: int = 301) -> float:
    """min (upper) of TIN - bilinear terrain on a dense lattice over the area, edges included, metres."""
    x0, x1, y0, y1 = tin.area_m
    xx, yy = np.meshgrid(np.linspace(x0, x1, n), np.linspace(y0, y1, n))
    return float((tin.height(xx.ravel(), yy.ravel()) - t.height(xx.ravel(), yy.ravel())).min())


def _twist_bound(t: Terrain) -> float:
    """A quarter of the largest cell twist |z00 - z10 - z01 + z11|: the bilinear terrain's largest
    rise above a chord of a cell (the residual the module docstring states), metres."""
    z = t.elevation_m
    return float(np.abs(z[:-1, :-1] - z[1:, :-1] - z[:-1, 1:] + z[1:, 1:]).max()) / 4.0


def test_upper_bound_holds_on_an_area_off_the_grid_lines(terrain: Terrain) -> None:
    """A sampled area's side (6370.2 m here) is not a multiple of the 30 m grid: the strip past
    the last grid line and the folds of thin edge triangles must stay above the terrain. (Before
    the edge points and the TIN-edge crossings were bounded this TIN fell hundreds of metres
    under the terrain there.)"""
    x0, _, y0, _ = terrain.area_m
    area = (x0 + 3.7, x0 + 3.7 + 6370.2 * 0.8, y0 + 11.1, y0 + 11.1 + 6370.2 * 0.8)
    tin = build_tin(terrain, max_vertices=64, bound="upper", area_m=area, tolerance_m=150.0)
    a = tin.area_m  # snapped outward to the grid lines: it holds the area, by less than a cell
    assert a[0] <= area[0] < a[0] + 30 and a[1] - 30 < area[1] <= a[1] and a[2] <= area[2] < a[2] + 30
    assert _dense_gap(tin, terrain) >= -_twist_bound(terrain) - 1e-6
    x, y, z = grid_points(terrain, area)
    assert (tin.height(x, y) - z).min() >= 0.0


@settings(max_examples=40, deadline=None)
@given(
    nx=st.integers(3, 14), ny=st.integers(3, 14), seed=st.integers(0, 2**31 - 1), budget=st.integers(4, 24),
    bound=st.sampled_from(["upper", "lower"]), f=st.tuples(*[st.floats(0.0, 0.45)] * 4),
)
def test_bound_holds_between_grid_points(nx: int, ny: int, seed: int, budget: int, bound: str, f: tuple) -> None:
    rng = np.random.default_rng(seed)
    t = Terrain.from_array(rng.normal(0, 80, size=(ny, nx)), resolution_m=30.0)
    gx0, gx1, gy0, gy1 = t.bounds_m
    area = (gx0 + f[0] * (gx1 - gx0), gx1 - f[1] * (gx1 - gx0), gy0 + f[2] * (gy1 - gy0), gy1 - f[3] * (gy1 - gy0))
    tin = build_tin(t, max_vertices=budget, bound=bound, area_m=area)  # type: ignore[arg-type]
    x0, x1, y0, y1 = area
    xx, yy = np.meshgrid(np.linspace(x0, x1, 121), np.linspace(y0, y1, 121))
    gap = tin.height(xx.ravel(), yy.ravel()) - t.height(xx.ravel(), yy.ravel())
    assert (gap if bound == "upper" else -gap).min() >= -_twist_bound(t) - 1e-6


@pytest.mark.parametrize("n_uavs,seed", [(4, 10), (2, 1), (2, 4), (2, 7), (2, 9)])
def test_sampled_scenarios_tin_is_above_the_terrain(n_uavs: int, seed: int) -> None:
    """The planner suite's cases whose TIN fell 230-780 m under the terrain along the area's edges
    (k4_s10, k2_s1, k2_s4, k2_s7, k2_s9; bench/results/tin_bound.md): the planner's TIN now stays above the bilinear terrain
    everywhere but for the cell-twist residual."""
    from envs.mission.world import World
    from envs.scenario.sampler import SamplerConfig, ScenarioSampler

    world = World(ScenarioSampler(SamplerConfig(n_uavs=n_uavs)).sample(seed))
    assert _dense_gap(world.tin, world.terrain, 401) >= -_twist_bound(world.terrain) - 1e-6
