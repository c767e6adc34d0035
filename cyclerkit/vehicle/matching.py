"""How well a simplified procedure stands for the profile it replaces, and the
minimum level width it may use.

* :func:`match_report`: charge throughput, RMS, charge/discharge split,
  duration and peaks (relative errors, against :class:`Tolerances`), plus
  the time-weighted current histograms of both on the profile's bins and
  their total-variation distance ``TV = 1/2 sum |p - q|`` (0: identical
  distributions, 1: disjoint), and the mass in the tails (the outer 10 % of
  the current range on either side).
* :func:`min_pulse_for_window`: tau = 1 / bandwidth from the cell's tables
  over the SOC window the test covers (METHOD.md section 4), with the rule
  that picked it, instead of one median over every SOC and temperature.

Signs: cyclerkit's, current > 0 charges (the same functions serve power
procedures, values in W).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from ..errors import DataError
from .phases import current_statistics


@dataclass(frozen=True)
class Tolerances:
    """Matching tolerances of the simplified procedure against the profile.

    ``throughput_rel`` and ``rms_rel`` are relative (0.01 = 1 %);
    ``split_abs`` is the absolute error of the charge fraction of the
    throughput; ``duration_rel`` of the total duration.
    """

    throughput_rel: float = 0.01
    rms_rel: float = 0.02
    split_abs: float = 0.01
    duration_rel: float = 0.001


def _load(parameters: str | Path | dict) -> tuple[dict, str]:
    if isinstance(parameters, dict):
        return parameters, "<dict>"
    from ..cell.params_io import read_parameters  # UTF-8, JSON and value checks, ConfigError naming the file
    return read_parameters(parameters)


def min_pulse_from_parameters(parameters: str | Path | dict) -> tuple[float, str]:
    """tau = 1 / bandwidth from a ``parameters.json`` (median over the finite
    bandwidth_Hz entries of all tables; METHOD.md section 4).

    Raises
    ------
    DataError
        No finite positive ``bandwidth_Hz`` in the file.
    """
    doc, name = _load(parameters)
    vals = []
    for tab in doc.get("tables", []):
        for b in tab.get("bandwidth_Hz", []) or []:
            if b is not None and math.isfinite(float(b)) and float(b) > 0:
                vals.append(float(b))
    if not vals:
        raise DataError(f"{name}: no finite bandwidth_Hz in tables[]; give --min-pulse-s instead")
    bw = float(np.median(vals))
    return 1.0 / bw, f"1/median(bandwidth_Hz) = 1/{bw:.4g} Hz from {name} ({len(vals)} values)"


def min_pulse_for_window(parameters: str | Path | dict, soc_low: float, soc_high: float, *,
                         temperature_C: float = 25.0, margin: float = 0.05) -> tuple[float, str, dict[str, Any]]:
    """tau over the SOC window ``[soc_low, soc_high]`` the test covers.

    Rule: the median of 1/bandwidth over the table rows whose SOC lies in the
    window widened by *margin*, in the table nearest *temperature_C*; if that
    table has none there, over every table's rows in the window; if there is
    none either, the finite rows nearest the window (nearest temperature
    first).  Returns ``(tau_s, reason, detail)``; *detail* lists the values
    considered.

    Raises
    ------
    DataError
        No finite bandwidth anywhere in the file.
    """
    doc, name = _load(parameters)
    tabs = doc.get("tables", [])
    lo, hi = min(soc_low, soc_high) - margin, max(soc_low, soc_high) + margin

    def rows(tab: dict) -> list[tuple[float, float]]:
        out = []
        for s, b in zip(tab.get("soc", []), tab.get("bandwidth_Hz", []) or []):
            if b is not None and math.isfinite(float(b)) and float(b) > 0:
                out.append((float(s), 1.0 / float(b)))
        return out

    if not any(rows(t) for t in tabs):
        raise DataError(f"{name}: no finite bandwidth_Hz in tables[]; give --min-pulse-s instead")
    order = sorted(tabs, key=lambda t: abs(float(t.get("temperature_C", 25.0)) - temperature_C))
    near = order[0]
    picked = [(s, tau, float(near.get("temperature_C", 25.0))) for s, tau in rows(near) if lo <= s <= hi]
    how = f"the {float(near.get('temperature_C', 25.0)):g} degC table (nearest {temperature_C:g} degC)"
    if not picked:
        picked = [(s, tau, float(t.get("temperature_C", 25.0))) for t in tabs for s, tau in rows(t) if lo <= s <= hi]
        how = "all tables (none at the nearest temperature in the window)"
    if not picked:
        for t in order:
            r = rows(t)
            if r:
                dist = [min(abs(s - lo), abs(s - hi)) for s, _ in r]
                best = min(dist)
                picked = [(s, tau, float(t.get("temperature_C", 25.0))) for (s, tau), dd in zip(r, dist) if dd == best]
                how = f"the nearest SOC rows of the {float(t.get('temperature_C', 25.0)):g} degC table (none in the window)"
                break
    taus = [p[1] for p in picked]
    tau = float(np.median(taus))
    why = (f"median 1/bandwidth = {tau:.4g} s over SOC {soc_low:.3g}..{soc_high:.3g} (+-{margin:g}) from {how}, "
           f"{len(taus)} value(s) {min(taus):.3g}..{max(taus):.3g} s, {name}")
    detail = {"rule": "median of 1/bandwidth_Hz over the table rows in the test's SOC window",
              "soc_window": [soc_low, soc_high], "margin": margin, "temperature_C": temperature_C,
              "values": [{"soc": s, "tau_s": t, "temperature_C": T} for s, t, T in picked], "tau_s": tau,
              "median_all_s": min_pulse_from_parameters(doc)[0]}
    return tau, why, detail


def histogram_match(current_A: np.ndarray, duration_s: np.ndarray, step_current_A: Sequence[float],
                    step_duration_s: Sequence[float], bins: int = 20) -> dict[str, Any]:
    """Time-weighted histograms of profile and procedure on the profile's
    equal-width bins, their total-variation distance and tail masses."""
    i = np.asarray(current_A, float)
    d = np.asarray(duration_s, float)
    si = np.asarray(step_current_A, float)
    sd = np.asarray(step_duration_s, float)
    lo, hi = float(i.min()), float(i.max())
    if hi <= lo:
        lo, hi = lo - 0.5, hi + 0.5
    edges = np.linspace(lo, hi, bins + 1)
    p = np.histogram(i, bins=edges, weights=d)[0] / d.sum()
    # a procedure level exactly at the profile's peak belongs to the outer bin
    q = np.histogram(np.clip(si, lo, hi), bins=edges, weights=sd)[0] / sd.sum()
    tail = 0.1 * (hi - lo)

    def mass(x, w, m):
        return float(np.sum(w[m(x)]) / np.sum(w))

    return {"bin_edges": edges.tolist(), "profile": p.tolist(), "procedure": q.tolist(),
            "total_variation": float(0.5 * np.abs(p - q).sum()),
            "tail_low_profile": mass(i, d, lambda x: x <= lo + tail),
            "tail_low_procedure": mass(si, sd, lambda x: x <= lo + tail),
            "tail_high_profile": mass(i, d, lambda x: x >= hi - tail),
            "tail_high_procedure": mass(si, sd, lambda x: x >= hi - tail),
            "weighting": "time", "bins": bins}


def match_report(current_A: np.ndarray, duration_s: np.ndarray, steps: list, tolerances: Tolerances = Tolerances(),
                 bins: int = 20) -> dict[str, Any]:
    """Compare a procedure with the profile it replaces (relative errors are
    (procedure - profile) / profile)."""
    ref = current_statistics(current_A, duration_s)
    si = np.array([s.current_A for s in steps], float)
    sd = np.array([s.duration_s for s in steps], float)
    got = current_statistics(si, sd)

    def rel(a: float, b: float) -> float | None:
        # None (JSON null) where the profile value is 0 and a ratio is undefined
        return (a - b) / b if b else (0.0 if a == b else None)

    split_ref = ref["charge_Ah"] / ref["charge_throughput_Ah"] if ref["charge_throughput_Ah"] else 0.0
    split_got = got["charge_Ah"] / got["charge_throughput_Ah"] if got["charge_throughput_Ah"] else 0.0
    dur_ref = float(np.sum(duration_s))
    errors = {
        "charge_throughput_rel": rel(got["charge_throughput_Ah"], ref["charge_throughput_Ah"]),
        "rms_current_rel": rel(got["rms_current_A"], ref["rms_current_A"]),
        "charge_fraction_abs": split_got - split_ref,
        "charge_Ah_rel": rel(got["charge_Ah"], ref["charge_Ah"]),
        "discharge_Ah_rel": rel(got["discharge_Ah"], ref["discharge_Ah"]),
        "net_charge_Ah_abs": got["net_charge_Ah"] - ref["net_charge_Ah"],
        "duration_rel": rel(float(sd.sum()), dur_ref),
        "peak_discharge_rel": rel(got["peak_discharge_current_A"], ref["peak_discharge_current_A"]),
        "peak_charge_rel": rel(got["peak_charge_current_A"], ref["peak_charge_current_A"]),
    }

    def within(err: float | None, tol: float) -> bool:
        return err is not None and abs(err) <= tol

    checks = {
        "charge_throughput": within(errors["charge_throughput_rel"], tolerances.throughput_rel),
        "rms_current": within(errors["rms_current_rel"], tolerances.rms_rel),
        "charge_fraction": within(errors["charge_fraction_abs"], tolerances.split_abs),
        "duration": within(errors["duration_rel"], tolerances.duration_rel),
        # no level beyond the profile's own peaks (in either direction)
        "within_peaks": bool(got["peak_discharge_current_A"] <= ref["peak_discharge_current_A"] * (1 + 1e-9) + 1e-12
                             and got["peak_charge_current_A"] <= ref["peak_charge_current_A"] * (1 + 1e-9) + 1e-12),
    }
    keep = ("rms_current_A", "charge_throughput_Ah", "charge_Ah", "discharge_Ah", "net_charge_Ah",
            "peak_charge_current_A", "peak_discharge_current_A", "charging_s", "discharging_s")
    hist = histogram_match(current_A, duration_s, si, sd, bins=bins)
    return {
        "profile": {k: ref[k] for k in keep} | {"duration_s": dur_ref, "charge_fraction": split_ref},
        "procedure": {k: got[k] for k in keep} | {"duration_s": float(sd.sum()), "charge_fraction": split_got},
        "errors": errors, "tolerances": asdict(tolerances), "checks": checks,
        "within_tolerance": bool(all(checks.values())),
        "histogram": hist,
        "note": ("peaks are not matched by design: every level is held >= min_pulse_s, so short peaks are averaged; "
                 "no level exceeds the profile's peaks; the histogram's total-variation distance says how far the "
                 "level distribution is from the profile's (0 = same)"),
    }
