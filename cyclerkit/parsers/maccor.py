"""Maccor exports: MIMS text (``.###``, ``.txt``) in every layout seen in the
field, and the MacTest "Export to CSV" file.

Text layouts covered by one declarative description (``maccor_txt``):

1. one-line preamble ``Today's Date ... Date of Test: ... Filename: ...
   Procedure: ... Comment/Barcode: ...``, ``Test (Sec)`` / ``Step (Sec)``;
2. the same in minutes, ``Test (Min)``;
3. ``TestTime`` / ``StepTime`` as duration strings ``  0d 00:00:05.05``
   (unpadded, with float noise, days rolling over);
4. a 12-line ``Name: / Channel: / Tester / Procedure / Started`` preamble,
   ``Rec, Cycle P, Cycle C, Step, TestTime, ... Current [A], Voltage [V],
   Md, ES, DPT Time``, a blank line after the header, latin-1 with stray
   control bytes, a trailing tab on every row;
5. milli-unit headers ``mAmp-hr, mWatt-hr, mAmps`` and a ``Volts`` column
   that holds millivolts (detected from the values and converted, with a
   warning), decimal commas.

Maccor writes current either signed or as a magnitude; the ``State`` /
``Md`` column (``C`` charge, ``D`` discharge, ``R`` rest, ``O``, ``P``,
``FRA`` ...) decides.  ``Amp-hr`` / ``Watt-hr`` reset every step and are
unsigned: they map to BDF's ``step_cumulative_*``.  ``DPt Time`` may be
time-only; the date then comes from ``Date of Test``.
"""
from __future__ import annotations

from ._layout import Column, Layout, StateSign, with_unit

_TIME_UNIT = r"(?P<unit>sec|min|hr|s|h)"

MACCOR_STATES = StateSign(charge=("C",), discharge=("D",), rest=("R", "O", "S"))

DATETIME_FORMATS = ("%m/%d/%Y %H:%M:%S", "%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %H:%M", "%d-%b-%y %I:%M:%S %p",
                    "%d/%m/%Y %H:%M:%S", "%Y-%m-%d %H:%M:%S")

_META = {
    "start_time": (r"Date of Test:?[ \t,]*(?P<v>[^\t\n]+?)[ ]*(?:\t|$)", r"^Started[:\t ]+(?P<v>[^\t\n]+)"),
    "channel": (r"Tester Channel:[ \t]*(?P<v>\S+)", r"^Channel:?[ \t]*(?P<v>\S+)"),
    "cell_id": (r"Comment/Barcode:[ \t]*(?P<v>[^\t\n]+)", r"^Name:[ \t]*(?P<v>[^\t\n]+)",
                r"Filename:[ \t]*(?P<v>[^\t\n]+?)(?:[ \t]+Procedure:|\t|$)"),
    "procedure": (r"Procedure:?[ \t]*(?P<v>[^\t\n]+?)(?:\tComment|\t|$)",),
    "tester": (r"^Tester[:\t ]+(?P<v>[^\t\n]+)",),
}

MACCOR_TXT = Layout(
    name="maccor_txt", vendor="Maccor MIMS",
    description="Maccor MIMS text export (tab-separated; seconds, minutes or duration strings)",
    columns=(
        Column("test_time_second", (rf"Test ?\({_TIME_UNIT}\)", rf"Test ?Time ?\({_TIME_UNIT}\)"), "time",
               required=True),
        Column("test_time_second", (r"Test ?Time", r"Total ?Time"), kind="duration", required=True),
        Column("current_ampere", (r"(?P<unit>m?Amps)", with_unit("Current")), "current", unit="A", required=True),
        Column("voltage_volt", (r"(?P<unit>m?Volts)", with_unit("Voltage")), "voltage", unit="V", required=True),
        Column("_state", (r"State", r"Md"), kind="str", required=True),
        Column("record_index", (r"Rec#?",), kind="int"),
        Column("cycle_count", (r"Cyc#", r"Cycle C", r"Cycle"), kind="int"),
        Column("step_id", (r"Step",), kind="int"),
        Column("step_time_second", (rf"Step ?\({_TIME_UNIT}\)",), "time"),
        Column("step_time_second", (r"Step ?Time",), kind="duration"),
        Column("step_cumulative_capacity_ah", (r"(?P<unit>m?Amp-hr)", with_unit(r"Cap\.")), "capacity", unit="Ah"),
        Column("step_cumulative_energy_wh", (r"(?P<unit>m?Watt-hr)", with_unit(r"Ener\.")), "energy", unit="Wh"),
        Column("_datetime", (r"DPt ?Time",), kind="datetime"),
        Column("ac_internal_resistance_ohm", (r"ACImp/(?P<unit>Ohms)",), "resistance"),
        Column("dc_internal_resistance_ohm", (r"DCIR/(?P<unit>Ohms)",), "resistance"),
        Column("temperature_t1_celsius", (with_unit(r"Temp ?1"),), "temperature"),
    ),
    magic=(r"Today'{1,2}s Date", r"Date of Test", r"^Tester\s+Maccor", r"Maccor"),
    delimiters=("\t",), sign=MACCOR_STATES, datetime_formats=DATETIME_FORMATS, meta=_META, min_score=0.3,
    priority=2, legacy_encoding="cp1252",
)

MACCOR_CSV = Layout(
    name="maccor_csv", vendor="Maccor MacTest",
    description="Maccor 'Export to CSV' file (Today's Date ,... / Date of Test:,...)",
    columns=(
        Column("test_time_second", (rf"Test Time \({_TIME_UNIT}\)",), "time", required=True),
        Column("current_ampere", (with_unit("Current"),), "current", unit="A", required=True),
        Column("voltage_volt", (with_unit("Voltage"),), "voltage", unit="V", required=True),
        Column("_state", (r"State", r"Md"), kind="str"),
        Column("record_index", (r"Rec#?",), kind="int"),
        Column("cycle_count", (r"Cycle C", r"Cyc#"), kind="int"),
        Column("step_id", (r"Step",), kind="int"),
        Column("step_time_second", (rf"Step Time \({_TIME_UNIT}\)",), "time"),
        Column("step_cumulative_capacity_ah", (with_unit("Capacity"),), "capacity", unit="Ah"),
        Column("step_cumulative_energy_wh", (with_unit("Energy"),), "energy", unit="Wh"),
        Column("_datetime", (r"DPT ?Time",), kind="datetime"),
        Column("temperature_t1_celsius", (with_unit(r"Temp ?1"),), "temperature"),
    ),
    magic=(r"^Today's Date ?,", r"^Date of Test:,"),
    delimiters=(",",), sign=MACCOR_STATES, datetime_formats=DATETIME_FORMATS, meta=_META, min_score=0.4,
    priority=3, legacy_encoding="cp1252",
)

def _eis_fixup(cols, meta) -> None:
    """EIS at open circuit has no DC current column: it is zero by the test's
    definition (``Frequency Sweep: Open Circuit Voltage``)."""
    import numpy as np

    from ._record import SourceColumn
    n = len(cols["test_time_second"].values)
    if "current_ampere" not in cols:
        cols["current_ampere"] = SourceColumn(np.zeros(n), "(none)", "A", MACCOR_EIS.column("current_ampere"))
        meta.conversions.append("no DC current in an open-circuit EIS sweep: current_ampere = 0")
    meta.source_current_sign = "none (open-circuit impedance sweep)"


MACCOR_EIS = Layout(
    name="maccor_eis", vendor="Maccor MIMS (AC impedance)",
    description="Maccor EIS export (.EDA####.###: 'MACCOR, INC. AC Impedance Test', Freq(Hz), Z'(a), Z''(b))",
    columns=(
        Column("frequency_hertz", (with_unit("Freq"),), kind="float", required=True),
        Column("real_impedance_ohm", (r"Z'(?:\(a\))?",), "resistance", unit="ohm", required=True),
        Column("imaginary_impedance_ohm", (r"Z''(?:\(b\))?",), "resistance", unit="ohm", required=True),
        Column("test_time_second", (with_unit("time"),), "time", unit="s", required=True),
        Column("voltage_volt", (with_unit("V-DC"),), "voltage", unit="V", required=True),
        Column("current_ampere", (with_unit("I-DC"),), "current", unit="A"),
    ),
    magic=(r"AC Impedance Test",), delimiters=("\t",), meta={"start_time": (r"Start Date:\s*(?P<v>.+?)\s*$",)},
    datetime_formats=("%A, %B %d, %Y Start Time: %H:%M",),
    min_score=0.5, priority=3, fixup=_eis_fixup, legacy_encoding="cp1252",
)

LAYOUTS = (MACCOR_TXT, MACCOR_CSV, MACCOR_EIS)


def read_maccor_txt(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Maccor MIMS text export; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (MACCOR_TXT,), tz=tz, sign=sign)


def read_maccor_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Maccor 'Export to CSV' file; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (MACCOR_CSV,), tz=tz, sign=sign)
