"""Maccor FastWave waveform files (``.MWF``, v1.0: no header).

One row per constant-setpoint segment, 12 TAB-separated fields, CRLF
(reference notes schedules_and_cycles.md section 3.2)::

    Type  Mode  Value  LimitMode  LimitValue  Duration  End  Oper  EndValue  Report  ReportValue  Range
    D     I     0.0                           21.0000   V    <=    3.000000  T       3.000000     A

``Type`` is ``C`` (charge) or ``D`` (discharge) and ``Value`` a magnitude:
cyclerkit's signed value (> 0 charge) is split at the writer.  ``Mode`` is
``I`` (A) or ``P`` (W); a zero set-point is written ``D I 0.0`` as in
Maccor's own files.  Durations are seconds with 4 decimals, values 6
decimals (the file's resolution).  Consecutive equal set-points are merged.
Each segment ends early on the operating voltage window (``V <= v_min`` on
``D`` rows, ``V >= v_max`` on ``C`` rows); what a tripped row end does
(ends the segment or the whole step) is UNVERIFIED.  v1.1 files (27-line
header starting ``Maccor waveform file version 1.1`` plus a column-name
line) are read, not written.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import join_columns
from .model import Profile

#: Maccor's waveform base names are kept below 25 ASCII characters (BEEP's check; UNVERIFIED as Maccor's own)
MAX_NAME = 24
DURATION_DECIMALS = 4
VALUE_DECIMALS = 6


def merge_equal(profile: Profile) -> Profile:
    """Merge consecutive segments with the same value (durations summed)."""
    v = profile.values
    if v.size == 0:
        return profile
    keep = np.concatenate([[True], v[1:] != v[:-1]])
    idx = np.flatnonzero(keep)
    dur = np.add.reduceat(profile.duration_s, idx)
    return Profile(profile.time_s[idx], dur, v[idx], profile.quantity)


def quantise(profile: Profile) -> Profile:
    """The profile as the file stores it: values and durations rounded to the
    file's decimals, equal neighbours merged."""
    p = Profile(profile.time_s, np.round(profile.duration_s, DURATION_DECIMALS),
                np.round(profile.values, VALUE_DECIMALS) + 0.0, profile.quantity)
    return merge_equal(p)


def mwf_text(profile: Profile, *, voltage_min_V: float, voltage_max_V: float, report_s: float = 1.0) -> str:
    """The rows of one MWF v1.0 file for *profile* (already quantised)."""
    v = profile.values
    charge = v > 0
    mode = "I" if profile.quantity == "current_A" else "P"
    head = np.where(charge, f"C\t{mode}", np.where(v == 0, "D\tI", f"D\t{mode}"))
    rep = f"{report_s:.6f}"
    tails = np.where(charge, f"V\t>=\t{voltage_max_V:.6f}\tT\t{rep}\tA", f"V\t<=\t{voltage_min_V:.6f}\tT\t{rep}\tA")
    return join_columns([head, np.abs(v), "", "", profile.duration_s, tails],
                        [None, VALUE_DECIMALS, None, None, DURATION_DECIMALS, None], sep="\t", line_end="\r\n")


def split_rows(profile: Profile, max_rows: int | None) -> list[Profile]:
    """Cut a (quantised) profile into consecutive pieces of at most *max_rows* rows."""
    n = profile.values.size
    if not max_rows or n <= max_rows:
        return [profile]
    out = []
    for a in range(0, n, max_rows):
        b = min(n, a + max_rows)
        out.append(Profile(profile.time_s[a:b], profile.duration_s[a:b], profile.values[a:b], profile.quantity))
    return out


def write_mwf(path: str | Path, profile: Profile, *, voltage_min_V: float, voltage_max_V: float,
              report_s: float = 1.0) -> Path:
    """Write one MWF v1.0 file atomically (ASCII, CRLF)."""
    path = Path(path)
    if len(path.stem) > MAX_NAME or not path.stem.isascii():
        raise DataError(f"{path.name}: a Maccor waveform name must be ASCII and at most {MAX_NAME} characters")
    text = mwf_text(profile, voltage_min_V=voltage_min_V, voltage_max_V=voltage_max_V, report_s=report_s)
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding="ascii", newline="") as fh:
            fh.write(text)
    return path


def read_mwf(path: str | Path) -> Profile:
    """Read an MWF v1.0 or v1.1 file as a :class:`Profile` (cyclerkit sign).

    The quantity is ``current_A`` unless every non-zero row is in ``P`` mode
    (then ``power_W``); a file mixing non-zero I and P rows is refused.

    Raises
    ------
    ParseError
        With the line number of the first malformed row.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise ParseError(path, f"cannot read waveform file: {exc}") from exc
    text = raw.decode("latin-1")
    lines = text.splitlines()
    start = 0
    if lines and lines[0].lower().startswith("maccor waveform file version"):
        # v1.1: 27 header lines, then a column-name line
        start = 28
    parsed = _fast_rows(text, start)
    if parsed is None:
        parsed = _slow_rows(path, lines, start)
    types, modes, vals, durs = parsed
    v = np.asarray(vals, float)
    sign = np.where(np.asarray(types) == "C", 1.0, -1.0)
    m = np.asarray(modes)
    nz = v != 0
    if nz.any() and not ((m[nz] == "I").all() or (m[nz] == "P").all()):
        raise ParseError(path, "rows mix current (I) and power (P) set-points; cyclerkit holds one quantity")
    quantity = "power_W" if nz.any() and m[nz][0] == "P" else "current_A"
    d = np.asarray(durs, float)
    t0 = np.concatenate([[0.0], np.cumsum(d)[:-1]])
    return Profile(t0, d, sign * v + 0.0, quantity)


def _fast_rows(text: str, start: int):
    """Columns of a well-formed file through pyarrow's C++ CSV parser (None:
    let the line-by-line reader find and name the problem)."""
    import pyarrow as pa
    import pyarrow.csv as pcsv
    body = text if start == 0 else "\n".join(text.splitlines()[start:])
    names = [f"c{k}" for k in range(12)]
    try:
        tab = pcsv.read_csv(pa.py_buffer(body.encode("latin-1")),
                            read_options=pcsv.ReadOptions(column_names=names),
                            parse_options=pcsv.ParseOptions(delimiter="\t"),
                            convert_options=pcsv.ConvertOptions(include_columns=["c0", "c1", "c2", "c5"],
                                                                column_types={"c0": pa.string(), "c1": pa.string(),
                                                                              "c2": pa.float64(), "c5": pa.float64()}))
    except (pa.ArrowInvalid, ValueError):
        return None
    if tab.num_rows == 0:
        return None
    t, m = tab["c0"].to_numpy(zero_copy_only=False), tab["c1"].to_numpy(zero_copy_only=False)
    v, d = tab["c2"].to_numpy(), tab["c5"].to_numpy()
    ok = (((t == "C") | (t == "D")) & ((m == "I") | (m == "P")) & np.isfinite(v) & np.isfinite(d) & (d > 0) & (v >= 0))
    return (t, m, v, d) if ok.all() else None


def _slow_rows(path: Path, lines: list[str], start: int):
    types, modes, vals, durs = [], [], [], []
    for ln, line in enumerate(lines[start:], start + 1):
        if not line.strip():
            continue
        f = line.split("\t")
        if len(f) < 6:
            raise ParseError(path, f"expected 12 TAB-separated fields, found {len(f)}", line=ln)
        t, m = f[0].strip().upper(), f[1].strip().upper()
        if t not in ("C", "D") or m not in ("I", "P"):
            raise ParseError(path, f"row type {f[0]!r} / mode {f[1]!r}: expected C|D and I|P", line=ln)
        try:
            val, dur = float(f[2]), float(f[5])
        except ValueError as exc:
            raise ParseError(path, f"value {f[2]!r} or duration {f[5]!r} is not a number", line=ln) from exc
        if not (np.isfinite(val) and np.isfinite(dur) and dur > 0 and val >= 0):
            raise ParseError(path, f"value {val} must be a magnitude >= 0 and duration {dur} s > 0", line=ln)
        types.append(t)
        modes.append(m)
        vals.append(val)
        durs.append(dur)
    if not vals:
        raise ParseError(path, "no waveform rows")
    return types, modes, vals, durs
