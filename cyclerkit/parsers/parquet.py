"""Parquet: cyclerkit's cache format and BDF Parquet.

The canonical frame is stored with its :class:`~cyclerkit.schema.RecordMetadata`
as JSON under the schema metadata key ``cyclerkit``; re-reading it is an
order of magnitude faster than parsing the original text.
"""
from __future__ import annotations

import json
from pathlib import Path

from typing import TYPE_CHECKING

import pyarrow as pa
import pyarrow.parquet as pq

from .._io import atomic_path
from ..errors import ParseError
from ..schema import PREFERRED_LABELS, REQUIRED, RecordMetadata, canonical_order

if TYPE_CHECKING:
    import pandas as pd

META_KEY = b"cyclerkit"


def write_parquet(df: "pd.DataFrame | pa.Table", meta: RecordMetadata | None, path: str | Path, *,
                  compression: str = "none") -> Path:
    """Write the canonical frame and its metadata to *path* atomically.

    Parameters
    ----------
    compression
        Parquet codec.  The default ``"none"`` (dictionary-encoded pages, no
        codec) re-reads fastest - the point of a cache; ``"zstd"`` makes files
        about 4x smaller for archiving at roughly twice the read time.
    """
    table = df if isinstance(df, pa.Table) else pa.Table.from_pandas(df, preserve_index=False)
    md = dict(table.schema.metadata or {})
    if meta is not None:
        md[META_KEY] = meta.to_json().encode()
    table = table.replace_schema_metadata(md)
    with atomic_path(path) as tmp:
        # one row group: each column reads back as one contiguous chunk, so the
        # conversion to pandas is zero-copy (two groups cost a concatenating copy)
        # dictionary pages only for the dictionary-typed (categorical) columns: trying them on every
        # float column (pyarrow's default) costs most of the write time and is dropped for them anyway
        dictionary = [f.name for f in table.schema if pa.types.is_dictionary(f.type)]
        pq.write_table(table, tmp, compression=compression, row_group_size=max(table.num_rows, 1),
                       use_dictionary=dictionary or False)
    return Path(path)


def read_parquet(path: str | Path) -> tuple["pd.DataFrame", RecordMetadata]:
    """Read a cyclerkit / BDF Parquet file; returns ``(DataFrame, RecordMetadata)``."""
    path = Path(path)
    try:
        # ParquetFile.read keeps one chunk per row group (read_table splits
        # columns into many batches, which makes the pandas conversion copy)
        table = pq.ParquetFile(path, memory_map=True).read()
    except Exception as exc:  # pyarrow raises ArrowInvalid / OSError variants
        raise ParseError(str(path), f"cannot read Parquet file: {exc}") from exc
    md = table.schema.metadata or {}
    if META_KEY in md:
        meta = RecordMetadata.from_dict(json.loads(md[META_KEY]))
    else:
        meta = RecordMetadata(source_path=str(path), format="bdf_parquet")
    inverse = {v: k for k, v in PREFERRED_LABELS.items()}
    table = table.rename_columns([inverse.get(c, c) for c in table.column_names])
    missing = [c for c in REQUIRED if c not in table.column_names]
    if missing:
        raise ParseError(str(path), f"Parquet file lacks the required BDF column(s) {missing}")
    meta.extra["read_from"] = str(path)
    if META_KEY in md:  # our own file: already canonical, skip the reordering copy
        return table.to_pandas(split_blocks=True, self_destruct=True), meta
    return canonical_order(table.to_pandas(split_blocks=True, self_destruct=True)), meta
