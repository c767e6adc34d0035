"""``cyclerkit export``: cycler-native schedules from a procedure, a profile
or another cycler's schedule (see docs/schedules.md)."""
from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from ._common import FINITE, FRACTION, POSITIVE

HELP = "write Maccor, Arbin, BioLogic, Neware, PyBaMM and CSV schedules for a complete test"
DESCRIPTION = (HELP + ". Input: procedure.json (pulse procedure), profile.parquet / profile CSV (full "
               "resolution) or a schedule file (.000, .sdu/.sdx, .mps, Neware .xml). Every step gets voltage "
               "safety limits, the rated current limit and a safe end; limits the cell or the format cannot "
               "take are refused with the time and value (or clipped with --clip, each clip reported). "
               "Currents > 0 CHARGE the cell; each writer converts to its cycler's convention.")


# one spelling of the option types across commands
positive_float = POSITIVE
finite_float = FINITE
fraction = FRACTION


def positive_int(text: str) -> int:
    try:
        x = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if x < 1:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 1")
    return x


def add_rating_options(p: argparse.ArgumentParser) -> None:
    """Cell rating, test plan and format options shared with ``cyclerkit schedule``."""
    g = p.add_argument_group("cell rating and safety (override --cell / --limits / --test)")
    g.add_argument("--limits", metavar="TOML", help="limits.toml with the cell rating ([cell] table)")
    g.add_argument("--capacity-Ah", type=positive_float, dest="capacity_Ah", help="cell capacity, A h")
    g.add_argument("--max-current-A", type=positive_float, dest="max_current_A",
                   help="rated current, both directions, A")
    g.add_argument("--max-charge-current-A", type=positive_float, dest="max_charge_current_A",
                   help="largest charge current the cell is rated for, A (magnitude; default from --cell's rating)")
    g.add_argument("--max-discharge-current-A", type=positive_float, dest="max_discharge_current_A",
                   help="largest discharge current the cell is rated for, A (magnitude; default from --cell's rating)")
    g.add_argument("--v-min", type=finite_float, dest="v_min", help="lower operating voltage, V")
    g.add_argument("--v-max", type=finite_float, dest="v_max", help="upper operating voltage, V")
    g.add_argument("--safety-margin-V", type=finite_float, dest="safety_margin_V",
                   help="safety window beyond the operating window, V (default 0.1)")
    g.add_argument("--thermocouple", type=positive_int, help="thermocouple channel: writes the temperature limit")
    g.add_argument("--t-max-C", type=finite_float, dest="t_max_C", help="temperature limit, degC (needs --thermocouple)")
    t = p.add_argument_group("test")
    t.add_argument("--test", metavar="TOML", help="test.toml: preconditioning, SOC, repetitions, final rest, "
                                                  "capacity check")
    t.add_argument("--repeat", type=positive_int, help="repetitions of the drive procedure")
    t.add_argument("--until-voltage", action="store_true", help="range test: repeat until the lower voltage limit")
    t.add_argument("--soc-start", type=fraction, dest="soc_start", help="SOC the drive starts at (0..1)")
    t.add_argument("--name", help="test / file name (default from --test or 'cyclerkit drive test')")
    f = p.add_argument_group("format")
    f.add_argument("--clip", action="store_true", help="clip values beyond a limit instead of refusing (reported)")
    f.add_argument("--arbin", default="sdu,sdx", help="Arbin dialects: sdu (MITS Pro 7), sdx (MITS Pro 8) or both")
    f.add_argument("--max-rows", type=positive_int, dest="max_rows",
                   help="rows per Maccor MWF / Arbin simulation file (default 3750 / 100000)")
    f.add_argument("--min-segment-s", type=positive_float, dest="min_segment_s",
                   help="shortest profile segment, s (default 0.1)")
    f.add_argument("--no-check", action="store_true", help="do not run the exported test on the --cell model")


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("source", help="procedure.json, profile.parquet, profile .csv or a cycler schedule file")
    p.add_argument("--to", required=True, help="maccor,arbin,biologic,neware,pybamm,csv or all")
    p.add_argument("-o", "--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--cell", help="parameters.json of the cell to test: capacity, voltage limits, optional rating")
    p.add_argument("--mode", choices=("current", "power"), default="current",
                   help="profile input: cell current or cell power (battery power / cells); default current")
    add_rating_options(p)


def rating_and_plan(args: argparse.Namespace, drive_limits: tuple[float, float] | None = None,
                    drive_capacity: float | None = None) -> tuple[Any, Any, dict | None]:
    """The cell rating and the test plan from --cell, --test, --limits and the options."""

    from ..errors import ConfigError
    from ..schedules.limits import read_limits_toml, rating_from
    from ..schedules.plan import load_test

    params = None
    if getattr(args, "cell", None):
        from ..cell.params_io import read_parameters
        params = dict(read_parameters(args.cell)[0])  # checked: types, ranges, OCV rising with SOC
        params["_source"] = str(args.cell)
    plan = load_test(args.test)
    layers = []
    if params is None and (drive_limits or drive_capacity):
        base = {}
        if drive_capacity:
            base["capacity_Ah"] = float(drive_capacity)
        if drive_limits:
            base["voltage_min_V"], base["voltage_max_V"] = map(float, drive_limits)
        layers.append(("the source's cell", base))
    if plan.limits:
        layers.append((str(args.test), plan.limits))
    if args.limits:
        layers.append((str(args.limits), read_limits_toml(args.limits)))
    cli = {"capacity_Ah": args.capacity_Ah, "voltage_min_V": args.v_min, "voltage_max_V": args.v_max,
           "max_charge_current_A": args.max_charge_current_A or args.max_current_A,
           "max_discharge_current_A": args.max_discharge_current_A or args.max_current_A,
           "thermocouple": args.thermocouple, "temperature_max_C": args.t_max_C,
           "safety_margin_V": args.safety_margin_V}
    layers.append(("command line", {k: v for k, v in cli.items() if v is not None}))
    rating = rating_from(params, *layers)
    if rating.thermocouple and rating.temperature_max_C is None:
        raise ConfigError("--thermocouple needs a temperature limit (--t-max-C or temperature_max_C in --limits)")
    from dataclasses import replace
    over = {}
    if args.repeat:
        over["repeat"] = args.repeat
    if args.until_voltage:
        over["until_voltage"] = True
    if args.soc_start is not None:
        over["soc_start"] = args.soc_start
    if args.name:
        over["name"] = args.name
    return rating, replace(plan, **over) if over else plan, params


def run_export(args: argparse.Namespace, source: Any, out_dir: Any = None) -> Any:
    """Export *source* (a Drive or a Schedule) with the options in *args* into
    *out_dir* (default ``args.out``; a command passes its temporary output
    folder, the result names ``args.out``); returns the
    :class:`~cyclerkit.schedules.export.ExportResult`."""
    from ..errors import ConfigError
    from ..schedules.export import export, parse_targets

    targets = parse_targets(args.to)
    dialects = tuple(d.strip() for d in args.arbin.split(",") if d.strip())
    if not dialects or any(d not in ("sdu", "sdx") for d in dialects):
        raise ConfigError(f"--arbin {args.arbin!r}: expected sdu, sdx or sdu,sdx")
    lim = {k: v for k, v in (("max_rows", args.max_rows), ("min_segment_s", args.min_segment_s)) if v is not None}
    drive_limits = getattr(source, "voltage_limits_V", None)
    drive_cap = getattr(source, "capacity_Ah", None)
    rating, plan, params = rating_and_plan(args, drive_limits, drive_cap)
    res = export(source, targets, args.out if out_dir is None else out_dir, rating=rating, plan=plan,
                 clip=args.clip, name=args.name or None, arbin_dialects=dialects,
                 limit_overrides={"maccor": lim, "arbin": lim}, strict=args.to.strip().lower() != "all",
                 final_dir=args.out)
    if params is not None and not args.no_check:
        res.checks["cell_model"] = check_on_cell(res, args.cell, source)
    return res


def check_on_cell(res: Any, cell_path: str, source: Any) -> dict[str, Any]:
    """Run the exported test on the fitted ECM: voltage inside the safety
    window, charge per repetition as stated."""
    from ..cell import CellModel
    from ..schedules.emulate import run_schedule

    cell = CellModel.from_parameters(cell_path)
    run = run_schedule(res.schedule, cell, soc0=0.5)
    out = run.summary()
    drive_labels = {s.label for s in res.schedule.steps if s.label.startswith("drive ") or s.label == "drive profile"}
    reps = sum(1 for r in run.runs if r.label == next(iter(sorted(drive_labels)), ""))
    out["drive_throughput_Ah"] = run.throughput_Ah(drive_labels)
    exp = res.expected.get("drive_throughput_Ah_per_repetition")
    if exp and reps:
        out["drive_throughput_per_repetition_Ah"] = out["drive_throughput_Ah"] / reps
        out["throughput_error_rel"] = out["drive_throughput_per_repetition_Ah"] / exp - 1.0
    s = res.schedule.safety
    out["inside_safety_window"] = bool(s.voltage_min_V <= out["voltage_min_V"] and out["voltage_max_V"] <= s.voltage_max_V)
    return out


def summary_text(res: Any) -> str:
    s = res.summary()
    lines = [f"{s['name']}: {s['n_steps']} steps, {s['timed_total_s']:.0f} s of timed steps"
             + (f" + {s['open_ended_steps']} step(s) ending on voltage/current" if s["open_ended_steps"] else "")]
    saf = s["safety"]
    lines.append(f"safety on every step: {saf['voltage_min_V']:g}..{saf['voltage_max_V']:g} V, current "
                 f"-{saf['discharge_current_max_A']:g}/+{saf['charge_current_max_A']:g} A"
                 + (f", {saf['temperature_max_C']:g} degC on thermocouple {saf['thermocouple']}"
                    if saf.get("thermocouple") else "") + " -> safe end (rest, end)")
    e = s["expected"]
    if "drive_throughput_Ah_per_repetition" in e:
        lines.append(f"drive part: {e['drive_steps']} steps, {e['drive_duration_s']:.0f} s, "
                     f"{e['drive_throughput_Ah_per_repetition']:.4g} Ah throughput per repetition")
    for t, files in s["files"].items():
        lines.append(f"{t:9s} " + ", ".join(Path(f).name for f in files[:4])
                     + (f" (+{len(files) - 4} more)" if len(files) > 4 else ""))
    for t, why in s["skipped"].items():
        lines.append(f"{t:9s} skipped: {why}")
    for c in s["clips"]:
        lines.append(f"clip: {c}")
    cm = s["checks"].get("cell_model")
    if cm:
        lines.append(f"on the cell model: {cm['voltage_min_V']:.3f}..{cm['voltage_max_V']:.3f} V "
                     f"({'inside' if cm['inside_safety_window'] else 'OUTSIDE'} the safety window), "
                     f"{len(cm['safety_trips'])} safety trip(s)"
                     + (f", drive throughput {cm['throughput_error_rel'] * 100:+.2f} % of the stated"
                        if "throughput_error_rel" in cm else ""))
    return "\n".join(lines)


def load_source(args: argparse.Namespace) -> Any:
    from ..schedules.sources import detect_schedule, read_procedure_json, read_profile, read_schedule

    path = Path(args.source)
    if not path.is_file():
        from ..errors import DataError
        raise DataError(f"{path}: no such file")
    if path.suffix.lower() == ".json":
        return read_procedure_json(path)
    if path.suffix.lower() in (".parquet", ".csv") and detect_schedule(path) is None:
        return read_profile(path, mode=args.mode, capacity_Ah=args.capacity_Ah)
    return read_schedule(path)


def run(args: argparse.Namespace) -> int:
    from .._io import output_folder
    from ._common import emit

    source = load_source(args)
    # written into a temporary folder and moved into place only when the export, its read-back and
    # the check on the cell model have all succeeded (docs/cli.md, "Output folders")
    with output_folder(args.out, command="export") as tmp:
        res = run_export(args, source, out_dir=tmp)
    emit(args, res.summary(), lambda: summary_text(res))
    return 0
