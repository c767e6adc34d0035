"""Digatron (Firing Circuits / UBT) CSV exports, as McMaster University's
battery lab writes them (the Kollmeyer LG 18650HG2, Samsung 30T and Panasonic
18650PF datasets).

Layout ``digatron_csv``: about 28 preamble lines (``Cycler Data``,
``Measurement ID,585``, ``Battery Name,...``, ``Nominal Capacity, 3``, ``Test
section,HPPC``, often padded with trailing commas), then the header, a units
row and the data rows, each ending in a comma::

    Time Stamp,Step,Status,Prog Time,Step Time,Cycle,Cycle Level,Procedure,Voltage,Current,Temperature,Capacity,WhAccu,Cnt,
    ,,,,,,,,[V],[A],[C],[Ah],[Wh],[Cnt],
    11/27/2018 8:41:18 PM,22,DCH,25:19:08.386,00:01:00.004,0,0,LG_HG2_NN_Char,4.16273,-0.15325,-0.42063,-0.00253,-0.01052,13.00000,

``Prog Time`` / ``Step Time`` are ``H:MM:SS.fff`` durations whose hours pass
24; ``Time Stamp`` is local wall-clock time, ``%m/%d/%Y %I:%M:%S %p``, to the
second.  ``Status`` is ``PAU`` (pause), ``CHA``, ``DCH`` or ``TABLE`` (a
current profile); the current is signed, negative on discharge, and
``Capacity`` / ``WhAccu`` count from zero in every step (signed).  Some files
end with a line holding one NUL byte.

References
----------
cycler_formats.md §8 "PEC / Digatron"; the layout facts come from open-source
readers of the McMaster data and their tests (documented header, units row and
sample rows), read for the facts, not copied.
"""
from __future__ import annotations

from ._layout import Column, Layout, StateSign

DIGATRON_CSV = Layout(
    name="digatron_csv", vendor="Digatron",
    description="Digatron CSV export (preamble; Time Stamp, Step, Status, Prog Time, ...; a units row)",
    columns=(
        Column("test_time_second", (r"Prog Time",), kind="duration", required=True),
        Column("_state", (r"Status",), kind="str", required=True),
        Column("voltage_volt", (r"Voltage",), "voltage", unit="V", required=True),
        Column("current_ampere", (r"Current",), "current", unit="A", required=True),
        Column("_datetime", (r"Time Stamp",), kind="datetime"),
        Column("step_id", (r"Step",), kind="int"),
        Column("step_time_second", (r"Step Time",), kind="duration"),
        Column("cycle_count", (r"Cycle",), kind="int"),
        Column("temperature_t1_celsius", (r"Temperature",), "temperature", unit="degC"),
        Column("step_net_capacity_ah", (r"Capacity", r"AhAccu"), "capacity", unit="Ah"),
        Column("_energy", (r"WhAccu",), "energy", unit="Wh"),
    ),
    # the current is signed; the status agrees with it (a TABLE step carries both signs)
    sign=StateSign(charge=("CHA",), discharge=("DCH",), rest=("PAU",)),
    magic=(r"^Time Stamp,Step,Status,Prog Time",),
    delimiters=(",",), current_positive="charge", legacy_encoding="cp1252",
    datetime_formats=("%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %H:%M:%S"),
    meta={"start_time": (r"^Start Time,(?P<v>[^,\n]+)",), "cell_id": (r"^Battery Name,(?P<v>[^,\n]+)",),
          "procedure": (r"^Test section,(?P<v>[^,\n]+)",), "capacity_Ah": (r"^Nominal Capacity, *(?P<v>[0-9.]+)",)},
    units_row=r"^,+\[", min_score=0.5, priority=2,
)

LAYOUTS = (DIGATRON_CSV,)


def read_digatron_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Digatron CSV export; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (DIGATRON_CSV,), tz=tz, sign=sign)
