"""Numba kernels of the Longley-Rice Irregular Terrain Model (ITM), point-to-point mode.

Written from the published algorithm:

* [Alg]  G. A. Hufford, "The ITS Irregular Terrain Model, version 1.2.2: the
  Algorithm" (NTIA/ITS, 1995); section / equation numbers below refer to it
  (§3 preparatory quantities, §4 reference attenuation: diffraction,
  line of sight, troposcatter; §5 variability; §6 auxiliary functions).
* [ITM]  G. A. Hufford, "The Irregular Terrain Model" (itm.pdf), the literate
  description of the supporting point-to-point routines (horizon search
  ``hzns``, least-squares fit ``zlsq1``, terrain irregularity ``dlthx``,
  quantile ``qtile``, profile preparation ``qlrpfl``).
* [TN101] Rice et al., NBS Tech. Note 101; [ERL 79-ITS 67] Longley & Rice
  (1968); [Vogler 1964] smooth-earth diffraction (three radii).
* [NTIA] NTIA ITM 1.3/1.4 documentation (README.md, ERRORS_AND_WARNINGS.md):
  warning bits, return codes, input limits and the v1.3/1.4 forms of a few
  equations.  NTIA's v1.3/1.4 code line restates some equations of [Alg] in
  algebraically equivalent but numerically slightly different forms (Vogler's
  C_0, K, x in km units with a_0 = 6370 km; 10 log10 instead of 4.343 ln;
  pi instead of 3.14 in the two-ray phase; d_3 = d_L + 5 (a_e^2/f)^(1/3) ...;
  H_0's Delta term with log10).  These forms, checked against NTIA's published
  constants, are used here so that the results agree with NTIA's reference
  outputs to ~1e-6 dB (tests/test_itm.py).

All lengths are metres, angles radians, losses dB, frequency MHz, refractivity
N-units.  Every routine is a pure function of its arguments: the quantities
the Fortran original kept in SAVE/COMMON blocks between calls are passed
explicitly (e.g. the H_0 carried from d_6 to d_5 in the troposcatter line).

One deviation from NTIA, only where NTIA returns NaN: when Vogler's
normalised distance x_0 <= 0 (B(K) = 1.607 - K < 0 for a tiny terminal radius
a_j = d_Lj^2 / (2 h_ej), i.e. an obstacle right next to a high antenna), the
rounded-earth term is undefined; the diffraction loss then takes its
knife-edge limit and warning bit 0x8000 (not an NTIA bit) is set.

Speed/compile notes: ``error_model="numpy"`` (no ZeroDivisionError checks),
no array-slice assignment (it pulls string formatting into the compile),
branch-free order statistics; every function is cached on disk
(``cache=True``).  Order of floating-point summation in the least-squares
sums differs from the Fortran (multiple accumulator lanes): ~1e-16 relative.

This module is private; use :mod:`envs.radio.itm`.
"""

from __future__ import annotations

import cmath
import math

import numpy as np
from numba import njit, prange

# --------------------------------------------------------------------------- #
# Constants
# --------------------------------------------------------------------------- #
THIRD = 1.0 / 3.0
GAMMA_A = 157e-9            # curvature of the actual earth, 1/m        [Alg §3]
N_1 = 179.3                 # N-units, scale in gamma_e = f(N_s)        [Alg §3]
Z_1 = 9460.0                # m, refractivity scale height (N_0 -> N_s) [Alg §3]
WAVE_NUMBER_PER_MHZ = 1.0 / 47.7   # k = f / 47.7 (1/m, f in MHz)        [Alg §3]
A_0 = 6370e3                # m, earth radius a_0 in Vogler's C_0     [Vogler 1964]
DELTA_H_SCALE = 50e3        # m, in Delta_h(d) = (1 - 0.8 exp(-d/D1)) dh [Alg §3]
WORK_SIZE = 768             # scratch: 245 dlthx samples + 2 x 245 selection buffers

# Return codes (NTIA ERRORS_AND_WARNINGS.md), defined here once; envs.radio.itm imports them
SUCCESS = 0
SUCCESS_WITH_WARNINGS = 1
ERROR__NONFINITE_PROFILE = -1      # internal: NaN/inf elevation (mapped by itm.py)
ERROR__TX_TERMINAL_HEIGHT = 1000
ERROR__RX_TERMINAL_HEIGHT = 1001
ERROR__INVALID_RADIO_CLIMATE = 1002
ERROR__INVALID_TIME = 1003
ERROR__INVALID_LOCATION = 1004
ERROR__INVALID_SITUATION = 1005
ERROR__REFRACTIVITY = 1008
ERROR__FREQUENCY = 1009
ERROR__POLARIZATION = 1010
ERROR__EPSILON = 1011
ERROR__SIGMA = 1012
ERROR__GROUND_IMPEDANCE = 1013
ERROR__MDVAR = 1014
ERROR__EFFECTIVE_EARTH = 1016
ERROR__PATH_DISTANCE = 1017
ERROR__SURFACE_REFRACTIVITY_SMALL = 1021
ERROR__SURFACE_REFRACTIVITY_LARGE = 1022
# skyrelay extension (not an NTIA code): malformed terrain profile
# (non-finite elevations, wrong length, non-integer point count ...).
ERROR__TERRAIN_PROFILE = 1900

# Warning bits (NTIA ERRORS_AND_WARNINGS.md)
WARN__TX_TERMINAL_HEIGHT = 0x0001
WARN__RX_TERMINAL_HEIGHT = 0x0002
WARN__FREQUENCY = 0x0004
WARN__PATH_DISTANCE_TOO_BIG_1 = 0x0008
WARN__PATH_DISTANCE_TOO_BIG_2 = 0x0010
WARN__PATH_DISTANCE_TOO_SMALL_1 = 0x0020
WARN__PATH_DISTANCE_TOO_SMALL_2 = 0x0040
WARN__TX_HORIZON_ANGLE = 0x0080
WARN__RX_HORIZON_ANGLE = 0x0100
WARN__TX_HORIZON_DISTANCE_1 = 0x0200
WARN__RX_HORIZON_DISTANCE_1 = 0x0400
WARN__TX_HORIZON_DISTANCE_2 = 0x0800
WARN__RX_HORIZON_DISTANCE_2 = 0x1000
WARN__EXTREME_VARIABILITIES = 0x2000
WARN__SURFACE_REFRACTIVITY = 0x4000
# skyrelay extension (bit unused by NTIA): Vogler's normalised distance
# x_0 = x_path + x_1 + x_2 <= 0, so the rounded-earth term G(x_0) is undefined
# (NTIA returns NaN).  Happens only for tiny terminal radii a_j = d_Lj^2/(2 h_ej)
# (obstacle very close to a high antenna), where B(K) = 1.607 - K < 0; the
# diffraction loss then falls back to its knife-edge limit A_k + A_fo.
WARN__ROUNDED_EARTH_UNDEFINED = 0x8000

MODE_LINE_OF_SIGHT = 1
MODE_DIFFRACTION = 2
MODE_TROPOSCATTER = 3

# Climate-dependent curve coefficients of the variability model, indexed by
# climate - 1 (1 equatorial ... 7 maritime temperate over sea).  [Alg §5,
# fits to TN101 Fig. 10.13 ff.]  Tuples: immutable, constant-folded by numba.
# median V_med(d_e)
_CV1 = (-9.67, -0.62, 1.26, -9.21, -0.62, -0.39, 3.15)
_CV2 = (12.7, 9.19, 15.5, 9.05, 9.19, 2.86, 857.9)
_YV1 = (144.9e3, 228.9e3, 262.6e3, 84.1e3, 228.9e3, 141.7e3, 2222.0e3)
_YV2 = (190.3e3, 205.2e3, 185.2e3, 101.1e3, 205.2e3, 315.9e3, 164.8e3)
_YV3 = (133.8e3, 143.6e3, 99.8e3, 98.6e3, 143.6e3, 167.4e3, 116.3e3)
# sigma_T- (time variability, lower half)
_CSM1 = (2.13, 2.66, 6.11, 1.98, 2.68, 6.86, 8.51)
_CSM2 = (159.5, 7.67, 6.65, 13.11, 7.16, 10.38, 169.8)
_YSM1 = (762.2e3, 100.4e3, 138.2e3, 139.1e3, 93.7e3, 187.8e3, 609.8e3)
_YSM2 = (123.6e3, 172.5e3, 242.2e3, 132.7e3, 186.8e3, 169.6e3, 119.9e3)
_YSM3 = (94.5e3, 136.4e3, 178.6e3, 193.5e3, 133.5e3, 108.9e3, 106.6e3)
# sigma_T+ (time variability, upper half)
_CSP1 = (2.11, 6.87, 10.08, 3.68, 4.75, 8.58, 8.43)
_CSP2 = (102.3, 15.53, 9.60, 159.3, 8.12, 13.97, 8.19)
_YSP1 = (636.9e3, 138.7e3, 165.3e3, 464.4e3, 93.2e3, 216.0e3, 136.2e3)
_YSP2 = (134.8e3, 143.7e3, 225.7e3, 93.1e3, 135.9e3, 152.0e3, 188.5e3)
_YSP3 = (95.6e3, 98.6e3, 129.7e3, 94.2e3, 113.4e3, 122.7e3, 122.9e3)
# sigma_TD = C_D sigma_T+ beyond z_D
_CSD1 = (1.224, 0.801, 1.380, 1.000, 1.224, 1.518, 1.518)
_ZD = (1.282, 2.161, 1.282, 20.0, 1.282, 1.282, 1.282)
# frequency gain factors g-(f), g+(f)
_CFM1 = (1.0, 1.0, 1.0, 1.0, 0.92, 1.0, 1.0)
_CFM2 = (0.0, 0.0, 0.0, 0.0, 0.25, 0.0, 0.0)
_CFM3 = (0.0, 0.0, 0.0, 0.0, 1.77, 0.0, 0.0)
_CFP1 = (1.0, 0.93, 1.0, 0.93, 0.93, 1.0, 1.0)
_CFP2 = (0.0, 0.31, 0.0, 0.19, 0.31, 0.0, 0.0)
_CFP3 = (0.0, 2.00, 0.0, 1.79, 2.00, 0.0, 0.0)

# H_0(eta_s) curve coefficients, eta_s = 1..5                [Alg §4, H_0 fn]
_H0_A = (25.0, 80.0, 177.0, 395.0, 705.0)
_H0_B = (24.0, 45.0, 68.0, 80.0, 105.0)


# --------------------------------------------------------------------------- #
# Small helper functions
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy", inline="always")
def _fdim(x: float, y: float) -> float:
    """Fortran DIM: positive difference max(x - y, 0)."""
    return x - y if x > y else 0.0


@njit(cache=True, error_model="numpy")
def _inverse_ccdf(q: float) -> float:
    """Inverse complementary standard-normal CDF Q^-1(q), q a fraction in (0, 1).

    Rational approximation of Abramowitz & Stegun 26.2.23 (|error| < 4.5e-4),
    as used by ITM (``qerfi``).  Returns the standard-normal deviate z (unitless)
    with P(Z > z) = q, i.e. z > 0 for q < 0.5.
    """
    p = q if q <= 0.5 else 1.0 - q
    t = math.sqrt(-2.0 * math.log(p))
    z = t - ((0.010328 * t + 0.802853) * t + 2.515516) / (
        ((0.001308 * t + 0.189269) * t + 1.432788) * t + 1.0)
    return -z if q > 0.5 else z


@njit(cache=True, error_model="numpy", inline="always")
def _delta_h_d(d: float, delta_h: float) -> float:
    """Interdecile range Delta_h(d) (m) at distance d (m) [Alg §3]."""
    return (1.0 - 0.8 * math.exp(-d / DELTA_H_SCALE)) * delta_h


@njit(cache=True, error_model="numpy", inline="always")
def _sigma_h(delta_h_d: float) -> float:
    """RMS deviation of terrain sigma_h (m) for interdecile range Delta_h(d) (m) [Alg §3]."""
    return 0.78 * delta_h_d * math.exp(-math.sqrt(math.sqrt(delta_h_d / 16.0)))


# --------------------------------------------------------------------------- #
# Terrain-profile analysis [ITM: hzns, zlsq1, dlthx, qtile, qlrpfl]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy")
def _horizon_parameters(z, n_int, step, h_tx, h_rx, gamma_e):
    """Horizon elevation angles and distances of both terminals [ITM: hzns].

    z: (>= n_int + 1,) float64 profile elevations (m) from TX (z[0]) to RX
    (z[n_int]); step: point spacing (m); h_tx, h_rx: structural heights (m);
    gamma_e: effective earth curvature (1/m).

    Returns (theta_tx, theta_rx) horizon angles (rad) and (d_tx, d_rx) horizon
    distances (m) as a 4-tuple.  With no obstruction the angles are those of
    the direct ray and both distances equal the path length.  As in ITM, the
    RX horizon is only searched for once a TX horizon obstacle has been seen.
    """
    d = n_int * step
    za = z[0] + h_tx
    zb = z[n_int] + h_rx
    qc = 0.5 * gamma_e
    q = qc * d
    slope = (zb - za) / d
    th_tx = slope - q
    th_rx = -slope - q
    dl_tx = d
    dl_rx = d
    sa = 0.0
    sb = d
    obstructed = False
    for i in range(1, n_int):
        sa += step
        sb -= step
        zi = z[i]
        q = zi - (qc * sa + th_tx) * sa - za
        if q > 0.0:
            th_tx += q / sa
            dl_tx = sa
            obstructed = True
        if obstructed:
            q = zi - (qc * sb + th_rx) * sb - zb
            if q > 0.0:
                th_rx += q / sb
                dl_rx = sb
    return th_tx, th_rx, dl_tx, dl_rx


@njit(cache=True, error_model="numpy")
def _z1sq1(z, n_int, step, x1, x2):
    """Least-squares straight line through part of a profile [ITM: zlsq1].

    Fits z over the points lying between distances x1 and x2 (m) from the
    start (clipped to the profile, widened to at least one interval) and
    returns the fitted line's values (m) at the two *ends of the whole profile*
    (distance 0 and n_int * step) as (z_0, z_n).

    z: (>= n_int + 1,) float64, n_int intervals of ``step`` metres.
    """
    xn = float(n_int)
    xa = float(int(_fdim(x1 / step, 0.0)))
    xb = xn - float(int(_fdim(xn, x2 / step)))
    if xb <= xa:
        xa = _fdim(xa, 1.0)
        xb = xn - _fdim(xn, xb + 1.0)
    ja = int(xa)
    jb = int(xb)
    n_fit = xb - xa                 # number of intervals in the fit
    x = -0.5 * n_fit                # abscissa (index units) about the midpoint
    x_mid = xb + x
    a = 0.5 * (z[ja] + z[jb])
    b = 0.5 * (z[ja] - z[jb]) * x
    # sums of z_j and z_j x_j over the interior points, x_j = x + (j - ja);
    # two independent accumulator lanes (order of summation differs from the
    # Fortran only by rounding, ~1e-16 relative)
    a0 = 0.0
    a1 = 0.0
    b0 = 0.0
    b1 = 0.0
    j = ja + 1
    xj = x + 1.0
    while j + 1 < jb:
        a0 += z[j]
        b0 += z[j] * xj
        a1 += z[j + 1]
        b1 += z[j + 1] * (xj + 1.0)
        j += 2
        xj += 2.0
    if j < jb:
        a0 += z[j]
        b0 += z[j] * xj
    a += a0 + a1
    b += b0 + b1
    a /= n_fit
    b = b * 12.0 / ((n_fit * n_fit + 2.0) * n_fit)
    return a - b * x_mid, a + b * (xn - x_mid)


@njit(cache=True, error_model="numpy")
def _kth_smallest(a, off, n, k):
    """k-th smallest (0-based k) of a[off:off+n], partially reordering it in place.

    Quickselect with a median-of-three pivot and branch-free Lomuto
    partitions (values < pivot, then values == pivot, so ties cost O(n));
    plays the role of ITM's ``qtile``, whose result is the same order statistic.
    """
    lo = off
    hi = off + n - 1
    k += off
    while lo < hi:
        mid = (lo + hi) >> 1
        # median of a[lo], a[mid], a[hi] -> a[hi]
        if a[mid] < a[lo]:
            t = a[mid]; a[mid] = a[lo]; a[lo] = t
        if a[hi] < a[lo]:
            t = a[hi]; a[hi] = a[lo]; a[lo] = t
        if a[mid] < a[hi]:
            t = a[mid]; a[mid] = a[hi]; a[hi] = t
        pivot = a[hi]
        store = lo
        for i in range(lo, hi):
            v = a[i]
            u = a[store]
            c = v < pivot
            a[i] = u if c else v
            a[store] = v if c else u
            store += 1 if c else 0
        a[hi] = a[store]
        a[store] = pivot
        if k <= store:
            if k == store:
                return pivot
            hi = store - 1
        else:
            # gather the values equal to the pivot next to it (bounds the work
            # on runs of ties, e.g. flat terrain), then recurse right of them
            eq = store + 1
            for i in range(store + 1, hi + 1):
                v = a[i]
                u = a[eq]
                c = v == pivot
                a[i] = u if c else v
                a[eq] = v if c else u
                eq += 1 if c else 0
            if k < eq:
                return pivot
            lo = eq
    return a[k]


@njit(cache=True, error_model="numpy")
def _upper_lower_quantiles(a, n, ka, w):
    """(ka-th largest, ka-th smallest) of a[0:n] (ITM's ``qtile(n, a, ka)`` and
    ``qtile(n, a, n - ka + 1)``), leaving ``a`` unchanged; 1 <= ka <= n.

    Exact order statistics with few unpredictable branches: split a into ka
    interleaved groups; t_hi = min over groups of the group maximum.  Every
    group holds a value >= t_hi, so at least ka values are >= t_hi and the
    ka-th largest is the ka-th largest of those candidates (typically ~1.2-2 ka
    of them), which are gathered branch-free and selected.  Likewise t_lo =
    max of group minima for the lower tail.
    w: scratch, >= 2 n float64 (w[0:n] upper, w[n:2n] lower candidates).
    """
    t_hi = math.inf
    t_lo = -math.inf
    for g in range(ka):
        mx = a[g]
        mn = a[g]
        for i in range(g + ka, n, ka):
            v = a[i]
            mx = max(mx, v)
            mn = min(mn, v)
        t_hi = min(t_hi, mx)
        t_lo = max(t_lo, mn)
    nh = 0
    nl = n
    for i in range(n):
        v = a[i]
        w[nh] = v
        nh += 1 if v >= t_hi else 0
        w[nl] = v
        nl += 1 if v <= t_lo else 0
    nl -= n
    upper = _kth_smallest(w, 0, nh, nh - ka)
    lower = _kth_smallest(w, n, nl, ka - 1)
    return upper, lower


@njit(cache=True, error_model="numpy")
def _terrain_irregularity_delta_h(z, n_int, step, x1, x2, work):
    """Terrain irregularity parameter Delta_h (m) between x1 and x2 (m) [ITM: dlthx].

    The profile segment is resampled at n = 10 ka - 5 equally spaced points
    (ka = clip(int((x2 - x1)/step/10 + 0.8), 4, 25)), a least-squares line is
    removed, and the interdecile range (ka-th largest minus ka-th smallest
    residual) is scaled by 1 / (1 - 0.8 exp(-(x2 - x1)/50 km)) to an
    asymptotic value.  Returns 0 when the segment is shorter than two steps.

    work: (>= WORK_SIZE,) float64 scratch array.
    """
    xa = x1 / step
    xb = x2 / step
    if xb - xa < 2.0:
        return 0.0
    ka = int(0.1 * (xb - xa + 8.0))
    ka = min(max(4, ka), 25)
    n = 10 * ka - 5
    sn = float(n - 1)
    dx = (xb - xa) / sn
    # Linear interpolation at positions p_j = xa + j dx (index units) between
    # z[k-1] and z[k], k = max(int(xa) + 1, ceil(p_j)) clipped to n_int (beyond
    # the last point the last interval is extrapolated).  Same choice of k as
    # the Fortran's incremental search, written branch-free.
    k0 = int(xa + 1.0)
    for j in range(n):
        pos = xa + j * dx
        k = max(k0, math.ceil(pos))
        if k > n_int:
            k = n_int
        work[j] = z[k] + (z[k] - z[k - 1]) * (pos - k)
    za, zb = _z1sq1(work, n - 1, 1.0, 0.0, sn)
    dz = (zb - za) / sn
    for j in range(n):
        work[j] -= za
        za += dz
    # interdecile range: ka-th largest minus kb-th largest (= ka-th smallest)
    upper, lower = _upper_lower_quantiles(work, n, ka, work[n:])
    return (upper - lower) / (1.0 - 0.8 * math.exp(-(x2 - x1) / DELTA_H_SCALE))


@njit(cache=True, error_model="numpy")
def _quick_pfl(z, n_int, step, h_tx, h_rx, gamma_e, work):
    """Path geometry from the terrain profile [ITM: qlrpfl].

    Returns (d, delta_h, theta_tx, theta_rx, dl_tx, dl_rx, he_tx, he_rx):
    path length d (m), terrain irregularity Delta_h (m), horizon angles (rad),
    horizon distances (m) and effective heights (m).

    Effective heights are the structural heights plus the height of the
    ground above a least-squares line fitted to the foreground of each
    terminal.  For paths well within line of sight (sum of horizon distances
    > 1.5 d) the horizon quantities are replaced by smooth-earth estimates
    that account for Delta_h [ITM: qlrpfl; Alg §3].
    """
    d = n_int * step
    th_tx, th_rx, dl_tx, dl_rx = _horizon_parameters(z, n_int, step, h_tx, h_rx, gamma_e)
    xl_tx = min(15.0 * h_tx, 0.1 * dl_tx)
    xl_rx = d - min(15.0 * h_rx, 0.1 * dl_rx)
    dh = _terrain_irregularity_delta_h(z, n_int, step, xl_tx, xl_rx, work)
    if dl_tx + dl_rx > 1.5 * d:
        fit_tx, fit_rx = _z1sq1(z, n_int, step, xl_tx, xl_rx)
        he_tx = h_tx + _fdim(z[0], fit_tx)
        he_rx = h_rx + _fdim(z[n_int], fit_rx)
        dl_tx = math.sqrt(2.0 * he_tx / gamma_e) * math.exp(-0.07 * math.sqrt(dh / max(he_tx, 5.0)))
        dl_rx = math.sqrt(2.0 * he_rx / gamma_e) * math.exp(-0.07 * math.sqrt(dh / max(he_rx, 5.0)))
        q = dl_tx + dl_rx
        if q <= d:
            q = (d / q) ** 2
            he_tx *= q
            he_rx *= q
            dl_tx = math.sqrt(2.0 * he_tx / gamma_e) * math.exp(-0.07 * math.sqrt(dh / max(he_tx, 5.0)))
            dl_rx = math.sqrt(2.0 * he_rx / gamma_e) * math.exp(-0.07 * math.sqrt(dh / max(he_rx, 5.0)))
        q = math.sqrt(2.0 * he_tx / gamma_e)
        th_tx = (0.65 * dh * (q / dl_tx - 1.0) - 2.0 * he_tx) / q
        q = math.sqrt(2.0 * he_rx / gamma_e)
        th_rx = (0.65 * dh * (q / dl_rx - 1.0) - 2.0 * he_rx) / q
    else:
        fit_tx, _unused = _z1sq1(z, n_int, step, xl_tx, 0.9 * dl_tx)
        _unused, fit_rx = _z1sq1(z, n_int, step, d - 0.9 * dl_rx, xl_rx)
        he_tx = h_tx + _fdim(z[0], fit_tx)
        he_rx = h_rx + _fdim(z[n_int], fit_rx)
    return d, dh, th_tx, th_rx, dl_tx, dl_rx, he_tx, he_rx


# --------------------------------------------------------------------------- #
# Diffraction [Alg §4, "diffraction"]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy")
def _f_function(x, k):
    """Height-gain function F(x, K) (dB) of the smooth-earth diffraction [Alg §4; ITM: fht].

    x: normalised distance (unitless), k: normalised surface impedance |K|.
    """
    if x < 200.0:
        w = -math.log(k)
        if k < 1e-5 or x * w * w * w > 5495.0:
            f = -117.0
            if x > 1.0:
                f += 17.372 * math.log(x)
        else:
            f = 2.5e-5 * x * x / k - 8.686 * w - 15.0
    else:
        f = 0.05751 * x - 4.343 * math.log(x)
        if x < 2000.0:
            w = 0.0134 * x * math.exp(-0.005 * x)
            f = (1.0 - w) * f + w * (17.372 * math.log(x) - 117.0)
    return f


@njit(cache=True, error_model="numpy", inline="always")
def _knife_edge_loss(v2):
    """Fresnel-Kirchhoff knife-edge loss A(v, 0) (dB) for v2 = v^2 [TN101 III.24; ITM: aknfe]."""
    if v2 < 5.76:
        return 6.02 + 9.11 * math.sqrt(v2) - 1.27 * v2
    return 12.953 + 10.0 * math.log10(v2)


@njit(cache=True, error_model="numpy", inline="always")
def _vogler_terms(a, d, f_third, abs_zg):
    """Normalised distance x and impedance K of one Vogler radius [Vogler 1964 eq. 2, 6a].

    a: effective earth radius of the segment (m); d: segment arc length (m);
    f_third: f_MHz^(1/3).  C_0 = (4 a_0 / (3 a))^(1/3) with a_0 = 6370 km,
    K = 0.017778 C_0 f^(-1/3) / |Z_g|, x = (1.607 - K) C_0^2 f^(1/3) d_km.
    Returns (x, K).
    """
    c0 = ((4.0 / 3.0) * A_0 / a) ** THIRD
    k = 0.017778 * c0 / f_third / abs_zg
    return (1.607 - k) * c0 * c0 * f_third * (d / 1000.0), k


@njit(cache=True, error_model="numpy")
def _diffraction_setup(h_tx, h_rx, he_tx, he_rx, dl_tx, dl_rx, d_ls, d_l, theta_e,
                       gamma_e, f_mhz, dh, abs_zg):
    """Distance-independent diffraction quantities [Alg §4; ITM: adiff(0)].

    Returns (wd1, xd1, a_fo, f_third, x_ht, a_ht): the square-root term of
    the rounded-earth/knife-edge blend weight (point-to-point mode adds
    10 m^2 to h_g1 h_g2), d_L + theta_e a_e (m), the clutter factor A_fo
    (dB, ERL 79-ITS 67 eq. 3.38c), f^(1/3), and the Vogler normalised
    horizon distances x_1 + x_2 with the height-gain sum 20 + F(x_1,K_1) + F(x_2,K_2).
    """
    q = h_tx * h_rx
    qk = he_tx * he_rx - q
    q += 10.0                                   # point-to-point mode
    wd1 = math.sqrt(1.0 + qk / q)
    xd1 = d_l + theta_e / gamma_e
    s = _sigma_h(_delta_h_d(d_ls, dh))
    a_fo = min(15.0, 5.0 * math.log10(1.0 + 1e-5 * h_tx * h_rx * f_mhz * s))
    f_third = f_mhz ** THIRD
    x1, k1 = _vogler_terms(0.5 * dl_tx * dl_tx / he_tx, dl_tx, f_third, abs_zg)
    x2, k2 = _vogler_terms(0.5 * dl_rx * dl_rx / he_rx, dl_rx, f_third, abs_zg)
    a_ht = 20.0 + _f_function(x1, k1) + _f_function(x2, k2)
    return wd1, xd1, a_fo, f_third, x1 + x2, a_ht


@njit(cache=True, error_model="numpy")
def _diffraction_loss(d, setup, dl_tx, dl_rx, d_l, theta_e, gamma_e, f_mhz, dh, abs_zg):
    """Diffraction attenuation A_diff(d) (dB) at distance d (m) [Alg §4; ITM: adiff].

    Weighted blend w A_r + (1 - w) A_k + A_fo of the Vogler three-radii
    rounded-earth loss A_r and the double knife-edge loss A_k.  Returns
    (A_diff, ok); ok is False when x_0 <= 0 makes A_r undefined, in which case
    A_diff = A_k + A_fo (see WARN__ROUNDED_EARTH_UNDEFINED).
    """
    wd1, xd1, a_fo, f_third, x_ht, a_ht = setup
    th = theta_e + d * gamma_e               # angular distance of the diffraction path
    ds = d - d_l
    wn = f_mhz * WAVE_NUMBER_PER_MHZ
    q = 0.0795775 * wn * th * th * ds        # 1/(4 pi) k theta^2 d_s   [TN101 I.7]
    a_k = (_knife_edge_loss(q * dl_tx / (ds + dl_tx))
           + _knife_edge_loss(q * dl_rx / (ds + dl_rx)))
    a = ds / th
    x0, _k0 = _vogler_terms(a, a * th, f_third, abs_zg)
    x0 += x_ht
    if not x0 > 0.0:
        return a_k + a_fo, False
    a_r = 0.05751 * x0 - 10.0 * math.log10(x0) - a_ht
    q = (wd1 + xd1 / d) * min(_delta_h_d(d, dh) * wn, 6283.2)
    w = 25.1 / (25.1 + math.sqrt(q))
    return w * a_r + (1.0 - w) * a_k + a_fo, True


# --------------------------------------------------------------------------- #
# Line of sight [Alg §4, "line of sight"]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy")
def _line_of_sight_loss(d, he_tx, he_rx, zg, wn, dh, m_d, a_d0, w_los):
    """Line-of-sight attenuation A_los(d) (dB) at distance d (m) [Alg §4; ITM: alos].

    Two-ray (direct + rough-earth reflected) attenuation A_t blended, with
    weight w_los, with the extrapolated diffraction line A_d = m_d d + a_d0.
    zg: complex surface transfer impedance Z_g.
    """
    s = _sigma_h(_delta_h_d(d, dh))
    q = he_tx + he_rx
    sin_psi = q / math.sqrt(d * d + q * q)
    r = (sin_psi - zg) / (sin_psi + zg) * math.exp(-min(10.0, wn * s * sin_psi))
    q = r.real * r.real + r.imag * r.imag
    if q < 0.25 or q < sin_psi:
        r = r * math.sqrt(sin_psi / q)
    a_d = m_d * d + a_d0
    phi = wn * he_tx * he_rx * 2.0 / d
    if phi > 0.5 * math.pi:
        phi = math.pi - (0.5 * math.pi) ** 2 / phi
    re = math.cos(phi) + r.real
    im = -math.sin(phi) + r.imag
    a_t = -10.0 * math.log10(re * re + im * im)
    return (a_t - a_d) * w_los + a_d


# --------------------------------------------------------------------------- #
# Troposcatter [Alg §4, "scatter"]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy", inline="always")
def _h0_curve(j, r):
    """One H_0 curve, 10 log10(1 + a_j r^-4 + b_j r^-2) (dB), j = 0..4 <-> eta_s = 1..5 [Alg 6.13]."""
    x = 1.0 / (r * r)
    return 10.0 * math.log10(1.0 + _H0_A[j] * x * x + _H0_B[j] * x)


@njit(cache=True, error_model="numpy")
def _h0_function(r, eta_s):
    """Frequency-gain function H_0(r, eta_s) (dB) [TN101 §9.2; ITM: h0f].

    eta_s is clipped to 1..5 and interpolated linearly between its curves.
    """
    eta_s = min(max(eta_s, 1.0), 5.0)
    i = int(eta_s)
    q = eta_s - i
    h = _h0_curve(i - 1, r)
    if q != 0.0:
        h = (1.0 - q) * h + q * _h0_curve(i, r)
    return h


@njit(cache=True, error_model="numpy")
def _f_theta_d(td):
    """Attenuation function F(theta d) (dB), theta d in m (rad * m) [Alg 6.9; ITM: ahd]."""
    if td <= 10e3:
        return 133.4 + 0.332e-3 * td - 10.0 * math.log10(td)
    if td <= 70e3:
        return 104.6 + 0.212e-3 * td - 2.5 * math.log10(td)
    return 71.8 + 0.157e-3 * td + 5.0 * math.log10(td)


@njit(cache=True, error_model="numpy")
def _troposcatter_loss(d, h0_prev, th_tx, th_rx, theta_e, he_tx, he_rx, dl_tx, dl_rx,
                       gamma_e, f_mhz, n_s):
    """Troposcatter attenuation A_scat(d) (dB) at distance d (m) [Alg §4 eq. 4.63; TN101 §9].

    h0_prev carries H_0 (dB) from the previous evaluation on the same path
    (-15 before the first): a previous H_0 > 15 dB is reused, and an H_0 > 15
    dB at d_5 is replaced by its value at d_6 [Alg p. 12].  Returns
    (A_scat, h0); A_scat = 1001 when r_1 and r_2 are both < 0.2 (A_scat not
    defined [Alg p. 11]), in which case h0 is returned unchanged.
    """
    wn = f_mhz * WAVE_NUMBER_PER_MHZ
    if h0_prev > 15.0:
        h0 = h0_prev
    else:
        ad = dl_tx - dl_rx
        rr = he_rx / he_tx
        if ad < 0.0:
            ad = -ad
            rr = 1.0 / rr
        theta = th_tx + th_rx + d * gamma_e
        r1 = 2.0 * wn * theta * he_tx                       # [TN101 9.4a]
        r2 = 2.0 * wn * theta * he_rx
        if r1 < 0.2 and r2 < 0.2:
            return 1001.0, h0_prev
        s = (d - ad) / (d + ad)                             # asymmetry factor
        q = min(max(0.1, rr / s), 10.0)                     # [TN101 9.5]
        s = max(0.1, s)
        h_x = (d - ad) * (d + ad) * theta * 0.25 / d         # cross-over height [Alg 4.66]
        eta_s = (h_x / 1.7556e3) * (1.0 + (0.031 - 2.32e-3 * n_s + 5.67e-6 * n_s * n_s)
                                    * math.exp(-(min(1.7, h_x / 8.0e3) ** 6)))   # [Alg 4.67]
        h00 = 0.5 * (_h0_function(r1, eta_s) + _h0_function(r2, eta_s))
        h0 = h00 + min(h00, 6.0 * (0.6 - math.log10(max(eta_s, 1.0)))
                       * math.log10(s) * math.log10(q))     # [TN101 9.5]
        h0 = max(h0, 0.0)
        if eta_s < 1.0:
            sq2 = math.sqrt(2.0)
            h0 = eta_s * h0 + (1.0 - eta_s) * 10.0 * math.log10(
                ((1.0 + sq2 / r1) * (1.0 + sq2 / r2)) ** 2 * (r1 + r2) / (r1 + r2 + 2.0 * sq2))
        if h0 > 15.0 and h0_prev >= 0.0:
            h0 = h0_prev
    th = theta_e + d * gamma_e
    a = (_f_theta_d(th * d) + 10.0 * math.log10(wn * 47.7 * th ** 4)
         - 0.1 * (n_s - 301.0) * math.exp(-th * d / 40e3) + h0)
    return a, h0


# --------------------------------------------------------------------------- #
# Reference attenuation [Alg §4; ITM: lrprop]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy")
def _reference_attenuation(d, h_tx, h_rx, he_tx, he_rx, dl_tx, dl_rx, th_tx, th_rx,
                           dh, gamma_e, n_s, f_mhz, zg):
    """Reference attenuation A_ref (dB) relative to free space [Alg §4; ITM: lrprop].

    Returns (rc, a_ref, mode, warnings): NTIA return code (0 or an error
    code), A_ref >= 0, the propagation mode (1 LOS, 2 diffraction,
    3 troposcatter) and the warning bits raised here (horizon geometry,
    path distance, surface refractivity).
    """
    warnings = 0
    wn = f_mhz * WAVE_NUMBER_PER_MHZ
    # smooth-earth horizon distances and sums                        [Alg §4]
    dls_tx = math.sqrt(2.0 * he_tx / gamma_e)
    dls_rx = math.sqrt(2.0 * he_rx / gamma_e)
    d_ls = dls_tx + dls_rx
    d_l = dl_tx + dl_rx
    theta_e = max(th_tx + th_rx, -d_l * gamma_e)

    # validity of the small-angle / horizon-distance approximations  [NTIA]
    if abs(th_tx) > 200e-3:
        warnings |= WARN__TX_HORIZON_ANGLE
    if abs(th_rx) > 200e-3:
        warnings |= WARN__RX_HORIZON_ANGLE
    if dl_tx < 0.1 * dls_tx:
        warnings |= WARN__TX_HORIZON_DISTANCE_1
    if dl_rx < 0.1 * dls_rx:
        warnings |= WARN__RX_HORIZON_DISTANCE_1
    if dl_tx > 3.0 * dls_tx:
        warnings |= WARN__TX_HORIZON_DISTANCE_2
    if dl_rx > 3.0 * dls_rx:
        warnings |= WARN__RX_HORIZON_DISTANCE_2

    if n_s < 150.0:
        return ERROR__SURFACE_REFRACTIVITY_SMALL, 0.0, 0, warnings
    if n_s > 400.0:
        return ERROR__SURFACE_REFRACTIVITY_LARGE, 0.0, 0, warnings
    if n_s < 250.0:
        warnings |= WARN__SURFACE_REFRACTIVITY
    a_e = 1.0 / gamma_e
    if a_e < 4000e3 or a_e > 13333333.0:     # gamma_e outside ~75e-9 .. 250e-9 1/m
        return ERROR__EFFECTIVE_EARTH, 0.0, 0, warnings
    if zg.real <= abs(zg.imag):
        return ERROR__GROUND_IMPEDANCE, 0.0, 0, warnings

    # path-distance checks                                            [NTIA]
    d_min = abs(he_tx - he_rx) / 200e-3
    if d < d_min:
        warnings |= WARN__PATH_DISTANCE_TOO_SMALL_1
    if d < 1e3:
        warnings |= WARN__PATH_DISTANCE_TOO_SMALL_2
    if d > 1000e3:
        warnings |= WARN__PATH_DISTANCE_TOO_BIG_1
    if d > 2000e3:
        warnings |= WARN__PATH_DISTANCE_TOO_BIG_2

    # diffraction line A_d = m_d d + a_d0 through d3, d4              [Alg §4]
    abs_zg = abs(zg)
    setup = _diffraction_setup(h_tx, h_rx, he_tx, he_rx, dl_tx, dl_rx, d_ls, d_l,
                               theta_e, gamma_e, f_mhz, dh, abs_zg)
    # X_ae = (a_e^2 / f)^(1/3) (m); 5 X_ae and 10 X_ae are the Algorithm's
    # 1.3787 and 2.7574 (k gamma_e^2)^(-1/3) with k = f / 47.7.
    x_ae = (a_e * a_e / f_mhz) ** THIRD
    d3 = max(d_ls, d_l + 5.0 * x_ae)
    d4 = d3 + 10.0 * x_ae
    a3, ok3 = _diffraction_loss(d3, setup, dl_tx, dl_rx, d_l, theta_e, gamma_e, f_mhz, dh, abs_zg)
    a4, ok4 = _diffraction_loss(d4, setup, dl_tx, dl_rx, d_l, theta_e, gamma_e, f_mhz, dh, abs_zg)
    if not (ok3 and ok4):
        warnings |= WARN__ROUNDED_EARTH_UNDEFINED
    m_d = (a4 - a3) / (d4 - d3)
    a_d0 = a3 - m_d * d3

    if d < d_ls:
        # line of sight: A = a_el + k1 d + k2 ln d fitted at d0, d1, d_ls [Alg §4]
        w_los = 1.0 / (1.0 + f_mhz * dh / max(10e3, d_ls))
        d2 = d_ls
        a2 = a_d0 + d2 * m_d
        d0 = 0.04 * f_mhz * he_tx * he_rx       # = 1.908 k h_e1 h_e2 [ERL 79-ITS 67 3.16a]
        if a_d0 >= 0.0:
            d0 = min(d0, 0.5 * d_l)
            d1 = d0 + 0.25 * (d_l - d0)
        else:
            d1 = max(-a_d0 / m_d, 0.25 * d_l)
        a1 = _line_of_sight_loss(d1, he_tx, he_rx, zg, wn, dh, m_d, a_d0, w_los)
        fitted = False
        k1 = 0.0
        k2 = 0.0
        if d0 < d1:
            a0 = _line_of_sight_loss(d0, he_tx, he_rx, zg, wn, dh, m_d, a_d0, w_los)
            q = math.log(d2 / d0)
            k2 = max(0.0, ((d2 - d0) * (a1 - a0) - (d1 - d0) * (a2 - a0))
                     / ((d2 - d0) * math.log(d1 / d0) - (d1 - d0) * q))
            fitted = a_d0 > 0.0 or k2 > 0.0
            if fitted:
                k1 = (a2 - a0 - k2 * q) / (d2 - d0)
                if k1 < 0.0:
                    k1 = 0.0
                    k2 = _fdim(a2, a0) / q
                    if k2 == 0.0:
                        k1 = m_d
        if not fitted:
            k1 = _fdim(a2, a1) / (d2 - d1)
            k2 = 0.0
            if k1 == 0.0:
                k1 = m_d
        a_el = a2 - k1 * d2 - k2 * math.log(d2)
        a_ref = a_el + k1 * d + k2 * math.log(d)
        mode = MODE_LINE_OF_SIGHT
    else:
        # troposcatter line through d5, d6; switch at d_x             [Alg §4]
        d5 = d_l + 200e3
        d6 = d_l + 400e3
        a6, h0 = _troposcatter_loss(d6, -1.0, th_tx, th_rx, theta_e, he_tx, he_rx,
                                    dl_tx, dl_rx, gamma_e, f_mhz, n_s)
        a5, h0 = _troposcatter_loss(d5, h0, th_tx, th_rx, theta_e, he_tx, he_rx,
                                    dl_tx, dl_rx, gamma_e, f_mhz, n_s)
        if a5 < 1000.0:
            m_s = (a6 - a5) / 200e3
            d_x = max(max(d_ls, d_l + 1.088 * x_ae * math.log(f_mhz)),
                      (a5 - a_d0 - m_s * d5) / (m_d - m_s))
            a_s0 = (m_d - m_s) * d_x + a_d0
        else:
            m_s = m_d
            a_s0 = a_d0
            d_x = 10e6
        if d > d_x:
            a_ref = m_s * d + a_s0
            mode = MODE_TROPOSCATTER
        else:
            a_ref = m_d * d + a_d0
            mode = MODE_DIFFRACTION
    return SUCCESS, max(a_ref, 0.0), mode, warnings


# --------------------------------------------------------------------------- #
# Variability [Alg §5; ITM: avar]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy", inline="always")
def _curve(c1, c2, x1, x2, x3, d_e):
    """Climate curve c(d_e) = (c1 + c2/(1 + ((d_e-x2)/x3)^2)) (d_e/x1)^2/(1 + (d_e/x1)^2) [Alg §5]."""
    r = (d_e / x1) ** 2
    return (c1 + c2 / (1.0 + ((d_e - x2) / x3) ** 2)) * r / (1.0 + r)


@njit(cache=True, error_model="numpy")
def _variability(a_ref, d, he_tx, he_rx, dh, wn, climate, mdvar, z_t, z_l, z_s,
                 d_ex_f, g_m, g_p):
    """Quantile of attenuation below free space A (dB) [Alg §5; ITM: avar].

    z_t, z_l, z_s: standard-normal deviates of time, location and situation
    (Q^-1 of the fractions).  mdvar: 0 single-message, 1 accidental
    (individual), 2 mobile, 3 broadcast; +10 removes location variability,
    +20 removes (direct) situation variability.  d_ex_f = (575.7e12/k)^(1/3)
    (m), g_m, g_p: frequency-only terms from :func:`_prepare`.
    Returns (A, warnings).
    """
    warnings = 0
    ic = climate - 1
    kdv = mdvar
    no_situation = kdv >= 20
    if no_situation:
        kdv -= 20
    no_location = kdv >= 10
    if no_location:
        kdv -= 10

    # effective distance d_e                                          [Alg §5]
    # 18e6 = 2 a_9000 with a_9000 = 9000 km                         [Alg 5.3]
    d_ex = math.sqrt(18e6 * he_tx) + math.sqrt(18e6 * he_rx) + d_ex_f
    if d < d_ex:
        d_e = 130e3 * d / d_ex
    else:
        d_e = 130e3 + d - d_ex

    v_med = _curve(_CV1[ic], _CV2[ic], _YV1[ic], _YV2[ic], _YV3[ic], d_e)
    sg_tm = _curve(_CSM1[ic], _CSM2[ic], _YSM1[ic], _YSM2[ic], _YSM3[ic], d_e) * g_m
    sg_tp = _curve(_CSP1[ic], _CSP2[ic], _YSP1[ic], _YSP2[ic], _YSP3[ic], d_e) * g_p
    sg_td = sg_tp * _CSD1[ic]
    tg_td = (sg_tp - sg_td) * _ZD[ic]

    if no_location:
        sg_l = 0.0
    else:
        q = _delta_h_d(d, dh) * wn
        sg_l = 10.0 * q / (q + 13.0)
    if no_situation:
        vs0 = 0.0
    else:
        vs0 = (5.0 + 3.0 * math.exp(-d_e / 100e3)) ** 2

    zt = z_t
    zl = z_l
    zc = z_s
    if kdv == 0:          # single-message: all three combined into one deviate
        zt = zc
        zl = zc
    elif kdv == 1:        # accidental / individual
        zl = zc
    elif kdv == 2:        # mobile
        zl = zt
    if abs(zt) > 3.1 or abs(zl) > 3.1 or abs(zc) > 3.1:
        warnings |= WARN__EXTREME_VARIABILITIES

    if zt < 0.0:
        sg_t = sg_tm
    elif zt <= _ZD[ic]:
        sg_t = sg_tp
    else:
        sg_t = sg_td + tg_td / zt
    vs = vs0 + (sg_t * zt) ** 2 / (7.8 + zc * zc) + (sg_l * zl) ** 2 / (24.0 + zc * zc)

    if kdv == 0:
        y_r = 0.0
        sg_c = math.sqrt(sg_t * sg_t + sg_l * sg_l + vs)
    elif kdv == 1:
        y_r = sg_t * zt
        sg_c = math.sqrt(sg_l * sg_l + vs)
    elif kdv == 2:
        y_r = math.sqrt(sg_t * sg_t + sg_l * sg_l) * zt
        sg_c = math.sqrt(vs)
    else:
        y_r = sg_t * zt + sg_l * zl
        sg_c = math.sqrt(vs)

    a = a_ref - v_med - y_r - sg_c * zc
    if a < 0.0:
        a = a * (29.0 - a) / (29.0 - 10.0 * a)
    return a, warnings


# --------------------------------------------------------------------------- #
# Point-to-point driver [ITM: qlrps + qlrpfl + lrprop + avar]
# --------------------------------------------------------------------------- #
@njit(cache=True, error_model="numpy")
def _prepare(climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_frac, location_frac,
             situation_frac):
    """Link-independent quantities, computed once per batch [Alg §3, §5].

    Returns the tuple (climate, n_0, f_mhz, zg, mdvar, z_t, z_l, z_s, warnings,
    a_fs_f, d_ex_f, g_m, g_p): complex surface transfer impedance Z_g
    (horizontal: sqrt(eps_r' - 1), vertical: that / eps_r', with eps_r' =
    epsilon + i 18000 sigma / f), the standard-normal deviates of the three
    fractions, the frequency warning bit, a_fs_f = 32.45 + 20 log10 f (dB),
    d_ex_f = (575.7e12 / k)^(1/3) (m) and the time-variability frequency
    gains g-(f), g+(f).
    """
    warnings = 0
    if f_mhz < 40.0 or f_mhz > 10000.0:
        warnings |= WARN__FREQUENCY
    ep_r = complex(epsilon, 18000.0 * sigma / f_mhz)
    zg = cmath.sqrt(ep_r - 1.0)
    if pol == 1:
        zg = zg / ep_r
    wn = f_mhz * WAVE_NUMBER_PER_MHZ
    ic = climate - 1
    q = math.log(0.133 * wn)
    g_m = _CFM1[ic] + _CFM2[ic] / ((_CFM3[ic] * q) ** 2 + 1.0)
    g_p = _CFP1[ic] + _CFP2[ic] / ((_CFP3[ic] * q) ** 2 + 1.0)
    return (climate, n_0, f_mhz, zg, mdvar, _inverse_ccdf(time_frac),
            _inverse_ccdf(location_frac), _inverse_ccdf(situation_frac), warnings,
            32.45 + 20.0 * math.log10(f_mhz), (575.7e12 / wn) ** THIRD, g_m, g_p)


@njit(cache=True, error_model="numpy")
def _link_core(z, n_int, step, h_tx, h_rx, prep, work):
    """One link given the :func:`_prepare` tuple; see :func:`itm_p2p_link`."""
    climate, n_0, f_mhz, zg, mdvar, z_t, z_l, z_s, warnings, a_fs_f, d_ex_f, g_m, g_p = prep
    if h_tx < 1.0 or h_tx > 1000.0:
        warnings |= WARN__TX_TERMINAL_HEIGHT
    if h_rx < 1.0 or h_rx > 1000.0:
        warnings |= WARN__RX_TERMINAL_HEIGHT

    # mean terrain height h_sys over the middle 80 % of the profile -> N_s
    # [Alg §3]; the same pass sums the rest so a NaN/inf anywhere is caught.
    p10 = int(0.1 * n_int)
    lo = p10
    hi = n_int - p10                    # inclusive
    s0 = 0.0
    s1 = 0.0
    s2 = 0.0
    s3 = 0.0
    i = lo
    while i + 3 <= hi:
        s0 += z[i]
        s1 += z[i + 1]
        s2 += z[i + 2]
        s3 += z[i + 3]
        i += 4
    while i <= hi:
        s0 += z[i]
        i += 1
    h_sys = ((s0 + s1) + (s2 + s3)) / (hi - lo + 1)
    edges = 0.0
    for i in range(lo):
        edges += z[i]
    for i in range(hi + 1, n_int + 1):
        edges += z[i]
    if not math.isfinite(h_sys + edges):
        return (ERROR__NONFINITE_PROFILE, math.nan, warnings, 0, math.nan, math.nan, math.nan,
                math.nan, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                math.nan)
    if h_sys == 0.0:
        n_s = n_0
    else:
        n_s = n_0 * math.exp(-h_sys / Z_1)
    gamma_e = GAMMA_A * (1.0 - 0.04665 * math.exp(n_s / N_1))

    d, dh, th_tx, th_rx, dl_tx, dl_rx, he_tx, he_rx = _quick_pfl(
        z, n_int, step, h_tx, h_rx, gamma_e, work)

    rc, a_ref, mode, w2 = _reference_attenuation(
        d, h_tx, h_rx, he_tx, he_rx, dl_tx, dl_rx, th_tx, th_rx, dh, gamma_e, n_s, f_mhz, zg)
    warnings |= w2
    a_fs = a_fs_f + 20.0 * math.log10(d / 1000.0)       # free space [NTIA FreeSpaceLoss]
    if rc != SUCCESS:
        return (rc, math.nan, warnings, 0, d / 1000.0, a_fs, math.nan, dh, n_s,
                th_tx, th_rx, dl_tx, dl_rx, he_tx, he_rx)

    a_var, w3 = _variability(a_ref, d, he_tx, he_rx, dh, f_mhz * WAVE_NUMBER_PER_MHZ, climate,
                             mdvar, z_t, z_l, z_s, d_ex_f, g_m, g_p)
    warnings |= w3
    rc = SUCCESS_WITH_WARNINGS if warnings != 0 else SUCCESS
    return (rc, a_var + a_fs, warnings, mode, d / 1000.0, a_fs, a_ref, dh, n_s,
            th_tx, th_rx, dl_tx, dl_rx, he_tx, he_rx)


@njit(cache=True, error_model="numpy")
def itm_p2p_link(z, n_int, step, h_tx, h_rx, climate, n_0, f_mhz, pol, epsilon, sigma,
                 mdvar, time_frac, location_frac, situation_frac, work):
    """ITM point-to-point basic transmission loss for one link (NTIA ITM_P2P_TLS_Ex).

    z: (>= n_int + 1,) float64 elevations (m), TX first; n_int intervals of
    ``step`` m; h_tx, h_rx structural heights (m); climate 1..7; n_0 (N-units);
    f_mhz (MHz); pol 0/1; epsilon (relative permittivity); sigma (S/m); mdvar;
    time/location/situation as fractions in (0, 1); work (>= WORK_SIZE,)
    float64 scratch.  Input ranges must already be validated; only NTIA's
    derived-quantity errors (and non-finite elevations) are detected here.

    Returns a 15-tuple (rc, loss_db, warnings, mode, d_km, a_fs_db, a_ref_db,
    delta_h_m, n_s, theta_tx, theta_rx, d_hzn_tx, d_hzn_rx, h_e_tx, h_e_rx);
    rc is 0/1 on success, else an NTIA error code (or ERROR__NONFINITE_PROFILE).
    """
    prep = _prepare(climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_frac,
                    location_frac, situation_frac)
    return _link_core(z, n_int, step, h_tx, h_rx, prep, work)


@njit(cache=True, error_model="numpy")
def itm_p2p_batch_serial(elev, n_points, step, h_tx, h_rx, climate, n_0, f_mhz, pol,
                         epsilon, sigma, mdvar, time_frac, location_frac, situation_frac,
                         out_loss, out_warn, out_mode, out_rc):
    """Loop of :func:`itm_p2p_link` over links (single thread).

    elev: (n_links, max_points) float64 C-contiguous, row k's first
    n_points[k] values used; n_points (n_links,) int64; step, h_tx, h_rx:
    (n_links,) float64.  Results go to out_loss (n_links,) float64 dB,
    out_warn (n_links,) int64, out_mode (n_links,) int8, out_rc (n_links,) int64.
    """
    prep = _prepare(climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_frac,
                    location_frac, situation_frac)
    work = np.empty(WORK_SIZE)
    for k in range(elev.shape[0]):
        r = _link_core(elev[k], n_points[k] - 1, step[k], h_tx[k], h_rx[k], prep, work)
        out_rc[k] = r[0]
        out_loss[k] = r[1]
        out_warn[k] = r[2]
        out_mode[k] = r[3]


@njit(cache=True, error_model="numpy", parallel=True)
def itm_p2p_batch_parallel(elev, n_points, step, h_tx, h_rx, climate, n_0, f_mhz, pol,
                           epsilon, sigma, mdvar, time_frac, location_frac, situation_frac,
                           out_loss, out_warn, out_mode, out_rc):
    """Multi-threaded (numba prange) variant of :func:`itm_p2p_batch_serial`.

    Links are split into contiguous chunks, one scratch buffer per chunk;
    results are identical to the serial kernel.
    """
    prep = _prepare(climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_frac,
                    location_frac, situation_frac)
    n = elev.shape[0]
    n_chunks = min(n, 64)
    for c in prange(n_chunks):
        work = np.empty(WORK_SIZE)
        lo = (n * c) // n_chunks
        hi = (n * (c + 1)) // n_chunks
        for k in range(lo, hi):
            r = _link_core(elev[k], n_points[k] - 1, step[k], h_tx[k], h_rx[k], prep, work)
            out_rc[k] = r[0]
            out_loss[k] = r[1]
            out_warn[k] = r[2]
            out_mode[k] = r[3]
