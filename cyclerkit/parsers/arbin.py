"""Arbin MITS Pro exports.

Layouts
-------
``arbin_csv``
    CSV export with units in the headers, in both dialects seen in the
    field: spaced ``Test Time (s)`` / ``Current (A)`` (MITS Pro 8, often with
    a UTF-8 BOM and a stray tab before each ``Date Time`` value) and the
    underscore form ``Test_Time(s)`` / ``Current(A)`` (MITS Pro 7).
``arbin_db_csv``
    The unit-less database dump (``Test_Time``, ``DateTime`` as Unix
    seconds, ``Current``); units are assumed (s, A, V, Ah, Wh) and the
    assumption is recorded in the metadata.
``arbin_xlsx``
    Excel export: ``Global_Info`` plus one or more ``Channel_*`` sheets (see
    :mod:`cyclerkit.parsers.excel`).

Arbin signs current positive on charge.  ``Charge_Capacity`` /
``Discharge_Capacity`` reset where the schedule says, so they map to BDF's
``schedule_*`` columns (BDF PR #60).
"""
from __future__ import annotations

from ._layout import Column, Layout, with_unit

_SEP = r"[ _]?"

_COMMON = (
    Column("record_index", (rf"Data{_SEP}Point",), kind="int"),
    Column("step_time_second", (with_unit(rf"Step{_SEP}Time", unit_required=True),), "time"),
    Column("cycle_count", (rf"Cycle{_SEP}Index",), kind="int"),
    Column("step_id", (rf"Step{_SEP}Index",), kind="int", required=True),
    Column("power_watt", (with_unit("Power"),), "power", unit="W"),
    Column("schedule_charging_capacity_ah", (with_unit(rf"Charge{_SEP}Capacity"),), "capacity", unit="Ah"),
    Column("schedule_discharging_capacity_ah", (with_unit(rf"Discharge{_SEP}Capacity"),), "capacity", unit="Ah"),
    Column("schedule_charging_energy_wh", (with_unit(rf"Charge{_SEP}Energy"),), "energy", unit="Wh"),
    Column("schedule_discharging_energy_wh", (with_unit(rf"Discharge{_SEP}Energy"),), "energy", unit="Wh"),
    Column("net_capacity_ah", (with_unit("Capacity"),), "capacity", unit="Ah"),
    Column("internal_resistance_ohm", (with_unit(rf"Internal{_SEP}Resistance"),), "resistance", unit="ohm"),
    Column("ac_internal_resistance_ohm", (with_unit("ACR"),), "resistance", unit="ohm"),
    Column("temperature_t1_celsius", (with_unit(r"Aux_Temperature_1"), with_unit(r"Temperature")),
           "temperature"),
    Column("temperature_t2_celsius", (with_unit(r"Aux_Temperature_2"),), "temperature"),
)

DATETIME_FORMATS = ("%m/%d/%Y %H:%M:%S.%f", "%m/%d/%Y %H:%M:%S", "%Y/%m/%d %H:%M:%S.%f", "%Y/%m/%d %H:%M:%S",
                    "%Y-%m-%d %H:%M:%S.%f", "%Y-%m-%d %H:%M:%S")

ARBIN_CSV = Layout(
    name="arbin_csv", vendor="Arbin MITS Pro",
    description="Arbin CSV export with units in the headers (spaced or underscore dialect)",
    columns=(
        Column("test_time_second", (with_unit(rf"Test{_SEP}Time", unit_required=True),), "time", required=True),
        Column("current_ampere", (with_unit("Current", unit_required=True),), "current", required=True),
        Column("voltage_volt", (with_unit("Voltage", unit_required=True),), "voltage", required=True),
        Column("_datetime", (rf"Date{_SEP}Time",), kind="datetime"),
    ) + _COMMON,
    delimiters=(",", "\t", ";"), datetime_formats=DATETIME_FORMATS, min_score=0.4, priority=1,
    legacy_encoding="cp1252",
)

ARBIN_DB_CSV = Layout(
    name="arbin_db_csv", vendor="Arbin (database dump)",
    description="unit-less Arbin database dump (Test_Time, DateTime epoch seconds, Current, Voltage)",
    columns=(
        Column("test_time_second", (r"Test_Time",), "time", unit="s", required=True),
        Column("current_ampere", (r"Current",), "current", unit="A", required=True),
        Column("voltage_volt", (r"Voltage",), "voltage", unit="V", required=True),
        Column("_datetime", (r"Date_?Time",), kind="epoch"),
        Column("step_time_second", (r"Step_Time",), "time", unit="s"),
    ) + _COMMON,
    delimiters=(",",), min_score=0.4, legacy_encoding="cp1252",
)

LAYOUTS = (ARBIN_CSV, ARBIN_DB_CSV)


def read_arbin_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read an Arbin CSV export (either header dialect or the DB dump).

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._detect import read_layouts
    return read_layouts(path, (ARBIN_CSV, ARBIN_DB_CSV), tz=tz, sign=sign)
