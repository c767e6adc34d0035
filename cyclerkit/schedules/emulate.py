"""Run a :class:`~cyclerkit.schedules.model.Schedule` on the fitted cell
model, the way a cycler would: step by step, ending a step at its first
end condition, following jumps and loops, jumping to the safe end when a
safety limit trips.  Used to check an exported test before it goes on a
channel: it must stay inside the voltage limits and deliver the charge the
export report promises.

Each step is simulated on a uniform grid (``dt_s``, finer for short
steps) with :func:`cyclerkit.cell.simulate` (current), ``simulate_power``
(power) and ``simulate_voltage`` (the CV phase of CC-CV and CV steps); the
state (SOC, RC voltages, temperature, hysteresis) carries over between
steps.  End conditions are checked on the samples, so a voltage end trips
at most one sample late, as on a cycler logging at that rate.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..cell import CellModel, simulate, simulate_power, simulate_voltage
from ..errors import DataError
from .model import NEXT, Schedule, Step


@dataclass
class StepRun:
    """One executed step: number (1-based), label, how long, why it ended."""

    number: int
    label: str
    kind: str
    duration_s: float
    charge_Ah: float
    throughput_Ah: float
    voltage_min_V: float
    voltage_max_V: float
    ended_by: str
    goto: str


@dataclass
class EmulationResult:
    """The run: executed steps, the sampled trace and the safety verdict."""

    runs: list[StepRun]
    time_s: np.ndarray
    current_A: np.ndarray
    voltage_V: np.ndarray
    soc: np.ndarray
    safety_trips: list[str] = field(default_factory=list)
    truncated: bool = False

    def throughput_Ah(self, labels: set[str] | None = None) -> float:
        return float(sum(r.throughput_Ah for r in self.runs if labels is None or r.label in labels))

    def summary(self) -> dict[str, Any]:
        return {"steps_run": len(self.runs), "duration_s": float(self.time_s[-1]) if self.time_s.size else 0.0,
                "voltage_min_V": float(self.voltage_V.min()), "voltage_max_V": float(self.voltage_V.max()),
                "soc_min": float(self.soc.min()), "soc_max": float(self.soc.max()),
                "throughput_Ah": self.throughput_Ah(), "safety_trips": list(self.safety_trips),
                "truncated": self.truncated}


def _grid(duration: float, dt: float) -> np.ndarray:
    n = max(1, int(np.ceil(duration / dt - 1e-9)))
    return np.minimum(np.arange(n + 1) * (duration / n), duration)


def _first(mask: np.ndarray) -> int | None:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if idx.size else None


def run_schedule(schedule: Schedule, cell: CellModel, *, soc0: float = 0.5, dt_s: float = 1.0,
                 ambient_C: float = 25.0, thermal: bool = True, max_steps: int = 100_000,
                 max_time_s: float = 30 * 86400.0) -> EmulationResult:
    """Execute *schedule* on *cell* from *soc0* (see the module docstring).

    Raises
    ------
    DataError
        A step kind the emulator cannot run (formula, other), a schedule
        without safety limits.
    """
    if schedule.safety is None:
        raise DataError(f"{schedule.name}: no safety limits to check against")
    safety = schedule.safety
    labels = [s.label for s in schedule.steps]
    state: dict[str, Any] = {"soc0": soc0, "temperature0_C": ambient_C, "v_rc0_V": None, "hysteresis0": 0.0}
    counters: dict[str, int] = {}
    t_all, i_all, v_all, s_all = [], [], [], []
    runs: list[StepRun] = []
    trips: list[str] = []
    t0 = 0.0
    k = 0
    executed = 0
    truncated = False
    while k < len(schedule.steps):
        s = schedule.steps[k]
        executed += 1
        if executed > max_steps or t0 > max_time_s:
            truncated = True
            break
        if s.kind == "end":
            break
        if s.kind in ("loop_start", "advance_cycle"):
            if s.kind == "loop_start":
                counters[s.label] = 0
            k += 1
            continue
        if s.kind == "loop_end":
            counters[s.loop_to] = counters.get(s.loop_to, 0) + 1
            k = labels.index(s.loop_to) + 1 if counters[s.loop_to] < s.loop_count else k + 1
            continue
        res = _run_step(s, cell, state, safety, schedule.safety_target, dt_s, ambient_C, thermal)
        t, i, v, soc, end, goto, new_state = res
        if end.startswith("safety"):
            trips.append(f"step {k + 1} ({s.label!r}) at t = {t0 + t[-1]:.1f} s: {end}")
        d = np.diff(t)
        q = float(np.sum(i[:-1] * d) / 3600.0)
        runs.append(StepRun(k + 1, s.label, s.kind, float(t[-1]), q, float(np.sum(np.abs(i[:-1]) * d) / 3600.0),
                            float(v[:-1].min() if v.size > 1 else v[0]), float(v[:-1].max() if v.size > 1 else v[0]),
                            end, goto))
        t_all.append(t0 + t[:-1])
        i_all.append(i[:-1])
        v_all.append(v[:-1])
        s_all.append(soc[:-1])
        t0 += float(t[-1])
        state = new_state
        k = k + 1 if goto == NEXT else labels.index(goto)
    cat = (lambda xs: np.concatenate(xs) if xs else np.zeros(0))
    return EmulationResult(runs, cat(t_all), cat(i_all), cat(v_all), cat(s_all), trips, truncated)


def _check_ends(step: Step, t: np.ndarray, i: np.ndarray, v: np.ndarray, q: np.ndarray, safety, target: str,
                start: int = 0) -> tuple[int | None, str, str]:
    """First sample (>= start) where an end condition or a safety limit holds."""
    best: tuple[int, str, str] | None = None

    def consider(mask: np.ndarray, why: str, goto: str) -> None:
        nonlocal best
        m = mask.copy()
        m[:start] = False
        j = _first(m)
        if j is not None and (best is None or j < best[0]):
            best = (j, why, goto)

    for e in step.ends:
        x = {"voltage_V": v, "current_A": np.abs(i), "charge_Ah": np.abs(q), "time_s": t}.get(e.quantity)
        if x is None:
            continue
        mask = x >= e.value if e.operator == ">=" else x <= e.value
        if e.quantity == "current_A" and e.operator == "<=":
            mask[0] = False  # a cut-off needs the step to have started
        consider(mask, f"{e.quantity} {e.operator} {e.value:g}", e.goto)
    if step.label != target:
        consider(v >= safety.voltage_max_V, f"safety: voltage >= {safety.voltage_max_V:g} V", target)
        consider(v <= safety.voltage_min_V, f"safety: voltage <= {safety.voltage_min_V:g} V", target)
        lim = max(safety.charge_current_max_A or np.inf, safety.discharge_current_max_A or np.inf)
        consider(np.abs(i) >= lim, f"safety: |current| >= {lim:g} A", target)
    return best if best is not None else (None, "", "")


def _state_at(res: Any, j: int) -> dict[str, Any]:
    return {"soc0": float(res.soc[j]), "temperature0_C": float(res.temperature_C[j]),
            "v_rc0_V": res.v_rc_V[:, j].copy(), "hysteresis0": float(res.hysteresis_state[j])}


def _run_step(s: Step, cell: CellModel, state: dict[str, Any], safety, target: str, dt: float, ambient_C: float,
              thermal: bool):
    kw = dict(soc0=state["soc0"], temperature0_C=state["temperature0_C"], v_rc0_V=state["v_rc0_V"],
              hysteresis0=state["hysteresis0"], ambient_C=ambient_C, thermal=thermal)
    if s.kind in ("formula", "other"):
        raise DataError(f"step {s.label!r}: a {s.kind} step cannot be emulated")
    if s.kind == "profile":
        p = s.profile
        t = np.concatenate([[0.0], np.cumsum(p.duration_s)])
        vals = np.concatenate([p.values, p.values[-1:]])
        if p.quantity == "current_A":
            res = simulate(cell, t, vals, **kw)
            i, v = res.current_A, res.voltage_V
        else:
            res = simulate_power(cell, t, vals, **kw)
            i, v = res.cell_current_A, res.cell_voltage_V
    elif s.kind in ("rest", "current", "power"):
        dur = s.duration_s if s.duration_s is not None else 10 * 86400.0
        t = _grid(dur, min(dt, dur / 2 if dur < 2 * dt else dt))
        val = 0.0 if s.kind == "rest" else s.value
        if s.kind == "power":
            res = simulate_power(cell, t, np.full(t.size, val), **kw)
            i, v = res.cell_current_A, res.cell_voltage_V
        else:
            res = simulate(cell, t, np.full(t.size, val), **kw)
            i, v = res.current_A, res.voltage_V
    elif s.kind in ("cccv", "cv"):
        dur = s.duration_s if s.duration_s is not None else 86400.0
        t = _grid(dur, dt)
        if s.kind == "cccv":
            vt, icc = s.cv_voltage_V, s.value
        else:
            vt, icc = s.value, s.current_limit_A if s.current_limit_A is not None else np.inf
        lo, hi = (0.0, icc) if icc > 0 else (icc, 0.0)
        res = simulate_voltage(cell, t, np.full(t.size, vt), current_limit_A=hi, min_current_A=lo, **kw)
        i, v = res.current_A, res.voltage_V
        if s.cutoff_current_A is not None:
            cv = ~res.current_limited
            cut = cv & (np.abs(i) <= abs(s.cutoff_current_A))
            cut[0] = False
            j = _first(cut)
            if j is not None:
                s = _with_cutoff_end(s, t[j])
    else:
        raise DataError(f"step {s.label!r}: kind {s.kind!r} cannot be emulated")
    q = np.concatenate([[0.0], np.cumsum(i[:-1] * np.diff(t))]) / 3600.0
    j, why, goto = _check_ends(s, t, i, v, q, safety, target)
    if j is None:
        j, why, goto = t.size - 1, "time" if s.kind != "profile" else "profile end", NEXT
    j = max(j, 1)
    return t[:j + 1], i[:j + 1], v[:j + 1], res.soc[:j + 1], why, goto, _state_at(res, j)


def _with_cutoff_end(s: Step, t_cut: float) -> Step:
    from dataclasses import replace

    from .model import End
    return replace(s, ends=s.ends + (End("time_s", ">=", float(t_cut), NEXT),))
