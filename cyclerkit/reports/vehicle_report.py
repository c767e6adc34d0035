"""The vehicle-cycle report (simulate, procedure, schedule outputs): figures and content from the
saved profile.parquet, stats.json and procedure.json.  Current and battery power > 0 CHARGE."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

from .document import Figure, KeyValues, Paragraph, Section, Table, fmt
from .load import Results
from .style import envelope, legend, proxy

LIMITS = (("limit_torque", "motor peak torque", "v"), ("limit_power", "motor rated power", "s"),
          ("limit_speed", "motor maximum speed", "D"), ("limit_controller", "controller current", "P"),
          ("limit_battery_current", "pack current limit", "^"), ("limit_battery_voltage", "pack voltage limit", "<"),
          ("limit_battery_power", "pack maximum power", ">"), ("limit_battery_empty", "pack empty", "X"))


def _step_xy(t: np.ndarray, d: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold outline of per-interval values (x at every start and the last end)."""
    return np.append(t, t[-1] + d[-1]), np.append(y, y[-1])


def _decimated(p: pd.DataFrame, cols: list[str]) -> pd.DataFrame:
    idx = envelope([p[c].to_numpy(float) for c in cols if c in p.columns], n_buckets=3000)
    return p.iloc[idx]


def draw_overview(fig, res: Results) -> None:
    """Speed with the limits hit, battery power, pack and cell current, SOC, temperature vs time."""
    p = res.profile
    long = len(p) > 12000
    q = _decimated(p, ["speed_m_s", "battery_power_W", "pack_current_A"]) if long else p
    axes = fig.subplots(5, 1, sharex=True, gridspec_kw={"hspace": 0.12})
    t, d = q["time_s"].to_numpy(float), q["duration_s"].to_numpy(float)
    tmin = t / 60.0
    ax = axes[0]
    sp = q["speed_start_m_s"].to_numpy(float) * 3.6 if "speed_start_m_s" in q else q["speed_m_s"].to_numpy(float) * 3.6
    ax.plot(tmin, sp, lw=0.8, color="0.15")
    hs = [proxy(ls="-", color="0.15", label="cycle speed")]
    for c, lab, mk in LIMITS:
        if c in q.columns and q[c].to_numpy(bool).any():
            m = q[c].to_numpy(bool)
            ax.plot(tmin[m], sp[m], ls="none", marker=mk, ms=3.5, color="#C00000")
            hs.append(proxy(marker=mk, color="#C00000", label=f"cannot follow: {lab}"))
    ax.set_ylabel("speed / km/h")
    legend(ax, hs, loc="upper right", ncol=2)
    for ax, cols, ylab, scale in ((axes[1], (("battery_power_W", "battery", "#0072B2"),
                                            ("motor_mech_power_W", "motor shaft (> 0 motoring)", "#E69F00")),
                                   "power / kW", 1e-3),
                                  (axes[2], (("pack_current_A", "pack", "#0072B2"),
                                             ("cell_current_A", "one cell", "#D55E00")), "current / A", 1.0)):
        hs = []
        for c, lab, colr in cols:
            if c in q.columns:
                x, y = _step_xy(tmin, d / 60.0, q[c].to_numpy(float) * scale)
                ax.step(x, y, where="post", lw=0.7, color=colr)
                hs.append(proxy(ls="-", color=colr, label=lab))
        ax.axhline(0, color="0.4", lw=0.5)
        ax.set_ylabel(ylab)
        legend(ax, hs, loc="upper right", ncol=2)
    axes[2].set_ylabel("current / A\n(> 0 charges)")
    te = tmin + d / 60.0
    axes[3].plot(te, q["soc"].to_numpy(float) * 100, color="#009E73", lw=1.0)
    axes[3].set_ylabel("SOC / %")
    axes[4].plot(te, q["temperature_C"].to_numpy(float), color="#CC79A7", lw=1.0)
    axes[4].set_ylabel("cell temp. / °C")
    axes[4].set_xlabel("time / min")
    fig.subplots_adjust(top=0.98, bottom=0.08)


def _procedure_frame(proc: dict) -> pd.DataFrame:
    rows = [(float(s.get("start_s", np.nan)), float(s.get("duration_s", np.nan)), float(s.get("value", 0.0)))
            for s in proc.get("steps", []) if isinstance(s, dict)]
    return pd.DataFrame(rows, columns=["time_s", "duration_s", "current_A"]).dropna()


def _profile_current(res: Results) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Time, duration and the current the procedure was built from (its column x its scale)."""
    p, sc = res.profile, ((res.procedure or {}).get("scale") or {})
    column = sc.get("profile_column") or ("cell_current_A" if "cell_current_A" in p.columns else "pack_current_A")
    factor = float(sc.get("column_scale_factor", 1.0) or 1.0)
    return (p["time_s"].to_numpy(float), p["duration_s"].to_numpy(float), p[column].to_numpy(float) * factor,
            "pack" if column == "pack_current_A" and factor == 1.0 else "cell")


def draw_histogram(fig, res: Results) -> None:
    """Time-weighted current histograms of the profile and of the procedure on the same bins."""
    ax = fig.subplots()
    t, d, i, what = _profile_current(res)
    pr = _procedure_frame(res.procedure) if res.procedure else None
    allv = np.concatenate((i, pr["current_A"].to_numpy(float))) if pr is not None and len(pr) else i
    edges = np.linspace(np.nanmin(allv), np.nanmax(allv), 31)
    hp, _ = np.histogram(i, bins=edges, weights=d)
    ax.bar(edges[:-1], hp / hp.sum() * 100, width=np.diff(edges), align="edge", color="#56B4E9",
           edgecolor="white", lw=0.4)
    hs = [proxy(marker="s", ms=8, color="#56B4E9", label="simulated profile")]
    if pr is not None and len(pr):
        hq, _ = np.histogram(pr["current_A"], bins=edges, weights=pr["duration_s"])
        x, y = np.repeat(edges, 2)[1:-1], np.repeat(hq / hq.sum() * 100, 2)
        ax.plot(x, y, color="#D55E00", lw=1.4)
        hs.append(proxy(ls="-", color="#D55E00", lw=1.4, label="synthesised procedure"))
    ax.set_xlabel(f"{what} current / A (> 0 charges)")
    ax.set_ylabel("share of the time / %")
    legend(ax, hs, loc="upper left")


def draw_procedure(fig, res: Results) -> None:
    """The procedure over the full profile current."""
    ax = fig.subplots()
    t, d, i, what = _profile_current(res)
    x, y = _step_xy(t / 60, d / 60, i)
    ax.step(x, y, where="post", lw=0.5, color="0.55")
    pr = _procedure_frame(res.procedure)
    x, y = _step_xy(pr["time_s"].to_numpy(float) / 60, pr["duration_s"].to_numpy(float) / 60,
                    pr["current_A"].to_numpy(float))
    ax.step(x, y, where="post", lw=1.5, color="#D55E00")
    ax.axhline(0, color="0.4", lw=0.5)
    ax.set_xlabel("time / min")
    ax.set_ylabel(f"{what} current / A (> 0 charges)")
    legend(ax, [proxy(ls="-", color="0.55", label="simulated profile"),
                proxy(ls="-", color="#D55E00", lw=1.5, label="synthesised procedure")], loc="lower right")


def key_figures(res: Results) -> list[tuple[str, str]]:
    s, out = res.stats or {}, []
    if s:
        v, c = s.get("vehicle") or {}, s.get("cycle") or {}
        out += [("vehicle", str(v.get("name", "?"))), ("cycle", f"{c.get('name', '?')} ×{c.get('repetitions', 1)}"),
                ("distance", fmt((s.get("energy_Wh") or {}).get("distance_km"), ".2f", " km")),
                ("consumption", fmt(s.get("consumption_Wh_per_km"), ".1f", " Wh/km")),
                ("SOC", f"{fmt(s.get('soc_start'), '.3f')} → {fmt(s.get('soc_end'), '.3f')}"),
                ("pack RMS current", fmt(s.get("rms_current_A"), ".2f", " A")),
                ("cannot follow the cycle", fmt((s.get("limits") or {}).get("cannot_follow_s"), ".0f", " s"))]
    if res.procedure:
        m = res.procedure.get("matching") or {}
        out += [("procedure", f"{len(res.procedure.get('steps', []))} steps, "
                              f"{fmt(res.procedure.get('total_duration_s'), '.0f', ' s')}"),
                ("within tolerance", "yes" if m.get("within_tolerance") else "NO")]
    return out


def build(res: Results) -> list[Section]:
    s = res.stats or {}
    secs = []
    if res.profile is not None:
        secs.append(Section("drive", "Simulated drive", [Figure(
            "overview", "Drive overview", lambda f: draw_overview(f, res), (7.1, 7.6),
            "Battery power and current > 0 charge the cell (regeneration); red markers: intervals where a "
            "limit stopped the vehicle following the cycle.")]))
    if s:
        th = s.get("thresholds") or {}
        rows = []
        pp = s.get("per_phase_pack") or {}
        total = float(s.get("total_s") or np.nan)
        for ph in ("standing", "accelerating", "cruising", "decelerating", "braking"):
            sec = s.get(f"{ph}_s")
            q = pp.get(ph) or {}
            rows.append([ph, fmt(sec, ".0f"), fmt(100 * float(sec) / total if sec is not None else None, ".1f"),
                         fmt(q.get("rms_current_A"), ".2f"), fmt(q.get("mean_current_A"), ".2f"),
                         fmt(q.get("charge_Ah"), ".3f"), fmt(q.get("discharge_Ah"), ".3f")])
        secs.append(Section("phases", "Phase statistics", [
            Table(["phase", "time / s", "share / %", "pack RMS / A", "pack mean / A", "charge / Ah", "discharge / Ah"],
                  rows), Paragraph("Rule: " + str(th.get("rule", "not recorded")), "muted")]))
        lim = s.get("limits") or {}
        lrows = [[k.replace("_", " "), fmt(v.get("seconds"), ".0f"), fmt(v.get("intervals"), ".0f"),
                  fmt(v.get("first_time_s"), ".0f"), fmt(v.get("max_shortfall"), ".4g"),
                  fmt(v.get("energy_not_delivered_Wh"), ".3g")]
                 for k, v in lim.items() if isinstance(v, dict)]
        hit = [r for r, (k, v) in zip(lrows, [(k, v) for k, v in lim.items() if isinstance(v, dict)])
               if (v.get("seconds") or 0) > 0]
        secs.append(Section("limits", "Limits hit", [
            Table(["limit", "time / s", "intervals", "first at / s", "max shortfall (N or W)", "energy not delivered / Wh"],
                  hit, row_classes=["flagged"] * len(hit)) if hit else
            Paragraph(f"No limit was hit: the vehicle followed the whole cycle ({len(lrows)} limits checked).")]))
    if res.procedure and res.profile is not None:
        m = res.procedure.get("matching") or {}
        e, tol, chk = m.get("errors") or {}, m.get("tolerances") or {}, m.get("checks") or {}
        spec = (("charge throughput / Ah", "charge_throughput_Ah", "charge_throughput_rel", "throughput_rel",
                 "charge_throughput"), ("RMS current / A", "rms_current_A", "rms_current_rel", "rms_rel", "rms_current"),
                ("charge fraction", "charge_fraction", "charge_fraction_abs", "split_abs", "charge_fraction"),
                ("duration / s", "duration_s", "duration_rel", "duration_rel", "duration"),
                ("peak discharge / A", "peak_discharge_current_A", "peak_discharge_rel", None, None),
                ("peak charge / A", "peak_charge_current_A", "peak_charge_rel", None, None))
        rows, cls = [], []
        for lab, k, ek, tk, ck in spec:
            rel = ek.endswith("_rel")
            err = e.get(ek)
            rows.append([lab, fmt((m.get("profile") or {}).get(k), ".4g"), fmt((m.get("procedure") or {}).get(k), ".4g"),
                         fmt(err * 100 if rel and err is not None else err, ".3g", " %" if rel else ""),
                         fmt(tol.get(tk) * 100 if rel and tol.get(tk) is not None else tol.get(tk), ".3g",
                             " %" if rel else "") if tk else "not matched",
                         ("yes" if chk.get(ck) else "NO") if ck else "–"])
            cls.append("flagged" if ck and not chk.get(ck) else "")
        steps = [[str(st.get("index")), str(st.get("mode")), fmt(st.get("value"), ".3f"), fmt(st.get("duration_s"), ".0f"),
                  fmt(st.get("c_rate"), ".2f"), str(st.get("phase", ""))]
                 for st in res.procedure.get("steps", []) if isinstance(st, dict)]
        secs.append(Section("procedure", "Synthesised test procedure", [
            KeyValues([("minimum pulse τ", f"{fmt(res.procedure.get('min_pulse_s'), 'g', ' s')} "
                                          f"({res.procedure.get('min_pulse_source', '')})"),
                       ("sign", "current > 0 charges the cell")]),
            Figure("procedure", "Procedure over the profile", lambda f: draw_procedure(f, res), (7.1, 3.2)),
            Figure("histogram", "Current histograms", lambda f: draw_histogram(f, res), (7.1, 3.2),
                   "Share of the time at each current, profile and procedure on the same bins."),
            Table(["quantity", "profile", "procedure", "error", "tolerance", "ok"], rows, row_classes=cls,
                  note=str(m.get("note", ""))),
            Table(["#", "mode", "current / A", "duration / s", "C-rate", "phase"], steps, title="steps")]))
    elif res.profile is not None:
        secs.append(Section("procedure", "Synthesised test procedure", [Paragraph(
            "No procedure.json in this folder yet: run 'cyclerkit procedure --profile profile.parquet -o DIR' "
            "and then 'cyclerkit report DIR' for the procedure overlay and the matching.", "muted")]))
        if res.profile is not None:
            secs[-1].blocks.append(Figure("histogram", "Current histogram", lambda f: draw_histogram(f, res),
                                          (7.1, 3.2)))
    if res.schedules:
        secs.append(_schedules(res))
    return secs


def _unit_label(key: str) -> str:
    """``voltage_min_V`` -> ``voltage min / V``; ``temperature_max_C`` -> ``temperature max / °C``."""
    for suffix, unit in (("_V", "V"), ("_A", "A"), ("_C", "°C"), ("_s", "s"), ("_Ah", "Ah"), ("_W", "W")):
        if key.endswith(suffix):
            return key[: -len(suffix)].replace("_", " ") + f" / {unit}"
    return key.replace("_", " ")


def _schedules(res: Results) -> Section:
    """The exported cycler schedules (``*_export.json``): files, checks, clips, safety."""
    sec = Section("schedules", "Cycler schedules")
    for doc in res.schedules:
        rows, cls = [], []
        for target, files in (doc.get("files") or {}).items():
            chk = (doc.get("checks") or {}).get(target)
            ok = chk.get("ok") if isinstance(chk, dict) else chk
            rows.append([str(target), ", ".join(Path(str(f)).name for f in files),
                         "yes" if ok is True else "NO" if ok is False else "–"])
            cls.append("flagged" if ok is False else "")
        for target, why in (doc.get("skipped") or {}).items():
            rows.append([str(target), "not written", str(why)])
            cls.append("flagged")
        sec.blocks.append(Table(["target", "files", "read back and verified"], rows, row_classes=cls,
                                title=f"{doc.get('name', '')} ({doc.get('_file')})"))
        saf = doc.get("safety") or {}
        if isinstance(saf, dict) and saf:
            sec.blocks.append(KeyValues([(_unit_label(str(k)), fmt(v, ".4g") if not isinstance(v, str) else v)
                                         for k, v in saf.items() if not isinstance(v, (dict, list))]))
        sec.blocks.append(Paragraph(f"{fmt(doc.get('n_steps'), 'd')} steps, {fmt(doc.get('timed_total_s'), '.0f')} s "
                                    f"of timed steps; {fmt(doc.get('open_ended_steps'), 'd')} step(s) end on a limit."))
        for c in doc.get("clips") or []:
            sec.blocks.append(Paragraph(f"clipped: {c}", "warning"))
    return sec
