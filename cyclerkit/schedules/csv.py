"""Plain CSV profile for any other cycler: the drive part of the test as a
zero-order-hold time series.

Layout::

    # cyclerkit drive profile: <name>
    # sign: current_A > 0 CHARGES the cell (cyclerkit/BDF sign; PyBaMM and most vehicle tools use the opposite)
    # hold: zero-order; each value holds from time_s for duration_s
    # repeat: 5 | until voltage_min_V
    # safety: voltage 2.9..4.3 V, current -105..+52.5 A
    time_s,duration_s,current_A          (power_W in power mode)
    0,25,-30.5

One row per pulse step (a rest is a zero row) or per profile segment, one
repetition of the drive part; the header comments say how often it repeats
and the safety window.  The reader takes any ``time_s`` + ``current_A`` /
``power_W`` CSV with ``#`` comment lines (``duration_s`` optional: the
differences of ``time_s``, the last repeating the one before).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from .._io import atomic_path
from ..errors import DataError, ParseError
from ._text import join_columns, num, safe_name
from .model import Profile, SafetyLimits, Schedule, Step


def drive_profile(schedule: Schedule) -> Profile:
    """One repetition of the drive part (inside the outermost loop, or the
    whole schedule without loops) as a :class:`Profile`."""
    steps = schedule.steps
    starts = [k for k, s in enumerate(steps) if s.kind == "loop_start"]
    if starts:
        a = starts[0]
        b = next(k for k, s in enumerate(steps) if s.kind == "loop_end" and s.loop_to == steps[a].label)
        body = steps[a + 1:b]
    else:
        body = steps
    t, d, v, q = [], [], [], set()
    for s in body:
        if s.kind == "profile":
            t.append(s.profile.time_s - s.profile.time_s[0])
            d.append(s.profile.duration_s)
            v.append(s.profile.values)
            q.add(s.profile.quantity)
        elif s.kind in ("rest", "current", "power") and s.duration_s is not None:
            t.append(np.array([0.0]))
            d.append(np.array([s.duration_s]))
            v.append(np.array([0.0 if s.kind == "rest" else s.value]))
            if s.kind != "rest":
                q.add("current_A" if s.kind == "current" else "power_W")
        elif s.kind in ("loop_start", "loop_end", "advance_cycle", "end"):
            continue
        else:
            raise DataError(f"{schedule.name} step {s.label!r}: a {s.kind} step has no fixed-time CSV form")
    if not d:
        raise DataError(f"{schedule.name}: no timed drive steps to write as a CSV profile")
    if len(q) > 1:
        raise DataError(f"{schedule.name}: the drive part mixes current and power steps")
    dur = np.concatenate(d)
    return Profile(np.concatenate([[0.0], np.cumsum(dur)[:-1]]), dur, np.concatenate(v).astype(float),
                   q.pop() if q else "current_A")


def csv_text(schedule: Schedule) -> str:
    p = drive_profile(schedule)
    safety = schedule.safety or SafetyLimits()
    col = p.quantity
    loops = [s for s in schedule.steps if s.kind == "loop_end"]
    rep = ("until voltage_min_V" if schedule.source.get("until_voltage") else str(loops[0].loop_count)) if loops else "1"
    head = [f"# cyclerkit drive profile: {schedule.name}",
            f"# sign: {col} > 0 CHARGES the cell (cyclerkit/BDF sign; PyBaMM and most vehicle tools use the opposite)",
            "# hold: zero-order; each value holds from time_s for duration_s",
            f"# repeat: {rep}"]
    if safety.voltage_min_V is not None:
        head.append(f"# safety: voltage {num(safety.voltage_min_V)}..{num(safety.voltage_max_V)} V, current "
                    f"-{num(safety.discharge_current_max_A or 0)}..+{num(safety.charge_current_max_A or 0)} A")
    head.append(f"time_s,duration_s,{col}")
    return "\n".join(head) + "\n" + join_columns([p.time_s, p.duration_s, p.values], [4, 4, 6], sep=",")


def write_csv(schedule: Schedule, out_dir: str | Path, *, name: str | None = None, **_: object) -> list[Path]:
    """Write ``<name>_profile.csv``."""
    text = csv_text(schedule)
    target = Path(out_dir) / f"{safe_name(name or schedule.name)}_profile.csv"
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return [target]


def read_csv_profile(path: str | Path) -> Profile:
    """Read a ``time_s`` + ``current_A`` | ``power_W`` CSV (cyclerkit sign).

    Raises
    ------
    ParseError
        Missing columns, non-numeric or non-finite values (with the line),
        time not increasing.
    """
    path = Path(path)
    fast = _fast_csv(path)
    if fast is not None:
        return fast
    try:
        lines = path.read_text(encoding="utf-8-sig").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise ParseError(path, f"cannot read profile CSV: {exc}") from exc
    body = [(k, ln) for k, ln in enumerate(lines, 1) if ln.strip() and not ln.lstrip().startswith("#")]
    if not body:
        raise ParseError(path, "no header line")
    hline, header = body[0][0], [h.strip() for h in body[0][1].split(",")]
    qty = "current_A" if "current_A" in header else "power_W" if "power_W" in header else None
    if "time_s" not in header or qty is None:
        raise ParseError(path, f"header {header}: needs time_s and current_A or power_W", line=hline)
    it, iv = header.index("time_s"), header.index(qty)
    idur = header.index("duration_s") if "duration_s" in header else None
    t, v, d = [], [], []
    for k, ln in body[1:]:
        f = ln.split(",")
        try:
            row = [float(f[it]), float(f[iv])] + ([float(f[idur])] if idur is not None else [])
        except (ValueError, IndexError):
            raise ParseError(path, f"not numbers: {ln[:60]!r}", line=k) from None
        if not all(np.isfinite(row)):
            raise ParseError(path, f"NaN or infinite value: {ln[:60]!r}", line=k)
        t.append(row[0])
        v.append(row[1])
        if idur is not None:
            d.append(row[2])
    if not t:
        raise ParseError(path, "no data rows")
    ta = np.asarray(t)
    if (np.diff(ta) <= 0).any():
        j = int(np.flatnonzero(np.diff(ta) <= 0)[0])
        raise ParseError(path, f"time_s does not increase after {ta[j]:g} s", line=body[j + 2][0])
    if idur is not None:
        da = np.asarray(d)
    else:
        da = np.append(np.diff(ta), np.diff(ta)[-1] if ta.size > 1 else 1.0)
    if (da <= 0).any():
        raise ParseError(path, "duration_s must be > 0")
    return Profile(ta, da, np.asarray(v, float), qty)


def _fast_csv(path: Path) -> Profile | None:
    """pyarrow's multi-threaded reader for a well-formed file: ``#`` lines only before the header
    (as cyclerkit writes them), numbers in every cell (None otherwise: the line reader then names
    the problem)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    try:
        with open(path, "rb") as fh:
            head = fh.read(1 << 16)
        lines = head.split(b"\n")
        skip = 0
        while skip < len(lines) - 1 and lines[skip].lstrip().lstrip(b"\xef\xbb\xbf").startswith(b"#"):
            skip += 1
        if skip == len(lines) - 1:
            return None
        header = [h.strip() for h in lines[skip].decode("utf-8-sig").split(",")]
        if len(set(header)) != len(header) or "time_s" not in header:
            return None
        qty = "current_A" if "current_A" in header else "power_W" if "power_W" in header else None
        if qty is None:
            return None
        wanted = ["time_s", qty] + (["duration_s"] if "duration_s" in header else [])
        table = pacsv.read_csv(path, read_options=pacsv.ReadOptions(skip_rows=skip + 1, column_names=header),
                               convert_options=pacsv.ConvertOptions(
                                   include_columns=wanted, column_types={c: pa.float64() for c in wanted}))
    except (OSError, UnicodeDecodeError, pa.ArrowInvalid):
        return None
    if table.num_rows == 0 or any(table[c].null_count for c in wanted):
        return None
    t = table["time_s"].to_numpy()
    v = table[qty].to_numpy()
    d = table["duration_s"].to_numpy() if "duration_s" in header else None
    if not (np.isfinite(t).all() and np.isfinite(v).all()) or (np.diff(t) <= 0).any():
        return None
    if d is None:
        d = np.append(np.diff(t), np.diff(t)[-1] if t.size > 1 else 1.0)
    if not np.isfinite(d).all() or (d <= 0).any():
        return None
    return Profile(t, d, v, qty)


def profile_step(profile: Profile, label: str = "drive profile") -> Step:
    return Step("profile", label, profile=profile)
