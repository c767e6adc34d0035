"""Neware BTS step files (``.xml``) — writer and reader.

Layout (reference notes schedules_and_cycles.md section 5; no real Neware
file was available, the layout is that of public generators)::

    <root><config type="Step File" version="17" ...>
      <Head_Info> Operate, Scale, Start_Step, Creator, Remark, RateType 103, MultCap (mA s)
      <Whole_Prt><Protect><Main> Volt Upper/Lower (V x 10000), Curr Upper/Lower (mA) ...
      <Step_Info Num="N"> <StepK Step_ID="K" Step_Type="T"><Limit><Main> ... </Main></Limit></StepK>
      <SMBUS> ...

Units: current mA (magnitude, 3 decimals), voltage 0.1 mV integers (V x
10 000), time ms integers, capacity mA s.  ``Step_Type``: 1 CC charge, 2 CC
discharge, 3 CV charge, 19 CV discharge, 4 rest, 5 cycle (``Start_Step`` +
``Cycle_Count``), 6 end, 7 CC-CV charge, 20 CC-CV discharge, 9 CP charge,
8 CP discharge (the last four from Neware's status codes: UNVERIFIED in
step files).  The safety window goes into ``Whole_Prt/Protect`` (applies to
every step) and the operating voltage into each step's ``Stop_Volt``.  A
step's end can only go to the next step (no jumps): a range test's
``voltage_min_V`` end therefore ends the step, not the loop (said in the
schedule notes).  Temperature limits and profile (SIM) steps have no
verified XML form: the temperature is noted, profiles are refused.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import num, safe_name
from .model import NEXT, End, SafetyLimits, Schedule, Step, validate

TYPES = {("current", "charge"): 1, ("current", "discharge"): 2, ("cv", "charge"): 3, ("cv", "discharge"): 19,
         ("rest", "rest"): 4, ("cccv", "charge"): 7, ("cccv", "discharge"): 20, ("power", "charge"): 9,
         ("power", "discharge"): 8}
CYCLE, END = 5, 6
V_SCALE = 10_000.0


def _v(x: float) -> str:
    return str(int(round(x * V_SCALE)))


def _ma(x: float) -> str:
    return num(abs(x) * 1e3, 3)


def _ms(x: float) -> str:
    return str(int(round(x * 1e3)))


def neware_text(schedule: Schedule) -> str:
    validate(schedule)
    safety = schedule.safety or SafetyLimits()
    safety.require("neware")
    steps = []
    id_of: dict[str, int] = {}
    for s in schedule.steps:
        if s.kind in ("loop_start", "advance_cycle"):
            id_of[s.label] = len(steps) + 1
            continue
        if s.kind == "profile":
            raise DataError(f"{schedule.name} step {s.label!r}: Neware SIM (profile) steps have no verified step-file "
                            "form; export the pulse procedure, or use --to csv for a profile; nothing written")
        if s.kind in ("formula", "other"):
            raise DataError(f"{schedule.name} step {s.label!r}: a {s.kind} step ({s.note}) has no Neware equivalent")
        if s.c_rate:
            raise DataError(f"{schedule.name} step {s.label!r}: C-rate values need the capacity (--capacity-Ah)")
        id_of[s.label] = len(steps) + 1
        steps.append(s)
    for s in steps:
        for e in s.ends:
            if e.goto != NEXT and e.goto not in (schedule.safety_target, "final rest"):
                raise DataError(f"{schedule.name} step {s.label!r}: Neware step files cannot jump to {e.goto!r}")
    out = ['<?xml version="1.0" encoding="utf-8"?>', "<root>",
           ' <config type="Step File" version="17" client_version="cyclerkit" date="19700101000000">',
           "  <Head_Info>", '   <Operate Value="66"/>', '   <Scale Value="1"/>',
           '   <Start_Step Value="1" Hide_Ctrl_Step="0"/>', '   <Creator Value="cyclerkit"/>',
           f'   <Remark Value="{_attr(schedule.name)}"/>', '   <RateType Value="103"/>',
           f'   <MultCap Value="{num((schedule.capacity_Ah or 0.0) * 1e3 * 3600.0, 3)}"/>', "  </Head_Info>",
           "  <Whole_Prt>", "   <Protect>", "    <Main>",
           f'     <Volt><Upper Value="{_v(safety.voltage_max_V)}"/><Lower Value="{_v(safety.voltage_min_V)}"/></Volt>',
           f'     <Curr><Upper Value="{_ma(safety.charge_current_max_A)}"/>'
           f'<Lower Value="{_ma(safety.discharge_current_max_A)}"/></Curr>',
           '     <Delay_Time Value="1000"/>', "    </Main>", "   </Protect>", "   <Record>", "    <Main>",
           '     <Time Value="1000"/>', "    </Main>", "   </Record>", "  </Whole_Prt>",
           f'  <Step_Info Num="{len(steps)}">']
    for k, s in enumerate(steps, 1):
        if s.kind == "end":
            out.append(f'   <Step{k} Step_ID="{k}" Step_Type="{END}"/>')
            continue
        if s.kind == "loop_end":
            out += [f'   <Step{k} Step_ID="{k}" Step_Type="{CYCLE}">', "    <Limit>", "     <Other>",
                    f'      <Start_Step Value="{id_of[s.loop_to]}"/>', f'      <Cycle_Count Value="{int(s.loop_count)}"/>',
                    "     </Other>", "    </Limit>", f"   </Step{k}>"]
            continue
        typ = TYPES[(s.kind, s.direction if s.kind != "rest" else "rest")]
        main = []
        if s.kind in ("current", "cccv"):
            main.append(f'<Curr Value="{_ma(s.value)}"/>')
        if s.kind == "power":
            main.append(f'<Power Value="{num(abs(s.value), 3)}"/>')
        if s.kind == "cccv":
            main += [f'<Volt Value="{_v(s.cv_voltage_V)}"/>', f'<Stop_Curr Value="{_ma(s.cutoff_current_A)}"/>']
        if s.kind == "cv":
            main.append(f'<Volt Value="{_v(s.value)}"/>')
            if s.current_limit_A is not None:
                main.append(f'<Curr Value="{_ma(s.current_limit_A)}"/>')
            if s.cutoff_current_A is not None:
                main.append(f'<Stop_Curr Value="{_ma(s.cutoff_current_A)}"/>')
        if s.duration_s is not None:
            main.append(f'<Time Value="{_ms(s.duration_s)}"/>')
        for e in s.ends:
            if e.quantity == "voltage_V":
                main.append(f'<Stop_Volt Value="{_v(e.value)}"/>')
            elif e.quantity == "current_A":
                main.append(f'<Stop_Curr Value="{_ma(e.value)}"/>')
            elif e.quantity == "charge_Ah":
                main.append(f'<Cap Value="{num(abs(e.value) * 1e3 * 3600.0, 3)}"/>')
        out += [f'   <Step{k} Step_ID="{k}" Step_Type="{typ}">', "    <Limit>", "     <Main>"]
        out += [f"      {m}" for m in main]
        out += ["     </Main>", "    </Limit>", "    <Record>", "     <Main>",
                f'      <Time Value="{_ms(s.log_interval_s)}"/>', "     </Main>", "    </Record>", f"   </Step{k}>"]
    out += ["  </Step_Info>", '  <SMBUS><SMBUS_Info Num="0" AdjacentInterval="0"/></SMBUS>', " </config>", "</root>"]
    return "\r\n".join(out) + "\r\n"


def _attr(s: str) -> str:
    return s.replace("&", "&amp;").replace('"', "&quot;").replace("<", "&lt;").replace(">", "&gt;")


def write_neware(schedule: Schedule, out_dir: str | Path, *, name: str | None = None, **_: object) -> list[Path]:
    """Write ``<name>.xml`` (UTF-8, CRLF)."""
    text = neware_text(schedule)
    target = Path(out_dir) / f"{safe_name(name or schedule.name)}.xml"
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8", newline="")
    return [target]


def _val(el: ET.Element, tag: str) -> float | None:
    x = el.find(tag)
    if x is None or x.get("Value") in (None, ""):
        return None
    return float(x.get("Value"))


def read_neware(path: str | Path) -> Schedule:
    """Read a Neware BTS step file into the neutral model."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ParseError(path, f"not a readable Neware step-file XML: {exc}") from exc
    cfg = root.find("config")
    if cfg is None or cfg.get("type") != "Step File":
        raise ParseError(path, "no <config type=\"Step File\">: not a Neware BTS step file")
    info = cfg.find("Step_Info")
    if info is None:
        raise ParseError(path, "no <Step_Info>")
    rev = {v: k for k, v in TYPES.items()}
    raw = list(info)
    labels = [f"step {el.get('Step_ID') or k}" for k, el in enumerate(raw, 1)]
    starts = {}
    for el in raw:
        if el.get("Step_Type") == str(CYCLE):
            st = el.find("Limit/Other/Start_Step")
            if st is not None:
                starts[int(st.get("Value"))] = True
    steps: list[Step] = []
    for k, el in enumerate(raw, 1):
        if k in starts:
            steps.append(Step("loop_start", f"loop {k}"))
        try:
            typ = int(el.get("Step_Type", ""))
        except ValueError as exc:
            raise ParseError(path, f"{el.tag}: Step_Type {el.get('Step_Type')!r} is not a number") from exc
        lab = labels[k - 1]
        main = el.find("Limit/Main")
        rec = el.find("Record/Main")
        log = (_val(rec, "Time") or 1000.0) / 1e3 if rec is not None else 1.0
        if typ == END:
            steps.append(Step("end", lab))
            continue
        if typ == CYCLE:
            o = el.find("Limit/Other")
            steps.append(Step("loop_end", lab, loop_to=f"loop {int(_val(o, 'Start_Step'))}",
                              loop_count=int(_val(o, "Cycle_Count") or 1)))
            continue
        if typ not in rev:
            steps.append(Step("other", lab, note=f"Neware Step_Type {typ}"))
            continue
        kind, direction = rev[typ]
        sign = 1.0 if direction == "charge" else -1.0
        m = main if main is not None else ET.Element("Main")
        t = _val(m, "Time")
        ends = []
        sv = _val(m, "Stop_Volt")
        if sv is not None:
            ends.append(End("voltage_V", ">=" if direction == "charge" else "<=", sv / V_SCALE, NEXT))
        curr = _val(m, "Curr")
        stop_i = _val(m, "Stop_Curr")
        dur = None if t is None else t / 1e3
        if kind == "rest":
            steps.append(Step("rest", lab, duration_s=dur, ends=tuple(ends), log_interval_s=log))
        elif kind == "current":
            if stop_i is not None:
                ends.append(End("current_A", "<=", stop_i / 1e3, NEXT))
            steps.append(Step("current", lab, value=sign * (curr or 0.0) / 1e3, duration_s=dur, ends=tuple(ends),
                              log_interval_s=log))
        elif kind == "power":
            steps.append(Step("power", lab, value=sign * (_val(m, "Power") or 0.0), duration_s=dur, ends=tuple(ends),
                              log_interval_s=log))
        elif kind == "cccv":
            steps.append(Step("cccv", lab, value=sign * (curr or 0.0) / 1e3, cv_voltage_V=(_val(m, "Volt") or 0) / V_SCALE,
                              cutoff_current_A=None if stop_i is None else stop_i / 1e3, duration_s=dur,
                              ends=tuple(ends), log_interval_s=log))
        else:
            steps.append(Step("cv", lab, value=(_val(m, "Volt") or 0) / V_SCALE,
                              current_limit_A=None if curr is None else sign * curr / 1e3,
                              cutoff_current_A=None if stop_i is None else stop_i / 1e3, duration_s=dur,
                              ends=tuple(ends), log_interval_s=log))
    if not steps or steps[-1].kind != "end":
        steps.append(Step("end", "end"))
    prot = cfg.find("Whole_Prt/Protect/Main")
    safety = SafetyLimits()
    if prot is not None:
        vu, vl = prot.find("Volt/Upper"), prot.find("Volt/Lower")
        cu, cl = prot.find("Curr/Upper"), prot.find("Curr/Lower")
        g = (lambda e, s: None if e is None or not e.get("Value") else float(e.get("Value")) / s)
        safety = SafetyLimits(voltage_min_V=g(vl, V_SCALE), voltage_max_V=g(vu, V_SCALE),
                              charge_current_max_A=g(cu, 1e3), discharge_current_max_A=g(cl, 1e3))
    remark = cfg.find("Head_Info/Remark")
    cap = cfg.find("Head_Info/MultCap")
    return Schedule(name=(remark.get("Value") if remark is not None else "") or path.stem, steps=steps, safety=safety,
                    capacity_Ah=(float(cap.get("Value")) / 3.6e6 or None) if cap is not None and cap.get("Value") else None,
                    source={"file": str(path), "format": "neware"})
