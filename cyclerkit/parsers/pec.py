"""PEC (SBT / ACT battery testers) CSV exports.

Layout ``pec_csv``: a long preamble of ``Key:,value`` lines (``Request
Year:``, ``Test:``, ``TestRegime Name:``, ``Start Time:`` ... 20 to 50 lines,
sometimes a ``#RESULTS CHECK`` ... ``#END RESULTS CHECK`` block), then one
header line and comma-separated rows, both ending in a trailing comma:

``Test, Cell, Rack, Shelf, Position, Cell ID, Step, [Instruction Name,]
Cycle, Total Time (Seconds), Load On Time (...), Step Time (Seconds), ...,
[Real Time, Position Start Time,] Voltage (V), Current (A), Charge Capacity
(mAh), Discharge Capacity (mAh), Charge Energy (mWh), Discharge Energy (mWh),
ReasonCode, ..., Temp (°C), Station Temperature (°C),``

Units follow the export settings: ``Voltage (mV)`` / ``(V)``, ``Current
(mA)`` / ``(A)``; times in ``(Seconds)``, ``(Minutes)``, ``(Decimal Hours)``
or ``(Hours in hh:mm:ss.xxx)`` duration strings whose hours pass 24.  Older
exports label the energies ``Charge Capacity (mWh)``: the unit says energy,
and the unit is believed.  ``Real Time`` is ``MM/DD/YYYY HH:MM:SS``.

Sign: PEC writes signed current, positive on charge (in the PEC2mat test
export, step 7 runs at +3393 mA while the voltage rises from 3.932 V); the
voltage response checks it.  An export holding several cells *side by side*
(the header repeated once per cell) is read for its first cell, with a
warning.

References
----------
cycler_formats.md §8 "PEC / Digatron"; cellpy ``pec_csv`` loader and its
``testdata/data/pec_multiple_tests/Test25205.csv`` (MIT); danislab/PEC2mat
test exports ``test_case_1_automatic_export_one_cell.csv`` and
``test_case_2_full_manual_export_three_cells.csv`` - read for the layout
facts, not copied.
"""
from __future__ import annotations

from ..schema import RecordMetadata
from ._layout import Column, Layout, with_unit
from ._record import SourceColumn

_TIME = r"(?P<unit>Seconds|Minutes|Decimal Hours|Hours)"
_DURATION = r"\(Hours in hh:mm:ss\.x+\)"

PEC_CSV = Layout(
    name="pec_csv", vendor="PEC",
    description="PEC SBT/ACT CSV export (Key:,value preamble; Total Time, Voltage, Current, ReasonCode)",
    columns=(
        Column("test_time_second", (rf"Total Time {_DURATION}",), kind="duration", required=True),
        Column("test_time_second", (rf"Total Time \({_TIME}\)",), "time", required=True),
        Column("current_ampere", (with_unit("Current", unit_required=True),), "current", required=True),
        Column("voltage_volt", (with_unit("Voltage", unit_required=True),), "voltage", required=True),
        Column("_reason", (r"Reason ?Code",), kind="float", required=True),
        Column("_test", (r"Test",), kind="str"),
        Column("_cell_id", (r"Cell ID",), kind="str"),
        Column("step_id", (r"Step",), kind="int"),
        Column("cycle_count", (r"Cycle",), kind="int"),
        Column("step_time_second", (rf"Step Time {_DURATION}",), kind="duration"),
        Column("step_time_second", (rf"Step Time \({_TIME}\)",), "time"),
        Column("_datetime", (r"Real Time",), kind="datetime"),
        # energies first: old exports call them 'Charge Capacity (mWh)'
        Column("schedule_charging_energy_wh", (r"Charge (?:Energy|Capacity) \((?P<unit>[mk]?Wh)\)",), "energy"),
        Column("schedule_discharging_energy_wh", (r"Discharge (?:Energy|Capacity) \((?P<unit>[mk]?Wh)\)",), "energy"),
        Column("schedule_charging_capacity_ah", (with_unit("Charge Capacity", unit_required=True),), "capacity"),
        Column("schedule_discharging_capacity_ah", (with_unit("Discharge Capacity", unit_required=True),),
               "capacity"),
        Column("dc_internal_resistance_ohm", (with_unit("DC Internal Resistance"),), "resistance", unit="ohm"),
        Column("ac_internal_resistance_ohm", (with_unit("AC Internal Resistance"),), "resistance", unit="ohm"),
        Column("internal_resistance_ohm", (with_unit("Internal Resistance 1"),), "resistance", unit="ohm"),
        Column("temperature_t1_celsius", (with_unit("Temp"), with_unit(r"PT-100_1")), "temperature"),
        Column("ambient_temperature_celsius", (with_unit("Station Temperature"),), "temperature"),
        # the second cell's block of a side-by-side export (its 'Test' column)
        Column("_second_cell", (r"Test",), kind="str"),
    ),
    magic=(r"^Request Year:,", r"^TestRegime Name:,", r"^#RESULTS CHECK"),
    delimiters=(",",), current_positive="charge", legacy_encoding="cp1252",
    datetime_formats=("%m/%d/%Y %H:%M:%S", "%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %I:%M %p"),
    meta={"start_time": (r"^Start Time:,(?P<v>[^,\n]+)",), "procedure": (r"^TestRegime Name:,(?P<v>[^,\n]+)",),
          "test": (r"^Test:,(?P<v>[^,\n]+)",), "product": (r"^Product ID:,(?P<v>[^,\n]+)",)},
    min_score=0.3, priority=2,
    fixup=lambda cols, meta: _fixup(cols, meta),
)

LAYOUTS = (PEC_CSV,)


def _first_text(sc: SourceColumn | None) -> str | None:
    if sc is None:
        return None
    from ._record import as_text
    arr = as_text(sc.values)
    valid = arr.drop_null()
    return str(valid[0].as_py()) if len(valid) else None


def _fixup(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    cols.pop("_reason", None)
    test = _first_text(cols.pop("_test", None))
    if test:
        meta.extra.setdefault("test", test)
    cell = _first_text(cols.pop("_cell_id", None))
    if cell:
        meta.cell_id = cell
    second = cols.pop("_second_cell", None)
    if second is not None:
        meta.warn("the export holds several cells side by side (the header repeats): only the first cell"
                  + (f" ({cell})" if cell else "") + " was read; export one cell per file to read the others")


def read_pec_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a PEC CSV export; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (PEC_CSV,), tz=tz, sign=sign)
