"""``cyclerkit procedure``: simplified CC pulse procedure from a simulated profile.

Writes ``DIR/procedure.json`` (ordered steps, cyclerkit sign: + = charge),
``DIR/matching_report.txt``, ``DIR/current_profile.csv`` (the full profile
resampled to ``--resample-s``) and ``DIR/procedure.png``.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import ConfigError, DataError
from ._common import NON_NEGATIVE, POSITIVE, POSITIVE_INT, TEMPERATURE_C, add_output_options, emit, number

HELP = "synthesise a constant-current pulse test procedure matching a simulated vehicle profile"
DESCRIPTION = (HELP + ". Every level is held >= the minimum pulse time (tau = 1/bandwidth, 25 s in the paper); "
               "charge throughput, RMS current and the charge/discharge split are matched and the errors "
               "reported. Currents > 0 CHARGE the cell.")

DEFAULT_MIN_PULSE_S = 25.0


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--profile", required=True, help="profile.parquet written by 'cyclerkit simulate'")
    add_output_options(p)
    p.add_argument("--min-pulse-s", type=POSITIVE, default=None,
                   help="minimum step duration tau (rests too), s (default: median 1/bandwidth of --cell over the "
                        "SOC window the profile covers, else the profile's cell value, else 25 s)")
    p.add_argument("--cell", help="parameters.json of the cell to TEST: bandwidth (tau), voltage limits and "
                                  "capacity (the profile is scaled to its capacity at the same C-rate)")
    p.add_argument("--mode", choices=("current", "power"), default="current",
                   help="constant-current or constant-power steps (default current)")
    p.add_argument("--v-min", type=POSITIVE, dest="v_min", help="lower voltage limit of the tested cell, V")
    p.add_argument("--v-max", type=POSITIVE, dest="v_max", help="upper voltage limit of the tested cell, V")
    p.add_argument("--scale", choices=("cell", "pack"), default="cell",
                   help="procedure for one cell (pack current / n_parallel) or for the pack (default cell)")
    p.add_argument("--capacity-Ah", type=POSITIVE, dest="capacity_Ah",
                   help="target cell capacity: scale the cell current by capacity (same C-rate)")
    p.add_argument("--levels", type=POSITIVE_INT, default=4,
                   help="max levels per phase x direction group (default 4; from 3 on the largest covers tau per "
                        "block, keeping the distribution's tail)")
    p.add_argument("--blocks", type=POSITIVE_INT, default=None, help="repeated micro-trips (default: as many as fit, <= 4)")
    p.add_argument("--time-step-s", type=POSITIVE, default=1.0, help="duration resolution of steps, s (default 1)")
    p.add_argument("--resample-s", type=POSITIVE, default=1.0,
                   help="step of the resampled full-resolution profile, s (default 1)")
    p.add_argument("--standing-as-cc", action="store_true",
                   help="keep standing (accessory load) as a CC level instead of a rest")
    p.add_argument("--v-stand", type=NON_NEGATIVE, default=0.0, help="standing speed threshold, m/s (default 0)")
    p.add_argument("--a-cruise", type=NON_NEGATIVE, default=0.1, help="cruising |a| threshold, m/s^2 (default 0.1)")
    p.add_argument("--smoothing-s", type=number(lo=1.0), default=1.0, help="speed smoothing window, s (default none)")
    p.add_argument("--tol-throughput", type=POSITIVE, default=0.01, help="relative tolerance (default 0.01)")
    p.add_argument("--tol-rms", type=POSITIVE, default=0.02, help="relative tolerance (default 0.02)")
    p.add_argument("--tol-split", type=POSITIVE, default=0.01,
                   help="absolute tolerance on the charge fraction of the throughput (default 0.01)")
    p.add_argument("--t-max-C", type=TEMPERATURE_C, dest="t_max_C", default=60.0,
                   help="safety temperature limit written into the procedure, degC (default 60)")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plot of the procedure")
    from .report import add_report_option
    add_report_option(p)


def procedure_to_dir(*, profile: str | Path, out_dir: str | Path, min_pulse_s: float | None = None,
                     cell: str | Path | None = None, scale: str = "cell", capacity_Ah: float | None = None,
                     levels: int = 4, blocks: int | None = None, time_step_s: float = 1.0,
                     resample_s: float = 1.0, standing_as_rest: bool = True, thresholds: Any = None,
                     tolerances: Any = None, t_max_C: float = 60.0, plots: bool = True, mode: str = "current",
                     v_min: float | None = None, v_max: float | None = None,
                     profile_label: str | None = None) -> Any:
    """Python equivalent of ``cyclerkit procedure``; returns the
    :class:`cyclerkit.vehicle.procedure.Procedure`.  *profile_label* is the
    profile's name recorded in procedure.json (default the *profile* path)."""
    from ..vehicle.phases import PhaseThresholds, battery_size_factor
    from ..vehicle.procedure import (Tolerances, min_pulse_for_window, min_pulse_from_parameters,
                                     procedure_from_profile, resample_profile)

    from .._io import atomic_path, write_text_atomic
    from ..vehicle.profile import read_profile_parquet

    df, meta = read_profile_parquet(profile)
    cell_doc = None
    if cell is not None:
        from ..cell.params_io import read_parameters
        cell_doc, _ = read_parameters(cell)  # checked: types, ranges, OCV rising with SOC
    n_par = int(meta.get("n_parallel", 1))
    n_ser = int(meta.get("n_series", 1))
    src_cap = meta.get("cell_capacity_Ah")
    # SOC window and temperature the profile covers (its own cell's SOC)
    soc_start = soc_end = None
    soc_lo = soc_hi = None
    if "soc" in df and src_cap and "cell_current_A" in df:
        q0 = float(df["cell_current_A"].iloc[0] * df["duration_s"].iloc[0] / 3600.0 / float(src_cap))
        soc_start = float(df["soc"].iloc[0]) - q0
        soc_end = float(df["soc"].iloc[-1])
        soc_lo, soc_hi = min(float(df["soc"].min()), soc_start), max(float(df["soc"].max()), soc_start)
    temp_C = float(df["temperature_C"].mean()) if "temperature_C" in df else 25.0
    # tau: explicit > the tested cell's bandwidth over the window > the profile's cell > 25 s
    tau_detail = None
    if min_pulse_s is not None:
        tau, why = float(min_pulse_s), "--min-pulse-s"
    elif cell_doc is not None:
        try:
            if soc_lo is not None:
                tau, why, tau_detail = min_pulse_for_window(cell_doc, soc_lo, soc_hi, temperature_C=temp_C)
            else:
                tau, why = min_pulse_from_parameters(cell_doc)
            why = why.replace("<dict>", str(cell))
        except DataError:
            tau, why = DEFAULT_MIN_PULSE_S, f"default (no bandwidth_Hz in {cell})"
    elif meta.get("min_pulse_s"):
        tau, why = float(meta["min_pulse_s"]), str(meta.get("min_pulse_source", "profile metadata"))
    else:
        tau, why = DEFAULT_MIN_PULSE_S, "default (paper: 1/0.04 Hz)"
    tau = max(tau, time_step_s)
    # limits come from the cell to be tested: --cell, else the profile's own cell unless rescaled
    vlim = [None, None]
    lim_src = "none"
    tgt_cap = src_cap
    if cell_doc is not None:
        tgt_cap = cell_doc.get("capacity_Ah", src_cap)
        if cell_doc.get("voltage_limits_V"):
            vlim, lim_src = list(cell_doc["voltage_limits_V"]), str(cell)
    elif capacity_Ah is None:
        vlim = meta.get("cell_voltage_limits_V") or [None, None]
        lim_src = "the profile's cell"
    if capacity_Ah is not None:
        tgt_cap = capacity_Ah
    if v_min is not None:
        vlim[0], lim_src = v_min, "--v-min/--v-max"
    if v_max is not None:
        vlim[1], lim_src = v_max, "--v-min/--v-max"
    if capacity_Ah is not None and cell_doc is None and None in vlim:
        __import__("logging").getLogger("cyclerkit").warning(
            f"warning: --capacity-Ah {capacity_Ah:g} without --cell: the tested cell's voltage limits are unknown "
            "(the profile's cell limits do not apply); give --cell or --v-min/--v-max")
    if scale == "pack":
        if capacity_Ah is not None:
            raise ConfigError("--capacity-Ah applies to --scale cell only")
        column, factor = ("pack_current_A" if mode == "current" else "battery_power_W"), 1.0
        cap = src_cap * n_par if src_cap else None
        v_lo = vlim[0] * n_ser if vlim[0] is not None else None
        v_hi = vlim[1] * n_ser if vlim[1] is not None else None
    else:
        if mode == "power":
            column, factor = "battery_power_W", 1.0 / (n_par * n_ser)
        else:
            column = "cell_current_A" if "cell_current_A" in df else "pack_current_A"
            factor = 1.0 if column == "cell_current_A" else 1.0 / n_par
        cap = tgt_cap
        if tgt_cap and src_cap and abs(float(tgt_cap) - float(src_cap)) > 1e-12:
            factor *= battery_size_factor(from_capacity_Ah=float(src_cap), to_capacity_Ah=float(tgt_cap))
        elif capacity_Ah is not None and not src_cap:
            raise DataError("--capacity-Ah needs the source cell capacity (simulate records it in the profile)")
        v_lo, v_hi = vlim[0], vlim[1]
    th = thresholds or PhaseThresholds()
    tol = tolerances or Tolerances()
    proc = procedure_from_profile(df, current_column=column, thresholds=th, scale_factor=factor,
                                  min_pulse_s=tau, min_pulse_source=why, levels_per_group=levels,
                                  blocks=blocks, time_step_s=time_step_s,
                                  standing_as_rest=standing_as_rest, tolerances=tol, mode=mode)
    if tau_detail is not None:
        proc.matching["min_pulse"] = tau_detail | {"chosen_s": proc.min_pulse_s, "reason": why}
    else:
        proc.matching["min_pulse"] = {"chosen_s": proc.min_pulse_s, "reason": why}
    proc.soc_start = soc_start
    i_max = max(abs(s.current_A) for s in proc.steps) if proc.steps else 0.0
    proc.safety = {"voltage_min_V": v_lo, "voltage_max_V": v_hi, "limits_from": lim_src,
                   ("power_max_W" if mode == "power" else "current_max_A"): round(1.1 * i_max, 6),
                   "temperature_max_C": t_max_C,
                   "note": "safety limits end the test; voltage limits also end each step early"}
    proc.scale = {"target": scale, "n_series": n_ser, "n_parallel": n_par, "capacity_Ah": cap,
                  "profile_column": column, "column_scale_factor": factor,
                  # pack current -> procedure current (1/n_parallel, x capacity ratio)
                  "battery_size_factor": (1.0 if scale == "pack" else
                                          factor / n_par if column == "cell_current_A" else factor)}
    proc.source.update({"profile": profile_label or str(profile), "cycle": meta.get("cycle"), "vehicle": meta.get("vehicle"),
                        "repetitions": meta.get("repetitions"), "soc_start": soc_start, "soc_end": soc_end,
                        "temperature_C": temp_C})
    if mode == "power":
        proc.matching["current_check"] = _power_current_check(proc, df, cell if cell is not None else
                                                              meta.get("cell_source"), factor, soc_start,
                                                              scale, n_par, tgt_cap, src_cap)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    proc.write(out / "procedure.json")
    t = df["time_s"].to_numpy(float)
    d = df["duration_s"].to_numpy(float)
    cur = df[column].to_numpy(float) * factor
    rs = resample_profile(t, d, cur, resample_s)
    with atomic_path(out / "current_profile.csv") as tmp:
        with open(tmp, "w", newline="") as fh:
            q = "power_W" if mode == "power" else "current_A"
            fh.write(f"# full-resolution {scale} {q.split('_')[0]}, resampled to {resample_s:g} s (conserving its "
                     f"integral)\n# sign: {q} > 0 CHARGES; zero-order hold: each value holds for duration_s\n")
            rs.rename(columns={"current_A": q}).to_csv(fh, index=False, float_format="%.6g")
    write_text_atomic(out / "matching_report.txt", matching_text(proc))
    if plots:
        from ..reports.vehicle import plot_procedure

        plot_procedure(t, d, cur, proc.to_frame(time_step_s), out / "procedure.png",
                       title=f"{meta.get('vehicle', '')} {meta.get('cycle', '')}: {len(proc.steps)} steps, "
                             f"tau {proc.min_pulse_s:g} s")
    return proc


def _power_current_check(proc: Any, df: Any, cell: Any, factor: float, soc_start: float | None, scale: str,
                         n_par: int, tgt_cap: float | None, src_cap: float | None) -> dict[str, Any]:
    """A power procedure's current errors: its steps run on the cell model
    (constant power) against the profile's cell current (scaled alike)."""
    import numpy as np

    from ..cell import CellModel, simulate_power
    from ..vehicle.phases import current_statistics

    if cell is None or not Path(str(cell)).is_file() or scale == "pack" or soc_start is None:
        return {"available": False, "why": "needs the cell's parameters.json and a cell-level profile with SOC"}
    model = CellModel.from_parameters(cell)
    p = np.array([s.current_A for s in proc.steps])
    d = np.array([s.duration_s for s in proc.steps])
    t = np.concatenate([[0.0], np.cumsum(d)])
    res = simulate_power(model, t, np.append(p, 0.0), soc0=soc_start)
    i_proc = res.cell_current_A[:-1]
    ratio = float(tgt_cap) / float(src_cap) if tgt_cap and src_cap else 1.0
    i_prof = df["cell_current_A"].to_numpy(float) * ratio
    a = current_statistics(i_prof, df["duration_s"].to_numpy(float))
    b = current_statistics(i_proc, d)
    return {"available": True, "model": str(cell),
            "charge_throughput_rel": b["charge_throughput_Ah"] / a["charge_throughput_Ah"] - 1.0,
            "rms_current_rel": b["rms_current_A"] / a["rms_current_A"] - 1.0,
            "profile_charge_throughput_Ah": a["charge_throughput_Ah"],
            "procedure_charge_throughput_Ah": b["charge_throughput_Ah"],
            "note": "power steps simulated on the cell model from the starting SOC; profile current scaled alike"}


def matching_text(proc: Any) -> str:
    """Human-readable matching report."""
    m = proc.matching
    e, tol, chk = m["errors"], m["tolerances"], m["checks"]
    power = m.get("quantity") == "power_W"
    u, q = ("W", "power") if power else ("A", "current")
    uh = "Wh" if power else "Ah"
    mp = m.get("min_pulse", {})
    lines = [
        f"Simplified procedure: {len(proc.steps)} {'constant-power' if power else 'constant-current'} steps, "
        f"{m['procedure']['duration_s']:.0f} s, {m['blocks']} block(s)",
        f"minimum step width {proc.min_pulse_s:g} s (rests too): {proc.min_pulse_source}",
    ]
    if mp.get("median_all_s") is not None:
        lines.append(f"  (the median over every SOC and temperature would be {mp['median_all_s']:.4g} s)")
    soc = getattr(proc, "soc_start", None)
    lines.append(f"starting SOC: {soc:.4f}" if soc is not None else "starting SOC: unknown (profile without SOC)")
    lines += [f"sign: {q} > 0 CHARGES", "",
              f"{'quantity':<26}{'profile':>12}{'procedure':>12}{'error':>12}{'tolerance':>12}  ok"]
    rows = [(f"{'energy' if power else 'charge'} throughput / {uh}", "charge_throughput_Ah", "charge_throughput_rel",
             "throughput_rel", "charge_throughput", True),
            (f"RMS {q} / {u}", "rms_current_A", "rms_current_rel", "rms_rel", "rms_current", True),
            ("charge fraction", "charge_fraction", "charge_fraction_abs", "split_abs", "charge_fraction", False),
            ("duration / s", "duration_s", "duration_rel", "duration_rel", "duration", True)]
    for label, key, ekey, tkey, ckey, relative in rows:
        if e[ekey] is None:
            lines.append(f"{label:<26}{m['profile'][key]:>12.4f}{m['procedure'][key]:>12.4f}{'n/a':>12}")
            continue
        err = e[ekey] * 100 if relative else e[ekey]
        t = tol[tkey] * 100 if relative else tol[tkey]
        unit = " %" if relative else ""
        lines.append(f"{label:<26}{m['profile'][key]:>12.4f}{m['procedure'][key]:>12.4f}"
                     f"{err:>10.3f}{unit:2}{t:>10.3f}{unit:2}  {'yes' if chk[ckey] else 'NO'}")
    for label, key in ((f"charge / {uh}", "charge_Ah"), (f"discharge / {uh}", "discharge_Ah"),
                       (f"peak discharge / {u}", "peak_discharge_current_A"),
                       (f"peak charge / {u}", "peak_charge_current_A")):
        lines.append(f"{label:<26}{m['profile'][key]:>12.4f}{m['procedure'][key]:>12.4f}")
    h = m.get("histogram")
    if h:
        lines.append(f"{q} histogram ({h['bins']} bins, time-weighted): total-variation distance "
                     f"{h['total_variation']:.3f} (0 = same distribution); outer 10 % of the range: discharge "
                     f"tail {h['tail_low_profile']:.3f} -> {h['tail_low_procedure']:.3f}, charge tail "
                     f"{h['tail_high_profile']:.3f} -> {h['tail_high_procedure']:.3f} (profile -> procedure)")
    cc = m.get("current_check")
    if cc and cc.get("available"):
        lines.append(f"current of the power steps on the cell model: throughput {cc['charge_throughput_rel'] * 100:+.2f} %,"
                     f" RMS {cc['rms_current_rel'] * 100:+.2f} % against the profile's current")
    elif cc:
        lines.append(f"current errors of the power steps: not computed ({cc['why']})")
    lines += ["", f"within tolerance: {'yes' if m['within_tolerance'] else 'NO'}"
              + ("" if chk.get("within_peaks", True) else " (a level exceeds the profile's peaks)"), m["note"], "",
              f"{'#':>3} {'mode':<8}{'value/' + u:>11}{'duration/s':>12}  phase"]
    for k, s in enumerate(proc.steps, 1):
        lines.append(f"{k:>3} {s.mode:<8}{s.current_A:>11.3f}{s.duration_s:>12.0f}  {s.phase}")
    return "\n".join(lines) + "\n"


def run(args: argparse.Namespace) -> int:
    from ..vehicle.phases import PhaseThresholds
    from ..vehicle.procedure import Tolerances

    th = PhaseThresholds(v_stand_m_s=args.v_stand, a_cruise_m_s2=args.a_cruise,
                         smoothing_window_s=args.smoothing_s)
    tol = Tolerances(throughput_rel=args.tol_throughput, rms_rel=args.tol_rms, split_abs=args.tol_split)
    from .._io import output_folder

    with output_folder(args.out, no_clobber=args.no_clobber, command="procedure") as tmp:
        proc = procedure_to_dir(profile=args.profile, out_dir=tmp, min_pulse_s=args.min_pulse_s,
                                cell=args.cell, scale=args.scale, capacity_Ah=args.capacity_Ah, levels=args.levels,
                                blocks=args.blocks, time_step_s=args.time_step_s, resample_s=args.resample_s,
                                standing_as_rest=not args.standing_as_cc, thresholds=th, tolerances=tol,
                                t_max_C=args.t_max_C, plots=not args.no_plots, mode=args.mode,
                                v_min=args.v_min, v_max=args.v_max)
    if args.report:
        # the report covers the whole folder (the simulation beside the procedure), so it is
        # rendered from the committed folder, as 'cyclerkit report DIR' would
        from ..reports import render_report
        from .report import _warn
        with output_folder(args.out, command="report") as tmp:
            done = render_report(Path(args.out), tmp, formats=args.report, name=Path(args.out).resolve().name)
        _warn(done, Path(args.out).name)
    if args.json:
        emit(args, {"out": str(args.out), "steps": len(proc.steps), "min_pulse_s": proc.min_pulse_s,
                    "matching": proc.matching})
        return 0
    text = matching_text(proc)
    print(text[:text.index("\n\n  # ")].rstrip() if "\n\n  # " in text else text.rstrip())
    print(f"wrote {Path(args.out) / 'procedure.json'}, matching_report.txt, current_profile.csv")
    if not proc.matching["within_tolerance"]:
        print("WARNING: the procedure does not match the profile within the tolerances (see the report)")
    return 0
