"""Reading and writing ``parameters.json``, the fitted cell model on disk.

:func:`read_parameters` loads the file, :func:`model_kwargs` turns its content
into the keyword arguments of :class:`~cyclerkit.cell.model.CellModel`
(resampling every table onto one SOC grid, filling what was not measurable),
:func:`model_to_parameters` writes a model back.  This module knows the file
layout only; the model itself validates the tables.

parameters.json schema
----------------------
Written by ``cyclerkit characterise``, read by :meth:`CellModel.from_parameters`::

    { "capacity_Ah": float, "coulombic_efficiency": float,
      "n_rc": 2,
      "tables": [ { "temperature_C": float,
                    "soc": [..], "ocv_V": [..], "ocv_charge_V": [..], "ocv_discharge_V": [..],
                    "r0_ohm": [..], "r1_ohm": [..], "c1_F": [..], "tau1_s": [..],
                    "r2_ohm": [..], "c2_F": [..], "tau2_s": [..], (r3_ohm, c3_F, tau3_s when n_rc=3)
                    "fit_rmse_mV": [..], "bandwidth_Hz": [..] }, ... ],
                    # equal-length lists, null = not measurable
      "arrhenius": { "ea_J_per_mol": float, "ea_stderr_J_per_mol": float, "t_ref_C": float,
                     "elements": { "r0": {"ea_J_per_mol":..,"ea_stderr_J_per_mol":..},
                                   "r1": {...}, "r2": {...} } },
      "thermal": { "heat_capacity_J_per_K": float|null, "thermal_resistance_K_per_W": float|null },
      "voltage_limits_V": [v_min, v_max],
      "hysteresis": { "soc_scale": float },
      "current_dependence": { "r0": { "c_rate": [..], "factor": [..] }, "r1": {...}, "tau1": {...} },
      "validation": [ {"file": str, "rmse_mV": float, "max_error_mV": float} ],
      "source_files": [str] }

Reading rules: SOC is a fraction 0-1; ``soc`` lists need not be equal across
tables (all tables are resampled onto the union of the grids); ``null``
entries are filled by linear interpolation along SOC (constant beyond the
measured ends); ``tauk_s`` wins over ``ck_F`` (``tau = R*C`` is used where
only ``C`` is given); the global ``arrhenius.ea_J_per_mol`` applies to R0
unless ``elements.r0`` is given; ``arrhenius``, ``thermal``,
``voltage_limits_V``, the OCV branches, ``fit_rmse_mV``, ``bandwidth_Hz``,
``validation`` and ``source_files`` are optional.  An optional
``"hysteresis": {"soc_scale": float}`` sets :attr:`CellModel.hysteresis_soc_scale`.

The optional ``current_dependence`` block makes resistances and time constants
depend on the current magnitude (:attr:`CellModel.current_dependence`): per
element (``r0``, ``r1``, ..., ``tau1``, ...) a C-rate axis ``c_rate`` (|I| / capacity, 1/h,
ascending, at least 2 points) and a ``factor`` that multiplies the table
value, 1.0 at the lowest C-rate (the tables hold the value there),
interpolated linearly in C-rate and clamped at both ends.  ``factor`` is
either one list (same factor at every SOC and temperature) or nested lists
``[n_temperatures][n_soc][n_c_rate]`` on the model's grid: the tables'
temperatures in ascending order and their SOC grid (the union of the
tables' ``soc`` lists), interpolated in SOC and temperature like OCV.

References
----------
docs/parameters.md (the same schema with examples).
"""
from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._io import read_config_text
from ..errors import ConfigError
from .validate import check_parameters


def read_parameters(source: str | Path | Mapping[str, Any]) -> tuple[dict[str, Any], str]:
    """The parameters dict, checked by :func:`.validate.check_parameters`, and
    a label for messages (the path, or ``"parameters"`` for a dict).

    Raises
    ------
    ConfigError
        File missing, unreadable, not UTF-8 text or not valid JSON; a value
        of the wrong type or unphysical (naming its key path).
    """
    if not isinstance(source, (str, Path)):
        where = "parameters"
        check_parameters(source, where)
        return dict(source), where
    where = str(source)
    if not Path(source).exists():
        raise ConfigError(f"{where}: file not found (expected a parameters.json from "
                          "'cyclerkit characterise')")
    text = read_config_text(source, "parameters.json")  # UTF-8 (a BOM accepted), else the line
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{where}: not valid JSON ({exc})") from None
    except RecursionError:
        raise ConfigError(f"{where}: not a parameters.json (lists nested too deeply)") from None
    check_parameters(d, where)
    return d, where


def model_kwargs(d: Mapping[str, Any], where: str) -> dict[str, Any]:
    """Keyword arguments of :class:`~cyclerkit.cell.model.CellModel` from a
    parameters dict (reading rules in the module docstring); *where* names
    the source in messages.

    Raises
    ------
    ConfigError
        Naming the file / table / key that is missing or inconsistent.
    """
    def need(m, key, ctx):
        if key not in m or m[key] is None:
            raise ConfigError(f"{where}: {ctx} is missing required key {key!r}")
        return m[key]

    cap = float(need(d, "capacity_Ah", "top level"))
    eta = d.get("coulombic_efficiency")
    eta = 1.0 if eta is None else float(eta)
    tables = need(d, "tables", "top level")
    if not isinstance(tables, list) or not tables:
        raise ConfigError(f"{where}: 'tables' must be a non-empty list of per-temperature tables")
    n_rc = d.get("n_rc")
    if n_rc is None:
        n_rc = 0
        while f"r{n_rc + 1}_ohm" in tables[0]:
            n_rc += 1
    n_rc = int(n_rc)
    if not 0 <= n_rc <= 3:
        raise ConfigError(f"{where}: n_rc must be 0-3, got {n_rc}")

    def arr(tab, key, ctx, n):
        v = tab.get(key)
        if v is None:
            return None
        a = np.array([np.nan if x is None else x for x in v], dtype=float)
        if a.size != n:
            raise ConfigError(f"{where}: {ctx} key {key!r} has {a.size} values but 'soc' has {n}")
        return a

    parsed = []
    notes: list[str] = []
    for ti, tab in enumerate(tables):
        ctx = f"tables[{ti}]"
        T = float(need(tab, "temperature_C", ctx))
        soc = np.array(need(tab, "soc", ctx), dtype=float)
        n = soc.size
        if n == 0 or not np.all(np.isfinite(soc)):
            raise ConfigError(f"{where}: {ctx} 'soc' must be a non-empty list of numbers")
        if soc.max() > 1.5:
            raise ConfigError(f"{where}: {ctx} 'soc' goes up to {soc.max()}: SOC must be a fraction 0-1, not percent")
        cols: dict[str, np.ndarray | None] = {}
        for key in ("ocv_V", "ocv_charge_V", "ocv_discharge_V"):
            cols[key] = arr(tab, key, ctx, n)
        if cols["ocv_V"] is None or not np.isfinite(cols["ocv_V"]).any():
            c, dd = cols["ocv_charge_V"], cols["ocv_discharge_V"]
            if c is None and dd is None:
                raise ConfigError(f"{where}: {ctx} needs 'ocv_V' (or 'ocv_charge_V'/'ocv_discharge_V')")
            if c is None or dd is None:
                cols["ocv_V"] = c if dd is None else dd
            else:  # mean of the branches where both exist, the one that exists elsewhere (no empty-mean warning)
                both = np.vstack([c, dd])
                n_fin = np.isfinite(both).sum(axis=0)
                cols["ocv_V"] = np.where(n_fin > 0, np.nansum(both, axis=0) / np.maximum(n_fin, 1), np.nan)
        r0 = arr(tab, "r0_ohm", ctx, n)
        if r0 is None:
            raise ConfigError(f"{where}: {ctx} is missing required key 'r0_ohm'")
        cols["r0_ohm"] = r0
        for k in range(1, n_rc + 1):
            r = arr(tab, f"r{k}_ohm", ctx, n)
            if r is None:
                raise ConfigError(f"{where}: {ctx} is missing 'r{k}_ohm' (n_rc = {n_rc})")
            tau = arr(tab, f"tau{k}_s", ctx, n)
            c = arr(tab, f"c{k}_F", ctx, n)
            if tau is None and c is None:
                raise ConfigError(f"{where}: {ctx} needs 'tau{k}_s' or 'c{k}_F' (n_rc = {n_rc})")
            if tau is None:
                tau = r * c
            elif c is not None:
                tau = np.where(np.isfinite(tau), tau, r * c)
            cols[f"r{k}_ohm"], cols[f"tau{k}_s"] = r, tau
        # sort by SOC, average duplicates
        order = np.argsort(soc, kind="stable")
        soc = soc[order]
        uniq, inv = np.unique(np.round(soc, 9), return_inverse=True)
        for key, a in cols.items():
            if a is None:
                continue
            a = a[order]
            if uniq.size != soc.size:
                s = np.zeros(uniq.size)
                cnt = np.zeros(uniq.size)
                ok = np.isfinite(a)
                np.add.at(s, inv[ok], a[ok])
                np.add.at(cnt, inv[ok], 1)
                with np.errstate(invalid="ignore", divide="ignore"):
                    a = np.where(cnt > 0, s / np.maximum(cnt, 1), np.nan)
            cols[key] = a
        parsed.append((T, uniq, cols))

    parsed.sort(key=lambda p: p[0])
    temps = np.array([p[0] for p in parsed])
    if np.any(np.diff(temps) <= 0):
        raise ConfigError(f"{where}: two tables have the same temperature_C ({temps.tolist()})")
    grid = np.unique(np.concatenate([p[1] for p in parsed]))

    def resample(key):
        rows = []
        for T, s, cols in parsed:
            a = cols.get(key)
            if a is None:
                return None
            ok = np.isfinite(a)
            rows.append(np.interp(grid, s[ok], a[ok]) if ok.any() else np.full(grid.size, np.nan))
        return np.vstack(rows)

    # branches are used only if every table has them
    kw: dict[str, Any] = {}
    for key in ("ocv_charge_V", "ocv_discharge_V"):
        if all(p[2].get(key) is not None and np.isfinite(p[2][key]).any() for p in parsed):
            kw[key] = resample(key)
    arrh = d.get("arrhenius") or {}
    ea: dict[str, float] = {}
    for name, el in (arrh.get("elements") or {}).items():
        if isinstance(el, Mapping):
            v = el.get("ea_J_per_mol")
        else:
            v = el
        if v is not None:
            ea[str(name).lower()] = float(v)
    if "r0" not in ea and arrh.get("ea_J_per_mol") is not None:
        ea["r0"] = float(arrh["ea_J_per_mol"])
    ea = {k: v for k, v in ea.items() if k == "r0" or (k[1:].isdigit() and int(k[1:]) <= n_rc)}
    t_ref = arrh.get("t_ref_C")
    thermal = d.get("thermal") or {}
    limits = d.get("voltage_limits_V") or [None, None]
    if len(limits) != 2:
        raise ConfigError(f"{where}: 'voltage_limits_V' must be [v_min, v_max]")
    hyst = d.get("hysteresis") or {}
    cd_block = d.get("current_dependence") or {}
    if not isinstance(cd_block, Mapping):
        raise ConfigError(f"{where}: 'current_dependence' must be an object of elements (r0, r1, ..., tau1, ...)")
    current_dependence = {}
    for name, el in cd_block.items():
        if not isinstance(el, Mapping) or "c_rate" not in el or "factor" not in el:
            raise ConfigError(f"{where}: current_dependence.{name} needs 'c_rate' and 'factor' lists")
        try:
            current_dependence[str(name)] = (np.asarray(el["c_rate"], dtype=float),
                                             np.asarray(el["factor"], dtype=float))
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: current_dependence.{name}: 'c_rate' and 'factor' must be numbers "
                              "(factor: one list, or [n_temperatures][n_soc][n_c_rate])") from None
    return dict(
        capacity_Ah=cap, coulombic_efficiency=eta, soc=grid, temperatures_C=temps,
        ocv_V=resample("ocv_V"), r0_ohm=resample("r0_ohm"),
        r_ohm=[resample(f"r{k}_ohm") for k in range(1, n_rc + 1)],
        tau_s=[resample(f"tau{k}_s") for k in range(1, n_rc + 1)],
        ea_J_per_mol=ea, t_ref_C=25.0 if t_ref is None else float(t_ref),
        heat_capacity_J_per_K=thermal.get("heat_capacity_J_per_K"),
        thermal_resistance_K_per_W=thermal.get("thermal_resistance_K_per_W"),
        v_min_V=None if limits[0] is None else float(limits[0]),
        v_max_V=None if limits[1] is None else float(limits[1]),
        hysteresis_soc_scale=float(hyst.get("soc_scale", 0.01)),
        current_dependence=current_dependence, name=str(d.get("name", "")), notes=notes, **kw)


def model_to_parameters(model: Any) -> dict[str, Any]:
    """A :class:`~cyclerkit.cell.model.CellModel` as a ``parameters.json`` dict
    (module docstring schema)."""
    def lst(a):
        return [None if not np.isfinite(v) else float(v) for v in np.asarray(a, dtype=float)]

    tables = []
    for r, T in enumerate(model.temperatures_C):
        t: dict[str, Any] = {"temperature_C": float(T), "soc": lst(model.soc),
                             "ocv_V": lst(model.ocv_V[r])}
        if model.ocv_charge_V is not None:
            t["ocv_charge_V"] = lst(model.ocv_charge_V[r])
        if model.ocv_discharge_V is not None:
            t["ocv_discharge_V"] = lst(model.ocv_discharge_V[r])
        t["r0_ohm"] = lst(model.r0_ohm[r])
        for k in range(model.n_rc):
            t[f"r{k + 1}_ohm"] = lst(model.r_ohm[k][r])
            t[f"c{k + 1}_F"] = lst(model.tau_s[k][r] / model.r_ohm[k][r])
            t[f"tau{k + 1}_s"] = lst(model.tau_s[k][r])
        tables.append(t)
    d: dict[str, Any] = {"capacity_Ah": model.capacity_Ah,
                         "coulombic_efficiency": model.coulombic_efficiency,
                         "n_rc": model.n_rc, "tables": tables}
    if model.ea_J_per_mol:
        d["arrhenius"] = {"ea_J_per_mol": model.ea_J_per_mol.get("r0"), "ea_stderr_J_per_mol": None,
                          "t_ref_C": model.t_ref_C,
                          "elements": {k: {"ea_J_per_mol": v, "ea_stderr_J_per_mol": None}
                                       for k, v in model.ea_J_per_mol.items()}}
    d["thermal"] = {"heat_capacity_J_per_K": model.heat_capacity_J_per_K,
                    "thermal_resistance_K_per_W": model.thermal_resistance_K_per_W}
    if model.v_min_V is not None or model.v_max_V is not None:
        d["voltage_limits_V"] = [model.v_min_V, model.v_max_V]
    d["hysteresis"] = {"soc_scale": model.hysteresis_soc_scale}
    if model.current_dependence:
        d["current_dependence"] = {name: {"c_rate": axis.tolist(), "factor": factor.tolist()}
                                   for name, (axis, factor) in model.current_dependence.items()}
    return d

