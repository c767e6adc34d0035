"""Generic delimited text with a user column map (placeholder)."""
from __future__ import annotations


def read_generic_csv(path, column_map, *, tz="UTC"):
    raise NotImplementedError
