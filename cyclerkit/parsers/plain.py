"""Plain Time / Current / Voltage tables without vendor marks.

Spreadsheets and CSV files that people make from cycler data (the PyBOP
Samsung 21700 excerpts: ``Time, Current, Voltage`` in s, A, V) say nothing
about how the current is signed - the excerpt in ``../shared`` is positive on
*discharge* (PyBaMM's convention).  Layout ``plain_csv`` reads such a table
when its names are unambiguous (a time, a current and a voltage column, units
in the header or assumed s / A / V) and infers the sign from the voltage
response at the current edges (:mod:`._sign`): the voltage falls when the
cell discharges.  The decision and its evidence are in the warnings;
``--sign charge-positive|discharge-positive`` overrides it.
"""
from __future__ import annotations

from ._layout import Column, Layout, with_unit

PLAIN = Layout(
    name="plain_csv", vendor="plain table",
    description="plain Time / Current / Voltage table (CSV or a workbook sheet); current sign inferred",
    columns=(
        Column("test_time_second", (with_unit(r"(?:Test[ _]?)?Time"), with_unit("t")), "time", unit="s",
               required=True),
        Column("current_ampere", (with_unit("Current"), with_unit("I")), "current", unit="A", required=True),
        Column("voltage_volt", (with_unit("Voltage"), with_unit("U"), with_unit("V")), "voltage", unit="V",
               required=True),
        Column("surface_temperature_celsius", (with_unit("Temperature"), with_unit("T")), "temperature"),
    ),
    delimiters=(",", "\t", ";"), current_positive="infer", min_score=0.6, priority=-1,
    explain_header=True,
)

LAYOUTS = (PLAIN,)


def read_plain_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a plain Time / Current / Voltage table; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (PLAIN,), tz=tz, sign=sign)
