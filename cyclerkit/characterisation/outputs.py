"""Writing a characterisation: parameters.json, CSV tables, the PyBaMM set, summary.txt.

Every file is written atomically (:func:`cyclerkit._io.atomic_path`: a
temporary name, then renamed), so an interrupted run never leaves a
half-written output.  Plots and reports are drawn by :mod:`cyclerkit.reports`.
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Protocol, Sequence

import pandas as pd

from .._io import atomic_path, write_text_atomic
from ..errors import DataError
from .report_data import write_report_data


class _Test(Protocol):
    label: str
    table: pd.DataFrame | None

    def pulses(self) -> pd.DataFrame: ...


class WritableResult(Protocol):
    """What :func:`write_outputs` needs of a :class:`.result.CharacterisationResult`
    (a protocol, so that the result can write itself without an import cycle)."""

    tests: Sequence[_Test]
    validation: pd.DataFrame
    flags: list[str]

    def to_parameters_dict(self) -> dict: ...

    def summary(self) -> str: ...


def write_outputs(result: WritableResult, out_dir: str | Path) -> list[Path]:
    """Write parameters.json, table_<T>.csv and pulses_<T>.csv per test, validation.csv, the
    PyBaMM parameter set and summary.txt into *out_dir*, each atomically; returns the paths.

    A PyBaMM set the tables cannot make is skipped with a flag in ``result.flags``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    params = result.to_parameters_dict()
    written.append(write_text_atomic(out / "parameters.json", json.dumps(params, indent=2)))
    for t in result.tests:
        if t.table is None:
            continue
        for name, frame in ((f"table_{t.label}.csv", t.table), (f"pulses_{t.label}.csv", t.pulses())):
            with atomic_path(out / name) as tmp:
                frame.to_csv(tmp, index=False, float_format="%.8g")
            written.append(out / name)
    if len(result.validation):
        with atomic_path(out / "validation.csv") as tmp:
            result.validation.to_csv(tmp, index=False, float_format="%.6g")
        written.append(out / "validation.csv")
    try:
        from ..cell.pybamm import write_pybamm
        written += write_pybamm(params, out)
    except DataError as exc:
        result.flags.append(f"PyBaMM export skipped: {exc}")
    written += write_report_data(result, out)
    written.append(write_text_atomic(out / "summary.txt", result.summary() + "\n"))
    return written
