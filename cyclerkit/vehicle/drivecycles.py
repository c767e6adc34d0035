"""Speed-time driving cycles: the built-in regulatory schedules and user CSVs.

A cycle is a uniformly sampled speed trace (SI units inside: s, m/s) with an
optional road grade.  Built-in cycles (1 Hz, see
``cyclerkit/data/drive_cycles/ATTRIBUTION.md`` for their origin and
verification): ``udds``, ``hwfet``, ``us06``, ``ftp75``, ``nedc``,
``wltc_class3a``, ``wltc_class3b``, ``jc08``, ``jp1015`` (aliases such as
``ftp-75``, ``wltc3b``, ``10-15`` are accepted).

User CSV layout (comma separated, ``#`` starts a comment line)::

    time_s,speed_kmh[,grade]
    0,0
    1,1.6
    ...

* time column: ``time_s`` (or ``time``), strictly uniform steps;
* speed column: the unit is part of the header, one of ``speed_kmh`` /
  ``speed_km_h`` / ``speed_kph``, ``speed_mph``, ``speed_m_per_s`` /
  ``speed_m_s`` / ``speed_mps``;
* optional grade: ``grade`` (rise/run, e.g. 0.02), ``grade_percent`` or
  ``grade_rad``.

Headers are compared case-insensitively after turning every run of
non-alphanumerics into ``_``, so ``Time(s)`` / ``Speed(mph)`` (BEEP, tab
separated), ``"Test Time, secs","Target Speed, mph"`` (EPA) and FASTSim's
``cycSecs,cycMps,cycGrade`` files are read as they are.

Validation errors (:class:`cyclerkit.errors.ParseError`) name the file, the
line and the column.

References
----------
US EPA dynamometer schedules (40 CFR 86 App. I); UN GTR 15 (WLTC); UNECE R83
(NEDC); METHOD.md section 5.
"""
from __future__ import annotations

import csv
import math
import numbers
import re
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import ConfigError, ParseError

#: km/h and mph in m/s.
KMH = 1.0 / 3.6
MPH = 0.44704

_SPEED_UNITS: dict[str, float] = {
    "speed_kmh": KMH, "speed_km_h": KMH, "speed_kph": KMH,
    "speed_mph": MPH,
    "speed_m_per_s": 1.0, "speed_m_s": 1.0, "speed_mps": 1.0,
}
# FASTSim's cycle files (cycSecs, cycMps, cycGrade) and exports that spell the
# unit out ("Target Speed, mph", "Speed(mph)") are read too
for _prefix in ("target_", "vehicle_"):
    for _k, _f in list(_SPEED_UNITS.items()):
        _SPEED_UNITS[_prefix + _k] = _f
_SPEED_UNITS["cycmps"] = 1.0
_GRADE_COLUMNS = ("grade", "grade_percent", "grade_rad", "cycgrade")


def _normalise_header(h: str) -> str:
    """'Target Speed, mph' -> 'target_speed_mph', 'Time(s)' -> 'time_s'."""
    return re.sub(r"[^a-z0-9]+", "_", h.strip().lower()).strip("_")


def _is_time(c: str) -> bool:
    return c in ("time_s", "time", "t_s", "cycsecs") or bool(
        re.fullmatch(r"(test_|elapsed_)?time_(s|sec|secs|seconds)", c))

#: Built-in cycle name -> file stem in ``cyclerkit/data/drive_cycles``.
BUILTIN: dict[str, str] = {
    "udds": "udds", "hwfet": "hwfet", "us06": "us06", "ftp75": "ftp75",
    "nedc": "nedc", "wltc_class3a": "wltc_class3a", "wltc_class3b": "wltc_class3b",
    "jc08": "jc08", "jp1015": "jp1015",
}
_ALIASES: dict[str, str] = {
    "ftp-75": "ftp75", "ftp": "ftp75", "la4": "udds", "ftp72": "udds", "ftp-72": "udds",
    "hwy": "hwfet", "wltc3a": "wltc_class3a", "wltc3b": "wltc_class3b", "wltc": "wltc_class3b",
    "wltc-3a": "wltc_class3a", "wltc-3b": "wltc_class3b", "10-15": "jp1015", "10_15": "jp1015",
    "1015": "jp1015", "japan1015": "jp1015",
}


@dataclass(frozen=True)
class DriveCycle:
    """A uniformly sampled speed-time trace.

    Attributes
    ----------
    name
        Cycle name (built-in name or file stem).
    time_s
        Sample times, s, uniform step, starting at 0.
    speed_m_s
        Target vehicle speed at each sample, m/s (>= 0).
    grade
        Road grade at each sample as rise/run (tan alpha); zeros if absent.
    source
        Where the trace came from (file path or ``builtin:<name>``).
    repetitions
        How many back-to-back copies of the base trace this is.
    """

    name: str
    time_s: np.ndarray
    speed_m_s: np.ndarray
    grade: np.ndarray = field(default=None)  # type: ignore[assignment]
    source: str = ""
    repetitions: int = 1

    def __post_init__(self) -> None:
        t = np.asarray(self.time_s, dtype=float)
        v = np.asarray(self.speed_m_s, dtype=float)
        g = np.zeros_like(v) if self.grade is None else np.asarray(self.grade, dtype=float)
        if t.ndim != 1 or t.shape != v.shape or g.shape != v.shape:
            raise ValueError("time_s, speed_m_s and grade must be 1-D arrays of equal length")
        object.__setattr__(self, "time_s", t)
        object.__setattr__(self, "speed_m_s", v)
        object.__setattr__(self, "grade", g)

    @property
    def dt_s(self) -> float:
        """Sample step, s."""
        return float(self.time_s[1] - self.time_s[0]) if self.time_s.size > 1 else 1.0

    @property
    def duration_s(self) -> float:
        return float(self.time_s[-1] - self.time_s[0])

    @property
    def distance_m(self) -> float:
        """Trapezoidal distance, m."""
        return float(np.sum(0.5 * (self.speed_m_s[1:] + self.speed_m_s[:-1]) * np.diff(self.time_s)))

    def repeat(self, n: int) -> "DriveCycle":
        """*n* back-to-back copies; the shared end/start sample is not duplicated
        (every trace starts and ends at rest), so the duration is n x the base.
        """
        if isinstance(n, bool) or not isinstance(n, numbers.Real) or not float(n).is_integer() or n < 1:
            raise ConfigError(f"{self.name}: repeat count must be a whole number >= 1, got {n!r}")
        n = int(n)
        if n == 1:
            return self
        dt = self.dt_s
        v0 = self.speed_m_s
        join = math.isclose(v0[0], v0[-1], abs_tol=1e-12)
        body_v = v0[1:] if join else v0
        body_g = self.grade[1:] if join else self.grade
        v = np.concatenate([v0] + [body_v] * (n - 1))
        g = np.concatenate([self.grade] + [body_g] * (n - 1))
        t = self.time_s[0] + dt * np.arange(v.size)
        return DriveCycle(self.name, t, v, g, self.source, self.repetitions * n)


def available_cycles() -> list[str]:
    """Names of the built-in cycles whose data file is installed."""
    root = resources.files("cyclerkit").joinpath("data", "drive_cycles")
    return [name for name, stem in BUILTIN.items() if root.joinpath(f"{stem}.csv").is_file()]


def _canonical_name(name: str) -> str | None:
    key = name.strip().lower().replace(" ", "")
    if key in BUILTIN:
        return key
    return _ALIASES.get(key)


def load_cycle(name_or_path: str | Path, *, repeat: int = 1) -> DriveCycle:
    """A built-in cycle by name, or a user CSV by path, repeated *repeat* times.

    Raises
    ------
    ParseError
        Unknown name, unreadable or invalid file (the message names file,
        line and column).
    """
    text = str(name_or_path)
    canon = _canonical_name(text) if not Path(text).suffix else None
    if canon is not None:
        ref = resources.files("cyclerkit").joinpath("data", "drive_cycles", f"{BUILTIN[canon]}.csv")
        if not ref.is_file():
            raise ParseError(None, f"built-in cycle {canon!r} is not installed (missing data file)")
        with resources.as_file(ref) as p:
            cyc = read_cycle_csv(p, name=canon)
        cyc = DriveCycle(canon, cyc.time_s, cyc.speed_m_s, cyc.grade, f"builtin:{canon}")
    else:
        path = Path(text)
        if not path.exists():
            raise ParseError(path, "no such cycle file, and not a built-in cycle name; built-in: "
                             + ", ".join(available_cycles()))
        cyc = read_cycle_csv(path)
    return cyc.repeat(repeat)


def read_cycle_csv(path: str | Path, *, name: str | None = None,
                   rel_tol: float = 1e-6) -> DriveCycle:
    """Read and validate a speed-time CSV (layout in the module docstring).

    Parameters
    ----------
    path
        CSV file.
    name
        Cycle name; defaults to the file stem.
    rel_tol
        Allowed relative deviation of each time step from the first one.

    Raises
    ------
    ParseError
        Missing time/speed column, a non-numeric or NaN value, negative speed,
        a time gap / non-uniform or non-increasing step, fewer than 2 rows.
    """
    path = Path(path)
    try:
        raw = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(path, f"cannot read cycle file: {exc}") from exc
    lines = [(k, ln.strip()) for k, ln in enumerate(raw.splitlines(), start=1)
             if ln.strip() and not ln.strip().startswith("#")]
    if not lines:
        raise ParseError(path, "empty cycle file; expected a header such as 'time_s,speed_kmh'")
    # tab-separated exports (BEEP, EPA) as well as comma- or semicolon-separated CSV
    head = lines[0][1]
    delim = "\t" if "\t" in head else ";" if head.count(";") > head.count(",") else ","
    rows: list[tuple[int, list[str]]] = [(k, next(csv.reader([ln], delimiter=delim))) for k, ln in lines]
    header_line, header = rows[0]
    cols = [_normalise_header(h) for h in header]
    orig = [h.strip() for h in header]  # error messages name the column as written
    tcol = next((i for i, c in enumerate(cols) if _is_time(c)), None)
    if tcol is None:
        raise ParseError(path, "no time column; expected 'time_s'", line=header_line)
    scol = next((i for i, c in enumerate(cols) if c in _SPEED_UNITS), None)
    if scol is None:
        plain = [c for c in cols if "speed" in c or c in ("v", "velocity")]
        hint = f" (found {plain[0]!r}: the unit must be in the header)" if plain else ""
        raise ParseError(path, "no speed column with a unit; expected one of "
                         + ", ".join(_SPEED_UNITS) + hint, line=header_line)
    gcol = next((i for i, c in enumerate(cols) if c in _GRADE_COLUMNS), None)
    factor = _SPEED_UNITS[cols[scol]]

    data = rows[1:]
    if len(data) < 2:
        raise ParseError(path, "a cycle needs at least 2 data rows")
    n = len(data)
    t = np.empty(n)
    v = np.empty(n)
    g = np.zeros(n)
    for k, (lineno, fields) in enumerate(data):
        for idx, arr in ((tcol, t), (scol, v)) + (((gcol, g),) if gcol is not None else ()):
            if idx >= len(fields):
                raise ParseError(path, "missing value", line=lineno, column=orig[idx])
            try:
                val = float(fields[idx])
            except ValueError:
                raise ParseError(path, f"not a number: {fields[idx]!r}", line=lineno,
                                 column=orig[idx]) from None
            if not math.isfinite(val):
                raise ParseError(path, f"value is {fields[idx].strip()} (NaN/inf not allowed)",
                                 line=lineno, column=orig[idx])
            arr[k] = val
        if v[k] < 0:
            raise ParseError(path, f"negative speed {v[k]:g}", line=lineno, column=orig[scol])
    dts = np.diff(t)
    dt0 = dts[0]
    if not dt0 > 0:
        raise ParseError(path, f"time does not increase ({t[0]:g} -> {t[1]:g})",
                         line=data[1][0], column=orig[tcol])
    bad = np.flatnonzero(np.abs(dts - dt0) > rel_tol * dt0)
    if bad.size:
        k = int(bad[0]) + 1
        kind = ("time goes backwards or repeats" if dts[k - 1] <= 0 else
                "gap in time" if dts[k - 1] > dt0 else "non-uniform time step")
        raise ParseError(path, f"{kind}: step {dts[k - 1]:g} s from {t[k - 1]:g} s, expected "
                         f"a uniform {dt0:g} s (resample the cycle first)",
                         line=data[k][0], column=orig[tcol])
    if gcol is not None:
        gname = cols[gcol]
        if gname == "grade_percent":
            g = g / 100.0
        elif gname == "grade_rad":
            g = np.tan(g)
        if np.any(np.abs(g) > 1.0):
            k = int(np.flatnonzero(np.abs(g) > 1.0)[0])
            raise ParseError(path, "grade above 100 % (expected rise/run, e.g. 0.02)",
                             line=data[k][0], column=orig[gcol])
    return DriveCycle(name or path.stem, t - t[0], v * factor, g, str(path))


def cycle_summary(cycle: DriveCycle) -> dict[str, float]:
    """Duration, distance, max / mean speed and acceleration extremes of a cycle
    (SI units; mean speed over the whole duration including idle)."""
    a = np.diff(cycle.speed_m_s) / np.diff(cycle.time_s)
    dur = cycle.duration_s
    return {
        "duration_s": dur,
        "distance_m": cycle.distance_m,
        "v_max_m_s": float(cycle.speed_m_s.max()),
        "v_mean_m_s": cycle.distance_m / dur if dur > 0 else 0.0,
        "a_max_m_s2": float(a.max()) if a.size else 0.0,
        "a_min_m_s2": float(a.min()) if a.size else 0.0,
    }
