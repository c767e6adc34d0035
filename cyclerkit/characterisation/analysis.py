"""What the characterisation computes for one test (one temperature): :class:`TestAnalysis`.

A test is one or more input files at one temperature, concatenated in time
(:mod:`.inputs`).  Each stage of :func:`cyclerkit.characterisation.characterise`
fills one field (steps, capacity, SOC, OCV points, R0 points, RC fits,
spectra, table); a stage that failed under ``partial=True`` leaves its field
None and says why in ``flags``.
"""
from __future__ import annotations

import html
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..errors import DataError, UsageError
from ..schema import RecordMetadata
from .rc_result import RelaxationFit
from .thermal import ThermalFit


def tlabel(temperature_C: float) -> str:
    """File-name label of a temperature: ``25C``, ``-10C``, ``2p5C``."""
    r = round(temperature_C)
    return f"{r:d}C" if abs(temperature_C - r) < 0.05 else f"{temperature_C:.1f}C".replace(".", "p")


def rc_columns(n_rc: int) -> list[str]:
    """Table columns of the RC pairs: ``r1_ohm, c1_F, tau1_s, r2_ohm, ...``."""
    cols = []
    for k in range(1, n_rc + 1):
        cols += [f"r{k}_ohm", f"c{k}_F", f"tau{k}_s"]
    return cols


def short_names(files: list[str], *, keep: int = 3, width: int = 48) -> str:
    """The first *keep* file names (without folders, each cut to *width* characters)."""
    names = []
    for f in files[:keep]:
        n = Path(str(f)).name or str(f)
        names.append(n if len(n) <= width else n[: width - 3] + "...")
    more = f", ... (+{len(files) - keep})" if len(files) > keep else ""
    return ", ".join(names) + more


@dataclass(repr=False)
class TestAnalysis:
    """Everything computed for one test (one temperature).

    ``df`` is the (concatenated) record; ``file_index`` gives, per row, the
    index into the inputs of :func:`characterise` (``result.source_files``).
    Tables are DataFrames as returned by the per-file analyses (None where a
    stage failed under ``partial=True``).  ``rc_fit_objects`` holds the lmfit
    fit behind each row of ``rc_fits`` (by rest step number), for
    :meth:`RelaxationFit.report`; ``metadata`` what the reader learnt about
    each file of the test (cell id, channel, start time, ...).
    """

    __test__ = False              # not a pytest test class, despite the name

    temperature_C: float
    temperature_source: str
    files: list[str]
    df: pd.DataFrame
    file_index: np.ndarray
    steps: pd.DataFrame | None = None
    protocol: Any = None
    capacity: Any = None
    soc: np.ndarray | None = None
    ocv_points: pd.DataFrame | None = None
    r0_points: pd.DataFrame | None = None
    rc_fits: pd.DataFrame | None = None
    arx_fits: pd.DataFrame | None = None
    fast_fits: pd.DataFrame | None = None
    #: pulse-set fits (:mod:`.rc_pulse_set`): one row per set, and the fit behind each row
    set_fits: pd.DataFrame | None = None
    set_fit_objects: dict[int, Any] = field(default_factory=dict)
    #: the fits the table's RC pairs come from ("relaxation fits" / "pulse-set fits")
    rc_family: str = ""
    #: the OCV between the rests of each pulse set as its fit found it (:func:`.pulse_sets.set_ocv_curves`)
    set_ocv_curves: list[dict[str, Any]] = field(default_factory=list)
    #: current dependence found in this test (:class:`.current.CurrentDependence`), else None; the
    #: tables then hold the lowest C-rate's points and ``*_all`` keep every point
    current: Any = None
    #: per analysed rest: measured, model-as-measured and analytic bandwidth (:mod:`.bandwidth`)
    rest_bandwidths: pd.DataFrame | None = None
    r0_points_all: pd.DataFrame | None = None
    rc_fits_all: pd.DataFrame | None = None
    set_fits_all: pd.DataFrame | None = None
    spectra: pd.DataFrame | None = None
    table: pd.DataFrame | None = None
    thermal: ThermalFit | None = None
    temperature_column: str | None = None
    #: OCV at SOC 0 / 1 where the SOC was anchored at the voltage limits (V), else None
    ocv_at_0_V: float | None = None
    ocv_at_1_V: float | None = None
    flags: list[str] = field(default_factory=list)
    rc_fit_objects: dict[int, RelaxationFit] = field(default_factory=dict)
    metadata: list[RecordMetadata] = field(default_factory=list)

    @property
    def label(self) -> str:
        return tlabel(self.temperature_C)

    def pulses(self) -> pd.DataFrame:
        """Every RC fit of this test (see :func:`pulses_table`)."""
        return pulses_table(self)

    def to_dataframe(self) -> pd.DataFrame:
        """A copy of the parameter table (one row per SOC; empty when no table was built)."""
        return self.table.copy() if self.table is not None else pd.DataFrame(columns=["temperature_C", "soc"])

    @property
    def fits(self) -> pd.DataFrame:
        """The lmfit RC fits of this test, one row per rest (see :func:`fits_table`)."""
        return fits_table(self)

    def fit_report(self, soc: float | None = None, *, branch: str | None = None, step: int | None = None) -> str:
        """lmfit-style report of the RC fit nearest *soc* (fraction; default 0.5).

        Parameters
        ----------
        soc : float, optional
            SOC (fraction) of the fit wanted: the fit whose rest is nearest is reported.
        branch : {"charge", "discharge"}, optional
            Only fits after a pulse of this direction.
        step : int, optional
            The fit of this rest step (``step`` column of :attr:`fits`) instead.

        Returns
        -------
        str
            A header naming temperature (degC), SOC, pulse and rest, then
            :meth:`RelaxationFit.report` (values +/- standard errors, quality,
            parameters at a bound).
        """
        f = fits_table(self)
        if branch is not None:
            if branch not in ("charge", "discharge"):
                raise UsageError(f"branch must be 'charge' or 'discharge' (got {branch!r})")
            f = f[f["branch"] == branch]
        f = f[f["has_report"]] if len(f) else f
        if step is not None:
            f = f[f["step"] == int(step)]
        if not len(f):
            what = f"rest step {step}" if step is not None else (f"{branch} " if branch else "") + "RC fit"
            raise DataError(f"{self.label} test: no {what} to report "
                            f"({len(self.rc_fit_objects)} fitted rests in this test)")
        target = 0.5 if soc is None else float(soc)
        row = f.iloc[int(np.argmin(np.abs(f["soc"].to_numpy(float) - target)))]
        fit = self.rc_fit_objects[int(row["step"])]
        head = [f"RC fit at {self.temperature_C:.1f} degC, SOC {row['soc']:.3f} ({row['branch']} pulse of "
                f"{row['pulse_current_A']:.4g} A for {row['pulse_duration_s']:.4g} s; rest step {int(row['step'])} "
                f"of {row['rest_s']:.4g} s); {short_names(self.files)}"]
        if self.rc_fits is not None and "r1_ohm_raw" in self.rc_fits.columns:
            head.append(f"(values as fitted, at the cell temperature of the rest; the table refers them to "
                        f"{self.temperature_C:.1f} degC with the fitted activation energies)")
        return "\n".join(head + [fit.report()])

    def _repr_html_(self) -> str:
        cap = getattr(self.capacity, "capacity_Ah", None)
        rows = [("temperature", f"{self.temperature_C:.1f} degC ({self.temperature_source})"),
                ("files", short_names(self.files, keep=5)),
                ("cell", ", ".join(dict.fromkeys(str(m.cell_id) for m in self.metadata if m.cell_id)) or "n/a"),
                ("rows", f"{len(self.df):,}"),
                ("protocol", str(getattr(self.protocol, "kind", "n/a"))),
                ("capacity in this test", f"{cap:.4g} Ah" if cap is not None and np.isfinite(cap) else "n/a"),
                ("RC fits", str(0 if self.rc_fits is None else len(self.rc_fits))),
                ("table", f"{0 if self.table is None else len(self.table)} SOC points"),
                ("flags", str(len(self.flags)))]
        return html_table(f"TestAnalysis {self.label}", rows)

    def __repr__(self) -> str:
        def n(x) -> int:
            return 0 if x is None else len(x)
        cap = getattr(self.capacity, "capacity_Ah", None)
        cap_s = f"{cap:.4g} Ah" if cap is not None and np.isfinite(cap) else "n/a"
        return (f"<TestAnalysis {self.label}: {self.temperature_C:.1f} degC ({self.temperature_source}); "
                f"{len(self.files)} file(s): {short_names(self.files)}; {len(self.df):,} rows; "
                f"protocol {getattr(self.protocol, 'kind', 'n/a')}; capacity in this test {cap_s}; "
                f"{n(self.ocv_points)} OCV points, {n(self.r0_points)} R0 edges, {n(self.rc_fits)} RC fits; "
                f"table {n(self.table)} SOC points; {len(self.flags)} flag(s)>")


def html_table(caption: str, rows: list[tuple[str, str]]) -> str:
    """A small two-column HTML table; every string escaped (file names and cell ids come from data files)."""
    body = "".join(f"<tr><th style='text-align:left'>{html.escape(k)}</th><td style='text-align:left'>"
                   f"{html.escape(v)}</td></tr>" for k, v in rows)
    return f"<table><caption>{html.escape(caption)}</caption>{body}</table>"


def fits_table(test: TestAnalysis) -> pd.DataFrame:
    """The lmfit RC fits of *test*: one row per rest with ``temperature_C`` (the test's, degC),
    ``soc``, ``branch`` (direction of the pulse), ``step`` (the rest), the fitted values and
    ``has_report`` (a :meth:`TestAnalysis.fit_report` is available); the cell temperature
    R1 was measured at (over the pulse before the rest, weighted by the pair's memory), where
    measured and corrected for, is ``point_temperature_C`` (R2's ``temperature_r2_C``)."""
    f = test.rc_fits
    if f is None or not len(f):
        return pd.DataFrame(columns=["temperature_C", "soc", "branch", "step", "has_report"])
    g = f.copy().rename(columns={"temperature_C": "point_temperature_C"})
    g.insert(0, "temperature_C", test.temperature_C)
    g.insert(list(g.columns).index("soc") + 1 if "soc" in g.columns else 1, "branch",
             g["direction"].astype(str) if "direction" in g.columns else "")
    g["has_report"] = [int(s) in test.rc_fit_objects for s in g["step"]]
    return g


def pulses_table(test: TestAnalysis) -> pd.DataFrame:
    """Every RC fit of a test, lmfit and ARX in long format (``method`` column),
    joined with the measured bandwidth of the same rest and the R0 at its edge."""
    parts = []
    lm = test.rc_fits_all if test.rc_fits_all is not None else test.rc_fits
    for name, f in (("lmfit", lm), ("arx", test.arx_fits)):
        if f is not None and len(f):
            g = f.copy().rename(columns={"method": "fit_method", "temperature_C": "point_temperature_C"})
            g.insert(0, "method", name)
            parts.append(g)
    if not parts:
        return pd.DataFrame(columns=["method", "step", "soc", "direction"])
    p = pd.concat(parts, ignore_index=True, sort=False)
    sp = test.spectra
    if sp is not None and len(sp) and "step" in p.columns:
        p = p.merge(sp[["step", "bandwidth_Hz", "tau_min_s", "dt_s", "limit"]].rename(
            columns={"dt_s": "spectrum_dt_s", "limit": "bandwidth_limit"}), on="step", how="left")
    p.insert(0, "temperature_C", test.temperature_C)
    return p
