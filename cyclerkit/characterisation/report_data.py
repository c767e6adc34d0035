"""Compact data a characterisation report draws that the tables do not hold.

:func:`write_report_data` writes, into ``<out>/report_data/`` (each file atomically):

* ``context.json``: per test its files with what the reader learnt (format, cell id, channel,
  start time, units, warnings), temperature and its source, protocol, capacity estimate and
  flags; the result's flags; the Arrhenius fits (reference resistance per SOC, points, notes);
* ``records.parquet``: each raw record decimated to a min/max envelope (``test``, ``file``,
  ``time_s``, ``voltage_V``, ``current_A``, ``temperature_C``, ``soc``), a few thousand rows
  whatever the record length, every step edge kept;
* ``steps.parquet``: the detected steps (``test``, ``step``, ``kind``, ``t_start_s``,
  ``t_end_s``, ``current_mean_A``);
* ``edges.parquet``: the R0 current edges (pulse marks): ``test``, ``t_edge_s``, ``soc``,
  ``r0_ohm``, ``direction``, ``edge``, ``flag``;
* ``ocv_points.parquet``: the measured OCV points (``test``, ``soc``, ``ocv_V``, ``branch``);
* ``relaxations.parquet``: the measured relaxation of every RC fit with its fitted curve,
  log-decimated (``test``, ``step``, ``soc``, ``direction``, ``method``, ``time_s`` from the
  current edge, ``voltage_V``, ``model_V``, ``tau_lo_s``, ``tau_hi_s``);
* ``spectra.parquet``: the normalised amplitude spectrum of every relaxation after a pulse or
  CC step and the fitted model's (``test``, ``step``, ``soc``, ``frequency_Hz``, ``amplitude``,
  ``model_amplitude``, ``bandwidth_Hz``, ``limit``, ``threshold``, ``f_resolution_Hz``,
  ``f_nyquist_Hz``), log-decimated in frequency;
* ``validation.parquet``: the validation trace decimated to a min/max envelope of the error
  (``test``, ``time_s``, ``voltage_V``, ``model_V``, ``error_mV``, ``soc``, ``in_ocv_range``).

Nothing here is needed to use the fitted model; a piece the result cannot give (a stage that
failed under ``partial``) is left out and :mod:`cyclerkit.reports` says so.
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import atomic_path, jsonable, write_text_atomic

#: Sub-folder of the output folder holding the report data.
FOLDER = "report_data"
#: Buckets of the min/max envelope of a record or a validation trace.
ENVELOPE_BUCKETS = 1500
#: Samples kept per relaxation and frequencies kept per spectrum.
RELAXATION_POINTS = 120
SPECTRUM_POINTS = 200

_log = logging.getLogger("cyclerkit")


def envelope_indices(values: list[np.ndarray], n_buckets: int = ENVELOPE_BUCKETS,
                     keep: np.ndarray | None = None) -> np.ndarray:
    """Row indices keeping the minimum and maximum of each of *values* in each of *n_buckets*
    equal runs of rows, the first and last row, and the rows in *keep* (sorted, unique).

    A pulse of a few samples in a million-row record stays visible at full height."""
    n = len(values[0]) if values else 0
    if n <= 4 * n_buckets:
        return np.arange(n)
    size = int(np.ceil(n / n_buckets))
    base = np.arange(n_buckets) * size
    out = [np.array([0, n - 1]), base[base < n]]
    for v in values:
        # equal buckets of `size` rows, the last one padded with NaN
        pad = np.full(size * n_buckets, np.nan)
        pad[:n] = np.asarray(v, float)
        blocks = pad.reshape(n_buckets, size)
        ok = np.isfinite(blocks)
        finite = ok.any(axis=1)
        lo = np.argmin(np.where(ok, blocks, np.inf), axis=1)
        hi = np.argmax(np.where(ok, blocks, -np.inf), axis=1)
        out += [(base + lo)[finite], (base + hi)[finite]]
    if keep is not None and len(keep):
        out.append(np.asarray(keep, int))
    idx = np.unique(np.concatenate(out))
    return idx[(idx >= 0) & (idx < n)]


def _test_context(result: Any, t: Any) -> dict:
    df = t.df
    time = df["test_time_second"].to_numpy(float) if "test_time_second" in df.columns else np.zeros(0)
    files = []
    fi = np.asarray(getattr(t, "file_index", np.zeros(len(df), int)))
    for k, m in enumerate(getattr(t, "metadata", []) or []):
        d = m.to_dict() if hasattr(m, "to_dict") else {}
        d.pop("extra", None)
        d.pop("column_map", None)
        rows = np.flatnonzero(fi == np.unique(fi)[k]) if k < len(np.unique(fi)) else np.zeros(0, int)
        d["n_rows"] = int(rows.size)
        d["duration_s"] = float(time[rows[-1]] - time[rows[0]]) if rows.size and time.size else None
        files.append(d)
    proto = getattr(t, "protocol", None)
    cap = getattr(t, "capacity", None)
    count = lambda x: 0 if x is None else int(len(x))  # noqa: E731
    return {"label": t.label, "temperature_C": t.temperature_C, "temperature_source": t.temperature_source,
            "temperature_column": getattr(t, "temperature_column", None), "files": list(t.files),
            "sources": files, "n_rows": int(len(df)),
            "duration_s": float(time[-1] - time[0]) if time.size else None,
            "protocol": None if proto is None else {
                "kind": getattr(proto, "kind", None), "directions": getattr(proto, "directions", None),
                "n_pulses": getattr(proto, "n_pulses", None), "notes": list(getattr(proto, "notes", []))},
            "capacity": None if cap is None else {"capacity_Ah": getattr(cap, "capacity_Ah", None),
                                                  "method": getattr(cap, "method", None),
                                                  "notes": list(getattr(cap, "notes", []))},
            "counts": {"ocv_points": count(t.ocv_points), "r0_edges": count(t.r0_points),
                       "rc_fits": count(t.rc_fits), "arx_fits": count(getattr(t, "arx_fits", None)),
                       "spectra": count(t.spectra)},
            "flags": list(t.flags)}


def context(result: Any) -> dict:
    """The context.json content (plain JSON types)."""
    arr = {}
    for e, f in (getattr(result, "arrhenius", None) or {}).items():
        arr[e] = {"ea_J_per_mol": f.ea_J_per_mol, "ea_stderr_J_per_mol": f.ea_stderr_J_per_mol,
                  "t_ref_C": f.t_ref_C, "soc": f.soc, "r_ref_ohm": f.r_ref_ohm,
                  "temperatures_C": f.temperatures_C, "n_points": f.n_points, "rmse_ln": f.rmse_ln,
                  "notes": list(getattr(f, "notes", []))}
    th = getattr(result, "thermal", None)
    return jsonable({"capacity_Ah": result.capacity_Ah, "n_rc": result.n_rc, "t_ref_C": result.t_ref_C,
                      "flags": list(result.flags), "tests": [_test_context(result, t) for t in result.tests],
                      "arrhenius": arr,
                      "thermal_report": th.report() if th is not None and hasattr(th, "report") else None})


def _record_frame(t: Any) -> pd.DataFrame | None:
    df = t.df
    if not {"test_time_second", "voltage_volt", "current_ampere"} <= set(df.columns):
        return None
    time = df["test_time_second"].to_numpy(float)
    v = df["voltage_volt"].to_numpy(float)
    i = df["current_ampere"].to_numpy(float)
    col = getattr(t, "temperature_column", None)
    temp = df[col].to_numpy(float) if col is not None and col in df.columns else None
    keep = None
    if t.steps is not None and len(t.steps):
        a = t.steps["start_row"].to_numpy(int)
        keep = np.concatenate((a, np.maximum(a - 1, 0), t.steps["stop_row"].to_numpy(int) - 1))
    idx = envelope_indices([v, i] + ([temp] if temp is not None else []), keep=keep)
    out = pd.DataFrame({"test": t.label, "file": np.asarray(t.file_index)[idx].astype(int),
                        "time_s": time[idx], "voltage_V": v[idx], "current_A": i[idx]})
    out["temperature_C"] = temp[idx] if temp is not None else np.nan
    out["soc"] = np.asarray(t.soc, float)[idx] if t.soc is not None and len(t.soc) == len(df) else np.nan
    return out


def _relaxations(t: Any) -> pd.DataFrame | None:
    from .rc_result import log_decimate
    from .rc_windows import relaxation_window
    fits = getattr(t, "rc_fit_objects", None) or {}
    if not fits or t.steps is None or t.rc_fits is None:
        return None
    pos = {int(s): k for k, s in enumerate(t.steps["step"].astype(int))}
    info = t.rc_fits.set_index("step")
    parts = []
    for step, fit in sorted(fits.items()):
        k = pos.get(int(step))
        if k is None or int(step) not in info.index or getattr(fit, "method", "relaxation") != "relaxation":
            continue
        try:
            w = relaxation_window(t.df, t.steps, k)
        except Exception as exc:  # noqa: BLE001 - a window the fit saw must be re-cut; never fail the run
            _log.debug("report data: relaxation of step %s: %s", step, exc)
            continue
        res = np.asarray(fit.residuals_V, float)
        if res.size != len(w["time_s"]):
            continue
        ts = np.asarray(w["time_s"], float) - w["t_edge_s"]
        idx = log_decimate(np.maximum(ts, 0.0), RELAXATION_POINTS)
        row = info.loc[int(step)]
        row = row.iloc[0] if isinstance(row, pd.DataFrame) else row
        v = np.asarray(w["voltage_V"], float)
        parts.append(pd.DataFrame({
            "test": t.label, "step": int(step), "soc": float(row["soc"]), "direction": str(row["direction"]),
            "method": "relaxation", "time_s": ts[idx], "voltage_V": v[idx], "model_V": (v - res)[idx],
            "tau_lo_s": float(fit.tau_bounds_s[0]), "tau_hi_s": float(fit.tau_bounds_s[1])}))
    return pd.concat(parts, ignore_index=True) if parts else None


def _spectra(t: Any, result: Any) -> pd.DataFrame | None:
    from . import spectrum as sp
    if t.spectra is None or not len(t.spectra) or t.steps is None:
        return None
    df, steps = t.df, t.steps
    tt = df["test_time_second"].to_numpy(float)
    vv = df["voltage_volt"].to_numpy(float)
    pos = {int(s): k for k, s in enumerate(steps["step"].astype(int))}
    fits = getattr(t, "rc_fit_objects", None) or {}
    tab = t.table
    thr = float(getattr(result, "spectrum_threshold", sp.DEFAULT_THRESHOLD))
    parts = []
    for row in t.spectra.itertuples():
        k = pos.get(int(row.step))
        if k is None or row.limit == "no_response":
            continue
        st = steps.iloc[k]
        a, b = int(st["start_row"]), int(st["stop_row"])
        res = sp.response_spectrum(tt[a:b], vv[a:b], threshold=thr)
        if res.frequency_Hz.size < 3:
            continue
        f, amp = res.frequency_Hz[1:], res.amplitude[1:]
        idx = np.unique(np.searchsorted(f, np.geomspace(f[0], f[-1], SPECTRUM_POINTS)).clip(0, f.size - 1))
        fit = fits.get(int(row.step))
        if fit is not None:
            r, tau = list(fit.r_ohm), list(fit.tau_s)
        elif tab is not None and len(tab):
            j = int(np.nanargmin(np.abs(tab["soc"].to_numpy(float) - row.soc)))
            n = int(result.n_rc)
            r = [tab[f"r{q}_ohm"].iloc[j] for q in range(1, n + 1) if f"r{q}_ohm" in tab.columns]
            tau = [tab[f"tau{q}_s"].iloc[j] for q in range(1, n + 1) if f"tau{q}_s" in tab.columns]
        else:
            r, tau = [], []
        ok = len(r) and np.all(np.isfinite(r)) and np.all(np.isfinite(tau)) and np.sum(r) > 0
        model = sp.model_response_spectrum(f[idx], r, tau) if ok else np.full(idx.size, np.nan)
        parts.append(pd.DataFrame({
            "test": t.label, "step": int(row.step), "soc": float(row.soc), "direction": str(row.direction),
            "frequency_Hz": f[idx], "amplitude": amp[idx], "model_amplitude": model,
            "bandwidth_Hz": float(row.bandwidth_Hz), "limit": str(row.limit), "threshold": thr,
            "f_resolution_Hz": float(row.f_resolution_Hz), "f_nyquist_Hz": float(row.f_nyquist_Hz),
            "model_from": "this rest's RC fit" if fit is not None else "table row nearest the SOC"}))
    return pd.concat(parts, ignore_index=True) if parts else None


def _validation(t: Any, result: Any) -> pd.DataFrame | None:
    tr = (getattr(result, "validation_traces", None) or {}).get(t.label)
    if tr is None or not len(tr):
        return None
    n = len(t.df)
    stride = max(1, n // 20000)  # the stride of the trace (validation.py)
    soc = np.asarray(t.soc, float)[::stride] if t.soc is not None and len(t.soc) == n else None
    soc = soc if soc is not None and len(soc) == len(tr) else np.full(len(tr), np.nan)
    lo, hi = -np.inf, np.inf
    v = result.validation
    if len(v) and "ocv_soc_range" in v.columns:
        rng = v.loc[v["temperature_C"] == t.temperature_C, "ocv_soc_range"]
        try:
            lo, hi = (float(x) for x in str(rng.iloc[0]).split(".."))
        except (ValueError, IndexError):
            pass
    err = tr["error_mV"].to_numpy(float)
    idx = envelope_indices([err, tr["voltage_V"].to_numpy(float)])
    out = tr.iloc[idx].reset_index(drop=True)
    out.insert(0, "test", t.label)
    out["soc"] = soc[idx]
    out["in_ocv_range"] = ~((soc[idx] < lo - 1e-6) | (soc[idx] > hi + 1e-6))
    return out


def _frames(result: Any) -> dict[str, list[pd.DataFrame]]:
    parts: dict[str, list[pd.DataFrame]] = {k: [] for k in ("records", "steps", "edges", "ocv_points",
                                                             "relaxations", "spectra", "validation")}
    for t in result.tests:
        makers = {
            "records": lambda: _record_frame(t),
            "steps": lambda: None if t.steps is None else t.steps[
                ["step", "kind", "t_start_s", "t_end_s", "current_mean_A"]].assign(test=t.label),
            "edges": lambda: None if t.r0_points is None or not len(t.r0_points) else t.r0_points[
                [c for c in ("t_edge_s", "soc", "r0_ohm", "direction", "edge", "flag") if c in t.r0_points]
            ].assign(test=t.label),
            "ocv_points": lambda: None if t.ocv_points is None or not len(t.ocv_points) else t.ocv_points[
                ["soc", "ocv_V", "branch"]].assign(test=t.label),
            "relaxations": lambda: _relaxations(t),
            "spectra": lambda: _spectra(t, result),
            "validation": lambda: _validation(t, result),
        }
        for name, make in makers.items():
            try:
                frame = make()
            except Exception as exc:  # noqa: BLE001 - report data is optional; the fit results are not
                _log.debug("report data %s of %s not written: %s", name, t.label, exc)
                frame = None
            if frame is not None and len(frame):
                parts[name].append(frame)
    return parts


def write_report_data(result: Any, out_dir: str | Path) -> list[Path]:
    """Write the report data of *result* into ``out_dir/report_data/``; returns the paths.

    Pieces the result does not hold are skipped (the report lists them as missing); a write
    error (full disk, permissions) raises :class:`~cyclerkit.errors.OutputError`.
    """
    folder = Path(out_dir) / FOLDER
    written = [write_text_atomic(folder / "context.json", json.dumps(context(result), indent=1))]
    for name, frames in _frames(result).items():
        if not frames:
            continue
        frame = pd.concat(frames, ignore_index=True, sort=False)
        with atomic_path(folder / f"{name}.parquet") as tmp:
            frame.to_parquet(tmp, index=False)
        written.append(folder / f"{name}.parquet")
    return written
