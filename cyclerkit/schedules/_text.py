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
    (lists, arrays or one string for every row) are written as they are.
    Every row ends with *line_end*.  ~3x faster than Python formatting on a
    360 000-row profile."""
    import pyarrow as pa
    import pyarrow.compute as pc

    n = None
    for c in columns:
        if not isinstance(c, str):
            n = len(c)
            break
    if n is None or n == 0:
        return ""
    arrs = []
    for c, d in zip(columns, decimals):
        if isinstance(c, str):
            arrs.append(pa.scalar(c, pa.string()))
        elif d is None:
            arrs.append(pa.array(c, pa.string()))
        else:
            a = np.round(np.asarray(c, float), d) + 0.0  # + 0.0: no "-0"
            if not np.isfinite(a).all():
                raise DataError("cannot write NaN or infinite values into a schedule file")
            arrs.append(pc.cast(pa.array(a), pa.string()))
    rows = pc.binary_join_element_wise(*arrs, sep) if len(arrs) > 1 else arrs[0]
    lst = pa.ListArray.from_arrays(pa.array([0, n], pa.int32()), rows)
    return pc.binary_join(lst, line_end)[0].as_py() + line_end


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
