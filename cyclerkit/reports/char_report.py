"""The characterisation report's content (:class:`.document.Report`) from saved results."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from . import char_figures as cf
from . import fit_figures as ff
from .document import Figure, KeyValues, Notes, Paragraph, Section, Table, fmt
from .flags import explain_bounds, explain_flags, flags_from_summary
from .load import Results
from .style import temperature_label


def _name(f) -> str:
    return Path(str(f)).name or str(f)


def key_figures(res: Results) -> list[tuple[str, str]]:
    p = res.params or {}
    out = []
    if "capacity_Ah" in p:
        out.append(("capacity", fmt(p.get("capacity_Ah"), ".4g", " Ah")))
    temps = [t.get("temperature_C") for t in p.get("tables", []) if isinstance(t, dict)] or \
        [T for _, T, _ in cf.tables(res)]
    if temps:
        out.append(("test temperatures", ", ".join(temperature_label(float(T)) for T in temps
                                                   if T is not None)))
    if p.get("n_rc"):
        out.append(("model", f"{p['n_rc']}-RC equivalent circuit"))
    arr = p.get("arrhenius") or {}
    for e, d in (arr.get("elements") or {}).items():
        ea, se = d.get("ea_J_per_mol"), d.get("ea_stderr_J_per_mol")
        out.append((f"Ea {e.upper()}", fmt(ea and ea / 1e3, ".1f") + (f" ± {fmt(se / 1e3, '.1f')}" if se else "")
                    + " kJ/mol"))
    val = res.validation
    if val is not None and len(val):
        for r in val.itertuples():
            out.append((f"validation RMSE {_name(r.file)}", fmt(r.rmse_mV, ".2f", " mV")
                        + (f" (pulses {fmt(getattr(r, 'rmse_pulses_mV', None), '.2f', ' mV')})"
                           if hasattr(r, "rmse_pulses_mV") else "")))
    elif p.get("validation"):
        for r in p["validation"]:
            if isinstance(r, dict):
                out.append((f"validation RMSE {_name(r.get('file'))}", fmt(r.get("rmse_mV"), ".2f", " mV")))
    return out


def _sources(res: Results) -> Section:
    sec = Section("sources", "Source files")
    ctx = res.context or {}
    rows = []
    for t in ctx.get("tests", []) or []:
        for k, m in enumerate(t.get("sources", []) or []):
            start = m.get("start_time_utc") or "–"
            rows.append([_name(m.get("source_path", "")), temperature_label(float(t.get("temperature_C")))
                         + f" ({t.get('temperature_source', '')})", str(m.get("format", "")),
                         str(m.get("cell_id") or "–"), str(m.get("channel") or "–"), str(start)[:19],
                         fmt(m.get("n_rows"), "d"), fmt((m.get("duration_s") or np.nan) / 3600, ".2f"),
                         str(m.get("source_current_sign", "")),
                         "; ".join(list(m.get("warnings") or []) + list(m.get("conversions") or [])) or "–"])
    if rows:
        sec.blocks.append(Table(["file", "temperature", "format", "cell", "channel", "start (UTC)", "rows",
                                 "duration / h", "current sign in the file", "warnings and conversions"], rows,
                                row_classes=["flagged" if r[-1] != "–" else "" for r in rows]))
        for t in ctx.get("tests", []) or []:
            pr, cap = t.get("protocol") or {}, t.get("capacity") or {}
            txt = f"{t.get('label')}: protocol {pr.get('kind', '?')} ({pr.get('directions', '?')})"
            if pr.get("notes"):
                txt += "; " + "; ".join(pr["notes"][:2])
            if cap:
                txt += f". Capacity in this test {fmt(cap.get('capacity_Ah'), '.4g', ' Ah')} ({cap.get('method')})."
            c = t.get("counts") or {}
            if c:
                txt += (f" {c.get('ocv_points', 0)} OCV points, {c.get('r0_edges', 0)} R0 edges, "
                        f"{c.get('rc_fits', 0)} RC fits, {c.get('spectra', 0)} spectra.")
            sec.blocks.append(Paragraph(txt))
    else:
        files = (res.params or {}).get("source_files") or []
        sec.blocks.append(Paragraph("Files: " + (", ".join(_name(f) for f in files) or "not recorded")
                                    + ". Their metadata (format, cell id, warnings) is in report_data/context.json, "
                                      "which is missing.", "muted"))
    return sec


def _capacity(res: Results) -> Section:
    p = res.params or {}
    sec = Section("capacity", "Capacity")
    sec.blocks.append(KeyValues([("capacity used for SOC", fmt(p.get("capacity_Ah"), ".4g", " Ah")),
                                 ("coulombic efficiency", fmt(p.get("coulombic_efficiency"), ".4f")),
                                 ("voltage limits seen", " – ".join(fmt(v, ".4g", " V") for v in
                                                                      p.get("voltage_limits_V") or []) or "–")]))
    caps = [f for f in _flags(res) if "capacity" in f.lower()]
    for c in caps:
        sec.blocks.append(Paragraph(c, "muted"))
    return sec


def _flags(res: Results) -> list[str]:
    ctx = res.context or {}
    flags = ctx.get("flags") if isinstance(ctx.get("flags"), list) else None
    return [str(f) for f in (flags if flags is not None else flags_from_summary(res.summary))]


def _table_blocks(res: Results) -> list:
    n = cf.n_rc(res)
    out = []
    for lab, T, df in cf.tables(res):
        cols = ["SOC", "OCV / V", "OCV charge / V", "OCV discharge / V", "hysteresis / mV", "R0 / mΩ"]
        for k in range(1, n + 1):
            cols += [f"R{k} / mΩ", f"τ{k} / s", f"C{k} / kF"]
        cols += ["fit RMSE / mV", "bandwidth / Hz", "flags"]
        rows, classes = [], []
        for _, r in df.iterrows():
            g = lambda c, s=1.0: (pd.to_numeric(r.get(c, np.nan), errors="coerce") * s)  # noqa: E731
            pm = lambda c, e, s, spec: fmt(g(c, s), spec) + (  # noqa: E731
                f" ± {fmt(g(e, s), '.2g')}" if np.isfinite(g(e, s)) else "")
            row = [fmt(g("soc"), ".3g"), fmt(g("ocv_V"), ".4f"), fmt(g("ocv_charge_V"), ".4f"),
                   fmt(g("ocv_discharge_V"), ".4f"), fmt(g("hysteresis_mV"), ".2f"),
                   pm("r0_ohm", "r0_stderr_ohm", 1e3, ".4g")]
            for k in range(1, n + 1):
                row += [pm(f"r{k}_ohm", f"r{k}_stderr_ohm", 1e3, ".4g"), pm(f"tau{k}_s", f"tau{k}_stderr_s", 1, ".4g"),
                        fmt(g(f"c{k}_F", 1e-3), ".4g")]
            ab = str(r.get("at_bound", "")) if pd.notna(r.get("at_bound", "")) else ""
            ext = str(r.get("extrapolated", "")).lower() in ("true", "1")
            der = str(r.get("ocv_branch_derived", "")) if pd.notna(r.get("ocv_branch_derived", "")) else ""
            fl = "; ".join(x for x in (f"at bound: {ab}" if ab else "", "extrapolated" if ext else "",
                                       f"{der} branch derived" if der else "") if x)
            row += [fmt(g("fit_rmse_mV"), ".3g"), fmt(g("bandwidth_Hz"), ".3g"), fl]
            rows.append(row)
            classes.append("flagged" if ab else "extrapolated" if ext else "")
        full = Table(list(df.columns), [[fmt(v, ".6g", none="") if not isinstance(v, str) else v
                                         for v in r] for r in df.itertuples(index=False)],
                     title=f"all columns of table_{lab}.csv")
        out.append(Table(cols, rows, title=f"{temperature_label(T)} (table_{lab}.csv)", row_classes=classes,
                         note="± standard errors; rows in red have a fit parameter at a bound, rows in grey "
                              "are extrapolated from the nearest measured point; '–' not measurable.",
                         full=full))
    return out


def build(res: Results) -> list[Section]:
    """The sections of a characterisation report."""
    secs = [_sources(res)]
    labels = [lab for lab, _, _ in cf.tables(res)] or sorted({str(x) for x in res.data.get(
        "records", pd.DataFrame({"test": []}))["test"]})
    rec = Section("records", "Raw records")
    for lab in labels:
        if res.frame("records", lab) is not None:
            rec.blocks.append(Figure(f"record_{lab}", f"Record at {lab}", lambda f, lab=lab: cf.draw_record(f, res, lab),
                                     (7.1, 4.4), "Voltage, current (> 0 charges) and temperature vs time, "
                                                 "decimated to a min/max envelope; steps shaded by kind; ▼/▲ "
                                                 "mark the current edges R0 was measured at."))
    if not rec.blocks:
        rec.blocks.append(Paragraph("No record overview: report_data/records.parquet is missing.", "muted"))
    secs += [rec, _capacity(res)]
    if res.tables:
        secs.append(Section("ocv", "OCV–SOC", [Figure(
            "ocv", "OCV–SOC", lambda f: cf.draw_ocv(f, res), (7.1, 5.6),
            "Charge and discharge branches of the table (solid / dashed), dotted where a branch was not "
            "measured and is derived from the other; markers: the measured rests. Below: hysteresis "
            "(charge − discharge OCV) where both branches were measured.")]))
        secs.append(Section("r0", "Series resistance R0", [Figure(
            "r0", "R0 vs SOC", lambda f: cf.draw_r0(f, res), (7.1, 4.2),
            "R0 = voltage step / current step at the current edges; error bars are standard errors.")]))
        src = next((str(df["rc_source"].dropna().iloc[0]) for _, _, df in cf.tables(res)
                    if "rc_source" in df.columns and df["rc_source"].notna().any()), "")
        rc = [Figure("rc", "RC pairs vs SOC", lambda f: cf.draw_rc(f, res), (7.1, 2.3 + 2.25 * cf.n_rc(res)),
                     "R, τ and C = τ/R of each RC pair; error bars are standard errors (for C from those of "
                     "R and τ taken as independent).")]
        if src:
            rc.append(Paragraph(f"Where the table's pairs come from: {src}.", "muted"))
        secs.append(Section("rc", "RC pairs", rc))
    pul = Section("pulses", "Relaxation after each pulse")
    for lab in labels:
        steps = ff.pulse_steps(res, lab)
        per = ff.PANEL_COLS * ff.PANEL_ROWS
        for j in range(0, len(steps), per):
            chunk = steps[j:j + per]
            h = 1.1 + 1.95 * int(np.ceil(len(chunk) / ff.PANEL_COLS))
            pul.blocks.append(Figure(f"pulses_{lab}_{j // per}", f"Relaxations at {lab}"
                                     + (f" ({j // per + 1})" if len(steps) > per else ""),
                                     lambda f, lab=lab, c=chunk: ff.draw_pulses(f, res, lab, c), (7.1, h)))
        total = res.frame("relaxations", lab)
        if total is not None and total["step"].nunique() > len(steps):
            pul.blocks.append(Paragraph(f"{lab}: {len(steps)} of {total['step'].nunique()} fits shown, evenly "
                                        "spread over SOC; every fit is in pulses_<T>.csv.", "muted"))
    if not pul.blocks:
        pul.blocks.append(Paragraph("No relaxation panels: report_data/relaxations.parquet is missing.", "muted"))
    secs.append(pul)
    arr = (res.params or {}).get("arrhenius")
    if arr:
        rows = [[e.upper(), fmt(d.get("ea_J_per_mol") and d["ea_J_per_mol"] / 1e3, ".2f"),
                 fmt(d.get("ea_stderr_J_per_mol") and d["ea_stderr_J_per_mol"] / 1e3, ".2f"),
                 fmt(((res.context or {}).get("arrhenius") or {}).get(e, {}).get("n_points"), "d"),
                 fmt(((res.context or {}).get("arrhenius") or {}).get(e, {}).get("rmse_ln"), ".3f")]
                for e, d in (arr.get("elements") or {}).items()]
        secs.append(Section("arrhenius", "Temperature dependence (Arrhenius)", [
            Figure("arrhenius", "Arrhenius", lambda f: ff.draw_arrhenius(f, res), (7.1, 3.9),
                   f"R(SOC, T) = R_ref(SOC) exp(Ea/R (1/T − 1/Tref)), Tref = {fmt(arr.get('t_ref_C'), 'g')} °C: "
                   "every SOC point divided by its reference value, so one line per element."),
            Table(["element", "Ea / kJ/mol", "standard error / kJ/mol", "points", "rms ln residual"], rows)]))
    else:
        secs.append(Section("arrhenius", "Temperature dependence (Arrhenius)", [Paragraph(
            "Not fitted: an activation energy needs the same cell tested at two or more temperatures.", "muted")]))
    spec = Section("spectra", "Spectra and bandwidth")
    if res.data.get("spectra") is not None:
        spec.blocks.append(Figure("spectra", "Amplitude spectra", lambda f: ff.draw_spectra(f, res), (7.1, 4.0),
                                  "Normalised amplitude spectrum of the relaxation after each step (solid) and "
                                  "of the fitted RC pairs (dashed); the bandwidth is the highest frequency "
                                  "whose amplitude is still at or above the threshold."))
    if res.tables:
        spec.blocks.append(Figure("bandwidth", "Bandwidth vs SOC", lambda f: cf.draw_bandwidth(f, res), (7.1, 3.6),
                                  "τ_min = 1 / bandwidth is the shortest pulse a procedure for this cell needs."))
    secs.append(spec)
    secs.append(_validation(res, labels))
    notes = explain_flags(_flags(res))
    for lab in res.pulses:
        notes += explain_bounds(lab, res.pulses[lab])
    secs.append(Section("flags", "Flags: what they mean and what to do",
                        [Notes(notes)] if notes else [Paragraph("No flags: every stage ran on these data.")]))
    tb = _table_blocks(res)
    secs.append(Section("tables", "Parameter tables", tb or [Paragraph("No parameter table could be read.",
                                                                       "warning")]))
    return secs


def _validation(res: Results, labels: list[str]) -> Section:
    sec = Section("validation", "Validation: the fitted model on the measured current")
    v = res.validation
    if v is not None and len(v):
        rows = [[_name(r.get("file")), fmt(r.get("temperature_C"), ".3g"), fmt(r.get("rmse_mV"), ".2f"),
                 fmt(r.get("max_error_mV"), ".1f"), fmt(r.get("rmse_in_ocv_range_mV"), ".2f"),
                 str(r.get("ocv_soc_range", "–")), fmt(r.get("rmse_pulses_mV"), ".2f")] for _, r in v.iterrows()]
        sec.blocks.append(Table(["file", "T / °C", "RMSE / mV", "max |error| / mV", "RMSE in OCV range / mV",
                                 "OCV SOC range", "RMSE pulse sets / mV"], rows,
                                note="Pulse sets are simulated from their relaxed start after a long rest: what "
                                     "an RC model is for. Hour-long CC steps also carry diffusion."))
    for lab in labels:
        if res.frame("validation", lab) is not None:
            sec.blocks.append(Figure(f"validation_{lab}", f"Validation at {lab}",
                                     lambda f, lab=lab: ff.draw_validation(f, res, lab), (7.1, 4.6)))
    if len(sec.blocks) == 0:
        sec.blocks.append(Paragraph("No validation was saved.", "muted"))
    return sec
