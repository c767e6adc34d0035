"""cyclerkit: battery cycler data toolkit.

Sign convention everywhere: ``current_ampere > 0`` charges the cell (BDF).

The package is laid out as its data flow (see ``docs/DEVELOPING.md``)::

    parsers/ -> characterisation/ -> cell/ -> vehicle/ -> schedules/ -> reports/   (commands/ on top)

The names below are imported on first use, so ``import cyclerkit`` (and the
command line's ``--help``) stay fast.
"""
from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

from .errors import ConfigError, CyclerkitError, DataError, ParseError, UnknownFormatError  # noqa: F401

#: public name -> module that defines it
_LAZY = {
    "read": "cyclerkit.parsers",
    "detect": "cyclerkit.parsers",
    "formats": "cyclerkit.parsers",
    "RecordMetadata": "cyclerkit.schema",
    "characterise": "cyclerkit.characterisation.pipeline",
    "CharacterisationResult": "cyclerkit.characterisation.result",
    "CellModel": "cyclerkit.cell.model",
    "load_cycle": "cyclerkit.vehicle.drivecycles",
    "load_vehicle": "cyclerkit.vehicle.config",
    "simulate_drive": "cyclerkit.vehicle.drive",
    "procedure_from_profile": "cyclerkit.vehicle.procedure",
    "cycles": "cyclerkit.characterisation.cycles",
    "batch": "cyclerkit.archive.run",
}

__all__ = ["__version__", "CyclerkitError", "ParseError", "UnknownFormatError", "DataError", "ConfigError",
           *_LAZY]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'cyclerkit' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))
