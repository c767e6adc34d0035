"""Schedules: export, read back, same steps, limits and profile within the
file's resolution (property-based over random procedures and profiles)."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cyclerkit.schedules.arbin import read_arbin, read_sim_file, write_arbin
from cyclerkit.schedules.biologic import read_biologic, write_biologic
from cyclerkit.schedules.csv import read_csv_profile, write_csv
from cyclerkit.schedules.export import TARGETS, export
from cyclerkit.schedules.limits import rating_from
from cyclerkit.schedules.maccor import read_maccor, write_maccor
from cyclerkit.schedules.maccor_waveform import read_mwf
from cyclerkit.schedules.model import Profile, Step
from cyclerkit.schedules.neware import read_neware, write_neware
from cyclerkit.schedules.plan import TestPlan, build_schedule
from cyclerkit.schedules.pybamm import read_pybamm, write_pybamm

RATING = rating_from({"capacity_Ah": 5.0, "voltage_limits_V": [3.0, 4.2]},
                     ("test", {"max_charge_current_A": 10.0, "max_discharge_current_A": 15.0}))

steps_st = st.lists(
    st.tuples(st.sampled_from(["rest", "current"]), st.floats(-14.9, 9.9, allow_nan=False),
              st.integers(1, 600)), min_size=1, max_size=12)


def _drive(rows) -> list[Step]:
    out = []
    for k, (kind, val, dur) in enumerate(rows, 1):
        val = round(val, 4)
        if kind == "rest" or val == 0:
            out.append(Step("rest", f"drive {k}", duration_s=float(dur)))
        else:
            out.append(Step("current", f"drive {k}", value=val, duration_s=float(dur)))
    return out


def _power(sched):
    return [(s.kind, s.value, s.duration_s) for s in sched.steps if s.kind in ("rest", "current", "cccv")]


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(rows=steps_st, repeat=st.integers(1, 20), soc=st.floats(0.2, 1.0))
def test_pulse_procedure_round_trip_every_format(tmp_path_factory, rows, repeat, soc):
    sched = build_schedule(TestPlan(repeat=repeat), RATING, _drive(rows), soc_start=soc)
    out = tmp_path_factory.mktemp("rt")
    want = _power(sched)
    # Maccor, Arbin (both dialects), Neware: the same steps, values to the file's resolution
    for reader, files in ((read_maccor, write_maccor(sched, out)), (read_arbin, write_arbin(sched, out, dialect="sdu")),
                          (read_arbin, write_arbin(sched, out, dialect="sdx")), (read_neware, write_neware(sched, out))):
        got = reader(files[0])
        have = _power(got)
        assert [h[0] for h in have] == [w[0] for w in want], files[0].name
        for (k1, v1, d1), (k2, v2, d2) in zip(want, have):
            assert v2 == pytest.approx(v1, abs=1e-6 if reader is not read_neware else 1e-6), files[0].name
            assert d2 == pytest.approx(d1, abs=1e-3)
        loops = [s for s in got.steps if s.kind == "loop_end"]
        assert len(loops) == 1 and loops[0].loop_count == repeat
        saf = got.safety
        assert saf.voltage_min_V == pytest.approx(sched.safety.voltage_min_V)
        assert saf.voltage_max_V == pytest.approx(sched.safety.voltage_max_V)
        assert saf.charge_current_max_A == pytest.approx(sched.safety.charge_current_max_A)
        if any(s.direction == "discharge" for s in sched.steps) or reader is not read_maccor:
            # Maccor carries the current limit on the steps of that direction only
            assert saf.discharge_current_max_A == pytest.approx(sched.safety.discharge_current_max_A)
    # BioLogic: currents to 1 mA above 1 A (3 decimals in the unit written), a CC-CV is CC + CV
    got = read_biologic(write_biologic(sched, out)[0])
    cc = [(s.kind, s.value, s.duration_s) for s in got.steps if s.kind in ("rest", "current")]
    want_b = [("current" if k == "cccv" else k, v, d) for k, v, d in want]
    assert [c[0] for c in cc] == [w[0] for w in want_b]
    for (_, v1, d1), (_, v2, d2) in zip(want_b, cc):
        assert v2 == pytest.approx(v1, abs=5.1e-4 if abs(v1) >= 1 else 5.1e-7)
        if d2 is not None and d1 is not None:
            assert d2 == pytest.approx(d1, abs=1e-3)
    assert [s.loop_count for s in got.steps if s.kind == "loop_end"] == [repeat]
    # PyBaMM: the loop is a block repeated `repeat` times; CSV: one repetition, same charge
    doc = read_pybamm(write_pybamm(sched, out)[0])
    assert any(b["repeat"] == repeat for b in doc["blocks"])
    prof = read_csv_profile(write_csv(sched, out)[0])
    q = sum(s.value * s.duration_s for s in sched.steps[sched.index("drive loop") + 1:sched.index("drive loop end")]
            if s.kind == "current")
    assert float(np.sum(prof.values * prof.duration_s)) == pytest.approx(q, abs=1e-3)


profile_st = st.integers(50, 3000).flatmap(
    lambda n: st.tuples(st.just(n), st.integers(0, 2**31 - 1), st.sampled_from([0.1, 0.5, 1.0])))


@settings(max_examples=10, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(spec=profile_st)
def test_profile_round_trip_mwf_arbin_csv(tmp_path_factory, spec):
    n, seed, dt = spec
    rng = np.random.default_rng(seed)
    vals = np.round(np.clip(rng.normal(-3, 4, n), -14.9, 9.9), 3)
    vals[rng.random(n) < 0.1] = 0.0
    prof = Profile(dt * np.arange(n), np.full(n, dt), vals)
    sched = build_schedule(TestPlan(repeat=2), RATING, [Step("profile", "drive profile", profile=prof)], soc_start=0.9)
    out = tmp_path_factory.mktemp("prof")
    from cyclerkit.schedules.limits import format_limits
    files = write_maccor(sched, out, limits=format_limits("maccor", max_rows=700))
    mwfs = [p for p in files if p.suffix == ".MWF"]
    assert len(mwfs) >= 1
    got = [read_mwf(p) for p in mwfs]
    t = np.concatenate([g.duration_s for g in got])
    v = np.concatenate([g.values for g in got])
    assert max(g.values.size for g in got) <= 700
    assert t.sum() == pytest.approx(prof.total_s, abs=1e-3)
    # the same charge and the same piecewise-constant current (resolution 1e-6 A, 1e-4 s)
    assert np.sum(v * t) == pytest.approx(np.sum(vals * dt), abs=1e-3)
    grid = np.arange(n) * dt + dt / 2
    back = v[np.searchsorted(np.cumsum(t), grid, side="right")]
    np.testing.assert_allclose(back, vals, atol=1e-6)
    sched_back = read_maccor(files[0])
    assert sum(1 for s in sched_back.steps if s.kind == "profile") == len(mwfs)
    # Arbin simulation file(s)
    files = write_arbin(sched, out, dialect="sdu")
    sims = [read_sim_file(p) for p in files[1:]]
    vv = np.concatenate([s.values for s in sims])
    dd = np.concatenate([s.duration_s for s in sims])
    np.testing.assert_allclose(vv, vals, atol=1e-6)
    np.testing.assert_allclose(dd, dt, atol=1e-4)
    ra = read_arbin(files[0])
    assert [s.kind for s in ra.steps].count("profile") == len(sims)
    # CSV
    p = read_csv_profile(write_csv(sched, out)[0])
    np.testing.assert_allclose(p.values, vals, atol=1e-6)


def test_export_every_target_checks_and_moves(tmp_path):
    from cyclerkit.schedules.sources import Drive
    drive = Drive(_drive([("current", -12.0, 30), ("rest", 0.0, 30), ("current", 4.0, 30)]), soc_start=0.8)
    res = export(drive, list(TARGETS), tmp_path, rating=RATING, plan=TestPlan(repeat=4, capacity_check=True))
    names = sorted(p.name for p in tmp_path.iterdir())
    assert {"cyclerkit_drive_test.000", "cyclerkit_drive_test.sdu", "cyclerkit_drive_test.sdx",
            "cyclerkit_drive_test.mps", "cyclerkit_drive_test.xml", "cyclerkit_drive_test_pybamm.json",
            "cyclerkit_drive_test_profile.csv", "cyclerkit_drive_test_export.json"} <= set(names)
    assert not any(n.startswith(".cyclerkit-export") for n in names)
    assert set(res.checks) == set(TARGETS)
    assert res.expected["drive_throughput_Ah_per_repetition"] == pytest.approx((12 + 4) * 30 / 3600)
