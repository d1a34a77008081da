"""The data of one MILP solve: plain numbers and arrays, validated on construction.

Index conventions (the paper's, see :mod:`envs.mission.cost`): positions ``p_i`` for ``i = 0..N`` (``p_0``
given), velocities ``v_i`` for ``i = 0..N-1``; bounds, safety, terrain and the chain apply at
``i = 1..N``. Node numbering and the order of directed hops follow :mod:`envs.core.chain`: ``r_con_m``
has one row per directed hop of :func:`envs.core.chain.directed_hops` and one column per step
``i = 1..N`` (column ``i - 1``).

The instance holds no scenario object; the only non-array field is ``tin``, any object with
``vertices_m (m, 3)`` (x, y, h), ``triangles (T, 3)`` integer vertex indices and ``vertex_triangles``
(the sets ``D_l`` of eq. (39): for each vertex the triangles that have it as a corner). It is
duck-typed so that :mod:`envs.terrain.tin` is not imported here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from envs.core.chain import n_directed_hops

__all__ = ["MILPInstance", "InstanceError", "TINArrays", "tin_arrays", "TOLERANCE_MARGIN_M"]

#: Metres by which the MILP's own constraints are moved inside the sets the evaluator checks
#: exactly (``envs.mission.evaluate.score``: the area box, the no-fly and collision boxes, the
#: clearance d_TIN), see :meth:`MILPInstance.tightened`. Why 1 cm: a solver accepts a row violated
#: by its feasibility tolerance, 1e-6 relative to the row's size for SCIP (1e-7 absolute for HiGHS
#: and CBC), and these bounds are coordinates up to about 1e4 m (areas up to 9 km a side,
#: altitudes to a few km), so a returned plan may lie up to 1 cm outside a set it was asked to
#: keep. The planner gives the radii the same 1 cm (``radius_margin_m``). The speed set (20) is
#: not tightened: the planner projects the solver's velocities onto the environment's speed set
#: before it integrates and scores them (so the returned plan meets it exactly, and the position
#: change is far inside the 1 cm), while a lower V_max would cost reach wherever a plan flies at
#: full speed to connect the chain (even at 2e-6 relative it delays the chain by a step on
#: :func:`baselines.milp.synthetic.small_instance`).
TOLERANCE_MARGIN_M = 0.01

_GRAVITY_SIGNS = ("climb", "paper")


class InstanceError(ValueError):
    """An invalid field of :class:`MILPInstance`; the message names the field."""


@dataclass(frozen=True)
class TINArrays:
    """The arrays of a TIN, checked: ``vertices_m (m, 3)``, ``triangles (T, 3)``, ``vertex_triangles``.

    ``memo`` holds what other modules derive from these arrays (e.g. the constructive plan's
    per-cell height maxima), so that it lives and dies with this object; it takes no part in
    equality. The arrays are read-only.
    """

    vertices_m: np.ndarray
    triangles: np.ndarray
    vertex_triangles: tuple[np.ndarray, ...]
    memo: dict = field(default_factory=dict, repr=False, compare=False)


def tin_arrays(tin: Any) -> TINArrays:
    """Read and check the TIN attributes the MILP needs from any object (duck typing).

    ``vertex_triangles`` is derived from ``triangles`` when the object lacks it, and checked
    against it when present (a wrong ``D_l`` would silently corrupt eq. (39)).
    """
    if tin is None:
        raise InstanceError("tin: a TIN is required (object with vertices_m, triangles, vertex_triangles)")
    try:
        verts = np.asarray(tin.vertices_m, dtype=np.float64)
        tris = np.asarray(tin.triangles)
    except AttributeError as exc:
        raise InstanceError(f"tin: object lacks a required attribute ({exc})") from None
    if verts.ndim != 2 or verts.shape[1] != 3 or verts.shape[0] < 3:
        raise InstanceError(f"tin.vertices_m: expected shape (m >= 3, 3), got {verts.shape}")
    if not np.all(np.isfinite(verts)):
        raise InstanceError("tin.vertices_m: contains non-finite values")
    if tris.ndim != 2 or tris.shape[1] != 3 or tris.shape[0] < 1:
        raise InstanceError(f"tin.triangles: expected shape (T >= 1, 3), got {tris.shape}")
    if not np.issubdtype(tris.dtype, np.integer):
        raise InstanceError("tin.triangles: expected integer vertex indices")
    if tris.min() < 0 or tris.max() >= verts.shape[0]:
        raise InstanceError("tin.triangles: vertex index out of range")
    derived: list[list[int]] = [[] for _ in range(verts.shape[0])]
    for t, tri in enumerate(tris):
        for l in tri:
            derived[int(l)].append(t)
    dl = tuple(np.asarray(sorted(d), dtype=np.int64) for d in derived)
    given = getattr(tin, "vertex_triangles", None)
    if given is not None:
        if len(given) != verts.shape[0]:
            raise InstanceError(
                f"tin.vertex_triangles: expected {verts.shape[0]} sets D_l, got {len(given)}"
            )
        for l, (g, d) in enumerate(zip(given, dl)):
            if not np.array_equal(np.sort(np.asarray(g, dtype=np.int64)), d):
                raise InstanceError(
                    f"tin.vertex_triangles[{l}]: does not match the triangles having vertex {l}"
                )
    verts = np.array(verts, dtype=np.float64)  # own, read-only copies: derived data is memoised on them
    tris = np.array(tris, dtype=np.int64)
    verts.setflags(write=False)
    tris.setflags(write=False)
    return TINArrays(vertices_m=verts, triangles=tris, vertex_triangles=dl)


def _arr(name: str, value: Any, shape: tuple[int, ...] | None, *, finite: bool = True) -> np.ndarray:
    try:
        a = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InstanceError(f"{name}: not a numeric array ({value!r})") from None
    if shape is not None and a.shape != shape:
        raise InstanceError(f"{name}: expected shape {shape}, got {a.shape}")
    if finite and not np.all(np.isfinite(a)):
        raise InstanceError(f"{name}: contains non-finite values")
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class MILPInstance:
    """One MILP (eqs. 2-46) as plain data.

    Attributes (units in the names):
        dt_s: sample time of (2).
        n_steps: horizon length N.
        p0_m: ``(n_p, 3)`` initial UAV positions ``p_p0`` (not subject to (13)-(15)).
        v_min_mps, v_max_mps, v_cruise_mps: ``(n_p,)`` speed bounds (20) and cruise speed of (3).
        t_p, g_p: ``(n_p,)`` drag (3) and gravity (12) weights.
        r_acc: ``(n_p, 3)`` acceleration weights of (9).
        area_min_m, area_max_m: ``(3,)`` the box of (13)-(15).
        no_fly_m: ``(n_o, 6)`` boxes (x_min, x_max, y_min, y_max, z_min, z_max) of (16)-(19).
        d_col_m: ``(3,)`` collision box half-sizes d_x, d_y, d_z of (31)-(33).
        d_tin_m: ground clearance of (41).
        base_m, target_m: ``(3,)`` antenna positions of node 0 and node n_p + 1.
        tin: TIN object (see module docstring).
        r_con_m: ``(n_hops, N)`` radius R_pqi per directed hop (order of envs.core.chain.directed_hops)
            and step i = 1..N.
        gamma_chain: weight of (30).
        d_vel, d_con: discretisation levels of (6) for the speed and the communication ball.
        alpha_vel: alpha of (5) (> 1; the paper gives no value).
        eps_con: epsilon of (23), metres; used only by the ``paper`` formulation.
        gravity_sign: ``"climb"`` (default; g_p (z_N - z_0), what the text means) or ``"paper"``
            (the printed g_p (z_0 - z_{N-1})).
        gravity_last_move_free: under ``"paper"``, whether the last move (into step N) is free, as
            printed; False charges it too: a receding-horizon window that ends before the
            mission's end, whose free move lies in a later window.
        j_chain_max: optional bound (46) on J_chain (None: no bound).
        link_floor_m: optional ``(n_p, N)`` link floors (not in the paper; metres above the datum,
            column ``i - 1`` for step i): the chain may be claimed at step i only with every UAV
            q at ``z_qi >= F_qi`` (:mod:`baselines.link_floors`). None: no floors.
        anchor_box_m: optional ``(n_p, 2, 3)`` anchor boxes (not in the paper; ``[q, 0]`` the low
            and ``[q, 1]`` the high corner of UAV q's box, metres): the chain may also be claimed at
            step i with every UAV inside its box (``b_anchor_i = 1``), whatever the hop lengths: the
            boxes enclose positions where ITM found the chain up (:mod:`baselines.anchors`). None: none.
        anchor_steps: optional ``(N,)`` bool, the steps at which an anchored claim is allowed
            (None: every step, when there are boxes).
        v_prev_mps: optional ``(n_p, 3)`` velocity before step 0 (receding horizon): adds
            ``r_p . |v_0 - v_prev|`` to J_acc. None: the paper's (9).
        step_offset: index of this instance's step 0 in a longer mission (plots only).
    """

    dt_s: float
    n_steps: int
    p0_m: np.ndarray
    v_min_mps: np.ndarray
    v_max_mps: np.ndarray
    v_cruise_mps: np.ndarray
    t_p: np.ndarray
    g_p: np.ndarray
    r_acc: np.ndarray
    area_min_m: np.ndarray
    area_max_m: np.ndarray
    no_fly_m: np.ndarray
    d_col_m: np.ndarray
    d_tin_m: float
    base_m: np.ndarray
    target_m: np.ndarray
    tin: Any
    r_con_m: np.ndarray
    gamma_chain: float = 60.0
    d_vel: int = 8
    d_con: int = 8
    alpha_vel: float = 1.05
    eps_con: float = 1.0
    gravity_sign: str = "climb"
    gravity_last_move_free: bool = True
    j_chain_max: float | None = None
    link_floor_m: np.ndarray | None = None
    anchor_box_m: np.ndarray | None = None
    anchor_steps: np.ndarray | None = None
    v_prev_mps: np.ndarray | None = None
    step_offset: int = 0
    _tin_arrays: TINArrays | None = field(default=None, init=False, repr=False, compare=False)

    # ------------------------------------------------------------------ validation
    def __post_init__(self) -> None:
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        try:
            dt = float(self.dt_s)
        except (TypeError, ValueError):
            raise InstanceError(f"dt_s: not a number ({self.dt_s!r})") from None
        if not np.isfinite(dt) or dt <= 0:
            raise InstanceError(f"dt_s: must be > 0, got {self.dt_s!r}")
        set_("dt_s", dt)
        if isinstance(self.n_steps, bool) or not isinstance(self.n_steps, (int, np.integer)) or self.n_steps < 1:
            raise InstanceError(f"n_steps: must be an integer >= 1, got {self.n_steps!r}")
        set_("n_steps", int(self.n_steps))
        n = int(self.n_steps)

        p0 = _arr("p0_m", self.p0_m, None)
        if p0.ndim != 2 or p0.shape[1] != 3 or p0.shape[0] < 1:
            raise InstanceError(f"p0_m: expected shape (n_p >= 1, 3), got {p0.shape}")
        set_("p0_m", p0)
        n_p = p0.shape[0]
        for name in ("v_min_mps", "v_max_mps", "v_cruise_mps", "t_p", "g_p"):
            value = getattr(self, name)
            if np.ndim(value) == 0:  # a scalar applies to every UAV
                value = [value] * n_p
            set_(name, _arr(name, value, (n_p,)))
        if np.any(self.v_min_mps < 0):
            raise InstanceError("v_min_mps: must be >= 0")
        if np.any(self.v_max_mps <= 0):
            raise InstanceError("v_max_mps: must be > 0")
        if np.any(self.v_min_mps > self.v_max_mps):
            raise InstanceError("v_min_mps: must not exceed v_max_mps")
        if np.any(self.v_cruise_mps < 0):
            raise InstanceError("v_cruise_mps: must be >= 0")
        if np.any(self.t_p < 0):
            raise InstanceError("t_p: weights must be >= 0 (the drag term (3) assumes it)")
        if np.any(self.g_p < 0):
            raise InstanceError("g_p: weights must be >= 0")
        r_acc = self.r_acc
        if np.ndim(r_acc) == 1 and np.shape(r_acc) == (3,):
            r_acc = np.broadcast_to(np.asarray(r_acc, dtype=float), (n_p, 3))
        set_("r_acc", _arr("r_acc", r_acc, (n_p, 3)))
        if np.any(self.r_acc < 0):
            raise InstanceError("r_acc: weights must be >= 0 (eqs. (10)-(11) model |dv|)")

        for name in ("area_min_m", "area_max_m", "d_col_m", "base_m", "target_m"):
            set_(name, _arr(name, getattr(self, name), (3,)))
        if np.any(self.area_min_m >= self.area_max_m):
            raise InstanceError(
                f"area_min_m: must be below area_max_m in every axis, got {self.area_min_m} / {self.area_max_m}"
            )
        if np.any(self.d_col_m < 0):
            raise InstanceError("d_col_m: must be >= 0")
        nf = np.asarray(self.no_fly_m, dtype=float)
        if nf.size == 0:
            nf = np.zeros((0, 6))
        nf = _arr("no_fly_m", nf, None)
        if nf.ndim != 2 or nf.shape[1] != 6:
            raise InstanceError(f"no_fly_m: expected shape (n_o, 6), got {nf.shape}")
        if np.any(nf[:, 0::2] > nf[:, 1::2]):
            raise InstanceError("no_fly_m: each box needs x_min <= x_max, y_min <= y_max, z_min <= z_max")
        set_("no_fly_m", nf)
        try:
            d_tin = float(self.d_tin_m)
        except (TypeError, ValueError):
            raise InstanceError(f"d_tin_m: not a number ({self.d_tin_m!r})") from None
        if not np.isfinite(d_tin) or d_tin < 0:
            raise InstanceError(f"d_tin_m: must be finite and >= 0, got {self.d_tin_m!r}")
        set_("d_tin_m", d_tin)
        set_("_tin_arrays", tin_arrays(self.tin))

        n_h = n_directed_hops(n_p)
        r = np.asarray(self.r_con_m, dtype=float)
        if r.ndim == 0:
            r = np.full((n_h, n), float(r))
        set_("r_con_m", _arr("r_con_m", r, (n_h, n)))
        if np.any(self.r_con_m < 0):
            raise InstanceError("r_con_m: radii must be >= 0")

        for name in ("gamma_chain", "alpha_vel", "eps_con"):
            try:
                val = float(getattr(self, name))
            except (TypeError, ValueError):
                raise InstanceError(f"{name}: not a number ({getattr(self, name)!r})") from None
            if not np.isfinite(val):
                raise InstanceError(f"{name}: must be finite")
            set_(name, val)
        if self.gamma_chain < 0:
            raise InstanceError("gamma_chain: must be >= 0")
        if self.alpha_vel < 1.0:
            raise InstanceError(f"alpha_vel: must be >= 1 (eq. (5)), got {self.alpha_vel}")
        if self.eps_con <= 0:
            raise InstanceError(f"eps_con: must be > 0 (eq. (23)), got {self.eps_con}")
        for name in ("d_vel", "d_con"):
            d = getattr(self, name)
            if isinstance(d, bool) or not isinstance(d, (int, np.integer)) or d < 4 or d % 2:
                raise InstanceError(f"{name}: must be an even integer >= 4, got {d!r}")
            set_(name, int(d))
        if self.gravity_sign not in _GRAVITY_SIGNS:
            raise InstanceError(f"gravity_sign: must be one of {_GRAVITY_SIGNS}, got {self.gravity_sign!r}")
        if self.j_chain_max is not None:
            jm = float(self.j_chain_max)
            if not np.isfinite(jm) or jm < 0:
                raise InstanceError(f"j_chain_max: must be finite and >= 0, got {self.j_chain_max!r}")
            set_("j_chain_max", jm)
        if self.link_floor_m is not None:
            fl = _arr("link_floor_m", self.link_floor_m, (n_p, n))
            set_("link_floor_m", fl if np.any(fl > 0) else None)
        if self.anchor_box_m is not None:
            box = _arr("anchor_box_m", self.anchor_box_m, (n_p, 2, 3))
            if np.any(box[:, 0] > box[:, 1]):
                raise InstanceError("anchor_box_m: a box's low corner lies above its high corner")
            set_("anchor_box_m", box)
        if self.anchor_steps is not None:
            steps = np.asarray(self.anchor_steps)
            if steps.shape != (n,) or steps.dtype != bool:
                raise InstanceError(f"anchor_steps: expected a bool array of shape {(n,)}, got {steps.dtype} {steps.shape}")
            set_("anchor_steps", steps.copy())
        if self.v_prev_mps is not None:
            set_("v_prev_mps", _arr("v_prev_mps", self.v_prev_mps, (n_p, 3)))
        if isinstance(self.step_offset, bool) or not isinstance(self.step_offset, (int, np.integer)) or self.step_offset < 0:
            raise InstanceError(f"step_offset: must be an integer >= 0, got {self.step_offset!r}")
        set_("step_offset", int(self.step_offset))

    # ------------------------------------------------------------------ derived sizes
    @property
    def n_uav(self) -> int:
        """n_p."""
        return int(self.p0_m.shape[0])

    @property
    def n_hops(self) -> int:
        """2 (n_p + 1) directed hops."""
        return n_directed_hops(self.n_uav)

    @property
    def n_obstacles(self) -> int:
        return int(self.no_fly_m.shape[0])

    @property
    def tin_data(self) -> TINArrays:
        """The checked TIN arrays (vertices, triangles, D_l)."""
        assert self._tin_arrays is not None
        return self._tin_arrays

    def node_position(self, node: int) -> np.ndarray | None:
        """Position of a static node (0: base, n_p + 1: target); None for a UAV node."""
        if node == 0:
            return self.base_m
        if node == self.n_uav + 1:
            return self.target_m
        return None

    # ------------------------------------------------------------------ copies
    def replace(self, **changes: Any) -> "MILPInstance":
        """A validated copy with some fields changed (``dataclasses.replace``)."""
        return dataclasses.replace(self, **changes)

    def tightened(self, margin_m: float = TOLERANCE_MARGIN_M) -> "MILPInstance":
        """The instance whose feasible set lies ``margin_m`` metres inside this one's (see
        :data:`TOLERANCE_MARGIN_M`): area box shrunk by ``margin_m`` on every side, no-fly boxes
        grown by it, collision half-sizes and d_TIN increased by it. Starts, speeds, radii and
        weights are unchanged, so J is the same function. ``margin_m = 0`` returns ``self``.
        """
        m = float(margin_m)
        if not (np.isfinite(m) and m >= 0):
            raise InstanceError(f"margin_m: must be finite and >= 0, got {margin_m!r}")
        if m == 0.0:
            return self
        grow = np.array([-m, m, -m, m, -m, m])
        return self.replace(
            area_min_m=self.area_min_m + m,
            area_max_m=self.area_max_m - m,
            no_fly_m=self.no_fly_m + grow[None, :] if self.n_obstacles else self.no_fly_m,
            d_col_m=self.d_col_m + m,
            d_tin_m=self.d_tin_m + m,
        )

    def with_radius(self, r_con_m: Any) -> "MILPInstance":
        """A copy with new radii: a scalar, ``(n_hops,)`` per hop, or ``(n_hops, N)``."""
        r = np.asarray(r_con_m, dtype=float)
        if r.ndim == 1 and r.shape == (self.n_hops,):
            r = np.repeat(r[:, None], self.n_steps, axis=1)
        elif r.ndim == 0:
            r = np.full((self.n_hops, self.n_steps), float(r))
        return self.replace(r_con_m=r)
