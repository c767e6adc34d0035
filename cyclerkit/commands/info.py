"""``cyclerkit info FILE``: what a file is and what is in it."""
from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING

from ._common import NON_NEGATIVE_INT, add_read_options, emit, read_kwargs

if TYPE_CHECKING:
    import pandas as pd

HELP = "show the detected format, rows, duration, sampling, steps, conversions and warnings of a file"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("file", nargs="?", help="cycler export to inspect")
    add_read_options(p)
    p.add_argument("--steps", type=NON_NEGATIVE_INT, default=30, metavar="N",
                   help="list at most N steps (default 30; 0 for none)")
    p.add_argument("--formats", action="store_true", help="list the formats cyclerkit reads and exit")


def step_table(df: "pd.DataFrame") -> "pd.DataFrame":
    """One row per executed step: id, type, start, duration, mean current, rows."""
    import numpy as np
    import pandas as pd
    key = df["step_count"] if "step_count" in df else pd.Series(np.zeros(len(df), dtype=int))
    t = df["test_time_second"]
    g = pd.DataFrame({"step": key.to_numpy(), "t": t.to_numpy(), "i": df["current_ampere"].to_numpy(),
                      "v": df["voltage_volt"].to_numpy()})
    if "step_id" in df:
        g["step_id"] = df["step_id"].to_numpy()
    agg = g.groupby("step", sort=False).agg(start_s=("t", "first"), end_s=("t", "last"), mean_current_A=("i", "mean"),
                                            v_start_V=("v", "first"), v_end_V=("v", "last"), rows=("t", "size"))
    if "step_id" in g:
        agg["step_id"] = g.groupby("step", sort=False)["step_id"].first()
    agg["duration_s"] = agg["end_s"] - agg["start_s"]
    imax = max(float(np.nanmax(np.abs(g["i"]))) if len(g) else 0.0, 1e-12)
    mean = agg["mean_current_A"]
    agg["type"] = np.where(mean.abs() < 0.01 * imax, "rest", np.where(mean > 0, "charge", "discharge"))
    if "step_type" in df:
        agg["source_type"] = df.groupby(key.to_numpy(), sort=False, observed=True)["step_type"].first().astype(str)
    return agg.reset_index()


def _fmt_duration(s: float) -> str:
    import numpy as np
    if not np.isfinite(s):
        return "?"
    d, rem = divmod(int(round(s)), 86400)
    h, rem = divmod(rem, 3600)
    m, sec = divmod(rem, 60)
    return (f"{d}d " if d else "") + f"{h:02d}:{m:02d}:{sec:02d}"


def summarise(df: "pd.DataFrame", meta) -> dict:
    import numpy as np
    t = df["test_time_second"].to_numpy()
    dt = np.diff(t)
    dt = dt[np.isfinite(dt) & (dt > 0)]
    return {
        "file": meta.source_path, "format": meta.format, "software_version": meta.software_version,
        "channel": meta.channel, "cell_id": meta.cell_id,
        "start_time_utc": meta.start_time_utc.isoformat() if meta.start_time_utc else None,
        "timezone_assumed": meta.timezone, "rows": int(len(df)),
        "duration_s": float(np.nanmax(t) - np.nanmin(t)) if len(t) else 0.0,
        "sampling_s": {"median": float(np.median(dt)) if dt.size else None,
                       "min": float(dt.min()) if dt.size else None, "max": float(dt.max()) if dt.size else None},
        "voltage_range_V": [float(np.nanmin(df.voltage_volt)), float(np.nanmax(df.voltage_volt))],
        "current_range_A": [float(np.nanmin(df.current_ampere)), float(np.nanmax(df.current_ampere))],
        "columns": list(df.columns), "current_sign": meta.source_current_sign,
        "source_units": meta.units, "conversions": meta.conversions, "warnings": meta.warnings,
    }


def _sign_evidence(entry) -> str:
    """One line saying why the current sign is what it is."""
    if not isinstance(entry, dict):
        return ""
    parts = [f"rule: {entry.get('rule')}"]
    if entry.get("state_column"):
        parts.append(f"{entry.get('rows_signed_like_their_state')} of "
                     f"{entry.get('loaded_rows_in_charge_or_discharge_states')} loaded rows signed like their state")
    vr = entry.get("voltage_response")
    if vr:
        parts.append(f"voltage jumps with the current at {vr['edges_agree']} edges, against at {vr['edges_against']}"
                     f"; drifts with it over {vr['drift_agree']} stretches, against over {vr['drift_against']}")
    if entry.get("uncertain"):
        parts.append("UNCERTAIN: state it with --sign")
    return "; ".join(parts)


def _records(args: argparse.Namespace, records: list[dict]) -> int:
    """The record table of a file that holds many (MATLAB structs)."""
    summary = {"file": args.file, "records": records}

    def text() -> str:
        width = max(len(r["name"]) for r in records)
        lines = [f"file:        {args.file}", f"records:     {len(records)} (read one with --record NAME, "
                 "several with a glob such as --record 'T25/SoC*/Cell1')",
                 f"  {'name':{width}s}  {'rows':>8s}  {'duration':>12s}"]
        lines += [f"  {r['name']:{width}s}  {r['rows']:8d}  {_fmt_duration(r['duration_s']):>12s}" for r in records]
        return "\n".join(lines)
    emit(args, summary, text)
    return 0


def run(args: argparse.Namespace) -> int:
    import pandas as pd

    from .. import parsers
    if args.formats:
        fmts = parsers.formats()
        emit(args, {"formats": fmts}, lambda: "\n".join(f"{name:16s} {desc}" for name, desc in fmts.items()))
        return 0
    if not args.file:
        from ..errors import UsageError
        raise UsageError("info needs a FILE (or --formats)")
    from ..schedules.sources import detect_schedule
    if args.format is None and detect_schedule(args.file) is not None:
        return _schedule_info(args)
    if args.record is None and "#" not in args.file and parsers.detect(args.file) == "matlab":
        records = parsers.list_records(args.file)
        if len(records) > 1:
            return _records(args, records)
    df, meta = parsers.read(args.file, **read_kwargs(args))
    info = summarise(df, meta)
    steps = step_table(df)
    if args.json:
        info["steps"] = json.loads(steps.to_json(orient="records"))
        print(json.dumps(info, indent=2, default=str))
        return 0
    print(f"file:        {info['file']}")
    print(f"format:      {info['format']}" + (f"  (software {meta.software_version})" if meta.software_version else ""))
    if meta.channel or meta.cell_id:
        print(f"channel:     {meta.channel or '-'}   cell: {meta.cell_id or '-'}")
    print(f"start (UTC): {info['start_time_utc'] or 'unknown'}   naive timestamps read as: {meta.timezone}")
    smp = info["sampling_s"]
    print(f"rows:        {info['rows']}   duration: {_fmt_duration(info['duration_s'])} ({info['duration_s']:.1f} s)")
    if smp["median"] is not None:
        print(f"sampling:    median {smp['median']:.3g} s (min {smp['min']:.3g} s, max {smp['max']:.3g} s)")
    print(f"voltage:     {info['voltage_range_V'][0]:.4f} .. {info['voltage_range_V'][1]:.4f} V   "
          f"current: {info['current_range_A'][0]:.4g} .. {info['current_range_A'][1]:.4g} A (+ = charge)")
    print(f"sign:        {meta.source_current_sign}")
    evidence = _sign_evidence(meta.extra.get("current_sign"))
    if evidence:
        print(f"  evidence:  {evidence}")
    print(f"columns:     {', '.join(df.columns)}")
    if meta.conversions:
        print("conversions:")
        for c in meta.conversions:
            print(f"  - {c}")
    print(f"warnings:    {len(meta.warnings) or 'none'}")
    for w in meta.warnings:
        print(f"  ! {w}")
    print(f"steps:       {len(steps)}")
    shown = steps.head(args.steps)
    cols = ["step"] + (["step_id"] if "step_id" in shown else []) + ["type", "start_s", "duration_s",
                                                                      "mean_current_A", "v_end_V", "rows"]
    with pd.option_context("display.width", 120, "display.max_columns", 20):
        print(shown[cols].to_string(index=False, float_format=lambda x: f"{x:.4g}"))
    if len(steps) > args.steps:
        print(f"  ... {len(steps) - args.steps} more steps (--steps N)")
    return 0


def _schedule_info(args: argparse.Namespace) -> int:
    """A cycler schedule (Maccor .000/.MWF, Arbin .sdu/.sdx, BioLogic .mps, Neware .xml):
    its steps, limits and total time."""
    from ..schedules.model import describe, describe_text
    from ..schedules.sources import read_schedule
    d = describe(read_schedule(args.file))
    emit(args, d, lambda: describe_text(d, max_steps=args.steps))
    return 0
