"""Longley-Rice Irregular Terrain Model (ITM), point-to-point mode.

Public API of skyrelay's ITM implementation, written from G. A. Hufford,
"The ITS Irregular Terrain Model, version 1.2.2: the Algorithm" and NTIA's
ITM 1.3/1.4 documentation; it reproduces NTIA's ``ITM_P2P_TLS_Ex`` (C++ v1.4)
to ~1e-6 dB on the reference vectors in ``tests/data/itm``.  The numerical
kernels (numba) live in :mod:`envs.radio._itm_kernel`.

Units: heights / distances m (``d_km`` km), frequency MHz, conductivity S/m,
refractivity N-units, angles rad, losses dB.  Percentages are in (0, 100).

Terrain profiles use NTIA's PFL layout ``[n_intervals, step_m, z_0, ..., z_n]``
(``n_intervals + 1`` elevations in m above datum, from TX to RX).  ITM is not
reciprocal for rough terrain: the profile direction matters (it decides which
foreground is fitted for each terminal and the horizon search order), so swap
heights *and* reverse the profile to evaluate the reverse link.

Variability (``mdvar``), NTIA's four modes:

* 0 single-message mode: time, location and situation folded into one deviate
  (``situation_pct`` is used for all three),
* 1 accidental (individual) mode: location deviate = situation deviate,
* 2 mobile mode: location deviate = time deviate,
* 3 broadcast mode: the three deviates are independent,

plus 10 to eliminate location variability and plus 20 to eliminate direct
situation variability (e.g. 12 = mobile, no location variability).

Errors and warnings follow NTIA: out-of-range inputs raise
:class:`ITMInputError` carrying NTIA's return code; conditions NTIA only warns
about come back as bits in ``warnings`` (never raised, never dropped).  For
short UAV hops note: paths under 1 km set 0x0040, and d < |h_e,tx - h_e,rx|/0.2
(a steep hop, e.g. 300 m apart with 100 m height difference) sets 0x0020;
both are warnings, the loss is still computed.  Bit 0x8000 is skyrelay's own
(see :data:`WARNING_FLAGS`): it is set only where NTIA would return NaN.

The kernels are compiled by numba on first use and cached on disk
(``__pycache__``, or ``NUMBA_CACHE_DIR``). :func:`itm_p2p_batch` is the batch
path (one compiled loop over links, optional ``prange``); :func:`itm_p2p`
validates its inputs in Python on every call.
"""

from __future__ import annotations

import cmath
import math
import numbers
from dataclasses import dataclass
from functools import lru_cache
from typing import Sequence

import numpy as np

from envs.radio import _itm_kernel as _k
from envs.radio._itm_kernel import (  # the codes are defined once, in the kernel
    SUCCESS,
    SUCCESS_WITH_WARNINGS,
    ERROR__TX_TERMINAL_HEIGHT,
    ERROR__RX_TERMINAL_HEIGHT,
    ERROR__INVALID_RADIO_CLIMATE,
    ERROR__INVALID_TIME,
    ERROR__INVALID_LOCATION,
    ERROR__INVALID_SITUATION,
    ERROR__REFRACTIVITY,
    ERROR__FREQUENCY,
    ERROR__POLARIZATION,
    ERROR__EPSILON,
    ERROR__SIGMA,
    ERROR__GROUND_IMPEDANCE,
    ERROR__MDVAR,
    ERROR__EFFECTIVE_EARTH,
    ERROR__PATH_DISTANCE,
    ERROR__SURFACE_REFRACTIVITY_SMALL,
    ERROR__SURFACE_REFRACTIVITY_LARGE,
    ERROR__TERRAIN_PROFILE,
)

__all__ = [
    "ITMInputError",
    "ITMParams",
    "ITMResult",
    "ITMBatchResult",
    "itm_p2p",
    "itm_p2p_batch",
    "PreparedITM",
    "make_pfl",
    "describe_warnings",
    "WARNING_FLAGS",
    "WARNING_NAMES",
    "ERROR_CODES",
    "CLIMATES",
    "VALID_MDVAR",
    "MDVAR_MODES",
]

# --------------------------------------------------------------------------- #
# NTIA valid ranges (ValidateInputs / README of NTIA ITM 1.4)
# --------------------------------------------------------------------------- #
H_MIN_M = 0.5                  #: terminal structural height, error below (m)
H_MAX_M = 3000.0               #: error above (m)
H_WARN_MIN_M = 1.0             #: warning (0x0001/0x0002) below (m)
H_WARN_MAX_M = 1000.0          #: warning above (m)
F_MIN_MHZ = 20.0               #: frequency, error below (MHz)
F_MAX_MHZ = 20000.0            #: error above (MHz)
F_WARN_MIN_MHZ = 40.0          #: warning (0x0004) below (MHz)
F_WARN_MAX_MHZ = 10000.0       #: warning above (MHz)
N_0_MIN = 250.0                #: sea-level refractivity N_0 (N-units)
N_0_MAX = 400.0
N_S_MIN = 150.0                #: surface refractivity N_s, error below (N-units)
N_S_WARN_MIN = 250.0           #: warning (0x4000) below
N_S_MAX = 400.0                #: error above
EPSILON_MIN = 1.0              #: relative permittivity, error below
SIGMA_MIN_EXCLUSIVE = 0.0      #: conductivity must be > this (S/m)
PCT_MIN_EXCLUSIVE = 0.0        #: time/location/situation: 0 < x < 100 (%)
PCT_MAX_EXCLUSIVE = 100.0
PATH_WARN_MIN_M = 1e3          #: warning 0x0040 below (m)
PATH_WARN_MAX_1_M = 1000e3     #: warning 0x0008 above (m)
PATH_WARN_MAX_2_M = 2000e3     #: warning 0x0010 above (m)
HORIZON_ANGLE_WARN_RAD = 0.2   #: warnings 0x0080/0x0100 above |theta_hzn| (rad)
Z_EXTREME = 3.1                #: warning 0x2000 if |standard-normal deviate| > this

CLIMATES: dict[int, str] = {
    1: "equatorial",
    2: "continental subtropical",
    3: "maritime subtropical",
    4: "desert",
    5: "continental temperate",
    6: "maritime temperate over land",
    7: "maritime temperate over sea",
}
POL_HORIZONTAL = 0
POL_VERTICAL = 1

MDVAR_SINGLE_MESSAGE = 0
MDVAR_ACCIDENTAL = 1           # a.k.a. individual mode
MDVAR_MOBILE = 2
MDVAR_BROADCAST = 3
MDVAR_NO_LOCATION = 10         # add: eliminate location variability
MDVAR_NO_SITUATION = 20        # add: eliminate direct situation variability
MDVAR_MODES: dict[int, str] = {
    0: "single-message mode",
    1: "accidental (individual) mode",
    2: "mobile mode",
    3: "broadcast mode",
}
VALID_MDVAR: frozenset[int] = frozenset(b + a for b in (0, 10, 20, 30) for a in range(4))

MODE_LINE_OF_SIGHT = _k.MODE_LINE_OF_SIGHT
MODE_DIFFRACTION = _k.MODE_DIFFRACTION
MODE_TROPOSCATTER = _k.MODE_TROPOSCATTER

# --------------------------------------------------------------------------- #
# Return codes (NTIA ERRORS_AND_WARNINGS.md)
# --------------------------------------------------------------------------- #
# (defined in envs.radio._itm_kernel, imported above)

ERROR_CODES: dict[int, str] = {
    ERROR__TX_TERMINAL_HEIGHT: "TX terminal height is out of range",
    ERROR__RX_TERMINAL_HEIGHT: "RX terminal height is out of range",
    ERROR__INVALID_RADIO_CLIMATE: "Invalid value for radio climate",
    ERROR__INVALID_TIME: "Time percentage is out of range",
    ERROR__INVALID_LOCATION: "Location percentage is out of range",
    ERROR__INVALID_SITUATION: "Situation percentage is out of range",
    ERROR__REFRACTIVITY: "Refractivity is out of range",
    ERROR__FREQUENCY: "Frequency is out of range",
    ERROR__POLARIZATION: "Invalid value for polarization",
    ERROR__EPSILON: "Epsilon is out of range",
    ERROR__SIGMA: "Sigma is out of range",
    ERROR__GROUND_IMPEDANCE: "The imaginary portion of the complex impedance is larger than the real portion",
    ERROR__MDVAR: "Invalid value for mode of variability",
    ERROR__EFFECTIVE_EARTH: "Internally computed effective earth radius is invalid",
    ERROR__PATH_DISTANCE: "Path distance is out of range",
    ERROR__SURFACE_REFRACTIVITY_SMALL: "Internally computed surface refractivity value is too small",
    ERROR__SURFACE_REFRACTIVITY_LARGE: "Internally computed surface refractivity value is too large",
    ERROR__TERRAIN_PROFILE: "Malformed terrain profile (skyrelay extension, not an NTIA code)",
}

# --------------------------------------------------------------------------- #
# Warning flags (NTIA ERRORS_AND_WARNINGS.md)
# --------------------------------------------------------------------------- #
WARNING_NAMES: dict[int, str] = {getattr(_k, name): name for name in (
    "WARN__TX_TERMINAL_HEIGHT",
    "WARN__RX_TERMINAL_HEIGHT",
    "WARN__FREQUENCY",
    "WARN__PATH_DISTANCE_TOO_BIG_1",
    "WARN__PATH_DISTANCE_TOO_BIG_2",
    "WARN__PATH_DISTANCE_TOO_SMALL_1",
    "WARN__PATH_DISTANCE_TOO_SMALL_2",
    "WARN__TX_HORIZON_ANGLE",
    "WARN__RX_HORIZON_ANGLE",
    "WARN__TX_HORIZON_DISTANCE_1",
    "WARN__RX_HORIZON_DISTANCE_1",
    "WARN__TX_HORIZON_DISTANCE_2",
    "WARN__RX_HORIZON_DISTANCE_2",
    "WARN__EXTREME_VARIABILITIES",
    "WARN__SURFACE_REFRACTIVITY",
    "WARN__ROUNDED_EARTH_UNDEFINED",
)}
WARNING_FLAGS: dict[int, str] = {
    _k.WARN__TX_TERMINAL_HEIGHT: "TX terminal height is near its limits (outside 1..1000 m)",
    _k.WARN__RX_TERMINAL_HEIGHT: "RX terminal height is near its limits (outside 1..1000 m)",
    _k.WARN__FREQUENCY: "Frequency is near its limits (outside 40..10000 MHz)",
    _k.WARN__PATH_DISTANCE_TOO_BIG_1: "Path distance is near its upper limit (> 1000 km)",
    _k.WARN__PATH_DISTANCE_TOO_BIG_2: "Path distance is large (> 2000 km) - care must be taken with result",
    _k.WARN__PATH_DISTANCE_TOO_SMALL_1: "Path distance is near its lower limit (d < |h_e,tx - h_e,rx| / 0.2, steep path)",
    _k.WARN__PATH_DISTANCE_TOO_SMALL_2: "Path distance is small (< 1 km) - care must be taken with result",
    _k.WARN__TX_HORIZON_ANGLE: "TX horizon angle is large (> 0.2 rad) - small angle approximations could break down",
    _k.WARN__RX_HORIZON_ANGLE: "RX horizon angle is large (> 0.2 rad) - small angle approximations could break down",
    _k.WARN__TX_HORIZON_DISTANCE_1: "TX horizon distance is less than 1/10 of the smooth earth horizon distance",
    _k.WARN__RX_HORIZON_DISTANCE_1: "RX horizon distance is less than 1/10 of the smooth earth horizon distance",
    _k.WARN__TX_HORIZON_DISTANCE_2: "TX horizon distance is greater than 3 times the smooth earth horizon distance",
    _k.WARN__RX_HORIZON_DISTANCE_2: "RX horizon distance is greater than 3 times the smooth earth horizon distance",
    _k.WARN__EXTREME_VARIABILITIES: "One of the variabilities is far in the tail of its distribution (|z| > 3.1)",
    _k.WARN__SURFACE_REFRACTIVITY: "Surface refractivity N_s is small (< 250 N-units) - care must be taken with result",
    _k.WARN__ROUNDED_EARTH_UNDEFINED: ("skyrelay extension, not an NTIA bit: Vogler rounded-earth term undefined "
                                       "(x_0 <= 0, where NTIA returns NaN); diffraction loss uses its knife-edge limit"),
}
#: the warning bits NTIA's ITM 1.4 defines (0x0001..0x4000)
NTIA_WARNING_MASK = 0x7FFF
#: skyrelay's extra bit (never set where NTIA returns a finite value)
WARN__ROUNDED_EARTH_UNDEFINED = _k.WARN__ROUNDED_EARTH_UNDEFINED


def describe_warnings(flags: int) -> list[str]:
    """Human-readable list for an ITM warning bit field.

    Each entry is ``"0x0040 WARN__PATH_DISTANCE_TOO_SMALL_2: Path distance is
    small ..."``; unknown bits are reported as ``"0x.... unknown warning bit"``.
    Returns an empty list for 0.
    """
    flags = int(flags)
    if flags < 0:
        raise ValueError(f"warning flags must be >= 0, got {flags}")
    out: list[str] = []
    bit = 1
    while bit <= flags:
        if flags & bit:
            if bit in WARNING_FLAGS:
                out.append(f"0x{bit:04X} {WARNING_NAMES[bit]}: {WARNING_FLAGS[bit]}")
            else:
                out.append(f"0x{bit:04X} unknown warning bit")
        bit <<= 1
    return out


# --------------------------------------------------------------------------- #
# Errors and validation
# --------------------------------------------------------------------------- #
class ITMInputError(ValueError):
    """Invalid ITM input.

    Attributes: ``parameter`` (name of the offending argument, e.g.
    ``"f_mhz"`` or ``"h_tx_m[17]"``), ``value`` and ``code`` (NTIA return
    code, e.g. 1009 for frequency; 1900 = skyrelay's malformed-profile code).
    """

    def __init__(self, parameter: str, value: object, valid: str, code: int) -> None:
        self.parameter = parameter
        self.value = value
        self.code = int(code)
        self.valid = valid
        desc = ERROR_CODES.get(self.code, "invalid input")
        super().__init__(f"{parameter}={value!r} is invalid: {valid} "
                         f"[ITM error {self.code}: {desc}]")


def _real(name: str, value: object, code: int) -> float:
    """Convert to a finite float or raise ITMInputError naming ``name``."""
    if type(value) is float and value - value == 0.0:      # fast path: finite float
        return value
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ITMInputError(name, value, "must be a real number", code)
    v = float(value)
    if not math.isfinite(v):
        raise ITMInputError(name, value, "must be finite", code)
    return v


def _integer(name: str, value: object, code: int, valid: str) -> int:
    """Convert an integral number (int, numpy int or integral float) to int."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ITMInputError(name, value, valid, code)
    v = float(value)
    if not math.isfinite(v) or v != math.floor(v):
        raise ITMInputError(name, value, valid, code)
    return int(v)


def _check_height(name: str, value: object, code: int) -> float:
    h = _real(name, value, code)
    if h < H_MIN_M or h > H_MAX_M:
        raise ITMInputError(name, value, f"must be in [{H_MIN_M}, {H_MAX_M}] m", code)
    return h


def _validated_params(climate: object, n_0: object, f_mhz: object, pol: object,
                      epsilon: object, sigma: object, mdvar: object, time_pct: object,
                      location_pct: object, situation_pct: object) -> tuple:
    """Validate the link-independent inputs in NTIA's order; return them converted.

    Returns (climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_pct,
    location_pct, situation_pct) as (int, float, float, int, float, float,
    int, float, float, float).  Raises :class:`ITMInputError`.  Results for
    hashable arguments are memoised (keyed by value *and* type; errors are
    never cached).
    """
    args = (climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_pct, location_pct,
            situation_pct)
    try:
        return _validated_params_cached(*args)
    except TypeError:                       # unhashable argument: validate uncached
        return _validate_params_uncached(*args)


@lru_cache(maxsize=256, typed=True)
def _validated_params_cached(*args: object) -> tuple:
    return _validate_params_uncached(*args)


def _validate_params_uncached(climate: object, n_0: object, f_mhz: object, pol: object,
                              epsilon: object, sigma: object, mdvar: object, time_pct: object,
                              location_pct: object, situation_pct: object) -> tuple:
    """Body of :func:`_validated_params`."""
    c = _integer("climate", climate, ERROR__INVALID_RADIO_CLIMATE, "must be an integer 1..7")
    if c not in CLIMATES:
        raise ITMInputError("climate", climate, "must be an integer 1..7", ERROR__INVALID_RADIO_CLIMATE)
    n0 = _real("n_0", n_0, ERROR__REFRACTIVITY)
    if n0 < N_0_MIN or n0 > N_0_MAX:
        raise ITMInputError("n_0", n_0, f"must be in [{N_0_MIN}, {N_0_MAX}] N-units", ERROR__REFRACTIVITY)
    f = _real("f_mhz", f_mhz, ERROR__FREQUENCY)
    if f < F_MIN_MHZ or f > F_MAX_MHZ:
        raise ITMInputError("f_mhz", f_mhz, f"must be in [{F_MIN_MHZ}, {F_MAX_MHZ}] MHz", ERROR__FREQUENCY)
    p = _integer("pol", pol, ERROR__POLARIZATION, "must be 0 (horizontal) or 1 (vertical)")
    if p not in (POL_HORIZONTAL, POL_VERTICAL):
        raise ITMInputError("pol", pol, "must be 0 (horizontal) or 1 (vertical)", ERROR__POLARIZATION)
    eps = _real("epsilon", epsilon, ERROR__EPSILON)
    if eps < EPSILON_MIN:
        raise ITMInputError("epsilon", epsilon, f"must be >= {EPSILON_MIN}", ERROR__EPSILON)
    sig = _real("sigma", sigma, ERROR__SIGMA)
    if sig <= SIGMA_MIN_EXCLUSIVE:
        raise ITMInputError("sigma", sigma, "must be > 0 S/m", ERROR__SIGMA)
    mv_valid = "must be one of 0..3, 10..13, 20..23, 30..33"
    mv = _integer("mdvar", mdvar, ERROR__MDVAR, mv_valid)
    if mv not in VALID_MDVAR:
        raise ITMInputError("mdvar", mdvar, mv_valid, ERROR__MDVAR)
    pcts = []
    for name, value, code in (("situation_pct", situation_pct, ERROR__INVALID_SITUATION),
                              ("time_pct", time_pct, ERROR__INVALID_TIME),
                              ("location_pct", location_pct, ERROR__INVALID_LOCATION)):
        v = _real(name, value, code)
        if v <= PCT_MIN_EXCLUSIVE or v >= PCT_MAX_EXCLUSIVE:
            raise ITMInputError(name, value, "must satisfy 0 < x < 100 (%)", code)
        pcts.append(v)
    s_pct, t_pct, l_pct = pcts
    # Surface transfer impedance Z_g depends only on these inputs; NTIA rejects
    # Re(Z_g) <= |Im(Z_g)| (happens for epsilon == 1 with horizontal pol.).
    ep_r = complex(eps, 18000.0 * sig / f)
    zg = cmath.sqrt(ep_r - 1.0)
    if p == POL_VERTICAL:
        zg = zg / ep_r
    if zg.real <= abs(zg.imag):
        raise ITMInputError("epsilon", epsilon,
                            f"with sigma={sigma!r}, f_mhz={f_mhz!r}, pol={pol!r} the ground "
                            "impedance has Re(Z_g) <= |Im(Z_g)|", ERROR__GROUND_IMPEDANCE)
    return c, n0, f, p, eps, sig, mv, t_pct, l_pct, s_pct


# --------------------------------------------------------------------------- #
# Parameter and result types
# --------------------------------------------------------------------------- #
@dataclass(frozen=True, slots=True)
class ITMParams:
    """Link-independent ITM settings.

    climate: radio climate 1..7 (see :data:`CLIMATES`); n_0: sea-level surface
    refractivity N_0 (N-units, 250..400); f_mhz: frequency (MHz, 20..20000);
    pol: 0 horizontal / 1 vertical; epsilon: relative permittivity of the
    ground (>= 1); sigma: ground conductivity (S/m, > 0); mdvar: mode of
    variability (:data:`VALID_MDVAR`); time_pct, location_pct, situation_pct:
    quantiles in percent, 0 < x < 100: the returned loss is the value not
    exceeded during time_pct % of the time at location_pct % of locations with
    confidence situation_pct % (so larger percentages give larger losses).
    """

    climate: int
    n_0: float
    f_mhz: float
    pol: int
    epsilon: float
    sigma: float
    mdvar: int
    time_pct: float
    location_pct: float
    situation_pct: float

    def validate(self) -> None:
        """Raise :class:`ITMInputError` (naming the field) if any field is invalid."""
        _validated_params(self.climate, self.n_0, self.f_mhz, self.pol, self.epsilon,
                          self.sigma, self.mdvar, self.time_pct, self.location_pct,
                          self.situation_pct)


@dataclass(frozen=True, slots=True)
class ITMResult:
    """Result of :func:`itm_p2p`.

    loss_db: basic transmission loss (dB) = a_fs_db + variability(a_ref_db);
    warnings: NTIA warning bits (see :func:`describe_warnings`); mode:
    1 line of sight, 2 diffraction, 3 troposcatter; d_km: path length (km);
    a_fs_db: free-space loss (dB); a_ref_db: reference attenuation below free
    space (dB, >= 0); delta_h_m: terrain irregularity Delta_h (m); n_s: surface
    refractivity (N-units); theta_hzn_rad, d_hzn_m, h_e_m: (TX, RX) horizon
    elevation angles (rad), horizon distances (m) and effective heights (m).
    """

    loss_db: float
    warnings: int
    mode: int
    d_km: float
    a_fs_db: float
    a_ref_db: float
    delta_h_m: float
    n_s: float
    theta_hzn_rad: tuple[float, float]
    d_hzn_m: tuple[float, float]
    h_e_m: tuple[float, float]

    @property
    def rc(self) -> int:
        """NTIA return code: 0 success, 1 success with warnings."""
        return SUCCESS_WITH_WARNINGS if self.warnings else SUCCESS


@dataclass(frozen=True, slots=True)
class ITMBatchResult:
    """Result of :func:`itm_p2p_batch`.

    loss_db: (n_links,) float64 basic transmission loss (dB); warnings:
    (n_links,) int64 NTIA warning bits; mode: (n_links,) int8 propagation
    mode (1 LOS, 2 diffraction, 3 troposcatter).
    """

    loss_db: np.ndarray
    warnings: np.ndarray
    mode: np.ndarray


# --------------------------------------------------------------------------- #
# Profiles
# --------------------------------------------------------------------------- #
def make_pfl(elevations_m: Sequence[float] | np.ndarray, step_m: float) -> np.ndarray:
    """Build an NTIA PFL array ``[n_intervals, step_m, z_0..z_n]`` (float64, (n+3,)).

    elevations_m: (n_points,) elevations (m) from TX to RX, n_points >= 2;
    step_m: spacing between points (m, > 0).
    """
    z = np.asarray(elevations_m, dtype=np.float64).ravel()
    out = np.empty(z.size + 2)
    out[0] = z.size - 1
    out[1] = step_m
    out[2:] = z
    _split_pfl(out)         # validate
    return out


def _split_pfl(pfl: object) -> tuple[np.ndarray, int, float]:
    """Validate a PFL profile; return (z (n+1,) float64 C-contiguous, n_intervals, step_m)."""
    try:
        arr = np.asarray(pfl, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ITMInputError("pfl", type(pfl).__name__, f"must be a 1-D sequence of numbers ({exc})",
                            ERROR__TERRAIN_PROFILE) from None
    if arr.ndim != 1 or arr.size < 4:
        raise ITMInputError("pfl", f"array of shape {arr.shape}",
                            "must be 1-D [n_intervals, step_m, z_0, ..., z_n] with n_intervals >= 1",
                            ERROR__TERRAIN_PROFILE)
    n_f = float(arr[0])
    if not math.isfinite(n_f) or n_f != math.floor(n_f) or n_f < 1:
        raise ITMInputError("pfl[0] (n_intervals)", n_f, "must be an integer >= 1",
                            ERROR__TERRAIN_PROFILE)
    n = int(n_f)
    if arr.size != n + 3:
        raise ITMInputError("pfl[0] (n_intervals)", n,
                            f"inconsistent with len(pfl)={arr.size}: a PFL with n_intervals={n} "
                            f"has {n + 1} elevations and length {n + 3}", ERROR__TERRAIN_PROFILE)
    step = float(arr[1])
    if not math.isfinite(step) or step <= 0.0:
        raise ITMInputError("pfl[1] (step_m)", step, "must be finite and > 0 m (path distance > 0)",
                            ERROR__PATH_DISTANCE)
    # non-finite elevations are detected by the kernel (see _raise_nonfinite_pfl)
    return np.ascontiguousarray(arr[2:]), n, step


def _raise_nonfinite_pfl(z: np.ndarray) -> None:
    i = int(np.flatnonzero(~np.isfinite(z))[0])
    raise ITMInputError(f"pfl[{i + 2}] (elevation z_{i})", float(z[i]), "must be finite",
                        ERROR__TERRAIN_PROFILE)


def _raise_kernel_error(rc: int, parameter: str, n_s: float) -> None:
    if rc == ERROR__SURFACE_REFRACTIVITY_SMALL:
        valid = f"mean terrain height gives N_s={n_s:.2f} < {N_S_MIN} N-units (terrain too high)"
    elif rc == ERROR__SURFACE_REFRACTIVITY_LARGE:
        valid = f"mean terrain height gives N_s={n_s:.2f} > {N_S_MAX} N-units"
    elif rc == _k.ERROR__NONFINITE_PROFILE:
        raise ITMInputError(parameter, "non-finite elevation", "elevations must be finite",
                            ERROR__TERRAIN_PROFILE)
    else:
        valid = ERROR_CODES.get(rc, "ITM internal error")
    raise ITMInputError(parameter, "terrain profile", valid, rc)


# --------------------------------------------------------------------------- #
# Point-to-point calls
# --------------------------------------------------------------------------- #
def itm_p2p(pfl: Sequence[float] | np.ndarray, *, h_tx_m: float, h_rx_m: float, climate: int,
            n_0: float, f_mhz: float, pol: int, epsilon: float, sigma: float, mdvar: int,
            time_pct: float, location_pct: float, situation_pct: float) -> ITMResult:
    """ITM point-to-point basic transmission loss (NTIA ``ITM_P2P_TLS_Ex``).

    pfl: NTIA PFL profile ``[n_intervals, step_m, z_0..z_n]`` (list or (n+3,)
    array; z in m above datum, TX -> RX).  h_tx_m, h_rx_m: structural antenna
    heights above ground (m, 0.5..3000).  See :class:`ITMParams` for the others.

    Returns :class:`ITMResult`.  Out-of-range or non-finite inputs raise
    :class:`ITMInputError` (NTIA's error codes); conditions NTIA treats as
    warnings (e.g. path < 1 km, heights outside 1..1000 m) are returned in
    ``warnings`` and never raise.
    """
    h_tx = _check_height("h_tx_m", h_tx_m, ERROR__TX_TERMINAL_HEIGHT)
    h_rx = _check_height("h_rx_m", h_rx_m, ERROR__RX_TERMINAL_HEIGHT)
    c, n0, f, p, eps, sig, mv, t_pct, l_pct, s_pct = _validated_params(
        climate, n_0, f_mhz, pol, epsilon, sigma, mdvar, time_pct, location_pct, situation_pct)
    z, n_int, step = _split_pfl(pfl)
    work = np.empty(_k.WORK_SIZE)
    r = _k.itm_p2p_link(z, n_int, step, h_tx, h_rx, c, n0, f, p, eps, sig, mv,
                        t_pct / 100.0, l_pct / 100.0, s_pct / 100.0, work)
    if r[0] > SUCCESS_WITH_WARNINGS or r[0] < 0:
        if r[0] == _k.ERROR__NONFINITE_PROFILE:
            _raise_nonfinite_pfl(z)
        _raise_kernel_error(int(r[0]), "pfl", r[8])
    return ITMResult(loss_db=r[1], warnings=int(r[2]), mode=int(r[3]), d_km=r[4],
                     a_fs_db=r[5], a_ref_db=r[6], delta_h_m=r[7], n_s=r[8],
                     theta_hzn_rad=(r[9], r[10]), d_hzn_m=(r[11], r[12]),
                     h_e_m=(r[13], r[14]))


def _per_link(name: str, value: object, n_links: int, code: int) -> np.ndarray:
    """Broadcast a scalar or (n_links,) array to (n_links,) finite float64."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ITMInputError(name, type(value).__name__, "must be numeric", code) from None
    if arr.ndim == 0:
        arr = np.full(n_links, float(arr))
    elif arr.shape != (n_links,):
        raise ITMInputError(name, f"array of shape {arr.shape}",
                            f"must be a scalar or have shape ({n_links},)", code)
    bad = ~np.isfinite(arr)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ITMInputError(f"{name}[{i}]", float(arr[i]), "must be finite", code)
    return np.ascontiguousarray(arr)


def itm_p2p_batch(elevations_m: np.ndarray, n_points: np.ndarray, step_m: np.ndarray | float,
                  h_tx_m: np.ndarray | float, h_rx_m: np.ndarray | float, params: ITMParams,
                  *, parallel: bool = False) -> ITMBatchResult:
    """Batched ITM point-to-point loss over many links sharing ``params``.

    elevations_m: (n_links, max_points) float elevations (m), row k holds the
    TX -> RX profile of link k in its first n_points[k] entries (the rest is
    padding and ignored, it may be NaN); n_points: (n_links,) int, 2 ..
    max_points; step_m: point spacing (m), scalar or (n_links,); h_tx_m,
    h_rx_m: structural heights (m), scalar or (n_links,); params: shared
    :class:`ITMParams`.  parallel: use the multi-threaded numba ``prange``
    kernel (numba's thread count, ``numba.set_num_threads``); off by default
    because it only pays on idle cores and oversubscribes CPUs when several
    environment processes run at once.

    Inputs are validated once, vectorised; a non-finite elevation or an
    internal NTIA error (N_s out of range) raises :class:`ITMInputError`
    naming the link.  Returns :class:`ITMBatchResult`; each entry equals
    ``itm_p2p`` on the same link bit for bit.
    """
    c, n0, f, p, eps, sig, mv, t_pct, l_pct, s_pct = _validated_params(
        params.climate, params.n_0, params.f_mhz, params.pol, params.epsilon, params.sigma,
        params.mdvar, params.time_pct, params.location_pct, params.situation_pct)
    try:
        elev = np.ascontiguousarray(elevations_m, dtype=np.float64)
    except (TypeError, ValueError):
        raise ITMInputError("elevations_m", type(elevations_m).__name__, "must be numeric",
                            ERROR__TERRAIN_PROFILE) from None
    if elev.ndim != 2:
        raise ITMInputError("elevations_m", f"array of shape {elev.shape}",
                            "must be 2-D (n_links, max_points)", ERROR__TERRAIN_PROFILE)
    n_links, max_points = elev.shape
    npts = np.asarray(n_points)
    if npts.shape != (n_links,):
        raise ITMInputError("n_points", f"array of shape {npts.shape}",
                            f"must have shape ({n_links},)", ERROR__TERRAIN_PROFILE)
    if npts.dtype.kind not in "iu":
        if npts.dtype.kind != "f" or not np.all(np.isfinite(npts)) or np.any(npts != np.floor(npts)):
            raise ITMInputError("n_points", npts.dtype.name, "must be integers", ERROR__TERRAIN_PROFILE)
    npts = np.ascontiguousarray(npts, dtype=np.int64)
    bad = (npts < 2) | (npts > max_points)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ITMInputError(f"n_points[{i}]", int(npts[i]), f"must be in [2, {max_points}]",
                            ERROR__TERRAIN_PROFILE)
    step = _per_link("step_m", step_m, n_links, ERROR__PATH_DISTANCE)
    bad = step <= 0.0
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise ITMInputError(f"step_m[{i}]", float(step[i]), "must be > 0 m (path distance > 0)",
                            ERROR__PATH_DISTANCE)
    h_tx = _per_link("h_tx_m", h_tx_m, n_links, ERROR__TX_TERMINAL_HEIGHT)
    h_rx = _per_link("h_rx_m", h_rx_m, n_links, ERROR__RX_TERMINAL_HEIGHT)
    for name, h, code in (("h_tx_m", h_tx, ERROR__TX_TERMINAL_HEIGHT),
                          ("h_rx_m", h_rx, ERROR__RX_TERMINAL_HEIGHT)):
        bad = (h < H_MIN_M) | (h > H_MAX_M)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            raise ITMInputError(f"{name}[{i}]", float(h[i]), f"must be in [{H_MIN_M}, {H_MAX_M}] m", code)

    return _run_batch_kernel(elev, npts, step, h_tx, h_rx,
                             (c, n0, f, p, eps, sig, mv, t_pct, l_pct, s_pct), parallel)


def _run_batch_kernel(elev: np.ndarray, npts: np.ndarray, step: np.ndarray, h_tx: np.ndarray,
                      h_rx: np.ndarray, args: tuple, parallel: bool) -> ITMBatchResult:
    """Run the compiled batch kernel on checked arrays; raise on a link NTIA's code rejects."""
    c, n0, f, p, eps, sig, mv, t_pct, l_pct, s_pct = args
    n_links = elev.shape[0]
    loss = np.empty(n_links)
    warn = np.empty(n_links, dtype=np.int64)
    mode = np.empty(n_links, dtype=np.int8)
    rc = np.empty(n_links, dtype=np.int64)
    kernel = _k.itm_p2p_batch_parallel if parallel else _k.itm_p2p_batch_serial
    if n_links:
        kernel(elev, npts, step, h_tx, h_rx, c, n0, f, p, eps, sig, mv,
               t_pct / 100.0, l_pct / 100.0, s_pct / 100.0, loss, warn, mode, rc)
        bad = (rc < 0) | (rc > SUCCESS_WITH_WARNINGS)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            r = _k.itm_p2p_link(elev[i], int(npts[i]) - 1, float(step[i]), float(h_tx[i]),
                                float(h_rx[i]), c, n0, f, p, eps, sig, mv, t_pct / 100.0,
                                l_pct / 100.0, s_pct / 100.0, np.empty(_k.WORK_SIZE))
            _raise_kernel_error(int(rc[i]), f"elevations_m[{i}]", r[8])
    return ITMBatchResult(loss_db=loss, warnings=warn, mode=mode)


class PreparedITM:
    """ITM settings validated once, for a hot path whose link arrays are valid by construction.

    :meth:`run` is :func:`itm_p2p_batch` without the per-call input checks (about two thirds of
    the cost of a call for a handful of links). The caller guarantees: ``elevations_m`` a
    C-contiguous float64 ``(n_links, max_points)`` array, finite up to ``n_points[k]``;
    ``n_points`` int64 in ``[2, max_points]``; ``step_m``, ``h_tx_m``, ``h_rx_m`` float64
    ``(n_links,)`` with ``step_m > 0`` and heights in ``[H_MIN_M, H_MAX_M]``. Errors that only the
    model can detect (N_s out of range) still raise :class:`ITMInputError` naming the link. Use
    :func:`itm_p2p_batch` for anything else.
    """

    def __init__(self, params: ITMParams, *, parallel: bool = False) -> None:
        self.params = params
        self.parallel = bool(parallel)
        self._args = _validated_params(
            params.climate, params.n_0, params.f_mhz, params.pol, params.epsilon, params.sigma,
            params.mdvar, params.time_pct, params.location_pct, params.situation_pct)

    def run(self, elevations_m: np.ndarray, n_points: np.ndarray, step_m: np.ndarray,
            h_tx_m: np.ndarray, h_rx_m: np.ndarray) -> ITMBatchResult:
        """Losses of the links (see the class docstring for the contract on the inputs)."""
        return _run_batch_kernel(elevations_m, n_points, step_m, h_tx_m, h_rx_m, self._args, self.parallel)
