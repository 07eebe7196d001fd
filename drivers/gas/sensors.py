"""MOS sensor models: ADC voltage -> Rs -> Rs/R0, and the inverse for emulators.

Circuit (docs/hardware.md): the sensing resistance Rs in series with a load resistor RL across
the circuit voltage Vc. With the ADC across RL ("load" wiring, the usual one),
Rs = RL (Vc - Vout) / Vout; with the ADC across the sensor ("sensor" wiring), Rs = RL Vout / (Vc - Vout).

Concentration response (an emulation and rough-calibration model, per sensor):
    Rs / R0 = (1 + C / c_scale) ** (-b)
which is 1 in clean air and tends to the datasheets' power law (C / c_scale) ** (-b) at high C.
b = 0.51 for the TGS2620 (from Rs(300 ppm)/Rs(50 ppm) = 0.4) and 0.648 for the MiCS-5521 (CO fit).
Every sensor differs: R0 comes from calibration in clean air (drivers.gas.calibration).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from swarmd.errors import ConfigError


@dataclass(frozen=True)
class SensorModel:
    name: str
    exponent_b: float  # log-log slope of Rs/R0 against concentration
    r0_typical_ohm: float  # typical clean-air resistance, used until calibrated
    rs_min_ohm: float  # outside [rs_min, rs_max]: open/shorted sensor or dead heater
    rs_max_ohm: float
    r_load_min_ohm: float = 0.0  # smallest safe load resistor (TGS2620: 450 ohm)


MODELS: dict[str, SensorModel] = {
    # TGS2620: Rs(300 ppm ethanol) 1-5 kOhm; clean air several times higher.
    "tgs2620": SensorModel("tgs2620", 0.51, 20e3, 300.0, 500e3, r_load_min_ohm=450.0),
    # MiCS-5521: clean-air R0 100-1000 kOhm (up to 1.5 MOhm on sister parts).
    "mics5521": SensorModel("mics5521", 0.648, 300e3, 5e3, 3e6),
}


def model(name: str, field: str = "model") -> SensorModel:
    try:
        return MODELS[name.lower().replace("-", "")]
    except (KeyError, AttributeError):
        raise ConfigError(field, name, f"unknown gas sensor model; known: {sorted(MODELS)}") from None


Wiring = Literal["load", "sensor"]


def rs_from_vout(vout, r_load_ohm: float, v_supply: float, wiring: Wiring = "load") -> np.ndarray:
    """Sensor resistance (ohm) from the ADC node voltage. Vout at 0 or Vc gives inf or 0."""
    v = np.asarray(vout, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        if wiring == "load":
            rs = r_load_ohm * (v_supply - v) / v
        else:
            rs = r_load_ohm * v / (v_supply - v)
    return np.where(np.isnan(rs), np.inf, np.maximum(rs, 0.0))


def vout_from_rs(rs_ohm, r_load_ohm: float, v_supply: float, wiring: Wiring = "load") -> np.ndarray:
    """Device side (emulators, tests): the node voltage for a sensor resistance."""
    rs = np.asarray(rs_ohm, dtype=float)
    if wiring == "load":
        return v_supply * r_load_ohm / (rs + r_load_ohm)
    return v_supply * rs / (rs + r_load_ohm)


def sensor_power_w(rs_ohm, r_load_ohm: float, v_supply: float) -> np.ndarray:
    """Power dissipated in the sensing element: Vc^2 Rs / (Rs + RL)^2 (TGS2620 limit 15 mW)."""
    rs = np.asarray(rs_ohm, dtype=float)
    return v_supply**2 * rs / (rs + r_load_ohm) ** 2


def ratio_from_concentration(c, c_scale: float, b: float) -> np.ndarray:
    """Rs/R0 for a concentration c (same unit as c_scale)."""
    return (1.0 + np.maximum(np.asarray(c, dtype=float), 0.0) / c_scale) ** (-b)


def concentration_from_ratio(ratio, c_scale: float, b: float) -> np.ndarray:
    """Inverse of ratio_from_concentration; ratios >= 1 (clean air or drift) give 0."""
    r = np.asarray(ratio, dtype=float)
    with np.errstate(divide="ignore"):
        return np.maximum(c_scale * (r ** (-1.0 / b) - 1.0), 0.0)


def check_load(m: SensorModel, r_load_ohm: float, v_supply: float, field: str) -> None:
    """Reject circuits that could damage the sensor or that the formulas cannot use."""
    if not r_load_ohm > 0:
        raise ConfigError(f"{field}.r_load_ohm", r_load_ohm, "must be > 0")
    if r_load_ohm < m.r_load_min_ohm:
        raise ConfigError(f"{field}.r_load_ohm", r_load_ohm,
                          f"below the {m.name} minimum of {m.r_load_min_ohm:g} ohm")
    if not 0 < v_supply <= 5.5:
        raise ConfigError(f"{field}.v_supply", v_supply, "must be in (0, 5.5] V")
