"""PyBaMM experiments: the same test as step strings, so it can be simulated
before it is run (reference notes section 7).

Writes ``<name>_pybamm.json``::

    {"format": "cyclerkit.schedules.pybamm/1",
     "sign_convention": "PyBaMM: current > 0 DISCHARGES ...",
     "blocks": [{"repeat": 1, "steps": ["Rest for 600 seconds", ...]},
                {"repeat": 5, "steps": ["Discharge at 30.5 A for 25 seconds or until 3 V",
                                        {"current_csv": "<name>_pybamm_profile1.csv", "duration_s": 1369}]},
                ...],
     "termination": "2.9 V",                      # range tests: the lower voltage limit
     "voltage_limits_V": [2.9, 4.3]}

and, for profile steps, ``time_s,current_A`` CSVs with PyBaMM's sign (+ =
discharge), first row at t = 0, one row per segment start plus the end.
PyBaMM interpolates such a table linearly where a cycler holds each value
(zero-order hold): with 1 s segments the charge differs by about
0.5 |dI| dt per step.  Strings: ``Rest for d seconds``, ``(Dis)charge at
x A|W for d seconds [or until v V]``, ``Charge at x A until v V`` + ``Hold
at v V until c A`` for CC-CV.  Loops become repeated blocks
(:func:`to_experiment` unrolls them, capped by *max_repeats*).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_path, write_text_atomic
from ..errors import DataError
from ._text import join_columns, num, safe_name
from .model import SafetyLimits, Schedule, Step, validate

FORMAT = "cyclerkit.schedules.pybamm/1"


def _until(step: Step) -> str:
    vs = [e for e in step.ends if e.quantity == "voltage_V"]
    if not vs:
        return ""
    want = "<=" if step.direction == "discharge" else ">="
    sel = [e for e in vs if e.operator == want] or vs
    return f" or until {num(sel[0].value, 4)} V"


def step_strings(step: Step, profile_csv: str | None = None) -> list[Any]:
    """PyBaMM operating conditions for one neutral step."""
    d = step.duration_s
    if step.kind == "rest":
        return [f"Rest for {num(d, 3)} seconds"]
    if step.kind in ("current", "power"):
        word = "Charge" if step.value > 0 else "Discharge"
        unit = "A" if step.kind == "current" else "W"
        if step.c_rate:
            unit = "C"
        mag = num(abs(step.value), 6)
        if d is None:
            until = _until(step)
            if not until:
                raise DataError(f"step {step.label!r}: a PyBaMM step needs a time or a voltage end")
            return [f"{word} at {mag} {unit} until {until.split('until ')[1]}"]
        return [f"{word} at {mag} {unit} for {num(d, 3)} seconds{_until(step)}"]
    if step.kind == "cccv":
        word = "Charge" if step.value > 0 else "Discharge"
        return [f"{word} at {num(abs(step.value), 6)} {'C' if step.c_rate else 'A'} until {num(step.cv_voltage_V, 4)} V",
                f"Hold at {num(step.cv_voltage_V, 4)} V until {num(abs(step.cutoff_current_A), 6)} "
                f"{'C' if step.c_rate else 'A'}"]
    if step.kind == "cv":
        if step.cutoff_current_A is None:
            return [f"Hold at {num(step.value, 4)} V for {num(d or 1.0, 3)} seconds"]
        return [f"Hold at {num(step.value, 4)} V until {num(abs(step.cutoff_current_A), 6)} A"]
    if step.kind == "profile":
        return [{"current_csv" if step.profile.quantity == "current_A" else "power_csv": profile_csv,
                 "duration_s": step.profile.total_s}]
    raise DataError(f"step {step.label!r}: a {step.kind!r} step has no PyBaMM form")


def experiment_blocks(schedule: Schedule, csv_names: dict[str, str] | None = None) -> list[dict[str, Any]]:
    """The schedule as blocks ``{"repeat": n, "steps": [...]}`` (one level of loops)."""
    csv_names = csv_names or {}
    blocks: list[dict[str, Any]] = [{"repeat": 1, "steps": []}]
    depth = 0
    for s in schedule.steps:
        if s.kind == "loop_start":
            depth += 1
            if depth > 1:
                raise DataError(f"{schedule.name}: nested loops have no PyBaMM block form")
            blocks.append({"repeat": 1, "steps": [], "label": s.label})
        elif s.kind == "loop_end":
            depth -= 1
            blocks[-1]["repeat"] = int(s.loop_count)
            blocks.append({"repeat": 1, "steps": []})
        elif s.kind in ("end", "advance_cycle"):
            continue
        elif s.kind in ("formula", "other"):
            raise DataError(f"{schedule.name} step {s.label!r}: a {s.kind} step ({s.note}) has no PyBaMM form")
        else:
            blocks[-1]["steps"] += step_strings(s, csv_names.get(s.label))
    return [b for b in blocks if b["steps"]]


def profile_frame_text(step: Step) -> str:
    """PyBaMM's current (or power) table for a profile step: + = DISCHARGE."""
    p = step.profile
    t = np.concatenate([[0.0], np.cumsum(p.duration_s)])
    v = -np.concatenate([p.values, p.values[-1:]])
    col = "current_A" if p.quantity == "current_A" else "power_W"
    lines = [f"# PyBaMM sign: {col} > 0 DISCHARGES (negated cyclerkit sign); linear interpolation between rows",
             f"time_s,{col}"]
    return "\n".join(lines) + "\n" + join_columns([t, v], [4, 6], sep=",")


def write_pybamm(schedule: Schedule, out_dir: str | Path, *, name: str | None = None, **_: Any) -> list[Path]:
    """Write ``<name>_pybamm.json`` and its profile CSVs."""
    validate(schedule)
    stem = safe_name(name or schedule.name)
    out = Path(out_dir)
    csvs: dict[str, str] = {}
    texts: dict[str, str] = {}
    k = 0
    for s in schedule.steps:
        if s.kind == "profile":
            k += 1
            csvs[s.label] = f"{stem}_pybamm_profile{k}.csv"
            texts[csvs[s.label]] = profile_frame_text(s)
    blocks = experiment_blocks(schedule, csvs)
    safety = schedule.safety or SafetyLimits()
    until_v = bool(schedule.source.get("until_voltage"))
    doc = {"format": FORMAT, "name": schedule.name,
           "sign_convention": "PyBaMM: current > 0 DISCHARGES; the strings say Charge/Discharge in words",
           "blocks": blocks,
           "termination": (f"{num(_lowest_operating(schedule), 4)} V" if until_v else None),
           "voltage_limits_V": [safety.voltage_min_V, safety.voltage_max_V],
           "capacity_Ah": schedule.capacity_Ah,
           "notes": ["temperature is not part of PyBaMM step strings; set it in the parameter values",
                     "profiles are interpolated linearly by PyBaMM (cyclers hold each value)"]}
    written = []
    for nm, text in texts.items():
        with atomic_path(out / nm) as tmp:
            tmp.write_text(text, encoding="ascii")
        written.append(out / nm)
    target = write_text_atomic(out / f"{stem}_pybamm.json", json.dumps(doc, indent=1) + "\n")
    return [target] + written


def _lowest_operating(schedule: Schedule) -> float:
    lo = [e.value for s in schedule.steps for e in s.ends if e.quantity == "voltage_V" and e.operator == "<="]
    if lo:
        return min(lo)
    if schedule.safety and schedule.safety.voltage_min_V is not None:
        return schedule.safety.voltage_min_V
    raise DataError(f"{schedule.name}: a range test needs a lower voltage limit")


def read_pybamm(path: str | Path) -> dict[str, Any]:
    """Read ``<name>_pybamm.json`` (the profile tables are loaded as arrays)."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read the PyBaMM experiment JSON: {exc}") from exc
    if doc.get("format") != FORMAT:
        raise DataError(f"{path}: format {doc.get('format')!r}, expected {FORMAT!r}")
    for b in doc["blocks"]:
        for st in b["steps"]:
            if isinstance(st, dict):
                key = "current_csv" if "current_csv" in st else "power_csv"
                import pandas as pd
                st["table"] = pd.read_csv(path.parent / st[key], comment="#").to_numpy(float)
    return doc


def to_experiment(doc: dict[str, Any], *, max_repeats: int | None = None, period_s: float = 1.0):  # pragma: no cover - needs pybamm
    """A ``pybamm.Experiment`` from :func:`read_pybamm`'s document (requires PyBaMM).
    Loops are unrolled, at most *max_repeats* times each."""
    import pybamm

    ops: list[Any] = []
    for b in doc["blocks"]:
        steps = []
        for st in b["steps"]:
            if isinstance(st, dict):
                tab = st["table"]
                f = pybamm.step.current if "current_csv" in st else pybamm.step.power
                steps.append(f(tab, period=f"{period_s} seconds"))
            else:
                steps.append(f"{st} ({period_s} second period)")
        n = b["repeat"] if max_repeats is None else min(b["repeat"], max_repeats)
        ops += [tuple(steps)] * n
    kw = {"termination": doc["termination"]} if doc.get("termination") else {}
    return pybamm.Experiment(ops, **kw)
