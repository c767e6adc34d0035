"""MATLAB ``.mat`` files (v5) holding a struct of measurement vectors.

Examples in the wild: the Panasonic 18650PF data (Kollmeyer, one struct
``meas`` with ``Time``, ``Voltage``, ``Current``, ``Ah``,
``Battery_Temp_degC``, ``TimeStamp`` ...) and the LG M50 pulse data
(Widanage: ``LGM50_5Ah_Pulse.T25.SoC5.Cell1.data`` with Digatron/BaSyTec
fields ``ProgTime``, ``Voltage``, ``Current``, ``Step``, ``Status`` ...).

A *record* is a struct whose fields include equal-length time, voltage and
current vectors.  Files with several records (cells, temperatures, SOCs)
need ``record=``: a ``/``-separated selector whose parts must all appear in
the record's path, e.g. ``"T25/Cell1"`` takes the nine ``SoC*`` pulses of
cell 1 at 25 degC and joins them in time order, or a glob
(``"T25/SoC*/Cell1"``, ``fnmatch`` rules) matched against the whole path.
:func:`list_mat_records` lists them with rows and duration.  The field
names are mapped by the declarative :data:`MAT_FIELDS` layout, like a text
header.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from ..schema import RecordMetadata
from ._layout import Column, Layout, StateSign
from ._record import SourceColumn, build_record

MAT_FIELDS = Layout(
    name="matlab", vendor="MATLAB struct",
    description="MATLAB .mat struct of measurement vectors",
    columns=(
        Column("test_time_second", ("ProgTime", "Time", "time", "timeVec", "Test_Time", "TestTime", "t",
                                    "Time_s", "time_s"), "time", unit="s", required=True),
        Column("voltage_volt", ("Voltage", "voltage", "volVec", "V", "Voltage_V", "Ecell", "Ewe"), "voltage",
               unit="V", required=True),
        Column("current_ampere", ("Current", "current", "currVec", "I", "Current_A"), "current", unit="A",
               required=True),
        Column("_datetime", ("TimeStamp", "Timestamp", "DateTime", "Date_Time"), kind="datetime"),
        Column("_state", ("Status", "State", "Mode"), kind="str"),
        Column("step_id", ("Step", "Step_Index", "Ns"), kind="int"),
        Column("cycle_count", ("Cycle", "Cycle_Index"), kind="int"),
        Column("step_time_second", ("StepTime", "Step_Time"), "time", unit="s"),
        Column("net_capacity_ah", ("Ah",), "capacity", unit="Ah"),
        Column("step_net_capacity_ah", ("AhAccu",), "capacity", unit="Ah"),
        Column("power_watt", ("Power", "Watt", "powVec"), "power", unit="W"),
        Column("surface_temperature_celsius", ("Battery_Temp_degC", "cellTemp_mid", "Temperature",
                                               "Cell_Temp"), "temperature", unit="degC"),
        Column("temperature_t1_celsius", ("LogTemp001", "cellTemp_pos", "T1"), "temperature", unit="degC"),
        Column("temperature_t2_celsius", ("LogTemp002", "cellTemp_neg", "T2"), "temperature", unit="degC"),
        Column("ambient_temperature_celsius", ("Chamber_Temp_degC", "Chamber_Temp", "Ambient_Temp"),
               "temperature", unit="degC"),
    ),
    sign=StateSign(charge=("C",), discharge=("D",), rest=("P", "R", "O", "S")),
    datetime_formats=("%m/%d/%Y %I:%M:%S %p", "%m/%d/%Y %H:%M:%S", "%Y-%m-%d %H:%M:%S", "%d-%b-%Y %H:%M:%S"),
    min_score=0.1,
)


def _natural_key(s: str):
    return [int(t) if t.isdigit() else t.lower() for t in re.split(r"(\d+)", s)]


def _is_record(node: dict) -> bool:
    names = list(node.keys())
    found = MAT_FIELDS.match_header(names)
    return all(t in found for t in ("test_time_second", "voltage_volt", "current_ampere"))



def _records(path: Path):
    """The loaded file and its records; a ParseError naming the top-level variables where none
    holds time, voltage and current vectors."""
    tree = _load(path)
    records = list_records(tree)
    if not records:
        top = [k for k in tree if not k.startswith("__")]
        raise ParseError(str(path), f"no struct with time, voltage and current vectors found (top-level "
                         f"variables: {top}); expected fields like Time/ProgTime, Voltage, Current")
    return tree, records

def list_records(tree: dict, prefix: str = "") -> list[str]:
    """Paths (``a/b/c``) of every record struct in a loaded .mat tree."""
    out: list[str] = []
    for key, val in tree.items():
        if key.startswith("__"):
            continue
        path = f"{prefix}/{key}" if prefix else key
        if isinstance(val, dict):
            if _is_record(val):
                out.append(path)
            else:
                out.extend(list_records(val, path))
    return sorted(out, key=_natural_key)


def _get(tree: dict, path: str) -> dict:
    node = tree
    for part in path.split("/"):
        node = node[part]
    return node


def _load(path: Path) -> dict:
    import scipy.io as sio
    try:
        return sio.loadmat(path, simplify_cells=True)
    except NotImplementedError as exc:  # v7.3 (HDF5)
        raise ParseError(str(path), "MATLAB v7.3 (HDF5) file: not supported; re-save with save(..., '-v7')") from exc
    except Exception as exc:  # scipy raises many types on corrupt files
        raise ParseError(str(path), f"cannot read MATLAB file: {exc}") from exc


def select_records(records: list[str], record: str) -> list[str]:
    """Records named by *record*: a glob (``*``, ``?``, ``[``) matching a run of
    the path's ``/``-parts, else a selector whose ``/``-parts must all appear."""
    import fnmatch
    if any(ch in record for ch in "*?["):
        pattern = record.strip("/")

        def hit(r: str) -> bool:
            # the pattern names a run of the path's parts: 'T25/*' for 'Pulse/T25/SoC1/Cell1/data'
            parts = r.split("/")
            return any(fnmatch.fnmatchcase("/".join(parts[a:b]), pattern)
                       for a in range(len(parts)) for b in range(a + 1, len(parts) + 1))
        return [r for r in records if hit(r)]
    parts = [p for p in record.strip("/").split("/") if p]
    return [r for r in records if all(p in r.split("/") for p in parts)]


def list_mat_records(path: str | Path) -> list[dict]:
    """Every record of a MATLAB file: ``name``, ``rows``, ``start_s`` and
    ``duration_s`` (from its time vector), in natural order."""
    path = Path(path)
    tree = _load(path)
    out = []
    for name in list_records(tree):
        node = _get(tree, name)
        fields = list(node.keys())
        mapping = MAT_FIELDS.match_header(fields)
        t = np.asarray(node[fields[mapping["test_time_second"][0]]], dtype="float64").ravel()
        fin = t[np.isfinite(t)]
        out.append({"name": name, "rows": int(t.size), "start_s": float(fin[0]) if fin.size else None,
                    "duration_s": float(fin.max() - fin.min()) if fin.size else 0.0})
    return out


def iter_mat_records(path: str | Path, record: str | None = None, *, sign: str | None = None):
    """Yield ``(name, DataFrame, RecordMetadata)`` for every record of a
    MATLAB file (or those *record* selects), loading the file once.

    Raises
    ------
    ParseError
        No record in the file, or none matches *record*.
    """
    path = Path(path)
    tree, records = _records(path)
    chosen = select_records(records, record) if record else records
    if not chosen:
        raise ParseError(str(path), f"no record matches {record!r}; records: {_summary(records)}")
    for r in chosen:
        df, meta = _read_record(path, _get(tree, r), r, sign=sign)
        meta.extra["record"] = r
        yield r, df, meta


def read_mat(path: str | Path, *, record: str | None = None, sign: str | None = None
             ) -> tuple[pd.DataFrame, RecordMetadata]:
    """Read a MATLAB struct of measurement vectors.

    Parameters
    ----------
    path
        ``.mat`` file (v5/v7).
    record
        Selector for files with several records, e.g. ``"T25/Cell1"``
        (every part must appear in the record path; matching records are
        joined in time order).  Not needed when the file has one record.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    path = Path(path)
    tree, records = _records(path)
    chosen = records
    if record:
        chosen = select_records(records, record)
        if not chosen:
            raise ParseError(str(path), f"no record matches {record!r}; records: {_summary(records)}")
    elif len(records) > 1:
        raise ParseError(str(path), f"holds {len(records)} records; choose one with --record (e.g. "
                         f"{_example_selector(records)!r}); records: {_summary(records)}")
    frames = []
    metas = []
    for r in chosen:
        df, meta = _read_record(path, _get(tree, r), r, sign=sign)
        frames.append(df)
        metas.append(meta)
    meta = metas[0]
    if len(frames) > 1:
        df = _join(frames, meta)
        meta.extra["records"] = chosen
    else:
        df = frames[0]
    meta.extra["record"] = record or chosen[0]
    return df, meta


def _summary(records: list[str]) -> str:
    if len(records) <= 6:
        return ", ".join(records)
    return ", ".join(records[:4]) + f", ... ({len(records)} in all) ..., {records[-1]}"


def _example_selector(records: list[str]) -> str:
    parts = records[0].split("/")
    # drop the part that varies fastest (e.g. SoC) so the selector joins a sequence
    return "/".join(p for i, p in enumerate(parts[:-1]) if i != len(parts) - 3 or len(parts) < 4) or records[0]


def _read_record(path: Path, node: dict, name: str, sign: str | None = None) -> tuple[pd.DataFrame, RecordMetadata]:
    meta = RecordMetadata(source_path=str(path), format="matlab")
    fields = list(node.keys())
    mapping = MAT_FIELDS.match_header(fields)
    n = int(np.size(node[fields[mapping["test_time_second"][0]]]))
    cols: dict[str, SourceColumn] = {}
    for target, (idx, unit, spec) in mapping.items():
        key = fields[idx]
        val = node[key]
        if spec.kind == "str" and isinstance(val, str) and len(val) == n:
            arr = np.array(list(val), dtype=object)  # one status character per sample
        else:
            arr = np.asarray(val)
            if arr.ndim == 0 or arr.size != n:
                meta.warn(f"record {name}: field '{key}' has {arr.size} values, not {n}: ignored")
                continue
            arr = arr.ravel()
            if spec.kind in ("float", "int"):
                arr = arr.astype("float64")
            else:
                arr = arr.astype(object)
        cols[target] = SourceColumn(arr, key, unit, spec)
    meta.extra["mat_record"] = name
    df = build_record(cols, MAT_FIELDS, meta, first_line=1, sign=sign)
    meta.extra["row_index_is_sample"] = True
    return df, meta


def _join(frames: list[pd.DataFrame], meta: RecordMetadata) -> pd.DataFrame:
    """Join records in time order; restart-at-zero clocks are offset so the
    joined time keeps increasing."""
    frames = sorted(frames, key=lambda d: float(d["test_time_second"].iloc[0]))
    out = []
    offset = 0.0
    last_end = -np.inf
    step_offset = 0
    for d in frames:
        d = d.copy()
        t = d["test_time_second"].to_numpy()
        if t[0] + offset <= last_end:
            offset = last_end - t[0] + 1.0
            meta.warn("records restart their clock: joined with 1 s gaps")
        d["test_time_second"] = t + offset
        last_end = float(d["test_time_second"].iloc[-1])
        if "step_count" in d:
            d["step_count"] = d["step_count"] + step_offset
            step_offset = int(d["step_count"].max())
        out.append(d)
    df = pd.concat(out, ignore_index=True)
    meta.conversions.append(f"{len(frames)} records joined in time order")
    return df
