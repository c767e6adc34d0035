"""Across temperatures: Arrhenius activation energies, the temperature correction of
every point, and the thermal model (METHOD.md §4).

:func:`fit_arrhenius_all` fits R0, R1, R2 across the tests' tables;
:func:`temperature_correct` then refers each R0 point and RC fit from the
cell temperature measured at it to its test's temperature with the fitted Ea
(the tables and Arrhenius are refitted once after it);
:func:`fit_thermal_all` fits the heat capacity and thermal resistance from
each test with a cell temperature, the heat from the fitted model simulated
on the measured current (:func:`model_heat_fn`).
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import pandas as pd

from ..errors import DataError
from .analysis import TestAnalysis
from .arrhenius import ArrheniusFit, fit_arrhenius
from .result import CharacterisationResult
from .thermal import ThermalFit, fit_thermal, irreversible_heat_W, not_identifiable
from .validation import fitted_model, simulation_segments


def fit_arrhenius_all(tests: list[TestAnalysis], grid: np.ndarray, n_rc: int, t_ref_C: float, require: bool,
                      flags: list[str]) -> dict[str, ArrheniusFit]:
    """Arrhenius fits of R0 .. Rn across the tests' tables (global Ea and per SOC; Tref *t_ref_C*, degC).

    Empty with one test (a :class:`DataError` if *require*); an element that
    cannot be fitted is flagged (raised for R0 if *require*).
    """
    if len(tests) < 2:
        if require:
            raise DataError(
                f"activation energy needs the same cell tested at two or more temperatures; got one test at "
                f"{tests[0].temperature_C:.1f} degC. Characterise one file per temperature together.")
        return {}
    T = np.array([t.temperature_C for t in tests])
    out = {}
    for k in range(0, n_rc + 1):
        e = f"r{k}"
        col = f"{e}_ohm"
        sec = f"{e}_stderr_ohm"
        R = np.vstack([t.table[col].to_numpy(float) for t in tests])
        S = np.vstack([t.table[sec].to_numpy(float) for t in tests])
        try:
            out[e] = fit_arrhenius(T, grid, R, S, t_ref_C=t_ref_C, element=e)
        except DataError as exc:
            if require and e == "r0":
                raise
            flags.append(f"Arrhenius {e}: {exc}")
    return out


def _pair_temperatures(t: TestAnalysis, f: pd.DataFrame, pos: dict[int, int], Tm: np.ndarray, k: int) -> np.ndarray:
    """Cell temperature (degC) each relaxation fit's pair *k* resistance was measured at.

    The rest shows the RC voltage the pulse before it left, ``V_k = I int R_k(T(s))
    exp(-(t_off - s) / tau_k) ds / tau_k``: the resistance over the pulse weighted by the
    branch's memory, i.e. over its last few ``tau_k``, not at the rest (the cell cools in
    it: a 0.5 C step at 0 degC warms the reference cell by ~2 K, and R1 at 4.8 %/K read
    at the rest's mean temperature came out 5 % low, Ea(R1) 4 % low).  Returned is the
    temperature of that weighting (mean of ``exp(-(t_off - s) / tau_k)`` over the pulse's
    samples, time-weighted); the rest's mean where the pulse or tau_k is unknown."""
    time = t.df["test_time_second"].to_numpy(float)
    out = np.full(len(f), float(t.temperature_C))
    tau = f[f"tau{k}_s"].to_numpy(float) if f"tau{k}_s" in f.columns else np.full(len(f), np.nan)
    for j, step in enumerate(f["step"].astype(int)):
        i = pos.get(int(step))
        if i is None:
            continue
        a, b = int(t.steps["start_row"].iloc[i]), int(t.steps["stop_row"].iloc[i])
        rest = Tm[a:b]
        if np.isfinite(rest).any():
            out[j] = float(np.nanmean(rest))
        if i < 1 or not np.isfinite(tau[j]) or tau[j] <= 0:
            continue
        a_l = int(t.steps["start_row"].iloc[i - 1])
        s, T = time[a_l:a], Tm[a_l:a]
        ok = np.isfinite(s) & np.isfinite(T)
        if ok.sum() < 2:
            continue
        s, T = s[ok], T[ok]
        w = np.exp(-(s[-1] - s) / tau[j]) * np.gradient(s)
        if np.sum(w) > 0:
            out[j] = float(np.sum(w * T) / np.sum(w))
    return out


def temperature_correct(tests: list[TestAnalysis], arr: dict[str, ArrheniusFit], n_rc: int,
                        min_spread_K: float = 0.05) -> bool:
    """Refer each R0 point and RC fit to its test's temperature with the fitted Ea.

    A test is one temperature in the tables, but the cell warms during it (a
    pulse at 4 % / K of R0 for Ea = 25 kJ/mol makes 0.5 K matter): each point
    is scaled by ``f(T_test) / f(T_point)`` with ``f`` the Arrhenius factor and
    ``T_point`` the measured cell temperature at the edge (R0) or, for pair k of a
    relaxation fit, over the pulse before the rest weighted by ``exp(-(t_off - s) /
    tau_k)`` (:func:`_pair_temperatures`; ``temperature_C`` holds pair 1's,
    ``temperature_rk_C`` the others').  The raw values stay in ``*_raw`` columns.
    Returns True if anything changed.
    """
    from ..cell.temperature import arrhenius_factor
    changed = False
    for t in tests:
        col = t.temperature_column
        if col is None:
            continue
        Tm = t.df[col].to_numpy(float)
        time = t.df["test_time_second"].to_numpy(float)
        if not np.isfinite(Tm).any():
            continue
        if t.r0_points is not None and len(t.r0_points) and "r0" in arr and "t_edge_s" in t.r0_points.columns:
            p = t.r0_points.copy()
            te = p["t_edge_s"].to_numpy(float)
            ok = np.isfinite(Tm)
            Tp = np.interp(te, time[ok], Tm[ok])
            if np.nanmax(np.abs(Tp - t.temperature_C)) > min_spread_K:
                ea = arr["r0"].ea_J_per_mol
                raw = p["r0_ohm_raw"].to_numpy(float) if "r0_ohm_raw" in p.columns else p["r0_ohm"].to_numpy(float)
                p["r0_ohm_raw"] = raw
                p["temperature_C"] = Tp
                p["r0_ohm"] = raw * arrhenius_factor(t.temperature_C, ea) / arrhenius_factor(Tp, ea)
                t.r0_points = p
                changed = True
        f = t.rc_fits
        if f is not None and len(f) and "step" in f.columns:
            f = f.copy()
            pos = {int(x): j for j, x in enumerate(t.steps["step"].astype(int))}
            Tk = {k: _pair_temperatures(t, f, pos, Tm, k) for k in range(1, n_rc + 1)}
            if max(np.nanmax(np.abs(x - t.temperature_C)) for x in Tk.values()) <= min_spread_K:
                continue
            f["temperature_C"] = Tk[1]
            for k in range(1, n_rc + 1):
                e = f"r{k}"
                if e not in arr or f"{e}_ohm" not in f.columns:
                    continue
                if k > 1:
                    f[f"temperature_{e}_C"] = Tk[k]
                g = arrhenius_factor(t.temperature_C, arr[e].ea_J_per_mol) / arrhenius_factor(Tk[k], arr[e].ea_J_per_mol)
                raw = f[f"{e}_ohm_raw"].to_numpy(float) if f"{e}_ohm_raw" in f.columns else f[f"{e}_ohm"].to_numpy(float)
                f[f"{e}_ohm_raw"] = raw
                f[f"{e}_ohm"] = raw * g
                if f"{e}_stderr_ohm" in f.columns:
                    f[f"{e}_stderr_ohm"] = f[f"{e}_stderr_ohm"].to_numpy(float) * g
                if f"c{k}_F" in f.columns and f"tau{k}_s" in f.columns:
                    f[f"c{k}_F"] = f[f"tau{k}_s"] / f[f"{e}_ohm"]
            t.rc_fits = f
            changed = True
    return changed


def fit_thermal_all(tests: list[TestAnalysis], heat_fn: Callable[[TestAnalysis], np.ndarray] | None = None
                    ) -> ThermalFit:
    """Thermal model (CT, RT) from each test with a cell temperature, combined by inverse variance.

    The heat is *heat_fn(test)* (W per row, the fitted model simulated on the
    measured current) or, without one, ``I (V - OCV)`` from the OCV table.
    """
    fits = []
    reasons = []
    for t in tests:
        col = t.temperature_column
        if col is None or col == "ambient_temperature_celsius":
            reasons.append(f"{t.label}: no cell temperature column")
            continue
        df = t.df
        tab = t.table
        ok = np.isfinite(tab["ocv_V"].to_numpy(float))
        if ok.sum() < 2:
            reasons.append(f"{t.label}: no OCV table for the heat estimate")
            continue
        if heat_fn is not None:
            heat = heat_fn(t)
        else:
            ocv = np.interp(t.soc, tab["soc"].to_numpy(float)[ok], tab["ocv_V"].to_numpy(float)[ok])
            heat = irreversible_heat_W(df["current_ampere"].to_numpy(float), df["voltage_volt"].to_numpy(float),
                                       ocv)
        amb = df["ambient_temperature_celsius"].to_numpy(float) if "ambient_temperature_celsius" in df.columns \
            and col != "ambient_temperature_celsius" else None
        if amb is not None and (not np.isfinite(amb).any() or np.nanmax(amb) - np.nanmin(amb) < 0.05):
            # absent, or a logged set point (constant to the digit): fit the ambient instead
            amb = None
        f = fit_thermal(df["test_time_second"].to_numpy(float), df[col].to_numpy(float), heat, amb)
        t.thermal = f
        if f.identifiable:
            fits.append(f)
        else:
            reasons.append(f"{t.label}: {f.reason}")
    if not fits:
        return not_identifiable("; ".join(reasons) or "no test with a cell temperature")
    if len(fits) == 1:
        return fits[0]
    w_c = np.array([1 / f.heat_capacity_stderr_J_per_K ** 2 for f in fits])
    w_r = np.array([1 / f.thermal_resistance_stderr_K_per_W ** 2 for f in fits])
    ct = float(np.sum(w_c * [f.heat_capacity_J_per_K for f in fits]) / w_c.sum())
    rt = float(np.sum(w_r * [f.thermal_resistance_K_per_W for f in fits]) / w_r.sum())
    return ThermalFit(ct, rt, float(1 / np.sqrt(w_c.sum())), float(1 / np.sqrt(w_r.sum())), identifiable=True,
                      rmse_K=float(np.mean([f.rmse_K for f in fits])),
                      temperature_range_K=float(max(f.temperature_range_K for f in fits)),
                      n_samples=int(sum(f.n_samples for f in fits)),
                      notes=[f"inverse-variance mean of {len(fits)} tests"])


def model_heat_fn(result: CharacterisationResult) -> Callable[[TestAnalysis], np.ndarray] | None:
    """Heat ``I^2 R0 + sum Vk^2/Rk`` (W) per row from the fitted (isothermal) model, or None."""
    from ..cell import ecm
    try:
        model = fitted_model(result)
    except (DataError, ValueError, KeyError):
        return None

    def heat(t: TestAnalysis) -> np.ndarray:
        df = t.df
        time = df["test_time_second"].to_numpy(float)
        cur = df["current_ampere"].to_numpy(float)
        out = np.zeros(time.size)
        for a, b in simulation_segments(time, t.soc):
            r = ecm.simulate(model, time[a:b], cur[a:b], soc0=float(t.soc[a]),
                             temperature0_C=t.temperature_C, ambient_C=t.temperature_C, thermal=False)
            out[a:b] = r.heat_W
        return out
    return heat
