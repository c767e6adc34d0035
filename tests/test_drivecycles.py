"""Driving cycles: bundled data against published facts, user CSV parsing and
the errors it must raise."""
from __future__ import annotations

import numpy as np
import pytest

from cyclerkit.vehicle.drivecycles import (BUILTIN, KMH, MPH, available_cycles, cycle_summary, load_cycle,
                                   read_cycle_csv)
from cyclerkit.errors import ParseError

#: Official figures of every bundled cycle: duration s, distance km, v_max km/h, where published.
#: Distances are published rounded (7.45 mi = 11.990 km +- 0.008 km, ...), so each is held to 0.2 %.
OFFICIAL = {
    # US EPA dynamometer schedules (40 CFR 86 App. I; EPA "Dynamometer Drive Schedules" pages)
    "udds": (1369, 7.45 * 1.609344, 91.2, "EPA: 1369 s, 7.45 mi, 56.7 mph max"),
    "hwfet": (765, 10.26 * 1.609344, 96.4, "EPA: 765 s, 10.26 mi, 59.9 mph max"),
    "us06": (596, 8.01 * 1.609344, 129.2, "EPA: 596 s, 8.01 mi, 80.3 mph max"),
    "ftp75": (1874, 11.04 * 1.609344, 91.2, "EPA: 1874 s (bags 1-3, soak removed), 11.04 mi"),
    # UN R83 Annex 4a: 4 x ECE-15 (195 s, 1.013 km each) + EUDC (400 s, 6.955 km, 120 km/h)
    "nedc": (1180, 4 * 1.013 + 6.955, 120.0, "UN R83: 4 x 195 s + 400 s, 4 x 1.013 km + 6.955 km"),
    # UN GTR 15: class 3a / 3b totals of the four phases
    "wltc_class3a": (1800, 23.194, 131.3, "UN GTR 15 class 3a: 1800 s, 23,194 m"),
    "wltc_class3b": (1800, 23.266, 131.3, "UN GTR 15 class 3b: 1800 s, 23,266 m"),
    # Japan MLIT (DieselNet / TransportPolicy.net): the JC08 file is provisional, 12 m short (-0.15 %)
    "jc08": (1204, 8.171, 81.6, "MLIT: 1204 s, 8.171 km, 81.6 km/h max"),
    "jp1015": (660, 4.16, 70.0, "MLIT: 660 s, 4.16 km, 70 km/h max"),
}


def test_all_builtins_installed():
    assert sorted(available_cycles()) == sorted(BUILTIN)
    assert sorted(OFFICIAL) == sorted(BUILTIN)


@pytest.mark.parametrize("name", sorted(OFFICIAL))
def test_builtin_matches_official(name):
    dur, km, vmax, _ = OFFICIAL[name]
    c = load_cycle(name)
    s = cycle_summary(c)
    assert c.dt_s == 1.0
    assert s["duration_s"] == dur
    assert s["distance_m"] / 1000 == pytest.approx(km, rel=0.002)
    assert s["v_max_m_s"] * 3.6 == pytest.approx(vmax, abs=0.06)
    assert np.all(c.speed_m_s >= 0) and c.speed_m_s[0] == 0 and c.speed_m_s[-1] == 0


def test_nedc_follows_the_r83_operation_table():
    """UN R83 Annex 4a: ECE-15 starts with 11 s of idle, 0 -> 15 km/h in 4 s,
    8 s at 15 km/h; four identical 195-s ECE cycles, then the EUDC opens with
    20 s of idle and ends with 20 s of idle."""
    v = np.round(load_cycle("nedc").speed_m_s * 3.6, 6)
    assert v.size == 1181
    assert (v[:12] == 0).all() and v[12] > 0 and v[15] == 15.0 and (v[15:24] == 15.0).all()
    ece = v[:196]
    for k in range(1, 4):
        np.testing.assert_array_equal(v[195 * k:195 * k + 196], ece)
    assert np.sum(0.5 * (ece[1:] + ece[:-1])) / 3600 == pytest.approx(1.013, rel=0.002)
    assert (v[780:801] == 0).all() and v[801] > 0          # the EUDC's opening idle: 20 s
    assert (v[1160:] == 0).all() and v[1159] > 0           # and its closing idle: 20 s
    eudc = v[780:]
    assert np.sum(0.5 * (eudc[1:] + eudc[:-1])) / 3600 == pytest.approx(6.955, rel=0.001)
    assert np.diff(v).max() / 3.6 == pytest.approx(1.042, abs=0.001)   # 0 -> 15 km/h in 4 s


def test_exact_checksums():
    # UN GTR 15 checksum and the UDDS sum of speeds (reference notes section 13)
    assert load_cycle("wltc_class3b").speed_m_s.sum() / KMH == pytest.approx(83758.6, abs=0.05)
    assert load_cycle("wltc_class3a").speed_m_s.sum() / KMH == pytest.approx(83496.9, abs=0.05)
    udds = load_cycle("udds")
    assert udds.speed_m_s.sum() / KMH == pytest.approx(43164.86, abs=0.05)
    # a_max = 3.3 mph/s
    assert np.diff(udds.speed_m_s).max() == pytest.approx(3.3 * MPH, abs=1e-4)


def test_aliases():
    assert load_cycle("FTP-75").name == "ftp75"
    assert load_cycle("10-15").name == "jp1015"
    assert load_cycle("wltc3b").name == "wltc_class3b"


def test_repeat():
    base = load_cycle("udds")
    rep = load_cycle("udds", repeat=3)
    assert rep.duration_s == 3 * base.duration_s
    assert rep.distance_m == pytest.approx(3 * base.distance_m, rel=1e-12)
    assert rep.repetitions == 3
    assert np.all(np.diff(rep.time_s) == 1.0)
    with pytest.raises(ValueError):
        base.repeat(0)


def _write(tmp_path, text, name="c.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_user_csv_units_and_grade(tmp_path):
    p = _write(tmp_path, "# my cycle\ntime_s,speed_mph,grade_percent\n0,0,0\n2,10,2\n4,20,-1\n")
    c = read_cycle_csv(p)
    assert c.dt_s == 2.0
    np.testing.assert_allclose(c.speed_m_s, [0, 10 * MPH, 20 * MPH])
    np.testing.assert_allclose(c.grade, [0, 0.02, -0.01])
    p2 = _write(tmp_path, "time_s,speed_m_per_s\n0,0\n1,5\n2,0\n", "b.csv")
    np.testing.assert_allclose(load_cycle(p2).speed_m_s, [0, 5, 0])


@pytest.mark.parametrize("body, line, column, words", [
    ("time_s,speed_kmh\n0,0\n1,5\n3,6\n4,0\n", 4, "time_s", "gap"),
    ("time_s,speed_kmh\n0,0\n1,5\n1.5,6\n2.5,0\n", 4, "time_s", "non-uniform"),
    ("time_s,speed_kmh\n0,0\n1,-5\n2,0\n", 3, "speed_kmh", "negative"),
    ("time_s,speed_kmh\n0,0\n1,nan\n2,0\n", 3, "speed_kmh", "NaN"),
    ("time_s,speed_kmh\n0,0\n1,abc\n2,0\n", 3, "speed_kmh", "not a number"),
    ("time_s,speed_kmh\n0,0\n2,1\n1,0\n", 4, "time_s", "backwards"),
    ("time_s,speed\n0,0\n1,1\n", 1, None, "unit"),
    ("time_s,speed_kmh\n0,0\n1\n", 3, "speed_kmh", "missing"),
])
def test_bad_cycle_names_line_and_field(tmp_path, body, line, column, words):
    p = _write(tmp_path, body)
    with pytest.raises(ParseError) as ei:
        read_cycle_csv(p)
    err = ei.value
    assert err.line == line
    assert err.column == column
    assert words.lower() in str(err).lower()
    assert str(p) in str(err)


def test_unknown_name():
    with pytest.raises(ParseError, match="built-in"):
        load_cycle("nosuchcycle")


@pytest.mark.parametrize("parts, builtin", [
    (("drive_cycles", "raw", "fastsim", "udds.csv"), "udds"),
    (("drive_cycles", "raw", "fastsim", "us06.csv"), "us06"),
    (("drive_cycles", "raw", "EV_sim_epa", "ftp.csv"), "ftp75"),
    (("drive_cycles", "raw", "beep", "LA4_velocity_waveform.txt"), "udds"),
])
def test_reads_other_tools_cycle_files(parts, builtin):
    """FASTSim (m/s), EPA CSV ("Target Speed, mph") and BEEP (tab, CRLF,
    "Speed(mph)") files of the same cycle agree with the bundled trace."""
    from conftest import shared_file

    c = read_cycle_csv(shared_file(*parts))
    ref = load_cycle(builtin)
    n = ref.time_s.size
    # the bundled US06 stops at EPA's 596 s; the other copies carry 4 more seconds at rest
    assert c.time_s.size == n or (builtin == "us06" and c.time_s.size == 601 and (c.speed_m_s[n:] == 0).all())
    # FASTSim's mph -> m/s factor is slightly off (<= 0.0015 km/h, reference notes section 9)
    np.testing.assert_allclose(c.speed_m_s[:n], ref.speed_m_s, atol=0.002 * KMH)


def test_error_names_column_as_written(tmp_path):
    p = _write(tmp_path, '"Test Time, secs","Target Speed, mph"\n0,0\n1,-2\n')
    with pytest.raises(ParseError) as ei:
        read_cycle_csv(p)
    assert ei.value.column == "Target Speed, mph" and ei.value.line == 3
