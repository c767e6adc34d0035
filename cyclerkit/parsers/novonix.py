"""Novonix UHPC / HPC CSV exports.

Layout ``novonix_csv``: sections ``[Summary] ... [End Summary]`` (``Novonix
UHPC data file`` / ``Novonix HPC data file``, ``Channel``, ``Cell``,
``Capacity (Ah)``, ``Started``, ``Version``), ``[Protocol] ... [End
Protocol]`` (one JSON line on the UHPC, indented text on the HPC), then
``[Data]`` and a comma-separated table:

``Date and Time, Cycle Number, Step Type, Run Time (h), Step Time (h),
Current (A), Potential (V), Capacity (Ah), Temperature (°C), Circuit
Temperature (°C), Energy (Wh), ..., Step Number, Step position``.

Quirks handled: times in hours; ``Date and Time`` as ``2025-07-19
15:26:20`` (UHPC) or 12-hour ``2022-04-11 10:58:07 AM`` (HPC); the HPC wraps
every data line (and the header) in double quotes, which are stripped
before the table is read.  ``Step Type`` is an integer code (0 rest,
1 CC charge, 2 CC discharge, 7 CCCV charge, 8 CV hold on charge, 9 CCCV
discharge, 10 CV hold on discharge) that decides the current sign and gives
the canonical ``step_type``.  ``Capacity (Ah)`` / ``Energy (Wh)`` are
unsigned and run on across steps of the same direction; their increments
are accumulated by direction into the test-scoped ``charging_capacity_ah``
/ ``discharging_capacity_ah`` (and energies).

HPC software 3.x (``Version: 3.0.2.1`` in the summary) has no ``Step Type``
column: its ``Step Number`` holds the step-type code instead (0 open
circuit, 1 CC charge, 2 CC discharge, ...), and some headers carry a leading
space (`` Step Time (h)``).  Layout ``novonix_hpc3_csv`` reads it the same way,
the code taken from ``Step Number`` (facts from the BatLabLancaster
``preparenovonix`` package's documentation and example file, read, not
copied).

The ``*_metadata.csv`` sidecar written next to HPC files is a per-cycle
summary, not a time series: it has no ``[Summary]`` / ``[Data]`` section and
is rejected with :class:`~cyclerkit.errors.UnknownFormatError`.

References
----------
cycler_formats.md §8 "Novonix"; BEEP ``novonix_conversion.yaml``
(``step_names``).
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np

from ..schema import RecordMetadata
from ._layout import Column, Layout, StateSign, with_unit
from ._record import SourceColumn
from .biologic import accumulate_resetting

#: Novonix ``Step Type`` code -> canonical step type.
STEP_CODES = {0: "REST", 1: "CC_CHG", 2: "CC_DCH", 7: "CCCV_CHG", 8: "CV_CHG", 9: "CCCV_DCH", 10: "CV_DCH"}

NOVONIX_STATES = StateSign(charge=(r"1", r"7", r"8"), discharge=(r"2", r"9", r"10"), rest=(r"0",))

DATETIME_FORMATS = ("%Y-%m-%d %H:%M:%S", "%Y-%m-%d %I:%M:%S %p", "%Y-%m-%d %H:%M:%S.%f", "%m/%d/%Y %I:%M:%S %p",
                    "%m/%d/%Y %H:%M:%S")

_META = {
    "start_time": (r"^Started:[ \t]*(?P<v>\d[^\n]*?)\s*$",),
    "software_version": (r"^Version:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "instrument": (r"^Novonix (?P<v>\w+) data file",),
    "channel": (r"^Channel:[ \t]*(?P<v>\S+)",),
    "cell_id": (r"^CellID:[ \t]*(?P<v>\S[^\n]*?)\s*$", r"^Cell:[ \t]*(?P<v>\S[^\n]*?)\s*$"),
    "capacity_Ah": (r"^Capacity \(Ah\):[ \t]*(?P<v>[\d.]+)",),
    "procedure": (r"^Protocol:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
    "description": (r"^Description:[ \t]*(?P<v>\S[^\n]*?)\s*$",),
}

NOVONIX_CSV = Layout(
    name="novonix_csv", vendor="Novonix",
    description="Novonix UHPC / HPC CSV export ([Summary] ... [Data]; fully quoted HPC lines)",
    columns=(
        Column("test_time_second", (with_unit("Run Time", unit_required=True),), "time", required=True),
        Column("current_ampere", (with_unit("Current"),), "current", unit="A", required=True),
        Column("voltage_volt", (with_unit("Potential"), with_unit("Voltage")), "voltage", unit="V", required=True),
        Column("_state", (r"Step Type",), kind="str", required=True),
        Column("_datetime", (r"Date and Time",), kind="datetime"),
        Column("cycle_count", (r"Cycle Number",), kind="int"),
        Column("step_id", (r"Step Number",), kind="int"),
        Column("step_time_second", (with_unit("Step Time", unit_required=True),), "time"),
        Column("_capacity", (with_unit("Capacity"),), "capacity", unit="Ah"),
        Column("_energy", (with_unit("Energy"),), "energy", unit="Wh"),
        Column("power_watt", (with_unit("Power"),), "power", unit="W"),
        Column("temperature_t1_celsius", (with_unit("Temperature"),), "temperature"),
    ),
    magic=(r"^\[Summary\]", r"^Novonix \w+ data file", r"^\[Data\]"),
    delimiters=(",",), sign=NOVONIX_STATES, datetime_formats=DATETIME_FORMATS, meta=_META,
    strip_line_quotes=True, min_score=0.4, priority=2,
    fixup=lambda cols, meta: _fixup(cols, meta),
)

#: HPC software 3.x: ``Step Number`` is the step-type code (no ``Step Type``
#: column).  Ranks below :data:`NOVONIX_CSV`, which wins where both fit.
NOVONIX_HPC3 = dataclasses.replace(
    NOVONIX_CSV, name="novonix_hpc3_csv", priority=1,
    description="Novonix HPC 3.x CSV export (Step Number holds the step-type code; no Step Type column)",
    columns=tuple(dataclasses.replace(c, patterns=(r"Step Number",)) if c.target == "_state" else c
                  for c in NOVONIX_CSV.columns if c.target != "step_id"),
)

LAYOUTS = (NOVONIX_CSV, NOVONIX_HPC3)


def step_codes(values: np.ndarray) -> np.ndarray:
    """Integer ``Step Type`` codes from the text column (NaN where not a number)."""
    from ._sign import encode_text
    codes, labels = encode_text(values)  # a handful of distinct codes

    def number(text: str) -> float:
        try:
            return float(text)
        except ValueError:
            return np.nan
    lut = np.array([number(u) for u in labels] + [np.nan], dtype="float64")
    return lut[codes]


def _fixup(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    code = step_codes(cols["_state"].values)
    canon = np.full(code.size, "OTHER", dtype=object)
    for k, name in STEP_CODES.items():
        canon[code == k] = name
    unknown = sorted({int(c) for c in np.unique(code[np.isfinite(code)]) if int(c) not in STEP_CODES})
    if unknown:
        meta.warn(f"Step Type code(s) {unknown} are not known (0 rest, 1/7/8 charge, 2/9/10 discharge): "
                  "step_type OTHER, current sign kept as exported")
    cols["step_type"] = SourceColumn(canon, cols["_state"].header, None, Column("step_type", (), kind="str"))
    charge = np.isin(code, (1, 7, 8))
    discharge = np.isin(code, (2, 9, 10))
    for src, (dst_c, dst_d) in (("_capacity", ("charging_capacity_ah", "discharging_capacity_ah")),
                                ("_energy", ("charging_energy_wh", "discharging_energy_wh"))):
        sc = cols.pop(src, None)
        if sc is None:
            continue
        total = accumulate_resetting(np.abs(np.asarray(sc.values, dtype="float64")))
        inc = np.diff(total, prepend=0.0)
        for dst, mask in ((dst_c, charge), (dst_d, discharge)):
            cols[dst] = SourceColumn(np.cumsum(np.where(mask, inc, 0.0)), sc.header, sc.unit,
                                     Column(dst, (), sc.spec.quantity, sc.spec.unit))
        meta.conversions.append(f"'{sc.header}' increments accumulated by direction (Step Type) into "
                                f"{dst_c} / {dst_d}")
    inst = meta.extra.pop("instrument", None)
    if inst and meta.software_version and not re.match(r"(?i)novonix", meta.software_version):
        meta.software_version = f"Novonix {inst} {meta.software_version}"
    cap = meta.extra.get("capacity_Ah")
    if isinstance(cap, str):
        try:
            meta.extra["capacity_Ah"] = float(cap)
        except ValueError:
            pass


def read_novonix_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Novonix UHPC / HPC CSV export.

    Parameters
    ----------
    path
        File to read.
    tz
        IANA zone of the naive ``Date and Time`` wall clock.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._detect import read_layouts
    return read_layouts(path, (NOVONIX_CSV, NOVONIX_HPC3), tz=tz, sign=sign)
