"""Speed of ``cyclerkit export``: a 10-hour, 10 Hz current profile (360 000
segments, every one different) to every target, and a pulse procedure to
every target.  Each target is timed on its own (build, check, write into a
temporary folder, read back, move into place), then all together as one
``export(... "all")`` call.  Target: the whole profile export under 2 s.

Figures on a shared machine are noisy; the ratio against a baseline in the
same run (``numpy.savetxt`` of the same two columns, the plainest way to put
those numbers in a text file) is the comparable figure.

Run: ``python benchmarks/export_speed.py [--hours 10] [--hz 10] [--repeats 3]``.
"""
from __future__ import annotations

import argparse
import io
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from cyclerkit.schedules.export import TARGETS, export
from cyclerkit.schedules.limits import rating_from
from cyclerkit.schedules.model import Profile, Step
from cyclerkit.schedules.plan import TestPlan
from cyclerkit.schedules.sources import Drive

RATING = rating_from({"capacity_Ah": 5.0, "voltage_limits_V": [2.5, 4.2]},
                     ("benchmark", {"max_charge_current_A": 20.0, "max_discharge_current_A": 30.0}))


def _time(fn, repeats: int) -> float:
    fn()
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return statistics.median(ts)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hours", type=float, default=10.0)
    ap.add_argument("--hz", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    a = ap.parse_args()
    n = int(a.hours * 3600 * a.hz)
    dt = 1.0 / a.hz
    rng = np.random.default_rng(0)
    vals = np.round(np.clip(rng.normal(-4.0, 6.0, n), -29.0, 19.0), 4)
    prof = Drive([Step("profile", "drive profile", profile=Profile(dt * np.arange(n), np.full(n, dt), vals))],
                 soc_start=0.9)
    pulses = Drive([Step("current" if k % 4 else "rest", f"drive {k + 1}", value=(-1.0) ** k * 3.0 if k % 4 else 0.0,
                         duration_s=25.0) for k in range(60)], soc_start=0.9)
    plan = TestPlan(repeat=3)
    with tempfile.TemporaryDirectory() as tmp:
        base = _time(lambda: np.savetxt(io.StringIO(), np.column_stack([dt * np.arange(n), vals]), fmt="%.6g"),
                     a.repeats)
        print(f"{n} segments ({a.hours:g} h at {a.hz:g} Hz); baseline numpy.savetxt of 2 columns: {base:.3f} s")
        total = 0.0
        for t in ("maccor", "arbin", "pybamm", "csv"):
            s = _time(lambda t=t: export(prof, [t], Path(tmp) / t, rating=RATING, plan=plan), a.repeats)
            total += s
            print(f"  profile -> {t:8s} {s:7.3f} s  ({s / base:5.2f} x baseline)")
        s_all = _time(lambda: export(prof, list(TARGETS), Path(tmp) / "all", rating=RATING, plan=plan,
                                     strict=False), a.repeats)
        print(f"  profile -> all      {s_all:7.3f} s  ({s_all / base:5.2f} x baseline; biologic and neware skipped: "
              f"no verified profile step)  target < 2 s: {'met' if s_all < 2.0 else 'NOT met'}")
        s_p = _time(lambda: export(pulses, list(TARGETS), Path(tmp) / "pulses", rating=RATING, plan=plan), a.repeats)
        print(f"  60-step pulse procedure -> all 6 targets: {s_p:.3f} s")


if __name__ == "__main__":
    main()
