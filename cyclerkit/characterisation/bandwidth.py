"""Bandwidth per SOC: measured, the fitted model's as the data would show it, and analytic.

The bandwidth (METHOD.md §4) is read from the amplitude spectrum of the
normalised response to a current step (:mod:`.spectrum`).  What a rest shows
depends on what came before it and on how it was logged: after a 30 s pulse
the slow pair has barely charged (its share of the relaxation is ``R_k (1 -
exp(-t_p / tau_k))``, not ``R_k``), a rest logged every 60 s starts a minute
after the edge (the fast pair is gone), a 40 s rest cannot settle a 500 s
pair.  Comparing a measured bandwidth with the model's steady-state step
response therefore compares different things (the 30x differences and step
jumps between neighbouring SOC of earlier versions).  Per analysed rest:

``bandwidth_Hz``
    measured: the rest's own samples through :func:`.spectrum.response_spectrum`;
``bandwidth_model_Hz``
    the fitted model's relaxation after the same pulse, sampled at the same
    times and put through the same pipeline: where it differs from the
    measured value the model does not follow the data there;
``bandwidth_analytic_Hz``
    the same relaxation without sampling or record limits, from the fitted
    pairs analytically (``Y(f) = sum a_k tau_k / (1 + j 2 pi f tau_k)``, the
    partial-fraction form of ``(Z(0) - Z(f)) / (j 2 pi f)``): where the
    model-as-measured value differs from it, the sampling or the record
    length distorts the measurement;
``band_low_Hz``, ``band_high_Hz``
    the band the rest resolves: ``1 / record length`` to the Nyquist limit
    ``1 / (2 dt)`` of the logging right after the edge.

Per table row the rest with the widest resolved band whose analytic crossing
lies inside its band is used (the rests after the longest pulses first: they
are the paper's step responses); ``bandwidth_source`` names it.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
from scipy.optimize import brentq

from . import spectrum as _spectrum
from .analysis import TestAnalysis


def relaxation_amplitudes(r_ohm, tau_s, pulse_s: float) -> np.ndarray:
    """Share of each pair in the relaxation after a constant pulse of *pulse_s* s from rest:
    ``R_k (1 - exp(-t_p / tau_k))`` (ohm)."""
    r = np.asarray(r_ohm, float)
    tau = np.asarray(tau_s, float)
    return r * -np.expm1(-float(pulse_s) / tau)


def analytic_bandwidth(r_ohm, tau_s, pulse_s: float, *, threshold: float = _spectrum.DEFAULT_THRESHOLD) -> float:
    """Bandwidth (Hz) of the normalised relaxation ``sum a_k exp(-t/tau_k)`` after a pulse of
    *pulse_s* s (amplitudes :func:`relaxation_amplitudes`): where ``|Y(f)| / Y(0)`` falls to
    *threshold*.  ``pulse_s = inf`` gives the step response (``a_k = R_k``)."""
    r, tau = np.asarray(r_ohm, float), np.asarray(tau_s, float)
    ok = np.isfinite(r) & np.isfinite(tau) & (r > 0) & (tau > 0)
    if not ok.any():
        return np.nan
    a = relaxation_amplitudes(r[ok], tau[ok], pulse_s) if np.isfinite(pulse_s) else r[ok]
    tau = tau[ok]
    y0 = float(np.sum(a * tau))
    if not np.isfinite(y0) or y0 <= 0:
        # no relaxation to speak of (a pulse of zero length, or amplitudes that cancel)
        return np.nan

    def mag(f):
        return float(np.abs(np.sum(a * tau / (1 + 2j * np.pi * f * tau)))) / y0 - threshold
    lo, hi = 1e-6 / tau.max(), 1e3 / tau.min()
    if mag(lo) < 0:
        return lo
    return float(brentq(mag, lo, hi, xtol=1e-12, rtol=1e-10))


def model_as_measured(time_s: np.ndarray, r_ohm, tau_s, pulse_s: float, t_edge_s: float, *,
                      threshold: float = _spectrum.DEFAULT_THRESHOLD) -> _spectrum.SpectrumResult:
    """The model's relaxation ``sum a_k exp(-(t - t_edge) / tau_k)`` sampled at the rest's
    times *time_s* and put through :func:`.spectrum.response_spectrum` like the data."""
    r, tau = np.asarray(r_ohm, float), np.asarray(tau_s, float)
    ok = np.isfinite(r) & np.isfinite(tau) & (r > 0) & (tau > 0)
    a = relaxation_amplitudes(r[ok], tau[ok], pulse_s)
    t = np.asarray(time_s, float)
    y = np.exp(-(t[:, None] - t_edge_s) / tau[None, :]) @ a
    return _spectrum.response_spectrum(t, y, threshold=threshold)


def _pairs_at(tab: pd.DataFrame, soc: float, n_rc: int) -> tuple[np.ndarray, np.ndarray]:
    g = tab["soc"].to_numpy(float)
    r, tau = [], []
    for k in range(1, n_rc + 1):
        for col, out in ((f"r{k}_ohm", r), (f"tau{k}_s", tau)):
            y = tab[col].to_numpy(float) if col in tab.columns else np.full(g.size, np.nan)
            ok = np.isfinite(y)
            out.append(float(np.interp(soc, g[ok], y[ok])) if ok.any() else np.nan)
    return np.asarray(r), np.asarray(tau)


def rest_bandwidths(test: TestAnalysis, tab: pd.DataFrame, n_rc: int, threshold: float) -> pd.DataFrame:
    """Per analysed rest (``test.spectra``): measured, model-as-measured and analytic bandwidth,
    the resolved band and the pulse before it."""
    sp = test.spectra
    if sp is None or not len(sp):
        return pd.DataFrame()
    st = test.steps.set_index(test.steps["step"].astype(int))
    t_all = test.df["test_time_second"].to_numpy(float)
    rows = []
    for _, row in sp.iterrows():
        k = int(row["step"])
        if k not in st.index or k - 1 not in st.index:
            continue
        a, b = int(st.loc[k, "start_row"]), int(st.loc[k, "stop_row"])
        pulse_s = float(st.loc[k - 1, "duration_s"])
        t_edge = float(t_all[a - 1]) if a > 0 else float(t_all[a])
        r, tau = _pairs_at(tab, float(row["soc"]), n_rc)
        an = analytic_bandwidth(r, tau, pulse_s, threshold=threshold)
        try:
            mm = model_as_measured(t_all[a:b], r, tau, pulse_s, t_edge, threshold=threshold).bandwidth_Hz
        except (ValueError, FloatingPointError):
            mm = np.nan
        lo = float(row["f_resolution_Hz"])
        hi = float(row["f_nyquist_Hz"]) if np.isfinite(row["f_nyquist_Hz"]) else 0.5 / max(float(row["dt_s"]), 1e-9)
        rows.append({"step": k, "soc": float(row["soc"]), "pulse_s": pulse_s, "measured_Hz": float(row["bandwidth_Hz"]),
                     "model_Hz": mm, "analytic_Hz": an, "band_low_Hz": lo, "band_high_Hz": hi,
                     "inside": bool(np.isfinite(an) and lo <= an <= hi), "limit": str(row.get("limit", ""))})
    return pd.DataFrame(rows)


def bandwidth_columns(out: pd.DataFrame, test: TestAnalysis, grid: np.ndarray, n_rc: int, threshold: float,
                      max_extrapolation: float) -> None:
    """``bandwidth_Hz``, ``tau_min_s``, ``bandwidth_model_Hz``, ``bandwidth_analytic_Hz``,
    ``bandwidth_impedance_Hz``, ``band_low_Hz``, ``band_high_Hz``, ``bandwidth_source`` of the
    table *out* (module docstring)."""
    for c in ("bandwidth_Hz", "tau_min_s", "bandwidth_model_Hz", "bandwidth_analytic_Hz", "band_low_Hz",
              "band_high_Hz"):
        out[c] = np.nan
    out["bandwidth_source"] = ""
    rs = out[[f"r{k}_ohm" for k in range(1, n_rc + 1)]].to_numpy(float)
    ts = out[[f"tau{k}_s" for k in range(1, n_rc + 1)]].to_numpy(float)
    out["bandwidth_impedance_Hz"] = [_spectrum.impedance_bandwidth(rs[i], ts[i], threshold=threshold)
                                     for i in range(grid.size)]
    rb = rest_bandwidths(test, out, n_rc, threshold)
    test.rest_bandwidths = rb
    if not len(rb):
        return
    # plain arrays in the loop, written to the table once (per-cell .loc writes cost ~1 ms each)
    names = ("band_low_Hz", "band_high_Hz", "bandwidth_Hz", "tau_min_s", "bandwidth_model_Hz",
             "bandwidth_analytic_Hz")
    cols = {c: out[c].to_numpy(float).copy() for c in names}
    source = out["bandwidth_source"].to_numpy(object).copy()
    r_soc = rb["soc"].to_numpy(float)
    r_lo, r_hi = rb["band_low_Hz"].to_numpy(float), rb["band_high_Hz"].to_numpy(float)
    r_meas, r_model = rb["measured_Hz"].to_numpy(float), rb["model_Hz"].to_numpy(float)
    r_an, r_pulse = rb["analytic_Hz"].to_numpy(float), rb["pulse_s"].to_numpy(float)
    r_inside, r_step = rb["inside"].to_numpy(bool), rb["step"].to_numpy()
    for j, g in enumerate(grid):
        near = np.flatnonzero(np.abs(r_soc - g) <= max(max_extrapolation, 0.06))
        if not near.size:
            continue
        # the band resolved at this SOC: every rest near it
        cols["band_low_Hz"][j] = float(np.nanmin(r_lo[near]))
        cols["band_high_Hz"][j] = float(np.nanmax(r_hi[near]))
        use = near[r_inside[near] & np.isfinite(r_meas[near])]
        if not use.size:
            continue
        # the rests after the longest pulses (the step responses), the nearest in SOC among them
        use = use[r_pulse[use] >= 0.5 * np.nanmax(r_pulse[use])]
        k = int(use[int(np.argmin(np.abs(r_soc[use] - g)))])
        cols["bandwidth_Hz"][j] = r_meas[k]
        cols["tau_min_s"][j] = 1.0 / r_meas[k]
        cols["bandwidth_model_Hz"][j] = r_model[k]
        cols["bandwidth_analytic_Hz"][j] = r_an[k]
        source[j] = f"rest step {int(r_step[k])} after a {r_pulse[k]:.4g} s step"
    for c in names:
        out[c] = cols[c]
    out["bandwidth_source"] = source
