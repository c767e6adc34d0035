"""Small text helpers shared by the writers: number and time formatting,
safe file names."""
from __future__ import annotations

import math
import re

import numpy as np

from ..errors import DataError


def num(x: float, decimals: int = 6) -> str:
    """Fixed-point text without exponent or trailing zeros (``3.71``, ``100``, ``0.0005``)."""
    x = float(x)
    if not math.isfinite(x):
        raise DataError(f"cannot write {x} into a schedule file")
    s = f"{x:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if s in ("", "-0") else s


def nums(values: np.ndarray, decimals: int = 6) -> list[str]:
    """:func:`num`-like text of an array, fast enough for profile files: the
    values rounded to *decimals* and written in Python's shortest form
    (``3.0``, ``-0.0125``); magnitudes below 1e-4, whose shortest form has an
    exponent, are written fixed-point."""
    a = np.round(np.asarray(values, float), decimals) + 0.0  # + 0.0 turns -0.0 into 0.0
    out = list(map(repr, a.tolist()))
    small = np.flatnonzero((a != 0) & (np.abs(a) < 1e-4))
    for k in small.tolist():
        out[k] = num(a[k], decimals)
    return out


def join_columns(columns: list, decimals: list[int | None], *, sep: str = "\t", line_end: str = "\n") -> str:
    """Rows of text from columns, formatted and joined in C++ (pyarrow):
    numeric columns are rounded to their *decimals* and written in the
    shortest fixed-point form (``3``, ``0.1``, ``-2.5``); string columns
    (lists, arrays, Arrow arrays, ``(codes, labels)`` pairs or one string for
    every row) are written as they are.  A column of a few distinct strings
    is best given as ``(codes, labels)``: it is gathered in C++, where a numpy
    array of strings costs more to convert than the whole join.
    Every row ends with *line_end*.  ~3x faster than Python formatting on a
    360 000-row profile."""
    rows = row_texts(columns, decimals, sep=sep, line_end=line_end)
    return "" if rows is None else rows_bytes(rows).decode("utf-8")


def row_texts(columns: list, decimals: list[int | None], *, sep: str = "\t", line_end: str = "\n"):
    """The rows of :func:`join_columns` as an Arrow string array, each row
    with its *line_end* (None for no rows): :func:`rows_bytes` gives the
    text of any run of rows without formatting them again."""
    import pyarrow as pa
    import pyarrow.compute as pc

    n = None
    for c in columns:
        if not isinstance(c, str):
            n = len(c[0]) if isinstance(c, tuple) else len(c)
            break
    if n is None or n == 0:
        return None
    arrs = []
    for c, d in zip(columns, decimals):
        if isinstance(c, str):
            arrs.append(pa.scalar(c, pa.string()))
        elif isinstance(c, tuple):
            arrs.append(pa.array(list(c[1]), pa.string()).take(pa.array(np.asarray(c[0], dtype=np.int64))))
        elif isinstance(c, pa.Array):
            arrs.append(c.cast(pa.string()))
        elif d is None:
            arrs.append(pa.array(c, pa.string()))
        else:
            a = np.round(np.asarray(c, float), d) + 0.0  # + 0.0: no "-0"
            if not np.isfinite(a).all():
                raise DataError("cannot write NaN or infinite values into a schedule file")
            if a.size > 1 and a[0] == a[-1] and (a == a[0]).all():
                # a constant column (the hold of a profile on a fixed grid): formatted once, by the
                # same cast, and broadcast by the join
                arrs.append(pc.cast(pa.array(a[:1]), pa.string())[0])
            else:
                arrs.append(pc.cast(pa.array(a), pa.string()))
    if not any(isinstance(x, pa.Array) for x in arrs):
        # every column constant: the join needs one array to give rows
        arrs[0] = pa.array([arrs[0].as_py()] * n, pa.string())
    arrs.append(pa.scalar(line_end, pa.string()))
    # the separator goes between the fields, the line end after the last one
    rows = pc.binary_join_element_wise(*arrs[:-1], sep) if len(arrs) > 2 else arrs[0]
    return pc.binary_join_element_wise(rows, arrs[-1], "")


def rows_bytes(rows, start: int = 0, stop: int | None = None) -> bytes:
    """The bytes of rows ``start:stop`` of a :func:`row_texts` array: one
    slice of its data buffer (the rows lie back to back)."""
    import pyarrow as pa

    stop = len(rows) if stop is None else min(stop, len(rows))
    if stop <= start:
        return b""
    width = np.int64 if pa.types.is_large_string(rows.type) else np.int32
    off = np.frombuffer(rows.buffers()[1], dtype=width, count=len(rows) + 1, offset=rows.offset * np.dtype(width).itemsize)
    data = rows.buffers()[2]
    return data[int(off[start]):int(off[stop])].to_pybytes()


def hms(seconds: float) -> str:
    """``HH:MM:SS`` (hours may exceed 99), with a fractional second as
    ``HH:MM:SS.fff`` and a sub-second time in Maccor's ``::.01`` form."""
    if not math.isfinite(seconds) or seconds < 0:
        raise DataError(f"cannot write a time of {seconds} s")
    if seconds < 1.0 and seconds > 0:
        return "::" + num(seconds, 3).lstrip("0")
    whole = int(math.floor(seconds + 1e-9))
    frac = seconds - whole
    h, rem = divmod(whole, 3600)
    m, s = divmod(rem, 60)
    out = f"{h:02d}:{m:02d}:{s:02d}"
    if frac > 5e-4:
        out += num(frac, 3).lstrip("0")
    return out


def parse_hms(text: str, where: str = "") -> float:
    """Seconds from ``HH:MM:SS[.f]`` or the sub-second ``::.01`` form."""
    parts = (text or "").strip().split(":")
    if len(parts) != 3:
        raise DataError(f"{where}: time {text!r} is not HH:MM:SS")
    try:
        h, m, s = (float(p) if p.strip() else 0.0 for p in parts)
    except ValueError as exc:
        raise DataError(f"{where}: time {text!r} is not HH:MM:SS") from exc
    return 3600.0 * h + 60.0 * m + s


def safe_name(name: str, max_len: int | None = None) -> str:
    """ASCII file-name stem: letters, digits, ``_`` and ``-`` only."""
    s = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "schedule"
    return s[:max_len] if max_len else s
