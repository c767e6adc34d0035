"""Read a results folder for a report, whatever state it is in.

:func:`load_results` reads what ``characterise``, ``simulate``, ``procedure`` and ``schedule``
saved (parameters.json, table_<T>.csv, pulses_<T>.csv, validation.csv, summary.txt,
report_data/, stats.json, profile.parquet, procedure.json, ...) and never raises for a missing
or corrupt file: each one that could not be read is listed in :attr:`Results.missing` with the
reason, and the report is made of the rest.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd

from .._io import MANIFEST, read_manifest

#: report_data files (:mod:`cyclerkit.characterisation.report_data`) and what each draws.
REPORT_DATA = {"records": "record overviews", "steps": "step shading of the record overviews",
               "edges": "pulse marks", "ocv_points": "measured OCV points",
               "relaxations": "per-pulse relaxation panels", "spectra": "amplitude spectra",
               "validation": "validation traces"}


@dataclass
class Results:
    """What a results folder holds (None / empty where absent).

    ``missing`` lists ``(file, what it would have given, why it is not used)``.
    """

    folder: Path
    params: dict | None = None
    tables: dict[str, pd.DataFrame] = field(default_factory=dict)
    pulses: dict[str, pd.DataFrame] = field(default_factory=dict)
    validation: pd.DataFrame | None = None
    summary: str | None = None
    context: dict | None = None
    data: dict[str, pd.DataFrame] = field(default_factory=dict)
    stats: dict | None = None
    profile: pd.DataFrame | None = None
    profile_meta: dict = field(default_factory=dict)
    procedure: dict | None = None
    schedules: list[dict] = field(default_factory=list)
    missing: list[tuple[str, str, str]] = field(default_factory=list)

    @property
    def is_characterisation(self) -> bool:
        return self.params is not None or bool(self.tables)

    @property
    def is_vehicle(self) -> bool:
        return self.stats is not None or self.profile is not None or self.procedure is not None or \
            bool(self.schedules)

    def frame(self, name: str, test: str | None = None) -> pd.DataFrame | None:
        """A report_data frame, optionally only the rows of *test* (a label such as ``25C``)."""
        f = self.data.get(name)
        if f is None or test is None or "test" not in f.columns:
            return f
        sub = f[f["test"].astype(str) == test]
        return sub if len(sub) else None

    def test_context(self, label: str) -> dict:
        for t in (self.context or {}).get("tests", []) or []:
            if isinstance(t, dict) and t.get("label") == label:
                return t
        return {}


def _why(exc: BaseException) -> str:
    if isinstance(exc, FileNotFoundError):
        return "not found"
    if isinstance(exc, (json.JSONDecodeError, UnicodeDecodeError)):
        return f"not valid JSON/text ({type(exc).__name__}: {str(exc)[:120]})"
    return f"unreadable ({type(exc).__name__}: {str(exc)[:160]})"


def _json(path: Path, what: str, res: Results, *, required: bool = True) -> Any:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except Exception as exc:  # noqa: BLE001 - any damage is reported, never raised
        if required or path.exists():
            res.missing.append((path.name, what, _why(exc)))
        return None
    if not isinstance(doc, dict):
        res.missing.append((path.name, what, f"holds a JSON {type(doc).__name__}, not an object"))
        return None
    return doc


def _csv(path: Path, what: str, res: Results, need: tuple[str, ...] = ()) -> pd.DataFrame | None:
    try:
        df = pd.read_csv(path, keep_default_na=True)
    except Exception as exc:  # noqa: BLE001
        res.missing.append((path.name, what, _why(exc)))
        return None
    lack = [c for c in need if c not in df.columns]
    if lack:
        res.missing.append((path.name, what, f"lacks the column(s) {', '.join(lack)}"))
        return None
    return df


def _parquet(path: Path, what: str, res: Results) -> pd.DataFrame | None:
    try:
        return pd.read_parquet(path)
    except Exception as exc:  # noqa: BLE001
        res.missing.append((str(path.relative_to(res.folder)), what, _why(exc)))
        return None


def tlabel(temperature_C: float) -> str:
    """File-name label of a temperature (``25C``, ``-10C``, ``2p5C``), as characterise names its
    tables (:func:`cyclerkit.characterisation.analysis.tlabel`; not imported, to keep a report
    from loading the fitting libraries)."""
    r = round(temperature_C)
    return f"{r:d}C" if abs(temperature_C - r) < 0.05 else f"{temperature_C:.1f}C".replace(".", "p")


def _label(path: Path, prefix: str) -> str:
    return path.name[len(prefix):-len(".csv")]


def _characterisation(folder: Path, res: Results, written: set[str]) -> None:
    p = folder / "parameters.json"
    if p.exists() or "parameters.json" in written:
        res.params = _json(p, "the fitted model: capacity, Ea, tables", res)
        if res.params is not None and not isinstance(res.params.get("tables", []), list):
            res.missing.append(("parameters.json", "the per-temperature tables", "'tables' is not a list"))
            res.params["tables"] = []
    for path in sorted(folder.glob("table_*.csv")):
        df = _csv(path, "a parameter table", res, need=("soc",))
        if df is not None:
            res.tables[_label(path, "table_")] = df
    for path in sorted(folder.glob("pulses_*.csv")):
        df = _csv(path, "the individual RC fits", res, need=("soc",))
        if df is not None:
            res.pulses[_label(path, "pulses_")] = df
    if res.params is None and not res.tables:
        return
    for t in (res.params or {}).get("tables", []) or []:
        try:
            lab = tlabel(float(t["temperature_C"]))
        except (TypeError, ValueError, KeyError):
            continue
        for prefix, what in (("table_", "the parameter table"), ("pulses_", "the individual RC fits")):
            name = f"{prefix}{lab}.csv"
            if not (folder / name).exists():
                res.missing.append((name, f"{what} at {lab}", "not found"))
    v = folder / "validation.csv"
    if v.exists():
        res.validation = _csv(v, "validation RMSE per file", res, need=("file", "rmse_mV"))
    elif (res.params or {}).get("validation"):
        res.missing.append(("validation.csv", "validation RMSE per file", "not found (parameters.json has them)"))
    s = folder / "summary.txt"
    try:
        res.summary = s.read_text(encoding="utf-8", errors="replace")
    except OSError as exc:
        res.missing.append(("summary.txt", "the text summary and the flags", _why(exc)))
    rd = folder / "report_data"
    ctx = rd / "context.json"
    res.context = _json(ctx, "source files, their metadata and warnings, and the flags", res) \
        if rd.is_dir() or ctx.exists() else None
    if not rd.is_dir():
        res.missing.append(("report_data/", "record overviews, pulse panels, spectra and validation traces",
                            "not found (written by characterise since the reports were added; rerun it)"))
        return
    for name, what in REPORT_DATA.items():
        path = rd / f"{name}.parquet"
        if path.exists():
            df = _parquet(path, what, res)
            if df is not None:
                res.data[name] = df
        elif f"report_data/{name}.parquet" in written:
            res.missing.append((f"report_data/{name}.parquet", what, "listed in the manifest but not found"))


def _vehicle(folder: Path, res: Results) -> None:
    if (folder / "stats.json").exists():
        res.stats = _json(folder / "stats.json", "phase statistics, limits and histograms", res)
    p = folder / "profile.parquet"
    if p.exists():
        res.profile = _parquet(p, "the simulated speed, power, current, SOC and temperature", res)
        try:
            import pyarrow.parquet as pq
            meta = (pq.read_schema(p).metadata or {}).get(b"cyclerkit")
            res.profile_meta = json.loads(meta) if meta else {}
        except Exception:  # noqa: BLE001 - metadata is a nicety
            res.profile_meta = {}
    elif res.stats is not None:
        res.missing.append(("profile.parquet", "the simulated traces", "not found"))
    if (folder / "procedure.json").exists():
        res.procedure = _json(folder / "procedure.json", "the synthesised procedure and its matching", res)
        if res.procedure is not None and not isinstance(res.procedure.get("steps"), list):
            res.missing.append(("procedure.json", "the procedure steps", "'steps' is not a list"))
            res.procedure = None
    for p in sorted(folder.glob("*_export.json")):  # written by export / schedule, one per schedule
        doc = _json(p, "the exported cycler schedules", res)
        if doc is not None:
            res.schedules.append(doc | {"_file": p.name})


def load_results(folder: str | Path) -> Results:
    """Everything a report can show from *folder*; see :class:`Results`."""
    folder = Path(folder)
    res = Results(folder=folder)
    written = set(read_manifest(folder)) if (folder / MANIFEST).exists() else set()
    _characterisation(folder, res, written)
    _vehicle(folder, res)
    for f in sorted(written):
        if not re.match(r"report\.(html|pdf)$", f) and not (folder / f).exists() and \
                not any(m[0] == f for m in res.missing):
            res.missing.append((f, "an output of an earlier run", "listed in manifest.json but not found"))
    return res
