"""Unit vocabulary of cycler headers and conversion to the canonical units.

Canonical units (BDF): A, V, s, Ah, Wh, W, ohm, degC.  Header units are
matched case-sensitively first (``mA`` vs ``MA`` matter little in practice
but ``mOhm`` vs ``MOhm`` would), then case-insensitively.
"""
from __future__ import annotations

import numpy as np

#: quantity -> {unit spelling: factor to the canonical unit}
FACTORS: dict[str, dict[str, float]] = {
    "current": {"A": 1.0, "Amps": 1.0, "Amp": 1.0, "mA": 1e-3, "mAmps": 1e-3, "mAmp": 1e-3,
                "uA": 1e-6, "µA": 1e-6, "μA": 1e-6, "nA": 1e-9, "kA": 1e3},
    "voltage": {"V": 1.0, "Volts": 1.0, "Volt": 1.0, "mV": 1e-3, "uV": 1e-6, "µV": 1e-6, "kV": 1e3},
    "time": {"s": 1.0, "sec": 1.0, "secs": 1.0, "second": 1.0, "seconds": 1.0, "S": 1.0, "Sec": 1.0,
             "ms": 1e-3, "min": 60.0, "Min": 60.0, "mins": 60.0, "minute": 60.0, "minutes": 60.0,
             "h": 3600.0, "hr": 3600.0, "Decimal Hours": 3600.0, "hrs": 3600.0, "hour": 3600.0, "hours": 3600.0, "H": 3600.0,
             "d": 86400.0, "day": 86400.0, "days": 86400.0},
    "capacity": {"Ah": 1.0, "A.h": 1.0, "A·h": 1.0, "Amp-hr": 1.0, "A-h": 1.0, "mAh": 1e-3, "mA.h": 1e-3,
                 "mA·h": 1e-3, "mAmp-hr": 1e-3, "uAh": 1e-6, "µAh": 1e-6, "µA.h": 1e-6,
                 "As": 1 / 3600, "A.s": 1 / 3600, "C": 1 / 3600, "mAs": 1e-3 / 3600},
    "energy": {"Wh": 1.0, "W.h": 1.0, "W·h": 1.0, "Watt-hr": 1.0, "mWh": 1e-3, "mW.h": 1e-3,
               "mWatt-hr": 1e-3, "kWh": 1e3, "J": 1 / 3600, "Ws": 1 / 3600, "kJ": 1e3 / 3600},
    "power": {"W": 1.0, "Watts": 1.0, "mW": 1e-3, "kW": 1e3, "uW": 1e-6, "µW": 1e-6},
    "resistance": {"ohm": 1.0, "Ohm": 1.0, "Ohms": 1.0, "ohms": 1.0, "Ω": 1.0, "O": 1.0, "mOhm": 1e-3,
                   "mohm": 1e-3, "mΩ": 1e-3, "mO": 1e-3, "uOhm": 1e-6, "µΩ": 1e-6, "kOhm": 1e3},
}

#: Temperature spellings (offset units handled by :func:`to_celsius`).
CELSIUS = {"C", "°C", "degC", "deg C", "℃", "oC", "?", "�C", "�", "Â°C", "celsius", "Celsius"}
KELVIN = {"K", "kelvin"}
FAHRENHEIT = {"F", "°F", "degF"}

#: Canonical unit per quantity (for messages).
CANONICAL_UNIT = {"current": "A", "voltage": "V", "time": "s", "capacity": "Ah", "energy": "Wh",
                  "power": "W", "resistance": "ohm", "temperature": "degC"}


def factor(quantity: str, unit: str) -> float | None:
    """Multiplicative factor from *unit* to the canonical unit of *quantity*,
    or ``None`` if the spelling is unknown."""
    table = FACTORS.get(quantity, {})
    u = unit.strip()
    if u in table:
        return table[u]
    low = {k.lower(): v for k, v in table.items()}
    return low.get(u.lower())


def to_celsius(values: np.ndarray, unit: str) -> np.ndarray | None:
    """Convert a temperature array to degC; ``None`` for an unknown unit."""
    u = unit.strip()
    if u in CELSIUS or u.lower() in {c.lower() for c in CELSIUS} or "C" == u[-1:]:
        return values
    if u in KELVIN:
        return values - 273.15
    if u in FAHRENHEIT:
        return (values - 32.0) * 5.0 / 9.0
    return None
