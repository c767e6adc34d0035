"""Arrow <-> numpy without pandas.

pyarrow imports pandas (0.3 s, half of a fast conversion's whole run) the
first time it meets a Python or numpy object it might have to treat as a
pandas one: ``pa.array(ndarray)``, ``Array.to_numpy()``, ``np.asarray(arr)``,
a Python scalar given to a compute function.  Converting a large export to
Parquet needs none of pandas, so the conversions on that path go through the
buffers instead: the same bytes, no copy where Arrow's layout is numpy's.
"""
from __future__ import annotations

import numpy as np
import pyarrow as pa

_NUMPY_TYPES = {np.dtype("float64"): pa.float64(), np.dtype("float32"): pa.float32(),
                np.dtype("int64"): pa.int64(), np.dtype("int32"): pa.int32(), np.dtype("int16"): pa.int16(),
                np.dtype("int8"): pa.int8(), np.dtype("uint64"): pa.uint64(), np.dtype("uint32"): pa.uint32(),
                np.dtype("uint16"): pa.uint16(), np.dtype("uint8"): pa.uint8()}

_ARROW_TYPES = {t: d for d, t in _NUMPY_TYPES.items()}


def single(arr) -> pa.Array:
    """One contiguous array of a (chunked) array."""
    if isinstance(arr, pa.ChunkedArray):
        return arr.combine_chunks() if arr.num_chunks != 1 else arr.chunk(0)
    return arr


def valid_mask(arr: pa.Array) -> np.ndarray:
    """Per row: True where *arr* holds a value (not null)."""
    arr = single(arr)
    n = len(arr)
    if arr.null_count == 0:
        return np.ones(n, dtype=bool)
    if pa.types.is_dictionary(arr.type):
        return valid_mask(arr.indices)
    bitmap = arr.buffers()[0]
    if bitmap is None:  # a null-typed array
        return np.zeros(n, dtype=bool)
    bits = np.unpackbits(np.frombuffer(bitmap, dtype=np.uint8), bitorder="little")
    return bits[arr.offset: arr.offset + n].astype(bool)


def to_numpy(arr, fill=None) -> np.ndarray:
    """A primitive numeric array as numpy: a read-only view of Arrow's own
    buffer when it has no nulls; nulls become NaN (floats) or *fill*.

    Raises ``TypeError`` for other types (the caller then takes pyarrow's
    own conversion)."""
    arr = single(arr)
    dtype = _ARROW_TYPES.get(arr.type)
    if dtype is None:
        raise TypeError(f"not a primitive numeric array: {arr.type}")
    data = arr.buffers()[1]
    values = np.frombuffer(data, dtype=dtype, count=len(arr), offset=arr.offset * dtype.itemsize) \
        if len(arr) else np.zeros(0, dtype=dtype)
    if arr.null_count:
        if fill is None:
            if dtype.kind != "f":
                raise TypeError("nulls in an integer array need a fill value")
            fill = np.nan
        values = values.copy()
        values[~valid_mask(arr)] = fill
    return values


def from_numpy(values: np.ndarray, mask: np.ndarray | None = None) -> pa.Array:
    """An Arrow array viewing a numeric (or bool) numpy array; *mask* True
    marks nulls."""
    values = np.ascontiguousarray(values)
    n = len(values)
    validity = None
    if mask is not None and mask.any():
        validity = pa.py_buffer(np.packbits(~np.asarray(mask, dtype=bool), bitorder="little"))
    if values.dtype == bool:
        return pa.Array.from_buffers(pa.bool_(), n, [validity, pa.py_buffer(np.packbits(values, bitorder="little"))])
    typ = _NUMPY_TYPES.get(values.dtype)
    if typ is None:
        raise TypeError(f"no Arrow type for numpy {values.dtype}")
    return pa.Array.from_buffers(typ, n, [validity, pa.py_buffer(values)])


def string_array(values: list[str]) -> pa.Array:
    """A small Arrow string array (dictionary labels) from Python strings."""
    encoded = [v.encode("utf-8") for v in values]
    offsets = np.zeros(len(encoded) + 1, dtype=np.int32)
    np.cumsum([len(b) for b in encoded], out=offsets[1:])
    return pa.Array.from_buffers(pa.string(), len(encoded), [None, pa.py_buffer(offsets),
                                                            pa.py_buffer(b"".join(encoded))])


def dictionary(codes: np.ndarray, labels: list[str]) -> pa.DictionaryArray:
    """A dictionary array of int32 *codes* (negative: null) into *labels*."""
    codes = np.asarray(codes)
    idx = from_numpy(codes.astype(np.int32), mask=codes < 0)
    return pa.DictionaryArray.from_arrays(idx, string_array(list(labels)))


__all__ = ["single", "valid_mask", "to_numpy", "from_numpy", "string_array", "dictionary"]
