"""What an export starts from: a ``procedure.json`` (pulse procedure), a
``profile.parquet`` (full-resolution profile from ``cyclerkit simulate``), a
CSV profile, or a cycler schedule file (Maccor ``.000``, Arbin ``.sdu`` /
``.sdx``, BioLogic ``.mps``, Neware ``.xml``) detected by content."""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataError, ParseError
from .model import Profile, Schedule, Step

PROCEDURE_FORMAT = "cyclerkit.vehicle.procedure/1"
PROFILE_META_KEY = b"cyclerkit"


@dataclass
class Drive:
    """The drive part of a test and what is known about the cell it was made for.

    ``steps`` use the cyclerkit sign (> 0 charge); ``expected`` holds what one
    repetition should deliver (``charge_throughput_Ah`` and friends) as the
    source states it, for the checks after writing.
    """

    steps: list[Step]
    mode: str = "current"
    soc_start: float | None = None
    capacity_Ah: float | None = None
    voltage_limits_V: tuple[float, float] | None = None
    source: dict[str, Any] = field(default_factory=dict)
    expected: dict[str, float] = field(default_factory=dict)


def _block(doc: dict, key: str, path: Path) -> dict:
    """An optional object of procedure.json (``{}`` where absent)."""
    v = doc.get(key)
    if v is None:
        return {}
    if not isinstance(v, dict):
        raise DataError(f"{path}: '{key}' must be an object {{...}}, got {type(v).__name__}")
    return v


def _number(v: Any, where: str, *, lo: float | None = None, hi: float | None = None) -> float | None:
    """A finite number within bounds, or None; a DataError naming *where* otherwise."""
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise DataError(f"{where}: expected a finite number, got {v!r}")
    if not math.isfinite(v):
        raise DataError(f"{where}: {v!r} is NaN or infinite (expected a finite number)")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        raise DataError(f"{where}: {v!r} is out of range ({lo:g} .. {hi:g})" if lo is not None and hi is not None
                        else f"{where}: {v!r} must be > {lo:g}")
    return float(v)


def read_procedure_json(path: str | Path) -> Drive:
    """The steps of a ``procedure.json`` written by ``cyclerkit procedure``.

    Raises
    ------
    DataError
        Wrong format, unknown step mode, a value of the wrong type, NaN
        values, no steps (each naming the file and the step or key).
    """
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError, RecursionError) as exc:
        raise DataError(f"{path}: cannot read procedure JSON: {exc}") from exc
    if not isinstance(doc, dict):
        raise DataError(f"{path}: expected a JSON object (a procedure.json from cyclerkit procedure), "
                        f"got {type(doc).__name__}")
    if doc.get("format") != PROCEDURE_FORMAT:
        raise DataError(f"{path}: format {doc.get('format')!r}, expected {PROCEDURE_FORMAT!r} "
                        "(write it with cyclerkit procedure)")
    rows = doc.get("steps") or []
    if not isinstance(rows, list):
        raise DataError(f"{path}: 'steps' must be a list of step objects")
    if not rows:
        raise DataError(f"{path}: empty procedure (no steps)")
    steps = []
    modes = set()
    for r in rows:
        if not isinstance(r, dict):
            raise DataError(f"{path} step {len(steps) + 1}: expected a step object, got {r!r}")
        k = r.get("index", len(steps) + 1)
        mode = r.get("mode")
        if mode not in ("rest", "current", "power"):
            raise DataError(f"{path} step {k}: unknown step type {mode!r} (expected rest, current or power)")
        if "duration_s" not in r:
            raise DataError(f"{path} step {k}: value / duration_s missing or not a number")
        val = _number(r.get("value", 0.0), f"{path} step {k}: value")
        dur = _number(r["duration_s"], f"{path} step {k}: duration_s")
        if val is None or dur is None:
            raise DataError(f"{path} step {k}: value / duration_s missing or not a number")
        if dur <= 0:
            raise DataError(f"{path} step {k}: duration {dur} s must be > 0")
        if mode != "rest":
            modes.add(mode)
        kind = "rest" if mode == "rest" or val == 0 else mode
        steps.append(Step(kind, f"drive {k}", value=0.0 if kind == "rest" else val, duration_s=dur,
                          note=str(r.get("phase", "") or "")))
    if len(modes) > 1:
        raise DataError(f"{path}: the procedure mixes current and power steps")
    safety = _block(doc, "safety", path)
    scale = _block(doc, "scale", path)
    source = _block(doc, "source", path)
    vlim = None
    if safety.get("voltage_min_V") is not None and safety.get("voltage_max_V") is not None:
        vlim = (_number(safety["voltage_min_V"], f"{path}: safety.voltage_min_V", lo=0.0),
                _number(safety["voltage_max_V"], f"{path}: safety.voltage_max_V", lo=0.0))
    m = _block(_block(doc, "matching", path), "procedure", path)
    expected = {k: _number(m[k], f"{path}: matching.procedure.{k}") for k in (
        "charge_throughput_Ah", "charge_Ah", "discharge_Ah", "rms_current_A", "duration_s",
        "energy_throughput_Wh") if m.get(k) is not None}
    cap = _number(scale.get("capacity_Ah"), f"{path}: scale.capacity_Ah", lo=0.0)
    return Drive(steps=steps, mode=modes.pop() if modes else "current",
                 soc_start=_number(doc.get("soc_start"), f"{path}: soc_start", lo=0.0, hi=1.0),
                 capacity_Ah=cap or None, voltage_limits_V=vlim,
                 source={"file": str(path), "kind": "procedure", "cycle": source.get("cycle"),
                         "vehicle": source.get("vehicle"), "rating": safety.get("current_max_A")},
                 expected=expected)


def read_profile(path: str | Path, *, mode: str = "current", capacity_Ah: float | None = None,
                 column: str | None = None) -> Drive:
    """A full-resolution profile: ``profile.parquet`` from ``cyclerkit
    simulate`` (cell current, or cell power = battery power / cells in
    ``--mode power``), scaled to *capacity_Ah* at the same C-rate when the
    profile's cell capacity is known; or a CSV (:func:`.csv.read_csv_profile`)."""
    path = Path(path)
    if path.suffix.lower() == ".csv":
        from .csv import read_csv_profile
        prof = read_csv_profile(path)
        return Drive([Step("profile", "drive profile", profile=prof)], mode="power" if prof.quantity == "power_W"
                     else "current", source={"file": str(path), "kind": "profile csv"},
                     expected=_expected(prof))
    try:
        import pyarrow.parquet as pq
        table = pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read profile Parquet: {exc}") from exc
    raw = (table.schema.metadata or {}).get(PROFILE_META_KEY)
    try:
        meta = json.loads(raw) if raw else {}
    except ValueError:
        meta = None
    if not isinstance(meta, dict):
        raise DataError(f"{path}: the profile's cyclerkit metadata is damaged (not a JSON object); "
                        "write it again with cyclerkit simulate")
    df = table.to_pandas()
    for col in ("time_s", "duration_s"):
        if col not in df:
            raise DataError(f"{path}: profile lacks column {col!r} (write it with cyclerkit simulate)")
    if len(df) == 0:
        raise DataError(f"{path}: the profile has no rows")
    ns = _number(meta.get("n_series", 1), f"{path}: metadata n_series", lo=1.0)
    npar = _number(meta.get("n_parallel", 1), f"{path}: metadata n_parallel", lo=1.0)
    src_cap = _number(meta.get("cell_capacity_Ah"), f"{path}: metadata cell_capacity_Ah", lo=0.0) or None
    factor = 1.0
    if capacity_Ah is not None and src_cap:
        factor = capacity_Ah / float(src_cap)
    if mode == "power":
        col = column or "battery_power_W"
        if col not in df:
            raise DataError(f"{path}: no column {col!r} for --mode power")
        vals = df[col].to_numpy(float) / (ns * npar if col == "battery_power_W" else 1) * factor
        qty = "power_W"
    else:
        col = column or ("cell_current_A" if "cell_current_A" in df else "pack_current_A")
        if col not in df:
            raise DataError(f"{path}: no column {col!r} (columns: {', '.join(df.columns)})")
        vals = df[col].to_numpy(float) * (1.0 / npar if col == "pack_current_A" else 1.0) * factor
        qty = "current_A"
    t = df["time_s"].to_numpy(float)
    d = df["duration_s"].to_numpy(float)
    prof = Profile(t - t[0], d, vals, qty)
    soc0 = None
    if "soc" in df and src_cap:
        i = df["cell_current_A"].to_numpy(float) if "cell_current_A" in df else vals
        soc0 = float(df["soc"].iloc[0] - i[0] * d[0] / 3600.0 / float(src_cap))
    vlim = meta.get("cell_voltage_limits_V")
    return Drive([Step("profile", "drive profile", profile=prof)], mode=mode, soc_start=soc0,
                 capacity_Ah=capacity_Ah or src_cap,
                 voltage_limits_V=tuple(vlim) if vlim and None not in vlim else None,
                 source={"file": str(path), "kind": "profile", "column": col, "scale_factor": factor,
                         "cycle": meta.get("cycle"), "vehicle": meta.get("vehicle")},
                 expected=_expected(prof))


def _expected(p: Profile) -> dict[str, float]:
    out = {"duration_s": p.total_s}
    if p.quantity == "current_A":
        out["charge_throughput_Ah"] = float(np.sum(np.abs(p.values) * p.duration_s) / 3600.0)
        out["charge_Ah"] = float(np.sum(np.maximum(p.values, 0) * p.duration_s) / 3600.0)
        out["discharge_Ah"] = float(np.sum(np.maximum(-p.values, 0) * p.duration_s) / 3600.0)
    else:
        out["energy_throughput_Wh"] = float(np.sum(np.abs(p.values) * p.duration_s) / 3600.0)
    return out


def detect_schedule(path: str | Path) -> str | None:
    """Which cycler schedule format a file holds, by content (None: not one)."""
    path = Path(path)
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    text = head.decode("latin-1", errors="replace")
    if "MaccorTestProcedure" in text:
        return "maccor"
    if 'type="Step File"' in text:
        return "neware"
    if text.lstrip().startswith(("BT-LAB SETTING FILE", "EC-LAB SETTING FILE")):
        return "biologic"
    if "[Schedule]" in text or ("[Version Section]" in text and "Schedule Version" in text):
        return "arbin"
    first = text.splitlines()[0] if text.splitlines() else ""
    f = first.split("\t")
    if text.lower().startswith("maccor waveform file") or (len(f) == 12 and f[0] in ("C", "D") and f[1] in ("I", "P")):
        return "maccor_waveform"
    return None


def read_schedule(path: str | Path) -> Schedule:
    """Read any schedule file cyclerkit knows (by content).

    Raises
    ------
    ParseError
        Not a schedule file cyclerkit reads.
    """
    fmt = detect_schedule(path)
    if fmt == "maccor":
        from .maccor import read_maccor
        return read_maccor(path)
    if fmt == "arbin":
        from .arbin import read_arbin
        return read_arbin(path)
    if fmt == "biologic":
        from .biologic import read_biologic
        return read_biologic(path)
    if fmt == "neware":
        from .neware import read_neware
        return read_neware(path)
    if fmt == "maccor_waveform":
        from .maccor_waveform import read_mwf
        prof = read_mwf(path)
        return Schedule(name=Path(path).stem, steps=[Step("profile", "waveform", profile=prof), Step("end", "end")],
                        source={"file": str(path), "format": "maccor_waveform"})
    raise ParseError(path, "not a cycler schedule cyclerkit reads (Maccor .000/.MWF, Arbin .sdu/.sdx, "
                           "BioLogic .mps, Neware step .xml)")
