"""Battery Data Format (BDF) files: ``.bdf.csv`` with preferred labels
(``Test Time / s``) or machine names (``test_time_second``), and BDF Parquet
(read by :mod:`cyclerkit.parsers.parquet`).  Writing: see
:mod:`cyclerkit.parsers.writers`."""
from __future__ import annotations

from ..schema import BDF_SYNONYMS, COLUMNS, PREFERRED_LABELS
from ._layout import Column, Layout

_QUANTITY = {"second": "time", "volt": "voltage", "ampere": "current", "ah": "capacity", "wh": "energy",
             "watt": "power", "ohm": "resistance", "celsius": "temperature"}
_UNITS = {"time": "s", "voltage": "V", "current": "A", "capacity": "Ah", "energy": "Wh", "power": "W",
          "resistance": "ohm", "temperature": "degC"}


def _columns() -> tuple[Column, ...]:
    import re
    cols = []
    aliases: dict[str, list[str]] = {}
    for old, new in BDF_SYNONYMS.items():
        aliases.setdefault(new, []).append(old)
    for name, dtype in COLUMNS.items():
        label = PREFERRED_LABELS.get(name, name)
        q = next((v for k, v in _QUANTITY.items() if name.endswith("_" + k)), None)
        kind = "int" if dtype == "int64" else "str" if dtype == "category" else "float"
        patterns = (re.escape(name), re.escape(label)) + tuple(re.escape(a) for a in aliases.get(name, ()))
        cols.append(Column(name, patterns, q, unit=_UNITS.get(q) if q else None,
                           kind=kind, required=name in ("test_time_second", "voltage_volt", "current_ampere")))
    return tuple(cols)


def _synonyms(cols, meta) -> None:
    """Say which deprecated BDF names were read as their current names."""
    for target, sc in cols.items():
        if sc.header in BDF_SYNONYMS:
            meta.conversions.append(f"'{sc.header}' (an older BDF name) read as {target}")


BDF_CSV = Layout(
    name="bdf_csv", vendor="Battery Data Format",
    description="BDF CSV (preferred labels 'Test Time / s' or machine names 'test_time_second')",
    columns=_columns(), delimiters=(",", "\t", ";"), min_score=0.05, priority=5, fixup=_synonyms,
)

LAYOUTS = (BDF_CSV,)


def read_bdf_csv(path, *, tz: str = "UTC", sign: str | None = None):
    """Read a BDF CSV file; returns ``(DataFrame, RecordMetadata)``."""
    from ._detect import read_layouts
    return read_layouts(path, (BDF_CSV,), tz=tz, sign=sign)
