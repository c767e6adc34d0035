"""The flags of a characterisation in words a newcomer understands: what each means and what to
do about it.  :func:`explain_flags` maps the flag lines of the result (summary.txt,
report_data/context.json) to ``(flag, meaning, what to do)``; :func:`explain_bounds` says, per
test, why RC fit parameters sat at a bound, from the individual fits (pulses_<T>.csv)."""
from __future__ import annotations

import re

import numpy as np
import pandas as pd

#: (pattern, meaning, what to do); the first match wins.
RULES: tuple[tuple[str, str, str], ...] = (
    (r"had a parameter at a bound",
     "A fit parameter at a bound is one the data could not pin down: the fit pushed it to the edge of "
     "the range allowed (a time constant between 3 sampling intervals and a third of the rest; a "
     "resistance >= 0). Its value is then a limit, not a measurement, and its standard error means little.",
     "See 'Why fits hit a bound' below. Longer rests after the pulses (at least 3x the slowest time "
     "constant) and faster logging right after each edge (<= 1/10 of the fastest) let the fit resolve them."),
    (r"R0 edges left out",
     "Some current edges did not give a usable R0: the voltage was first logged long after the edge "
     "(the RC pairs had already moved it), the step was negative, or the value was far from the others.",
     "Usually harmless when most edges remain. Log at <= 1 s around every current step to keep them all."),
    (r"capacity not re-anchored",
     "SOC 0 could not be placed where the OCV reaches the lower voltage limit, because no rest follows "
     "the discharge to the lower cut-off: the capacity is the charge counted in the discharge.",
     "End the test with a discharge to the lower cut-off followed by a rest of >= 1 h to anchor SOC 0."),
    (r"SOC 0 put at the deepest discharge",
     "The SOC scale was stretched so that SOC 0 is the deepest discharge of all tests; the capacity "
     "therefore includes charge that the reference test did not deliver.",
     "Give --capacity-Ah if the rated or measured capacity is known."),
    (r"capacity .* between the OCV limits",
     "The capacity is the charge between the states where the OCV reaches the upper and lower voltage "
     "limits (extrapolated from the end of the CV charge and the rest after the cut-off).",
     "Nothing to do; --capacity-Ah overrides it."),
    (r"no temperature measured; 25 degC assumed",
     "The file has no temperature column and no --temperature was given: 25 °C was assumed.",
     "Give --temperature C for each file, or log the cell temperature."),
    (r"PyBaMM export skipped",
     "The PyBaMM parameter set could not be written from these tables (see the flag).",
     "The cyclerkit parameters.json is complete; the PyBaMM set needs values at every grid point."),
    (r"thermal parameters not identifiable|thermal",
     "The lumped thermal model (heat capacity, thermal resistance) needs a measured cell temperature "
     "that moves with the heat generated.",
     "Log a cell-surface thermocouple; a flat temperature in a climate chamber cannot identify it."),
    (r"Arrhenius",
     "An activation energy could not be fitted for this element.",
     "Test the same cell at two or more temperatures with the same protocol."),
    (r"SOC 1 left at the end of the CV charge",
     "SOC 1 stays at the end of the CV charge: the CV current tail was too short to extrapolate to the "
     "upper voltage limit.",
     "Usually harmless; a CV phase down to C/20 or lower anchors it better."),
    (r"extrapolated",
     "Rows outside the measured SOC range take the nearest measured value (hollow markers in the figures).",
     "Extend the test towards full and empty to measure them."),
)


def explain_flags(flags: list[str]) -> list[tuple[str, str, str]]:
    """(flag, meaning, what to do) for each flag; unknown flags keep an empty explanation."""
    out = []
    for f in flags:
        for pat, meaning, todo in RULES:
            if re.search(pat, f, flags=re.IGNORECASE):
                out.append((f, meaning, todo))
                break
        else:
            out.append((f, "", ""))
    return out


def flags_from_summary(text: str | None) -> list[str]:
    """The ``flags:`` list at the end of summary.txt."""
    if not text or "\nflags:" not in text:
        return []
    part = text.split("\nflags:", 1)[1]
    return [ln.strip()[2:].strip() for ln in part.splitlines() if ln.strip().startswith("- ")]


def _num(r: pd.Series, name: str) -> float:
    try:
        return float(r.get(name, np.nan))
    except (TypeError, ValueError):
        return np.nan


def explain_bounds(label: str, pulses: pd.DataFrame | None) -> list[tuple[str, str, str]]:
    """Why the RC fits of one test had parameters at a bound, grouped by cause."""
    if pulses is None or "at_bound" not in pulses.columns:
        return []
    f = pulses[pulses.get("method", pd.Series(["lmfit"] * len(pulses))).astype(str) == "lmfit"]
    causes: dict[str, list[float]] = {}
    rests: dict[str, list[float]] = {}
    for _, r in f.iterrows():
        ab = str(r["at_bound"]) if pd.notna(r["at_bound"]) else ""
        rest, dt = _num(r, "rest_s"), _num(r, "dt_s")
        for p in [x.strip() for x in ab.split(",") if x.strip()]:
            if p.startswith("tau"):
                tau = _num(r, f"{p}_s")
                if np.isfinite(rest) and np.isfinite(tau) and tau >= 0.8 * rest / 3:
                    key = "upper"
                elif np.isfinite(dt) and np.isfinite(tau) and tau <= 4 * dt:
                    key = "lower"
                else:
                    key = "tau"
            else:
                key = "amplitude"
            causes.setdefault(key, []).append(_num(r, "soc"))
            rests.setdefault(key, []).append(rest if key != "lower" else dt)
    out = []
    text = {
        "upper": ("a time constant at its upper bound (a third of the rest)",
                  "The rest after the pulse is too short to show a slower time constant: the fit wants a "
                  "longer one than a third of the rest (median rest {v:.0f} s).",
                  "Lengthen the rests after the pulses to >= 3x the slowest time constant you need; the "
                  "table then uses the 1-RC refits of the short rests for pair 1 (see rc_source)."),
        "lower": ("a time constant at its lower bound (3 sampling intervals)",
                  "The logging after the edge is too slow to resolve a faster time constant (median "
                  "sampling {v:.3g} s).",
                  "Log faster right after each current edge (e.g. 0.1 s for the first minute)."),
        "amplitude": ("an RC pair without amplitude",
                      "A pair carries almost none of the resistance: the data do not support this many "
                      "RC pairs at these SOC points.",
                      "Fewer pairs (--rc 1) describe these rests as well; see n_rc_supported in the tables."),
        "tau": ("a time constant at a bound", "The fit pushed a time constant to its allowed range.",
                "Check the individual fits below."),
    }
    for key, socs in causes.items():
        head, meaning, todo = text[key]
        v = np.nanmedian(rests[key]) if np.isfinite(rests[key]).any() else np.nan
        socs_s = ", ".join(f"{s:.2f}" for s in sorted(set(np.round(socs, 2)))[:12])
        out.append((f"{label}: {len(socs)} fit parameter(s) with {head} (SOC {socs_s})",
                    meaning.format(v=v), todo))
    return out
