"""Maccor procedure files (``.000``, XML) — writer and reader.

Grammar (reference notes schedules_and_cycles.md section 2, checked against
the BEEP templates): ``MaccorTestProcedure/header`` (BuildTestVersion
1.5.7006.32043, BTVersion 11) and ``ProcSteps/TestStep`` with the children
``StepType, StepMode, StepValue, Limits, Ends, Reports, Range, Option1..3,
StepNote`` in that order; the enumerations are 8-character space-padded
strings (:data:`STEP_TYPES`, ``'Current '``, ``'StepTime'``, ...) and the
operators 3 characters (``' = '``, ``'>= '``, ``'<= '``); jumps are 1-based
3-digit step numbers; times ``HH:MM:SS`` (``::.1`` below a second).

Signs: Maccor writes magnitudes and the direction in the step type
(``' Charge '`` / ``'Dischrge'``); cyclerkit's signed value (> 0 charge) is
split here.  Loops are ``Do n`` ... ``Loop n`` (the Loop step ends with
``Loop Cnt = <next step> <count>``, n = nesting depth <= 3).  A profile
becomes one ``FastWave`` step per waveform file (:mod:`.maccor_waveform`),
with empty Ends as in every observed file.  Every other charge-moving step
and every rest carries the safety ends (voltage window, rated current,
thermocouple when named) marked ``ChanSafetyEnd`` and jumping to the safe
end.  Power steps use StepMode ``'Power   '`` (UNVERIFIED spelling: no
public file has one).
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import hms, num, parse_hms, safe_name
from .limits import ClipReport, FormatLimits, check_profile_segments, format_limits
from .maccor_waveform import MAX_NAME, quantise, read_mwf, split_rows, write_mwf
from .model import NEXT, End, SafetyLimits, Schedule, Step, validate

HEADER = ("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<?maccor-application progid=\"Maccor Procedure File\"?>\n"
          "<MaccorTestProcedure>\n  <header>\n    <BuildTestVersion>\n      <major>1</major>\n      <minor>5</minor>\n"
          "      <release>7006</release>\n      <build>32043</build>\n    </BuildTestVersion>\n"
          "    <FileFormatVersion>\n      <BTVersion>11</BTVersion>\n    </FileFormatVersion>\n"
          "    <ProcDesc>\n      <desc>{desc}</desc>\n    </ProcDesc>\n  </header>\n  <ProcSteps>\n")
FOOTER = "  </ProcSteps>\n</MaccorTestProcedure>\n"

#: exact (padded) StepType strings seen in Maccor files
STEP_TYPES = {"charge": " Charge ", "discharge": "Dischrge", "rest": "  Rest  ", "end": "  End   ",
              "advance_cycle": "AdvCycle", "fastwave": "FastWave", "chg_func": "Chg Func",
              "pause": " Pause  ", "fra": "  FRA   "}
STEP_MODES = {"current": "Current ", "voltage": "Voltage ", "power": "Power   ", "none": " " * 8}
END_TYPES = {"time_s": "StepTime", "voltage_V": "Voltage ", "current_A": "Current ", "charge_Ah": "Amp Hour",
             "temperature_C": "Themocpl", "loop": "Loop Cnt"}
OPERS = {">=": "&gt;= ", "<=": "&lt;= ", "=": " = "}
MAX_LOOP_DEPTH = 3
CHILD_ORDER = ("StepType", "StepMode", "StepValue", "Limits", "Ends", "Reports", "Range", "Option1", "Option2",
               "Option3", "StepNote")


def _esc(s: str) -> str:
    return s.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


def _end_xml(etype: str, oper: str, step: int, value: str, safety: bool = False) -> str:
    out = ("        <EndEntry>\n"
           f"          <EndType>{etype}</EndType>\n          <SpecialType> </SpecialType>\n"
           f"          <Oper>{OPERS[oper]}</Oper>\n          <Step>{step:03d}</Step>\n"
           f"          <Value>{_esc(value)}</Value>\n")
    if safety:
        out += "          <ChanSafetyEnd>True</ChanSafetyEnd>\n"
    return out + "        </EndEntry>\n"


def _step_xml(stype: str, mode: str, value: str, limits: list[tuple[str, str]], ends: list[str],
              reports: list[tuple[str, str]], *, control: bool, note: str) -> str:
    out = ["    <TestStep>\n", f"      <StepType>{stype}</StepType>\n", f"      <StepMode>{mode}</StepMode>\n",
           f"      <StepValue>{_esc(value)}</StepValue>\n"]
    if limits:
        out.append("      <Limits>\n" + "".join(f"        <{k}>{_esc(v)}</{k}>\n" for k, v in limits) + "      </Limits>\n")
    else:
        out.append("      <Limits/>\n")
    out.append("      <Ends>\n" + "".join(ends) + "      </Ends>\n" if ends else "      <Ends/>\n")
    if reports:
        out.append("      <Reports>\n" + "".join(
            f"        <ReportEntry>\n          <ReportType>{t}</ReportType>\n          <Value>{_esc(v)}</Value>\n"
            "        </ReportEntry>\n" for t, v in reports) + "      </Reports>\n")
    else:
        out.append("      <Reports/>\n")
    opt = "" if control else "N"
    out.append(f"      <Range>{'' if control else 'A'}</Range>\n      <Option1>{opt}</Option1>\n"
               f"      <Option2>{opt}</Option2>\n      <Option3>{opt}</Option3>\n"
               f"      <StepNote>{_esc(note)}</StepNote>\n    </TestStep>\n")
    return "".join(out)


def _check_time(value: float, where: str, lim: FormatLimits, clip: bool, report: ClipReport) -> float:
    res = lim.time_resolution_s
    if not res:
        return value
    q = round(value / res) * res
    if abs(q - value) > 1e-6:
        if not clip:
            raise DataError(f"{where}: duration {value:g} s is not on the Maccor {res:g} s grid "
                            "(HH:MM:SS). Nothing written; use --clip to round (reported)")
        report.add(kind="time", message=f"{where}: duration {value:g} s rounded to {q:g} s (Maccor {res:g} s grid)")
    return max(q, res)


def _ends_xml(step: Step, number: dict[str, int], own: int) -> list[str]:
    out = []
    for e in step.ends:
        target = own + 1 if e.goto == NEXT else number[e.goto]
        if e.quantity == "time_s":
            out.append(_end_xml("StepTime", "=", target, hms(e.value)))
        else:
            val = num(abs(e.value)) + ("C" if e.c_rate else "")
            out.append(_end_xml(END_TYPES[e.quantity], e.operator, target, val))
    return out


def _safety_xml(step: Step, safety: SafetyLimits, target: int) -> list[str]:
    out = [_end_xml("Voltage ", ">=", target, num(safety.voltage_max_V), True),
           _end_xml("Voltage ", "<=", target, num(safety.voltage_min_V), True)]
    if step.kind in ("current", "power", "cccv", "cv"):
        lim = safety.charge_current_max_A if step.direction == "charge" else safety.discharge_current_max_A
        out.append(_end_xml("Current ", ">=", target, num(lim), True))
    if safety.thermocouple and safety.temperature_max_C is not None:
        # value "<channel>/<degC>" as seen in Maccor files (UNVERIFIED reading of the field)
        out.append(_end_xml("Themocpl", ">=", target, f"{safety.thermocouple}/{num(safety.temperature_max_C, 1)}",
                            True))
    return out


def _report(interval_s: float) -> list[tuple[str, str]]:
    return [("StepTime", hms(interval_s))]


def maccor_text(schedule: Schedule, *, waveform_names: dict[str, list[str]] | None = None,
                limits: FormatLimits | None = None, clip: bool = False,
                report: ClipReport | None = None) -> str:
    """The ``.000`` text of *schedule* (profile steps need their waveform
    file names in *waveform_names*, label -> names)."""
    validate(schedule)
    lim = limits or format_limits("maccor")
    report = report if report is not None else ClipReport()
    safety = schedule.safety or SafetyLimits()
    safety.require("maccor")
    wf = waveform_names or {}
    # pass 1: numbers of the Maccor steps each neutral step starts at
    number: dict[str, int] = {}
    k = 1
    for s in schedule.steps:
        number[s.label] = k
        k += len(wf.get(s.label, [])) if s.kind == "profile" else 1
    n_total = k - 1
    if lim.max_steps and n_total > lim.max_steps:
        raise DataError(f"{schedule.name}: {n_total} Maccor steps exceed the format's {lim.max_steps} "
                        "(3-digit step numbers). Nothing written; export fewer repetitions or longer waveform files")
    target = number[schedule.safety_target]
    depth: list[str] = []
    level: dict[str, int] = {}
    parts = [HEADER.format(desc=_esc(schedule.name))]
    for s in schedule.steps:
        own = number[s.label]
        where = f"{schedule.name} step {own} ({s.label!r})"
        safe = [] if s.label == schedule.safety_target else _safety_xml(s, safety, target)
        if s.kind == "loop_start":
            depth.append(s.label)
            if len(depth) > MAX_LOOP_DEPTH:
                raise DataError(f"{where}: loops nested deeper than {MAX_LOOP_DEPTH} (Maccor Do 1..Do 3)")
            level[s.label] = len(depth)
            parts.append(_step_xml(f"  Do {len(depth)}  ", STEP_MODES["none"], "", [], [], [], control=True,
                                   note=s.note))
        elif s.kind == "loop_end":
            n = level[s.loop_to]
            depth.pop()
            parts.append(_step_xml(f" Loop {n} ", STEP_MODES["none"], "", [],
                                   [_end_xml("Loop Cnt", "=", own + 1, str(int(s.loop_count)))], [], control=True,
                                   note=s.note))
        elif s.kind == "advance_cycle":
            parts.append(_step_xml("AdvCycle", STEP_MODES["none"], "", [], [], [], control=True, note=s.note))
        elif s.kind == "end":
            parts.append(_step_xml("  End   ", STEP_MODES["none"], "", [], [], [], control=True, note=s.note))
        elif s.kind == "profile":
            for name in wf[s.label]:
                parts.append(_step_xml("FastWave", STEP_MODES["none"], name, [], [], [], control=True, note=""))
        elif s.kind in ("rest", "current", "power", "cccv", "cv", "formula"):
            ends = []
            if s.duration_s is not None:
                d = _check_time(s.duration_s, where, lim, clip, report)
                ends.append(_end_xml("StepTime", "=", own + 1, hms(d)))
            stype = STEP_TYPES["rest"] if s.kind == "rest" else STEP_TYPES[s.direction if s.direction != "rest"
                                                                             else "charge"]
            mode, value, limits_ = STEP_MODES["none"], "", []
            cr = "C" if s.c_rate else ""
            if s.kind in ("current", "cccv"):
                mode, value = STEP_MODES["current"], num(abs(s.value)) + cr
                if s.kind == "cccv":
                    limits_ = [("Voltage", num(s.cv_voltage_V))]
                    ends.insert(0, _end_xml("Current ", "<=", own + 1, num(abs(s.cutoff_current_A)) + cr))
            elif s.kind == "power":
                mode, value = STEP_MODES["power"], num(abs(s.value))
            elif s.kind == "cv":
                mode, value = STEP_MODES["voltage"], num(s.value)
                if s.current_limit_A is not None:
                    limits_ = [("Current", num(abs(s.current_limit_A)) + cr)]
                if s.cutoff_current_A is not None:
                    ends.insert(0, _end_xml("Current ", "<=", own + 1, num(abs(s.cutoff_current_A)) + cr))
            elif s.kind == "formula":
                stype = "Chg Func" if s.value >= 0 else "Dis Func"
                mode, value = STEP_MODES["current"], s.note
            ends += _ends_xml(s, number, own)
            parts.append(_step_xml(stype, mode, value, limits_, ends + safe, _report(s.log_interval_s),
                                   control=False, note="" if s.kind == "formula" else s.note or s.label))
        else:
            raise DataError(f"{where}: a {s.kind!r} step ({s.note}) cannot be written as a Maccor step")
    parts.append(FOOTER)
    return "".join(parts)


def write_maccor(schedule: Schedule, out_dir: str | Path, *, name: str | None = None,
                 limits: FormatLimits | None = None, clip: bool = False, report: ClipReport | None = None,
                 report_s: float | None = None) -> list[Path]:
    """Write ``<name>.000`` and, for profile steps, the ``.MWF`` waveform
    files it references (split at ``limits.max_rows`` rows).  Everything is
    checked before the first file is written."""
    lim = limits or format_limits("maccor")
    report = report if report is not None else ClipReport()
    out = Path(out_dir)
    stem = safe_name(name or schedule.name)
    safety = schedule.safety or SafetyLimits()
    safety.require("maccor")
    waves: dict[str, list[str]] = {}
    pending: list[tuple[Path, Any]] = []
    n_prof = sum(1 for s in schedule.steps if s.kind == "profile")
    for j, s in enumerate((s for s in schedule.steps if s.kind == "profile"), 1):
        prof = check_profile_segments(s.profile, min_segment_s=lim.min_segment_s, target="Maccor FastWave",
                                      clip=clip, report=report, label=f"{schedule.name} {s.label!r}")
        pieces = split_rows(quantise(prof), lim.max_rows)
        base = safe_name(stem, MAX_NAME - 6) + (f"_{j}" if n_prof > 1 else "")
        names = [base if len(pieces) == 1 else f"{base}_{k:03d}" for k in range(1, len(pieces) + 1)]
        waves[s.label] = names
        vmin, vmax = _operating_window(s, safety)
        for nm, piece in zip(names, pieces):
            pending.append((out / f"{nm}.MWF", (piece, vmin, vmax, report_s or min(s.log_interval_s, 1.0))))
    text = maccor_text(schedule, waveform_names=waves, limits=lim, clip=clip, report=report)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for path, (piece, vmin, vmax, rep) in pending:
        written.append(write_mwf(path, piece, voltage_min_V=vmin, voltage_max_V=vmax, report_s=rep))
    target = out / f"{stem}.000"
    with atomic_path(target) as tmp:
        with open(tmp, "w", encoding="ascii", errors="replace", newline="") as fh:
            fh.write(text)
    return [target] + written


def _operating_window(step: Step, safety: SafetyLimits) -> tuple[float, float]:
    """Row end conditions of a waveform: the step's own voltage ends, else the safety window."""
    lo = [e.value for e in step.ends if e.quantity == "voltage_V" and e.operator == "<="]
    hi = [e.value for e in step.ends if e.quantity == "voltage_V" and e.operator == ">="]
    return (max(lo) if lo else safety.voltage_min_V, min(hi) if hi else safety.voltage_max_V)


# --------------------------------------------------------------------------- reader
def _text(el: ET.Element | None, tag: str) -> str:
    if el is None:
        return ""
    t = el.findtext(tag)
    return "" if t is None else t


def _value(text: str, where: str) -> tuple[float, bool]:
    t = text.strip()
    c = t.upper().endswith("C")
    try:
        return float(t[:-1] if c else t), c
    except ValueError as exc:
        raise DataError(f"{where}: value {text!r} is not a number") from exc


def read_maccor(path: str | Path, *, load_waveforms: bool = True) -> Schedule:
    """Read a Maccor ``.000`` procedure into the neutral model.

    Voltage ends that recur on most steps with the same target, and ends
    marked ``ChanSafetyEnd``, become the schedule's :class:`SafetyLimits`
    (removed from the per-step ends).  ``FastWave`` steps load their
    ``.MWF`` from the same folder when present.

    Raises
    ------
    ParseError
        Not a Maccor procedure, or a step of unknown type (BEEP's
        ``Do Test`` fixture), naming the step.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ParseError(path, f"not a readable Maccor procedure XML: {exc}") from exc
    if root.tag != "MaccorTestProcedure" or root.find("ProcSteps") is None:
        raise ParseError(path, f"root element {root.tag!r}: expected MaccorTestProcedure with ProcSteps")
    xsteps = list(root.find("ProcSteps"))
    labels = [str(k) for k in range(1, len(xsteps) + 1)]
    raw: list[dict[str, Any]] = []
    for k, ts in enumerate(xsteps, 1):
        where = f"{path} step {k}"
        stype = _text(ts, "StepType")
        known = {v.strip().lower(): key for key, v in STEP_TYPES.items()}
        st = stype.strip()
        is_do, is_loop = st.startswith("Do "), st.startswith("Loop ")
        if (is_do or is_loop) and not st.split()[-1].isdigit():
            raise ParseError(path, f"step {k}: invalid StepType {stype!r} (loops are 'Do n' / 'Loop n')")
        if not (is_do or is_loop or st.lower() in known or st == "Dis Func"):
            raise ParseError(path, f"step {k}: unknown StepType {stype!r}")
        ends = []
        safety_ends = []
        for e in ts.iter("EndEntry"):
            et, op, goto, val = (_text(e, "EndType").strip(), _text(e, "Oper").strip(), _text(e, "Step").strip(),
                                 _text(e, "Value"))
            try:
                tgt = int(goto)
            except ValueError as exc:
                raise ParseError(path, f"step {k}: EndEntry Step {goto!r} is not a step number") from exc
            rec = (et, op, tgt, val, (_text(e, "ChanSafetyEnd").strip().lower() == "true"))
            ends.append(rec)
        lim = {child.tag: child.text or "" for child in (ts.find("Limits") if ts.find("Limits") is not None else [])}
        rep = [(_text(r, "ReportType").strip(), _text(r, "Value")) for r in ts.iter("ReportEntry")]
        raw.append({"type": st, "mode": _text(ts, "StepMode").strip(), "value": _text(ts, "StepValue") or "",
                    "ends": ends, "limits": lim, "reports": rep, "note": _text(ts, "StepNote") or "",
                    "where": where, "safety": safety_ends})
    safety, is_safety = _derive_safety(raw, len(raw))
    steps: list[Step] = []
    do_stack: dict[str, list[str]] = {}
    for k, r in enumerate(raw, 1):
        where, st = r["where"], r["type"]
        label = labels[k - 1]
        log = 1.0
        for t, v in r["reports"]:
            if t == "StepTime":
                try:
                    log = parse_hms(v, where)
                except DataError:
                    pass
                break
        ends: list[End] = []
        duration = None
        cutoff = None
        for rec in r["ends"]:
            et, op, tgt, val, _chan = rec
            if is_safety(rec):
                continue
            goto = NEXT if tgt == k + 1 else (labels[tgt - 1] if 1 <= tgt <= len(labels) else None)
            if goto is None:
                raise ParseError(Path(where.split(" step ")[0]), f"step {k}: EndEntry jumps to step {tgt}, "
                                 f"which does not exist ({len(labels)} steps)")
            if et == "StepTime":
                t = parse_hms(val, where)
                if goto == NEXT and duration is None:
                    duration = t
                else:
                    ends.append(End("time_s", ">=", t, goto))
            elif et == "Loop Cnt":
                continue
            else:
                q = {"Voltage": "voltage_V", "Current": "current_A", "Amp Hour": "charge_Ah",
                     "Themocpl": "temperature_C"}.get(et)
                if q is None:
                    raise ParseError(Path(where.split(" step ")[0]), f"step {k}: unknown EndType {et!r}")
                if q == "temperature_C":
                    val = val.split("/")[-1]
                v, c = _value(val, where)
                o = ">=" if op.startswith(">") else "<=" if op.startswith("<") else ">="
                if q == "current_A" and o == "<=" and goto == NEXT and cutoff is None:
                    cutoff = (v, c)
                    continue
                ends.append(End(q, o, v, goto, c_rate=c))
        sign = 1.0 if st == "Charge" or st == "Chg Func" else -1.0
        if st.startswith("Do "):
            do_stack.setdefault(st.split()[-1], []).append(label)
            steps.append(Step("loop_start", label, note=r["note"]))
        elif st.startswith("Loop "):
            n = st.split()[-1]
            if not do_stack.get(n):
                raise ParseError(Path(where.split(" step ")[0]), f"step {k}: {st!r} without a matching 'Do {n}'")
            cnt = [rec for rec in r["ends"] if rec[0] == "Loop Cnt"]
            count = int(float(cnt[0][3])) if cnt else 1
            steps.append(Step("loop_end", label, loop_to=do_stack[n].pop(), loop_count=count, note=r["note"]))
        elif st == "End":
            steps.append(Step("end", label, note=r["note"]))
        elif st == "AdvCycle":
            steps.append(Step("advance_cycle", label, note=r["note"]))
        elif st == "Rest":
            steps.append(Step("rest", label, duration_s=duration, ends=tuple(ends), log_interval_s=log, note=r["note"]))
        elif st == "FastWave":
            prof = None
            if load_waveforms:
                cand = [p for p in path.parent.iterdir() if p.stem == r["value"] and p.suffix.lower() == ".mwf"]
                prof = read_mwf(cand[0]) if cand else None
            steps.append(Step("profile", label, profile=prof, note=f"FastWave {r['value']}"
                                                                 + ("" if prof is not None else " (waveform file not found)")))
        elif st in ("Chg Func", "Dis Func"):
            steps.append(Step("formula", label, value=sign, duration_s=duration, ends=tuple(ends), note=r["value"],
                              log_interval_s=log))
        elif st in ("Charge", "Dischrge"):
            mode = r["mode"]
            v, c = _value(r["value"], where) if r["value"].strip() else (0.0, False)
            if mode == "Current":
                if "Voltage" in r["limits"]:
                    cv = float(r["limits"]["Voltage"].split("|")[0])
                    steps.append(Step("cccv", label, value=sign * v, cv_voltage_V=cv,
                                      cutoff_current_A=cutoff[0] if cutoff else None, duration_s=duration,
                                      ends=tuple(ends), log_interval_s=log, note=r["note"], c_rate=c))
                else:
                    if cutoff:
                        ends.append(End("current_A", "<=", cutoff[0], NEXT, c_rate=cutoff[1]))
                    steps.append(Step("current", label, value=sign * v, duration_s=duration, ends=tuple(ends),
                                      log_interval_s=log, note=r["note"], c_rate=c))
            elif mode == "Voltage":
                il = r["limits"].get("Current")
                ilim, ic = _value(il, where) if il else (None, False)
                steps.append(Step("cv", label, value=v, current_limit_A=None if ilim is None else sign * ilim,
                                  cutoff_current_A=cutoff[0] if cutoff else None, duration_s=duration,
                                  ends=tuple(ends), log_interval_s=log, note=r["note"], c_rate=c or ic))
            elif mode == "Power":
                steps.append(Step("power", label, value=sign * v, duration_s=duration, ends=tuple(ends),
                                  log_interval_s=log, note=r["note"]))
            else:
                steps.append(Step("other", label, note=f"{st} {mode} {r['value']}".strip()))
        else:
            steps.append(Step("other", label, note=f"{st} {r['value']}".strip()))
    name = root.findtext("header/ProcDesc/desc") or path.stem
    return Schedule(name=name.strip() or path.stem, steps=steps, safety=safety,
                    source={"file": str(path), "format": "maccor", "maccor_steps": len(raw)})


def _derive_safety(raw: list[dict[str, Any]], n: int):
    """Safety limits: ends marked ChanSafetyEnd, plus voltage ends that recur
    (same operator, value and target) on at least half of the steps that
    have ends; returns the limits and a predicate for such end records."""
    from collections import Counter
    with_ends = [r for r in raw if r["ends"]]
    cnt: Counter = Counter()
    for r in with_ends:
        for rec in set((e[0], e[1], e[2], e[3]) for e in r["ends"] if e[0] == "Voltage"):
            cnt[rec] += 1
    common = {rec for rec, c in cnt.items() if with_ends and c >= max(2, len(with_ends) / 2)}

    def is_safety(rec: tuple) -> bool:
        return bool(rec[4]) or (rec[0], rec[1], rec[2], rec[3]) in common

    vmax = [float(r[3]) for r in common if r[1].startswith(">")]
    vmin = [float(r[3]) for r in common if r[1].startswith("<")]
    ich, idis = [], []
    for r in raw:
        for e in r["ends"]:
            if e[4] and e[0] == "Voltage":
                (vmax if e[1].startswith(">") else vmin).append(float(e[3]))
            if e[4] and e[0] == "Current" and e[1].startswith(">") and not e[3].strip().upper().endswith("C"):
                (ich if r["type"] == "Charge" else idis).append(float(e[3]))
    temps = [float(e[3].split("/")[-1]) for r in raw for e in r["ends"] if e[4] and e[0] == "Themocpl"]
    chans = [int(float(e[3].split("/")[0])) for r in raw for e in r["ends"]
             if e[4] and e[0] == "Themocpl" and "/" in e[3]]
    safety = SafetyLimits(voltage_min_V=min(vmin) if vmin else None, voltage_max_V=max(vmax) if vmax else None,
                          charge_current_max_A=max(ich) if ich else None,
                          discharge_current_max_A=max(idis) if idis else None,
                          temperature_max_C=max(temps) if temps else None, thermocouple=chans[0] if chans else None)
    return safety, is_safety


def xml_structure(path: str | Path) -> list[tuple[str, ...]]:
    """Child-element order of every TestStep (for structure checks)."""
    root = ET.parse(path).getroot()
    return [tuple(ch.tag for ch in ts) for ts in root.find("ProcSteps")]
