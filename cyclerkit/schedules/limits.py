"""The cell's rating (where the safety limits come from) and what each file
format can hold, checked before anything is written.

Cell rating, in order of precedence (later wins): ``parameters.json``
(``capacity_Ah``, ``voltage_limits_V`` and an optional ``rating`` block
with the keys below), the ``[limits]`` table of the test TOML, a
``--limits limits.toml`` file (keys at the top level or under ``[cell]``),
then command-line values.  Keys::

    capacity_Ah
    voltage_min_V, voltage_max_V          operating window (CV voltage, cut-offs)
    max_charge_current_A, max_discharge_current_A      rating, A (magnitudes)
    max_charge_c_rate, max_discharge_c_rate            or as C-rates
    temperature_max_C, thermocouple                    temperature limit + channel
    safety_margin_V                        safety window = operating window
                                           widened by this (default 0.1 V)

The safety limits written on every step are the voltage window widened by
``safety_margin_V``, the rated currents x 1.05 (so a step at exactly the
rating does not trip on noise; profiles themselves must stay within the
rating), and the temperature limit when a thermocouple channel is named.  Nothing is guessed: a missing current rating
is an error that says where to give it.

Format limits (:data:`FORMAT_LIMITS`): documented facts where the reference
has them (Maccor's 3-digit step numbers, so <= 999 steps), otherwise the
most conservative values seen in files the vendor software accepted, as
parameters (``--max-rows``-style overrides through :func:`format_limits`).
A profile beyond them is refused with the offending time and value, or
with ``clip=True`` clipped and every clip reported.
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from .._io import read_config_text
from ..errors import ConfigError, DataError
from .model import Profile, SafetyLimits

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

DEFAULT_SAFETY_MARGIN_V = 0.1
#: the current safety limit trips at this multiple of the rating (Arbin's default safety scope is 105 %),
#: so that a step at exactly the rated current does not trip on measurement noise
CURRENT_SAFETY_FACTOR = 1.05

_RATING_KEYS = ("capacity_Ah", "voltage_min_V", "voltage_max_V", "max_charge_current_A",
                "max_discharge_current_A", "max_charge_c_rate", "max_discharge_c_rate",
                "temperature_max_C", "thermocouple", "safety_margin_V")


@dataclass(frozen=True)
class CellRating:
    """What the test may do to the cell (magnitudes; A, V, degC).

    ``origin`` maps each field to where it came from (file or option)."""

    capacity_Ah: float | None = None
    voltage_min_V: float | None = None
    voltage_max_V: float | None = None
    max_charge_current_A: float | None = None
    max_discharge_current_A: float | None = None
    temperature_max_C: float | None = None
    thermocouple: int | None = None
    safety_margin_V: float = DEFAULT_SAFETY_MARGIN_V
    origin: dict[str, str] = field(default_factory=dict)

    def require(self, *names: str) -> None:
        """Refuse with a message naming what is missing and where to give it."""
        missing = [n for n in names if getattr(self, n) is None]
        if missing:
            hint = {"max_charge_current_A": "max_charge_current_A (or max_charge_c_rate)",
                    "max_discharge_current_A": "max_discharge_current_A (or max_discharge_c_rate)"}
            raise DataError("missing cell rating: " + ", ".join(hint.get(m, m) for m in missing)
                            + ". Give it in --limits limits.toml ([cell] table), in the test TOML's [limits] "
                              "table, on the command line (--max-current-A, --v-min/--v-max, --capacity-Ah) "
                              "or as a 'rating' block in parameters.json; nothing was written")

    def safety(self) -> SafetyLimits:
        """The safety block every writer puts on every step."""
        self.require("voltage_min_V", "voltage_max_V", "max_charge_current_A", "max_discharge_current_A")
        return SafetyLimits(voltage_min_V=round(self.voltage_min_V - self.safety_margin_V, 6),
                            voltage_max_V=round(self.voltage_max_V + self.safety_margin_V, 6),
                            charge_current_max_A=round(CURRENT_SAFETY_FACTOR * self.max_charge_current_A, 6),
                            discharge_current_max_A=round(CURRENT_SAFETY_FACTOR * self.max_discharge_current_A, 6),
                            temperature_max_C=self.temperature_max_C if self.thermocouple else None,
                            thermocouple=self.thermocouple)


def _num(doc: dict, key: str, where: str) -> float | int | None:
    v = doc.get(key)
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: {key} must be a number, got {v!r}")
    if not math.isfinite(float(v)):
        raise ConfigError(f"{where}: {key} is {v} (NaN or infinite)")
    if key == "thermocouple":
        if int(v) != v or v < 1:
            raise ConfigError(f"{where}: thermocouple must be a channel number >= 1, got {v!r}")
        return int(v)
    if key in ("voltage_min_V", "voltage_max_V", "temperature_max_C"):
        return float(v)
    if v < 0 or (v == 0 and key != "safety_margin_V"):
        raise ConfigError(f"{where}: {key} must be > 0, got {v!r}")
    return float(v)


def rating_fields(doc: dict, where: str) -> dict[str, Any]:
    """The rating keys of one TOML table / JSON block, validated."""
    unknown = sorted(set(doc) - set(_RATING_KEYS) - {"cell"})
    if unknown:
        raise ConfigError(f"{where}: unknown limit keys {unknown} (expected some of {', '.join(_RATING_KEYS)})")
    return {k: _num(doc, k, where) for k in _RATING_KEYS if doc.get(k) is not None}


def read_limits_toml(path: str | Path) -> dict[str, Any]:
    """Read ``limits.toml`` (keys at the top level or under ``[cell]``)."""
    path = Path(path)
    try:
        doc = tomllib.loads(read_config_text(path, "limits file"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    cell = doc.get("cell", {})
    if not isinstance(cell, dict):
        raise ConfigError(f"{path}: [cell] must be a table")
    flat = {k: v for k, v in doc.items() if k != "cell"} | cell
    return rating_fields(flat, str(path))


def rating_from(parameters: dict | None = None, *layers: tuple[str, dict[str, Any]]) -> CellRating:
    """Combine the rating from ``parameters.json`` (dict) and later layers
    ``(origin, fields)``; C-rates are turned into currents with the capacity."""
    vals: dict[str, Any] = {}
    origin: dict[str, str] = {}

    def put(src: str, fields: dict[str, Any]) -> None:
        for k, v in fields.items():
            if v is not None:
                vals[k] = v
                origin[k] = src

    if parameters:
        src = str(parameters.get("_source", "parameters.json"))
        base: dict[str, Any] = {}
        if parameters.get("capacity_Ah"):
            base["capacity_Ah"] = float(parameters["capacity_Ah"])
        lim = parameters.get("voltage_limits_V")
        if lim and len(lim) == 2 and None not in lim:
            base["voltage_min_V"], base["voltage_max_V"] = float(lim[0]), float(lim[1])
        put(src, base)
        if isinstance(parameters.get("rating"), dict):
            put(src + " rating", rating_fields(parameters["rating"], src + " 'rating'"))
    for src, fields in layers:
        # a C-rate given later overrides a current given earlier, and vice versa
        for d in ("charge", "discharge"):
            if fields.get(f"max_{d}_c_rate") is not None:
                vals.pop(f"max_{d}_current_A", None)
            if fields.get(f"max_{d}_current_A") is not None:
                vals.pop(f"max_{d}_c_rate", None)
        put(src, fields)
    cap = vals.get("capacity_Ah")
    for d in ("charge", "discharge"):
        c = vals.pop(f"max_{d}_c_rate", None)
        if c is not None:
            if not cap:
                raise ConfigError(f"max_{d}_c_rate ({origin[f'max_{d}_c_rate']}) needs the cell capacity_Ah")
            vals[f"max_{d}_current_A"] = c * cap
            origin[f"max_{d}_current_A"] = f"{origin.pop(f'max_{d}_c_rate')} ({c:g} C x {cap:g} Ah)"
    if vals.get("voltage_min_V") is not None and vals.get("voltage_max_V") is not None \
            and not vals["voltage_min_V"] < vals["voltage_max_V"]:
        raise ConfigError(f"voltage_min_V {vals['voltage_min_V']} ({origin['voltage_min_V']}) must be below "
                          f"voltage_max_V {vals['voltage_max_V']} ({origin['voltage_max_V']})")
    return CellRating(**vals, origin=origin)


# --------------------------------------------------------------------------- format limits
@dataclass(frozen=True)
class FormatLimits:
    """What one target file can hold.

    ``max_steps``: steps in one file; ``max_rows``: rows of one profile file
    (more are split over several files and steps); ``min_segment_s``: the
    shortest profile segment; ``time_resolution_s``: step times are written
    on this grid; ``documented``: which of these are documented facts (the
    others are conservative defaults from accepted files, UNVERIFIED).
    """

    target: str
    max_steps: int | None = None
    max_rows: int | None = None
    min_segment_s: float | None = None
    time_resolution_s: float | None = None
    max_files: int | None = None
    profile: bool = True
    documented: tuple[str, ...] = ()
    note: str = ""


FORMAT_LIMITS: dict[str, FormatLimits] = {
    "maccor": FormatLimits("maccor", max_steps=999, max_rows=3750, min_segment_s=0.1, time_resolution_s=1.0,
                           documented=("max_steps",),
                           note="step numbers are 3-digit (<= 999 steps); MWF rows <= 3750 and segments >= 0.1 s "
                                "are the largest/shortest seen in accepted files (UNVERIFIED maxima)"),
    "arbin": FormatLimits("arbin", max_steps=None, max_rows=100_000, min_segment_s=0.1, time_resolution_s=0.001,
                          note="simulation-file points and minimum step are UNVERIFIED: conservative defaults"),
    "biologic": FormatLimits("biologic", max_steps=None, time_resolution_s=0.001, profile=False,
                             note="no verified Modulo Bat profile technique: full profiles are refused"),
    "neware": FormatLimits("neware", max_steps=None, time_resolution_s=0.001, profile=False,
                           note="no verified Neware SIM step: full profiles are refused"),
    "pybamm": FormatLimits("pybamm", profile=True),
    "csv": FormatLimits("csv", profile=True),
}


def format_limits(target: str, **overrides: Any) -> FormatLimits:
    """The limits of *target* with *overrides* (None values ignored)."""
    if target not in FORMAT_LIMITS:
        raise ConfigError(f"unknown export target {target!r} (expected {', '.join(FORMAT_LIMITS)})")
    return replace(FORMAT_LIMITS[target], **{k: v for k, v in overrides.items() if v is not None})


@dataclass
class ClipReport:
    """Every change made to fit a limit (``clip=True``), one entry per run of
    consecutive samples."""

    entries: list[dict[str, Any]] = field(default_factory=list)

    def add(self, **entry: Any) -> None:
        self.entries.append(entry)

    def lines(self) -> list[str]:
        return [e["message"] for e in self.entries]


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) index pairs of the True runs of *mask*."""
    if not mask.any():
        return []
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1)))


def check_profile_values(profile: Profile, *, charge_max: float, discharge_max: float, what: str,
                         clip: bool, report: ClipReport, label: str = "profile") -> Profile:
    """Refuse (or clip) profile values beyond ``[-discharge_max, +charge_max]``.

    Raises
    ------
    DataError
        Naming the first offending time and value and the limit.
    """
    v = profile.values
    hi, lo = v > charge_max, v < -discharge_max
    if not (hi.any() or lo.any()):
        return profile
    unit = "A" if profile.quantity == "current_A" else "W"
    if not clip:
        j = int(np.flatnonzero(hi | lo)[0])
        lim = charge_max if hi[j] else -discharge_max
        n = int(np.count_nonzero(hi | lo))
        raise DataError(f"{label}: {profile.quantity.split('_')[0]} {v[j]:.6g} {unit} at t = {profile.time_s[j]:g} s "
                        f"is beyond the {what} {lim:+.6g} {unit} ({n} sample(s) beyond; cyclerkit sign, + = charge). "
                        "Nothing written; use --clip to clip to the limit (each clip is reported)")
    for mask, lim in ((hi, charge_max), (lo, -discharge_max)):
        for a, b in _runs(mask):
            peak = float(v[a:b].max() if lim > 0 else v[a:b].min())
            report.add(kind="value", start_s=float(profile.time_s[a]), duration_s=float(profile.duration_s[a:b].sum()),
                       peak=peak, limit=lim,
                       message=f"{label}: clipped {peak:+.6g} {unit} to {lim:+.6g} {unit} ({what}) for "
                               f"{float(profile.duration_s[a:b].sum()):g} s from t = {float(profile.time_s[a]):g} s")
    return replace(profile, values=np.clip(v, -discharge_max, charge_max))


def check_profile_segments(profile: Profile, *, min_segment_s: float | None, target: str, clip: bool,
                           report: ClipReport, label: str = "profile") -> Profile:
    """Refuse (or, with *clip*, resample charge-conserving onto a grid of
    *min_segment_s*) segments shorter than the format's shortest segment."""
    if not min_segment_s:
        return profile
    d = profile.duration_s
    short = d < min_segment_s - 1e-9
    if not short.any():
        return profile
    if not clip:
        j = int(np.flatnonzero(short)[0])
        raise DataError(f"{label}: segment of {d[j]:g} s at t = {profile.time_s[j]:g} s is shorter than the "
                        f"{target} minimum of {min_segment_s:g} s ({int(short.sum())} such segment(s)). Nothing "
                        "written; use --clip to resample onto that grid (charge-conserving) or --min-segment-s")
    edges = np.concatenate([[0.0], np.cumsum(d)])
    q = np.concatenate([[0.0], np.cumsum(profile.values * d)])
    n = int(math.ceil(edges[-1] / min_segment_s - 1e-9))
    new_edges = np.minimum(min_segment_s * np.arange(n + 1), edges[-1])
    if new_edges[-1] - new_edges[-2] < min_segment_s - 1e-9 and n > 1:  # fold a short tail into the last
        new_edges = np.delete(new_edges, -2)
    q_new = np.interp(new_edges, edges, q)
    dur = np.diff(new_edges)
    report.add(kind="resolution", start_s=0.0, duration_s=float(edges[-1]), limit=min_segment_s,
               message=f"{label}: {int(short.sum())} segment(s) shorter than {min_segment_s:g} s; resampled "
                       f"(charge-conserving) to {len(dur)} segments of {min_segment_s:g} s for {target}")
    return Profile(profile.time_s[0] + new_edges[:-1], dur, np.diff(q_new) / dur, profile.quantity)
