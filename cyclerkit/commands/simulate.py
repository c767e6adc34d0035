"""``cyclerkit simulate``: drive a vehicle over a cycle with the fitted cell.

Writes ``DIR/profile.parquet`` (one row per interval, see
:data:`cyclerkit.vehicle.PROFILE_COLUMNS`), ``DIR/stats.json`` and plots.
"""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ..errors import ConfigError, DataError
from ._common import (FRACTION, NON_NEGATIVE, POSITIVE, POSITIVE_INT, TEMPERATURE_C, add_output_options, emit,
                      number)

HELP = "simulate a vehicle on a driving cycle with the pack ECM; write profile, statistics and plots"
DESCRIPTION = (HELP + ". Battery power and current are positive when CHARGING (cyclerkit sign). "
               "Built-in cycles: udds, hwfet, us06, ftp75, nedc, wltc_class3a, wltc_class3b, jc08, "
               "jp1015; or a CSV with time_s and speed_kmh|speed_mph|speed_m_per_s.")

EXAMPLE_CELL = "paper_lfp_50ah.json"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell", help="parameters.json of the cell (default: the bundled example 3.2 V 50 Ah "
                                  "LFP cell, hand-made values)")
    p.add_argument("--cycle", required=True, help="built-in cycle name or speed-time CSV")
    p.add_argument("--vehicle", default="paper-ev", help="preset (paper-ev, leaf) or vehicle TOML file")
    p.add_argument("--repeat", type=POSITIVE_INT, default=1, metavar="N", help="back-to-back repetitions (default 1)")
    add_output_options(p)
    p.add_argument("--soc0", type=FRACTION, help="initial SOC, fraction 0-1 (default: the vehicle file's)")
    p.add_argument("--ambient-C", type=TEMPERATURE_C, dest="ambient_C", help="ambient temperature, °C")
    p.add_argument("--n-series", type=POSITIVE_INT, help="override the pack's series count")
    p.add_argument("--n-parallel", type=POSITIVE_INT, help="override the pack's parallel count")
    p.add_argument("--v-stand", type=NON_NEGATIVE, default=0.0, metavar="M_S",
                   help="standing if speed <= this at both interval ends, m/s (default 0)")
    p.add_argument("--a-cruise", type=NON_NEGATIVE, default=0.1, metavar="M_S2",
                   help="cruising if |a| <= this, m/s^2 (default 0.1)")
    p.add_argument("--smoothing-s", type=number(lo=1.0), default=1.0,
                   help="centred moving-average window on the speed before classifying, s (default 1 = none)")
    p.add_argument("--bins", type=number(lo=2, hi=10000, integer=True), default=20,
                   help="current histogram bins (default 20)")
    p.add_argument("--target-capacity-Ah", type=POSITIVE, dest="target_capacity_Ah",
                   help="also give the statistics for a cell of this capacity at the same C-rate")
    p.add_argument("--no-plots", action="store_true", help="skip the PNG plots")


def _default_cell() -> tuple[Any, str]:
    import json
    from importlib import resources
    ref = resources.files("cyclerkit").joinpath("data", "cells", EXAMPLE_CELL)
    return json.loads(ref.read_text()), f"builtin:{EXAMPLE_CELL}"


def simulate_to_dir(*, cell: str | Path | dict | None, cycle: str | Path, out_dir: str | Path,
                    vehicle: str | Path = "paper-ev", repeat: int = 1, soc0: float | None = None,
                    ambient_C: float | None = None, n_series: int | None = None,
                    n_parallel: int | None = None, thresholds: Any = None, bins: int = 20,
                    target_capacity_Ah: float | None = None, plots: bool = True) -> tuple[Any, dict[str, Any]]:
    """Python equivalent of ``cyclerkit simulate``; returns (DriveResult, stats).

    Parameters mirror the command-line options; *thresholds* is a
    :class:`cyclerkit.vehicle.phases.PhaseThresholds`.
    """
    import json
    from dataclasses import replace

    from .._io import write_text_atomic
    from ..vehicle.drivecycles import cycle_summary, load_cycle
    from ..cell.model import CellModel
    from ..vehicle.phases import PhaseThresholds, profile_statistics
    from ..vehicle.procedure import min_pulse_from_parameters
    from ..vehicle.config import load_vehicle
    from ..vehicle.drive import simulate_drive
    from ..vehicle.profile import profile_metadata, write_profile_parquet

    if repeat < 1:
        raise ConfigError(f"--repeat must be >= 1, got {repeat}")
    if cell is None:
        cell_doc, cell_src = _default_cell()
    elif isinstance(cell, dict):
        cell_doc, cell_src = cell, "<dict>"
    else:
        cell_doc, cell_src = Path(cell), str(cell)
    model = CellModel.from_parameters(cell_doc)
    veh = load_vehicle(vehicle)
    pack = veh.pack
    if n_series is not None:
        if n_series < 1:
            raise ConfigError(f"--n-series must be >= 1, got {n_series}")
        pack = replace(pack, n_series=n_series)
    if n_parallel is not None:
        if n_parallel < 1:
            raise ConfigError(f"--n-parallel must be >= 1, got {n_parallel}")
        pack = replace(pack, n_parallel=n_parallel)
    veh = replace(veh, pack=pack)
    cyc = load_cycle(cycle, repeat=repeat)
    result = simulate_drive(cyc, veh, model, soc0=soc0, ambient_C=ambient_C)
    th = thresholds or PhaseThresholds()
    stats = profile_statistics(result.profile, thresholds=th, n_parallel=result.config.pack.n_parallel,
                               histogram_bins=bins, cell_capacity_Ah=model.capacity_Ah,
                               target_capacity_Ah=target_capacity_Ah)
    prof = result.profile
    stats.update({
        "limits": result.limits,
        "followed_cycle": result.followed,
        "energy_Wh": result.energy,
        "consumption_Wh_per_km": (result.energy["battery_net_discharge_Wh"] / result.energy["distance_km"]
                                  if result.energy["distance_km"] > 0 else None),
        "soc_start": float(result.config.pack.soc0), "soc_end": float(prof["soc"].iloc[-1]),
        "temperature_max_C": float(prof["temperature_C"].max()),
        "pack_voltage_min_V": float(prof["pack_voltage_V"].min()),
        "pack_voltage_max_V": float(prof["pack_voltage_V"].max()),
        "cycle": {"name": cyc.name, "source": cyc.source, "repetitions": cyc.repetitions}
        | cycle_summary(cyc),
        "vehicle": result.config.summary(),
        "cell_model": {"source": cell_src, "capacity_Ah": model.capacity_Ah,
                 "voltage_limits_V": [model.v_min_V, model.v_max_V]},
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


def run(args: argparse.Namespace) -> int:
    from ..vehicle.phases import PhaseThresholds

    from .._io import output_folder

    th = PhaseThresholds(v_stand_m_s=args.v_stand, a_cruise_m_s2=args.a_cruise,
                         smoothing_window_s=args.smoothing_s)
    with output_folder(args.out, no_clobber=args.no_clobber, command="simulate") as tmp:
        result, stats = simulate_to_dir(cell=args.cell, cycle=args.cycle, out_dir=tmp, vehicle=args.vehicle,
                                        repeat=args.repeat, soc0=args.soc0, ambient_C=args.ambient_C,
                                        n_series=args.n_series, n_parallel=args.n_parallel, thresholds=th,
                                        bins=args.bins, target_capacity_Ah=args.target_capacity_Ah,
                                        plots=not args.no_plots)
    if args.json:
        emit(args, stats)
        return 0
    lim = stats["limits"]
    print(f"{stats['vehicle']['name']} on {stats['cycle']['name']} x{stats['cycle']['repetitions']}: "
          f"{stats['total_s']:.0f} s, {result.energy['distance_km']:.2f} km, "
          f"{stats['consumption_Wh_per_km']:.1f} Wh/km, SOC {stats['soc_start']:.3f} -> {stats['soc_end']:.3f}")
    print(f"phases: standing {stats['standing_s']:.0f} s, accelerating {stats['accelerating_s']:.0f} s, "
          f"cruising {stats['cruising_s']:.0f} s, decelerating {stats['decelerating_s']:.0f} s, "
          f"braking {stats['braking_s']:.0f} s ({stats['thresholds']['rule']})")
    print(f"pack current: RMS {stats['rms_current_A']:.2f} A, peak discharge "
          f"{stats['pack']['peak_discharge_current_A']:.1f} A, peak charge "
          f"{stats['pack']['peak_charge_current_A']:.1f} A, throughput {stats['charge_throughput_Ah']:.3f} Ah "
          f"(current > 0 = charging)")
    if lim["cannot_follow_s"]:
        hit = ", ".join(f"{k} {v['seconds']:.0f} s" for k, v in lim.items()
                        if isinstance(v, dict) and v["seconds"] and k != "regen_limited")
        print(f"WARNING: the vehicle cannot follow the cycle for {lim['cannot_follow_s']:.0f} s ({hit}); "
              f"see stats.json 'limits'")
    print(f"wrote {Path(args.out) / 'profile.parquet'}, {Path(args.out) / 'stats.json'}"
          + (", plots" if not args.no_plots else ""))
    return 0
