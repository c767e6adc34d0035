"""Validation: the fitted cell model simulated on the measured current (METHOD.md §4).

:func:`validate` simulates the fitted :class:`cyclerkit.cell.ecm.CellModel`
(SOC- and temperature-dependent, with the thermal model where identified) on
the whole measured current of each input file and reports the voltage RMSE
and max error (mV), over the whole record, within the measured OCV range and
over the pulse sets (:func:`pulse_sets`, each from its relaxed start).
Logging gaps that skip charge and the end of each long rest restart the
simulation at the SOC of the measured record (:func:`simulation_segments`), so
coulomb-count drift does not accumulate over a 20 h test.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import pandas as pd

from ..errors import DataError
from .analysis import TestAnalysis
from .result import CharacterisationResult, parameters_dict


def fitted_model(result: CharacterisationResult):
    """The :class:`cyclerkit.cell.ecm.CellModel` of *result*'s tables (without the validation block).

    Raises :class:`DataError`, ``ValueError`` or ``KeyError`` when the tables cannot make a model.
    """
    from ..cell import ecm
    return ecm.CellModel.from_parameters(parameters_dict(result, include_validation=False))


def simulation_segments(t: np.ndarray, soc: np.ndarray, gap_s: float = 60.0,
                             steps: pd.DataFrame | None = None, resync_rest_s: float | None = 600.0):
    """Stretches simulated from the record's SOC: split at logging gaps where charge
    was skipped, and (with *steps*) at the end of every rest of >= *resync_rest_s*
    (RC states relaxed there), so that coulomb-count differences between the
    simulator's hold-until-next-sample rule and the trace's trapezoid rule on
    coarsely logged records (60 s) do not accumulate over a whole test."""
    dt = np.diff(t)
    med = float(np.median(dt[dt > 0])) if (dt > 0).any() else 1.0
    gap = (dt > max(gap_s, 20 * med))
    cut = set((np.nonzero(gap)[0] + 1).tolist())
    if steps is not None and resync_rest_s is not None:
        kinds = steps["kind"].astype(str).to_numpy()
        long_rest = (kinds == "rest") & (steps["duration_s"].to_numpy(float) >= resync_rest_s)
        cut |= {int(x) - 1 for x in steps["stop_row"].to_numpy()[long_rest] if 0 < int(x) - 1 < t.size}
    edges = np.array(sorted({0, t.size} | cut))
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:]) if b - a >= 2]


def edge_samples(time_s: np.ndarray, current_A: np.ndarray, step_starts: np.ndarray | None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The current a simulator should see: ``(time, current, original)`` with a sample
    inserted just after the last sample of every step carrying the next step's current
    (*original* marks the logged samples).

    :func:`cyclerkit.cell.ecm.simulate` holds each sample's current until the next sample,
    but a cycler logs the last sample of a step at its end: the next step's current flows
    from there, even when its first sample comes a minute later (a rest logged every 60 s
    after a CC step).  The same rule counts the SOC (:func:`.segment.interval_charge_Ah`)
    and the pulse-set fits (:mod:`.rc_pulse_set`)."""
    t = np.asarray(time_s, float)
    i = np.asarray(current_A, float)
    if step_starts is None or t.size < 2:
        return t, i, np.ones(t.size, bool)
    st = np.asarray(step_starts, int)
    st = st[(st >= 1) & (st < t.size)]
    st = st[t[st] > t[st - 1]]
    if not st.size:
        return t, i, np.ones(t.size, bool)
    eps = np.minimum(1e-3, 0.01 * (t[st] - t[st - 1]))
    tt = np.insert(t, st, t[st - 1] + eps)
    ii = np.insert(i, st, i[st])
    orig = np.insert(np.ones(t.size, bool), st, False)
    return tt, ii, orig


def simulate_rows(model, time_s: np.ndarray, current_A: np.ndarray, a: int, b: int, steps: pd.DataFrame | None,
                  **kw) -> np.ndarray:
    """Voltage (V) of *model* simulated on rows ``[a, b)`` with the step-edge current rule of
    :func:`edge_samples`; keyword arguments go to :func:`cyclerkit.cell.ecm.simulate`."""
    from ..cell import ecm
    starts = steps["start_row"].to_numpy(int) - a if steps is not None else None
    tt, ii, orig = edge_samples(time_s[a:b], current_A[a:b], starts)
    if "ambient_C" in kw and np.ndim(kw["ambient_C"]):
        amb = np.asarray(kw["ambient_C"], float)
        kw["ambient_C"] = np.interp(tt, time_s[a:b], amb)
    return ecm.simulate(model, tt, ii, **kw).voltage_V[orig]


def validate(result: CharacterisationResult, partial: bool, *,
             on_test: Callable[[TestAnalysis], None] | None = None) -> None:
    """Simulate the fitted model on each test's measured current; fills ``result.model``,
    ``result.validation`` (one row per input file) and ``result.validation_traces``.

    *on_test(test)* is called after each test.  A model that cannot be built is a
    :class:`DataError` (a flag under *partial*).
    """
    try:
        model = fitted_model(result)
    except (DataError, ValueError, KeyError) as exc:
        msg = f"validation: the fitted model could not be built: {exc}"
        if not partial:
            raise DataError(msg) from exc
        result.flags.append(msg)
        return
    result.model = model
    use_thermal = bool(result.thermal.identifiable)
    rows = []
    for t in result.tests:
        if t.soc is not None and t.table is not None:
            rows += _validate_test(result, t, model, use_thermal)
        if on_test is not None:
            on_test(t)
    result.validation = pd.DataFrame(rows, columns=["file", "temperature_C", "rmse_mV", "max_error_mV",
                                                    "n_samples", "rmse_in_ocv_range_mV", "ocv_soc_range",
                                                    "rmse_pulses_mV", "n_pulse_samples"])


def record_arrays(t: TestAnalysis) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Time (s), current (A, + = charge), voltage (V) and measured cell temperature (degC, or
    None without a temperature column) of a test's record, as float arrays."""
    df = t.df
    col = t.temperature_column
    return (df["test_time_second"].to_numpy(float), df["current_ampere"].to_numpy(float),
            df["voltage_volt"].to_numpy(float), df[col].to_numpy(float) if col is not None else None)


def _validate_test(result: CharacterisationResult, t: TestAnalysis, model, use_thermal: bool) -> list[dict]:
    """Validation rows of *t* (one per input file); its decimated trace into ``result.validation_traces``."""
    rows = []
    df = t.df
    time, cur, v, Tm = record_arrays(t)
    amb = df["ambient_temperature_celsius"].to_numpy(float) if "ambient_temperature_celsius" in df.columns \
        else None
    sim = np.full(v.size, np.nan)
    for a, b in simulation_segments(time, t.soc, steps=t.steps):
        ta = t.temperature_C
        if amb is not None and np.isfinite(amb[a:b]).any():
            ta = float(np.nanmean(amb[a:b]))
        elif Tm is not None and t.temperature_column != "ambient_temperature_celsius" and np.isfinite(Tm[a:b]).any():
            ta = float(np.nanmin(Tm[a:b]))
        t0 = float(Tm[a]) if Tm is not None and np.isfinite(Tm[a]) else ta
        sim[a:b] = simulate_rows(model, time, cur, a, b, t.steps, soc0=float(t.soc[a]), temperature0_C=t0,
                                 ambient_C=ta, thermal=use_thermal and Tm is not None)
    err = (sim - v) * 1e3
    # also over the SOC range the OCV table was measured on (outside it the model extrapolates)
    ps = t.ocv_points["soc"].to_numpy(float) if t.ocv_points is not None and len(t.ocv_points) else None
    # the SOC range of the measured (relaxed) rests: beyond it the model holds the last OCV
    lo = np.nanmin(ps) if ps is not None else -np.inf
    hi = np.nanmax(ps) if ps is not None else np.inf
    in_range = (t.soc >= lo - 1e-6) & (t.soc <= hi + 1e-6)
    pulse_err = []
    for a, b in pulse_sets(t.steps):
        if not (in_range[a] and in_range[b - 1]):
            continue
        ta = t.temperature_C
        t0 = float(Tm[a]) if Tm is not None and np.isfinite(Tm[a]) else ta
        vs = simulate_rows(model, time, cur, a, b, t.steps, soc0=float(t.soc[a]), temperature0_C=t0, ambient_C=ta,
                           thermal=use_thermal and Tm is not None)
        pulse_err.append((vs - v[a:b]) * 1e3)
    pulse_err = np.concatenate(pulse_err) if pulse_err else np.zeros(0)
    pulse_err = pulse_err[np.isfinite(pulse_err)]
    for fi in np.unique(t.file_index):
        m = (t.file_index == fi) & np.isfinite(err)
        if not m.any():
            continue
        mr = m & in_range
        name = result.source_files[fi] if fi < len(result.source_files) else str(fi)
        rows.append({"file": name, "temperature_C": t.temperature_C,
                     "rmse_mV": float(np.sqrt(np.mean(err[m] ** 2))),
                     "max_error_mV": float(np.max(np.abs(err[m]))), "n_samples": int(m.sum()),
                     "rmse_in_ocv_range_mV": float(np.sqrt(np.mean(err[mr] ** 2))) if mr.any() else np.nan,
                     "ocv_soc_range": f"{lo:.3f}..{hi:.3f}",
                     "rmse_pulses_mV": float(np.sqrt(np.mean(pulse_err ** 2))) if pulse_err.size else np.nan,
                     "n_pulse_samples": int(pulse_err.size)})
    # decimated trace for the plots
    step = max(1, v.size // 20000)
    result.validation_traces[t.label] = pd.DataFrame({"time_s": time[::step], "voltage_V": v[::step],
                                                      "model_V": sim[::step], "error_mV": err[::step]})
    return rows


def pulse_sets(steps: pd.DataFrame | None, long_rest_s: float = 600.0) -> list[tuple[int, int]]:
    """Row ranges ``[a, b)`` of the pulse sets: from the first pulse after a
    long rest (the cell relaxed, so the RC states start at zero) through the
    short rests between pulses to the end of the rest after the last pulse.
    This is where a 2-RC model is meant to be accurate, unlike hour-long CC
    steps whose slow diffusion no 2-RC model holds."""
    if steps is None or not len(steps) or "kind" not in steps.columns:
        return []
    kinds = steps["kind"].astype(str).to_numpy()
    dur = steps["duration_s"].to_numpy(float)
    a = steps["start_row"].to_numpy(int)
    b = steps["stop_row"].to_numpy(int)
    # a logging gap (charge moved while nothing was recorded) ends a set
    gap = steps["gap_before"].to_numpy(bool) if "gap_before" in steps.columns else np.zeros(len(kinds), bool)
    out = []
    k = 1
    while k < len(kinds):
        if kinds[k].startswith("pulse") and kinds[k - 1] == "rest" and dur[k - 1] >= long_rest_s and not gap[k]:
            j = k
            while j + 1 < len(kinds) and not gap[j + 1] and (
                    kinds[j + 1].startswith("pulse") or (kinds[j + 1] == "rest" and dur[j + 1] < long_rest_s)):
                j += 1
            if j + 1 < len(kinds) and kinds[j + 1] == "rest" and not gap[j + 1]:
                j += 1                     # and the relaxation after the last pulse
            out.append((int(a[k]), int(b[j])))
            k = j + 1
        else:
            k += 1
    return out
