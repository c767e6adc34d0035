"""Bitrode CSV exports (e.g. the ORNL Nissan Leaf HPPC files).

Header ``Exclude,Time(s),Cycle,Loop,Loop,Loop,Step,StepTime(s),Current(A),
Voltage(V),Power(W),Capacity(Ah),Energy(Wh),Mode,Data``; ``Mode`` is
``REST`` / ``CHRG`` / ``DCHG`` and decides the sign; ``Data`` holds event
flags (``S`` step start/stop, ``Q`` end of test).  ``Capacity(Ah)`` is signed
and resets at every step.
"""
from __future__ import annotations

from ._layout import Column, Layout, StateSign, with_unit

BITRODE_CSV = Layout(
    name="bitrode_csv", vendor="Bitrode",
    description="Bitrode CSV export (Exclude, Time(s), ..., Mode, Data)",
    columns=(
        Column("test_time_second", (with_unit("Time", unit_required=True), with_unit("Total Time")), "time",
               required=True),
        Column("current_ampere", (with_unit("Current"),), "current", unit="A", required=True),
        Column("voltage_volt", (with_unit("Voltage"),), "voltage", unit="V", required=True),
        Column("_state", ("Mode",), kind="str", required=True),
        Column("_exclude", ("Exclude",), kind="str", required=True),
        Column("cycle_count", ("Cycle",), kind="int"),
        Column("step_id", ("Step",), kind="int"),
        Column("step_time_second", (with_unit("StepTime"), with_unit("Step Time")), "time"),
        Column("power_watt", (with_unit("Power"),), "power", unit="W"),
        Column("step_net_capacity_ah", (with_unit("Capacity"), with_unit("Amp-Hours")), "capacity", unit="Ah"),
        Column("_energy", (with_unit("Energy"),), "energy", unit="Wh"),
        Column("temperature_t1_celsius", (with_unit("Temperature"), with_unit("Temp ?1")), "temperature"),
    ),
    sign=StateSign(charge=("CHRG", "CHG", "CHARGE"), discharge=("DCHG", "DCHRG", "DISCHARGE", "DIS"),
                   rest=("REST", "PAUSE", "OCV")),
    delimiters=(",",), min_score=0.4, priority=1, legacy_encoding="cp1252",
    # the ORNL Nissan Leaf files' column order, for exports saved without
    # their header line (batterysim/nissan-leaf-data README; real files in ../shared)
    implied_header=("Exclude", "Time(s)", "Cycle", "Loop", "Loop", "Loop", "Step", "StepTime(s)", "Current(A)",
                    "Voltage(V)", "Power(W)", "Capacity(Ah)", "Energy(Wh)", "Mode", "Data"),
)

LAYOUTS = (BITRODE_CSV,)


def read_bitrode_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Bitrode CSV export, with or without its header line; returns
    ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (BITRODE_CSV,), tz=tz, sign=sign)
