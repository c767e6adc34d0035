"""``cyclerkit simulate``: drive a vehicle over a cycle with the fitted cell.

Writes ``DIR/profile.parquet`` (one row per interval, see
:data:`cyclerkit.vehicle.PROFILE_COLUMNS`), ``DIR/stats.json`` and plots.
"""
from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from ..errors import ConfigError, DataError, UsageError
from ._common import (FRACTION, NON_NEGATIVE, POSITIVE, POSITIVE_INT, TEMPERATURE_C, add_output_options, emit,
                      number)
from .report import add_report_option, write_report

HELP = "simulate a vehicle on a driving cycle with the pack ECM; write profile, statistics and plots"
DESCRIPTION = (HELP + ". Battery power and current are positive when CHARGING (cyclerkit sign). "
               "Built-in cycles: udds, hwfet, us06, ftp75, nedc, wltc_class3a, wltc_class3b, jc08, "
               "jp1015; or a CSV with time_s and speed_kmh|speed_mph|speed_m_per_s.")

EXAMPLE_CELL = "paper_lfp_50ah.json"


PRESETS_TEXT = "paper-ev, leaf, compact-ev, suv-ev, van-ev"
PHASE_RULE_NAMES = ("raw", "paper-table1")
CELL_FORMAT_NAMES = ("cylindrical", "pouch", "prismatic")
_LAYOUT_RE = re.compile(r"^\s*(\d+)\s*[sS]\s*(\d+)\s*[pP]\s*$")


def _layout(text: str) -> tuple[int, int]:
    """argparse type of ``--pack``: ``96s2p`` -> (96, 2)."""
    m = _LAYOUT_RE.match(text)
    if not m or int(m.group(1)) < 1 or int(m.group(2)) < 1 or int(m.group(1)) > 10000 or int(m.group(2)) > 10000:
        raise argparse.ArgumentTypeError(f"{text!r} is not a pack layout like 96s2p (cells in series, s, strings "
                                         "in parallel, p)")
    return int(m.group(1)), int(m.group(2))


def _aux(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """argparse type of ``--aux-W``: ``500`` (constant) or
    ``-10:3000,0:1500,20:300,35:1200`` (ambient degC : W, ascending)."""
    watts = number(lo=0.0, hi=1e6, what="W")
    temp = TEMPERATURE_C
    if ":" not in text:
        return (watts(text),), ()
    ts, ps = [], []
    for part in text.split(","):
        if part.count(":") != 1:
            raise argparse.ArgumentTypeError(f"{part!r}: expected AMBIENT_C:WATTS, e.g. -10:3000")
        t, w = part.rsplit(":", 1)
        ts.append(temp(t.strip()))
        ps.append(watts(w.strip()))
    if any(b <= a for a, b in zip(ts, ts[1:])):
        raise argparse.ArgumentTypeError(f"{text!r}: the ambient temperatures must be ascending")
    return tuple(ps), tuple(ts)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell", help="parameters.json of the cell (default: the bundled example 3.2 V 50 Ah "
                                  "LFP cell, hand-made values)")
    p.add_argument("--cycle", required=True, help="built-in cycle name or speed-time CSV")
    p.add_argument("--vehicle", default="paper-ev", help=f"preset ({PRESETS_TEXT}) or vehicle TOML file")
    p.add_argument("--repeat", type=POSITIVE_INT, default=1, metavar="N", help="back-to-back repetitions (default 1)")
    add_output_options(p)
    g = p.add_argument_group("pack and SOC window (override the vehicle file)")
    g.add_argument("--soc0", type=FRACTION, help="initial SOC, fraction 0-1 (default: the vehicle file's; "
                                                 "--soc-max alone starts there)")
    g.add_argument("--soc-min", type=FRACTION, dest="soc_min",
                   help="bottom of the usable SOC window: the pack is empty here and the trip ends")
    g.add_argument("--soc-max", type=FRACTION, dest="soc_max",
                   help="top of the SOC window: regeneration beyond it is refused (friction brakes)")
    g.add_argument("--pack", type=_layout, metavar="NsMp", help="pack layout, e.g. 96s2p")
    g.add_argument("--pack-kWh", type=number(lo=0.0, lo_open=True, hi=1e5), dest="pack_kWh", metavar="KWH",
                   help="size the pack for this energy (with --pack-V or --n-series), nearest whole string")
    g.add_argument("--pack-V", type=number(lo=0.0, lo_open=True, hi=5000.0), dest="pack_V", metavar="V",
                   help="size the pack for this nominal voltage (cells in series = V / cell nominal voltage)")
    g.add_argument("--n-series", type=POSITIVE_INT, help="override the pack's series count")
    g.add_argument("--n-parallel", type=POSITIVE_INT, help="override the pack's parallel count")
    g.add_argument("--interconnect-ohm", type=number(lo=0.0, hi=1.0, what="ohm per cell"), dest="interconnect_ohm",
                   metavar="OHM", help="busbar / weld resistance in series with every cell, ohm (default: the "
                                       "vehicle file's, 0)")
    g.add_argument("--cell-format", choices=CELL_FORMAT_NAMES, dest="cell_format",
                   help="cell format for the default thermal parameters when the fit has none")
    g.add_argument("--ambient-C", type=TEMPERATURE_C, dest="ambient_C", help="ambient temperature, degC")
    g.add_argument("--aux-W", type=_aux, dest="aux_W", metavar="W|T:W,...",
                   help="auxiliary load on the battery, W: constant (--aux-W 500) or against the ambient "
                        "temperature (--aux-W=-10:3000,0:1500,20:300,35:1200: degC:W pairs, linear between, held "
                        "beyond; write it with '=' when it starts with a minus sign)")
    h = p.add_argument_group("phase statistics")
    h.add_argument("--phase-rule", choices=PHASE_RULE_NAMES, default="raw", dest="phase_rule",
                   help="named rule set: raw (default: the rule on the raw trace) or paper-table1 (9-s smoothing, "
                        "0.08 m/s^2, standing below 0.5 m/s: the paper's Table 1 on UDDS within 8 s per phase); "
                        "the three options below override its values")
    h.add_argument("--v-stand", type=NON_NEGATIVE, metavar="M_S",
                   help="standing if speed <= this at both interval ends, m/s (raw: 0)")
    h.add_argument("--a-cruise", type=NON_NEGATIVE, metavar="M_S2",
                   help="cruising if |a| <= this, m/s^2 (raw: 0.1)")
    h.add_argument("--smoothing-s", type=number(lo=1.0, hi=3600.0), metavar="S",
                   help="centred moving-average window on the speed before classifying, s (raw: 1 = none)")
    p.add_argument("--bins", type=number(lo=2, hi=10000, integer=True), default=20,
                   help="current histogram bins (default 20)")
    p.add_argument("--target-capacity-Ah", type=POSITIVE, dest="target_capacity_Ah",
                   help="also give the statistics for a cell of this capacity at the same C-rate")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    add_report_option(p)


def _default_cell() -> tuple[Any, str]:
    import json
    from importlib import resources
    ref = resources.files("cyclerkit").joinpath("data", "cells", EXAMPLE_CELL)
    return json.loads(ref.read_text()), f"builtin:{EXAMPLE_CELL}"


def _configure(veh: Any, model: Any, *, soc0: float | None, soc_min: float | None, soc_max: float | None,
               layout: tuple[int, int] | None, pack_kWh: float | None, pack_V: float | None,
               n_series: int | None, n_parallel: int | None, interconnect_ohm: float | None,
               cell_format: str | None, aux_W: Any) -> tuple[Any, dict[str, Any]]:
    """The vehicle with the command-line overrides applied (pack layout and
    sizing, SOC window, interconnect, thermal format, auxiliary load)."""
    from dataclasses import replace

    from ..vehicle.config import AuxiliaryLoad
    from ..vehicle.pack import layout_for_targets

    pack = veh.pack
    sizing: dict[str, Any] = {}
    if layout is not None and (n_series is not None or n_parallel is not None):
        raise UsageError("give the pack layout once: --pack NsMp or --n-series / --n-parallel")
    if layout is not None and (pack_kWh is not None or pack_V is not None):
        raise UsageError("--pack fixes the layout: it cannot be combined with --pack-kWh / --pack-V")
    if layout is not None:
        n_series, n_parallel = layout
    if pack_kWh is not None or pack_V is not None:
        n_series, n_parallel, how = layout_for_targets(model, energy_kWh=pack_kWh, voltage_V=pack_V,
                                                       n_series=n_series, n_parallel=n_parallel)
        sizing = {"targets": {"energy_kWh": pack_kWh, "voltage_V": pack_V}, "rule": how}
    changes: dict[str, Any] = {}
    for key, val in (("n_series", n_series), ("n_parallel", n_parallel), ("soc_min", soc_min),
                     ("soc_max", soc_max), ("interconnect_resistance_ohm", interconnect_ohm),
                     ("cell_format", cell_format)):
        if val is not None:
            changes[key] = val
    lo = soc_min if soc_min is not None else pack.soc_min
    hi = soc_max if soc_max is not None else pack.soc_max
    if not lo < hi:
        raise UsageError(f"--soc-min ({lo:g}) must be below --soc-max ({hi:g})")
    if soc0 is not None:
        if soc0 > hi and soc_max is None:
            # a start above the file's window (e.g. --soc0 1): the window's top follows the start
            import logging
            logging.getLogger("cyclerkit").warning(
                f"warning: --soc0 {soc0:g} is above the vehicle's soc_max {hi:g}: soc_max raised to {soc0:g} "
                "(give --soc-max to set it)")
            hi = changes["soc_max"] = soc0
        if not lo < soc0 <= hi:
            raise UsageError(f"--soc0 {soc0:g} is outside the SOC window ({lo:g}, {hi:g}]")
        changes["soc0"] = soc0
    elif soc_max is not None:
        changes["soc0"] = soc_max          # a range test starts at the top of the window
    elif not lo < pack.soc0 <= hi:
        raise UsageError(f"the vehicle file's soc0 {pack.soc0:g} is outside the SOC window ({lo:g}, {hi:g}]; "
                         "give --soc0")
    try:
        pack = replace(pack, **changes)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    out = replace(veh, pack=pack)
    if aux_W is not None:
        out = replace(out, auxiliary=AuxiliaryLoad(*aux_W) if isinstance(aux_W, tuple) else aux_W)
    return out, sizing


def simulate_to_dir(*, cell: str | Path | dict | None, cycle: str | Path, out_dir: str | Path,
                    vehicle: str | Path = "paper-ev", repeat: int = 1, soc0: float | None = None,
                    ambient_C: float | None = None, n_series: int | None = None,
                    n_parallel: int | None = None, thresholds: Any = None, bins: int = 20,
                    target_capacity_Ah: float | None = None, plots: bool = True,
                    soc_min: float | None = None, soc_max: float | None = None,
                    layout: tuple[int, int] | str | None = None, pack_kWh: float | None = None,
                    pack_V: float | None = None, interconnect_ohm: float | None = None,
                    cell_format: str | None = None, aux_W: Any = None) -> tuple[Any, dict[str, Any]]:
    """Python equivalent of ``cyclerkit simulate``; returns (DriveResult, stats).

    Parameters mirror the command-line options; *thresholds* is a
    :class:`cyclerkit.vehicle.phases.PhaseThresholds` (see ``phase_rule``),
    *layout* ``"96s2p"`` or ``(96, 2)``, *aux_W* a
    :class:`cyclerkit.vehicle.config.AuxiliaryLoad` or ``(power_W, ambient_C)``
    tuples.
    """
    import json

    from .._io import write_text_atomic
    from ..cell.model import CellModel
    from ..vehicle.config import load_vehicle
    from ..vehicle.drive import simulate_drive
    from ..vehicle.drivecycles import cycle_summary, load_cycle
    from ..vehicle.pack import pack_summary, parse_layout
    from ..vehicle.phases import PhaseThresholds, profile_statistics
    from ..vehicle.procedure import min_pulse_from_parameters
    from ..vehicle.profile import profile_metadata, write_profile_parquet

    if repeat < 1:
        raise UsageError(f"--repeat must be >= 1, got {repeat}")
    for nm, val in (("--n-series", n_series), ("--n-parallel", n_parallel)):
        if val is not None and val < 1:
            raise UsageError(f"{nm} must be >= 1, got {val}")
    if cell is None:
        cell_doc, cell_src = _default_cell()
    elif isinstance(cell, dict):
        cell_doc, cell_src = cell, "<dict>"
    else:
        cell_doc, cell_src = Path(cell), str(cell)
    model = CellModel.from_parameters(cell_doc)
    if isinstance(layout, str):
        layout = parse_layout(layout)
    veh, sizing = _configure(load_vehicle(vehicle), model, soc0=soc0, soc_min=soc_min, soc_max=soc_max,
                             layout=layout, pack_kWh=pack_kWh, pack_V=pack_V, n_series=n_series,
                             n_parallel=n_parallel, interconnect_ohm=interconnect_ohm, cell_format=cell_format,
                             aux_W=aux_W)
    cyc = load_cycle(cycle, repeat=repeat)
    # the raw parameters give the measured SOC range for the out-of-range warnings
    result = simulate_drive(cyc, veh, cell_doc, ambient_C=ambient_C)
    th = thresholds or PhaseThresholds()
    stats = profile_statistics(result.profile, thresholds=th, n_parallel=result.config.pack.n_parallel,
                               histogram_bins=bins, cell_capacity_Ah=model.capacity_Ah,
                               target_capacity_Ah=target_capacity_Ah)
    prof = result.profile
    trip = result.trip
    stats.update({
        "limits": result.limits,
        "followed_cycle": result.followed,
        "energy_Wh": result.energy,
        "consumption_Wh_per_km": trip["consumption_Wh_per_km"],
        "consumption_basis": "battery net discharge over the distance actually driven",
        "trip": trip,
        "soc_start": float(result.config.pack.soc0), "soc_end": float(prof["soc"].iloc[-1]),
        "temperature_max_C": float(prof["temperature_C"].max()),
        "temperature_min_C": float(prof["temperature_C"].min()),
        "pack_voltage_min_V": float(prof["pack_voltage_V"].min()),
        "pack_voltage_max_V": float(prof["pack_voltage_V"].max()),
        "cycle": {"name": cyc.name, "source": cyc.source, "repetitions": cyc.repetitions}
        | cycle_summary(cyc),
        "vehicle": result.config.summary(),
        "battery_pack": pack_summary(model, result.config.pack) | ({"sizing": sizing} if sizing else {}),
        "cell_model": {"source": cell_src, "capacity_Ah": model.capacity_Ah,
                       "voltage_limits_V": [model.v_min_V, model.v_max_V]} | result.cell,
        "warnings": result.warnings,
    })
    try:
        tau, why = min_pulse_from_parameters(cell_doc if isinstance(cell_doc, dict) else Path(cell_doc))
        stats["cell_model"]["min_pulse_s"] = tau
        stats["cell_model"]["min_pulse_source"] = why.replace("<dict>", cell_src)
    except (DataError, OSError, ValueError):  # bandwidth is optional in parameters.json
        pass
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = profile_metadata(result, cell_source=cell_src)
    meta["cell_voltage_limits_V"] = [model.v_min_V, model.v_max_V]
    if "min_pulse_s" in stats["cell_model"]:
        meta["min_pulse_s"] = stats["cell_model"]["min_pulse_s"]
        meta["min_pulse_source"] = stats["cell_model"]["min_pulse_source"]
    write_profile_parquet(prof, out / "profile.parquet", meta)
    if plots:
        from ..reports.vehicle import write_drive_plots

        stats["plots"] = [p.name for p in write_drive_plots(result, stats, out)]
    write_text_atomic(out / "stats.json", json.dumps(stats, indent=2, default=_jsonable) + "\n")
    return result, stats


def _jsonable(x: Any) -> Any:
    try:
        return float(x)
    except (TypeError, ValueError):
        return str(x)


def _text(stats: dict[str, Any], out: str, plots: bool, report: Any = None) -> str:
    trip, lim = stats["trip"], stats["limits"]
    pk = stats["battery_pack"]
    wh = trip["consumption_Wh_per_km"]
    lines = [
        f"{stats['vehicle']['name']} on {stats['cycle']['name']} x{stats['cycle']['repetitions']}: "
        f"{stats['total_s']:.0f} s, driven {trip['distance_driven_km']:.2f} of {trip['cycle_distance_km']:.2f} km, "
        + (f"{wh:.1f} Wh/km over the distance driven" if wh is not None else "nothing driven")
        + f", SOC {stats['soc_start']:.3f} -> {stats['soc_end']:.3f}",
        f"pack {pk['layout']}: {pk['nominal_voltage_V']:.0f} V nominal, {pk['energy_kWh']:.1f} kWh "
        f"({pk['usable_energy_kWh']:.1f} kWh in the SOC window {stats['vehicle']['pack']['soc_min']:g}-"
        f"{stats['vehicle']['pack']['soc_max']:g}); cell thermal model: {stats['cell_model']['thermal']['source']}",
    ]
    if trip["range_km"] is not None:
        lines.append(f"range: {trip['range_km']:.1f} km, ended by {trip['range_end']} at {trip['range_end_time_s']:.0f} s"
                     + (f"; {trip['not_driven_s']:.0f} s of the cycle not driven" if trip["not_driven_s"] else ""))
    elif trip["range_estimate_km"] is not None:
        lines.append(f"range: not reached on this run; about {trip['range_estimate_km']:.0f} km over the SOC window "
                     f"at this energy per km (linear estimate)")
    lines.append(f"phases: standing {stats['standing_s']:.0f} s, accelerating {stats['accelerating_s']:.0f} s, "
                 f"cruising {stats['cruising_s']:.0f} s, decelerating {stats['decelerating_s']:.0f} s, "
                 f"braking {stats['braking_s']:.0f} s ({stats['thresholds']['rule']})")
    lines.append(f"pack current: RMS {stats['rms_current_A']:.2f} A, peak discharge "
                 f"{stats['pack']['peak_discharge_current_A']:.1f} A, peak charge "
                 f"{stats['pack']['peak_charge_current_A']:.1f} A, throughput {stats['charge_throughput_Ah']:.3f} Ah "
                 "(current > 0 = charging)")
    un = trip["unmet"]
    if un["seconds"]:
        lines.append(f"WARNING: traction not delivered for {un['seconds']:.0f} s ({un['traction_energy_Wh']:.1f} Wh, "
                     f"{100 * un['traction_fraction']:.1f} % of the traction asked): "
                     + ", ".join(f"{k} {v['traction_s']:.0f} s" for k, v in lim.items()
                                 if isinstance(v, dict) and v.get("traction_s"))
                     + "; see stats.json 'limits' and 'trip'")
    rr = lim["regen_refused"]
    if rr["seconds"]:
        lines.append(f"regeneration refused by the pack for {rr['seconds']:.0f} s ({rr['energy_Wh']:.1f} Wh): "
                     "sent to the friction brakes")
    lines.append(f"wrote {Path(out) / 'profile.parquet'}, {Path(out) / 'stats.json'}" + (", plots" if plots else "")
                 + (", " + ", ".join(f"report.{f}" for f in report) if report else ""))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    from .._io import output_folder
    from ..vehicle.phases import phase_rule

    th = phase_rule(args.phase_rule, v_stand_m_s=args.v_stand, a_cruise_m_s2=args.a_cruise,
                    smoothing_window_s=args.smoothing_s)
    with output_folder(args.out, no_clobber=args.no_clobber, command="simulate") as tmp:
        result, stats = simulate_to_dir(cell=args.cell, cycle=args.cycle, out_dir=tmp, vehicle=args.vehicle,
                                        repeat=args.repeat, soc0=args.soc0, ambient_C=args.ambient_C,
                                        n_series=args.n_series, n_parallel=args.n_parallel, thresholds=th,
                                        bins=args.bins, target_capacity_Ah=args.target_capacity_Ah,
                                        plots=not args.no_plots, soc_min=args.soc_min, soc_max=args.soc_max,
                                        layout=args.pack, pack_kWh=args.pack_kWh, pack_V=args.pack_V,
                                        interconnect_ohm=args.interconnect_ohm, cell_format=args.cell_format,
                                        aux_W=args.aux_W)
        write_report(args, tmp, Path(args.out).resolve().name)
    emit(args, stats, lambda: _text(stats, args.out, not args.no_plots, args.report))
    return 0
