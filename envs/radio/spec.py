"""The radio settings a scenario carries (Table V and the ITM inputs), validated once.

The ITM ranges checked here are those of :mod:`envs.radio.itm` (one definition).
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from envs.core.spec import SpecModel
from envs.radio import itm

__all__ = ["NodeRadio", "ITMSettings", "RadioSpec"]


class NodeRadio(SpecModel):
    """One node's radio (Table V): transmit power T (dBm), gains G^T, G^R (dBi), noise figure N^F (dB)."""

    tx_power_dbm: float = Field(ge=-30.0, le=60.0)
    gain_tx_dbi: float = Field(ge=-20.0, le=40.0)
    gain_rx_dbi: float = Field(ge=-20.0, le=40.0)
    noise_figure_db: float = Field(ge=0.0, le=30.0)


class ITMSettings(SpecModel):
    """Longley-Rice ITM settings (point-to-point mode), in ITM's own units and ranges."""

    f_mhz: float
    pol: Literal[0, 1] = 1
    climate: int = 6
    n_0: float = 301.0
    epsilon: float = 15.0
    sigma: float = 0.005
    mdvar: int = 12
    time_pct: float = 50.0
    location_pct: float = 50.0
    situation_pct: float = 50.0

    @model_validator(mode="after")
    def _ranges(self) -> "ITMSettings":
        lo, hi = itm.F_MIN_MHZ, itm.F_MAX_MHZ
        if not lo <= self.f_mhz <= hi:
            raise ValueError(f"radio.itm.f_mhz = {self.f_mhz} is outside ITM's range [{lo}, {hi}] MHz")
        if self.climate not in itm.CLIMATES:
            raise ValueError(f"radio.itm.climate = {self.climate} must be one of {sorted(itm.CLIMATES)}")
        lo, hi = itm.N_0_MIN, itm.N_0_MAX
        if not lo <= self.n_0 <= hi:
            raise ValueError(f"radio.itm.n_0 = {self.n_0} is outside ITM's range [{lo}, {hi}] N-units")
        if self.epsilon < itm.EPSILON_MIN:
            raise ValueError(f"radio.itm.epsilon = {self.epsilon} must be >= {itm.EPSILON_MIN}")
        if self.sigma <= itm.SIGMA_MIN_EXCLUSIVE:
            raise ValueError(f"radio.itm.sigma = {self.sigma} S/m must be > 0")
        if self.mdvar not in itm.VALID_MDVAR:
            raise ValueError(f"radio.itm.mdvar = {self.mdvar} is not one of ITM's values {sorted(itm.VALID_MDVAR)}")
        for name in ("time_pct", "location_pct", "situation_pct"):
            v = getattr(self, name)
            if not itm.PCT_MIN_EXCLUSIVE < v < itm.PCT_MAX_EXCLUSIVE:
                raise ValueError(f"radio.itm.{name} = {v} must lie strictly between 0 and 100 %")
        return self


class RadioSpec(SpecModel):
    """Link budget of eq. (47) and the propagation model.

    ``snr_model``: ``table`` takes ``snr_db`` as given (the paper's 25 dB for 8 Mbit/s in 20 MHz);
    ``shannon`` derives it from the capacity with Shannon-Hartley, ``2^(C/B) - 1``, plus
    ``fade_margin_db``.
    """

    bandwidth_mhz: float = Field(gt=0.0, le=1000.0)
    capacity_mbps: float = Field(gt=0.0)
    snr_model: Literal["table", "shannon"] = "table"
    snr_db: float = 25.0
    fade_margin_db: float = Field(0.0, ge=0.0)
    temperature_k: float = Field(290.0, gt=0.0)
    profile_step_m: float | None = Field(None, gt=0.0)
    itm: ITMSettings
