"""Writers: BDF CSV and Parquet for users; Arbin CSV and Maccor text in
their real export layouts for tests and benchmarks (a synthetic cell written
as a cycler would write it, then parsed back)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.csv as pacsv

from .._io import atomic_path
from ..schema import PREFERRED_LABELS
from .parquet import write_parquet  # noqa: F401  (re-export)


def _write_table(table: pa.Table, path: Path, *, delimiter: str = ",", header_line: str | None = None,
                 preamble: str = "", bom: bool = False, encoding: str = "utf-8") -> Path:
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            if bom:
                fh.write(b"\xef\xbb\xbf")
            if preamble:
                fh.write(preamble.encode(encoding))
            if header_line is not None:
                fh.write((header_line + "\r\n" if "\r\n" in preamble else header_line + "\n").encode(encoding))
            opts = pacsv.WriteOptions(include_header=header_line is None, delimiter=delimiter,
                                      quoting_style="none")
            pacsv.write_csv(table, fh, write_options=opts)
    return Path(path)


def write_bdf_csv(df: pd.DataFrame, path: str | Path, *, labels: str = "machine") -> Path:
    """Write a BDF CSV (``.bdf.csv``) with machine names (default) or the
    preferred labels (``Test Time / s``)."""
    out = df.copy()
    if "step_type" in out:
        out["step_type"] = out["step_type"].astype(str)
    if labels == "preferred":
        out = out.rename(columns=PREFERRED_LABELS)
    table = pa.Table.from_pandas(out, preserve_index=False)
    return _write_table(table, Path(path))


def _fmt(x: np.ndarray, decimals: int) -> pa.Array:
    return pa.array(np.round(np.asarray(x, dtype="float64"), decimals))


def write_arbin_csv(df: pd.DataFrame, path: str | Path, *, start_unix_s: float = 1.7e9) -> Path:
    """Write *df* as an Arbin MITS Pro CSV export (spaced dialect, UTF-8 BOM,
    a tab before each ``Date Time`` value, current positive on charge)."""
    n = len(df)
    t, i, v, step, cyc = _core(df, first_cycle=1)
    dt = np.diff(t, prepend=t[0])
    q = np.cumsum(i * dt) / 3600.0
    chg = np.cumsum(np.where(i > 0, i, 0) * dt) / 3600.0
    dch = np.cumsum(np.where(i < 0, -i, 0) * dt) / 3600.0
    wall = pd.to_datetime(start_unix_s + t, unit="s")
    stamps = pa.array(("\t" + wall.strftime("%m/%d/%Y %H:%M:%S.%f").str[:-3]).to_numpy(dtype=object),
                      type=pa.string())
    cols = {
        "Data Point": pa.array(np.arange(1, n + 1)),
        "Date Time": stamps,
        "Test Time (s)": _fmt(t, 4),
        "Step Time (s)": _fmt(t - _step_start(t, step), 4),
        "Cycle Index": pa.array(cyc),
        "Step Index": pa.array(step),
        "Current (A)": _fmt(i, 6),
        "Voltage (V)": _fmt(v, 6),
        "Power (W)": _fmt(i * v, 5),
        "Charge Capacity (Ah)": _fmt(chg, 6),
        "Discharge Capacity (Ah)": _fmt(dch, 6),
        "Charge Energy (Wh)": _fmt(chg * 3.7, 6),
        "Discharge Energy (Wh)": _fmt(dch * 3.7, 6),
        "Capacity (Ah)": _fmt(q, 6),
        "dV/dt (V/s)": _fmt(np.gradient(v, t) if n > 1 else np.zeros(n), 8),
    }
    for tc in ("surface_temperature_celsius", "temperature_t1_celsius"):
        if tc in df:
            cols["Aux_Temperature_1 (C)"] = _fmt(df[tc].to_numpy(), 4)
            break
    return _write_table(pa.table(cols), Path(path), bom=True)


def _core(df: pd.DataFrame, *, first_cycle: int):
    """Time (s), current (A, + charge), voltage (V), step number and cycle
    number columns of a canonical frame; missing counters are constant (the
    vendor's first cycle number)."""
    n = len(df)
    step = df["step_id"].to_numpy() if "step_id" in df else np.ones(n, dtype=np.int64)
    cyc = df["cycle_count"].to_numpy() if "cycle_count" in df else np.full(n, first_cycle, dtype=np.int64)
    return (df["test_time_second"].to_numpy(), df["current_ampere"].to_numpy(), df["voltage_volt"].to_numpy(),
            step, cyc)



def _step_capacity_Ah(t: np.ndarray, i: np.ndarray, step: np.ndarray) -> np.ndarray:
    """Unsigned charge (Ah) accumulated within each step, restarting at every step change."""
    n = len(t)
    inc = np.abs(i) * np.diff(t, prepend=t[0]) / 3600.0
    cum = np.cumsum(inc)
    change = np.r_[True, step[1:] != step[:-1]]
    base = np.maximum.accumulate(np.where(change, np.arange(n), 0))
    return cum - cum[base] + inc[base]

def _step_start(t: np.ndarray, step: np.ndarray) -> np.ndarray:
    change = np.r_[True, step[1:] != step[:-1]]
    idx = np.maximum.accumulate(np.where(change, np.arange(len(t)), 0))
    return t[idx]


def write_maccor_txt(df: pd.DataFrame, path: str | Path, *, signed: bool = False,
                     start: str = "03/31/2023 10:00:00") -> Path:
    """Write *df* as a Maccor MIMS text export (one-line preamble, tab
    separated, ``Test (Sec)``, current as a MAGNITUDE with ``State`` C/D/R
    unless *signed*)."""
    n = len(df)
    t, i, v, step, cyc = _core(df, first_cycle=0)
    state = np.where(i > 0, "C", np.where(i < 0, "D", "R"))
    st0 = _step_start(t, step)
    # Amp-hr accumulates within a step, unsigned
    amp_hr = _step_capacity_Ah(t, i, step)
    wall = pd.Timestamp(pd.to_datetime(start, format="%m/%d/%Y %H:%M:%S")) + pd.to_timedelta(t, unit="s")
    cols = {
        "Rec#": pa.array(np.arange(1, n + 1)),
        "Cyc#": pa.array(cyc),
        "Step": pa.array(step),
        "Test (Sec)": _fmt(t, 4),
        "Step (Sec)": _fmt(t - st0, 4),
        "Amp-hr": _fmt(amp_hr, 10),
        "Watt-hr": _fmt(amp_hr * v, 10),
        "Amps": _fmt(i if signed else np.abs(i), 10),
        "Volts": _fmt(v, 8),
        "State": pa.array(state),
        "ES": pa.array(np.where(np.r_[True, step[1:] != step[:-1]], 0, 1)),
        "DPt Time": pa.array(wall.strftime("%m/%d/%Y %H:%M:%S").to_numpy(dtype=object), type=pa.string()),
    }
    date = start.split()[0]
    preamble = (f"Today's Date {date}  Date of Test:\t{date}\t Filename:\tC:\\Data\\{Path(path).name} "
                f"Procedure: synthetic.000\tComment/Barcode: cyclerkit\r\n")
    return _write_table(pa.table(cols), Path(path), delimiter="\t", preamble=preamble,
                        header_line="\t".join(cols))


def _hms(seconds: np.ndarray) -> pa.Array:
    """``HH:MM:SS`` strings whose hours pass 24, as Neware writes durations."""
    s = np.round(np.asarray(seconds, dtype="float64")).astype(np.int64)
    h, rem = np.divmod(s, 3600)
    m, sec = np.divmod(rem, 60)
    text = (pd.Series(h).astype(str).str.zfill(2) + ":" + pd.Series(m).astype(str).str.zfill(2) + ":"
            + pd.Series(sec).astype(str).str.zfill(2))
    return pa.array(text.to_numpy(dtype=object), type=pa.string())


def write_neware_csv(df: pd.DataFrame, path: str | Path, *, start: str = "2024-03-31 10:00:00") -> Path:
    """Write *df* as a Neware BTS flat record export (``DataPoint, Cycle Index,
    Step Index, Step Type, Time, Total Time, Current(A), Voltage(V), Capacity(Ah),
    Energy(Wh), Date, Power(W)``; durations ``HH:MM:SS``, signed current,
    capacity unsigned per step)."""
    n = len(df)
    t, i, v, step, cyc = _core(df, first_cycle=1)
    st0 = _step_start(t, step)
    cap = _step_capacity_Ah(t, i, step)
    kind = np.where(i > 0, "CC Chg", np.where(i < 0, "CC DChg", "Rest"))
    wall = pd.Timestamp(start) + pd.to_timedelta(np.round(t), unit="s")
    cols = {
        "DataPoint": pa.array(np.arange(1, n + 1)),
        "Cycle Index": pa.array(cyc),
        "Step Index": pa.array(step),
        "Step Type": pa.array(kind),
        "Time": _hms(t - st0),
        "Total Time": _hms(t),
        "Current(A)": _fmt(i, 4),
        "Voltage(V)": _fmt(v, 4),
        "Capacity(Ah)": _fmt(cap, 4),
        "Energy(Wh)": _fmt(cap * v, 4),
        "Date": pa.array(wall.strftime("%Y-%m-%d %H:%M:%S").to_numpy(dtype=object), type=pa.string()),
        "Power(W)": _fmt(i * v, 4),
    }
    return _write_table(pa.table(cols), Path(path), header_line=",".join(cols))


__all__ = ["write_bdf_csv", "write_parquet", "write_arbin_csv", "write_maccor_txt", "write_neware_csv"]
