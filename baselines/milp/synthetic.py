"""A synthetic stand-in for the paper's scenario (section V), for tests and benchmarks.

The real scenario (SRTM terrain, a TIN from :mod:`envs.terrain.tin`) is assembled by the planner; this
module needs neither: a smooth hilly surface over a 7 km x 7 km area, a 16-vertex Delaunay TIN of
it, and the paper's stations, no-fly zone, initial positions and Table I parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import Delaunay

from .instance import MILPInstance

__all__ = ["HillySurface", "SimpleTIN", "synthetic_tin", "synthetic_instance", "TABLE_I"]

TABLE_I = dict(
    t_p=0.1,
    gamma_chain=60.0,
    d_tin_m=100.0,
    d_vel=8,
    d_con=8,
    v_cruise_mps=(25.0, 21.0),
    v_max_mps=(33.0, 25.0),
    v_min_mps=(6.0, 6.0),
    r_acc=(0.01, 0.01, 0.01),
    g_p=0.01,
    d_col_m=(150.0, 150.0, 150.0),
    r_con_step_m=50.0,
    area_min_m=(0.0, 0.0, 0.0),
    area_max_m=(7000.0, 7000.0, 500.0),
)


@dataclass(frozen=True)
class HillySurface:
    """A smooth "real terrain" ``height(x, y)`` (metres): a few Gaussian hills on a tilted plane."""

    base_m: float = 40.0
    hills: tuple[tuple[float, float, float, float], ...] = (
        # (x, y, height, radius)
        (1500.0, 2500.0, 150.0, 900.0),
        (4500.0, 1800.0, 110.0, 700.0),
        (3000.0, 5200.0, 160.0, 1000.0),
        (5800.0, 4200.0, 90.0, 600.0),
    )

    def height(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        h = self.base_m + 0.004 * x + np.zeros_like(y)
        for hx, hy, hh, hr in self.hills:
            h = h + hh * np.exp(-((x - hx) ** 2 + (y - hy) ** 2) / (2.0 * hr * hr))
        return h


class SimpleTIN:
    """A Delaunay TIN with the attributes the MILP reads (duck type of ``envs.terrain.tin.TIN``)."""

    def __init__(self, vertices_m: np.ndarray):
        v = np.asarray(vertices_m, dtype=float)
        self.vertices_m = v
        tri = Delaunay(v[:, :2])
        self._delaunay = tri
        self.triangles = np.asarray(tri.simplices, dtype=np.int64)
        dl: list[list[int]] = [[] for _ in range(v.shape[0])]
        for t, tr in enumerate(self.triangles):
            for l in tr:
                dl[int(l)].append(t)
        self.vertex_triangles = tuple(np.asarray(d, dtype=np.int64) for d in dl)

    def find_triangle(self, x, y):
        return self._delaunay.find_simplex(np.stack([np.asarray(x, float), np.asarray(y, float)], axis=-1))

    def height(self, x, y):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y, dtype=float)
        pts = np.stack([x, y], axis=-1).reshape(-1, 2)
        s = self._delaunay.find_simplex(pts)
        out = np.full(pts.shape[0], np.nan)
        ok = s >= 0
        T = self._delaunay.transform[s[ok]]
        b2 = np.einsum("nij,nj->ni", T[:, :2], pts[ok] - T[:, 2])
        bary = np.hstack([b2, 1.0 - b2.sum(axis=1, keepdims=True)])
        out[ok] = np.einsum("ni,ni->n", bary, self.vertices_m[self.triangles[s[ok]], 2])
        return out.reshape(x.shape)


def synthetic_tin(surface: HillySurface | None = None, extent_m: float = 7000.0) -> SimpleTIN:
    """16 vertices (corners, edge points, interior points near the hills) sampled from ``surface``."""
    s = surface or HillySurface()
    e = extent_m
    xy = np.array(
        [
            [0, 0], [e, 0], [0, e], [e, e],
            [0.5 * e, 0], [0, 0.5 * e], [e, 0.5 * e], [0.5 * e, e],
            [1500, 2500], [4500, 1800], [3000, 5200], [5800, 4200],
            [2600, 3600], [4300, 3400], [1200, 5600], [5600, 6100],
        ],
        dtype=float,
    )
    xy[:, :2] *= e / 7000.0 if e != 7000.0 else 1.0
    h = s.height(xy[:, 0], xy[:, 1])
    return SimpleTIN(np.column_stack([xy, h]))


def synthetic_instance(
    n_steps: int = 50,
    r_con_m: float = 4500.0,
    *,
    dt_s: float = 3.0,
    gravity_sign: str = "climb",
    tin: object | None = None,
    **overrides,
) -> MILPInstance:
    """The paper's section V-C setup (Table I) over the synthetic TIN.

    Base (6000, 1000, 150), target (2000, 6000, 10), no-fly (3500, 5000, 3500, 5000, 0, 500), UAVs
    at (6000, 5500, 250) and (6000, 5000, 250), R = ``r_con_m`` on every hop and step.
    """
    t = TABLE_I
    kw = dict(
        dt_s=dt_s,
        n_steps=n_steps,
        p0_m=np.array([[6000.0, 5500.0, 250.0], [6000.0, 5000.0, 250.0]]),
        v_min_mps=t["v_min_mps"],
        v_max_mps=t["v_max_mps"],
        v_cruise_mps=t["v_cruise_mps"],
        t_p=t["t_p"],
        g_p=t["g_p"],
        r_acc=t["r_acc"],
        area_min_m=t["area_min_m"],
        area_max_m=t["area_max_m"],
        no_fly_m=np.array([[3500.0, 5000.0, 3500.0, 5000.0, 0.0, 500.0]]),
        d_col_m=t["d_col_m"],
        d_tin_m=t["d_tin_m"],
        base_m=np.array([6000.0, 1000.0, 150.0]),
        target_m=np.array([2000.0, 6000.0, 10.0]),
        tin=tin if tin is not None else synthetic_tin(),
        r_con_m=r_con_m,
        gamma_chain=t["gamma_chain"],
        d_vel=t["d_vel"],
        d_con=t["d_con"],
        gravity_sign=gravity_sign,
    )
    kw.update(overrides)
    return MILPInstance(**kw)


def small_tin() -> SimpleTIN:
    """A 10-vertex TIN over 3 km x 3 km (3 x 3 grid plus one interior point), for fast tests."""
    s = HillySurface(
        base_m=30.0,
        hills=((900.0, 1100.0, 110.0, 500.0), (2100.0, 2400.0, 80.0, 400.0)),
    )
    xy = np.array(
        [[0, 0], [1500, 0], [3000, 0], [0, 1500], [1500, 1500], [3000, 1500], [0, 3000], [1500, 3000], [3000, 3000], [900, 1100]],
        dtype=float,
    )
    return SimpleTIN(np.column_stack([xy, s.height(xy[:, 0], xy[:, 1])]))


def small_instance(n_steps: int = 6, r_con_m: float = 1900.0, **overrides) -> MILPInstance:
    """A scaled-down version of the section V layout (3 km x 3 km, a 10-vertex TIN) that the three
    solvers close in seconds at N = 6-8; Table I vehicle parameters."""
    kw = dict(
        p0_m=np.array([[2600.0, 2300.0, 250.0], [2600.0, 2000.0, 250.0]]),
        area_max_m=(3000.0, 3000.0, 500.0),
        no_fly_m=np.array([[1200.0, 1900.0, 1200.0, 1900.0, 0.0, 500.0]]),
        base_m=np.array([2500.0, 300.0, 100.0]),
        target_m=np.array([500.0, 2700.0, 10.0]),
        tin=small_tin(),
    )
    kw.update(overrides)
    return synthetic_instance(n_steps, r_con_m, **kw)
