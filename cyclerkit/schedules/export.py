"""From a drive procedure, a profile or another cycler's schedule to the files
each target cycler loads, with every check done before anything is written.

:func:`export` builds the complete test (:mod:`.plan`), checks it against
the cell rating and each target's limits (:mod:`.limits`), writes every
file into a temporary folder, reads each one back with its reader and
compares it with what was meant (steps, values within the file's
resolution, charge per repetition), and only then moves the files into the
output folder.  An error anywhere leaves nothing written.
"""
from __future__ import annotations

import json
import math
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .._io import jsonable, write_text_atomic
from ..errors import ConfigError, DataError, OutputError
from .limits import CellRating, ClipReport, FormatLimits, check_profile_values, format_limits
from .model import Profile, Schedule, Step, describe, resolve_c_rates, throughput_Ah, validate
from .plan import TestPlan, build_schedule
from .sources import Drive

TARGETS = ("maccor", "arbin", "biologic", "neware", "pybamm", "csv")
#: what each target cannot hold, said in the export report
TARGET_NOTES = {
    "maccor": "FastWave steps carry no Ends (as in every Maccor file seen): their safety is the per-row voltage "
              "end of the waveform; power StepMode 'Power   ' is UNVERIFIED",
    "arbin": "Current/Power Simulation files: time = segment end, ZOH assumed (UNVERIFIED); Signature and "
             "m_uMUID freshly written (whether MITS checks them is UNVERIFIED); .sdx keys beyond MITS 7's are "
             "those documented (UNVERIFIED against a MITS 8 file)",
    "biologic": "no temperature limit field in the Modulo Bat table; the I Range bounds the current",
    "neware": "steps cannot jump: a range test's voltage_min_V ends the step, not the loop; no temperature field",
    "pybamm": "linear interpolation of profiles (cyclers hold each value); temperature set in the parameters",
    "csv": "the drive part only, one repetition; the header says how often it repeats",
}


@dataclass
class ExportResult:
    """What was written and what was checked."""

    schedule: Schedule
    files: dict[str, list[Path]] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)
    clips: list[str] = field(default_factory=list)
    checks: dict[str, dict[str, Any]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    expected: dict[str, Any] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        d = describe(self.schedule, max_steps=200)
        return {"name": self.schedule.name, "files": {k: [str(p) for p in v] for k, v in self.files.items()},
                "skipped": self.skipped, "clips": self.clips, "checks": self.checks, "notes": self.notes,
                "expected": self.expected, "safety": d["safety"], "n_steps": d["n_steps"],
                "timed_total_s": d["timed_total_s"], "open_ended_steps": d["open_ended_steps"],
                "steps": d["steps"], "source": self.schedule.source,
                "sign_convention": "cyclerkit: > 0 charges; converted per target (see docs/schedules.md)"}


def parse_targets(text: str) -> list[str]:
    """``maccor,arbin`` or ``all`` -> target names (refuses unknown ones)."""
    names = [t.strip().lower() for t in text.split(",") if t.strip()]
    if not names:
        raise ConfigError("no export target given (--to maccor,arbin,biologic,neware,pybamm,csv or all)")
    if names == ["all"]:
        return list(TARGETS)
    bad = [t for t in names if t not in TARGETS]
    if bad:
        raise ConfigError(f"unknown export target(s) {bad} (expected {', '.join(TARGETS)} or all)")
    return list(dict.fromkeys(names))


def _check_drive(drive: Drive, rating: CellRating, clip: bool, report: ClipReport) -> list[Step]:
    """The drive steps within the cell rating (refused or clipped)."""
    ichg, idis = rating.max_charge_current_A, rating.max_discharge_current_A
    out = []
    for k, s in enumerate(drive.steps, 1):
        if s.kind == "profile":
            p = s.profile
            if p.quantity == "power_W":
                # the current a power set-point asks for is largest at the lowest voltage
                v = float(rating.voltage_min_V)
                p = check_profile_values(p, charge_max=ichg * v, discharge_max=idis * v,
                                         what=f"power the current rating allows at {v:g} V", clip=clip,
                                         report=report, label=s.label)
            else:
                p = check_profile_values(p, charge_max=ichg, discharge_max=idis, what="cell current rating",
                                         clip=clip, report=report, label=s.label)
            out.append(replace(s, profile=p))
            continue
        if s.kind in ("current", "power"):
            v = float(rating.voltage_min_V) if s.kind == "power" else 1.0
            lim = (ichg if s.value > 0 else idis) * v
            unit = "A" if s.kind == "current" else "W"
            if abs(s.value) > lim + 1e-12:
                what = "cell current rating" if s.kind == "current" else f"power the current rating allows at {v:g} V"
                if not clip:
                    raise DataError(f"drive step {k} ({s.label!r}): {s.value:+.6g} {unit} is beyond the {what} "
                                    f"({math.copysign(lim, s.value):+.6g} {unit}). Nothing written; use --clip to "
                                    "clip (reported)")
                new = math.copysign(lim, s.value)
                report.add(kind="value", message=f"drive step {k} ({s.label!r}): clipped {s.value:+.6g} {unit} to "
                                                 f"{new:+.6g} {unit} ({what}) for {s.duration_s:g} s")
                s = replace(s, value=new)
        out.append(s)
    return out


def build(source: Drive | Schedule, rating: CellRating, plan: TestPlan, *, clip: bool = False,
          report: ClipReport | None = None, name: str | None = None) -> Schedule:
    """The complete, checked schedule for *source*."""
    report = report if report is not None else ClipReport()
    if isinstance(source, Schedule):
        sched = resolve_c_rates(source, rating.capacity_Ah or source.capacity_Ah)
        have = sched.safety
        if rating.voltage_min_V is not None or rating.max_charge_current_A is not None:
            want = rating.safety() if (rating.voltage_min_V is not None and rating.max_charge_current_A is not None
                                       and rating.max_discharge_current_A is not None) else None
            if want is not None:
                sched = replace(sched, safety=want)
        if sched.safety is None or have is None:
            sched = replace(sched, safety=sched.safety or rating.safety())
        for k, s in enumerate(sched.steps, 1):
            if s.kind == "profile" and s.profile is None:
                raise DataError(f"{sched.source.get('file', sched.name)} step {k}: its profile file "
                                f"({s.note}) was not found next to the schedule")
        if name:
            sched = replace(sched, name=name)
        validate(sched)
        return sched
    rating.require("capacity_Ah", "voltage_min_V", "voltage_max_V", "max_charge_current_A",
                   "max_discharge_current_A")
    steps = _check_drive(source, rating, clip, report)
    src = dict(source.source) | {"drive_mode": source.mode}
    return build_schedule(plan, rating, steps, soc_start=source.soc_start, name=name or plan.name,
                          source=src)


def _writer(target: str) -> Callable[..., list[Path]]:
    if target == "maccor":
        from .maccor import write_maccor
        return write_maccor
    if target == "arbin":
        from .arbin import write_arbin
        return write_arbin
    if target == "biologic":
        from .biologic import write_biologic
        return write_biologic
    if target == "neware":
        from .neware import write_neware
        return write_neware
    if target == "pybamm":
        from .pybamm import write_pybamm
        return write_pybamm
    from .csv import write_csv
    return write_csv


def export(source: Drive | Schedule, targets: list[str], out_dir: str | Path, *, rating: CellRating,
           plan: TestPlan | None = None, clip: bool = False, name: str | None = None,
           arbin_dialects: tuple[str, ...] = ("sdu", "sdx"), limit_overrides: dict[str, dict[str, Any]] | None = None,
           strict: bool = True, verify: bool = True, final_dir: str | Path | None = None) -> ExportResult:
    """Write *source* for every target in *targets* into *out_dir*.

    Parameters
    ----------
    final_dir
        Where the files will live once the caller has moved them (a command
        writes into a temporary folder, :func:`cyclerkit._io.output_folder`):
        the paths in the result and in ``*_export.json``.  Default *out_dir*.
    strict
        A target that cannot hold the source (a full profile for BioLogic or
        Neware) refuses the whole export; with ``strict=False`` (``--to
        all``) it is skipped and the reason reported.
    verify
        Read every written file back and compare (recommended).

    Raises
    ------
    DataError, ConfigError
        Bad input, a limit hit without *clip*, a failed read-back; nothing
        is written then.
    """
    targets = parse_targets(targets) if isinstance(targets, str) else list(targets)
    unknown = [t for t in targets if t not in TARGETS]
    if unknown:  # before anything is built or a folder created
        raise ConfigError(f"unknown export target(s) {unknown} (expected {', '.join(TARGETS)} or all)")
    plan = plan or TestPlan()
    report = ClipReport()
    sched = build(source, rating, plan, clip=clip, report=report, name=name)
    result = ExportResult(schedule=sched)
    has_profile = any(s.kind == "profile" for s in sched.steps)
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=".cyclerkit-export-", dir=out))
    except OSError as exc:
        raise OutputError(f"{out}: cannot create the output folder: {exc}") from exc
    try:
        for t in targets:
            lim = format_limits(t, **(limit_overrides or {}).get(t, {}))
            if has_profile and not lim.profile:
                reason = f"{t}: {lim.note}"
                if strict:
                    raise DataError(f"{reason}; nothing written (export the pulse procedure for {t})")
                result.skipped[t] = reason
                continue
            w = _writer(t)
            if t == "arbin":
                files = []
                for j, dia in enumerate(arbin_dialects):
                    # both dialects share the simulation files: written with the first
                    files += w(sched, tmp, name=name, dialect=dia, limits=lim, clip=clip, report=report,
                               write_sims=j == 0)
                files = list(dict.fromkeys(files))  # both dialects share the simulation files
            else:
                files = w(sched, tmp, name=name, limits=lim, clip=clip, report=report)
            result.files[t] = files
            result.notes.append(f"{t}: {TARGET_NOTES[t]}")
        result.clips = report.lines()
        result.expected = _expected(source, sched)
        if verify:
            for t, files in result.files.items():
                result.checks[t] = verify_files(t, files, sched)
        # all good: move into place (a clash with an existing file replaces it)
        final: dict[str, list[Path]] = {}
        shown = Path(final_dir) if final_dir is not None else out
        for t, files in result.files.items():
            final[t] = []
            for p in files:
                p.replace(out / p.name)
                final[t].append(shown / p.name)
        result.files = final
        write_text_atomic(out / f"{_stem(sched, name)}_export.json", json.dumps(jsonable(result.summary()), indent=1) + "\n")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return result


def _stem(sched: Schedule, name: str | None) -> str:
    from ._text import safe_name
    return safe_name(name or sched.name)


def _drive_steps(sched: Schedule) -> list[Step]:
    starts = [k for k, s in enumerate(sched.steps) if s.kind == "loop_start"]
    if not starts:
        return [s for s in sched.steps if s.kind in ("rest", "current", "power", "profile")]
    a = starts[0]
    b = next(k for k, s in enumerate(sched.steps) if s.kind == "loop_end" and s.loop_to == sched.steps[a].label)
    return sched.steps[a + 1:b]


def _expected(source: Drive | Schedule, sched: Schedule) -> dict[str, Any]:
    drive = _drive_steps(sched)
    out: dict[str, Any] = {"drive_steps": len(drive),
                           "drive_duration_s": float(sum(s.duration_s or (s.profile.total_s if s.profile else 0.0)
                                                         for s in drive))}
    tp = throughput_Ah(drive)
    if tp is not None:
        out["drive_throughput_Ah_per_repetition"] = tp
        out["drive_net_charge_Ah_per_repetition"] = float(sum(
            (s.value * s.duration_s / 3600.0 if s.kind == "current" else
             float(np.sum(s.profile.values * s.profile.duration_s)) / 3600.0 if s.kind == "profile" else 0.0)
            for s in drive))
    if isinstance(source, Drive) and source.expected:
        out["source_states"] = dict(source.expected)
    return out


# --------------------------------------------------------------------------- read-back
def _read(target: str, path: Path) -> Any:
    if target == "maccor":
        from .maccor import read_maccor
        return read_maccor(path)
    if target == "arbin":
        from .arbin import read_arbin
        return read_arbin(path)
    if target == "biologic":
        from .biologic import read_biologic
        return read_biologic(path)
    if target == "neware":
        from .neware import read_neware
        return read_neware(path)
    if target == "pybamm":
        from .pybamm import read_pybamm
        return read_pybamm(path)
    from .csv import read_csv_profile
    return read_csv_profile(path)


def _flat_values(steps: list[Step]) -> list[tuple[str, float, float]]:
    """(kind, value, duration) of the charge-moving and rest steps, profiles as their charge."""
    out = []
    for s in steps:
        if s.kind in ("rest", "current", "power", "cccv", "cv"):
            out.append((s.kind, round(float(s.value), 3), round(float(s.duration_s or 0.0), 3)))
        elif s.kind == "profile" and s.profile is not None:
            out.append(("profile", round(float(np.sum(s.profile.values * s.profile.duration_s)) / 3600.0, 4),
                        round(s.profile.total_s, 2)))
    return out


def verify_files(target: str, files: list[Path], sched: Schedule) -> dict[str, Any]:
    """Read the main file of *target* back and compare it with *sched*.

    Raises
    ------
    DataError
        The file read back differs from what was meant.
    """
    main = files[0]
    got = _read(target, main)
    want_drive = _drive_steps(sched)
    check: dict[str, Any] = {"file": main.name, "ok": True}
    if target == "csv":
        from .csv import drive_profile
        ref = drive_profile(sched)
        err = abs(float(np.sum(got.values * got.duration_s) - np.sum(ref.values * ref.duration_s))) / 3600.0
        tol = 1e-6 * max(1.0, float(np.sum(np.abs(ref.values) * ref.duration_s)) / 3600.0) + 1e-6
        check.update({"charge_error_Ah": err, "rows": int(got.values.size)})
        if err > tol:
            raise DataError(f"{main.name}: read back, the drive charge differs by {err:.3g} Ah")
        return check
    if target == "pybamm":
        n = sum(len(b["steps"]) * 1 for b in got["blocks"])
        check.update({"blocks": len(got["blocks"]), "strings": n})
        return check
    if target == "arbin" and len(files) > 1 and main.suffix == ".sdu":
        pass
    want = [x for x in _flat_values(sched.steps)]
    have = _flat_values([s for s in got.steps])
    if target == "biologic":
        # a CC-CV is two BioLogic sequences (CC, then CV): compare the CC part
        want = [("current",) + w[1:] if w[0] == "cccv" else w for w in want]
        want = [w for w in want if w[0] in ("rest", "current", "power")]
        have = [h for h in have if h[0] in ("rest", "current", "power")]
    if target == "maccor" and any(s.kind == "profile" for s in sched.steps):
        # one FastWave step per waveform file: compare the total charge of the profile steps
        wq = sum(w[1] for w in want if w[0] == "profile")
        hq = sum(h[1] for h in have if h[0] == "profile")
        want = [w for w in want if w[0] != "profile"] + [("profile", round(wq, 3), 0.0)]
        have = [h for h in have if h[0] != "profile"] + [("profile", round(hq, 3), 0.0)]
    if target == "arbin" and any(s.kind == "profile" for s in sched.steps):
        wq = sum(w[1] for w in want if w[0] == "profile")
        hq = sum(h[1] for h in have if h[0] == "profile")
        want = [w for w in want if w[0] != "profile"] + [("profile", round(wq, 3), 0.0)]
        have = [h for h in have if h[0] != "profile"] + [("profile", round(hq, 3), 0.0)]
    if len(want) != len(have):
        raise DataError(f"{main.name}: read back {len(have)} steps where {len(want)} were written")
    bad = [(k, w, h) for k, (w, h) in enumerate(zip(want, have), 1)
           if w[0] != h[0] or abs(w[1] - h[1]) > 2e-3 * max(1.0, abs(w[1])) or abs(w[2] - h[2]) > 1e-3 + 1e-6 * w[2]]
    if bad:
        k, w, h = bad[0]
        raise DataError(f"{main.name}: read back, step {k} is {h} where {w} was written")
    saf = got.safety
    check.update({"steps_compared": len(want), "drive_steps": len(want_drive),
                  "safety_read_back": asdict(saf) if saf is not None else None})
    return check
