"""Landt / LANHE battery testers (LANDdt / LANHE software) CSV exports.

Layout ``landt_csv`` covers the exports seen in the field:

* the LANDdt record table, English: ``Record, TestTime/Sec, StepTime/Sec,
  Current/mA, Voltage/V, Capacity/mAh, SpeCap/mAh/g, Energy/mWh, SysTime,
  Cycle-Index, Step-Index, Step-State`` (units after a slash; times in
  seconds or as ``h:min:s.ms`` duration strings);
* the same written by the Chinese-language software: ``记录序号`` (record),
  ``测试时间`` (test time), ``工步时间`` / ``步骤时间`` (step time),
  ``电流/mA``, ``电压/V``, ``容量/mAh``, ``能量/mWh``, ``系统时间`` (wall
  clock), ``循环序号`` (cycle), ``工步序号`` (step), ``工步状态`` (step state:
  ``搁置`` rest, ``恒流充电`` CC charge, ``恒流放电`` CC discharge, ...);
  such files are often GBK or UTF-8 with a BOM, or UTF-16;
* the snake_case CSV converted from LANHE data (six preamble lines padded with
  commas, ``test_time_s, voltage_V, current_A, cycle_index, step_index,
  step_time_s, date_time_iso_string, charge_capacity_Ah, ...,
  temperature_1_C, step_name`` and a trailing comma on every data row).

Sign: Landt writes signed current, negative on discharge; where a step-state
column is there it decides rows whose sign disagrees, and the voltage
response checks the result.

References
----------
cycler_formats.md §8 "Landt"; cellpy's Landt custom instrument file (column
names); battery-data-format ``landt_csv`` plugin and its test expectations for
the SINTEF Landt file (snake_case columns, 6 preamble lines); read for
facts, nothing copied.
"""
from __future__ import annotations

from ._layout import Column, Layout, StateSign, with_unit

LANDT_STATES = StateSign(
    charge=(r"C", r"C[_ -]?C[CV]", r"CC[_ -]?C(?:hg)?", r"CV[_ -]?C(?:hg)?", r"CCC", r"CVC", r"Charge",
            r"CC[_ -]?Charge", r"恒流充电", r"恒压充电", r"恒流恒压充电", r"充电"),
    discharge=(r"D", r"D[_ -]?C[CV]", r"CC[_ -]?D(?:Chg)?", r"CV[_ -]?D(?:Chg)?", r"CCD", r"CVD", r"Discharge",
               r"CC[_ -]?Discharge", r"恒流放电", r"恒压放电", r"恒流恒压放电", r"放电"),
    rest=(r"R", r"Rest", r"Pause", r"搁置", r"静置"),
)

_SNAKE_TIME = r"(?P<unit>s|min|h)"

LANDT_CSV = Layout(
    name="landt_csv", vendor="Landt / LANHE",
    description="Landt / LANHE CSV export (Record, TestTime, Current/mA, Voltage/V ...; English or Chinese)",
    columns=(
        Column("test_time_second", (with_unit(r"Test ?Time", unit_required=True), with_unit("测试时间", unit_required=True),
                                    rf"test_time_{_SNAKE_TIME}"), "time", required=True),
        Column("test_time_second", (r"Test ?Time", r"测试时间"), kind="duration", required=True),
        Column("current_ampere", (with_unit("Current", unit_required=True), with_unit("电流"),
                                  r"current_(?P<unit>[mµu]?A)"), "current", required=True),
        Column("voltage_volt", (with_unit("Voltage", unit_required=True), with_unit("电压"),
                                r"voltage_(?P<unit>m?V)"), "voltage", unit="V", required=True),
        Column("_state", (r"Step-?State", r"工步状态", r"step_name", r"State"), kind="str"),
        Column("record_index", (r"Record", r"记录序号", r"Index"), kind="int"),
        Column("step_time_second", (with_unit(r"Step ?Time", unit_required=True), with_unit("(?:工步|步骤)时间",
                                    unit_required=True), rf"step_time_{_SNAKE_TIME}"), "time"),
        Column("step_time_second", (r"Step ?Time", r"(?:工步|步骤)时间"), kind="duration"),
        Column("cycle_count", (r"Cycle-?Index", r"循环序号", r"cycle_index"), kind="int"),
        Column("step_id", (r"Step-?Index", r"工步序号", r"step_index"), kind="int"),
        Column("_datetime", (r"Sys ?Time", r"系统时间", r"date_time_iso_string", r"Real ?Time"), kind="datetime"),
        Column("step_charging_capacity_ah", (r"charge_capacity_(?P<unit>m?Ah)",), "capacity"),
        Column("step_discharging_capacity_ah", (r"discharge_capacity_(?P<unit>m?Ah)",), "capacity"),
        Column("step_charging_energy_wh", (r"charge_energy_(?P<unit>m?Wh)",), "energy"),
        Column("step_discharging_energy_wh", (r"discharge_energy_(?P<unit>m?Wh)",), "energy"),
        Column("step_cumulative_capacity_ah", (with_unit("Capacity", unit_required=True),
                                               with_unit("容量", unit_required=True)), "capacity"),
        Column("step_cumulative_energy_wh", (with_unit("Energy", unit_required=True),
                                             with_unit("能量", unit_required=True)), "energy"),
        Column("temperature_t1_celsius", (r"temperature_1_(?P<unit>C)", with_unit("AuxTemp"), with_unit("温度")),
               "temperature"),
        Column("temperature_t2_celsius", (r"temperature_2_(?P<unit>C)",), "temperature"),
        Column("temperature_t3_celsius", (r"temperature_3_(?P<unit>C)",), "temperature"),
    ),
    delimiters=(",", "\t", ";"), sign=LANDT_STATES, legacy_encoding="gb18030",
    datetime_formats=("%Y-%m-%d %H:%M:%S", "%Y-%m-%d %H:%M:%S.%f", "%m/%d/%Y %H:%M:%S", "%Y/%m/%d %H:%M:%S"),
    min_score=0.4, priority=1,
)

LAYOUTS = (LANDT_CSV,)


def read_landt_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Landt / LANHE CSV export; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (LANDT_CSV,), tz=tz, sign=sign)
