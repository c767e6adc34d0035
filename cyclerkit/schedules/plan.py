"""A complete test around the drive part: preconditioning, SOC setting, the
drive repeated N times or until the lower voltage limit, final rest and an
optional capacity check, declared in a small TOML (``--test test.toml``).

Layout of the test TOML (every key optional; defaults below, currents as
C-rates of the cell capacity, capped at the cell's rating)::

    name = "UDDS range test"
    [precondition]           # CC-CV charge to voltage_max_V, then rest
    enabled = true
    charge_c_rate = 0.5
    cutoff_c_rate = 0.05     # CV ends when |I| <= this
    rest_s = 3600
    [soc]                    # discharge by counted charge from full
    start = 0.9              # default: the procedure's starting SOC
    c_rate = 0.5
    rest_s = 3600
    [drive]
    repeat = 1               # N repetitions of the drive procedure, or
    until_voltage = false    # a range test: repeat until voltage_min_V
    max_repeats = 1000       # loop count of a range test
    log_interval_s = 1.0
    [final]
    rest_s = 3600
    [capacity_check]         # CC-CV charge, rest, CC discharge to voltage_min_V, rest
    enabled = false
    c_rate = 0.33
    rest_s = 1800
    [limits]                 # cell rating (see cyclerkit.schedules.limits)
    max_discharge_current_A = 100.0

Test flow (labels in quotes): "initial rest" -> "precondition CC-CV" ->
"precondition rest" -> "SOC set" -> "SOC rest" -> loop {drive steps} ->
"final rest" -> capacity check -> "safe end" (rest) -> "end".  Every drive
step ends early at ``voltage_min_V`` (discharging) and jumps to "final
rest" (that is how a range test stops); charging drive steps end early at
``voltage_max_V`` (next step).  The safety limits go on every step and jump
to "safe end".
"""
from __future__ import annotations

import math
import sys
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

from .._io import read_config_text
from ..errors import ConfigError, DataError
from .limits import CellRating, rating_fields
from .model import NEXT, SAFE_END, End, Schedule, Step, validate

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

FINAL_REST = "final rest"
SAFE_END_LABEL = SAFE_END


@dataclass(frozen=True)
class TestPlan:
    """The test around the drive part (see the module docstring)."""

    __test__ = False  # not a pytest test class

    name: str = "cyclerkit drive test"
    initial_rest_s: float = 600.0
    precondition: bool = True
    precondition_charge_c_rate: float = 0.5
    cutoff_c_rate: float = 0.05
    precondition_rest_s: float = 3600.0
    precondition_timeout_s: float | None = None
    soc_start: float | None = None
    soc_c_rate: float = 0.5
    soc_rest_s: float = 3600.0
    repeat: int = 1
    until_voltage: bool = False
    max_repeats: int = 1000
    drive_log_interval_s: float = 1.0
    final_rest_s: float = 3600.0
    capacity_check: bool = False
    capacity_check_c_rate: float = 0.33
    capacity_check_rest_s: float = 1800.0
    safe_end_rest_s: float = 60.0
    limits: dict[str, Any] = field(default_factory=dict)
    source: str = "defaults"

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float) and not math.isfinite(v):
                raise ConfigError(f"test plan: {f.name} is {v} (NaN or infinite)")
        for name in ("precondition_charge_c_rate", "cutoff_c_rate", "soc_c_rate", "capacity_check_c_rate",
                     "drive_log_interval_s"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"test plan ({self.source}): {name} must be > 0, got {getattr(self, name)}")
        for name in ("initial_rest_s", "precondition_rest_s", "soc_rest_s", "final_rest_s",
                     "capacity_check_rest_s", "safe_end_rest_s"):
            if getattr(self, name) < 0:
                raise ConfigError(f"test plan ({self.source}): {name} must be >= 0 s, got {getattr(self, name)}")
        if self.soc_start is not None and not 0.0 <= self.soc_start <= 1.0:
            raise ConfigError(f"test plan ({self.source}): soc.start must be within 0..1, got {self.soc_start}")
        if self.repeat < 1 or self.max_repeats < 1:
            raise ConfigError(f"test plan ({self.source}): drive.repeat and drive.max_repeats must be >= 1")


_TOML_MAP = {
    ("", "name"): "name", ("", "initial_rest_s"): "initial_rest_s",
    ("precondition", "enabled"): "precondition", ("precondition", "charge_c_rate"): "precondition_charge_c_rate",
    ("precondition", "cutoff_c_rate"): "cutoff_c_rate", ("precondition", "rest_s"): "precondition_rest_s",
    ("precondition", "timeout_s"): "precondition_timeout_s",
    ("soc", "start"): "soc_start", ("soc", "c_rate"): "soc_c_rate", ("soc", "rest_s"): "soc_rest_s",
    ("drive", "repeat"): "repeat", ("drive", "until_voltage"): "until_voltage",
    ("drive", "max_repeats"): "max_repeats", ("drive", "log_interval_s"): "drive_log_interval_s",
    ("final", "rest_s"): "final_rest_s", ("final", "safe_end_rest_s"): "safe_end_rest_s",
    ("capacity_check", "enabled"): "capacity_check", ("capacity_check", "c_rate"): "capacity_check_c_rate",
    ("capacity_check", "rest_s"): "capacity_check_rest_s",
}


def load_test(path: str | Path | None) -> TestPlan:
    """Read a test TOML (None: the defaults).

    Raises
    ------
    ConfigError
        Unreadable file, unknown table or key, wrong type.
    """
    if path is None:
        return TestPlan()
    path = Path(path)
    try:
        doc = tomllib.loads(read_config_text(path, "test file"))
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from exc
    kw: dict[str, Any] = {"source": str(path)}
    types = {f.name: f.type for f in fields(TestPlan)}
    for key, val in doc.items():
        if key == "limits":
            if not isinstance(val, dict):
                raise ConfigError(f"{path}: [limits] must be a table")
            kw["limits"] = rating_fields(val, f"{path} [limits]")
            continue
        items = val.items() if isinstance(val, dict) else [(None, val)]
        for sub, v in items:
            k = ("", key) if sub is None else (key, sub)
            if k not in _TOML_MAP:
                known = sorted({f"[{a}] {b}" if a else b for a, b in _TOML_MAP})
                raise ConfigError(f"{path}: unknown key {'.'.join(x for x in k if x)!r} (expected one of: "
                                  f"{', '.join(known)}, [limits] ...)")
            name = _TOML_MAP[k]
            t = str(types[name])
            ok = (isinstance(v, bool) if t == "bool" else isinstance(v, str) if t == "str"
                  else isinstance(v, int) and not isinstance(v, bool) if t == "int"
                  else isinstance(v, (int, float)) and not isinstance(v, bool))
            if not ok:
                raise ConfigError(f"{path}: {'.'.join(x for x in k if x)} must be {t.split(' ')[0]}, got {v!r}")
            kw[name] = float(v) if "float" in t and not isinstance(v, bool) else v
    return TestPlan(**kw)


def _time_end(d: float) -> tuple[float, ...]:
    return (d,)


def _cc_current(c_rate: float, capacity_Ah: float, cap_A: float) -> float:
    return min(c_rate * capacity_Ah, cap_A)


def build_schedule(plan: TestPlan, rating: CellRating, drive: list[Step], *, soc_start: float | None,
                   name: str | None = None, notes: list[str] | None = None,
                   source: dict[str, Any] | None = None) -> Schedule:
    """The whole test as a :class:`Schedule` (see the module docstring).

    Parameters
    ----------
    drive
        The drive part: rest / current / power / profile steps (cyclerkit sign).
    soc_start
        SOC the drive starts at (the procedure's); the plan's ``soc.start``
        overrides it; 1.0 or None skips the SOC-setting discharge.
    """
    rating.require("capacity_Ah", "voltage_min_V", "voltage_max_V", "max_charge_current_A",
                   "max_discharge_current_A")
    if not drive:
        raise DataError("empty procedure: no drive steps to export")
    cap, vmin, vmax = float(rating.capacity_Ah), float(rating.voltage_min_V), float(rating.voltage_max_V)
    ichg, idis = float(rating.max_charge_current_A), float(rating.max_discharge_current_A)
    soc0 = plan.soc_start if plan.soc_start is not None else soc_start
    steps: list[Step] = []
    notes = list(notes or [])
    if plan.initial_rest_s > 0:
        steps.append(Step("rest", "initial rest", duration_s=plan.initial_rest_s, log_interval_s=30.0))
    if plan.precondition:
        i_cc = _cc_current(plan.precondition_charge_c_rate, cap, ichg)
        timeout = plan.precondition_timeout_s or max(3600.0, 1.5 * 3600.0 * cap / i_cc + 7200.0)
        steps.append(Step("cccv", "precondition CC-CV", value=i_cc, cv_voltage_V=vmax,
                          cutoff_current_A=_cc_current(plan.cutoff_c_rate, cap, ichg), duration_s=round(timeout),
                          log_interval_s=10.0, note=f"charge to {vmax:g} V at {i_cc:.4g} A, CV to "
                                                    f"{plan.cutoff_c_rate:g} C"))
        if plan.precondition_rest_s > 0:
            steps.append(Step("rest", "precondition rest", duration_s=plan.precondition_rest_s, log_interval_s=30.0))
    i_set = _cc_current(plan.soc_c_rate, cap, idis)
    # counted charge on the cyclers' 1 s time grid (the charge is then exact to i_set x 0.5 s)
    t_set = float(round(3600.0 * (1.0 - soc0) * cap / i_set)) if soc0 is not None else 0.0
    if soc0 is not None and t_set >= 1.0:
        if not plan.precondition:
            notes.append("SOC set by counted charge assumes the cell starts full (preconditioning is off)")
        dq_Ah = i_set * t_set / 3600.0
        steps.append(Step("current", "SOC set", value=-i_set, duration_s=t_set,
                          ends=(End("voltage_V", "<=", vmin, FINAL_REST),), log_interval_s=10.0,
                          note=f"discharge {dq_Ah:.4g} Ah ({1 - soc0:.3g} of {cap:g} Ah) to SOC {soc0:.3g}"))
        if plan.soc_rest_s > 0:
            steps.append(Step("rest", "SOC rest", duration_s=plan.soc_rest_s, log_interval_s=30.0))
    count = plan.max_repeats if plan.until_voltage else plan.repeat
    steps.append(Step("loop_start", "drive loop", note="range test: until voltage_min_V" if plan.until_voltage
                      else f"{count} repetition(s)"))
    for k, s in enumerate(drive, 1):
        ends = list(s.ends)
        if s.kind in ("current", "power", "profile"):
            if s.kind == "profile" or s.value < 0:
                ends.append(End("voltage_V", "<=", vmin, FINAL_REST))
            if s.kind != "profile" and s.value > 0:
                ends.append(End("voltage_V", ">=", vmax, NEXT))
        label = s.label if s.label and s.label not in {x.label for x in steps} else f"drive {k}"
        steps.append(replace(s, label=label, ends=tuple(ends),
                             log_interval_s=min(s.log_interval_s, plan.drive_log_interval_s)))
    steps.append(Step("loop_end", "drive loop end", loop_to="drive loop", loop_count=int(count)))
    steps.append(Step("rest", FINAL_REST, duration_s=max(plan.final_rest_s, 1.0), log_interval_s=30.0))
    if plan.capacity_check:
        i_c = _cc_current(plan.precondition_charge_c_rate, cap, ichg)
        i_d = _cc_current(plan.capacity_check_c_rate, cap, idis)
        steps += [
            Step("cccv", "capacity CC-CV", value=i_c, cv_voltage_V=vmax,
                 cutoff_current_A=_cc_current(plan.cutoff_c_rate, cap, ichg),
                 duration_s=round(max(3600.0, 1.5 * 3600.0 * cap / i_c + 7200.0)), log_interval_s=10.0),
            Step("rest", "capacity charge rest", duration_s=max(plan.capacity_check_rest_s, 1.0), log_interval_s=30.0),
            Step("current", "capacity discharge", value=-i_d, ends=(End("voltage_V", "<=", vmin, NEXT),),
                 duration_s=round(1.5 * 3600.0 * cap / i_d), log_interval_s=10.0,
                 note=f"capacity at {plan.capacity_check_c_rate:g} C to {vmin:g} V"),
            Step("rest", "capacity rest", duration_s=max(plan.capacity_check_rest_s, 1.0), log_interval_s=30.0),
        ]
    steps.append(Step("rest", SAFE_END_LABEL, duration_s=max(plan.safe_end_rest_s, 1.0), log_interval_s=10.0,
                      note="target of every safety limit: rest, then end"))
    steps.append(Step("end", "end"))
    sched = Schedule(name=name or plan.name, steps=steps, safety=rating.safety(), capacity_Ah=cap, notes=notes,
                     source=dict(source or {}) | {"test_plan": plan.source,
                                                  "soc_start": soc0, "repeat": None if plan.until_voltage else count,
                                                  "until_voltage": plan.until_voltage,
                                                  "rating_origin": dict(rating.origin)})
    validate(sched)
    return sched
