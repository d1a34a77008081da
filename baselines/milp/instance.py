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


def _real(name: str, value: Any, low: float | None = None, *, strict: bool = False, note: str = "") -> float:
    """``value`` as a finite float, ``>= low`` (``> low`` if ``strict``); ``note`` says why."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise InstanceError(f"{name}: not a number ({value!r})") from None
    if not np.isfinite(x):
        raise InstanceError(f"{name}: must be finite, got {value!r}")
    if low is not None and (x <= low if strict else x < low):
        raise InstanceError(f"{name}: must be {'>' if strict else '>='} {low:g}{note}, got {value!r}")
    return x


def _integer(name: str, value: Any, low: int, *, even: bool = False) -> int:
    """``value`` as an int ``>= low`` (and even if ``even``); bools are not integers here."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low or (even and value % 2):
        raise InstanceError(f"{name}: must be an {'even ' if even else ''}integer >= {low}, got {value!r}")
    return int(value)


def _at_least(name: str, a: np.ndarray, low: float, *, strict: bool = False, note: str = "") -> np.ndarray:
    """``a`` unchanged when every entry is ``>= low`` (``> low`` if ``strict``)."""
    if np.any(a <= low if strict else a < low):
        raise InstanceError(f"{name}: every value must be {'>' if strict else '>='} {low:g}{note}")
    return a


_SCALARS: tuple[tuple[str, float | None, bool, str], ...] = (
    ("dt_s", 0.0, True, ""),
    ("d_tin_m", 0.0, False, ""),
    ("gamma_chain", 0.0, False, ""),
    ("alpha_vel", 1.0, False, " (eq. (5))"),
    ("eps_con", 0.0, True, " (eq. (23))"),
)
"""The real-valued scalar fields: (name, lower bound, bound strict, why)."""

_INTEGERS: tuple[tuple[str, int, bool], ...] = (("n_steps", 1, False), ("d_vel", 4, True), ("d_con", 4, True),
                                                ("step_offset", 0, False))
"""The integer fields: (name, lower bound, must be even)."""

_PER_UAV: tuple[tuple[str, bool, str], ...] = (
    ("v_min_mps", False, ""),
    ("v_max_mps", True, ""),
    ("v_cruise_mps", False, ""),
    ("t_p", False, " (the drag term (3) assumes it)"),
    ("g_p", False, ""),
)
"""The ``(n_p,)`` fields, a scalar applying to every UAV, each ``>= 0``: (name, ``> 0`` instead, why)."""


def _checked_scalars(inst: "MILPInstance") -> dict[str, Any]:
    """The scalar fields of ``inst`` (:data:`_SCALARS`, :data:`_INTEGERS`, ``gravity_sign``,
    ``j_chain_max``), checked."""
    out: dict[str, Any] = {}
    for name, low, strict, note in _SCALARS:
        out[name] = _real(name, getattr(inst, name), low, strict=strict, note=note)
    for name, low_int, even in _INTEGERS:
        out[name] = _integer(name, getattr(inst, name), low_int, even=even)
    if inst.gravity_sign not in _GRAVITY_SIGNS:
        raise InstanceError(f"gravity_sign: must be one of {_GRAVITY_SIGNS}, got {inst.gravity_sign!r}")
    if inst.j_chain_max is not None:
        out["j_chain_max"] = _real("j_chain_max", inst.j_chain_max, 0.0)
    return out


def _checked_uav_arrays(inst: "MILPInstance", n_p: int) -> dict[str, np.ndarray]:
    """The per-UAV fields of ``inst`` (:data:`_PER_UAV` and ``r_acc`` ``(n_p, 3)``, a ``(3,)``
    applying to every UAV), checked; ``v_min <= v_max``."""
    out: dict[str, np.ndarray] = {}
    for name, strict, note in _PER_UAV:
        value = getattr(inst, name)
        a = _arr(name, [value] * n_p if np.ndim(value) == 0 else value, (n_p,))
        out[name] = _at_least(name, a, 0.0, strict=strict, note=note)
    if np.any(out["v_min_mps"] > out["v_max_mps"]):
        raise InstanceError("v_min_mps: must not exceed v_max_mps")
    r_acc = inst.r_acc
    if np.shape(r_acc) == (3,):
        r_acc = np.broadcast_to(np.asarray(r_acc, dtype=float), (n_p, 3))
    out["r_acc"] = _at_least("r_acc", _arr("r_acc", r_acc, (n_p, 3)), 0.0, note=" (eqs. (10)-(11) model |dv|)")
    return out


def _checked_geometry(inst: "MILPInstance") -> dict[str, np.ndarray]:
    """The ``(3,)`` vectors (area box, collision half-sizes, antennas) and the no-fly boxes
    ``(n_o, 6)`` of ``inst``, checked: a non-empty area, half-sizes ``>= 0``, ordered box sides."""
    out = {name: _arr(name, getattr(inst, name), (3,)) for name in ("area_min_m", "area_max_m", "d_col_m", "base_m", "target_m")}
    if np.any(out["area_min_m"] >= out["area_max_m"]):
        raise InstanceError(
            f"area_min_m: must be below area_max_m in every axis, got {out['area_min_m']} / {out['area_max_m']}"
        )
    _at_least("d_col_m", out["d_col_m"], 0.0)
    nf = np.asarray(inst.no_fly_m, dtype=float)
    nf = _arr("no_fly_m", np.zeros((0, 6)) if nf.size == 0 else nf, None)
    if nf.ndim != 2 or nf.shape[1] != 6:
        raise InstanceError(f"no_fly_m: expected shape (n_o, 6), got {nf.shape}")
    if np.any(nf[:, 0::2] > nf[:, 1::2]):
        raise InstanceError("no_fly_m: each box needs x_min <= x_max, y_min <= y_max, z_min <= z_max")
    out["no_fly_m"] = nf
    return out


def _checked_options(inst: "MILPInstance", n_p: int, n: int) -> dict[str, Any]:
    """The optional arrays of ``inst`` that are set (link floors, anchor boxes and steps, the
    previous velocity), checked; link floors that are all 0 become None (no floors)."""
    out: dict[str, Any] = {}
    if inst.link_floor_m is not None:
        fl = _arr("link_floor_m", inst.link_floor_m, (n_p, n))
        out["link_floor_m"] = fl if np.any(fl > 0) else None
    if inst.anchor_box_m is not None:
        box = _arr("anchor_box_m", inst.anchor_box_m, (n_p, 2, 3))
        if np.any(box[:, 0] > box[:, 1]):
            raise InstanceError("anchor_box_m: a box's low corner lies above its high corner")
        out["anchor_box_m"] = box
    if inst.anchor_steps is not None:
        steps = np.asarray(inst.anchor_steps)
        if steps.shape != (n,) or steps.dtype != bool:
            raise InstanceError(f"anchor_steps: expected a bool array of shape {(n,)}, got {steps.dtype} {steps.shape}")
        out["anchor_steps"] = steps.copy()
    if inst.v_prev_mps is not None:
        out["v_prev_mps"] = _arr("v_prev_mps", inst.v_prev_mps, (n_p, 3))
    return out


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
        """Check every field and store it in its canonical form (floats, ints, read-only float
        arrays of the documented shapes); the first bad field raises :class:`InstanceError`."""
        checked = _checked_scalars(self)
        n = checked["n_steps"]
        p0 = _arr("p0_m", self.p0_m, None)
        if p0.ndim != 2 or p0.shape[1] != 3 or p0.shape[0] < 1:
            raise InstanceError(f"p0_m: expected shape (n_p >= 1, 3), got {p0.shape}")
        n_p = p0.shape[0]
        checked["p0_m"] = p0
        checked.update(_checked_uav_arrays(self, n_p))
        checked.update(_checked_geometry(self))
        checked["_tin_arrays"] = tin_arrays(self.tin)
        r = np.asarray(self.r_con_m, dtype=float)
        r = np.full((n_directed_hops(n_p), n), float(r)) if r.ndim == 0 else r
        checked["r_con_m"] = _at_least("r_con_m", _arr("r_con_m", r, (n_directed_hops(n_p), n)), 0.0)
        checked.update(_checked_options(self, n_p, n))
        for name, value in checked.items():
            object.__setattr__(self, name, value)  # frozen dataclass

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
        """A validated copy with some fields changed (``dataclasses.replace``). A copy with the same
        TIN (the same object, with the same vertices and triangles) shares this instance's
        :class:`TINArrays`, so what was derived from them and memoised (``TINArrays.memo``) is kept
        across copies, such as the planner's one instance per solve."""
        new = dataclasses.replace(self, **changes)
        old, fresh = self._tin_arrays, new._tin_arrays
        if (old is not None and fresh is not None and new.tin is self.tin
                and np.array_equal(old.vertices_m, fresh.vertices_m) and np.array_equal(old.triangles, fresh.triangles)):
            object.__setattr__(new, "_tin_arrays", old)  # frozen dataclass
        return new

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
