"""Exceptions raised by cyclerkit.

Every error a user can provoke with bad input is a :class:`CyclerkitError`
whose message names the file, and where known the line or column, and what
was expected.  The CLI prints ``cyclerkit: error: <message>`` and exits
non-zero; a Python traceback is shown only with ``--debug``.
"""
from __future__ import annotations

from pathlib import Path


class CyclerkitError(Exception):
    """Base class for all errors cyclerkit reports to its users."""


class ParseError(CyclerkitError, ValueError):
    """A file could not be read as the format it was taken for.

    Parameters
    ----------
    path
        File being read.
    message
        What was wrong and what was expected.
    line
        1-based line number in the file, where known.
    column
        Column header (or 1-based index), where known.
    """

    def __init__(self, path: str | Path | None, message: str, *, line: int | None = None,
                 column: str | int | None = None) -> None:
        self.path = None if path is None else str(path)
        self.line = line
        self.column = column
        self.reason = message
        where = self.path or "<input>"
        if line is not None:
            where += f" line {line}"
        if column is not None:
            where += f" column {column!r}"
        super().__init__(f"{where}: {message}")


class UnknownFormatError(ParseError):
    """Content detection found no reader for the file."""


class DataError(CyclerkitError, ValueError):
    """The data were read but do not contain what an analysis needs
    (no rests, no pulses, a single temperature asked to give Ea, ...)."""


class ConfigError(CyclerkitError, ValueError):
    """A configuration file (vehicle TOML, column map, ...) is missing a
    field or holds an unphysical value; the message names the field."""
