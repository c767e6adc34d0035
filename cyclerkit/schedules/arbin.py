"""Arbin MITS Pro schedules: ``.sdu`` (MITS Pro 7, "Schedule Version
7.00.13") and ``.sdx`` (MITS Pro 8, "Schedule Version 8.00.11") — writer
and reader.  Both are INI-style ``[Section]`` / ``key=value`` text,
latin-1 (reference notes schedules_and_cycles.md section 4).

Layout written: ``[Version Section]``, ``[Signature Section]``,
``[Schedule]`` (global settings, :data:`SCHEDULE_KEYS`, with the safety
scopes ``m_VoltageSafetyScope`` / ``m_CurrentSafetyScope`` /
``m_AuxTempSafetyScope`` as ``min^max``), ``[Schedule_StepN]`` (0-based,
:data:`STEP_KEYS_7`; the 8.x dialect sorts the keys, replaces
``m_szCurrentRange`` by ``m_nMaxCurrent`` and adds ``m_BlockByte``),
``[Schedule_StepN_LimitM]`` (:data:`LIMIT_KEYS`) and 16
``[Schedule_UserDefineSafetyK]`` slots.  Limits jump by step *label*
(``m_szGotoStep``), ``Next Step`` or ``End Test``, so labels are unique.

Signs: Arbin is signed with + = charge, the same as cyclerkit.  Control
types: ``Rest``, ``Current(A)``, ``CCCV`` (current, ``m_szExtCtrlValue1`` =
CV voltage, ends on ``PV_CHAN_CV_Stage_Current``), ``Voltage(V)``,
``Power(W)`` (UNVERIFIED spelling), ``Current Simulation`` /
``Power Simulation`` (UNVERIFIED) with a TAB two-column profile file
(``time<TAB>value``, times are segment END times starting at the first
duration, no header, LF, no newline after the last line), ``Set
Variable(s)`` for loops (BEEP's decoding: reset bit 2^(n+15) of test
counter n at the loop start, increment bit 2^n and ``TC_Countern`` limits
at the loop end).  Every step has voltage safety limits jumping to the
safe-end step, and a ``DV_Time`` logging limit.  Lines end CRLF (as BEEP
writes); the reader takes both.  Whether MITS checks the Signature GUID or
``m_uMUID`` is UNVERIFIED: a fresh GUID and 0 are written.
"""
from __future__ import annotations

import uuid
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import join_columns, num, safe_name
from .limits import ClipReport, FormatLimits, check_profile_segments, format_limits
from .model import NEXT, End, Profile, SafetyLimits, Schedule, Step, validate

VERSIONS = {"sdu": "Schedule Version 7.00.13", "sdx": "Schedule Version 8.00.11"}

#: [Schedule] keys in MITS Pro 7 order, with the values this writer uses by default
SCHEDULE_KEYS: tuple[tuple[str, str], ...] = (
    ("m_uMUID", "0"), ("m_szCreator", "cyclerkit"), ("m_szComments", ""), ("m_uMaxTimesOfUnsafe", "3"),
    ("m_fMinDtSeconds", "1"), ("m_bLogChanNormalData", "1"), ("m_bLogChanStatData", "1"),
    ("m_bLogChanAuxData", "1"), ("m_bLogSBData", "0"), ("m_bLogCANBMSData", "0"), ("m_bCheckCurrentSafety", "1"),
    ("m_bDefaultCurrentSafetyMode", "0"), ("m_uDefaultCurrentSafetyScopePercent", "105"),
    ("m_CurrentSafetyScope", ""), ("m_bCheckVoltageSafety", "1"), ("m_bDefaultVoltageSafetyMode", "0"),
    ("m_uDefaultVoltageSafetyScopePercent", "105"), ("m_VoltageSafetyScope", ""), ("m_bCheckPowerSafety", "0"),
    ("m_PowerSafetyScope", "0.000000^0.000000"), ("m_AuxSafetyEnabled", ""),
    ("m_AuxVoltSafetyScope", "0.000000^0.000000"), ("m_AuxTempSafetyScope", "0.000000^0.000000"),
    ("m_AuxPresSafetyScope", "0.000000^0.000000"), ("m_AuxPHSafetyScope", "0.000000^0.000000"),
    ("m_AuxFlowrateSafetyScope", "0.000000^0.000000"), ("m_AuxDensitySafetyScope", "0.000000^0.000000"),
    ("m_uStepNum", ""), ("m_uFormulaNum", "0"), ("m_uPulseNum", "0"), ("m_uCVNum", "0"), ("m_uAddInNum", "0"),
    ("m_iAppCategory", "0"), ("m_szOriginalInfo", ""), ("m_fSdlFactor_I", "0.1"), ("m_fSdlFactor_V", "0.1"),
    ("m_fSdlFactor_Capacity", "1"), ("m_fSdlFactor_Energy", "1"), ("m_fSdlFactor_Time", "60"),
    ("m_fMinDtCurrent", "1"), ("m_fMinDtVoltage", "1"), ("m_fSdlFactor_AuxV", "0.001"), ("m_fSdlFactor_AuxT", "1"),
    ("m_fSdlFactor_AuxP", "0"), ("m_fSdlFactor_AuxPhValue", "0"), ("m_fSdlFactor_AuxFlowRate", "0"),
    ("m_fSdlFactor_AuxConcentration", "0"), ("m_bCtrlValueNeedCheck", "0"), ("m_CtrlValueGoto", "0"),
    ("m_bUnreasonableNeedCheck", "0"), ("m_UnreasonableGoto", "0"), ("m_bImpedanceNeedCheck", "0"),
    ("m_ImpedanceGoto", "0"), ("m_bSimuExtraLogEnabled", "0"), ("m_bParallelCurrentAbnormalStop", "0"),
    ("m_bParallelVoltageAbnormalStop", "0"), ("m_fParallelCurrentAbnormalStressHold", "0.5"),
    ("m_fParallelVoltageAbnormalStressHold", "0.5"), ("m_fParallelCurrentAbnormalCheckInterval", "1"),
    ("m_fParallelVoltageAbnormalCheckInterval", "5"), ("m_fIrMax", "10"),
    ("m_AuxExternalChargeSafetyScope", "0.000000^0.000000"), ("m_fSdlFactor_AuxExternalCharge", "0.001"),
    ("m_bLogChanAuxDxdt", "0"), ("m_AuxSafetyChanSafetyEnabled", "0^0 ; 1^0 ; 2^0"),
    ("m_AuxSafetyVoltSafetyScope", "0.000000^0.000000"), ("m_AuxSafetyCurrSafetyScope", "0.000000^0.000000"),
    ("m_AuxSafetyTempSafetyScope", "0.000000^0.000000"), ("m_AuxHumiditySafetyScope", "0.000000^0.000000"),
    ("m_fSdlFactor_AuxHumidity", "10"), ("m_bNewCreate", "0"), ("m_nBurstModeDelayTime", "1"),
    ("m_nBurstModePointNumber", "1000"), ("m_nBurstModeSampleSpeed", "1"),
)
#: keys MITS Pro 8 adds to [Schedule] that the writer knows of (the test-object file)
SCHEDULE_KEYS_8_EXTRA = (("m_TestObjName", ""),)
STEP_KEYS_7 = ("m_uLimitNum", "m_szLabel", "m_szStepCtrlType", "m_szCurrentRange", "m_szVoltageRange",
               "m_szCtrlValue", "m_szExtCtrlValue1", "m_szExtCtrlValue2", "m_szExtDef", "m_uStepCtrlTypeExtFlag",
               "m_szAddIn", "m_bSampleClockStretch", "m_szUnitType", "m_szExUnitType1", "m_bSynchronizedStart",
               "m_bAutoPidTips", "m_nExtra1", "m_szExtDef1", "m_bBurstModeEnable")
STEP_KEYS_8 = tuple(sorted([k for k in STEP_KEYS_7 if k != "m_szCurrentRange"] + ["m_nMaxCurrent", "m_BlockByte"]))
LIMIT_KEYS = ("m_bStepLimit", "m_bLogDataLimit", "m_szGotoStep") + tuple(
    f"Equation{k}_sz{x}" for k in range(3) for x in ("Left", "CompareSign", "Right"))
#: Arbin current ranges (BEEP's converter: Range1..4 = 30 A, 5 A, 500 mA, 20 mA)
CURRENT_RANGES_A = (("Range4", 0.02), ("Range3", 0.5), ("Range2", 5.0), ("Range1", 30.0))
QUANTITY_VARS = {"time_s": "PV_CHAN_Step_Time", "voltage_V": "PV_CHAN_Voltage", "current_A": "PV_CHAN_Current"}
SAFETY_SLOTS = 16


def _range_for(i_A: float) -> str:
    for name, top in CURRENT_RANGES_A:
        if i_A <= top:
            return name
    return "Parallel-High"


def _scope(lo: float, hi: float) -> str:
    return f"{lo:.6f}^{hi:.6f}"


def _limit(goto: str, left: str, sign: str, right: str, *, step: bool = True, log: bool = True) -> dict[str, str]:
    d = {k: "" for k in LIMIT_KEYS}
    d.update({"m_bStepLimit": "1" if step else "0", "m_bLogDataLimit": "1" if log else "0", "m_szGotoStep": goto,
              "Equation0_szLeft": left, "Equation0_szCompareSign": sign, "Equation0_szRight": right})
    return d


def _sim_text(profile: Profile) -> str:
    """``end_time<TAB>value`` lines (no header, LF, no final newline)."""
    return join_columns([np.cumsum(profile.duration_s), profile.values], [4, 6], sep="\t", line_end="\n")[:-1]


def _split(profile: Profile, max_rows: int | None) -> list[Profile]:
    n = profile.values.size
    if not max_rows or n <= max_rows:
        return [profile]
    return [Profile(profile.time_s[a:a + max_rows], profile.duration_s[a:a + max_rows],
                    profile.values[a:a + max_rows], profile.quantity) for a in range(0, n, max_rows)]


def arbin_sections(schedule: Schedule, *, dialect: str = "sdu", sim_names: dict[str, list[str]] | None = None,
                   sim_pieces: dict[str, list[Profile]] | None = None) -> list[tuple[str, list[tuple[str, str]]]]:
    """The INI sections of *schedule* as ``(name, [(key, value), ...])``."""
    validate(schedule)
    safety = schedule.safety or SafetyLimits()
    safety.require("arbin")
    sim_names = sim_names or {}
    target_label = schedule.safety_target
    # Arbin has no End step: an "end" step becomes the "End Test" jump
    ends = {s.label for s in schedule.steps if s.kind == "end"}
    body = [s for s in schedule.steps if s.kind not in ("end",)]
    # each neutral step -> arbin steps (profiles may need several)
    expanded: list[tuple[Step, dict[str, Any]]] = []
    for s in body:
        if s.kind == "profile":
            for j, nm in enumerate(sim_names[s.label]):
                expanded.append((s, {"sim": nm, "piece": j, "pieces": len(sim_names[s.label])}))
        else:
            expanded.append((s, {}))
    labels = []
    for s, extra in expanded:
        labels.append(s.label if not extra or extra["pieces"] == 1 else f"{s.label} {extra['piece'] + 1}")
    first_label = {}
    for (s, _), lab in zip(expanded, labels):
        first_label.setdefault(s.label, lab)
    if len(set(labels)) != len(labels):
        raise DataError(f"{schedule.name}: Arbin step labels are not unique after splitting profiles")
    safe_goto = "End Test" if target_label in ends else first_label[target_label]
    loop_depth: dict[str, int] = {}
    depth = 0
    sections: list[tuple[str, list[tuple[str, str]]]] = []
    step_keys = STEP_KEYS_7 if dialect == "sdu" else STEP_KEYS_8
    for idx, ((s, extra), lab) in enumerate(zip(expanded, labels)):
        nxt_is_end = idx == len(expanded) - 1

        def goto(g: str) -> str:
            if g == NEXT:
                return "End Test" if nxt_is_end else "Next Step"
            return "End Test" if g in ends else first_label[g]

        st = {k: "" for k in STEP_KEYS_7 + ("m_nMaxCurrent", "m_BlockByte")}
        st.update({"m_uStepCtrlTypeExtFlag": "0", "m_bSampleClockStretch": "0", "m_bSynchronizedStart": "0",
                   "m_bAutoPidTips": "0", "m_nExtra1": "0", "m_bBurstModeEnable": "0", "m_szVoltageRange": "High",
                   "m_szExtCtrlValue2": "0", "m_BlockByte": "0", "m_szLabel": lab})
        imax = safety.current_max_A
        st["m_szCurrentRange"] = _range_for(imax)
        st["m_nMaxCurrent"] = "0"
        lims: list[dict[str, str]] = []
        if s.kind == "rest":
            st["m_szStepCtrlType"] = "Rest"
        elif s.kind == "current":
            st["m_szStepCtrlType"] = "C-Rate" if s.c_rate else "Current(A)"
            st["m_szCtrlValue"] = num(s.value)
        elif s.kind == "power":
            st["m_szStepCtrlType"] = "Power(W)"
            st["m_szCtrlValue"] = num(s.value)
        elif s.kind == "cccv":
            if s.c_rate:
                raise DataError(f"{schedule.name} step {lab!r}: a CC-CV in C-rates needs the capacity (--capacity-Ah)")
            st["m_szStepCtrlType"] = "CCCV"
            st["m_szCtrlValue"] = num(s.value)
            st["m_szExtCtrlValue1"] = num(s.cv_voltage_V)
            cut = abs(s.cutoff_current_A)
            lims.append(_limit("Next Step" if not nxt_is_end else "End Test", "PV_CHAN_CV_Stage_Current",
                               "<" if s.value > 0 else ">", num(cut if s.value > 0 else -cut)))
        elif s.kind == "cv":
            st["m_szStepCtrlType"] = "Voltage(V)"
            st["m_szCtrlValue"] = num(s.value)
            if s.cutoff_current_A is not None:
                chg = (s.current_limit_A or 1.0) > 0
                cut = abs(s.cutoff_current_A)
                lims.append(_limit(goto(NEXT), "PV_CHAN_Current", "<" if chg else ">", num(cut if chg else -cut)))
        elif s.kind == "profile":
            st["m_szStepCtrlType"] = "Current Simulation" if s.profile.quantity == "current_A" else "Power Simulation"
            st["m_szCtrlValue"] = extra["sim"]
            st["m_szExtCtrlValue1"] = "1"
            st["m_szExtDef"] = "non-repeat,no extra 2 points"
            piece = sim_pieces[s.label][extra["piece"]] if sim_pieces else None
            if piece is not None:
                lims.append(_limit(goto(NEXT), "PV_CHAN_Step_Time", ">=", num(piece.total_s, 4)))
        elif s.kind == "loop_start":
            depth += 1
            if depth > 4:
                raise DataError(f"{schedule.name} step {lab!r}: Arbin has 4 test counters: loops nest at most 4 deep")
            loop_depth[s.label] = depth
            st["m_szStepCtrlType"] = "Set Variable(s)"
            st["m_szCtrlValue"] = str(2 ** (depth + 15))
            st["m_szExtCtrlValue1"] = "0"
            lims.append(_limit(goto(NEXT), "PV_CHAN_Step_Time", ">=", "0"))
        elif s.kind == "loop_end":
            n = loop_depth[s.loop_to]
            depth -= 1
            st["m_szStepCtrlType"] = "Set Variable(s)"
            st["m_szCtrlValue"] = "0"
            st["m_szExtCtrlValue1"] = str(2 ** n)
            body_first = labels[labels.index(first_label[s.loop_to]) + 1]
            lims.append(_limit(body_first, f"TC_Counter{n}", "<", str(int(s.loop_count))))
            lims.append(_limit(goto(NEXT), f"TC_Counter{n}", ">=", str(int(s.loop_count))))
        elif s.kind == "advance_cycle":
            st["m_szStepCtrlType"] = "Set Variable(s)"
            st["m_szCtrlValue"] = "15"
            st["m_szExtCtrlValue1"] = "1"
            lims.append(_limit(goto(NEXT), "PV_CHAN_Step_Time", ">=", "0"))
        else:
            raise DataError(f"{schedule.name} step {lab!r}: a {s.kind!r} step ({s.note}) has no Arbin equivalent")
        if s.kind in ("rest", "current", "power", "cccv", "cv") and s.duration_s is not None:
            lims.append(_limit(goto(NEXT), "PV_CHAN_Step_Time", ">=", num(s.duration_s, 3)))
        for e in s.ends:
            if e.quantity == "charge_Ah":
                left = "PV_CHAN_Charge_Capacity" if s.direction == "charge" else "PV_CHAN_Discharge_Capacity"
                lims.append(_limit(goto(e.goto), left, e.operator, num(abs(e.value))))
            elif e.quantity == "temperature_C":
                lims.append(_limit(goto(e.goto), f"AV_T[{safety.thermocouple or 1}]", e.operator, num(e.value)))
            else:
                val = e.value
                if e.quantity == "current_A" and s.direction == "discharge":
                    val, op = -abs(val), {">=": "<=", "<=": ">="}[e.operator]
                else:
                    op = e.operator
                lims.append(_limit(goto(e.goto), QUANTITY_VARS[e.quantity], op, num(val)))
        if s.kind in ("rest", "current", "power", "cccv", "cv", "profile") and s.label != target_label:
            lims.append(_limit(safe_goto, "PV_CHAN_Voltage", ">=", num(safety.voltage_max_V)))
            lims.append(_limit(safe_goto, "PV_CHAN_Voltage", "<=", num(safety.voltage_min_V)))
            if safety.thermocouple and safety.temperature_max_C is not None:
                lims.append(_limit(safe_goto, f"AV_T[{safety.thermocouple}]", ">=", num(safety.temperature_max_C)))
        if s.kind in ("rest", "current", "power", "cccv", "cv", "profile"):
            lims.append(_limit("Next Step", "DV_Time", ">=", num(s.log_interval_s, 3), step=False))
        st["m_uLimitNum"] = str(len(lims))
        sections.append((f"Schedule_Step{idx}", [(k, st[k]) for k in step_keys]))
        for m, lim in enumerate(lims):
            sections.append((f"Schedule_Step{idx}_Limit{m}", [(k, lim[k]) for k in LIMIT_KEYS]))
    glob = dict(SCHEDULE_KEYS)
    glob["m_szComments"] = schedule.name.replace("\n", " ")
    glob["m_uStepNum"] = str(len(expanded))
    glob["m_CurrentSafetyScope"] = _scope(-safety.discharge_current_max_A, safety.charge_current_max_A)
    glob["m_VoltageSafetyScope"] = _scope(safety.voltage_min_V, safety.voltage_max_V)
    temp = bool(safety.thermocouple and safety.temperature_max_C is not None)
    # per-aux-type enable list; type 1 is temperature (BEEP enables temperature safety with 1^1)
    glob["m_AuxSafetyEnabled"] = " ; ".join(f"{k}^{1 if (k == 1 and temp) else 0}" for k in range(12))
    if temp:
        glob["m_AuxTempSafetyScope"] = _scope(-40.0, safety.temperature_max_C)
    keys = list(SCHEDULE_KEYS) + (list(SCHEDULE_KEYS_8_EXTRA) if dialect == "sdx" else [])
    head = [("Version Section", [("Current_Version", VERSIONS[dialect])]),
            ("Signature Section", [("Signature", _signature(schedule, dialect))]),
            ("Schedule", [(k, glob.get(k, v)) for k, v in keys])]
    tail = [(f"Schedule_UserDefineSafety{k}", [("m_szSafetyType", ""), ("m_fMinValue", "0"), ("m_fMaxValue", "0")])
            for k in range(SAFETY_SLOTS)]
    return head + sections + tail


def _signature(schedule: Schedule, dialect: str) -> str:
    g = str(uuid.uuid5(uuid.NAMESPACE_URL, f"cyclerkit:{schedule.name}:{len(schedule.steps)}")).upper()
    return "{" + g + "}" if dialect == "sdu" else g


def ini_text(sections: list[tuple[str, list[tuple[str, str]]]], *, dialect: str = "sdu") -> str:
    sep = "\r\n\r\n" if dialect == "sdx" else "\r\n"
    return sep.join(f"[{name}]\r\n" + "\r\n".join(f"{k}={v}" for k, v in items) for name, items in sections) + "\r\n"


def write_arbin(schedule: Schedule, out_dir: str | Path, *, name: str | None = None, dialect: str = "sdu",
                limits: FormatLimits | None = None, clip: bool = False, report: ClipReport | None = None) -> list[Path]:
    """Write ``<name>.sdu`` or ``.sdx`` and one simulation file per profile
    piece (``<name>_sim<k>.txt``, at most ``limits.max_rows`` points each)."""
    if dialect not in VERSIONS:
        raise DataError(f"Arbin dialect {dialect!r}: expected 'sdu' (MITS Pro 7) or 'sdx' (MITS Pro 8)")
    lim = limits or format_limits("arbin")
    report = report if report is not None else ClipReport()
    stem = safe_name(name or schedule.name)
    out = Path(out_dir)
    names: dict[str, list[str]] = {}
    pieces: dict[str, list[Profile]] = {}
    k = 0
    for s in schedule.steps:
        if s.kind != "profile":
            continue
        prof = check_profile_segments(s.profile, min_segment_s=lim.min_segment_s, target="Arbin simulation",
                                      clip=clip, report=report, label=f"{schedule.name} {s.label!r}")
        parts = _split(prof, lim.max_rows)
        pieces[s.label] = parts
        names[s.label] = []
        for p in parts:
            k += 1
            names[s.label].append(f"{stem}_sim{k}.txt")
    text = ini_text(arbin_sections(schedule, dialect=dialect, sim_names=names, sim_pieces=pieces), dialect=dialect)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for lab, nms in names.items():
        for nm, p in zip(nms, pieces[lab]):
            with atomic_path(out / nm) as tmp:
                with open(tmp, "w", encoding="ascii", newline="") as fh:
                    fh.write(_sim_text(p))
            written.append(out / nm)
    target = out / f"{stem}.{dialect}"
    with atomic_path(target) as tmp:
        tmp.write_bytes(text.encode("latin-1", errors="replace"))
    return [target] + written


# --------------------------------------------------------------------------- reader
def parse_ini(path: str | Path) -> list[tuple[str, dict[str, str]]]:
    """Sections in file order, latin-1, CRLF or LF, keys in order."""
    path = Path(path)
    try:
        text = path.read_bytes().decode("latin-1")
    except OSError as exc:
        raise ParseError(path, f"cannot read Arbin schedule: {exc}") from exc
    out: list[tuple[str, dict[str, str]]] = []
    for ln, line in enumerate(text.splitlines(), 1):
        line = line.rstrip("\r")
        if not line.strip():
            continue
        if line.startswith("[") and line.rstrip().endswith("]"):
            out.append((line.strip()[1:-1], {}))
        elif "=" in line and out:
            k, _, v = line.partition("=")
            out[-1][1][k] = v
        else:
            raise ParseError(path, f"expected [Section] or key=value, got {line[:60]!r}", line=ln)
    return out


def _safety_pair(counts: dict[tuple[str, str, str], int]) -> set[tuple[str, str, str]]:
    """Of the voltage limits recurring on most steps, the most frequent per
    direction (ties: the outermost) are the safety limits."""
    out = set()
    for d in (">", "<"):
        cand = [(c, float(k[1]) if d == ">" else -float(k[1]), k) for k, c in counts.items() if k[0].startswith(d)]
        if cand:
            out.add(max(cand)[2])
    return out


def read_sim_file(path: str | Path, quantity: str = "current_A") -> Profile:
    """Read an Arbin simulation file (``end_time<TAB>value`` lines)."""
    import pandas as pd

    path = Path(path)
    try:
        data = pd.read_csv(path, sep="\t", header=None).to_numpy(float)
        if data.ndim != 2 or data.shape[1] < 2 or not np.isfinite(data[:, :2]).all():
            raise ValueError("expected two numeric TAB-separated columns")
    except (OSError, ValueError, pd.errors.ParserError) as exc:
        raise ParseError(path, f"not a two-column TAB simulation file: {exc}") from exc
    t_end, v = data[:, 0], data[:, 1]
    d = np.diff(np.concatenate([[0.0], t_end]))
    if (d <= 0).any():
        j = int(np.flatnonzero(d <= 0)[0])
        raise ParseError(path, f"time {t_end[j]:g} s does not increase", line=j + 1)
    return Profile(t_end - d, d, v.astype(float), quantity)


def read_arbin(path: str | Path, *, load_profiles: bool = True) -> Schedule:
    """Read a ``.sdu`` / ``.sdx`` schedule into the neutral model (steps,
    their time / voltage / current limits, loops as Set Variable(s) steps,
    the global safety scopes).

    Raises
    ------
    ParseError
        Not an Arbin schedule (no ``[Schedule]`` section), or a limit that
        jumps to a label that does not exist.
    """
    path = Path(path)
    secs = parse_ini(path)
    d = {name: kv for name, kv in secs}
    if "Schedule" not in d:
        raise ParseError(path, "no [Schedule] section: not an Arbin MITS Pro schedule")
    g = d["Schedule"]
    steps_raw = []
    k = 0
    while f"Schedule_Step{k}" in d:
        st = d[f"Schedule_Step{k}"]
        lims = []
        m = 0
        while f"Schedule_Step{k}_Limit{m}" in d:
            lims.append(d[f"Schedule_Step{k}_Limit{m}"])
            m += 1
        steps_raw.append((st, lims))
        k += 1
    labels = [st.get("m_szLabel") or f"step {j}" for j, (st, _) in enumerate(steps_raw)]
    if len(set(labels)) != len(labels):
        labels = [f"{j}-{lab}" for j, lab in enumerate(labels)]

    def scope(key: str) -> tuple[float | None, float | None]:
        try:
            lo, hi = (float(x) for x in g.get(key, "").split("^"))
        except ValueError:
            return None, None
        return (lo, hi) if (lo, hi) != (0.0, 0.0) else (None, None)

    vlo, vhi = scope("m_VoltageSafetyScope") if g.get("m_bCheckVoltageSafety", "1") == "1" else (None, None)
    ilo, ihi = scope("m_CurrentSafetyScope") if g.get("m_bCheckCurrentSafety", "1") == "1" else (None, None)
    aux = g.get("m_AuxSafetyEnabled", "")
    tlo, thi = scope("m_AuxTempSafetyScope") if "1^1" in aux else (None, None)
    safe_labels = {}
    steps: list[Step] = []
    loop_open: dict[str, str] = {}
    for j, ((st, lims), lab) in enumerate(zip(steps_raw, labels)):
        ctype = st.get("m_szStepCtrlType", "")
        where = f"{path} [Schedule_Step{j}] ({lab!r})"
        duration, ends, cutoff, log = None, [], None, 1.0
        other: list[str] = []
        for lim in lims:
            left, sign, right = (lim.get("Equation0_szLeft", ""), lim.get("Equation0_szCompareSign", ""),
                                 lim.get("Equation0_szRight", ""))
            gt = lim.get("m_szGotoStep", "Next Step")
            if lim.get("m_bStepLimit", "1") != "1":
                if left == "DV_Time":
                    log = float(right)
                continue
            last = j == len(steps_raw) - 1
            goto = NEXT if gt == "Next Step" or (last and gt == "End Test") else (
                "end" if gt in ("End Test", "Unsafe") else gt)
            if goto not in (NEXT, "end") and goto not in labels:
                raise ParseError(path, f"[Schedule_Step{j}] limit jumps to unknown step {gt!r}")
            if gt != "Next Step" and left == "PV_CHAN_Voltage":
                safe_labels.setdefault((sign, right, gt), 0)
                safe_labels[(sign, right, gt)] += 1
            try:
                val = float(right)
            except ValueError:
                continue
            op = ">=" if sign.startswith(">") else "<="
            if left == "PV_CHAN_Step_Time" and goto == NEXT and duration is None:
                duration = val
            elif left == "PV_CHAN_CV_Stage_Current":
                cutoff = abs(val)
            elif left in ("PV_CHAN_Voltage", "PV_CHAN_Current", "PV_CHAN_Step_Time"):
                q = {"PV_CHAN_Voltage": "voltage_V", "PV_CHAN_Current": "current_A", "PV_CHAN_Step_Time": "time_s"}[left]
                if q == "current_A":
                    val = abs(val)
                ends.append(End(q, op, val, goto))
            elif left in ("PV_CHAN_Charge_Capacity", "PV_CHAN_Discharge_Capacity"):
                ends.append(End("charge_Ah", op, abs(val), goto))
            elif not left.startswith("TC_Counter"):
                other.append(f"limit {left} {sign} {right} -> {gt}")
        extra_note = "; ".join(other)
        try:
            value = float(st.get("m_szCtrlValue") or 0.0)
        except ValueError:
            value = 0.0
        if ctype == "Rest":
            steps.append(Step("rest", lab, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif ctype in ("Current(A)", "C-Rate"):
            steps.append(Step("current", lab, value=value, duration_s=duration, ends=tuple(ends), log_interval_s=log,
                              c_rate=ctype == "C-Rate"))
        elif ctype == "Power(W)":
            steps.append(Step("power", lab, value=value, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif ctype == "CCCV":
            steps.append(Step("cccv", lab, value=value, cv_voltage_V=float(st.get("m_szExtCtrlValue1") or 0.0),
                              cutoff_current_A=cutoff, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif ctype == "Voltage(V)":
            steps.append(Step("cv", lab, value=value, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif ctype in ("Current Simulation", "Power Simulation"):
            fname = st.get("m_szCtrlValue", "")
            q = "current_A" if ctype.startswith("Current") else "power_W"
            prof = None
            if load_profiles and (path.parent / fname).is_file():
                prof = read_sim_file(path.parent / fname, q)
            steps.append(Step("profile", lab, profile=prof, log_interval_s=log,
                              note=f"{ctype} {fname}" + ("" if prof is not None else " (file not found)")))
        elif ctype == "Set Variable(s)":
            tcs = [lim for lim in lims if lim.get("Equation0_szLeft", "").startswith("TC_Counter")]
            reset = int(float(st.get("m_szCtrlValue") or 0))
            if tcs:
                back = [lim for lim in tcs if lim.get("Equation0_szCompareSign") == "<"]
                count = int(float(back[0]["Equation0_szRight"])) if back else 1
                n = tcs[0]["Equation0_szLeft"][-1]
                start = loop_open.pop(n, None)
                if start is None:
                    raise ParseError(path, f"[Schedule_Step{j}]: TC_Counter{n} loop end without a reset step before it")
                steps.append(Step("loop_end", lab, loop_to=start, loop_count=count))
            elif reset >= 2 ** 16:
                n = str(int(np.log2(reset)) - 15)
                loop_open[n] = lab
                steps.append(Step("loop_start", lab))
            else:
                steps.append(Step("advance_cycle", lab, note=f"Set Variable(s) {reset}/{st.get('m_szExtCtrlValue1')}"
                                  + (f"; {extra_note}" if extra_note else "")))
        else:
            steps.append(Step("other", lab, note=f"{ctype} {st.get('m_szCtrlValue', '')}".strip()
                              + (f"; {extra_note}" if extra_note else "")))
    # voltage limits that jump to the same place on many steps are the safety limits
    common = _safety_pair({key: c for key, c in safe_labels.items() if c >= max(2, len(steps) / 2)})
    if common:
        tgt = next(iter(common))[2]
        clean = []
        for s in steps:
            keep = tuple(e for e in s.ends if not (e.quantity == "voltage_V" and e.goto == tgt
                                                   and any(abs(float(r) - e.value) < 1e-9 for _, r, _ in common)))
            clean.append(replace(s, ends=keep))
        steps = clean
        his = [float(r) for sg, r, _ in common if sg.startswith(">")]
        los = [float(r) for sg, r, _ in common if sg.startswith("<")]
        vhi = min(his) if his else vhi
        vlo = max(los) if los else vlo
    steps.append(Step("end", "end"))
    safety = SafetyLimits(voltage_min_V=vlo, voltage_max_V=vhi,
                          charge_current_max_A=ihi if ihi and ihi > 0 else None,
                          discharge_current_max_A=-ilo if ilo and ilo < 0 else None,
                          temperature_max_C=thi, thermocouple=1 if thi is not None else None)
    version = d.get("Version Section", {}).get("Current_Version", "")
    return Schedule(name=g.get("m_szComments") or path.stem, steps=steps, safety=safety,
                    source={"file": str(path), "format": "arbin", "version": version, "arbin_steps": len(steps_raw)})
