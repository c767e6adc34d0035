"""BioLogic BT-Lab settings files (``.mps``) with one Modulo Bat technique —
writer and reader.

The file is latin-1 text with CRLF: ``BT-LAB SETTING FILE``, a header of
``key : value`` lines, ``Technique : 1``, ``Modulo Bat`` and a transposed
table: each line is a parameter name left-justified to 20 characters followed
by one 20-character column per sequence ``Ns = 0..n`` (row names in
:data:`ROWS`, as in the BEEP templates; reference notes section 6).

Signs and units: magnitudes with a ``charge/discharge`` row; currents in A
(>= 1 A) or mA with 3 decimals, times in s with 3 decimals, voltages in V.
Up to three limits per sequence (``lim1..3``: Time / Ecell / I) with the
action ``Next sequence`` or ``Goto sequence`` + ``limN_seq``; the safety
voltage window is written as Ecell limits that go to the safe-end sequence
(the tighter of an operating end and a safety limit in the same direction is
kept when all would not fit).  A CC-CV becomes a CC sequence until the CV
voltage and a CV sequence until the cut-off current.  Loops are ``Loop``
sequences with ``ctrl_seq`` = first sequence of the body and ``ctrl_repeat``
= count - 1 (BioLogic counts repeats, Maccor executions, as BEEP's
converter notes).  The rated current bounds the ``I Range`` chosen.
Temperature limits and full profiles have no verified Modulo Bat field:
the writer says so in the schedule notes / refuses the profile.
Constant-power sequences use ``ctrl_type`` ``CP`` (UNVERIFIED).
"""
from __future__ import annotations

from pathlib import Path

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import safe_name
from .model import NEXT, End, SafetyLimits, Schedule, Step, validate

W = 20
ROWS = ("Ns", "ctrl_type", "Apply I/C", "ctrl1_val", "ctrl1_val_unit", "ctrl1_val_vs", "ctrl2_val", "ctrl2_val_unit",
        "ctrl2_val_vs", "ctrl3_val", "ctrl3_val_unit", "ctrl3_val_vs", "N", "charge/discharge", "ctrl_seq",
        "ctrl_repeat", "ctrl_trigger", "ctrl_TO_t", "ctrl_TO_t_unit", "ctrl_Nd", "ctrl_Na", "ctrl_corr", "lim_nb",
        "lim1_type", "lim1_comp", "lim1_Q", "lim1_value", "lim1_value_unit", "lim1_action", "lim1_seq",
        "lim2_type", "lim2_comp", "lim2_Q", "lim2_value", "lim2_value_unit", "lim2_action", "lim2_seq",
        "lim3_type", "lim3_comp", "lim3_Q", "lim3_value", "lim3_value_unit", "lim3_action", "lim3_seq",
        "rec_nb", "rec1_type", "rec1_value", "rec1_value_unit", "rec2_type", "rec2_value", "rec2_value_unit",
        "rec3_type", "rec3_value", "rec3_value_unit", "E range min (V)", "E range max (V)", "I Range",
        "I Range min", "I Range max", "I Range init", "auto rest", "Bandwidth")
I_RANGES = (("10 µA", 1e-5), ("100 µA", 1e-4), ("1 mA", 1e-3), ("10 mA", 1e-2), ("100 mA", 0.1), ("1 A", 1.0),
            ("10 A", 10.0))
TIME_UNITS = {"s": 1.0, "mn": 60.0, "h": 3600.0, "d": 86400.0, "ms": 1e-3}
CURRENT_UNITS = {"A": 1.0, "mA": 1e-3, "µA": 1e-6, "uA": 1e-6, "nA": 1e-9}
STOP_SEQ = 9999


def _blank() -> dict[str, str]:
    d = {r: "" for r in ROWS}
    d.update({"Apply I/C": "I", "N": "1.00", "charge/discharge": "Charge", "ctrl_seq": "0", "ctrl_repeat": "0",
              "ctrl_trigger": "Falling Edge", "ctrl_TO_t": "0.000", "ctrl_TO_t_unit": "d", "ctrl_Nd": "6",
              "ctrl_Na": "1", "ctrl_corr": "1", "lim_nb": "0", "rec_nb": "0", "E range min (V)": "0.000",
              "E range max (V)": "9.000", "I Range": "10 A", "I Range min": "Unset", "I Range max": "Unset",
              "I Range init": "Unset", "auto rest": "0", "Bandwidth": "4"})
    for k in (1, 2, 3):
        d.update({f"lim{k}_type": "Time", f"lim{k}_comp": "<", f"lim{k}_Q": "Q limit", f"lim{k}_value": "0.000",
                  f"lim{k}_value_unit": "s", f"lim{k}_action": "Next sequence", f"lim{k}_seq": "0",
                  f"rec{k}_type": "Time", f"rec{k}_value": "0.000", f"rec{k}_value_unit": "s"})
    return d


def _amps(i: float) -> tuple[str, str]:
    a = abs(i)
    return (f"{a:.3f}", "A") if a >= 1.0 else (f"{a * 1e3:.3f}", "mA")


def _i_range(i_max: float) -> str:
    for name, top in I_RANGES:
        if i_max <= top:
            return name
    return I_RANGES[-1][0]


def _pick_limits(cands: list[tuple[str, str, float, str, str]], direction: str, where: str) -> list:
    """At most 3 limits: drop a safety limit made redundant by a tighter
    operating end in the same direction, then the one facing away from the
    step's direction."""
    if len(cands) <= 3:
        return cands
    keep = list(cands)
    for c in list(keep):
        if c[4] == "safety" and any(o[0] == c[0] and o[1] == c[1] and o[4] != "safety"
                                    and ((c[1] == "<" and o[2] >= c[2]) or (c[1] == ">" and o[2] <= c[2])) for o in keep):
            keep.remove(c)
    if len(keep) > 3:
        away = ">" if direction == "discharge" else "<"
        keep = [c for c in keep if not (c[4] == "safety" and c[1] == away)] if direction != "rest" else keep
    if len(keep) > 3:
        raise DataError(f"{where}: {len(keep)} limits, but a Modulo Bat sequence holds 3")
    return keep


def biologic_table(schedule: Schedule) -> list[dict[str, str]]:
    """One column dict per Modulo Bat sequence."""
    validate(schedule)
    safety = schedule.safety or SafetyLimits()
    safety.require("biologic")
    seq_of: dict[str, int] = {}
    plan: list[tuple[Step, str]] = []
    for s in schedule.steps:
        if s.kind in ("loop_start", "end", "advance_cycle"):
            seq_of[s.label] = len(plan)  # the sequence that follows
            continue
        if s.kind == "profile":
            raise DataError(f"{schedule.name} step {s.label!r}: BioLogic has no verified profile (drive cycle) "
                            "technique; export the pulse procedure, or use --to csv for a profile; nothing written")
        if s.kind in ("formula", "other"):
            raise DataError(f"{schedule.name} step {s.label!r}: a {s.kind} step ({s.note}) has no Modulo Bat equivalent")
        if s.c_rate:
            raise DataError(f"{schedule.name} step {s.label!r}: C-rate values need the capacity (--capacity-Ah)")
        seq_of[s.label] = len(plan)
        if s.kind == "cccv":
            plan += [(s, "cc"), (s, "cv")]
        else:
            plan.append((s, ""))
    stop = STOP_SEQ
    target = schedule.safety_target
    tseq = seq_of.get(target, stop)
    if tseq >= len(plan):
        tseq = stop
    cols = []
    imax = safety.current_max_A
    for ns, (s, part) in enumerate(plan):
        where = f"{schedule.name} step {s.label!r}"
        c = _blank()
        c["Ns"] = str(ns)
        c["I Range"] = _i_range(imax)
        c["charge/discharge"] = "Discharge" if s.direction == "discharge" else "Charge"

        def seq(goto: str) -> tuple[str, str]:
            if goto == NEXT:
                return "Next sequence", str(ns + 1)
            t = seq_of[goto]
            return ("Goto sequence", str(t if t < len(plan) else stop))

        cands: list[tuple[str, str, float, str, str]] = []  # type, comp, value, goto, role
        if s.kind == "loop_end":
            c.update({"ctrl_type": "Loop", "ctrl_seq": str(seq_of[s.loop_to]), "ctrl_repeat": str(int(s.loop_count) - 1)})
            cols.append(c)
            continue
        if s.kind == "rest":
            c["ctrl_type"] = "Rest"
        elif s.kind in ("current", "power") or part == "cc":
            if s.kind == "power":
                c.update({"ctrl_type": "CP", "ctrl1_val": f"{abs(s.value):.3f}", "ctrl1_val_unit": "W"})
            else:
                v, u = _amps(s.value)
                c.update({"ctrl_type": "CC", "ctrl1_val": v, "ctrl1_val_unit": u})
            c["ctrl1_val_vs"] = "<None>"
            if part == "cc":
                cands.append(("Ecell", ">" if s.value > 0 else "<", s.cv_voltage_V, NEXT, "end"))
        elif s.kind == "cv" or part == "cv":
            vcv = s.value if s.kind == "cv" else s.cv_voltage_V
            c.update({"ctrl_type": "CV", "ctrl1_val": f"{vcv:.3f}", "ctrl1_val_unit": "V", "ctrl1_val_vs": "Ref"})
            if s.cutoff_current_A is not None:
                cands.append(("I", "<", abs(s.cutoff_current_A), NEXT, "end"))
        if s.duration_s is not None:
            cands.insert(0, ("Time", ">", s.duration_s, NEXT, "time"))
        if part != "cc":
            for e in s.ends:
                typ = {"voltage_V": "Ecell", "current_A": "I", "time_s": "Time"}.get(e.quantity)
                if typ is None:
                    raise DataError(f"{where}: a {e.quantity} end condition has no Modulo Bat limit type here")
                cands.append((typ, ">" if e.operator == ">=" else "<", e.value, e.goto, "end"))
        if s.label != target:
            cands.append(("Ecell", "<", safety.voltage_min_V, target, "safety"))
            cands.append(("Ecell", ">", safety.voltage_max_V, target, "safety"))
        chosen = _pick_limits(cands, s.direction if s.kind != "rest" else "rest", where)
        c["lim_nb"] = str(len(chosen))
        for k, (typ, comp, val, goto, _role) in enumerate(chosen, 1):
            act, sq = seq(goto) if goto in seq_of or goto == NEXT else ("Goto sequence", str(tseq))
            if typ == "Time":
                vs, unit = f"{val:.3f}", "s"
            elif typ == "I":
                vs, unit = _amps(val)
            else:
                vs, unit = f"{val:.3f}", "V"
            c.update({f"lim{k}_type": typ, f"lim{k}_comp": comp, f"lim{k}_value": vs, f"lim{k}_value_unit": unit,
                      f"lim{k}_action": act, f"lim{k}_seq": sq})
        c.update({"rec_nb": "1", "rec1_type": "Time", "rec1_value": f"{s.log_interval_s:.3f}", "rec1_value_unit": "s"})
        cols.append(c)
    return cols


def mps_text(schedule: Schedule, *, device: str = "BCS-815") -> str:
    cols = biologic_table(schedule)
    cap = schedule.capacity_Ah or 0.0
    head = ["BT-LAB SETTING FILE", "", "Number of linked techniques : 1", "",
            f"Filename : {safe_name(schedule.name)}.mps", "", f"Device : {device}",
            "Ecell ctrl range : min = 0.00 V, max = 9.00 V", "Electrode material : ", "Initial state : ",
            "Electrolyte : ", f"Comments : {schedule.name} (written by cyclerkit)",
            "Mass of active material : 0.001 mg", " at x = 0.000",
            "Molecular weight of active material (at x = 0) : 0.001 g/mol",
            "Atomic weight of intercalated ion : 0.001 g/mol", "Acquisition started at : xo = 0.000",
            "Number of e- transfered per intercalated ion : 1", f"for DX = 1, DQ = {cap * 1e3:.3f} mA.h",
            f"Battery capacity : {cap * 1e3:.3f} mA.h", "Electrode surface area : 0.001 cm²",
            "Characteristic mass : 0.001 g", "Cycle Definition : Charge/Discharge alternance",
            "Do not turn to OCV between techniques", "", "Technique : 1", "Modulo Bat"]
    rows = []
    for r in ROWS:
        vals = [c[r] for c in cols]
        too_long = [v for v in vals if len(v) >= W]
        if too_long:
            raise DataError(f"BioLogic row {r}: value {too_long[0]!r} does not fit a {W}-character column")
        rows.append(r.ljust(W) + "".join(v.ljust(W) for v in vals))
    return "\r\n".join(head + rows) + "\r\n"


def write_biologic(schedule: Schedule, out_dir: str | Path, *, name: str | None = None, **_: object) -> list[Path]:
    """Write ``<name>.mps`` (latin-1, CRLF)."""
    text = mps_text(schedule)
    target = Path(out_dir) / f"{safe_name(name or schedule.name)}.mps"
    with atomic_path(target) as tmp:
        tmp.write_bytes(text.encode("latin-1", errors="replace"))
    return [target]


# --------------------------------------------------------------------------- reader
def read_table(path: str | Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header lines and the Modulo Bat columns (first technique)."""
    path = Path(path)
    try:
        lines = path.read_bytes().decode("latin-1").splitlines()
    except OSError as exc:
        raise ParseError(path, f"cannot read BioLogic settings: {exc}") from exc
    if not lines or not lines[0].strip().upper().endswith("SETTING FILE"):
        raise ParseError(path, "first line is not 'BT-LAB SETTING FILE' / 'EC-LAB SETTING FILE'", line=1)
    try:
        i = next(k for k, ln in enumerate(lines) if ln.startswith("Ns "))
    except StopIteration:
        raise ParseError(path, "no Modulo Bat table (no line starting 'Ns')") from None
    if lines[i - 1].strip() != "Modulo Bat":
        raise ParseError(path, f"technique {lines[i - 1].strip()!r}: only Modulo Bat is read", line=i)
    n = (len(lines[i]) - W + W - 1) // W
    cols: list[dict[str, str]] = [{} for _ in range(n)]
    for ln, line in enumerate(lines[i:], i + 1):
        if not line.strip() or line.startswith("Technique"):
            break
        name = line[:W].rstrip()
        for j in range(n):
            cols[j][name] = line[W + W * j: W + W * (j + 1)].strip()
    return lines[:i], cols


def _f(x: str, where: str) -> float:
    try:
        return float(x)
    except ValueError as exc:
        raise DataError(f"{where}: {x!r} is not a number") from exc


def read_biologic(path: str | Path) -> Schedule:
    """Read a Modulo Bat ``.mps`` into the neutral model (sequences as steps,
    limits as ends, ``Loop`` sequences as loops; the voltage limits that jump
    to a common sequence on most sequences become the safety limits)."""
    path = Path(path)
    head, cols = read_table(path)
    labels = [f"seq {c.get('Ns', j)}" for j, c in enumerate(cols)]
    loop_targets = {int(c["ctrl_seq"]) for c in cols if c.get("ctrl_type") == "Loop"}
    steps: list[Step] = []
    from collections import Counter
    gotos: Counter = Counter()
    for c in cols:
        for k in range(1, int(c.get("lim_nb") or 0) + 1):
            if c.get(f"lim{k}_action") == "Goto sequence" and c.get(f"lim{k}_type") == "Ecell":
                gotos[(c[f"lim{k}_comp"], c[f"lim{k}_value"], c[f"lim{k}_seq"])] += 1
    from .arbin import _safety_pair
    common = _safety_pair({g: n for g, n in gotos.items() if n >= max(2, len(cols) / 2)})
    vlo = [float(v) for comp, v, _ in common if comp == "<"]
    vhi = [float(v) for comp, v, _ in common if comp == ">"]
    for j, c in enumerate(cols):
        where = f"{path} Ns {j}"
        if j in loop_targets:
            steps.append(Step("loop_start", f"loop {j}"))
        typ = c.get("ctrl_type", "")
        sign = -1.0 if c.get("charge/discharge") == "Discharge" else 1.0
        duration, ends, cutoff = None, [], None
        for k in range(1, int(c.get("lim_nb") or 0) + 1):
            lt, comp, val, unit = c[f"lim{k}_type"], c[f"lim{k}_comp"], c[f"lim{k}_value"], c[f"lim{k}_value_unit"]
            if (comp, val, c.get(f"lim{k}_seq")) in common and c.get(f"lim{k}_action") == "Goto sequence":
                continue
            act = c.get(f"lim{k}_action", "Next sequence")
            tgt = int(c.get(f"lim{k}_seq") or 0)
            goto = NEXT if act == "Next sequence" else ("end" if act == "Stop" or tgt >= len(cols) else labels[tgt])
            v = _f(val, where)
            if lt == "Time":
                v *= TIME_UNITS.get(unit, 1.0)
                if goto == NEXT and duration is None:
                    duration = v
                    continue
                ends.append(End("time_s", ">=", v, goto))
            elif lt == "Ecell":
                ends.append(End("voltage_V", ">=" if comp == ">" else "<=", v, goto))
            elif lt in ("I", "|I|"):
                v *= CURRENT_UNITS.get(unit, 1.0)
                if comp == "<" and goto == NEXT:
                    cutoff = v
                else:
                    ends.append(End("current_A", ">=" if comp == ">" else "<=", v, goto))
        log = _f(c.get("rec1_value") or "1", where) if int(c.get("rec_nb") or 0) else 1.0
        lab = labels[j]
        if typ == "Rest":
            steps.append(Step("rest", lab, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif typ in ("CC", "CP"):
            if c.get("Apply I/C", "I") != "I":
                steps.append(Step("other", lab, note=f"{typ} {c.get('Apply I/C')} {c.get('ctrl1_val')}"))
                continue
            mult = CURRENT_UNITS.get(c.get("ctrl1_val_unit", "A"), 1.0) if typ == "CC" else 1.0
            v = sign * _f(c["ctrl1_val"], where) * mult
            if cutoff is not None:
                ends.append(End("current_A", "<=", cutoff, NEXT))
            steps.append(Step("current" if typ == "CC" else "power", lab, value=v, duration_s=duration,
                              ends=tuple(ends), log_interval_s=log))
        elif typ == "CV":
            steps.append(Step("cv", lab, value=_f(c["ctrl1_val"], where), cutoff_current_A=cutoff,
                              current_limit_A=sign, duration_s=duration, ends=tuple(ends), log_interval_s=log))
        elif typ == "Loop":
            steps.append(Step("loop_end", lab, loop_to=f"loop {int(c['ctrl_seq'])}",
                              loop_count=int(float(c.get("ctrl_repeat") or 0)) + 1))
        else:
            steps.append(Step("other", lab, note=typ))
    steps.append(Step("end", "end"))
    cap = None
    for line in head:
        if line.startswith("Battery capacity"):
            try:
                cap = float(line.split(":")[1].split()[0]) / 1e3
            except (ValueError, IndexError):
                cap = None
    return Schedule(name=path.stem, steps=steps, capacity_Ah=cap or None,
                    safety=SafetyLimits(voltage_min_V=max(vlo) if vlo else None, voltage_max_V=min(vhi) if vhi else None),
                    source={"file": str(path), "format": "biologic", "sequences": len(cols)})
