"""The result of a characterisation and its plain-data views (METHOD.md §3-4).

:class:`CharacterisationResult` holds the tests (:class:`.analysis.TestAnalysis`),
the common capacity, the Arrhenius and thermal fits and the validation.  It
explains itself: a short ``repr`` and ``_repr_html_`` (notebooks),
:meth:`~CharacterisationResult.summary` (summary.txt),
:meth:`~CharacterisationResult.to_dataframe` (all tables stacked),
:attr:`~CharacterisationResult.fits` and
:meth:`~CharacterisationResult.fit_report` (lmfit-style report of one fit),
:func:`parameters_dict` (parameters.json, read by :class:`cyclerkit.cell.ecm.CellModel`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError
from .analysis import TestAnalysis, fits_table, html_table, pulses_table, rc_columns, short_names
from .arrhenius import ArrheniusFit
from .outputs import write_outputs
from .thermal import ThermalFit


@dataclass(repr=False)
class CharacterisationResult:
    """Result of :func:`characterise`.

    Attributes
    ----------
    tests : list of TestAnalysis
        One per temperature, ascending.
    capacity_Ah, coulombic_efficiency : float
    n_rc : int
    soc_grid : ndarray
    arrhenius : dict of str -> ArrheniusFit
        ``"r0"``, ``"r1"``, ``"r2"`` where fitted (empty with one temperature).
    thermal : ThermalFit
    validation : DataFrame
        ``file``, ``temperature_C``, ``rmse_mV``, ``max_error_mV``, ``n_samples``.
    voltage_limits_V : (float, float)
    source_files : list of str
    flags : list of str
        Everything that was flagged or could not be done.
    model : cyclerkit.cell.ecm.CellModel or None
    """

    tests: list[TestAnalysis]
    capacity_Ah: float
    coulombic_efficiency: float
    n_rc: int
    soc_grid: np.ndarray
    t_ref_C: float
    arrhenius: dict[str, ArrheniusFit]
    thermal: ThermalFit
    validation: pd.DataFrame
    voltage_limits_V: tuple[float | None, float | None]
    source_files: list[str]
    flags: list[str] = field(default_factory=list)
    model: Any = None
    validation_traces: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ accessors
    @property
    def temperatures_C(self) -> list[float]:
        return [t.temperature_C for t in self.tests]

    @property
    def tables(self) -> dict[float, pd.DataFrame]:
        """Per-temperature tables (degC -> DataFrame)."""
        return {t.temperature_C: t.table for t in self.tests if t.table is not None}

    def test(self, temperature_C: float | None = None) -> TestAnalysis:
        """The test nearest *temperature_C* (degC; default: the first, coldest)."""
        if temperature_C is None:
            return self.tests[0]
        return min(self.tests, key=lambda t: abs(t.temperature_C - temperature_C))

    def table(self, temperature_C: float | None = None) -> pd.DataFrame:
        """Table of the test nearest *temperature_C* (default: the first)."""
        return self.test(temperature_C).table

    def pulses(self, temperature_C: float | None = None) -> pd.DataFrame:
        """Every RC fit (lmfit and ARX, long format) of the test nearest *temperature_C*."""
        return pulses_table(self.test(temperature_C))

    def activation_energy(self, element: str = "r0") -> ArrheniusFit:
        """Arrhenius fit of *element*; :class:`DataError` with a single temperature."""
        if len(self.tests) < 2:
            raise DataError(
                f"activation energy of {element} needs the same cell tested at two or more temperatures; "
                f"got one test at {self.tests[0].temperature_C:.1f} degC. Characterise one file per "
                "temperature together (temperatures from the measured column or --temperature).")
        if element not in self.arrhenius:
            raise DataError(f"no Arrhenius fit of {element}: "
                            + "; ".join(f for f in self.flags if element in f) or "no overlapping values")
        return self.arrhenius[element]

    # ------------------------------------------------------------------ outputs
    def to_parameters_dict(self) -> dict:
        """The parameters.json content (schema in :mod:`cyclerkit.cell.ecm`, docs/parameters.md)."""
        return parameters_dict(self)

    def summary(self) -> str:
        """Readable account of what the data supported and what was flagged."""
        return summary_text(self)

    def write(self, out_dir: str | Path) -> list[Path]:
        """Write parameters.json, CSV tables, the PyBaMM set and summary.txt (atomically).

        Plots and reports are drawn by :mod:`cyclerkit.reports` from these results."""
        return write_outputs(self, out_dir)

    # ------------------------------------------------------------------ inspection
    @property
    def cell_ids(self) -> list[str]:
        """Cell names / barcodes the files gave (unique, in order)."""
        return list(dict.fromkeys(str(m.cell_id) for t in self.tests for m in t.metadata if m.cell_id))

    def to_dataframe(self) -> pd.DataFrame:
        """The parameter tables of all temperatures stacked: one row per (temperature, SOC).

        Columns as in each table (and table_<T>.csv): ``temperature_C`` (degC),
        ``soc`` (fraction 0..1), ``ocv_V``, ``r0_ohm``, ``r1_ohm``, ``c1_F``,
        ``tau1_s``, ..., ``hysteresis_mV``, ``bandwidth_Hz``, flags and counts;
        docs/parameters.md describes each.
        """
        tabs = [t.table for t in self.tests if t.table is not None]
        if not tabs:
            return pd.DataFrame(columns=["temperature_C", "soc"])
        return pd.concat(tabs, ignore_index=True, sort=False)

    @property
    def fits(self) -> pd.DataFrame:
        """Every lmfit RC fit of every test, one row per rest: ``temperature_C`` (degC), ``soc``,
        ``branch`` (pulse direction), ``step``, ``method``, the fitted values, ``rmse_mV``,
        ``at_bound``, ``success``, ``has_report`` (see :meth:`fit_report`)."""
        parts = [fits_table(t) for t in self.tests]
        parts = [p for p in parts if len(p)]
        if not parts:
            return pd.DataFrame(columns=["temperature_C", "soc", "branch", "step", "has_report"])
        return pd.concat(parts, ignore_index=True, sort=False)

    def fit_report(self, temperature_C: float | None = None, soc: float | None = None, *,
                   branch: str | None = None, step: int | None = None) -> str:
        """lmfit-style report of the RC fit nearest *soc* (fraction, default 0.5) in the test
        nearest *temperature_C* (degC, default the first): values +/- standard errors, RMSE,
        AIC/BIC and the parameters at a bound (see :meth:`TestAnalysis.fit_report`)."""
        return self.test(temperature_C).fit_report(soc, branch=branch, step=step)

    def __repr__(self) -> str:
        return "\n".join(_overview_lines(self))

    def _repr_html_(self) -> str:
        return html_table("CharacterisationResult", _overview_rows(self, html=True))


def _jnum(x) -> float | None:
    if x is None:
        return None
    try:
        x = float(x)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def parameters_dict(result: CharacterisationResult, *, include_validation: bool = True) -> dict:
    """parameters.json content, exactly the schema of :mod:`cyclerkit.cell.ecm` / docs/parameters.md."""
    n = result.n_rc
    keys = ["ocv_V", "ocv_charge_V", "ocv_discharge_V", "r0_ohm"] + rc_columns(n) + ["fit_rmse_mV",
                                                                                    "bandwidth_Hz"]
    tables = []
    for t in result.tests:
        if t.table is None:
            continue
        tab = t.table
        d = {"temperature_C": float(t.temperature_C), "soc": [float(s) for s in tab["soc"]]}
        for k in keys:
            d[k] = [_jnum(x) for x in tab[k]]
        tables.append(d)
    out: dict[str, Any] = {"capacity_Ah": float(result.capacity_Ah),
                           "coulombic_efficiency": float(result.coulombic_efficiency),
                           "n_rc": int(n), "tables": tables}
    if result.arrhenius:
        g = result.arrhenius.get("r0")
        out["arrhenius"] = {
            "ea_J_per_mol": _jnum(g.ea_J_per_mol) if g else None,
            "ea_stderr_J_per_mol": _jnum(g.ea_stderr_J_per_mol) if g else None,
            "t_ref_C": float(result.t_ref_C),
            "elements": {e: {"ea_J_per_mol": _jnum(f.ea_J_per_mol),
                             "ea_stderr_J_per_mol": _jnum(f.ea_stderr_J_per_mol)}
                         for e, f in result.arrhenius.items()},
        }
    from .current import combined_factors
    cd = combined_factors([t for t in result.tests if t.table is not None], np.asarray(result.soc_grid, float), n)
    if cd:
        out["current_dependence"] = cd
    th = result.thermal
    out["thermal"] = {"heat_capacity_J_per_K": _jnum(th.heat_capacity_J_per_K) if th.identifiable else None,
                      "thermal_resistance_K_per_W": _jnum(th.thermal_resistance_K_per_W) if th.identifiable
                      else None}
    out["voltage_limits_V"] = [_jnum(result.voltage_limits_V[0]), _jnum(result.voltage_limits_V[1])]
    out["validation"] = [] if not include_validation else [
        {"file": str(r.file), "rmse_mV": _jnum(r.rmse_mV), "max_error_mV": _jnum(r.max_error_mV),
         "rmse_in_ocv_range_mV": _jnum(r.rmse_in_ocv_range_mV), "rmse_pulses_mV": _jnum(r.rmse_pulses_mV)}
        for r in result.validation.itertuples()]
    out["source_files"] = [str(s) for s in result.source_files]
    return out


def _fmt(x, spec=".3g", unit=""):
    return "n/a" if x is None or not np.isfinite(x) else f"{x:{spec}}{unit}"


def summary_text(result: CharacterisationResult) -> str:
    """Readable account of what the data supported and what was flagged (summary.txt; :mod:`.summary`)."""
    from .summary import summary_text as _summary
    return _summary(result)


def _fmt_temperatures(temps: list[float], keep: int = 6) -> str:
    s = " / ".join(f"{t:.1f}" for t in temps[:keep])
    return s + (f" / ... ({len(temps)} tests)" if len(temps) > keep else "") + " degC"


def _ea_text(result: CharacterisationResult) -> str:
    if not result.arrhenius:
        return "not fitted (needs tests at two or more temperatures)"
    return ", ".join(f"{e.upper()} {_fmt(f.ea_J_per_mol / 1e3, '.1f')}" for e, f in result.arrhenius.items()) + \
        f" kJ/mol (Tref {result.t_ref_C:g} degC)"


def _validation_text(result: CharacterisationResult, keep: int = 6) -> str:
    v = result.validation
    if not len(v):
        return "not run"
    r = v["rmse_mV"].to_numpy(float)
    if len(r) <= keep:
        return " / ".join(_fmt(x, ".2f") for x in r) + " mV (per file)"
    return f"median {_fmt(float(np.nanmedian(r)), '.2f')} mV over {len(r)} files " \
           f"({_fmt(float(np.nanmin(r)), '.2f')} .. {_fmt(float(np.nanmax(r)), '.2f')})"


def _soc_points_text(result: CharacterisationResult) -> str:
    g = np.asarray(result.soc_grid, float)
    return f"{g.size} SOC points" + (f" ({g.min():.2f} .. {g.max():.2f})" if g.size else "")


def _overview_rows(result: CharacterisationResult, html: bool = False) -> list[tuple[str, str]]:
    th = result.thermal
    thermal = (f"CT {_fmt(th.heat_capacity_J_per_K)} J/K, RT {_fmt(th.thermal_resistance_K_per_W)} K/W"
               if th.identifiable else "not identified")
    rows = [("files", f"{len(result.source_files)} file(s): "
                      f"{short_names(result.source_files, keep=5 if html else 3)}"),
            ("tests", f"{len(result.tests)} test(s) at {_fmt_temperatures(result.temperatures_C)}, {result.n_rc}-RC model"),
            ("capacity", f"{result.capacity_Ah:.4g} Ah (coulombic efficiency {result.coulombic_efficiency:.4f})"),
            ("SOC grid", _soc_points_text(result)),
            ("Ea", _ea_text(result)),
            ("validation RMSE", _validation_text(result)),
            ("thermal", thermal),
            ("flags", f"{len(result.flags)}")]
    if result.cell_ids:
        rows.insert(1, ("cell", ", ".join(result.cell_ids[:3])))
    return rows


def _overview_lines(result: CharacterisationResult) -> list[str]:
    rows = dict(_overview_rows(result))
    lines = [f"<CharacterisationResult: {rows['files']}" + (f"; cell {rows['cell'][:40]}" if "cell" in rows else ""),
             f"  {rows['tests']}",
             f"  capacity {rows['capacity']}, {rows['SOC grid']}",
             f"  Ea {rows['Ea']}",
             f"  validation RMSE {rows['validation RMSE']}; thermal {rows['thermal']}",
             f"  {rows['flags']} flag(s) in .flags; .summary() for the full account, .to_dataframe() for the "
             "tables, .fits / .fit_report() for the RC fits>"]
    return lines
