"""The pack around the cell model: layout (``96s2p`` or sized from energy and
voltage targets), interconnect resistance, thermal parameters when the cell
fit could not identify them, and the check that a drive stays inside the
SOC and temperature range the cell was fitted over.

Thermal parameters, in order of precedence (the result says which was used):

1. the cell fit (``parameters.json`` ``thermal`` block);
2. the vehicle file's ``[pack] heat_capacity_J_per_K`` /
   ``thermal_resistance_K_per_W`` (per cell);
3. the default of the vehicle file's ``[pack] cell_format``
   (:data:`THERMAL_DEFAULTS`);
4. none: the cell stays at the ambient temperature (isothermal), and the
   result says so.

The defaults are order-of-magnitude values for a cell *installed in a pack*:
the heat capacity is c_p x m with the cell mass estimated from its energy
(capacity x mean OCV) and a typical specific energy of the format, and the
thermal resistance to the ambient follows from a typical time constant
tau = C_T R_T of cells of that format in a pack.

=============  ==============  ===============  =========  ================================
format         c_p J/(kg K)    Wh/kg            tau, s     for example
=============  ==============  ===============  =========  ================================
cylindrical    1000            220              1800       18650 / 21700 in an air- or
                                                           liquid-cooled module
pouch          1100            160              3600       2013 Nissan Leaf (33 Ah, ~0.8 kg),
                                                           VW MEB, passively air-cooled
prismatic      1000            130              3600       50 Ah LFP / NMC cans
=============  ==============  ===============  =========  ================================

Sources: specific heat of Li-ion cells 0.9-1.1 J/(g K) (Maleki et al.,
J. Electrochem. Soc. 146 (1999) 947; Bernardi et al., J. Electrochem. Soc.
132 (1985) 5); cell specific energies from manufacturer data sheets
(2013 Leaf cell 33.1 Ah x 3.75 V / 0.787 kg = 158 Wh/kg); the time
constants are typical of published pack thermal tests (an hour for
passively cooled packs, tens of minutes for cooled cylindrical modules) and
are the least certain entry: give the real values in the vehicle file when
the cell temperature matters.
"""
from __future__ import annotations

import math
import re
from dataclasses import replace
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from ..cell.model import CellModel
from ..errors import ConfigError, UsageError
from .config import PackConfig

#: cell format -> (specific heat J/(kg K), specific energy Wh/kg, thermal time constant s); see the module docstring.
THERMAL_DEFAULTS: dict[str, tuple[float, float, float]] = {
    "cylindrical": (1000.0, 220.0, 1800.0),
    "pouch": (1100.0, 160.0, 3600.0),
    "prismatic": (1000.0, 130.0, 3600.0),
}

_LAYOUT = re.compile(r"^\s*(\d+)\s*[sS]\s*(\d+)\s*[pP]\s*$")


def parse_layout(text: str) -> tuple[int, int]:
    """``"96s2p"`` -> (96, 2).

    Raises
    ------
    UsageError
        Not of the form ``<n>s<m>p`` with n, m >= 1.
    """
    m = _LAYOUT.match(str(text))
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1:
        raise UsageError(f"pack layout {text!r}: expected <cells in series>s<strings in parallel>p, e.g. 96s2p")
    return int(m.group(1)), int(m.group(2))


def nominal_voltage_V(model: CellModel, temperature_C: float = 25.0) -> float:
    """Cell nominal voltage, V: the mean OCV over the SOC grid (energy /
    capacity of a slow full discharge) at the table nearest *temperature_C*."""
    j = int(np.argmin(np.abs(np.asarray(model.temperatures_C, float) - temperature_C)))
    soc = np.asarray(model.soc, float)
    ocv = np.asarray(model.ocv_V, float)[j]
    if soc.size < 2:
        return float(ocv[0])
    return float(np.sum(0.5 * (ocv[1:] + ocv[:-1]) * np.diff(soc)) / (soc[-1] - soc[0]))


def cell_energy_Wh(model: CellModel, temperature_C: float = 25.0) -> float:
    """Cell energy, Wh: capacity x nominal voltage."""
    return model.capacity_Ah * nominal_voltage_V(model, temperature_C)


def layout_for_targets(model: CellModel, *, energy_kWh: float | None = None,
                       voltage_V: float | None = None, n_series: int | None = None,
                       n_parallel: int | None = None) -> tuple[int, int, str]:
    """Series and parallel counts from a pack energy and/or nominal voltage
    target with the cell's nominal voltage and capacity (each rounded to
    the nearest whole cell, at least 1); an explicit count wins over its
    target.  Returns (n_series, n_parallel, how).

    Raises
    ------
    UsageError
        A non-positive target, or an energy target without a voltage target
        or a series count.
    """
    v_cell = nominal_voltage_V(model)
    e_cell = model.capacity_Ah * v_cell
    for nm, val in (("--pack-kWh", energy_kWh), ("--pack-V", voltage_V)):
        if val is not None and not (math.isfinite(val) and val > 0):
            raise UsageError(f"{nm} {val!r}: must be a positive number")
    how = []
    if n_series is None:
        if voltage_V is None:
            raise UsageError("sizing the pack from --pack-kWh needs --pack-V (or a series count)")
        n_series = max(1, round(voltage_V / v_cell))
        how.append(f"n_series = round({voltage_V:g} V / {v_cell:.3f} V nominal cell) = {n_series}")
    if n_parallel is None:
        if energy_kWh is None:
            n_parallel = 1
        else:
            n_parallel = max(1, round(energy_kWh * 1000.0 / (n_series * e_cell)))
            how.append(f"n_parallel = round({energy_kWh:g} kWh / ({n_series} x {e_cell:.1f} Wh cell)) = {n_parallel}")
    return int(n_series), int(n_parallel), "; ".join(how)


def pack_summary(model: CellModel, pack: PackConfig) -> dict[str, Any]:
    """Layout, nominal voltage, capacity and energy of the pack."""
    v = nominal_voltage_V(model)
    return {"layout": pack.layout, "n_cells": pack.n_cells, "nominal_voltage_V": pack.n_series * v,
            "capacity_Ah": pack.n_parallel * model.capacity_Ah,
            "energy_kWh": pack.n_cells * model.capacity_Ah * v / 1000.0,
            "usable_energy_kWh": pack.n_cells * model.capacity_Ah * v * (pack.soc_max - pack.soc_min) / 1000.0,
            "interconnect_resistance_ohm_per_cell": pack.interconnect_resistance_ohm,
            "pack_resistance_added_ohm": pack.interconnect_resistance_ohm * pack.n_series / pack.n_parallel}


def default_thermal(model: CellModel, cell_format: str) -> tuple[float, float]:
    """(heat capacity J/K, thermal resistance K/W) of one cell from the
    :data:`THERMAL_DEFAULTS` of *cell_format* and the cell's energy."""
    if cell_format not in THERMAL_DEFAULTS:
        raise ConfigError(f"cell format {cell_format!r}: expected one of {', '.join(THERMAL_DEFAULTS)}")
    cp, wh_per_kg, tau = THERMAL_DEFAULTS[cell_format]
    mass_kg = cell_energy_Wh(model) / wh_per_kg
    c_t = cp * mass_kg
    return c_t, tau / c_t


def prepare_cell(model: CellModel, pack: PackConfig) -> tuple[CellModel, dict[str, Any]]:
    """The cell model as the pack sees it: interconnect resistance added to
    R0 and thermal parameters filled in when the fit has none (precedence in
    the module docstring).  Returns the model and a description of what was
    used (``thermal.source``: ``"cell fit"``, ``"vehicle file"``,
    ``"default for <format> cells"`` or ``"none (isothermal)"``)."""
    info: dict[str, Any] = {}
    changes: dict[str, Any] = {}
    if pack.interconnect_resistance_ohm > 0:
        changes["r0_ohm"] = np.asarray(model.r0_ohm, float) + pack.interconnect_resistance_ohm
    c_t, r_t = model.heat_capacity_J_per_K, model.thermal_resistance_K_per_W
    if c_t is not None and r_t is not None:
        source = "cell fit"
    elif pack.heat_capacity_J_per_K is not None and pack.thermal_resistance_K_per_W is not None:
        c_t, r_t, source = pack.heat_capacity_J_per_K, pack.thermal_resistance_K_per_W, "vehicle file"
    elif pack.cell_format is not None:
        c_t, r_t = default_thermal(model, pack.cell_format)
        cp, whkg, tau = THERMAL_DEFAULTS[pack.cell_format]
        source = (f"default for {pack.cell_format} cells (cyclerkit.vehicle.pack.THERMAL_DEFAULTS: c_p {cp:g} "
                  f"J/(kg K), {whkg:g} Wh/kg, tau {tau:g} s)")
    else:
        c_t = r_t = None
        source = "none (isothermal: the fit has no thermal parameters and the vehicle file gives no cell_format)"
    if source != "cell fit" and c_t is not None:
        changes["heat_capacity_J_per_K"] = float(c_t)
        changes["thermal_resistance_K_per_W"] = float(r_t)
    info["thermal"] = {"source": source, "heat_capacity_J_per_K": c_t, "thermal_resistance_K_per_W": r_t}
    if changes:
        model = replace(model, **changes)
    return model, info


def fitted_ranges(cell: Any) -> dict[str, tuple[float, float]]:
    """SOC and temperature range the cell model was fitted over.

    For a ``parameters.json`` (path or dict) the SOC range is where every
    table has a measured OCV and R0 (null entries are filled by the model,
    constant beyond the measured ends); for a :class:`CellModel` the ends
    of its grids.
    """
    if isinstance(cell, CellModel):
        return {"soc": (float(cell.soc[0]), float(cell.soc[-1])),
                "temperature_C": (float(cell.temperatures_C[0]), float(cell.temperatures_C[-1]))}
    from ..cell.params_io import read_parameters

    doc, _ = read_parameters(Path(cell) if isinstance(cell, str) else cell)
    lo, hi, temps = -math.inf, math.inf, []
    for tab in doc.get("tables", []) if isinstance(doc, Mapping) else []:
        try:
            soc = [float(x) for x in tab["soc"]]
            temps.append(float(tab["temperature_C"]))
        except (KeyError, TypeError, ValueError):
            continue
        for key in ("ocv_V", "r0_ohm"):
            meas = [s for s, v in zip(soc, tab.get(key) or []) if v is not None]
            if meas:
                lo, hi = max(lo, min(meas)), min(hi, max(meas))
    if not temps or not math.isfinite(lo) or not math.isfinite(hi) or lo >= hi:
        model = CellModel.from_parameters(cell)
        return fitted_ranges(model)
    return {"soc": (lo, hi), "temperature_C": (min(temps), max(temps))}


def range_warnings(ranges: dict[str, tuple[float, float]], soc: np.ndarray, temperature_C: np.ndarray,
                   duration_s: np.ndarray) -> list[str]:
    """One message per quantity that leaves the fitted range: how far, for
    how long, and what the model does there."""
    out = []
    d = np.asarray(duration_s, float)
    for key, values, unit, fmt, what in (
            ("temperature_C", temperature_C, "degC", "{:.1f}", "resistances are extrapolated with the cell's "
             "Arrhenius activation energies, OCV and time constants held at the nearest fitted table"),
            ("soc", soc, "", "{:.3f}", "the tables are held constant beyond their ends")):
        lo, hi = ranges[key]
        x = np.asarray(values, float)
        below, above = x < lo - 1e-9, x > hi + 1e-9
        if not (below.any() or above.any()):
            continue
        parts = []
        if below.any():
            parts.append(f"below by up to {fmt.format(lo - x.min())}{' K' if unit else ''}")
        if above.any():
            parts.append(f"above by up to {fmt.format(x.max() - hi)}{' K' if unit else ''}")
        name = "cell temperature" if unit else "SOC"
        out.append(f"{name} {fmt.format(x.min())}..{fmt.format(x.max())}{' ' + unit if unit else ''} leaves the "
                   f"fitted range {fmt.format(lo)}..{fmt.format(hi)}{' ' + unit if unit else ''} ("
                   + " and ".join(parts) + f", for {d[below | above].sum():.0f} s): {what}")
    return out
