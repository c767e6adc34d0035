"""Binary formats read through well-kept optional libraries (extra
``cyclerkit[binary]``), never by hand-written binary decoding:

* Arbin ``.res`` (MS Access/Jet) through galvani's ``res2sqlite`` (needs the
  ``mdb-export`` program of mdbtools);
* BioLogic ``.mpr`` through galvani's ``MPRfile``;
* Neware ``.nda`` / ``.ndax`` through fastnda.

The columns each library returns are mapped with the same declarative
layouts as the text exports, so units, sign and checks are shared.
"""
from __future__ import annotations

import contextlib
import dataclasses
import io
import datetime as _dt
import sqlite3
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from ..schema import RecordMetadata
from ._layout import Column, Layout
from ._record import SourceColumn, build_record

_NEEDS = {
    "arbin_res": ("galvani", "Arbin .res (MS Access) files need 'pip install cyclerkit[binary]' (galvani) and the "
                  "mdbtools program (mdb-export); or export CSV/XLSX from MITS Pro"),
    "biologic_mpr": ("galvani", "BioLogic .mpr files need 'pip install cyclerkit[binary]' (galvani); or export "
                     ".mpt text from EC-Lab"),
    "neware_ndax": ("fastnda", "Neware .nda/.ndax files need 'pip install cyclerkit[binary]' (fastnda); or export "
                    "CSV/XLSX from BTSDA"),
}

#: fastnda's default column names (units in the names).
NDAX_FIELDS = Layout(
    name="neware_ndax", vendor="Neware BTS (binary, via fastnda)",
    columns=(
        Column("test_time_second", ("total_time_s",), "time", unit="s", required=True),
        Column("voltage_volt", ("voltage_V",), "voltage", unit="V", required=True),
        Column("current_ampere", ("current_mA",), "current", unit="mA", required=True),
        Column("_datetime", ("unix_time_s",), kind="epoch"),
        Column("step_time_second", ("step_time_s",), "time", unit="s"),
        Column("cycle_count", ("cycle_count",), kind="int"),
        Column("step_count", ("step_count",), kind="int"),
        Column("step_id", ("step_index",), kind="int"),
        Column("_state", ("step_type",), kind="str"),
        Column("record_index", ("index",), kind="int"),
        Column("step_cumulative_capacity_ah", ("capacity_mAh",), "capacity", unit="mAh"),
        Column("step_cumulative_energy_wh", ("energy_mWh",), "energy", unit="mWh"),
    ),
)


def _require(kind: str, path: Path):
    module, hint = _NEEDS[kind]
    try:
        return __import__(module)
    except ImportError:
        raise ParseError(str(path), f"detected {kind}: {hint}") from None


def read_optional(path: Path, kind: str, *, tz: str = "UTC", sign: str | None = None
                  ) -> tuple[pd.DataFrame, RecordMetadata]:
    if kind not in _NEEDS:
        raise ParseError(str(path), f"format {kind!r} is not readable")
    _require(kind, path)
    reader = {"arbin_res": _read_res, "biologic_mpr": _read_mpr, "neware_ndax": _read_ndax}[kind]
    try:
        return reader(path, tz, sign)
    except ParseError:
        raise
    except Exception as exc:  # third-party readers raise many types on damaged files
        raise ParseError(str(path), f"{kind}: the {_NEEDS[kind][0]} reader failed: {exc}") from exc


def _columns(frame: dict[str, np.ndarray], layout: Layout) -> dict[str, SourceColumn]:
    names = list(frame)
    cols = {}
    for target, (idx, unit, spec) in layout.match_header(names).items():
        v = np.asarray(frame[names[idx]])
        v = v.astype("float64") if spec.kind in ("float", "int", "epoch", "excel") else v.astype(object)
        cols[target] = SourceColumn(v, names[idx], unit, spec)
    return cols


def _neware_suffix(path: Path) -> str:
    """``.ndax`` (a zip) or ``.nda`` (``NEWARE`` signature), from the bytes."""
    with open(path, "rb") as fh:
        magic = fh.read(6)
    return ".ndax" if magic.startswith(b"PK") else ".nda"


def _read_ndax(path: Path, tz: str, sign: str | None = None):
    import fastnda
    suffix = _neware_suffix(path)
    if path.suffix.lower() == suffix:
        pl_df = fastnda.read(path, cycle_mode="raw")
    else:
        # detected from its bytes under another name: fastnda dispatches on the
        # suffix, so give it a link with the right one (removed afterwards)
        with tempfile.TemporaryDirectory(prefix="cyclerkit-") as tmp:
            link = Path(tmp) / ("record" + suffix)
            try:
                link.symlink_to(path.resolve())
            except OSError:
                import shutil
                shutil.copyfile(path, link)
            pl_df = fastnda.read(link, cycle_mode="raw")
    frame = {c: pl_df[c].to_numpy() for c in pl_df.columns}
    if "step_type" in frame:
        frame["step_type"] = np.asarray(pl_df["step_type"].cast(str).to_numpy(), dtype=object)
    from .neware import NEWARE_STATES
    layout = dataclasses.replace(NDAX_FIELDS, sign=NEWARE_STATES)
    meta = RecordMetadata(source_path=str(path), format="neware_ndax")
    meta.extra["reader"] = f"fastnda {getattr(fastnda, '__version__', '')}".strip()
    return build_record(_columns(frame, layout), layout, meta, tz=tz, sign=sign), meta


def _read_mpr(path: Path, tz: str, sign: str | None = None):
    from galvani import BioLogic

    from .biologic import BIOLOGIC_MPT
    mpr = BioLogic.MPRfile(str(path))
    data = mpr.data
    frame = {name: data[name] for name in data.dtype.names}
    meta = RecordMetadata(source_path=str(path), format="biologic_mpr")
    meta.extra["reader"] = "galvani"
    layout = dataclasses.replace(BIOLOGIC_MPT, name="biologic_mpr")
    cols = _columns(frame, layout)
    if layout.fixup is not None:
        layout.fixup(cols, meta)
    df = build_record(cols, layout, meta, tz=tz, sign=sign)
    start = getattr(mpr, "timestamp", None)
    if isinstance(start, _dt.datetime):
        from ._record import to_unix
        t0 = float(to_unix(pd.DatetimeIndex([start]), tz)[0])
        df["unix_time_second"] = t0 + df["test_time_second"].to_numpy()
        meta.start_time_utc = _dt.datetime.fromtimestamp(t0, tz=_dt.timezone.utc)
        meta.timezone = tz
        meta.conversions.append(f"unix_time_second = file timestamp ({tz}) + time/s")
    return df, meta


@contextlib.contextmanager
def _captured_stderr():
    """Capture what child programs (mdbtools) write to file descriptor 2, so
    a damaged file gives one clean message instead of stray lines."""
    import os
    import sys
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as buf:
        os.dup2(buf.fileno(), 2)

        def lines() -> list[str]:
            buf.seek(0)
            return [ln.strip() for ln in buf.read().decode("utf-8", "replace").splitlines() if ln.strip()][:3]
        try:
            yield lines
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)


def _read_res(path: Path, tz: str, sign: str | None = None):
    import shutil

    from galvani import res2sqlite

    from .arbin import ARBIN_DB_CSV
    if shutil.which("mdb-export") is None:
        raise ParseError(str(path), "Arbin .res needs the mdbtools program 'mdb-export' (e.g. apt install "
                         "mdbtools); or export CSV/XLSX from MITS Pro")
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "res.sqlite"
        with _captured_stderr() as captured, contextlib.redirect_stdout(io.StringIO()):
            try:
                res2sqlite.convert_arbin_to_sqlite(str(path), str(db))
            except Exception as exc:
                detail = (str(exc) or type(exc).__name__) + "; " + " / ".join(captured())
                raise ParseError(str(path), f"not a readable Arbin .res database (mdbtools: {detail.strip('; ')})"
                                 ) from None
        con = sqlite3.connect(db)
        try:
            data = pd.read_sql_query("SELECT * FROM Channel_Normal_Table ORDER BY Test_ID, Data_Point", con)
            glob = pd.read_sql_query("SELECT * FROM Global_Table", con)
        finally:
            con.close()
    if data["Test_ID"].nunique() > 1:
        raise ParseError(str(path), f"holds {data['Test_ID'].nunique()} tests (Test_ID); not merged")
    # .res DateTime is an OLE date (days since 1899-12-30) in local wall-clock time
    columns = tuple(dataclasses.replace(c, kind="excel") if c.target == "_datetime" else c
                    for c in ARBIN_DB_CSV.columns)
    layout = dataclasses.replace(ARBIN_DB_CSV, name="arbin_res", columns=columns)
    frame = {c: data[c].to_numpy() for c in data.columns}
    meta = RecordMetadata(source_path=str(path), format="arbin_res")
    meta.extra["reader"] = "galvani res2sqlite + mdbtools"
    if len(glob):
        g = glob.iloc[0]
        meta.channel = None if pd.isna(g.get("Channel_Index")) else str(g.get("Channel_Index"))
        meta.software_version = None if pd.isna(g.get("Software_Version")) else str(g.get("Software_Version"))
        meta.cell_id = None if pd.isna(g.get("Item_ID")) else str(g.get("Item_ID"))
        meta.extra["test_name"] = str(g.get("Test_Name"))
        meta.extra["schedule"] = str(g.get("Schedule_File_Name"))
    return build_record(_columns(frame, layout), layout, meta, tz=tz, sign=sign), meta
