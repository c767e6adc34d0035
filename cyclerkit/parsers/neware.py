"""Neware BTS exports.

Layouts
-------
``neware_csv`` (:data:`NEWARE_RECORD`)
    The flat record export, one row per data point: ``DataPoint, Cycle
    Index, Step Index, Step Number, Step Type, Time, Total Time,
    Current(A), Voltage(V), Capacity(Ah), Energy(Wh), Date, Power(W),
    T1(℃) ...``.  The same header is the ``record`` sheet of the Neware XLSX
    workbook; :data:`NEWARE_RECORD` is the layout the Excel reader applies to
    that sheet.  Units follow the user's export settings (``Current(mA)``,
    ``Capacity(mAh)``); ``Total Time`` / ``Cumulative Time`` are ``HH:MM:SS``
    strings whose hours exceed 24 (``130:57:00``); ``Time`` is the step time.
``neware_regular_csv`` (:data:`NEWARE_REGULAR`)
    The hierarchical "regular" export: three header rows (cycle, step,
    record), the level of each row told by its leading empty fields
    (``,,`` record, ``,`` step, a number for a cycle row; the first step row
    of a cycle is appended to the cycle row).  Record rows carry no step or
    cycle number: they are taken from the enclosing step and cycle rows and
    joined on ``DataPoint``.

Sign: Neware writes signed current (negative on discharge); ``Step Type``
(``Rest``, ``CC Chg``, ``CC DChg``, ``CCCV Chg``, ``CV DChg``, ``CC_DChg``,
...) decides where the two disagree, and gives the canonical ``step_type``
(``REST``, ``CC_CHG``, ``CC_DCH``, ``CV_CHG``, ``CCCV_CHG`` ...).
``Step Index`` is the program step (repeats in loops) -> ``step_id``;
``Step Number`` is Neware's running step counter, which ``step_count``
reproduces.  ``Capacity`` / ``Energy`` restart at every step and are
unsigned -> ``step_cumulative_*``.

References
----------
cycler_formats.md §8 "Neware"; cellpy ``neware_txt`` loader; PyProBE issue
#139 (record-sheet headers).
"""
from __future__ import annotations

import dataclasses
import re

import numpy as np
import pyarrow as pa

from ..schema import RecordMetadata
from ._arrow import dictionary
from ._layout import Column, Layout, StateSign, with_unit
from ._record import SourceColumn

_MODES = r"(?:CC|CV|CCCV|CC-CV|CP|CPCV|CR|CCD|Pulse)?[ _-]?"

NEWARE_STATES = StateSign(
    charge=(rf"{_MODES}Chg", rf"{_MODES}Charge", r"恒流充电", r"恒压充电", r"恒流恒压充电",
            r"恒功率充电"),
    discharge=(rf"{_MODES}D[ _-]?Chg", rf"{_MODES}Discharge", r"恒流放电", r"恒压放电", r"恒流恒压放电",
               r"恒功率放电"),
    rest=(r"Rest", r"Pause", r"搁置", r"静置"),
)

DATETIME_FORMATS = ("%Y-%m-%d %H:%M:%S", "%Y-%m-%d %H:%M:%S.%f", "%Y/%m/%d %H:%M:%S", "%Y/%m/%d %H:%M:%S.%f",
                    "%m/%d/%Y %H:%M:%S", "%d.%m.%Y %H:%M:%S")

_RECORD_COLUMNS = (
    Column("test_time_second", (with_unit(r"(?:Total|Cumulative) ?Time", unit_required=True),), "time",
           required=True),
    Column("test_time_second", (r"(?:Total|Cumulative) ?Time", r"总时间"), kind="duration", required=True),
    Column("current_ampere", (with_unit("Current"), with_unit("电流")), "current", unit="A", required=True),
    Column("voltage_volt", (with_unit("Voltage"), with_unit("电压")), "voltage", unit="V", required=True),
    Column("_state", (r"Step ?Type", r"Status", r"工步类型"), kind="str", required=True),
    Column("record_index", (r"Data ?Point", r"Record ?(?:ID|Index)", r"数据序号"), kind="int"),
    Column("cycle_count", (r"Cycle ?(?:Index|ID)", r"循环号"), kind="int"),
    Column("step_id", (r"Step ?(?:Index|ID)", r"Steps", r"工步号"), kind="int"),
    Column("step_count", (r"Step ?Number",), kind="int"),
    Column("step_time_second", (with_unit(r"(?:Step )?Time", unit_required=True),), "time"),
    Column("step_time_second", (r"Step ?Time", r"Time", r"时间"), kind="duration"),
    Column("step_cumulative_capacity_ah", (with_unit("Capacity"), with_unit("容量")), "capacity", unit="Ah"),
    Column("step_cumulative_energy_wh", (with_unit("Energy"), with_unit("能量")), "energy", unit="Wh"),
    Column("step_charging_capacity_ah", (with_unit(r"Chg\. ?Cap\.?"),), "capacity", unit="Ah"),
    Column("step_discharging_capacity_ah", (with_unit(r"DChg\. ?Cap\.?"),), "capacity", unit="Ah"),
    Column("_datetime", (r"Date", r"Real ?time", r"Absolute Time", r"系统时间"), kind="datetime"),
    Column("power_watt", (with_unit("Power"), with_unit("功率")), "power", unit="W"),
    Column("temperature_t1_celsius", (with_unit("T1"), with_unit("Temperature"), with_unit("温度")), "temperature"),
    Column("temperature_t2_celsius", (with_unit("T2"),), "temperature"),
)

NEWARE_RECORD = Layout(
    name="neware_csv", vendor="Neware BTS",
    description="Neware flat record export (CSV, and the 'record' sheet of the XLSX workbook)",
    columns=_RECORD_COLUMNS, sign=NEWARE_STATES, delimiters=(",", "\t", ";"),
    datetime_formats=DATETIME_FORMATS, min_score=0.4, priority=1,
    fixup=lambda cols, meta: _record_fixup(cols, meta), fixup_uses_clock=False,
)

NEWARE_REGULAR = dataclasses.replace(
    NEWARE_RECORD, name="neware_regular_csv",
    description="Neware hierarchical 'regular' export (cycle / step / record header rows)",
    columns=tuple(dataclasses.replace(c, required=False) if c.target == "_state" else c for c in _RECORD_COLUMNS),
    magic=(r"^,,(?:Data ?Point|Record ?(?:ID|Index)),",), delimiters=(",",), line_filter=r"^,,", line_skip=r"^,?\d+,",
    header_prefix=",,", min_score=0.3, priority=2,
    fixup=lambda cols, meta: _regular_fixup(cols, meta),
)

LAYOUTS = (NEWARE_RECORD, NEWARE_REGULAR)

#: Neware step-type spelling (normalised: upper case, ``_``/``-`` -> space) -> canonical step type.
_STEP_TYPES = (
    (r"REST|PAUSE|搁置|静置", "REST"),
    (r"CCCV D ?CHG|CC CV D ?CHG|CCCV DISCHARGE|恒流恒压放电", "CCCV_DCH"),
    (r"CCCV CHG|CC CV CHG|CCCV CHARGE|恒流恒压充电", "CCCV_CHG"),
    (r"CC D ?CHG|CC DISCHARGE|恒流放电", "CC_DCH"),
    (r"CC CHG|CC CHARGE|恒流充电", "CC_CHG"),
    (r"CV D ?CHG|CV DISCHARGE|恒压放电", "CV_DCH"),
    (r"CV CHG|CV CHARGE|恒压充电", "CV_CHG"),
    (r".*D ?CHG|.*DISCHARGE|.*放电", "DCH"),
    (r".*CHG|.*CHARGE|.*充电", "CHG"),
)


def _canonical(label: str) -> str:
    norm = re.sub(r"[_\-]+", " ", str(label).strip().upper()).strip()
    return next((canon for pat, canon in _STEP_TYPES if re.fullmatch(pat, norm)), "OTHER")


def canonical_step_types(values) -> pa.DictionaryArray:
    """Canonical step types (``CC_CHG``, ``REST`` ...) of Neware ``Step Type``
    strings, dictionary-encoded (the few distinct spellings are mapped once)."""
    from ._sign import encode_text
    codes, labels = encode_text(values)
    canon = [_canonical(u) for u in labels] + ["OTHER"]
    names = list(dict.fromkeys(canon))
    lut = np.array([names.index(c) for c in canon], dtype=np.int32)
    return dictionary(lut[codes], names)


def canonical_step_type(values) -> np.ndarray:
    """Canonical step types of Neware ``Step Type`` strings, one per row (object array)."""
    enc = canonical_step_types(values)
    return np.asarray(enc.dictionary.to_pylist(), dtype=object)[enc.indices.to_numpy()]


def _add_step_type(cols: dict[str, SourceColumn]) -> None:
    state = cols.get("_state")
    if state is not None and "step_type" not in cols:
        cols["step_type"] = SourceColumn(canonical_step_types(state.values), state.header, None,
                                         Column("step_type", (), kind="str"))


def _record_fixup(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    _add_step_type(cols)


def _regular_fixup(cols: dict[str, SourceColumn], meta: RecordMetadata) -> None:
    """Give each record row the step and cycle of the rows that enclose it."""
    levels = _scan_regular(meta.source_path)
    n = len(cols["current_ampere"].values)
    if levels is None:
        meta.warn("could not read the cycle / step rows of the hierarchical export: no step or cycle numbers")
        return
    data_points, cycle, step_id, step_type = levels
    if len(cycle) == n:
        rows = np.arange(n)
    else:  # rows were dropped while reading (cut-off line ...): join on DataPoint
        rows = None
        if "record_index" in cols:
            import pandas as pd
            index = pd.Index(data_points())
            if index.is_unique:
                rows = index.get_indexer(np.asarray(cols["record_index"].values, dtype="float64"))
        if rows is None:
            meta.warn(f"{len(cycle)} record rows found by the step scan but {n} read and no unique DataPoint: "
                      "step and cycle numbers not assigned")
            return
        if (rows < 0).any():
            meta.warn(f"{int((rows < 0).sum())} record rows have a DataPoint not seen while scanning the "
                      "step rows: their step and cycle are unknown")
    ok = rows >= 0
    safe = np.where(ok, rows, 0)

    def take(arr, fill):
        out = arr[safe].copy()
        out[~ok] = fill
        return out

    cols["cycle_count"] = SourceColumn(take(cycle, np.nan), "Cycle Index (cycle rows)", None,
                                       Column("cycle_count", (), kind="int"))
    cols["step_id"] = SourceColumn(take(step_id, np.nan), "Step Index (step rows)", None,
                                   Column("step_id", (), kind="int"))
    cols["_state"] = SourceColumn(take(step_type, None), "Step Type (step rows)", None,
                                  Column("_state", (), kind="str"))
    _add_step_type(cols)
    meta.conversions.append("step_id, cycle_count and Step Type taken from the enclosing step / cycle rows")


def _num(x: str) -> float:
    try:
        return float(x)
    except ValueError:
        return np.nan


def _scan_regular(path: str):
    """Walk a hierarchical Neware export.

    Returns ``(data_points, cycle, step_id, step_type)`` per record row in
    file order (``data_points`` is a callable, parsed only when needed), or
    None when the three header rows are not there.  Line kinds are found on
    the raw bytes with numpy; only the few cycle / step rows are split in
    Python.
    """
    with open(path, "rb") as fh:
        data = fh.read()
    buf = np.frombuffer(data, dtype=np.uint8)
    starts = np.concatenate(([0], np.flatnonzero(buf == 10) + 1))
    starts = starts[starts < len(data)]
    if len(starts) < 4:
        return None
    first = buf[starts]
    second = buf[np.minimum(starts + 1, len(data) - 1)]
    comma = ord(",")
    is_rec = (first == comma) & (second == comma)
    is_step = (first == comma) & ~is_rec
    is_cycle = (first >= ord("0")) & (first <= ord("9"))

    def line(k: int) -> str:
        end = data.find(b"\n", starts[k])
        return data[starts[k]: end if end >= 0 else None].decode("latin-1").rstrip("\r")

    heads = [line(k) for k in range(3)]
    if not heads[1].startswith(",") or not heads[2].startswith(",,"):
        return None
    is_rec[:3] = is_step[:3] = is_cycle[:3] = False
    n_cycle = len(heads[0].split(","))
    step_hdr = [h.strip() for h in heads[1].split(",")]
    i_sid = next((i for i, h in enumerate(step_hdr) if re.fullmatch(r"Step ?(?:Index|ID)", h, re.I)), None)
    i_typ = next((i for i, h in enumerate(step_hdr) if re.fullmatch(r"Step ?Type", h, re.I)), None)
    if i_sid is None or i_typ is None:
        return None
    need = max(i_sid, i_typ)
    nlines = len(starts)
    cyc_val = np.full(nlines, np.nan)
    sid_val = np.full(nlines, np.nan)
    typ_val = np.full(nlines, None, dtype=object)
    has_step = np.zeros(nlines, dtype=bool)
    for k in np.flatnonzero(is_step | is_cycle):
        f = line(int(k)).split(",")
        if is_cycle[k]:
            cyc_val[k] = _num(f[0])
            f = [""] + f[n_cycle:]  # the cycle's first step row is appended to the cycle row
        if len(f) > need:
            sid_val[k], typ_val[k], has_step[k] = _num(f[i_sid]), f[i_typ].strip(), True
    pos = np.arange(nlines)
    last_cycle = np.maximum.accumulate(np.where(is_cycle, pos, -1))
    last_step = np.maximum.accumulate(np.where(has_step, pos, -1))
    rec = np.flatnonzero(is_rec)
    lc, ls = last_cycle[rec], last_step[rec]
    cycle = np.where(lc >= 0, cyc_val[np.maximum(lc, 0)], np.nan)
    step_id = np.where(ls >= 0, sid_val[np.maximum(ls, 0)], np.nan)
    step_type = np.where(ls >= 0, typ_val[np.maximum(ls, 0)], None)

    def data_points() -> np.ndarray:
        return np.array([_num(line(int(k))[2:].split(",", 1)[0]) for k in rec], dtype="float64")

    return data_points, cycle, step_id, step_type


def read_neware_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a Neware CSV export (flat record export or the hierarchical
    'regular' export, detected from content).

    Parameters
    ----------
    path
        File to read.
    tz
        IANA zone of the naive ``Date`` wall-clock column.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._detect import read_layouts
    return read_layouts(path, (NEWARE_RECORD, NEWARE_REGULAR), tz=tz, sign=sign)
