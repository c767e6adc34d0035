"""The neutral schedule model every writer starts from and every reader returns.

A :class:`Schedule` is a flat list of :class:`Step` objects executed in order
(1-based numbers in messages, as the cyclers count), with loops expressed as
a ``loop_start`` marker and a ``loop_end`` step that jumps back to it, and a
:class:`SafetyLimits` block that writers put on *every* step (voltage window,
current limit from the cell rating, temperature limit when a thermocouple
channel is named) with a jump to the safe end (a rest, then the end step).

Units are in the names (``value`` is described per kind below) and the sign
is cyclerkit's everywhere in this model: **current and power > 0 CHARGE the
cell**.  Writers convert at the point of writing (Maccor magnitude + step
type, Arbin signed + = charge, BioLogic/Neware magnitude + direction,
PyBaMM + = discharge).

Step kinds (:data:`KINDS`)::

    rest        no current; ends on time
    current     constant current, value = current_A (signed)
    power       constant power, value = power_W (signed)
    cccv        constant current value = current_A until cv_voltage_V, then
                constant voltage until |I| <= cutoff_current_A
    cv          constant voltage value = voltage_V, current clamp
                current_limit_A, until |I| <= cutoff_current_A
    profile     a time series (:class:`Profile`): current or power, ZOH
    loop_start  marker: the first step of a loop body follows
    loop_end    jump back to loop_start ``loop_to`` until ``loop_count``
                executions of the body are done (then next step)
    advance_cycle   increment the cycler's cycle counter (Maccor AdvCycle)
    formula     a vendor formula step read from a file (Maccor ``Chg Func``;
                the formula in ``note``, direction in the sign of ``value``):
                kept for display and Maccor round trips, not converted
    other       any other vendor step read from a file (type in ``note``)
    end         end of the test

Values read from files as C-rates (Maccor ``2.0C``) keep ``c_rate=True``
until :func:`resolve_c_rates` turns them into amperes with a capacity.

End conditions (:class:`End`) are ``time_s``, ``voltage_V``, ``current_A``
(magnitude), ``charge_Ah`` (charge moved in the step, magnitude) and
``temperature_C``; ``goto`` is ``"next"`` or a step label (the safety
limits jump to the step labelled :data:`SAFE_END`, or to the last step).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, Iterable

import numpy as np

from ..errors import DataError

KINDS = ("rest", "current", "power", "cccv", "cv", "profile", "loop_start", "loop_end", "advance_cycle",
         "formula", "other", "end")
#: control kinds: no current, no time
CONTROL_KINDS = ("loop_start", "loop_end", "advance_cycle", "end")
#: kinds that move charge (get the per-step safety limits)
POWER_KINDS = ("current", "power", "cccv", "cv", "profile")
QUANTITIES = ("time_s", "voltage_V", "current_A", "charge_Ah", "temperature_C")
OPERATORS = (">=", "<=")
SAFE_END = "safe end"
NEXT = "next"


@dataclass(frozen=True)
class End:
    """An end condition: the step ends when ``quantity operator value`` holds,
    and the test goes to ``goto`` (``"next"`` or a step label)."""

    quantity: str
    operator: str
    value: float
    goto: str = NEXT
    c_rate: bool = False

    def __post_init__(self) -> None:
        if self.quantity not in QUANTITIES:
            raise DataError(f"end condition on unknown quantity {self.quantity!r} "
                            f"(expected one of {', '.join(QUANTITIES)})")
        if self.operator not in OPERATORS:
            raise DataError(f"end condition operator {self.operator!r} (expected >= or <=)")
        if not math.isfinite(float(self.value)):
            raise DataError(f"end condition {self.quantity} {self.operator} {self.value}: not a finite number")


@dataclass(frozen=True)
class Profile:
    """A zero-order-hold time series: ``values[k]`` holds from ``time_s[k]``
    for ``duration_s[k]``.  ``quantity`` is ``"current_A"`` or ``"power_W"``
    (cyclerkit sign, > 0 charging)."""

    time_s: np.ndarray
    duration_s: np.ndarray
    values: np.ndarray
    quantity: str = "current_A"

    @property
    def total_s(self) -> float:
        return float(np.sum(self.duration_s))

    def __eq__(self, other: object) -> bool:  # arrays: compare by value
        return (isinstance(other, Profile) and self.quantity == other.quantity
                and np.array_equal(self.duration_s, other.duration_s) and np.array_equal(self.values, other.values))

    __hash__ = None  # type: ignore[assignment]


@dataclass(frozen=True)
class Step:
    """One step (see the module docstring for ``kind`` and ``value``).

    ``duration_s`` is the step's time end (None: it ends on another
    condition); ``ends`` its other end conditions (the safety limits are not
    listed here: writers add them to every step from the schedule's
    :class:`SafetyLimits`).  ``label`` must be unique in a schedule (Arbin
    jumps by label).
    """

    kind: str
    label: str
    value: float = 0.0
    duration_s: float | None = None
    ends: tuple[End, ...] = ()
    cv_voltage_V: float | None = None
    cutoff_current_A: float | None = None
    current_limit_A: float | None = None
    profile: Profile | None = None
    loop_to: str = ""
    loop_count: int = 0
    log_interval_s: float = 1.0
    note: str = ""
    c_rate: bool = False

    @property
    def direction(self) -> str:
        """``charge``, ``discharge`` or ``rest`` (from the sign of ``value``)."""
        if self.kind in ("rest", "other") + CONTROL_KINDS or self.value == 0:
            return "rest"
        if self.kind == "cv":
            return "charge" if (self.current_limit_A or 0.0) >= 0 else "discharge"
        if self.kind == "profile" and self.profile is not None:
            net = float(np.sum(self.profile.values * self.profile.duration_s))
            return "charge" if net > 0 else "discharge"
        return "charge" if self.value > 0 else "discharge"

    @property
    def unit(self) -> str:
        return {"current": "A", "cccv": "A", "power": "W", "cv": "V"}.get(self.kind, "")


@dataclass(frozen=True)
class SafetyLimits:
    """Limits written on every step (and globally where the format has a
    global safety block): the step jumps to the safe end when one trips.
    Currents are magnitudes, A; voltages V; the temperature limit needs a
    thermocouple channel ``thermocouple`` (1-based) to be written.  A schedule
    read from a file may lack some of them (:meth:`require`)."""

    voltage_min_V: float | None = None
    voltage_max_V: float | None = None
    charge_current_max_A: float | None = None
    discharge_current_max_A: float | None = None
    temperature_max_C: float | None = None
    thermocouple: int | None = None

    def __post_init__(self) -> None:
        for name in ("voltage_min_V", "voltage_max_V", "charge_current_max_A", "discharge_current_max_A",
                     "temperature_max_C"):
            v = getattr(self, name)
            if v is not None and not math.isfinite(float(v)):
                raise DataError(f"safety limit {name} is {v} (NaN or infinite)")
        if self.voltage_min_V is not None and self.voltage_max_V is not None \
                and not self.voltage_min_V < self.voltage_max_V:
            raise DataError(f"safety voltage window [{self.voltage_min_V}, {self.voltage_max_V}] V is empty")
        for name in ("charge_current_max_A", "discharge_current_max_A"):
            if getattr(self, name) is not None and getattr(self, name) <= 0:
                raise DataError(f"safety limit {name} must be > 0 A")

    def require(self, target: str = "") -> None:
        """Refuse to write a file without the voltage window and current limits."""
        missing = [n for n in ("voltage_min_V", "voltage_max_V", "charge_current_max_A", "discharge_current_max_A")
                   if getattr(self, n) is None]
        if missing:
            raise DataError(f"{target + ': ' if target else ''}missing safety limit(s) {', '.join(missing)}: "
                            "give the cell rating (--limits limits.toml, --max-current-A, --v-min/--v-max); "
                            "nothing was written")

    @property
    def current_max_A(self) -> float:
        return max(self.charge_current_max_A or 0.0, self.discharge_current_max_A or 0.0)


@dataclass
class Schedule:
    """A complete test: steps, safety limits and where it came from."""

    name: str
    steps: list[Step]
    safety: SafetyLimits | None = None
    capacity_Ah: float | None = None
    notes: list[str] = field(default_factory=list)
    source: dict[str, Any] = field(default_factory=dict)

    def index(self, label: str) -> int:
        """0-based position of the step called *label*."""
        for k, s in enumerate(self.steps):
            if s.label == label:
                return k
        raise DataError(f"schedule {self.name!r}: no step labelled {label!r}")

    def step_number(self, label: str) -> int:
        """1-based step number of *label*."""
        return self.index(label) + 1

    def power_steps(self) -> list[Step]:
        return [s for s in self.steps if s.kind in POWER_KINDS]

    @property
    def safety_target(self) -> str:
        """Label of the step the safety limits jump to: the safe-end rest, or the last step."""
        labels = [s.label for s in self.steps]
        return SAFE_END if SAFE_END in labels else labels[-1]


def validate(schedule: Schedule) -> None:
    """Refuse a schedule no cycler should get: unknown kinds, NaN values,
    empty procedures, duplicate labels, jumps to missing steps, loops that do
    not close, a last step other than ``end``.

    Raises
    ------
    DataError
        Naming the step (1-based number and label) and what is wrong.
    """
    steps = schedule.steps
    if not steps:
        raise DataError(f"schedule {schedule.name!r}: empty procedure (no steps)")
    labels = [s.label for s in steps]
    seen: set[str] = set()
    for k, s in enumerate(steps, 1):
        where = f"step {k} ({s.label!r})"
        if s.kind not in KINDS:
            raise DataError(f"{where}: unknown step type {s.kind!r} (expected one of {', '.join(KINDS)})")
        if not s.label:
            raise DataError(f"{where}: empty label")
        if s.label in seen:
            raise DataError(f"{where}: duplicate label (labels must be unique: Arbin jumps by label)")
        seen.add(s.label)
        for name in ("value", "duration_s", "cv_voltage_V", "cutoff_current_A", "current_limit_A"):
            v = getattr(s, name)
            if v is not None and not math.isfinite(float(v)):
                raise DataError(f"{where}: {name} is {v} (NaN or infinite)")
        if s.duration_s is not None and s.duration_s <= 0:
            raise DataError(f"{where}: duration {s.duration_s} s must be > 0")
        if s.kind in ("current", "power") and s.duration_s is None and not s.ends:
            raise DataError(f"{where}: a {s.kind} step needs a time or another end condition")
        if s.kind == "rest" and s.duration_s is None and not s.ends:
            raise DataError(f"{where}: a rest needs a duration")
        if s.kind == "cccv" and (s.cv_voltage_V is None or s.cutoff_current_A is None):
            raise DataError(f"{where}: a CC-CV step needs cv_voltage_V and cutoff_current_A")
        if s.kind == "profile":
            p = s.profile
            if p is None or len(p.values) == 0:
                raise DataError(f"{where}: profile step without samples")
            bad = ~np.isfinite(p.values)
            if bad.any():
                j = int(np.flatnonzero(bad)[0])
                raise DataError(f"{where}: profile value at t = {float(p.time_s[j]):g} s is {p.values[j]} "
                                "(NaN or infinite)")
            if (p.duration_s <= 0).any() or not np.isfinite(p.duration_s).all():
                j = int(np.flatnonzero(~(p.duration_s > 0))[0])
                raise DataError(f"{where}: profile segment at t = {float(p.time_s[j]):g} s has duration "
                                f"{p.duration_s[j]} s")
        for e in s.ends:
            if e.goto != NEXT and e.goto not in labels:
                raise DataError(f"{where}: end condition jumps to unknown step {e.goto!r}")
        if s.kind == "loop_end":
            if s.loop_to not in labels or steps[labels.index(s.loop_to)].kind != "loop_start":
                raise DataError(f"{where}: loop jumps to {s.loop_to!r}, which is not a loop start")
            if labels.index(s.loop_to) >= k - 1:
                raise DataError(f"{where}: loop start {s.loop_to!r} comes after its loop end")
            if s.loop_count < 1:
                raise DataError(f"{where}: loop count {s.loop_count} must be >= 1")
    if not any(s.kind in POWER_KINDS or s.kind == "rest" for s in steps):
        raise DataError(f"schedule {schedule.name!r}: empty procedure (no step that rests or moves charge)")
    if steps[-1].kind != "end":
        raise DataError(f"schedule {schedule.name!r}: the last step must be 'end' (got {steps[-1].kind!r})")
    opened = [s.label for s in steps if s.kind == "loop_start"]
    closed = [s.loop_to for s in steps if s.kind == "loop_end"]
    if sorted(opened) != sorted(closed):
        raise DataError(f"schedule {schedule.name!r}: loop starts {opened} and loop ends {closed} do not match")


def _executions(schedule: Schedule) -> np.ndarray:
    """How many times each step runs when every loop runs its full count."""
    n = np.ones(len(schedule.steps), dtype=float)
    for k, s in enumerate(schedule.steps):
        if s.kind == "loop_end":
            start = schedule.index(s.loop_to)
            n[start + 1:k] *= s.loop_count
    return n


def timed_total_s(schedule: Schedule) -> tuple[float, int]:
    """Total of the known step times (loops multiplied out, every step run to
    its time end) and the number of steps whose duration is only known when
    the test runs (CC-CV / CV steps and steps without a time end)."""
    runs = _executions(schedule)
    total, open_ended = 0.0, 0
    for s, n in zip(schedule.steps, runs):
        if s.kind == "profile" and s.profile is not None:
            total += n * s.profile.total_s
        elif s.kind in ("cccv", "cv"):
            open_ended += 1
        elif s.kind in ("rest", "current", "power"):
            if s.duration_s is None:
                open_ended += 1
            else:
                total += n * s.duration_s
    return total, open_ended


def step_charge_Ah(step: Step) -> float | None:
    """Charge a step moves if it runs to its time end (A h, signed, > 0 charge);
    None for steps that end on voltage/current or hold power."""
    if step.kind == "current" and step.duration_s is not None:
        return step.value * step.duration_s / 3600.0
    if step.kind == "profile" and step.profile is not None and step.profile.quantity == "current_A":
        return float(np.sum(step.profile.values * step.profile.duration_s) / 3600.0)
    if step.kind == "rest":
        return 0.0
    return None


def throughput_Ah(steps: Iterable[Step]) -> float | None:
    """Charge throughput (sum of |I| dt, A h) of current steps; None if any
    step's charge is not known in advance."""
    tot = 0.0
    for s in steps:
        if s.kind == "current" and s.duration_s is not None:
            tot += abs(s.value) * s.duration_s / 3600.0
        elif s.kind == "profile" and s.profile is not None and s.profile.quantity == "current_A":
            tot += float(np.sum(np.abs(s.profile.values) * s.profile.duration_s) / 3600.0)
        elif s.kind in ("rest",) + CONTROL_KINDS:
            continue
        else:
            return None
    return tot


def resolve_c_rates(schedule: Schedule, capacity_Ah: float | None) -> Schedule:
    """Turn the C-rate values read from a file into amperes with *capacity_Ah*.

    Raises
    ------
    DataError
        A C-rate value and no capacity.
    """
    steps = []
    for k, s in enumerate(schedule.steps, 1):
        ends = s.ends
        if s.c_rate or any(e.c_rate for e in s.ends):
            if not capacity_Ah:
                raise DataError(f"schedule {schedule.name!r} step {k} ({s.label!r}) is written in C-rates: "
                                "give the cell capacity (--capacity-Ah or --cell) to convert it")
            ends = tuple(replace(e, value=e.value * capacity_Ah, c_rate=False) if e.c_rate else e for e in s.ends)
            if s.c_rate:
                f = capacity_Ah
                s = replace(s, value=s.value * f if s.kind in ("current", "cccv") else s.value,
                            cutoff_current_A=None if s.cutoff_current_A is None else s.cutoff_current_A * f,
                            current_limit_A=None if s.current_limit_A is None else s.current_limit_A * f,
                            c_rate=False)
        steps.append(replace(s, ends=ends))
    return replace(schedule, steps=steps, capacity_Ah=schedule.capacity_Ah or capacity_Ah)


def describe(schedule: Schedule, max_steps: int | None = None) -> dict[str, Any]:
    """A JSON-friendly summary: steps with their values and ends, the safety
    limits, the total known time (what ``cyclerkit info`` prints)."""
    total, open_ended = timed_total_s(schedule)
    rows = []
    for k, s in enumerate(schedule.steps, 1):
        if max_steps is not None and k > max_steps:
            break
        row: dict[str, Any] = {"step": k, "kind": s.kind, "label": s.label, "direction": s.direction}
        if s.kind in ("current", "power", "cccv", "cv"):
            row["value"] = s.value
            row["unit"] = "C" if s.c_rate and s.kind in ("current", "cccv") else s.unit
        if s.duration_s is not None:
            row["duration_s"] = s.duration_s
        if s.cv_voltage_V is not None:
            row["cv_voltage_V"] = s.cv_voltage_V
        if s.cutoff_current_A is not None:
            row["cutoff_current_A"] = s.cutoff_current_A
        if s.profile is not None:
            row["profile"] = {"segments": int(len(s.profile.values)), "duration_s": s.profile.total_s,
                              "quantity": s.profile.quantity,
                              "min": float(np.min(s.profile.values)), "max": float(np.max(s.profile.values))}
        if s.kind == "loop_end":
            row["loop_to"] = s.loop_to
            row["loop_count"] = s.loop_count
        if s.ends:
            row["ends"] = [f"{e.quantity} {e.operator} {e.value:g} -> {e.goto}" for e in s.ends]
        if s.note:
            row["note"] = s.note
        rows.append(row)
    safety = None
    if schedule.safety is not None:
        from dataclasses import asdict
        safety = asdict(schedule.safety)
    return {"name": schedule.name, "n_steps": len(schedule.steps), "steps": rows, "safety": safety,
            "timed_total_s": total, "open_ended_steps": open_ended, "capacity_Ah": schedule.capacity_Ah,
            "notes": list(schedule.notes), "source": dict(schedule.source),
            "sign_convention": "value > 0 CHARGES the cell (cyclerkit sign)"}


def describe_text(d: dict[str, Any], max_steps: int = 30) -> str:
    """Human-readable form of :func:`describe` (what ``cyclerkit info`` prints)."""
    def hms(x: float) -> str:
        h, r = divmod(int(round(x)), 3600)
        return f"{h}:{r // 60:02d}:{r % 60:02d}"

    lines = [f"schedule:    {d['name']}  ({d['source'].get('format', '?')}, {d['n_steps']} steps)",
             f"total time:  {hms(d['timed_total_s'])} ({d['timed_total_s']:.0f} s) of timed steps, loops run to "
             f"their counts" + (f"; + {d['open_ended_steps']} step(s) ending on voltage/current"
                                if d["open_ended_steps"] else "")]
    s = d.get("safety") or {}
    def g(k: str) -> str:
        return "-" if s.get(k) is None else f"{s[k]:g}"
    lines.append(f"safety:      voltage {g('voltage_min_V')}..{g('voltage_max_V')} V, current charge "
                 f"{g('charge_current_max_A')} A / discharge {g('discharge_current_max_A')} A"
                 + (f", {g('temperature_max_C')} degC (thermocouple {s['thermocouple']})" if s.get("thermocouple") else ""))
    lines.append("sign:        value > 0 charges (cyclerkit); limits: end conditions -> where the step goes")
    lines.append(f"{'#':>4} {'kind':<13}{'value':>12} {'unit':<4}{'time/s':>10}  limits / note")
    for r in d["steps"][:max_steps]:
        val = "" if "value" not in r else f"{r['value']:.6g}"
        extra = []
        if "cv_voltage_V" in r:
            extra.append(f"CV {r['cv_voltage_V']:g} V until {r.get('cutoff_current_A', 0) or 0:g} A")
        if "profile" in r:
            p = r["profile"]
            extra.append(f"{p['segments']} segments, {p['duration_s']:g} s, {p['min']:.4g}..{p['max']:.4g}")
        if "loop_count" in r:
            extra.append(f"repeat from {r['loop_to']!r} x{r['loop_count']}")
        extra += r.get("ends", [])
        if r.get("note"):
            extra.append(r["note"])
        dur = f"{r['duration_s']:.6g}" if "duration_s" in r else ""
        lines.append(f"{r['step']:>4} {r['kind']:<13}{val:>12} {r.get('unit', ''):<4}{dur:>10}  {'; '.join(extra)}")
    if d["n_steps"] > max_steps:
        lines.append(f"  ... {d['n_steps'] - max_steps} more steps (--steps N)")
    for n in d.get("notes", []):
        lines.append(f"note: {n}")
    return "\n".join(lines)
