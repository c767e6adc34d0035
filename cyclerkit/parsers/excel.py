"""Excel workbooks (read with python-calamine).

* Arbin: ``Global_Info`` plus ``Channel_<n>[_<k>]`` sheets (``Channel_11_1``,
  ``Channel_1-002``, ``Channel-6_1``).  Sheets of one channel are parts of one
  record and are joined; sheets of *different* channels are never merged
  silently: choose one with ``sheet=`` (a sheet name or channel number).
* Neware: the ``record`` sheet (layout :data:`cyclerkit.parsers.neware.NEWARE_RECORD`).
* Plain ``Time / Current / Voltage`` sheets (layout
  :data:`cyclerkit.parsers.plain.PLAIN`, current sign inferred from the
  voltage response): the one sheet that has such a header, or ``sheet=``.

A damaged workbook (a flipped byte in the zip) is a :class:`ParseError`
naming the file and the sheet, never a calamine exception.

Each data sheet's header row is mapped with the same declarative layouts as
the CSV exports.
"""
from __future__ import annotations

import dataclasses
import datetime as _dt
import re
from pathlib import Path

import numpy as np
import pandas as pd

from ..errors import ParseError
from ..schema import RecordMetadata
from ._layout import Layout
from ._record import SourceColumn, build_record

_CHANNEL_SHEET = re.compile(r"^Channel[_\- ]?(\d+)(?:[_\-](\d+))?$", re.IGNORECASE)


def _workbook(path: Path):
    import python_calamine as pc
    try:
        return pc.CalamineWorkbook.from_path(str(path))
    except Exception as exc:  # calamine raises its own error types
        raise ParseError(str(path), f"cannot open workbook: {exc}") from exc


def _rows(path: Path, wb, name: str) -> list[list]:
    try:
        return wb.get_sheet_by_name(name).to_python(skip_empty_area=False)
    except Exception as exc:  # calamine: damaged zip member, bad XML, ...
        raise ParseError(str(path), f"sheet '{name}' cannot be read (damaged workbook?): {exc}") from exc


def read_xlsx(path: str | Path, *, tz: str = "UTC", sheet: str | None = None, sign: str | None = None,
              ) -> tuple[pd.DataFrame, RecordMetadata]:
    """Read an Arbin, Neware or plain Time/Current/Voltage workbook; returns
    ``(DataFrame, RecordMetadata)``."""
    from . import arbin, neware, plain
    path = Path(path)
    wb = _workbook(path)
    try:
        names = list(wb.sheet_names)
    except Exception as exc:
        raise ParseError(str(path), f"cannot list the sheets of the workbook: {exc}") from exc
    channels: dict[str, list[str]] = {}
    for n in names:
        m = _CHANNEL_SHEET.match(n.strip())
        if m:
            channels.setdefault(m.group(1), []).append(n)
    if channels:
        if sheet is not None:
            key = str(sheet)
            chosen = channels.get(key) or [n for n in names if n == key]
            if not chosen:
                raise ParseError(str(path), f"no sheet or channel {sheet!r}; channel sheets: "
                                 f"{[s for v in channels.values() for s in v]}")
        elif len(channels) > 1:
            raise ParseError(str(path), f"workbook holds {len(channels)} channels "
                             f"({', '.join('Channel ' + c for c in channels)}): they are different cells and are "
                             "not merged; choose one with --sheet CHANNEL_NUMBER or a sheet name")
        else:
            chosen = next(iter(channels.values()))
        layouts = (arbin.ARBIN_CSV, arbin.ARBIN_DB_CSV)
        df, meta = _read_sheets(path, wb, chosen, layouts, "arbin_xlsx", tz, sign=sign)
        if "Global_Info" in names:
            _arbin_global_info(_rows(path, wb, "Global_Info"), meta)
        return df, meta
    record_sheet = next((n for n in names if n.strip().lower() == "record"), None)
    neware_layout = getattr(neware, "NEWARE_RECORD", None)
    if record_sheet is not None and neware_layout is not None:
        return _read_sheets(path, wb, [record_sheet], (neware_layout,), "neware_xlsx", tz, sign=sign)
    if sheet is not None:
        if str(sheet) not in names:
            raise ParseError(str(path), f"no sheet {sheet!r}; sheets: {names}")
        return _read_sheets(path, wb, [str(sheet)], (plain.PLAIN,), "plain_xlsx", tz, sign=sign)
    plain_sheets = [n for n in names if _header_row(_rows(path, wb, n), (plain.PLAIN,)) is not None]
    if len(plain_sheets) == 1:
        return _read_sheets(path, wb, plain_sheets, (plain.PLAIN,), "plain_xlsx", tz, sign=sign)
    if len(plain_sheets) > 1:
        raise ParseError(str(path), f"sheets {plain_sheets} each hold a Time / Current / Voltage table: choose one "
                         "with --sheet NAME")
    raise ParseError(str(path), f"workbook with sheets {names}: no Arbin 'Channel_*' sheet, no Neware 'record' "
                     "sheet and no sheet with Time, Current and Voltage columns; for another layout use the generic "
                     "reader with --map")


def _arbin_global_info(rows: list[list], meta: RecordMetadata) -> None:
    for i, row in enumerate(rows[:-1]):
        if row and str(row[0]).strip().lower() == "channel":
            keys = [str(k).strip() for k in row]
            vals = rows[i + 1]
            info = {k: v for k, v in zip(keys, vals) if k}
            if info.get("Software Version"):
                meta.software_version = str(info["Software Version"])
            if info.get("Schedule File Name"):
                meta.extra["schedule"] = str(info["Schedule File Name"])
            if info.get("Schedule Version"):
                meta.extra["schedule_version"] = str(info["Schedule Version"])
            if info.get("Item ID"):
                meta.cell_id = str(info["Item ID"])
            break


def _header_row(rows: list[list], layouts: tuple[Layout, ...]):
    """``(row index, (score, layout, headers))`` of the best header row, or None."""
    hdr_idx, best = None, None
    for i, row in enumerate(rows[:30]):
        headers = [str(c).strip() for c in row]
        for lay in layouts:
            s = lay.score(headers)
            if s >= lay.min_score and (best is None or s > best[0]):
                best, hdr_idx = (s, lay, headers), i
    return None if best is None else (hdr_idx, best)


def _read_sheets(path: Path, wb, sheets: list[str], layouts: tuple[Layout, ...], fmt: str, tz: str,
                 sign: str | None = None):
    frames = []
    meta = None
    for name in sheets:
        rows = _rows(path, wb, name)
        if not rows:
            continue
        found = _header_row(rows, layouts)
        hdr_idx, best = found if found is not None else (None, None)
        if best is None:
            raise ParseError(str(path), f"sheet '{name}': no header row matching {[l.name for l in layouts]} "
                             "(expected e.g. Test_Time(s), Current(A), Voltage(V))")
        _, layout, headers = best
        body = rows[hdr_idx + 1:]
        m = RecordMetadata(source_path=str(path), format=fmt)
        m.extra["sheet"] = name
        mapping = layout.match_header(headers)
        cols: dict[str, SourceColumn] = {}
        for target, (idx, unit, spec) in mapping.items():
            raw = [r[idx] if idx < len(r) else None for r in body]
            if spec.kind in ("float", "int", "epoch", "excel"):
                values = pd.to_numeric(pd.Series(raw, dtype=object).replace("", None), errors="coerce")
                values = values.to_numpy(dtype="float64", na_value=np.nan)
            elif spec.kind == "datetime" and any(isinstance(v, (_dt.datetime, _dt.date)) for v in raw[:5]):
                values = np.array([v.strftime("%Y-%m-%d %H:%M:%S.%f") if isinstance(v, _dt.datetime) else
                                   (v.strftime("%Y-%m-%d 00:00:00.000000") if isinstance(v, _dt.date) else v)
                                   for v in raw], dtype=object)
                layout = dataclasses.replace(layout, datetime_formats=("%Y-%m-%d %H:%M:%S.%f",)
                                             + layout.datetime_formats)
            elif spec.kind == "datetime" and all(isinstance(v, float) for v in raw[:5] if v != ""):
                values = np.asarray(pd.to_numeric(pd.Series(raw), errors="coerce"), dtype="float64")
                spec = dataclasses.replace(spec, kind="excel")
            else:
                values = np.array([None if v == "" else str(v) for v in raw], dtype=object)
            cols[target] = SourceColumn(values, headers[idx], unit, spec)
        if layout.fixup is not None:
            layout.fixup(cols, m)
        df = build_record(cols, layout, m, tz=tz, first_line=hdr_idx + 2, sign=sign)
        m.extra["header_row"] = hdr_idx + 1
        frames.append(df)
        if meta is None:
            meta = m
        else:
            meta.warnings.extend(w for w in m.warnings if w not in meta.warnings)
    if not frames:
        raise ParseError(str(path), f"sheets {sheets} are empty")
    df = frames[0] if len(frames) == 1 else pd.concat(frames, ignore_index=True)
    if len(frames) > 1:
        meta.conversions.append(f"sheets {sheets} of one channel joined in order")
        meta.extra["sheet"] = sheets
    m = _CHANNEL_SHEET.match(sheets[0])
    if m:
        meta.channel = m.group(1)
    return df, meta
