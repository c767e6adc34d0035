"""``cyclerkit schedule``: the whole path in one command — simulate the vehicle
on the cycle with the fitted cell, synthesise the pulse procedure, export
the complete test for the cyclers (each stage with its defaults)."""
from __future__ import annotations

import argparse
from pathlib import Path

from .export import add_rating_options, positive_float
from .report import add_report_option, write_report

HELP = "simulate -> procedure -> export in one go: cycler schedules for a vehicle cycle on a fitted cell"
DESCRIPTION = (HELP + ". Writes DIR/profile.parquet, stats.json, procedure.json, matching_report.txt and the "
               "schedule files. Currents > 0 CHARGE the cell.")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cell", required=True, help="parameters.json of the fitted cell")
    p.add_argument("--cycle", required=True, help="built-in cycle name or speed-time CSV")
    p.add_argument("--vehicle", default="paper-ev", help="preset (paper-ev, leaf) or vehicle TOML")
    p.add_argument("--to", required=True, help="maccor,arbin,biologic,neware,pybamm,csv or all")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--full-profile", action="store_true",
                   help="export the full-resolution profile instead of the pulse procedure")
    p.add_argument("--mode", choices=("current", "power"), default="current",
                   help="constant-current or constant-power steps (default current)")
    p.add_argument("--min-pulse-s", type=positive_float, dest="min_pulse_s",
                   help="minimum step width, s (default: from the cell's bandwidth over the test's SOC window)")
    p.add_argument("--plots", action="store_true", help="also draw the simulate / procedure plots")
    add_report_option(p)
    add_rating_options(p)


def run(args: argparse.Namespace) -> int:
    from ._common import emit
    from .export import rating_and_plan, run_export, summary_text
    from .procedure import procedure_to_dir
    from .simulate import simulate_to_dir
    from ..schedules.sources import read_procedure_json, read_profile

    from .._io import check_output_folder, output_folder
    # refuse a missing rating or an unusable --out before anything is simulated or written
    check_output_folder(args.out)
    rating, _plan, _params = rating_and_plan(args)
    rating.require("max_charge_current_A", "max_discharge_current_A", "voltage_min_V", "voltage_max_V")
    # every step writes into one temporary folder, moved into place when all have succeeded
    final = Path(args.out)
    with output_folder(args.out, command="schedule") as out:
        simulate_to_dir(cell=args.cell, cycle=args.cycle, out_dir=out, vehicle=args.vehicle, plots=args.plots)
        if args.full_profile:
            source = read_profile(out / "profile.parquet", mode=args.mode, capacity_Ah=args.capacity_Ah)
        else:
            procedure_to_dir(profile=out / "profile.parquet", out_dir=out, cell=args.cell,
                             min_pulse_s=args.min_pulse_s, capacity_Ah=args.capacity_Ah, plots=args.plots,
                             mode=args.mode, profile_label=str(final / "profile.parquet"))
            source = read_procedure_json(out / "procedure.json")
            source.source["file"] = str(final / "procedure.json")  # where it will be, not the temporary
        res = run_export(args, source, out_dir=out)
        write_report(args, out, final.resolve().name)
    emit(args, res.summary(), lambda: summary_text(res))
    return 0
