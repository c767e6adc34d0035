"""Test-procedure synthesis: from a simulated current profile to a simplified
constant-current pulse procedure a cycler can run (paper Fig. 16), and the
full-resolution profile resampled to a chosen step.

Algorithm (:func:`synthesize_procedure`)
---------------------------------------
1. Classify the profile's intervals into standing / accelerating / cruising
   / decelerating (:mod:`cyclerkit.vehicle.phases`) and split each moving phase into
   its discharge (I < 0) and charge (I > 0) part: the *groups*.  A group
   shorter than ``min_pulse_s`` is merged into the longest group of the same
   sign.  Standing becomes a rest (``standing_as_rest``, its small
   accessory charge is moved onto the discharge levels by step 4) or one CC
   level.
2. Each group of duration T is cut into ``n = min(levels_per_group,
   floor(T / (blocks * min_pulse_s)))`` time-quantile slices of equal
   duration (currents sorted by magnitude); each slice becomes one CC level
   at its mean current, so charge per group is exact.
3. The levels are laid out as ``blocks`` identical "micro-trips"
   (rest -> accelerating -> cruising -> decelerating), every duration an
   integer multiple of ``time_step_s`` and at least ``min_pulse_s``; the rest
   step absorbs the rounding so the total duration equals the profile's.
4. Per direction (discharge, charge) the levels get an affine correction
   I' = a + b I that restores the profile's charge (Ah) and mean-square
   current of that direction exactly; hence the total charge throughput, the
   charge/discharge split and the RMS current match by construction.  A
   level the correction would push across zero becomes a rest and the others
   are re-matched; a direction with a single level cannot carry extra
   mean-square, which is then handed to the other direction (total RMS
   still exact).  Where neither is possible the error shows in the report.
5. The matching errors against the full profile are computed from the final
   steps and compared with the stated tolerances.

Signs: cyclerkit's, current > 0 CHARGES the cell; every step states its
direction in words too.

References
----------
METHOD.md section 6 (paper Fig. 16, tau = 1 / bandwidth = 25 s).
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .._io import atomic_path
from ..errors import ConfigError, DataError
from .matching import Tolerances, match_report, min_pulse_for_window, min_pulse_from_parameters
from .phases import (ACCELERATING, CRUISING, DECELERATING, PHASE_NAMES, STANDING, PhaseThresholds,
                     classify, trace_from_profile)

__all__ = ["Step", "Procedure", "Tolerances", "synthesize_procedure", "procedure_from_profile", "resample_profile",
           "match_report", "min_pulse_from_parameters", "min_pulse_for_window"]

PROCEDURE_FORMAT = "cyclerkit.vehicle.procedure/1"


@dataclass(frozen=True)
class Step:
    """One step of a procedure.

    ``current_A`` uses the cyclerkit sign (> 0 charge); ``mode`` is
    ``"rest"``, ``"current"`` or ``"power"`` (then ``current_A`` holds the
    power in W: the synthesis works the same on either quantity).
    """

    mode: str
    current_A: float
    duration_s: float
    phase: str = ""

    @property
    def direction(self) -> str:
        if self.mode == "rest" or self.current_A == 0:
            return "rest"
        return "charge" if self.current_A > 0 else "discharge"


@dataclass
class Procedure:
    """A synthesised procedure and its matching report."""

    steps: list[Step]
    matching: dict[str, Any]
    min_pulse_s: float
    min_pulse_source: str
    scale: dict[str, Any] = field(default_factory=dict)
    safety: dict[str, Any] = field(default_factory=dict)
    source: dict[str, Any] = field(default_factory=dict)
    soc_start: float | None = None

    def to_frame(self, time_step_s: float = 1.0) -> pd.DataFrame:
        """The procedure as a zero-order-hold current profile (``time_s``,
        ``duration_s``, ``current_A``) on a uniform grid of *time_step_s*."""
        cur = np.concatenate([np.full(int(round(s.duration_s / time_step_s)), s.current_A)
                              for s in self.steps])
        t = time_step_s * np.arange(cur.size)
        return pd.DataFrame({"time_s": t, "duration_s": np.full(cur.size, time_step_s), "current_A": cur})

    def to_dict(self) -> dict[str, Any]:
        steps = []
        t0 = 0.0
        for k, s in enumerate(self.steps, start=1):
            end: dict[str, Any] = {"time_s": s.duration_s}
            for key in ("voltage_min_V", "voltage_max_V"):
                if self.safety.get(key) is not None:
                    end[key] = self.safety[key]
            steps.append({
                "index": k, "mode": s.mode, "value": round(float(s.current_A), 6),
                "unit": "W" if s.mode == "power" else "A",
                "direction": s.direction, "duration_s": s.duration_s, "start_s": t0,
                "phase": s.phase, "end_conditions": end,
                "c_rate": (round(abs(s.current_A) / self.scale["capacity_Ah"], 5)
                           if self.scale.get("capacity_Ah") and s.mode != "power" else None),
            })
            t0 += s.duration_s
        return {
            "format": PROCEDURE_FORMAT,
            "sign_convention": "value > 0 CHARGES the cell (cyclerkit/BDF sign); direction states it in words",
            "min_pulse_s": self.min_pulse_s, "min_pulse_source": self.min_pulse_source,
            "soc_start": self.soc_start,
            "mode": "power" if any(s.mode == "power" for s in self.steps) else "current",
            "scale": self.scale, "safety": self.safety,
            "end_condition_semantics": ("a step ends when time_s has elapsed; voltage_min_V / voltage_max_V "
                                        "are safety end conditions that stop the step early"),
            "total_duration_s": t0, "n_steps": len(steps), "steps": steps,
            "matching": self.matching, "source": self.source,
        }

    def write(self, path: str | Path) -> Path:
        """Write ``procedure.json`` atomically."""
        path = Path(path)
        with atomic_path(path) as tmp:
            tmp.write_text(json.dumps(self.to_dict(), indent=2, allow_nan=False) + "\n")
        return path


def _quantile_levels(i: np.ndarray, d: np.ndarray, n: int, tail_s: float | None = None) -> np.ndarray:
    """Mean current of *n* slices of the time-weighted distribution of *i*
    (sorted by magnitude).  Equal durations, except that with *tail_s* the
    largest-magnitude slice covers only *tail_s* seconds (when n >= 2), so
    the tail of the distribution keeps a level of its own near the peak."""
    order = np.argsort(np.abs(i), kind="stable")
    i, d = i[order], d[order]
    cum = np.concatenate([[0.0], np.cumsum(d)])
    total = cum[-1]
    q_cum = np.concatenate([[0.0], np.cumsum(i * d)])
    if tail_s is not None and n >= 2 and tail_s < total / n:
        edges = np.concatenate([np.linspace(0.0, total - tail_s, n), [total]])
    else:
        edges = np.linspace(0.0, total, n + 1)
    # charge integral of the sorted step function up to each edge
    k = np.clip(np.searchsorted(cum, edges, side="right") - 1, 0, i.size - 1)
    q_at = q_cum[k] + (edges - cum[k]) * i[k]
    return np.diff(q_at) / np.diff(edges)


def _slice_durations(total: float, n: int, tail_s: float | None) -> np.ndarray:
    """Durations of the slices :func:`_quantile_levels` cuts (same order)."""
    if tail_s is not None and n >= 2 and tail_s < total / n:
        return np.concatenate([np.full(n - 1, (total - tail_s) / (n - 1)), [tail_s]])
    return np.full(n, total / n)


def _affine_match(levels: np.ndarray, durs: np.ndarray, q_target: float, m_target: float) -> np.ndarray:
    """I' = a + b I with sum(t I') = q_target and sum(t I'^2) = m_target."""
    tot = durs.sum()
    if tot <= 0 or levels.size == 0:
        return levels
    mean_t = q_target / tot
    var_t = m_target / tot - mean_t**2
    m1 = np.sum(durs * levels) / tot
    var = np.sum(durs * (levels - m1) ** 2) / tot
    if var <= 1e-15 or var_t <= 0:
        return np.full_like(levels, mean_t)
    b = math.sqrt(var_t / var)
    return mean_t + b * (levels - m1)


def _match_direction(levels: np.ndarray, durs: np.ndarray, q_target: float, m_target: float,
                     sgn: int, bound: float | None = None) -> np.ndarray:
    """Affine match of one direction's levels; a level the correction would
    push across zero is set to 0 (a rest), one it would push beyond *bound*
    (the profile's peak magnitude in that direction) is held at the bound,
    and the others are re-matched."""
    out = levels.astype(float).copy()
    free = np.ones(out.size, bool)
    for _ in range(2 * out.size + 1):
        fixed = ~free
        q = q_target - float(np.sum(durs[fixed] * out[fixed]))
        m = m_target - float(np.sum(durs[fixed] * out[fixed] ** 2))
        new = _affine_match(levels[free], durs[free], q, m)
        bad = np.sign(new) != sgn
        over = (np.abs(new) > bound * (1 + 1e-12)) if bound is not None else np.zeros(new.size, bool)
        if not bad.any() and not over.any():
            out[free] = new
            break
        idx = np.flatnonzero(free)
        if bad.any():
            out[idx[bad]] = 0.0
            free[idx[bad]] = False
        else:
            out[idx[over]] = sgn * bound
            free[idx[over]] = False
        if not free.any():
            break
    if bound is not None:
        out = np.clip(out, -bound, bound)
    return out


def synthesize_procedure(time_s: np.ndarray, duration_s: np.ndarray, current_A: np.ndarray,
                         phase: np.ndarray, *, min_pulse_s: float = 25.0,
                         min_pulse_source: str = "parameter", levels_per_group: int = 4,
                         blocks: int | None = None, max_blocks: int = 4, time_step_s: float = 1.0,
                         standing_as_rest: bool = True, tolerances: Tolerances = Tolerances(),
                         safety: dict[str, Any] | None = None,
                         scale: dict[str, Any] | None = None, mode: str = "current") -> Procedure:
    """Simplified CC pulse procedure matching the profile (see module docstring).

    Parameters
    ----------
    time_s, duration_s, current_A
        Per-interval profile (ZOH), current > 0 charging.
    phase
        Phase code per interval (:func:`cyclerkit.vehicle.phases.classify`, forward).
    min_pulse_s
        Minimum duration of every level, s (tau; 25 s in the paper).
    levels_per_group
        Maximum levels per phase x direction group; with 3 or more the
        largest-magnitude level covers only tau per block (the tail of the
        distribution), the others equal shares.
    blocks
        Number of repeated micro-trips; default: as many as fit (every level
        still >= min_pulse_s), at most *max_blocks*.
    time_step_s
        Duration resolution of the steps, s.
    standing_as_rest
        Standing phase as a rest step (its charge moved onto the driving
        discharge levels) instead of a CC level.
    mode
        ``"current"`` (A) or ``"power"`` (the same synthesis on a power
        profile in W: constant-power steps).

    Every step, rests included, lasts at least tau, and no level exceeds
    the profile's own peaks in either direction.
    """
    i = np.asarray(current_A, float)
    d = np.asarray(duration_s, float)
    ph = np.asarray(phase)
    if not (i.shape == d.shape == ph.shape) or i.size == 0:
        raise DataError("profile arrays (duration, current, phase) must be non-empty and equal length")
    if not min_pulse_s > 0:
        raise ConfigError(f"min_pulse_s must be > 0, got {min_pulse_s}")
    if levels_per_group < 1:
        raise ConfigError("levels_per_group must be >= 1")
    if mode not in ("current", "power"):
        raise ConfigError(f"mode must be 'current' or 'power', got {mode!r}")
    total = float(d.sum())
    if total < min_pulse_s:
        raise DataError(f"profile ({total:g} s) is shorter than one minimum pulse ({min_pulse_s:g} s)")
    tau = float(math.ceil(min_pulse_s / time_step_s - 1e-9) * time_step_s)

    # 1. groups: (phase, sign) -> indices
    groups: dict[tuple[int, int], np.ndarray] = {}
    for code in (ACCELERATING, CRUISING, DECELERATING):
        for sgn in (-1, 1):
            m = (ph == code) & (np.sign(i) == sgn)
            if m.any():
                groups[(code, sgn)] = m
    stand = ph == STANDING
    zero_moving = (ph != STANDING) & (i == 0)
    rest_mask = stand | zero_moving if standing_as_rest else zero_moving
    if not standing_as_rest and stand.any():
        groups[(STANDING, int(np.sign(np.sum(i[stand] * d[stand])) or -1))] = stand
    # merge too-short groups into the longest group of the same sign
    for sgn in (-1, 1):
        keys = sorted((k for k in groups if k[1] == sgn), key=lambda k: -d[groups[k]].sum())
        for k in keys[1:]:
            if d[groups[k]].sum() < tau and keys[0] in groups:
                groups[keys[0]] = groups[keys[0]] | groups.pop(k)
    # a whole direction shorter than tau cannot be represented: it becomes rest
    for sgn in (-1, 1):
        ks = [k for k in groups if k[1] == sgn]
        if ks and sum(d[groups[k]].sum() for k in ks) < tau:
            for k in ks:
                rest_mask = rest_mask | groups.pop(k)

    # 2./3. levels and blocks
    gdur = {k: float(d[m].sum()) for k, m in groups.items()}
    if blocks is None:
        shortest = min(gdur.values()) if gdur else total
        blocks = int(max(1, min(max_blocks, math.floor(shortest / tau))))
    blocks = max(1, int(blocks))
    plan: list[tuple[int, int, float, float]] = []  # (phase, sign, level, duration per block)
    for k in sorted(groups, key=lambda k: (k[0], k[1] if k[0] != DECELERATING else -k[1])):
        m = groups[k]
        per_block = gdur[k] / blocks
        n = int(max(1, min(levels_per_group, math.floor(per_block / tau + 1e-9))))
        tail = tau * blocks if n >= 3 else None
        lv = _quantile_levels(i[m], d[m], n, tail)
        ld = _slice_durations(gdur[k], n, tail) / blocks
        # descending magnitude within the phase (a driver's hard then soft push)
        for j in sorted(range(n), key=lambda j: -abs(lv[j])):
            plan.append((k[0], k[1], float(lv[j]), float(ld[j])))
    rest_total = float(d[rest_mask].sum())
    # durations on the time grid, >= tau; rest absorbs the rounding
    steps_dur = [max(tau, round(pd_ / time_step_s) * time_step_s) for *_, pd_ in plan]
    drive_total = blocks * sum(steps_dur)
    rest_per_block_total = total - drive_total
    if rest_per_block_total < 0:
        # rounding up to tau made the driving part too long: drop one block
        if blocks > 1:
            return synthesize_procedure(time_s, duration_s, current_A, phase, min_pulse_s=min_pulse_s,
                                        min_pulse_source=min_pulse_source,
                                        levels_per_group=levels_per_group, blocks=blocks - 1,
                                        time_step_s=time_step_s, standing_as_rest=standing_as_rest,
                                        tolerances=tolerances, safety=safety, scale=scale)
        rest_per_block_total = 0.0
    rest_steps = _split_rest(rest_per_block_total, blocks, tau, time_step_s)
    del rest_total

    # the sequence: per block a rest, then the levels; a rest shorter than tau
    # gives its time to the longer neighbouring level (charge is re-matched below)
    seq: list[list[Any]] = []  # [is_rest, level, duration, phase]
    for b in range(blocks):
        if rest_steps[b] > 0:
            seq.append([True, 0.0, rest_steps[b], "standing"])
        for code, _sgn, lv_, _d in plan:
            seq.append([False, lv_, 0.0, PHASE_NAMES[code]])
        for j in range(len(plan)):
            seq[len(seq) - len(plan) + j][2] = float(steps_dur[j])
    k = 0
    while k < len(seq):
        if seq[k][0] and seq[k][2] < tau - 1e-9 and len(seq) > 1:
            nb = [j for j in (k - 1, k + 1) if 0 <= j < len(seq)]
            j = max(nb, key=lambda j: (not seq[j][0], seq[j][2]))
            seq[j][2] += seq[k][2]
            del seq[k]
            continue
        k += 1
    levels = np.array([x[1] for x in seq], float)
    durs = np.array([x[2] for x in seq], float)
    # 4. affine correction per direction on the whole sequence
    # the direction with fewer distinct levels first: whatever mean-square it
    # cannot reach (one level has no spread) is handed to the other direction,
    # so the total RMS still matches while each direction keeps its charge
    masks = {sgn: np.sign(levels) == sgn for sgn in (-1, 1)}
    order = sorted((sgn for sgn in (-1, 1) if masks[sgn].any()),
                   key=lambda sg: np.unique(levels[masks[sg]]).size)
    peaks = {-1: float(max(-i.min(), 0.0)), 1: float(max(i.max(), 0.0))}
    carry = 0.0
    for sgn in order:
        m = masks[sgn]
        sel = np.sign(i) == sgn
        q_t = float(np.sum(i[sel] * d[sel]))
        m_t = float(np.sum(i[sel] ** 2 * d[sel])) + carry
        levels[m] = _match_direction(levels[m], durs[m], q_t, m_t, sgn, bound=peaks[sgn])
        carry = m_t - float(np.sum(durs[m] * levels[m] ** 2))
    steps: list[Step] = []
    for (is_rest, _lv, dur, ph_), val in zip(seq, levels):
        if is_rest or val == 0:
            steps.append(Step("rest", 0.0, float(dur), ph_))
        else:
            steps.append(Step(mode, float(val), float(dur), ph_))
    steps = _merge_equal(steps)
    matching = match_report(i, d, steps, tolerances)
    matching["quantity"] = "current_A" if mode == "current" else "power_W"
    matching["blocks"] = blocks
    matching["levels_per_group"] = levels_per_group
    return Procedure(steps, matching, tau, min_pulse_source, scale or {}, safety or {}, {})


def _split_rest(total: float, blocks: int, tau: float, step: float) -> list[float]:
    """Spread *total* rest seconds over *blocks* rests on the time grid, each
    >= tau where possible (otherwise fewer, longer rests)."""
    if total <= 0:
        return [0.0] * blocks
    n = int(max(1, min(blocks, math.floor(total / tau)))) if total >= tau else 1
    base = math.floor(total / n / step) * step
    out = [base] * n
    out[0] += total - base * n  # remainder keeps the total exact
    return out + [0.0] * (blocks - n)


def _merge_equal(steps: list[Step]) -> list[Step]:
    out: list[Step] = []
    for s in steps:
        if out and out[-1].mode == s.mode and math.isclose(out[-1].current_A, s.current_A, abs_tol=1e-12):
            prev = out.pop()
            s = Step(s.mode, s.current_A, prev.duration_s + s.duration_s, prev.phase)
        out.append(s)
    return out


def resample_profile(time_s: np.ndarray, duration_s: np.ndarray, current_A: np.ndarray,
                     step_s: float) -> pd.DataFrame:
    """Zero-order-hold profile resampled to a uniform *step_s*, conserving
    charge exactly: each new step holds the mean current of the time it covers.

    Returns a DataFrame ``time_s``, ``duration_s``, ``current_A`` (> 0 charging);
    the last step may be shorter so the total duration is unchanged.
    """
    if not step_s > 0:
        raise ConfigError(f"resample step must be > 0 s, got {step_s}")
    t = np.asarray(time_s, float)
    d = np.asarray(duration_s, float)
    i = np.asarray(current_A, float)
    t0 = t[0]
    edges_src = np.append(t, t[-1] + d[-1]) - t0
    q = np.concatenate([[0.0], np.cumsum(i * d)])
    total = edges_src[-1]
    n = int(math.ceil(total / step_s - 1e-9))
    edges = np.minimum(step_s * np.arange(n + 1), total)
    q_at = np.interp(edges, edges_src, q)  # charge is piecewise linear in time under ZOH
    dur = np.diff(edges)
    return pd.DataFrame({"time_s": t0 + edges[:-1], "duration_s": dur, "current_A": np.diff(q_at) / dur})


def procedure_from_profile(profile: pd.DataFrame, *, current_column: str = "cell_current_A",
                           thresholds: PhaseThresholds = PhaseThresholds(), scale_factor: float = 1.0,
                           **kwargs: Any) -> Procedure:
    """:func:`synthesize_procedure` on a profile produced by
    :func:`cyclerkit.vehicle.simulate_drive` (or ``profile.parquet``), after
    multiplying the chosen current column by *scale_factor* (C-rate scaling
    to another cell)."""
    if not isinstance(profile, pd.DataFrame):
        raise DataError(f"profile: expected a DataFrame (read a profile.parquet with "
                        f"cyclerkit.vehicle.profile.read_profile_parquet), got {type(profile).__name__}")
    if current_column not in profile:
        raise DataError(f"profile has no column {current_column!r} (columns: {', '.join(profile.columns)})")
    missing = [c for c in ("time_s", "duration_s", "speed_start_m_s", "speed_end_m_s") if c not in profile]
    if missing:
        raise DataError(f"profile lacks {', '.join(missing)}: the phases need the speed trace "
                        "(write the profile with cyclerkit simulate)")
    if thresholds.difference != "forward":
        raise ConfigError("procedure synthesis needs per-interval phases (difference='forward')")
    t, v = trace_from_profile(profile)
    phase, _ = classify(t, v, thresholds)
    cur = profile[current_column].to_numpy(float) * scale_factor
    for name, a in ((current_column, cur), ("time_s", profile["time_s"].to_numpy(float)),
                    ("duration_s", profile["duration_s"].to_numpy(float))):
        bad = np.flatnonzero(~np.isfinite(a))
        if bad.size:  # a NaN would spread through every level and the matching report
            raise DataError(f"profile column {name!r}: {bad.size} NaN or infinite value(s), the first at row "
                            f"{int(bad[0])}" + (f" (scale_factor {scale_factor!r})" if name == current_column else ""))
    proc = synthesize_procedure(profile["time_s"].to_numpy(float), profile["duration_s"].to_numpy(float),
                                cur, phase, **kwargs)
    proc.source.update({"current_column": current_column, "scale_factor": scale_factor,
                        "thresholds": thresholds.describe()})
    return proc
