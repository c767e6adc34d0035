"""Generic delimited text (or a workbook sheet) with a user column map.

The map names the source header of each quantity, with its unit either in
the header (``I [mA]``, ``Current(mA)``, ``U/V``) or after a colon::

    cyclerkit info run.csv --map time=t_h:h,current=I_mA:mA,voltage=U

or in a small TOML file (``--map columns.toml``)::

    [columns]
    time = "Time"               # seconds unless a unit is given
    current = "-Current"        # leading '-': the source is positive on discharge
    voltage = "Voltage"
    temperature = "T_cell:degC"
    [options]
    delimiter = ","             # default: sniffed
    datetime_format = "%Y-%m-%d %H:%M:%S"

Keys: ``time``, ``voltage``, ``current``, ``temperature``,
``ambient_temperature``, ``step``, ``cycle``, ``datetime``, ``power``,
``capacity``, or any canonical BDF name.
"""
from __future__ import annotations

import re
from pathlib import Path

from ..errors import ConfigError, ParseError
from ._layout import Column, Layout, with_unit

#: Map key -> (canonical target, quantity, kind)
KEYS = {
    "time": ("test_time_second", "time", "float"),
    "voltage": ("voltage_volt", "voltage", "float"),
    "current": ("current_ampere", "current", "float"),
    "temperature": ("surface_temperature_celsius", "temperature", "float"),
    "ambient_temperature": ("ambient_temperature_celsius", "temperature", "float"),
    "step": ("step_id", None, "int"),
    "cycle": ("cycle_count", None, "int"),
    "datetime": ("_datetime", None, "datetime"),
    "power": ("power_watt", "power", "float"),
    "capacity": ("net_capacity_ah", "capacity", "float"),
    "state": ("_state", None, "str"),
}


def parse_map(spec: str | dict | Path) -> tuple[dict[str, str], dict]:
    """Parse ``--map`` (``key=header[:unit],...`` or a TOML path) into
    ``({key: header[:unit]}, options)``."""
    if isinstance(spec, dict):
        return dict(spec), {}
    text = str(spec)
    if text.endswith(".toml") or Path(text).is_file():
        try:
            import tomllib
        except ModuleNotFoundError:  # Python 3.10
            import tomli as tomllib
        try:
            data = tomllib.loads(Path(text).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise ConfigError(f"{text}: cannot read column map: {exc}") from exc
        cols = data.get("columns")
        if not isinstance(cols, dict):
            raise ConfigError(f"{text}: needs a [columns] table (e.g. time = \"Time\")")
        return {str(k): str(v) for k, v in cols.items()}, dict(data.get("options", {}))
    out = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        if "=" not in item:
            raise ConfigError(f"--map item {item!r}: expected key=header (e.g. current=I_mA:mA)")
        k, v = item.split("=", 1)
        out[k.strip()] = v.strip()
    return out, {}


def build_layout(column_map: dict[str, str], options: dict | None = None) -> Layout:
    """A one-off :class:`Layout` from a user column map."""
    options = options or {}
    cols = []
    positive = "charge"
    for key, value in column_map.items():
        if key in KEYS:
            target, quantity, kind = KEYS[key]
        elif re.fullmatch(r"[a-z0-9_]+", key):
            from ..schema import COLUMNS
            if key not in COLUMNS:
                raise ConfigError(f"--map key {key!r}: not one of {sorted(KEYS)} nor a BDF column name")
            target, kind = key, "int" if COLUMNS[key] == "int64" else "float"
            quantity = next((q for suffix, q in (("_second", "time"), ("_volt", "voltage"), ("_ampere", "current"),
                                                 ("_ah", "capacity"), ("_wh", "energy"), ("_watt", "power"),
                                                 ("_ohm", "resistance"), ("_celsius", "temperature"))
                             if key.endswith(suffix)), None)
        else:
            raise ConfigError(f"--map key {key!r}: not one of {sorted(KEYS)}")
        header, unit = value, None
        if header.startswith("-"):
            if target != "current_ampere":
                raise ConfigError(f"--map {key}: a leading '-' (sign flip) is only allowed for current")
            positive, header = "discharge", header[1:]
        if ":" in header and not re.search(r"\d:\d", header):
            header, unit = header.rsplit(":", 1)
        pattern = re.escape(header.strip())
        pats = (pattern,) if unit or quantity is None else (pattern, with_unit(pattern))
        cols.append(Column(target, pats, quantity, unit=unit, kind=kind,
                           required=target in ("test_time_second", "voltage_volt", "current_ampere", "_datetime")))
    have = {c.target for c in cols}
    for need in ("voltage_volt", "current_ampere"):
        if need not in have:
            raise ConfigError(f"--map must name the {need.split('_')[0]} column (e.g. {need.split('_')[0]}=HEADER)")
    if "test_time_second" not in have and "_datetime" not in have:
        raise ConfigError("--map must name the time column (time=HEADER[:unit]) or a datetime column")
    delims = (options["delimiter"],) if "delimiter" in options else (",", "\t", ";", "|")
    fmts = (options["datetime_format"],) if "datetime_format" in options else (
        "%Y-%m-%d %H:%M:%S", "%Y-%m-%d %H:%M:%S.%f", "%m/%d/%Y %H:%M:%S", "%d.%m.%Y %H:%M:%S")
    return Layout(name="generic_csv", vendor="generic", columns=tuple(cols), delimiters=delims,
                  current_positive=positive, datetime_formats=fmts, min_score=0.01,
                  description="user column map")


def read_generic_csv(path, column_map, *, tz: str = "UTC", sheet: str | None = None, sign: str | None = None):
    """Read delimited text or an XLSX sheet with a user column map.

    Returns
    -------
    (pandas.DataFrame, RecordMetadata)
    """
    from ._head import read_head
    from ._text import read_delimited
    path = Path(path)
    if not path.exists():
        raise ParseError(str(path), "no such file")
    cmap, options = parse_map(column_map) if not isinstance(column_map, dict) else (column_map, {})
    if not cmap:
        raise ConfigError("generic_csv needs a column map (--map time=...,current=...,voltage=...)")
    layout = build_layout(cmap, options)
    head = read_head(path)
    if head.raw.startswith(b"PK\x03\x04"):
        from .excel import _read_sheets, _workbook
        wb = _workbook(path)
        names = list(wb.sheet_names)
        chosen = sheet or options.get("sheet") or names[0]
        if chosen not in names:
            raise ParseError(str(path), f"no sheet {chosen!r}; sheets: {names}")
        return _read_sheets(path, wb, [chosen], (layout,), "generic_xlsx", tz, sign=sign)
    return read_delimited(path, layout, tz=tz, head=head, sign=sign)
