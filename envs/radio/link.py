"""The data-link budget of eq. (47) and the ITM path loss of every directed hop of the chain.

Budget (paper section IV-C, eq. (47), Table V)::

    L_max_pq = T_p + G_p^T - N_q^J + G_q^R - N_q^F - SNR(C)

``T_p`` transmit power (dBm), ``G_p^T`` / ``G_q^R`` antenna gains (dBi), ``N_q^J`` the receiver's
Johnson noise ``k T B`` (dBm, :func:`johnson_noise_dbm`), ``N_q^F`` its noise figure (dB), and
``SNR(C)`` the signal-to-noise ratio needed for capacity ``C``, fade margin included
(:func:`required_snr_db`). A directed hop ``p -> q`` is *up* when Longley-Rice ITM's basic
transmission loss ``L_pq <= L_max_pq``; the chain is up when every directed hop of
:func:`envs.core.chain.directed_hops` is up (both directions of every hop).

:class:`LinkModel` evaluates all directed hops of the chain at once, for one configuration or a
batch of ``T`` time steps: it extracts one terrain profile per (undirected) hop with a single
batched :meth:`envs.terrain.grid.Terrain.profiles` call, runs ITM in both directions (the reverse on
the reversed profile with the antenna heights swapped: ITM is not exactly reciprocal, and the
budgets differ per direction anyway) in a single :func:`envs.radio.itm.itm_p2p_batch` call, and
returns a :class:`LinkReport`.

Geometry and units. Node positions are local ENU metres ``(x, y, z)`` with ``z`` the *antenna*
altitude above the DEM's datum (:mod:`envs.terrain.grid`). ITM wants structural heights above the
ground, so the link model uses ``h = z - ground`` where ``ground`` is the terrain height under that
end of the profile (the profile's first / last sample, which is exactly
``Terrain.height`` there). ``distance_m`` in a report is the straight-line (3-D) distance between
the two antennas, the MILP's ``||p_p - p_q||``; ITM itself works with the distance along the ground
(the horizontal distance, ``(n_points - 1) * step``).

Edge cases (the environment's hot path never raises for a physically odd but finite state):

* **Antenna below ITM's 0.5 m** above the ground (a UAV skimming the ground, or below it: a
  crashed UAV): its height is clipped to 0.5 m for ITM, ``height_clipped`` is set for the hop (both
  directions) and the flag bit :data:`FLAG_TX_HEIGHT_CLIPPED` / :data:`FLAG_RX_HEIGHT_CLIPPED` is
  set in ``warnings``. Likewise heights above ITM's 3000 m are clipped to 3000 m (flagged the same).
* **Coincident or vertically stacked nodes**: when the horizontal distance is below
  :data:`MIN_GROUND_DISTANCE_M` (1 m), ITM cannot be used (it needs a path along the ground). The
  loss is then free-space loss over the 3-D distance, floored at 1 m:
  ``32.45 + 20 log10(f_MHz) + 20 log10(max(d, 1 m) / 1 km)`` (31.7 dB at 915 MHz for coincident
  nodes), ``mode`` is :data:`MODE_FREE_SPACE` (0) and :data:`FLAG_FREE_SPACE` is set. Never NaN.
* **ITM warnings** (NTIA's bits 0x0001..0x4000, e.g. 0x0040 for paths shorter than 1 km, the
  usual UAV-UAV hop, and 0x0020 for steep paths; plus :mod:`envs.radio.itm`'s own 0x8000) are
  passed through unchanged in ``warnings``; the link model's own flags use bits 16 and up
  (``FLAG_*``), so ``warnings & ITM_WARNING_MASK`` (0xFFFF) is exactly ITM's word.
* ``mode`` is ITM's propagation mode, decided by the distance against the *smooth-earth* horizon
  distances of the effective heights, not by the terrain: a path that grazes or even crosses a
  ridge can be mode 1 ("line of sight") with many dB of terrain loss in ``loss_db``. Use
  :meth:`envs.terrain.grid.Terrain.los_obstruction_m` for geometric line of sight.
* **Non-finite positions** raise :class:`ValueError`; an ITM error that can still occur after the
  height clipping (ITM's derived-quantity errors, e.g. an effective-earth or surface-refractivity
  error for an absurd profile) raises :class:`LinkError` naming the time step and the hop.
* Near-vertical paths: ITM measures free space along the ground, so it underestimates the loss
  when the height difference is comparable to the horizontal distance (a UAV almost above a
  station). ``free_space_floor=True`` makes the loss at least the free-space loss over the 3-D
  distance (flag :data:`FLAG_FREE_SPACE_FLOOR` when it binds). Off by default: the benchmark's
  definition is ITM's loss, as in the paper (SPLAT!).

Shapes. :meth:`LinkModel.evaluate` takes ``(n_nodes, 3)`` (one configuration: the report has
``T = 1``) or ``(T, n_nodes, 3)``; per-hop arrays are ``(T, n_hops)`` in the order of
:func:`envs.core.chain.directed_hops`: ``(0,1), (1,0), (1,2), (2,1), ...``.

Speed. Nothing is recomputed per call that does not change: the budgets, the ITM parameters and
the base-target link (both ends static; :meth:`LinkModel.station_link`) are computed once. The
ground height under a station comes with each profile (its first / last sample), so no separate
height look-up is made. The per-call work is four compiled calls (hop endpoints, profiles, the
two-direction ITM batch, the budget check) with no Python loop over hops or steps. A :class:`LinkModel` keeps no per-call state (only the lazily computed,
immutable :meth:`~LinkModel.station_link`), so one model can serve many environments.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

import numba
import numpy as np

from envs.core.chain import directed_hops, n_directed_hops
from envs.radio.itm import ITMInputError, ITMParams, PreparedITM, itm_p2p_batch

if TYPE_CHECKING:  # pragma: no cover
    from envs.radio.spec import ITMSettings, NodeRadio, RadioSpec
    from envs.terrain.grid import Terrain

__all__ = [
    "BOLTZMANN_J_PER_K",
    "ITM_MIN_HEIGHT_M",
    "ITM_MAX_HEIGHT_M",
    "MIN_GROUND_DISTANCE_M",
    "MIN_DISTANCE_M",
    "MODE_FREE_SPACE",
    "FLAG_FREE_SPACE",
    "FLAG_TX_HEIGHT_CLIPPED",
    "FLAG_RX_HEIGHT_CLIPPED",
    "FLAG_FREE_SPACE_FLOOR",
    "ITM_WARNING_MASK",
    "LinkError",
    "johnson_noise_dbm",
    "required_snr_db",
    "max_path_loss_db",
    "hop_budgets_from_radios",
    "free_space_loss_db",
    "itm_params_from_settings",
    "LinkReport",
    "StationLink",
    "LinkModel",
]

BOLTZMANN_J_PER_K = 1.380649e-23
"""Boltzmann's constant (exact in the 2019 SI)."""

ITM_MIN_HEIGHT_M = 0.5
"""ITM's smallest structural antenna height; lower antennas are clipped to it (and flagged)."""

ITM_MAX_HEIGHT_M = 3000.0
"""ITM's largest structural antenna height; higher antennas are clipped to it (and flagged)."""

MIN_GROUND_DISTANCE_M = 1.0
"""Below this horizontal distance a hop's loss is free space over the 3-D distance (no ITM)."""

MIN_DISTANCE_M = 1.0
"""Free-space loss is evaluated at no less than this distance (coincident nodes)."""

MODE_FREE_SPACE = 0
"""``mode`` of a hop whose loss is the free-space substitute (ITM's modes are 1 LOS, 2 diffraction, 3 troposcatter)."""

FLAG_FREE_SPACE = 1 << 16
"""``warnings`` bit: horizontal distance < :data:`MIN_GROUND_DISTANCE_M`; the loss is free space, not ITM."""

FLAG_TX_HEIGHT_CLIPPED = 1 << 17
"""``warnings`` bit: the transmitter's height above ground was clipped into ITM's [0.5, 3000] m."""

FLAG_RX_HEIGHT_CLIPPED = 1 << 18
"""``warnings`` bit: the receiver's height above ground was clipped into ITM's [0.5, 3000] m."""

FLAG_FREE_SPACE_FLOOR = 1 << 19
"""``warnings`` bit: ``free_space_floor`` raised ITM's loss to free space over the 3-D distance."""

ITM_WARNING_MASK = 0xFFFF
"""``warnings & ITM_WARNING_MASK`` is ITM's own warning word."""

# Horizontal length of the placeholder profile given to ITM for a hop whose loss is the free-space
# substitute (its ITM result is discarded; it only keeps the batch valid).
_PLACEHOLDER_M = 1000.0


class LinkError(ValueError):
    """A hop that ITM cannot evaluate; the message names the time step, the hop and ITM's reason."""


# --------------------------------------------------------------------------------------------
# Budget, eq. (47)
# --------------------------------------------------------------------------------------------


def johnson_noise_dbm(bandwidth_hz: float, temperature_k: float = 290.0) -> float:
    """Johnson (thermal) noise power ``k T B`` in dBm: ``10 log10(k T B / 1 mW)``.

    -173.98 dBm/Hz at 290 K; -100.97 dBm for B = 20 MHz (Table V's -101 dBm).

    Raises:
        ValueError: bandwidth or temperature not positive and finite.
    """
    b = float(bandwidth_hz)
    t = float(temperature_k)
    if not (b > 0.0 and math.isfinite(b)):
        raise ValueError(f"bandwidth_hz must be positive and finite, got {bandwidth_hz}")
    if not (t > 0.0 and math.isfinite(t)):
        raise ValueError(f"temperature_k must be positive and finite, got {temperature_k}")
    return 10.0 * math.log10(BOLTZMANN_J_PER_K * t * b / 1e-3)


def required_snr_db(radio_spec: "RadioSpec") -> float:
    """``SNR(C)`` of eq. (47), fade margin included, dB.

    ``snr_model = "table"``: ``snr_db + fade_margin_db`` (the paper's 25 dB for 8 Mbit/s in 20 MHz,
    from empirical modem tables). ``"shannon"``: the Shannon-Hartley minimum
    ``10 log10(2^(C/B) - 1) + fade_margin_db`` (-4.96 dB + margin for 8 Mbit/s in 20 MHz: a
    theoretical bound, far below what real modems need, so give it a fade / implementation margin).
    """
    margin = float(radio_spec.fade_margin_db)
    if radio_spec.snr_model == "table":
        return float(radio_spec.snr_db) + margin
    if radio_spec.snr_model == "shannon":
        ratio = float(radio_spec.capacity_mbps) / float(radio_spec.bandwidth_mhz)
        return 10.0 * math.log10(math.expm1(ratio * math.log(2.0))) + margin
    raise ValueError(f"unknown snr_model {radio_spec.snr_model!r} (expected 'table' or 'shannon')")


def max_path_loss_db(tx: "NodeRadio", rx: "NodeRadio", noise_dbm: float, snr_db: float) -> float:
    """Eq. (47): ``L_max = T_p + G_p^T - N_q^J + G_q^R - N_q^F - SNR`` (dB) for ``tx -> rx``."""
    return (
        float(tx.tx_power_dbm)
        + float(tx.gain_tx_dbi)
        - float(noise_dbm)
        + float(rx.gain_rx_dbi)
        - float(rx.noise_figure_db)
        - float(snr_db)
    )


def hop_budgets_from_radios(radio_spec: "RadioSpec", radios: Sequence["NodeRadio"]) -> np.ndarray:
    """``L_max`` (dB) of every directed hop, ``(n_hops,)`` in :func:`envs.core.chain.directed_hops` order.

    ``radios`` are the radios of nodes ``0..n_p+1`` (base, UAVs in chain order, target); every
    receiver has the Johnson noise of ``radio_spec``'s bandwidth and temperature.
    """
    if len(radios) < 2:
        raise ValueError(f"a chain needs at least 2 node radios, got {len(radios)}")
    noise = johnson_noise_dbm(radio_spec.bandwidth_mhz * 1e6, radio_spec.temperature_k)
    snr = required_snr_db(radio_spec)
    hops = directed_hops(len(radios) - 2)
    return np.array([max_path_loss_db(radios[p], radios[q], noise, snr) for p, q in hops])


def free_space_loss_db(distance_m: np.ndarray | float, f_mhz: float) -> np.ndarray:
    """Free-space basic transmission loss with ITM's constant:
    ``32.45 + 20 log10(f_MHz) + 20 log10(max(d, MIN_DISTANCE_M) / 1 km)``."""
    d = np.maximum(np.asarray(distance_m, dtype=np.float64), MIN_DISTANCE_M)
    return 32.45 + 20.0 * math.log10(f_mhz) + 20.0 * np.log10(d / 1000.0)


def itm_params_from_settings(settings: "ITMSettings") -> ITMParams:
    """The :class:`envs.radio.itm.ITMParams` of a scenario's ``radio.itm`` block."""
    return ITMParams(
        climate=int(settings.climate),
        n_0=float(settings.n_0),
        f_mhz=float(settings.f_mhz),
        pol=int(settings.pol),
        epsilon=float(settings.epsilon),
        sigma=float(settings.sigma),
        mdvar=int(settings.mdvar),
        time_pct=float(settings.time_pct),
        location_pct=float(settings.location_pct),
        situation_pct=float(settings.situation_pct),
    )


# --------------------------------------------------------------------------------------------
# Compiled kernels of the hot path
# --------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def _chain_endpoints(nodes, min_ground_m, placeholder_m):
    """Per undirected hop ``(t, h)`` (nodes h -> h+1), flattened ``k = t * n_u + h``: profile end
    points, antenna altitudes, 3-D distance and whether the free-space substitute applies.
    Returns ``n_bad`` = number of non-finite coordinates (then the outputs are garbage)."""
    n_t, n_nodes, _ = nodes.shape
    n_u = n_nodes - 1
    n = n_t * n_u
    a_xy = np.empty((n, 2))
    b_xy = np.empty((n, 2))
    z_a = np.empty(n)
    z_b = np.empty(n)
    d3 = np.empty(n)
    subst = np.zeros(n, dtype=np.bool_)
    n_bad = 0
    for t in range(n_t):
        for h in range(n_u):
            k = t * n_u + h
            ax = nodes[t, h, 0]
            ay = nodes[t, h, 1]
            az = nodes[t, h, 2]
            bx = nodes[t, h + 1, 0]
            by = nodes[t, h + 1, 1]
            bz = nodes[t, h + 1, 2]
            if not (
                math.isfinite(ax) and math.isfinite(ay) and math.isfinite(az)
                and math.isfinite(bx) and math.isfinite(by) and math.isfinite(bz)
            ):
                n_bad += 1
                ax = ay = az = bx = by = bz = 0.0
            dx = bx - ax
            dy = by - ay
            dz = bz - az
            dh = math.sqrt(dx * dx + dy * dy)
            d3[k] = math.sqrt(dh * dh + dz * dz)
            z_a[k] = az
            z_b[k] = bz
            a_xy[k, 0] = ax
            a_xy[k, 1] = ay
            if dh < min_ground_m:
                subst[k] = True
                bx = ax + placeholder_m
                by = ay
            b_xy[k, 0] = bx
            b_xy[k, 1] = by
    return a_xy, b_xy, z_a, z_b, d3, subst, n_bad


@numba.njit(cache=True)
def _clip_height(h, lo, hi):
    if h < lo:
        return lo, True
    if h > hi:
        return hi, True
    return h, False


@numba.njit(cache=True)
def _two_way_batch(elev, n_pts, step, z_a, z_b, subst, h_lo, h_hi):
    """ITM inputs for both directions of every profile: rows ``2k`` (a -> b, the profile as is)
    and ``2k + 1`` (b -> a: the profile reversed, heights swapped). Heights above the profile's
    end samples, clipped into ITM's range; returns the link-model flag bits per directed link."""
    n, width = elev.shape
    out = np.empty((2 * n, width))
    out_n = np.empty(2 * n, dtype=np.int64)
    out_step = np.empty(2 * n)
    h_tx = np.empty(2 * n)
    h_rx = np.empty(2 * n)
    flags = np.zeros(2 * n, dtype=np.int64)
    for k in range(n):
        m = n_pts[k]
        g_a = elev[k, 0]
        # A free-space hop's profile is a placeholder: its far end is not under b.
        g_b = g_a if subst[k] else elev[k, m - 1]
        ha, ca = _clip_height(z_a[k] - g_a, h_lo, h_hi)
        hb, cb = _clip_height(z_b[k] - g_b, h_lo, h_hi)
        f, r = 2 * k, 2 * k + 1
        for j in range(m):
            v = elev[k, j]
            out[f, j] = v
            out[r, m - 1 - j] = v
        for j in range(m, width):
            out[f, j] = np.nan
            out[r, j] = np.nan
        out_n[f] = m
        out_n[r] = m
        out_step[f] = step[k]
        out_step[r] = step[k]
        h_tx[f] = ha
        h_rx[f] = hb
        h_tx[r] = hb
        h_rx[r] = ha
        ff = 0
        fr = 0
        if ca:
            ff |= 1 << 17  # FLAG_TX_HEIGHT_CLIPPED for a -> b
            fr |= 1 << 18  # FLAG_RX_HEIGHT_CLIPPED for b -> a
        if cb:
            ff |= 1 << 18
            fr |= 1 << 17
        if subst[k]:
            ff |= 1 << 16
            fr |= 1 << 16
        flags[f] = ff
        flags[r] = fr
    return out, out_n, out_step, h_tx, h_rx, flags


@numba.njit(cache=True)
def _finish(itm_loss, itm_warn, itm_mode, flags, subst, d3, fs_const, floor, l_max, n_t, n_hops):
    """Loss (free-space substitutes and the optional floor applied), warnings, modes, margins,
    hop and chain status, distances, clipping; per directed link ``i = t * n_hops + j``.
    Returns the index of the first non-finite ITM loss among ITM-evaluated links, or -1."""
    loss = np.empty((n_t, n_hops))
    warn = np.empty((n_t, n_hops), dtype=np.int64)
    mode = np.empty((n_t, n_hops), dtype=np.int64)
    margin = np.empty((n_t, n_hops))
    up = np.empty((n_t, n_hops), dtype=np.bool_)
    chain = np.empty(n_t, dtype=np.bool_)
    dist = np.empty((n_t, n_hops))
    clipped = np.empty((n_t, n_hops), dtype=np.bool_)
    bad = -1
    for t in range(n_t):
        all_up = True
        for j in range(n_hops):
            i = t * n_hops + j
            k = i // 2
            d = d3[k]
            fs = fs_const + 20.0 * math.log10(max(d, 1.0) / 1000.0)
            w = flags[i]
            if subst[k]:
                x = fs
                md = 0
            else:
                x = itm_loss[i]
                md = itm_mode[i]
                w |= itm_warn[i]
                if not math.isfinite(x):
                    if bad < 0:
                        bad = i
                    x = math.inf
                if floor and fs > x:
                    if fs > x + 1e-9:
                        w |= 1 << 19
                    x = fs
            loss[t, j] = x
            warn[t, j] = w
            mode[t, j] = md
            mg = l_max[j] - x
            margin[t, j] = mg
            u = x <= l_max[j]
            up[t, j] = u
            all_up = all_up and u
            dist[t, j] = d
            clipped[t, j] = (w & ((1 << 17) | (1 << 18))) != 0
        chain[t] = all_up
    return loss, warn, mode, margin, up, chain, dist, clipped, bad


@numba.njit(cache=True)
def _pair_batch(tx, rx, min_ground_m, placeholder_m):
    """Profile end points and antenna altitudes of arbitrary ``tx -> rx`` pairs (one direction)."""
    n = tx.shape[0]
    a_xy = np.empty((n, 2))
    b_xy = np.empty((n, 2))
    d3 = np.empty(n)
    subst = np.zeros(n, dtype=np.bool_)
    n_bad = 0
    for k in range(n):
        ok = True
        for c in range(3):
            if not (math.isfinite(tx[k, c]) and math.isfinite(rx[k, c])):
                ok = False
        if not ok:
            n_bad += 1
        dx = rx[k, 0] - tx[k, 0]
        dy = rx[k, 1] - tx[k, 1]
        dz = rx[k, 2] - tx[k, 2]
        dh = math.sqrt(dx * dx + dy * dy)
        d3[k] = math.sqrt(dh * dh + dz * dz)
        a_xy[k, 0] = tx[k, 0]
        a_xy[k, 1] = tx[k, 1]
        if dh < min_ground_m or not ok:
            subst[k] = True
            b_xy[k, 0] = tx[k, 0] + placeholder_m
            b_xy[k, 1] = tx[k, 1]
        else:
            b_xy[k, 0] = rx[k, 0]
            b_xy[k, 1] = rx[k, 1]
    return a_xy, b_xy, d3, subst, n_bad


@numba.njit(cache=True)
def _one_way_batch(elev, n_pts, z_a, z_b, subst, h_lo, h_hi):
    n = elev.shape[0]
    h_tx = np.empty(n)
    h_rx = np.empty(n)
    flags = np.zeros(n, dtype=np.int64)
    for k in range(n):
        g_a = elev[k, 0]
        g_b = g_a if subst[k] else elev[k, n_pts[k] - 1]
        ha, ca = _clip_height(z_a[k] - g_a, h_lo, h_hi)
        hb, cb = _clip_height(z_b[k] - g_b, h_lo, h_hi)
        h_tx[k] = ha
        h_rx[k] = hb
        f = 0
        if ca:
            f |= 1 << 17
        if cb:
            f |= 1 << 18
        if subst[k]:
            f |= 1 << 16
        flags[k] = f
    return h_tx, h_rx, flags


# --------------------------------------------------------------------------------------------
# Reports
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class LinkReport:
    """Every directed hop of the chain at ``T`` time steps (``T = 1`` for a single configuration).

    Per-hop arrays are ``(T, n_hops)`` in :func:`envs.core.chain.directed_hops` order.

    Attributes:
        loss_db: basic transmission loss L_pq (dB): ITM's, or free space for hops shorter than
            :data:`MIN_GROUND_DISTANCE_M` along the ground (``mode == 0``).
        l_max_db: ``(n_hops,)`` budgets L_max_pq of eq. (47), dB.
        margin_db: ``l_max_db - loss_db`` (dB); >= 0 where the hop is up.
        hop_up: ``loss_db <= l_max_db``.
        chain_up: ``(T,)`` every directed hop up.
        warnings: int64 ITM warning word (bits 0-15, passed through) OR'ed with the ``FLAG_*`` bits.
        mode: int64 ITM propagation mode: 1 line of sight, 2 diffraction, 3 troposcatter;
            0 (:data:`MODE_FREE_SPACE`) for the free-space substitute.
        distance_m: straight-line (3-D) distance between the two antennas, metres.
        height_clipped: an antenna of the hop was clipped into ITM's [0.5, 3000] m above ground.
    """

    loss_db: np.ndarray
    l_max_db: np.ndarray
    margin_db: np.ndarray
    hop_up: np.ndarray
    chain_up: np.ndarray
    warnings: np.ndarray
    mode: np.ndarray
    distance_m: np.ndarray
    height_clipped: np.ndarray

    @property
    def n_steps(self) -> int:
        return int(self.loss_db.shape[0])

    @property
    def worst_margin_db(self) -> np.ndarray:
        """``(T,)`` the smallest margin over the directed hops (>= 0 exactly when the chain is up)."""
        return self.margin_db.min(axis=1)


@dataclass(frozen=True, eq=False)
class StationLink:
    """The direct base-target link, both directions: index 0 base -> target, 1 target -> base."""

    loss_db: np.ndarray
    l_max_db: np.ndarray
    margin_db: np.ndarray
    up: np.ndarray
    warnings: np.ndarray
    mode: np.ndarray
    distance_m: float
    height_clipped: bool


# --------------------------------------------------------------------------------------------
# The link model
# --------------------------------------------------------------------------------------------


class LinkModel:
    """Budgets and ITM losses of the chain's directed hops over one terrain.

    Args:
        terrain: the scenario's :class:`envs.terrain.grid.Terrain`.
        radio_spec: the scenario's ``radio`` block (bandwidth, SNR model, ITM settings).
        radios: radios of nodes ``0..n_p+1`` (base, UAVs in chain order, target).
        profile_step_m: terrain profile spacing; default ``radio_spec.profile_step_m``, and if
            that is None the terrain's resolution.
        stations_m: optional ``(2, 3)`` antenna positions of the base (node 0) and the target
            (node ``n_p + 1``) for :meth:`station_link`.
        free_space_floor: never report less than free-space loss over the 3-D distance (see the
            module docstring); off by default.
    """

    def __init__(
        self,
        terrain: "Terrain",
        radio_spec: "RadioSpec",
        radios: Sequence["NodeRadio"],
        *,
        profile_step_m: float | None = None,
        stations_m: np.ndarray | None = None,
        free_space_floor: bool = False,
    ) -> None:
        self.terrain = terrain
        self.radio_spec = radio_spec
        self.radios = tuple(radios)
        if len(self.radios) < 3:
            raise ValueError(f"a relay chain needs base, >= 1 UAV and target radios, got {len(self.radios)}")
        self.n_nodes = len(self.radios)
        self.n_uavs = self.n_nodes - 2
        self.hops = tuple(directed_hops(self.n_uavs))
        self.n_hops = n_directed_hops(self.n_uavs)
        step = profile_step_m if profile_step_m is not None else radio_spec.profile_step_m
        if step is None:
            step = float(terrain.resolution_m)
        step = float(step)
        if not (step > 0.0 and math.isfinite(step)):
            raise ValueError(f"profile_step_m must be positive, got {step}")
        self.profile_step_m = step
        self.noise_dbm = johnson_noise_dbm(radio_spec.bandwidth_mhz * 1e6, radio_spec.temperature_k)
        self.snr_db = required_snr_db(radio_spec)
        self.l_max_db = hop_budgets_from_radios(radio_spec, self.radios)
        self.l_max_db.flags.writeable = False
        self.f_mhz = float(radio_spec.itm.f_mhz)
        self.itm_params = itm_params_from_settings(radio_spec.itm)
        # Validated once: the chain's link arrays are valid by construction (profiles from the
        # terrain, heights clipped into ITM's range), so evaluate() skips the per-call checks.
        self._itm_prepared = PreparedITM(self.itm_params)
        self.free_space_floor = bool(free_space_floor)
        self._fs_const = 32.45 + 20.0 * math.log10(self.f_mhz)
        if stations_m is not None:
            s = np.array(stations_m, dtype=np.float64)
            if s.shape != (2, 3) or not np.all(np.isfinite(s)):
                raise ValueError(f"stations_m must be a finite (2, 3) array, got shape {s.shape}")
            s.flags.writeable = False
            self.stations_m: np.ndarray | None = s
        else:
            self.stations_m = None
        self._station_link: StationLink | None = None

    def __repr__(self) -> str:
        return (
            f"LinkModel(n_uavs={self.n_uavs}, f_mhz={self.f_mhz}, step={self.profile_step_m} m, "
            f"l_max_db={np.round(self.l_max_db, 2).tolist()})"
        )

    # ---- the chain --------------------------------------------------------------------------
    def evaluate(self, nodes_m: np.ndarray) -> LinkReport:
        """ITM loss, budget check and chain status of every directed hop.

        Args:
            nodes_m: ``(n_nodes, 3)`` or ``(T, n_nodes, 3)`` antenna positions (x, y, altitude
                above the datum), node 0 the base antenna, ``1..n_p`` the UAVs in chain order,
                ``n_p + 1`` the target antenna. A single configuration gives a report with T = 1.

        Raises:
            ValueError: wrong shape or non-finite coordinates.
            LinkError: ITM cannot evaluate a hop (named in the message).
        """
        nodes = np.asarray(nodes_m, dtype=np.float64)
        if nodes.ndim == 2:
            nodes = nodes.reshape(1, *nodes.shape)
        if nodes.ndim != 3 or nodes.shape[1] != self.n_nodes or nodes.shape[2] != 3:
            raise ValueError(
                f"nodes_m must have shape ({self.n_nodes}, 3) or (T, {self.n_nodes}, 3), got {np.shape(nodes_m)}"
            )
        if not nodes.flags.c_contiguous:
            nodes = np.ascontiguousarray(nodes)
        n_t = nodes.shape[0]
        a_xy, b_xy, z_a, z_b, d3, subst, n_bad = _chain_endpoints(nodes, MIN_GROUND_DISTANCE_M, _PLACEHOLDER_M)
        if n_bad:
            bad = np.argwhere(~np.isfinite(nodes))[0]
            raise ValueError(f"nodes_m has non-finite coordinates (first at step {bad[0]}, node {bad[1]})")
        elev, n_pts, step = self.terrain.profiles(a_xy, b_xy, self.profile_step_m)
        e2, n2, s2, h_tx, h_rx, flags = _two_way_batch(
            elev, n_pts, step, z_a, z_b, subst, ITM_MIN_HEIGHT_M, ITM_MAX_HEIGHT_M
        )
        res = self._itm(e2, n2, s2, h_tx, h_rx, n_t)
        loss, warn, mode, margin, up, chain, dist, clipped, bad = _finish(
            res.loss_db, res.warnings, res.mode, flags, subst, d3,
            self._fs_const, self.free_space_floor, self.l_max_db, n_t, self.n_hops,
        )
        if bad >= 0:
            t, j = divmod(int(bad), self.n_hops)
            raise LinkError(self._hop_name(t, j, n_t) + f": ITM returned a non-finite loss ({res.loss_db[bad]})")
        return LinkReport(
            loss_db=loss,
            l_max_db=self.l_max_db,
            margin_db=margin,
            hop_up=up,
            chain_up=chain,
            warnings=warn,
            mode=mode,
            distance_m=dist,
            height_clipped=clipped,
        )

    def _hop_name(self, t: int, j: int, n_t: int) -> str:
        p, q = self.hops[j]
        where = f"step {t}, " if n_t > 1 else ""
        return f"{where}hop {j} (node {p} -> node {q})"

    def _itm(self, elev, n_pts, step, h_tx, h_rx, n_t):
        try:
            return self._itm_prepared.run(elev, n_pts, step, h_tx, h_rx)
        except ITMInputError as exc:
            # ITM names the first link it rejects as "elevations_m[i]" (or "h_tx_m[i]", ...).
            m = re.search(r"\[(\d+)\]", str(getattr(exc, "parameter", "")))
            if m is None:
                raise LinkError(f"ITM cannot evaluate the chain: {exc}") from exc
            t, j = divmod(int(m.group(1)), self.n_hops)
            raise LinkError(f"ITM cannot evaluate {self._hop_name(t, j, n_t)}: {exc}") from exc

    # ---- arbitrary pairs --------------------------------------------------------------------
    def evaluate_pairs(self, tx_m: np.ndarray, rx_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Loss of arbitrary one-way links ``tx_m[k] -> rx_m[k]`` (e.g. the direct base-target link).

        Same conventions and edge cases as :meth:`evaluate` (heights clipped and flagged in
        ``warnings``, free space below 1 m of horizontal distance).

        Args:
            tx_m, rx_m: ``(n, 3)`` (or ``(3,)``) antenna positions.

        Returns:
            ``(loss_db (n,), warnings (n,) int64, mode (n,) int64)``.
        """
        tx = np.ascontiguousarray(np.asarray(tx_m, dtype=np.float64).reshape(-1, 3))
        rx = np.ascontiguousarray(np.asarray(rx_m, dtype=np.float64).reshape(-1, 3))
        if tx.shape != rx.shape:
            raise ValueError(f"tx_m and rx_m must have the same shape (n, 3), got {np.shape(tx_m)} and {np.shape(rx_m)}")
        n = tx.shape[0]
        if n == 0:
            return np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        a_xy, b_xy, d3, subst, n_bad = _pair_batch(tx, rx, MIN_GROUND_DISTANCE_M, _PLACEHOLDER_M)
        if n_bad:
            raise ValueError(f"evaluate_pairs: {n_bad} pair(s) have non-finite coordinates")
        elev, n_pts, step = self.terrain.profiles(a_xy, b_xy, self.profile_step_m)
        h_tx, h_rx, flags = _one_way_batch(
            elev, n_pts, np.ascontiguousarray(tx[:, 2]), np.ascontiguousarray(rx[:, 2]), subst,
            ITM_MIN_HEIGHT_M, ITM_MAX_HEIGHT_M,
        )
        try:
            res = itm_p2p_batch(elev, n_pts, step, h_tx, h_rx, self.itm_params)
        except ITMInputError as exc:
            raise LinkError(f"evaluate_pairs: ITM cannot evaluate the pairs: {exc}") from exc
        fs = free_space_loss_db(d3, self.f_mhz)
        itm_loss = np.asarray(res.loss_db, dtype=np.float64)
        loss = np.where(subst, fs, itm_loss)
        warnings = flags | np.where(subst, 0, np.asarray(res.warnings, dtype=np.int64))
        mode = np.where(subst, MODE_FREE_SPACE, np.asarray(res.mode, dtype=np.int64))
        if self.free_space_floor:
            raise_ = (~subst) & (fs > loss)
            warnings = np.where(raise_ & (fs > loss + 1e-9), warnings | FLAG_FREE_SPACE_FLOOR, warnings)
            loss = np.where(raise_, fs, loss)
        nonfinite = ~np.isfinite(loss)
        if np.any(nonfinite):
            k = int(np.flatnonzero(nonfinite)[0])
            raise LinkError(f"evaluate_pairs: ITM returned a non-finite loss for pair {k}")
        return loss, warnings.astype(np.int64), mode.astype(np.int64)

    # ---- the static base-target link ---------------------------------------------------------
    def station_link(self) -> StationLink:
        """The direct base -> target and target -> base link (cached: both ends are static).

        Raises:
            ValueError: the model was built without ``stations_m``.
        """
        if self._station_link is None:
            if self.stations_m is None:
                raise ValueError("station_link needs stations_m (build the model with envs.mission.rules.build_link_model)")
            s = self.stations_m
            loss, warn, mode = self.evaluate_pairs(s, s[::-1])
            base, target = self.radios[0], self.radios[-1]
            l_max = np.array(
                [
                    max_path_loss_db(base, target, self.noise_dbm, self.snr_db),
                    max_path_loss_db(target, base, self.noise_dbm, self.snr_db),
                ]
            )
            for arr in (loss, warn, mode, l_max):
                arr.flags.writeable = False
            margin = l_max - loss
            margin.flags.writeable = False
            up = loss <= l_max
            up.flags.writeable = False
            self._station_link = StationLink(
                loss_db=loss,
                l_max_db=l_max,
                margin_db=margin,
                up=up,
                warnings=warn,
                mode=mode,
                distance_m=float(np.linalg.norm(s[1] - s[0])),
                height_clipped=bool(np.any(warn & (FLAG_TX_HEIGHT_CLIPPED | FLAG_RX_HEIGHT_CLIPPED))),
            )
        return self._station_link
