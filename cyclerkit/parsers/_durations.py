"""``H..H:MM:SS[.f]`` durations (Neware's, hours past 24) read with numpy,
column-wise over the bytes of an Arrow string array: a few gathers per
character position instead of a regex per row.

The seconds are exactly those of the regex path of
:func:`cyclerkit.parsers._record.parse_duration`: ``h*3600 + m*60`` is an
exact integer, and the seconds with their fraction ``SS.fff`` are
``int('SSfff') / 10**3`` - a quotient of two integers below 2**53, which
IEEE division rounds exactly as a correctly rounded decimal parse does.
"""
from __future__ import annotations

import numpy as np
import pyarrow as pa

from ._arrow import single, valid_mask

#: Hours digits read; longer hour fields are left to the regex path.
MAX_HOUR_DIGITS = 12
#: Fraction digits read exactly (seconds digits + these stay below 2**53).
MAX_FRACTION_DIGITS = 13

_COLON, _DOT, _ZERO, _NINE = 58, 46, 48, 57


def string_buffers(arr: pa.Array):
    """``(starts, lengths, data bytes)`` of a string array as numpy views;
    None for a string-view array with cells longer than its 12 inline bytes."""
    if arr.type == pa.string_view():
        # 16-byte views: int32 length, then (up to 12 bytes) the cell itself
        views = np.frombuffer(arr.buffers()[1], dtype=np.uint8)[arr.offset * 16:(arr.offset + len(arr)) * 16]
        lengths = views.view(np.int32)[::4].astype(np.int64)  # the first 4 of every 16 bytes
        if len(lengths) and lengths.max() > 12:
            return None
        return 4 + 16 * np.arange(len(arr), dtype=np.int64), lengths, views
    width = 8 if pa.types.is_large_string(arr.type) else 4
    bufs = arr.buffers()
    off = np.frombuffer(bufs[1], dtype=np.int64 if width == 8 else np.int32, count=len(arr) + 1,
                        offset=arr.offset * width).astype(np.int64)
    data = np.frombuffer(bufs[2], dtype=np.uint8) if bufs[2] is not None else np.zeros(0, np.uint8)
    return off[:-1], np.diff(off), data


def hms_seconds(values) -> np.ndarray | None:
    """Seconds of ``H..H:MM:SS`` / ``H..H:MM:SS.fff`` strings; NaN where a
    cell has another shape (or is empty).  None for non-string input."""
    arr = single(values) if isinstance(values, (pa.Array, pa.ChunkedArray)) else values
    if not isinstance(arr, pa.Array) or not (pa.types.is_string(arr.type) or pa.types.is_large_string(arr.type)
                                             or arr.type == pa.string_view()):
        return None
    if arr.type == pa.string_view() and string_buffers(arr) is None:
        arr = arr.cast(pa.large_string())
    out = np.empty(len(arr))
    block = 1 << 18  # rows at a time: the temporaries of a block stay small on a large export
    for a in range(0, len(arr), block):
        out[a:a + block] = _hms_block(arr.slice(a, block))
    return out


def _hms_block(arr: pa.Array) -> np.ndarray:
    starts, lengths, data = string_buffers(arr)
    out = np.full(len(arr), np.nan)
    usable = valid_mask(arr) & (lengths >= 7) & (lengths <= MAX_HOUR_DIGITS + 7 + MAX_FRACTION_DIGITS)
    if not usable.any() or not data.size:
        return out
    # one length in every row (the usual case) needs no grouping of the rows by length
    uniform = bool(usable.all()) and int(lengths.min()) == int(lengths.max())
    for length in [int(lengths[0])] if uniform else np.flatnonzero(np.bincount(lengths[usable])):
        rows = np.arange(len(arr)) if uniform else np.flatnonzero(usable & (lengths == length))
        step = np.diff(starts)
        if len(rows) == len(arr) and (len(arr) == 1 or (step == step[0]).all()):
            # fixed-width cells at a fixed stride (back to back, or inline in string views: the usual
            # case): the bytes are the grid
            stride = int(step[0]) if len(arr) > 1 else int(length)
            grid = np.lib.stride_tricks.as_strided(data[starts[0]:], shape=(len(arr), int(length)),
                                                   strides=(stride, 1), writeable=False)
        else:
            grid = data[starts[rows][:, None] + np.arange(int(length))]
        _hms_rows(grid, rows, out)
    return out


def _hms_rows(grid: np.ndarray, rows: np.ndarray, out: np.ndarray) -> None:
    """Fill *out* at *rows* from the (rows x length) bytes of cells of one length."""
    length = grid.shape[1]
    # the hours are the digits before the first colon; cells of one length nearly always share it
    guess = bytes(grid[0]).find(b":")
    if guess >= 1 and (grid[:, guess] == _COLON).all():
        first = None
        groups = [guess]
    else:
        colon = grid == _COLON
        first = np.argmax(colon, axis=1)
        first[~colon.any(axis=1)] = -1
        del colon
        groups = np.flatnonzero(np.bincount(first + 1)) - 1
    for hd in groups:
        if hd < 1 or hd > min(length - 6, MAX_HOUR_DIGITS):
            continue
        tail = length - hd - 6  # 0, or '.f..' (a dot and at least one digit)
        if tail == 1 or tail > MAX_FRACTION_DIGITS + 1:
            continue
        sel = np.arange(len(grid)) if first is None else np.flatnonzero(first == hd)
        sub = grid if first is None else grid[sel]
        digits = sub - np.uint8(_ZERO)  # uint8: anything that is not a digit wraps to >= 10
        marks = (hd, hd + 3, hd + 6) if tail else (hd, hd + 3)
        ok = (digits[:, [k for k in range(length) if k not in marks]] < 10).all(axis=1) & (sub[:, hd + 3] == _COLON)
        # up to 5 hour digits the whole seconds fit 32 bits (fewer bytes per pass; the same integers)
        whole_type = np.int32 if hd <= 5 else np.int64
        hours = digits[:, 0].astype(whole_type)
        for k in range(1, hd):
            hours = hours * 10 + digits[:, k]
        ss = digits[:, hd + 4].astype(whole_type) * 10 + digits[:, hd + 5]
        whole = hours * 3600 + (digits[:, hd + 1].astype(whole_type) * 10 + digits[:, hd + 2]) * 60 + ss
        if tail:
            ok &= sub[:, hd + 6] == _DOT
            num = ss.astype(np.int64)
            for k in range(hd + 7, length):
                num = num * 10 + digits[:, k]
            sec = (whole - ss).astype("float64") + num / 10.0 ** (tail - 1)
        else:
            sec = whole.astype("float64")
        if first is None and len(rows) == len(out) and ok.all():
            out[:] = sec  # every cell read: no gather and scatter of row numbers
        else:
            out[rows[sel[ok]]] = sec[ok]


__all__ = ["hms_seconds", "string_buffers"]
