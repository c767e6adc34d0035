"""Checks of a ``parameters.json`` document before it becomes a cell model.

:func:`check_parameters` walks the document (schema in :mod:`.params_io`)
and raises :class:`~cyclerkit.errors.ConfigError` at the first value that is
of the wrong type or unphysical, naming the file and the key path
(``tables[1].r0_ohm[3]``) and what was expected.  It is called by
:func:`.params_io.read_parameters`, so every reader of the file (the model,
``simulate``, ``procedure``, ``export``, ``schedule``) sees the same rules:

* numbers are JSON numbers (not strings, not booleans), finite (Python's
  ``json`` reads ``NaN`` and ``Infinity``: refused); ``null`` only where the
  schema allows "not measurable" (table entries, optional blocks);
* ``capacity_Ah > 0``; ``coulombic_efficiency`` in (0, 1];
* each table's ``temperature_C`` within :data:`TEMPERATURE_RANGE_C`;
* ``soc`` strictly ascending, fractions 0-1 (within :data:`SOC_TOLERANCE`);
  a reversed or unsorted grid is refused rather than sorted, since the
  other lists of the table were most likely written in the same wrong order;
* OCV (mean and branches) positive and not falling with SOC: a fall of up to
  :data:`OCV_FALL_TOLERANCE_V` below the highest value reached at a lower SOC
  (noise on a flat plateau, the step where the mean switches to one branch)
  is accepted, more is refused;
* resistances, capacitances and time constants > 0 where given (a failed fit
  is written as ``null``, not as 0 or a negative value);
* ``voltage_limits_V`` = ``[v_min, v_max]`` with ``0 < v_min < v_max``;
* thermal parameters > 0 or ``null``; ``hysteresis.soc_scale >= 0``.
"""
from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..errors import ConfigError

#: Accepted table temperatures, degC (above 200 is most likely kelvin).
TEMPERATURE_RANGE_C = (-100.0, 200.0)
#: How far outside 0-1 a measured SOC grid point may lie (coulomb-counting overshoot).
SOC_TOLERANCE = 0.05
#: Largest accepted fall of an OCV curve below its running maximum, V.
OCV_FALL_TOLERANCE_V = 0.010
#: Accepted cell voltages (OCV, limits), V: a cell, not a module.
VOLTAGE_RANGE_V = (0.0, 10.0)

#: List-valued table keys: name -> (lower bound, open lower bound); None = no bound.
_TABLE_LISTS: dict[str, tuple[float | None, bool]] = {
    "ocv_V": (0.0, True), "ocv_charge_V": (0.0, True), "ocv_discharge_V": (0.0, True),
    "r0_ohm": (0.0, True), "fit_rmse_mV": (0.0, False), "bandwidth_Hz": (0.0, True),
    **{f"{p}{k}_{u}": (0.0, True) for k in (1, 2, 3) for p, u in (("r", "ohm"), ("c", "F"), ("tau", "s"))},
}
_OCV_KEYS = ("ocv_V", "ocv_charge_V", "ocv_discharge_V")


def _show(value: Any) -> str:
    text = repr(value)
    kind = "a string" if isinstance(value, str) else "a boolean" if isinstance(value, bool) else \
        "null" if value is None else "a list" if isinstance(value, (list, tuple)) else \
        "an object" if isinstance(value, Mapping) else type(value).__name__
    text = text if len(text) <= 40 else text[:37] + "..."
    return kind if value is None else f"{text} ({kind})"


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


class _Checker:
    def __init__(self, where: str) -> None:
        self.where = where

    def fail(self, path: str, problem: str) -> ConfigError:
        return ConfigError(f"{self.where}: {path}: {problem}")

    def number(self, value: Any, path: str, *, lo: float | None = None, hi: float | None = None,
               lo_open: bool = False, what: str = "", nullable: bool = False) -> float | None:
        """A finite number within bounds (``None`` passes when *nullable*)."""
        if value is None and nullable:
            return None
        if not _is_number(value):
            raise self.fail(path, f"expected a number{' or null' if nullable else ''}, got {_show(value)}")
        x = float(value)
        if not math.isfinite(x):
            raise self.fail(path, f"must be a finite number, got {x}")
        if lo is not None and (x < lo or (lo_open and x == lo)):
            raise self.fail(path, f"must be {'>' if lo_open else '>='} {lo:g}{what}, got {x:g}")
        if hi is not None and x > hi:
            raise self.fail(path, f"must be <= {hi:g}{what}, got {x:g}")
        return x

    def mapping(self, value: Any, path: str, *, nullable: bool = True) -> Mapping | None:
        if value is None and nullable:
            return None
        if not isinstance(value, Mapping):
            raise self.fail(path, f"expected an object {{...}}, got {_show(value)}")
        return value

    def sequence(self, value: Any, path: str) -> list:
        if isinstance(value, np.ndarray):
            return value.tolist()
        if not isinstance(value, (list, tuple)):
            raise self.fail(path, f"expected a list [...], got {_show(value)}")
        return list(value)

    def numbers(self, value: Any, path: str, *, n: int | None = None, nullable: bool = True,
                lo: float | None = None, lo_open: bool = False, hi: float | None = None,
                what: str = "") -> np.ndarray:
        """A list of numbers (``null`` -> NaN where *nullable*), each checked like :meth:`number`."""
        items = self.sequence(value, path)
        if n is not None and len(items) != n:
            raise self.fail(path, f"has {len(items)} values but 'soc' has {n} (equal-length lists expected)")
        out = np.empty(len(items))
        for i, v in enumerate(items):
            x = self.number(v, f"{path}[{i}]", lo=lo, lo_open=lo_open, hi=hi, what=what, nullable=nullable)
            out[i] = np.nan if x is None else x
        return out

    def nested_numbers(self, value: Any, path: str) -> None:
        """Numbers at any depth of nested lists (``current_dependence`` factors)."""
        if isinstance(value, (list, tuple, np.ndarray)):
            for i, v in enumerate(self.sequence(value, path)):
                self.nested_numbers(v, f"{path}[{i}]")
        else:
            self.number(value, path)


def check_parameters(d: Any, where: str) -> None:
    """Raise :class:`ConfigError` naming *where* and the key path of the first
    wrong-typed or unphysical value of a ``parameters.json`` document (the
    rules are in the module docstring)."""
    c = _Checker(where)
    if not isinstance(d, Mapping):
        raise ConfigError(f"{where}: expected a JSON object {{\"capacity_Ah\": ..., \"tables\": [...]}}, "
                          f"got {_show(d)}")
    if d.get("capacity_Ah") is None:
        raise c.fail("capacity_Ah", "missing (required): the cell capacity, Ah")
    c.number(d["capacity_Ah"], "capacity_Ah", lo=0.0, lo_open=True, what=" Ah")
    c.number(d.get("coulombic_efficiency"), "coulombic_efficiency", lo=0.0, lo_open=True, hi=1.0,
             nullable=True, what=" (a fraction: charge out / charge in)")
    n_rc = d.get("n_rc")
    if n_rc is not None and not (_is_number(n_rc) and float(n_rc).is_integer() and 0 <= n_rc <= 3):
        raise c.fail("n_rc", f"expected a whole number 0-3 (RC pairs), got {_show(n_rc)}")
    tables = d.get("tables")
    if tables is None:
        raise c.fail("tables", "missing (required): a list of per-temperature tables")
    tables = c.sequence(tables, "tables")
    if not tables:
        raise c.fail("tables", "is empty: at least one per-temperature table is needed")
    for ti, tab in enumerate(tables):
        _check_table(c, tab, f"tables[{ti}]")
    _check_blocks(c, d)


def _check_table(c: _Checker, tab: Any, p: str) -> None:
    tab = c.mapping(tab, p, nullable=False)
    if tab.get("temperature_C") is None:
        raise c.fail(f"{p}.temperature_C", "missing (required): the test temperature, degC")
    lo_T, hi_T = TEMPERATURE_RANGE_C
    c.number(tab["temperature_C"], f"{p}.temperature_C", lo=lo_T, hi=hi_T, what=" degC (kelvin given as degC?)")
    if tab.get("soc") is None:
        raise c.fail(f"{p}.soc", "missing (required): the SOC grid, fractions 0-1")
    soc = c.numbers(tab["soc"], f"{p}.soc", nullable=False)
    if soc.size == 0:
        raise c.fail(f"{p}.soc", "is empty: at least one SOC point is needed")
    if soc.max() > 1.5:
        k = int(np.argmax(soc))
        raise c.fail(f"{p}.soc[{k}]", f"is {soc[k]:g}: SOC must be a fraction 0-1, not percent")
    for k, s in enumerate(soc):
        if not -SOC_TOLERANCE <= s <= 1.0 + SOC_TOLERANCE:
            raise c.fail(f"{p}.soc[{k}]", f"is {s:g}: SOC must be a fraction 0-1")
    bad = np.flatnonzero(np.diff(soc) <= 0)
    if bad.size:
        k = int(bad[0]) + 1
        how = "reversed" if soc.size > 1 and np.all(np.diff(soc) < 0) else "not strictly ascending"
        raise c.fail(f"{p}.soc[{k}]", f"{soc[k]:g} after {soc[k - 1]:g}: the SOC grid is {how}; write every "
                                      "list of the table in ascending SOC order")
    n = soc.size
    v_lo, v_hi = VOLTAGE_RANGE_V
    for key, (lo, lo_open) in _TABLE_LISTS.items():
        if tab.get(key) is None:
            continue
        hi = v_hi if key in _OCV_KEYS else None
        a = c.numbers(tab[key], f"{p}.{key}", n=n, lo=lo, lo_open=lo_open, hi=hi,
                      what=" V (one cell)" if key in _OCV_KEYS else "")
        if key in _OCV_KEYS:
            _check_rising(c, a, soc, f"{p}.{key}")


def _check_rising(c: _Checker, ocv_V: np.ndarray, soc: np.ndarray, path: str) -> None:
    """OCV must not fall with SOC by more than :data:`OCV_FALL_TOLERANCE_V` below its running maximum."""
    ok = np.isfinite(ocv_V)
    v, s, idx = ocv_V[ok], soc[ok], np.flatnonzero(ok)
    if v.size < 2:
        return
    peak = np.maximum.accumulate(v)
    fall = peak - v
    over = np.flatnonzero(fall > OCV_FALL_TOLERANCE_V)
    if over.size:
        k = int(over[0])
        j = int(np.argmax(v[:k + 1]))
        raise c.fail(f"{path}[{idx[k]}]", f"OCV falls with SOC: {v[j]:.4g} V at SOC {s[j]:g}, {v[k]:.4g} V at "
                                         f"SOC {s[k]:g} ({1000 * fall[k]:.0f} mV lower; up to "
                                         f"{1000 * OCV_FALL_TOLERANCE_V:.0f} mV is accepted as noise). "
                                         "Is the list reversed?")


def _check_blocks(c: _Checker, d: Mapping) -> None:
    lo_T, hi_T = TEMPERATURE_RANGE_C
    arrh = c.mapping(d.get("arrhenius"), "arrhenius")
    if arrh is not None:
        c.number(arrh.get("ea_J_per_mol"), "arrhenius.ea_J_per_mol", nullable=True)
        c.number(arrh.get("ea_stderr_J_per_mol"), "arrhenius.ea_stderr_J_per_mol", nullable=True, lo=0.0)
        c.number(arrh.get("t_ref_C"), "arrhenius.t_ref_C", nullable=True, lo=lo_T, hi=hi_T, what=" degC")
        els = c.mapping(arrh.get("elements"), "arrhenius.elements")
        for name, el in (els or {}).items():
            ep = f"arrhenius.elements.{name}"
            if isinstance(el, Mapping):
                c.number(el.get("ea_J_per_mol"), f"{ep}.ea_J_per_mol", nullable=True)
                c.number(el.get("ea_stderr_J_per_mol"), f"{ep}.ea_stderr_J_per_mol", nullable=True, lo=0.0)
            else:
                c.number(el, ep, nullable=True)
    thermal = c.mapping(d.get("thermal"), "thermal")
    for key in ("heat_capacity_J_per_K", "thermal_resistance_K_per_W"):
        if thermal is not None:
            c.number(thermal.get(key), f"thermal.{key}", nullable=True, lo=0.0, lo_open=True)
    lim = d.get("voltage_limits_V")
    if lim is not None:
        v = c.numbers(lim, "voltage_limits_V", lo=VOLTAGE_RANGE_V[0], lo_open=True, hi=VOLTAGE_RANGE_V[1],
                      what=" V (one cell)")
        if v.size != 2:
            raise c.fail("voltage_limits_V", f"expected [v_min, v_max], got {v.size} values")
        if np.all(np.isfinite(v)) and v[0] >= v[1]:
            raise c.fail("voltage_limits_V", f"[{v[0]:g}, {v[1]:g}]: v_min must be below v_max (reversed?)")
    hyst = c.mapping(d.get("hysteresis"), "hysteresis")
    if hyst is not None:
        c.number(hyst.get("soc_scale"), "hysteresis.soc_scale", nullable=True, lo=0.0,
                 what=" (a fraction of the capacity)")
    cd = c.mapping(d.get("current_dependence"), "current_dependence")
    for name, el in (cd or {}).items():
        ep = f"current_dependence.{name}"
        el = c.mapping(el, ep, nullable=False)
        if el.get("c_rate") is None or el.get("factor") is None:
            raise c.fail(ep, "needs 'c_rate' and 'factor' lists")
        c.numbers(el["c_rate"], f"{ep}.c_rate", nullable=False, lo=0.0)
        c.nested_numbers(el["factor"], f"{ep}.factor")
    for key in ("validation", "source_files"):
        if d.get(key) is not None:
            c.sequence(d[key], key)
