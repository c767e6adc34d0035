"""Driving-phase statistics, current statistics and current scaling.

Phase rule (all thresholds are parameters, and every result states them)::

    standing      both ends of the interval at speed <= v_stand
    accelerating  moving and a >  +a_cruise
    decelerating  moving and a <  -a_cruise
    cruising      moving and |a| <= a_cruise
    braking       battery current > 0 (CHARGING, cyclerkit sign), i.e. the
                  regeneration exceeds the accessory load

with a = (v_k+1 - v_k)/dt per interval (``difference="forward"``) after an
optional centred moving average of the speed over ``smoothing_window_s``.
``difference="central"`` classifies samples instead of intervals, using
``numpy.gradient`` (each sample weighted by the step; standing = v <= v_stand
and a = 0).

On the raw 1 Hz UDDS trace the default rule (v_stand = 0, a_cruise = 0.1
m/s^2, no smoothing, forward difference) gives total 1369 / standing 241 /
accelerating 447 / cruising 295 / decelerating 386 s.  The paper's Table 1
(standing 189, accelerating 506, cruising 247, decelerating 427, braking
271 s) cannot be obtained from the raw trace with any v = 0 rule (it has 241
stationary seconds): it must come from a processed trace (reference notes
section 10).  The named rule set ``"paper-table1"`` (:data:`PHASE_RULES`: a
centred 9-s moving average of the speed, standing below 0.5 m/s at both
interval ends, |a| > 0.08 m/s^2 accelerating / decelerating, forward
difference) gives 190 / 498 / 253 / 428 s, within 8 s of every phase of
Table 1; it is a fit of three thresholds to three independent counts, not
evidence of the paper's procedure (a driver model that lags and smooths the
trace would give the same effect).

Currents follow the cyclerkit sign: > 0 charges.  "Charge throughput" is
the integral of |I| dt (both directions); the charge / discharge parts are
given separately.

References
----------
METHOD.md section 6; reference notes schedules_and_cycles.md section 10.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import pandas as pd

from ..errors import ConfigError, DataError

STANDING, ACCELERATING, CRUISING, DECELERATING = 0, 1, 2, 3
PHASE_NAMES = ("standing", "accelerating", "cruising", "decelerating")


@dataclass(frozen=True)
class PhaseThresholds:
    """Parameters of the phase rule (see module docstring).

    Attributes
    ----------
    v_stand_m_s
        Standing if the speed at both interval ends is <= this, m/s.
    a_cruise_m_s2
        Cruising if |a| <= this while moving, m/s^2.
    smoothing_window_s
        Centred moving-average window applied to the speed first, s
        (<= the sample step: none).
    difference
        ``"forward"`` (intervals) or ``"central"`` (samples).
    """

    v_stand_m_s: float = 0.0
    a_cruise_m_s2: float = 0.1
    smoothing_window_s: float = 1.0
    difference: str = "forward"
    name: str = ""

    def __post_init__(self) -> None:
        if self.v_stand_m_s < 0:
            raise ConfigError(f"v_stand_m_s must be >= 0, got {self.v_stand_m_s}")
        if self.a_cruise_m_s2 < 0:
            raise ConfigError(f"a_cruise_m_s2 must be >= 0, got {self.a_cruise_m_s2}")
        if self.smoothing_window_s <= 0:
            raise ConfigError(f"smoothing_window_s must be > 0, got {self.smoothing_window_s}")
        if self.difference not in ("forward", "central"):
            raise ConfigError(f"difference must be 'forward' or 'central', got {self.difference!r}")

    def describe(self) -> dict[str, Any]:
        """The thresholds plus a one-line statement of the rule (for stats.json)."""
        d = asdict(self)
        unit = "interval" if self.difference == "forward" else "sample"
        d["rule"] = ((f"rule set {self.name!r}: " if self.name else "") + f"per {unit}: standing if speed <= {self.v_stand_m_s:g} m/s "
                     + ("at both ends" if self.difference == "forward" else "and a = 0")
                     + f"; else accelerating if a > {self.a_cruise_m_s2:g} m/s^2, decelerating if "
                     f"a < -{self.a_cruise_m_s2:g}, cruising otherwise; a by {self.difference} "
                     f"difference of the speed"
                     + (f" smoothed by a centred {self.smoothing_window_s:g} s moving average"
                        if self.smoothing_window_s > 1.0 else " (no smoothing)")
                     + "; braking if the battery current is > 0 (charging)")
        return d


#: Named phase rule sets: ``"raw"`` (the default rule on the raw trace) and
#: ``"paper-table1"`` (reproduces the paper's Table 1 on UDDS within 8 s per
#: phase, module docstring).
PHASE_RULES: dict[str, PhaseThresholds] = {
    "raw": PhaseThresholds(name="raw"),
    "paper-table1": PhaseThresholds(v_stand_m_s=0.5, a_cruise_m_s2=0.08, smoothing_window_s=9.0,
                                    name="paper-table1"),
}


def phase_rule(name: str, **overrides: float | str | None) -> PhaseThresholds:
    """The named rule set *name* with any non-None *overrides* of its fields
    (``v_stand_m_s``, ``a_cruise_m_s2``, ``smoothing_window_s``, ``difference``).

    Raises
    ------
    ConfigError
        Unknown name (the valid ones are listed).
    """
    if name not in PHASE_RULES:
        raise ConfigError(f"phase rule {name!r}: expected one of {', '.join(PHASE_RULES)}")
    base = PHASE_RULES[name]
    changes = {k: v for k, v in overrides.items() if v is not None}
    if not changes:
        return base
    return replace(base, **changes, name=f"{name} (modified: {', '.join(f'{k}={v}' for k, v in changes.items())})")


def smooth_speed(time_s: np.ndarray, speed_m_s: np.ndarray, window_s: float) -> np.ndarray:
    """Centred moving average over *window_s* (odd number of samples, edges
    averaged over the available samples)."""
    v = np.asarray(speed_m_s, float)
    dt = float(np.median(np.diff(time_s))) if len(time_s) > 1 else 1.0
    n = int(round(window_s / dt))
    if n <= 1:
        return v
    if n % 2 == 0:
        n += 1
    k = np.ones(n)
    return np.convolve(v, k, mode="same") / np.convolve(np.ones_like(v), k, mode="same")


def classify(time_s: np.ndarray, speed_m_s: np.ndarray,
             thresholds: PhaseThresholds = PhaseThresholds()) -> tuple[np.ndarray, np.ndarray]:
    """Phase code per interval (forward) or per sample (central) and its duration.

    Returns
    -------
    phase, duration_s
        ``phase`` holds :data:`STANDING` ... :data:`DECELERATING`.
    """
    t = np.asarray(time_s, float)
    v = smooth_speed(t, speed_m_s, thresholds.smoothing_window_s)
    if t.size < 2:
        raise DataError("phase statistics need at least 2 speed samples")
    th = thresholds
    if th.difference == "forward":
        dt = np.diff(t)
        a = np.diff(v) / dt
        stand = (v[:-1] <= th.v_stand_m_s) & (v[1:] <= th.v_stand_m_s)
    else:
        a = np.gradient(v, t)
        # each sample weighted by the step, so at 1 Hz the times are sample counts
        dt = np.full(t.size, float(np.median(np.diff(t))))
        stand = (v <= th.v_stand_m_s) & (np.abs(a) < 1e-12)
    phase = np.where(stand, STANDING,
                     np.where(a > th.a_cruise_m_s2, ACCELERATING,
                              np.where(a < -th.a_cruise_m_s2, DECELERATING, CRUISING)))
    return phase.astype(np.int8), dt


def phase_times(phase: np.ndarray, duration_s: np.ndarray,
                battery_current_A: np.ndarray | None = None) -> dict[str, float]:
    """Seconds per phase: ``total_s``, ``driving_s``, ``standing_s``,
    ``accelerating_s``, ``cruising_s``, ``decelerating_s`` and, with the
    per-interval battery current (> 0 charging), ``braking_s``."""
    d = np.asarray(duration_s, float)
    out = {"total_s": float(d.sum())}
    for code, nm in enumerate(PHASE_NAMES):
        out[f"{nm}_s"] = float(d[phase == code].sum())
    out["driving_s"] = out["total_s"] - out["standing_s"]
    if battery_current_A is not None:
        out["braking_s"] = float(d[np.asarray(battery_current_A) > 0].sum())
    return {k: out[k] for k in ("total_s", "driving_s", "standing_s", "accelerating_s", "cruising_s",
                                "decelerating_s", "braking_s") if k in out}


def current_histogram(current_A: np.ndarray, duration_s: np.ndarray, *, bins: int | np.ndarray = 20,
                      range_A: tuple[float, float] | None = None) -> dict[str, Any]:
    """Time-weighted current histogram: probability per bin (sums to 1).

    Bins are equal-width over the current range unless edges are given;
    the current sign is cyclerkit's (> 0 charging).
    """
    i = np.asarray(current_A, float)
    d = np.asarray(duration_s, float)
    if range_A is None and np.ndim(bins) == 0:
        lo, hi = float(i.min()), float(i.max())
        if hi <= lo:
            lo, hi = lo - 0.5, hi + 0.5
        range_A = (lo, hi)
    counts, edges = np.histogram(i, bins=bins, range=range_A, weights=d)
    tot = d.sum()
    prob = counts / tot if tot > 0 else counts
    return {"bin_edges_A": edges.tolist(), "probability": prob.tolist(),
            "bin_centres_A": (0.5 * (edges[1:] + edges[:-1])).tolist(),
            "weighting": "time", "sign": "current > 0 charges"}


def current_statistics(current_A: np.ndarray, duration_s: np.ndarray,
                       voltage_V: np.ndarray | None = None) -> dict[str, float]:
    """RMS / mean / peak currents, charge and energy throughput.

    Currents in A (> 0 charging), charge in Ah, energy in Wh.  The energy
    uses the terminal voltage of the same rows (omitted without it).
    """
    i = np.asarray(current_A, float)
    d = np.asarray(duration_s, float)
    tot = d.sum()
    if tot <= 0:
        raise DataError("current statistics need a positive total duration")
    out = {
        "rms_current_A": float(np.sqrt(np.sum(i**2 * d) / tot)),
        "mean_current_A": float(np.sum(i * d) / tot),
        "peak_charge_current_A": float(max(i.max(), 0.0)),
        "peak_discharge_current_A": float(max(-i.min(), 0.0)),
        "charge_throughput_Ah": float(np.sum(np.abs(i) * d) / 3600.0),
        "charge_Ah": float(np.sum(np.maximum(i, 0) * d) / 3600.0),
        "discharge_Ah": float(np.sum(np.maximum(-i, 0) * d) / 3600.0),
        "net_charge_Ah": float(np.sum(i * d) / 3600.0),
        "charging_s": float(d[i > 0].sum()),
        "discharging_s": float(d[i < 0].sum()),
        "zero_current_s": float(d[i == 0].sum()),
    }
    if voltage_V is not None:
        p = i * np.asarray(voltage_V, float)
        out["charge_energy_Wh"] = float(np.sum(np.maximum(p, 0) * d) / 3600.0)
        out["discharge_energy_Wh"] = float(np.sum(np.maximum(-p, 0) * d) / 3600.0)
        out["energy_throughput_Wh"] = out["charge_energy_Wh"] + out["discharge_energy_Wh"]
    return out


def battery_size_factor(*, n_parallel: int = 1, from_capacity_Ah: float | None = None,
                        to_capacity_Ah: float | None = None) -> float:
    """Factor by which a pack current is multiplied to get the current of one
    target cell: 1/n_parallel (pack -> one cell of the pack), times
    to/from capacity (same C-rate on another cell)."""
    if n_parallel < 1:
        raise ConfigError(f"n_parallel must be >= 1, got {n_parallel}")
    f = 1.0 / n_parallel
    if (from_capacity_Ah is None) != (to_capacity_Ah is None):
        raise ConfigError("C-rate scaling needs both from_capacity_Ah and to_capacity_Ah")
    if from_capacity_Ah is not None:
        if not (from_capacity_Ah > 0 and to_capacity_Ah > 0):
            raise ConfigError("capacities for C-rate scaling must be positive (Ah)")
        f *= to_capacity_Ah / from_capacity_Ah
    return f


def scale_current(current_A: np.ndarray, **kwargs: Any) -> np.ndarray:
    """Pack current -> current of one cell (of this or another capacity), see
    :func:`battery_size_factor`."""
    return np.asarray(current_A, float) * battery_size_factor(**kwargs)


def trace_from_profile(profile: pd.DataFrame) -> tuple[np.ndarray, np.ndarray]:
    """Rebuild the speed trace (N samples) from a per-interval profile."""
    t = profile["time_s"].to_numpy(float)
    d = profile["duration_s"].to_numpy(float)
    v0 = profile["speed_start_m_s"].to_numpy(float)
    v1 = profile["speed_end_m_s"].to_numpy(float)
    return np.append(t, t[-1] + d[-1]), np.append(v0, v1[-1])


def profile_statistics(profile: pd.DataFrame, *, thresholds: PhaseThresholds = PhaseThresholds(),
                       n_parallel: int = 1, histogram_bins: int = 20,
                       cell_capacity_Ah: float | None = None,
                       target_capacity_Ah: float | None = None) -> dict[str, Any]:
    """The statistics of a simulated profile (the content of ``stats.json``).

    Top-level keys ``total_s``, ``driving_s``, ``standing_s``,
    ``accelerating_s``, ``cruising_s``, ``decelerating_s``, ``braking_s``,
    ``thresholds``, ``histogram`` (pack), ``rms_current_A`` and
    ``charge_throughput_Ah`` (pack), plus ``pack`` and ``cell`` blocks with
    all current statistics and histograms (the cell histogram uses the pack
    bins / n_parallel, so probabilities are identical).  With
    *target_capacity_Ah* (and *cell_capacity_Ah*) a ``target_cell`` block
    gives the same statistics for a cell of that capacity at the same C-rate
    (battery size factor = target / cell capacity).
    """
    t, v = trace_from_profile(profile)
    phase, dur = classify(t, v, thresholds)
    i_pack = profile["pack_current_A"].to_numpy(float)
    d = profile["duration_s"].to_numpy(float)
    times = phase_times(phase, dur)
    times["braking_s"] = float(d[i_pack > 0].sum())
    i_cell = profile["cell_current_A"].to_numpy(float) if "cell_current_A" in profile else i_pack / n_parallel
    pack = current_statistics(i_pack, d, profile["pack_voltage_V"].to_numpy(float)
                              if "pack_voltage_V" in profile else None)
    cell = current_statistics(i_cell, d, profile["cell_voltage_V"].to_numpy(float)
                              if "cell_voltage_V" in profile else None)
    h_pack = current_histogram(i_pack, d, bins=histogram_bins)
    h_cell = current_histogram(i_cell, d, bins=np.asarray(h_pack["bin_edges_A"]) / n_parallel)
    pack["histogram"] = h_pack
    cell["histogram"] = h_cell
    if cell_capacity_Ah:
        cell["rms_c_rate"] = cell["rms_current_A"] / cell_capacity_Ah
        cell["peak_discharge_c_rate"] = cell["peak_discharge_current_A"] / cell_capacity_Ah
        cell["peak_charge_c_rate"] = cell["peak_charge_current_A"] / cell_capacity_Ah
    target = None
    if target_capacity_Ah is not None:
        if not cell_capacity_Ah:
            raise DataError("scaling to a target capacity needs the simulated cell's capacity")
        f = battery_size_factor(from_capacity_Ah=cell_capacity_Ah, to_capacity_Ah=target_capacity_Ah)
        target = current_statistics(i_cell * f, d)
        target["histogram"] = current_histogram(i_cell * f, d, bins=np.asarray(h_cell["bin_edges_A"]) * f)
        target.update({"capacity_Ah": target_capacity_Ah, "battery_size_factor_from_cell": f,
                       "battery_size_factor_from_pack": f / n_parallel,
                       "rms_c_rate": target["rms_current_A"] / target_capacity_Ah})
    per_phase = {}
    if thresholds.difference == "forward":
        for code, nm in enumerate(PHASE_NAMES):
            m = phase == code
            if m.any():
                per_phase[nm] = {k: pack_v for k, pack_v in current_statistics(i_pack[m], d[m]).items()
                                 if k in ("rms_current_A", "mean_current_A", "charge_Ah", "discharge_Ah")}
    out: dict[str, Any] = dict(times)
    out.update({
        "thresholds": thresholds.describe(),
        "histogram": h_pack,
        "rms_current_A": pack["rms_current_A"],
        "charge_throughput_Ah": pack["charge_throughput_Ah"],
        "n_parallel": n_parallel,
        "battery_size_factor": 1.0 / n_parallel,
        "pack": pack, "cell": cell, "per_phase_pack": per_phase,
        **({"target_cell": target} if target is not None else {}),
        "sign_convention": "current > 0 charges the battery",
    })
    return out
