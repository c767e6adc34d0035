"""cyclerkit: battery cycler data toolkit.

Sign convention everywhere: ``current_ampere > 0`` charges the cell (BDF).
"""
from __future__ import annotations

__version__ = "0.1.0"

from .errors import CyclerkitError, DataError, ParseError, UnknownFormatError, ConfigError  # noqa: F401
from .schema import RecordMetadata  # noqa: F401


def read(path, format=None, **kwargs):
    """Read a cycler export into ``(DataFrame, RecordMetadata)``.

    See :func:`cyclerkit.parsers.read`.
    """
    from .parsers import read as _read
    return _read(path, format=format, **kwargs)


def characterise(paths, **kwargs):
    """Characterise a cell from one or more test files.

    See :func:`cyclerkit.characterisation.characterise`.
    """
    from .characterisation import characterise as _characterise
    return _characterise(paths, **kwargs)
