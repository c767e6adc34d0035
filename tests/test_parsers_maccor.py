"""Maccor readers against the real exports in ``shared/data/real_exports/maccor``.

Every assertion compares :func:`cyclerkit.read` with the raw file, which the
test reads independently with plain Python (split lines, split fields, its
own duration and timestamp parsing), so a wrong column, a wrong unit or a
wrong sign fails.  Sign convention: ``current_ampere > 0`` charges; Maccor's
``State`` / ``Md`` column decides, whether the file signs D rows or not.
"""
from __future__ import annotations

import datetime as dt
import functools
import re
import shutil
from dataclasses import dataclass

import numpy as np
import pandas as pd
import pytest

import cyclerkit
from conftest import shared_file

MACCOR = ("real_exports", "maccor")


# --------------------------------------------------------------------------- raw side
@dataclass(frozen=True)
class Spec:
    """What the raw file holds, written down by hand from the file."""

    name: str
    fmt: str
    header_line: int  # 1-based
    delimiter: str
    time_col: str
    time_kind: str  # "number" or "duration"
    time_factor_s: float  # raw unit -> s
    volt_col: str
    volt_factor: float
    amp_col: str
    amp_factor: float
    state_col: str | None
    dpt_col: str | None
    n_rows: int  # data rows in the file
    first: tuple[float, float, float]  # test time s, V, A (canonical, + = charge)
    last: tuple[float, float, float]
    start_utc: dt.datetime | None


def _utc(*a) -> dt.datetime:
    return dt.datetime(*a, tzinfo=dt.timezone.utc)


SPECS = {s.name: s for s in (
    Spec("PreDiag_000229_000229_truncated.034", "maccor_txt", 2, "\t", "Test (Sec)", "number", 1.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 4061,
         (0.0, 3.45922026, 0.0), (82621.28, 4.18020905, -0.6981002518), _utc(2019, 12, 16, 14, 3, 25)),
    Spec("PreDiag_000412_00008Fshort.022", "maccor_txt", 2, "\t", "Test (Sec)", "number", 1.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 10344,
         (0.0, 3.89501793, 0.0), (3477720.65, 3.93850614, -2.4252689403), _utc(2020, 12, 19, 12, 18, 27)),
    # duration strings, unsigned D current, days rolling over (2d 02:52:51.57)
    Spec("maccor_001.txt", "maccor_txt", 4, "\t", "TestTime", "duration", 1.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 6704,
         (0.0, 3.46250, 0.0), (2 * 86400 + 2 * 3600 + 52 * 60 + 51.5699996948242, 3.55131, 0.0),
         _utc(2020, 12, 11, 12, 22, 12)),
    # 12-line preamble, blank line after the header, TestTime in minutes, unsigned D current;
    # the last line lacks the trailing tab the other rows carry (see test_maccor_002_last_line)
    Spec("maccor_002.txt", "maccor_txt", 14, "\t", "TestTime", "number", 60.0,
         "Voltage [V]", 1.0, "Current [A]", 1.0, "Md", "DPT Time", 7446,
         (0.0, 0.1783, 0.0), (3809.841833 * 60, 1.3000, -0.00016037), _utc(2021, 5, 11, 15, 40, 24)),
    Spec("maccor_example.001", "maccor_txt", 2, "\t", "Test (Min)", "number", 60.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 8,
         (0.0, 3.30678264, 0.0), (1.1667 * 60, 3.30617227, 0.0), _utc(2016, 3, 31, 16, 5, 31)),
    # DPt Time holds only the time of day; the date is the preamble's "Date of Test"
    Spec("maccor_example.002", "maccor_txt", 2, "\t", "Test (Min)", "number", 60.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 8,
         (0.0, 3.30678264, 0.0), (1.1667 * 60, 3.30617227, 0.0), _utc(2016, 4, 1, 16, 5, 31)),
    Spec("maccor_test_file_4267-66-6519.041", "maccor_txt", 2, "\t", "TestTime", "duration", 1.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 74,
         (0.0, 3.90806439, 0.0), (10.0, 3.91172656, 0.0), _utc(2016, 11, 2, 15, 57, 53)),
    # milli-unit headers and a "Volts" column holding mV; 3d roll-over
    Spec("maccor_three.txt", "maccor_txt", 5, "\t", "TestTime", "duration", 1.0,
         "Volts", 1e-3, "mAmps", 1e-3, "State", "DPt Time", 4009,
         (0.0, 1.8538186, 0.0), (3 * 86400 + 18 * 3600 + 47 * 60 + 23.42, 1.3000687, -0.8960098),
         _utc(2021, 8, 23, 18, 4, 18)),
    Spec("xTESLADIAG_000019_CH70.070", "maccor_txt", 2, "\t", "Test (Sec)", "number", 1.0,
         "Volts", 1.0, "Amps", 1.0, "State", "DPt Time", 11669,
         (0.0, 3.45845731, 0.0), (136344.95, 3.10696574, 0.0), _utc(2019, 7, 11, 14, 2, 33)),
    # MacTest "Export to CSV": no State column, current signed as exported
    Spec("sample_data_maccor.csv", "maccor_csv", 3, ",", "Test Time (sec)", "number", 1.0,
         "Voltage", 1.0, "Current", 1.0, None, "DPT Time", 15,
         (0.0, 3.668, 0.0), (13.06, 3.716, 28.798), _utc(2023, 11, 23, 15, 56, 11)),
)}

_DURATION = re.compile(r"^\s*(?:(\d+)d\s*)?(?:(\d+):)?(\d+):(\d+(?:\.\d*)?)\s*$")


def raw_duration_s(text: str) -> float:
    """Seconds from ``  2d 02:52:51.57`` (independent of the library)."""
    m = _DURATION.match(text)
    if not m:
        return float(text)
    d, h, mi, s = m.groups()
    return int(d or 0) * 86400 + int(h or 0) * 3600 + int(mi) * 60 + float(s)


@dataclass
class Raw:
    header: list[str]
    rows: list[list[str]]
    lines: list[str]

    def col(self, name: str) -> list[str]:
        k = self.header.index(name)
        return [r[k] if k < len(r) else "" for r in self.rows]

    def floats(self, name: str) -> np.ndarray:
        return np.array([float(x) for x in self.col(name)])


@functools.lru_cache(maxsize=None)
def raw(name: str) -> Raw:
    spec = SPECS[name]
    text = shared_file(*MACCOR, name).read_bytes().decode("latin-1")
    lines = [ln.rstrip("\r") for ln in text.split("\n")]
    header = [h.strip() for h in lines[spec.header_line - 1].split(spec.delimiter)]
    rows = [ln.split(spec.delimiter) for ln in lines[spec.header_line:] if ln.strip()]
    return Raw(header, rows, lines)


def raw_time_s(spec: Spec, r: Raw) -> np.ndarray:
    col = r.col(spec.time_col)
    if spec.time_kind == "duration":
        return np.array([raw_duration_s(x) for x in col]) * spec.time_factor_s
    return np.array([float(x) for x in col]) * spec.time_factor_s


def raw_current_a(spec: Spec, r: Raw) -> np.ndarray:
    """Canonical current from the raw file: |I| with the state's sign."""
    i = r.floats(spec.amp_col) * spec.amp_factor
    if spec.state_col is None:
        return i
    st = np.array([s.strip() for s in r.col(spec.state_col)])
    out = i.copy()
    out[st == "C"] = np.abs(i[st == "C"])
    out[st == "D"] = -np.abs(i[st == "D"])
    return out


def raw_unix_s(spec: Spec, r: Raw, date_of_test: str | None = None) -> np.ndarray:
    out = []
    for v in r.col(spec.dpt_col):
        v = v.strip()
        if re.fullmatch(r"\d{1,2}:\d{2}:\d{2}", v):
            v = f"{date_of_test} {v}"
        for f in ("%m/%d/%Y %H:%M:%S", "%m/%d/%Y %I:%M:%S %p", "%d-%b-%y %I:%M:%S %p"):
            try:
                t = dt.datetime.strptime(v, f).replace(tzinfo=dt.timezone.utc)
                break
            except ValueError:
                continue
        else:
            raise AssertionError(f"test cannot parse {v!r}")
        out.append(t.timestamp())
    return np.array(out)


@functools.lru_cache(maxsize=None)
def parsed(name: str) -> tuple[pd.DataFrame, cyclerkit.RecordMetadata]:
    return cyclerkit.read(shared_file(*MACCOR, name))


def kept(name: str) -> int:
    """Rows the comparisons use (all of them; a short read fails test_format_and_row_count)."""
    return min(len(parsed(name)[0]), SPECS[name].n_rows)


ALL = sorted(SPECS)
WITH_STATE = [n for n in ALL if SPECS[n].state_col]
WITH_DISCHARGE = ["PreDiag_000229_000229_truncated.034", "PreDiag_000412_00008Fshort.022", "maccor_001.txt",
                  "maccor_002.txt", "maccor_three.txt", "xTESLADIAG_000019_CH70.070"]


# --------------------------------------------------------------------------- tests
@pytest.mark.parametrize("name", ALL)
def test_format_and_row_count(name):
    spec = SPECS[name]
    r = raw(name)
    assert len(r.rows) == spec.n_rows  # the hand-written spec matches the file
    df, meta = parsed(name)
    assert meta.format == spec.fmt
    assert len(df) == spec.n_rows
    for c in ("test_time_second", "voltage_volt", "current_ampere"):
        assert str(df[c].dtype) == "float64"


@pytest.mark.parametrize("name", ALL)
def test_first_and_last_rows(name):
    spec = SPECS[name]
    df, _ = parsed(name)
    cols = ["test_time_second", "voltage_volt", "current_ampere"]
    np.testing.assert_allclose(df[cols].iloc[0].to_numpy(float), spec.first, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(df[cols].iloc[-1].to_numpy(float), spec.last, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("name", ALL)
def test_every_row_matches_raw_file(name):
    """Whole columns: time (units, durations, days roll-over), voltage (mV), current (mA, state sign)."""
    spec = SPECS[name]
    r = raw(name)
    df, _ = parsed(name)
    n = kept(name)
    np.testing.assert_allclose(df["test_time_second"].to_numpy(), raw_time_s(spec, r)[:n], rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(df["voltage_volt"].to_numpy(), r.floats(spec.volt_col)[:n] * spec.volt_factor,
                               rtol=1e-12)
    np.testing.assert_allclose(df["current_ampere"].to_numpy(), raw_current_a(spec, r)[:n], rtol=1e-12, atol=0)


@pytest.mark.parametrize("name", WITH_STATE)
def test_state_column_decides_sign(name):
    """C rows > 0 and D rows < 0 whether the file signs D rows (PreDiag, three) or not (001, 002)."""
    spec = SPECS[name]
    r = raw(name)
    df, meta = parsed(name)
    n = kept(name)
    st = np.array([s.strip() for s in r.col(spec.state_col)])[:n]
    mag = np.abs(r.floats(spec.amp_col)[:n])
    cur = df["current_ampere"].to_numpy()
    assert np.all(cur[(st == "C") & (mag > 0)] > 0)
    assert np.all(cur[(st == "D") & (mag > 0)] < 0)
    assert spec.state_col in meta.source_current_sign


@pytest.mark.parametrize("name", ["maccor_001.txt", "maccor_002.txt"])
def test_unsigned_discharge_is_made_negative(name):
    """These files write D currents as positive magnitudes: the reader must flip them."""
    spec = SPECS[name]
    r = raw(name)
    st = np.array([s.strip() for s in r.col(spec.state_col)])
    assert np.all(r.floats(spec.amp_col)[st == "D"] >= 0)  # premise, from the file
    df, meta = parsed(name)
    n = kept(name)
    d = (st[:n] == "D") & (r.floats(spec.amp_col)[:n] > 0)
    assert d.sum() > 1000
    assert np.all(df["current_ampere"].to_numpy()[d] < 0)
    assert any("sign" in c for c in meta.conversions)


def _first_block(steps: list[str], states: np.ndarray, mags: np.ndarray, state: str) -> slice:
    """Rows of the first contiguous run of one Step number in *state* with >= 3 loaded rows."""
    start = 0
    for k in range(1, len(steps) + 1):
        if k == len(steps) or steps[k] != steps[start]:
            blk = slice(start, k)
            if k - start >= 3 and np.all(states[blk] == state) and np.all(mags[blk] > 0):
                return blk
            start = k
    raise AssertionError(f"no {state} step in file")


@pytest.mark.parametrize("name", WITH_DISCHARGE)
@pytest.mark.parametrize("state,sign", [("D", -1.0), ("C", 1.0)])
def test_step_mean_current_has_right_sign(name, state, sign):
    spec = SPECS[name]
    r = raw(name)
    df, _ = parsed(name)
    st = np.array([s.strip() for s in r.col(spec.state_col)])
    mags = np.abs(r.floats(spec.amp_col)) * spec.amp_factor
    blk = _first_block(r.col("Step"), st, mags, state)
    expected = sign * mags[blk].mean()
    sc = df["step_count"].to_numpy()[blk]
    assert np.all(sc == sc[0]), "step_count changes inside one raw step"
    got = df.loc[df["step_count"] == sc[0], "current_ampere"]
    assert len(got) == blk.stop - blk.start
    assert np.sign(got.mean()) == sign
    assert got.mean() == pytest.approx(expected, rel=1e-12)
    assert int(df["step_id"].iloc[blk.start]) == int(r.col("Step")[blk.start])


@pytest.mark.parametrize("name", ALL)
def test_start_time_and_unix_time(name):
    """Naive DPt Time is read as UTC by default; unix time tracks every raw timestamp."""
    spec = SPECS[name]
    r = raw(name)
    df, meta = parsed(name)
    assert meta.timezone == "UTC"
    assert meta.start_time_utc is not None
    assert meta.start_time_utc.utcoffset() == dt.timedelta(0)
    assert abs((meta.start_time_utc - spec.start_utc).total_seconds()) < 1.0
    date_of_test = None
    if name == "maccor_example.002":
        date_of_test = "04/01/2016"
    n = kept(name)
    want = raw_unix_s(spec, r, date_of_test)[:n]
    got = df["unix_time_second"].to_numpy()
    # DPt Time has 1 s resolution, is sometimes logged late (PreDiag_000229 line 3745: +36 s wall clock
    # for +25.5 s test time) and drifts from the test-time clock by up to ~100 ppm (maccor_three: 15 s
    # over 3.8 days); a wrong date, zone or unit would be off by hours.
    err = np.abs(got - want)
    elapsed = df["test_time_second"].to_numpy()
    assert np.mean(err <= 2.0 + 1e-4 * elapsed) >= 0.99
    assert err.max() <= 30.0


def test_time_only_dpt_takes_date_from_preamble():
    df, meta = parsed("maccor_example.002")
    assert meta.start_time_utc == _utc(2016, 4, 1, 16, 5, 31)
    assert df["unix_time_second"].iloc[-1] == pytest.approx(_utc(2016, 4, 1, 16, 6, 41).timestamp(), abs=1.0)
    assert any("2016-04-01" in c for c in meta.conversions)


def test_time_zone_is_applied_to_naive_wall_clock():
    path = shared_file(*MACCOR, "PreDiag_000229_000229_truncated.034")
    df, meta = cyclerkit.read(path, tz="America/New_York")
    assert meta.timezone == "America/New_York"
    # 14:03:25 EST (UTC-5 in December) is 19:03:25 UTC
    assert meta.start_time_utc == _utc(2019, 12, 16, 19, 3, 25)
    df_utc, _ = parsed("PreDiag_000229_000229_truncated.034")
    np.testing.assert_allclose(df["unix_time_second"] - df_utc["unix_time_second"], 5 * 3600.0)


def test_minutes_units_in_header():
    df, meta = parsed("maccor_example.001")
    r = raw("maccor_example.001")
    np.testing.assert_allclose(df["step_time_second"], r.floats("Step (Min)") * 60.0, rtol=1e-12)
    assert meta.units["test_time_second"].lower().startswith("min")


def test_duration_strings_roll_over_days():
    """``0d 23:59:..`` -> ``1d 00:00:..`` must keep increasing (maccor_001 and maccor_three)."""
    for name in ("maccor_001.txt", "maccor_three.txt"):
        r = raw(name)
        col = r.col("TestTime")
        k = next(i for i in range(1, len(col)) if col[i].strip().startswith("1d") and col[i - 1].strip().startswith("0d"))
        df, _ = parsed(name)
        t = df["test_time_second"].to_numpy()
        assert t[k - 1] < 86400.0 <= t[k]
        assert t[k] == pytest.approx(raw_duration_s(col[k]))
        assert t[-1] > 2 * 86400


def test_maccor_three_milli_units_and_millivolt_volts_column():
    df, meta = parsed("maccor_three.txt")
    r = raw("maccor_three.txt")
    np.testing.assert_allclose(df["step_cumulative_capacity_ah"], r.floats("mAmp-hr") / 1000.0, rtol=1e-12)
    np.testing.assert_allclose(df["step_cumulative_energy_wh"], r.floats("mWatt-hr") / 1000.0, rtol=1e-12)
    v = df["voltage_volt"]
    assert 1.0 < v.min() and v.max() < 4.5
    assert any("Volts" in w and ("millivolt" in w.lower() or "mv" in w.lower()) for w in meta.warnings)
    assert meta.units["current_ampere"] == "mAmps"


def test_maccor_002_minutes_detected_from_wall_clock():
    """``TestTime`` (no unit) holds minutes; the DPT Time span says so."""
    df, meta = parsed("maccor_002.txt")
    r = raw("maccor_002.txt")
    n = kept("maccor_002.txt")
    assert any("TestTime" in w and "minutes" in w for w in meta.warnings)
    np.testing.assert_allclose(df["step_time_second"], r.floats("StepTime")[:n] * 60.0, rtol=1e-12)
    span_wall = raw_unix_s(SPECS["maccor_002.txt"], r)[n - 1] - raw_unix_s(SPECS["maccor_002.txt"], r)[0]
    assert df["test_time_second"].iloc[-1] == pytest.approx(span_wall, abs=5.0)


def test_maccor_002_last_line():
    """The file's rows end with a tab (29 fields for 28 headers); line 7461, the
    last, has the 28 values but no trailing tab: it is complete and kept, not
    reported as cut off."""
    r = raw("maccor_002.txt")
    assert r.lines[7460].startswith("7446\t")  # line 7461 (1-based)
    assert len(r.rows[-1]) == len(r.header) == len(r.rows[0]) - 1
    df, meta = parsed("maccor_002.txt")
    np.testing.assert_allclose(df["record_index"].to_numpy(), np.arange(1, 7447))
    assert not any("7461" in w for w in meta.warnings), meta.warnings


def test_maccor_002_complete_last_row_is_kept():
    df, _ = parsed("maccor_002.txt")
    assert len(df) == 7446
    assert df["record_index"].iloc[-1] == 7446
    assert df["current_ampere"].iloc[-1] == pytest.approx(-0.00016037)


def test_maccor_002_latin1_preamble_metadata():
    _, meta = parsed("maccor_002.txt")
    assert meta.channel == "53"
    # "Tester  Maccor #4" names the tester (kept as software version or as extra["tester"])
    assert "Maccor #4" in (meta.software_version, meta.extra.get("tester"))
    assert meta.extra.get("procedure") == "CW_MZ_SIMBA_CT.000"


def test_one_line_preamble_metadata():
    _, meta = parsed("PreDiag_000229_000229_truncated.034")
    assert meta.cell_id == "000229"
    assert meta.extra.get("procedure") == "PreDiag_000229.000"


def test_maccor_001_aux_channels_do_not_steal_columns():
    df, meta = parsed("maccor_001.txt")
    assert meta.column_map["voltage_volt"] == "Volts"
    assert meta.column_map["current_ampere"] == "Amps"
    assert meta.channel == "1"


def test_signed_files_are_kept_as_they_are():
    """PreDiag files sign D rows negative already: no negation, no disagreement warning."""
    df, meta = parsed("PreDiag_000229_000229_truncated.034")
    r = raw("PreDiag_000229_000229_truncated.034")
    np.testing.assert_array_equal(df["current_ampere"].to_numpy(), r.floats("Amps"))
    assert not any("disagree" in w for w in meta.warnings)


def test_inverted_sign_export_is_corrected(tmp_path):
    """A Maccor file whose Amps are positive on discharge and negative on charge: State decides."""
    src = shared_file(*MACCOR, "PreDiag_000229_000229_truncated.034")
    lines = src.read_bytes().decode("latin-1").split("\n")
    k = lines[1].split("\t").index("Amps")
    out = lines[:2]
    for ln in lines[2:]:
        f = ln.split("\t")
        if len(f) > k:
            v = float(f[k])
            f[k] = repr(-v) if v != 0 else f[k]
        out.append("\t".join(f))
    p = tmp_path / "inverted.034"
    p.write_bytes("\n".join(out).encode("latin-1"))
    df, _ = cyclerkit.read(p)
    ref, _ = parsed("PreDiag_000229_000229_truncated.034")
    np.testing.assert_allclose(df["current_ampere"], ref["current_ampere"], rtol=1e-12)


@pytest.mark.parametrize("name", ["maccor_002.txt", "maccor_three.txt", "sample_data_maccor.csv",
                                  "maccor_example.002"])
def test_detection_is_by_content_not_name(name, tmp_path):
    src = shared_file(*MACCOR, name)
    p = tmp_path / "upload.dat"
    shutil.copyfile(src, p)
    assert cyclerkit.parsers.detect(p) == SPECS[name].fmt
    df, meta = cyclerkit.read(p)
    ref, ref_meta = parsed(name)
    pd.testing.assert_frame_equal(df, ref)
    assert meta.format == ref_meta.format


def test_eis_file_is_read():
    """The EDA impedance sweep: 9-line free-text preamble, blank line, header, blank line, 60 rows."""
    p = shared_file(*MACCOR, "maccor_test_file_4267-66-6519.EDA0001.041")
    lines = [ln.rstrip("\r") for ln in p.read_bytes().decode("latin-1").split("\n")]
    header = lines[10].split("\t")
    assert header[:5] == ["Freq(Hz)", "Polar(V)", "time(sec)", "Z'(a)", "Z''(b)"]
    rows = [ln.split("\t") for ln in lines[12:] if ln.strip()]
    col = {h: np.array([float(r[k]) for r in rows]) for k, h in enumerate(header) if h in
           ("Freq(Hz)", "time(sec)", "Z'(a)", "Z''(b)", "V-DC")}
    df, meta = cyclerkit.read(p)
    assert meta.format.startswith("maccor")
    assert len(df) == len(rows) == 60
    np.testing.assert_array_equal(df["frequency_hertz"], col["Freq(Hz)"])
    np.testing.assert_array_equal(df["real_impedance_ohm"], col["Z'(a)"])
    np.testing.assert_array_equal(df["imaginary_impedance_ohm"], col["Z''(b)"])
    np.testing.assert_array_equal(df["test_time_second"], col["time(sec)"])
    np.testing.assert_array_equal(df["voltage_volt"], col["V-DC"])
    assert df["frequency_hertz"].iloc[0] == 999999.0 and df["frequency_hertz"].iloc[-1] == 1.25892
    assert (df["current_ampere"] == 0).all()  # open-circuit sweep: no DC current


#: raw header -> (canonical column, factor or "duration")
OTHER_COLUMNS = {
    "Rec#": ("record_index", 1.0), "Rec": ("record_index", 1.0),
    "Cyc#": ("cycle_count", 1.0), "Cycle C": ("cycle_count", 1.0), "Step": ("step_id", 1.0),
    "Step (Sec)": ("step_time_second", 1.0), "Step (Min)": ("step_time_second", 60.0),
    "Step Time (sec)": ("step_time_second", 1.0), "StepTime": ("step_time_second", "duration"),
    "Amp-hr": ("step_cumulative_capacity_ah", 1.0), "mAmp-hr": ("step_cumulative_capacity_ah", 1e-3),
    "Cap. [Ah]": ("step_cumulative_capacity_ah", 1.0), "Capacity": ("step_cumulative_capacity_ah", 1.0),
    "Watt-hr": ("step_cumulative_energy_wh", 1.0), "mWatt-hr": ("step_cumulative_energy_wh", 1e-3),
    "Ener. [Wh]": ("step_cumulative_energy_wh", 1.0), "Energy": ("step_cumulative_energy_wh", 1.0),
    "ACImp/Ohms": ("ac_internal_resistance_ohm", 1.0), "DCIR/Ohms": ("dc_internal_resistance_ohm", 1.0),
    "Temp 1": ("temperature_t1_celsius", 1.0),
}


@pytest.mark.parametrize("name", ALL)
def test_other_columns_match_raw(name):
    """Step time, capacity (Ah / mAh), energy, counters, resistances, temperature: every row."""
    spec = SPECS[name]
    r = raw(name)
    df, meta = parsed(name)
    n = kept(name)
    checked = 0
    for src, (target, f) in OTHER_COLUMNS.items():
        if src not in r.header:
            continue
        assert target in df.columns, (src, target)
        if f == "duration":
            want = np.array([raw_duration_s(x) for x in r.col(src)]) * spec.time_factor_s
        else:
            want = r.floats(src) * f
        np.testing.assert_allclose(df[target].to_numpy(float), want[:n], rtol=1e-12, atol=1e-12, err_msg=src)
        checked += 1
    assert checked >= 5


@pytest.mark.parametrize("name", WITH_STATE)
def test_step_type_follows_state(name):
    spec = SPECS[name]
    r = raw(name)
    df, _ = parsed(name)
    n = kept(name)
    st = [s.strip() for s in r.col(spec.state_col)][:n]
    want = [{"C": "CHG", "D": "DCH", "R": "REST", "O": "REST"}.get(s, "OTHER") for s in st]
    assert list(df["step_type"].astype(str)) == want


def test_decimal_comma_multiline_preamble(tmp_path):
    """maccor_two-style export (German locale): decimal commas, 'Md' states, TestTime in minutes."""
    pre = ("Name:\tCELL9\nChannel:\t5\nTester\tMaccor #2\nProcedure\tP.000\nDescription\td\n"
           "Started\t6/5/2021 3:40:24 PM\nSCap\t0,017\n\n")
    hdr = ("Rec\tCycle P\tCycle C\tStep\tTestTime\tStepTime\tCap. [Ah]\tEner. [Wh]\tCurrent [A]\tVoltage [V]\tMd\tES\t"
           "DPT Time\n\n")
    rows = "".join(f"{i}\t0\t1\t1\t{i},000000\t{i},000000\t0,00{i}\t0,00{i}\t0,{i}5000\t3,{i}500\t"
                   f"{'D' if i > 3 else 'C'}\t0\t6/5/2021 3:4{i}:24 PM\t\n" for i in range(1, 8))
    p = tmp_path / "two.txt"
    p.write_bytes((pre + hdr + rows).encode("latin-1"))
    df, meta = cyclerkit.read(p)
    assert meta.format == "maccor_txt" and meta.channel == "5"
    np.testing.assert_allclose(df["test_time_second"], 60.0 * np.arange(1, 8))
    np.testing.assert_allclose(df["voltage_volt"], [3.15, 3.25, 3.35, 3.45, 3.55, 3.65, 3.75])
    np.testing.assert_allclose(df["current_ampere"], [0.15, 0.25, 0.35, -0.45, -0.55, -0.65, -0.75])
    np.testing.assert_allclose(df["step_cumulative_capacity_ah"], 0.001 * np.arange(1, 8))
    assert meta.start_time_utc == _utc(2021, 6, 5, 15, 40, 24)


def test_utf8_bom_and_crlf(tmp_path):
    text = ("\ufeffToday's Date 04/04/2016  Date of Test:\t03/31/2016\t Filename:\tx Procedure: P\tComment/Barcode: C\r\n"
            "Rec#\tCyc#\tStep\tTest (Sec)\tStep (Sec)\tAmp-hr\tWatt-hr\tAmps\tVolts\tState\tES\tDPt Time\r\n"
            "1\t0\t1\t0\t0\t0\t0\t0.5\t3.7\tD\t0\t03/31/2016 16:00:00\r\n"
            "2\t0\t2\t1\t0\t0\t0\t0.25\t3.8\tC\t0\t03/31/2016 16:00:01\r\n")
    p = tmp_path / "bom.001"
    p.write_bytes(text.encode("utf-8"))
    df, meta = cyclerkit.read(p)
    assert meta.format == "maccor_txt"
    np.testing.assert_array_equal(df["current_ampere"], [-0.5, 0.25])
    np.testing.assert_array_equal(df["voltage_volt"], [3.7, 3.8])


@pytest.mark.parametrize("name,line", [("maccor_test_file_4267-66-6519.041", 14), ("maccor_001.txt", 6708)])
def test_repeated_test_time_warning_names_the_file_line(name, line):
    """The first repeated TestTime, found by the test in the raw file, is the line the warning names."""
    spec = SPECS[name]
    r = raw(name)
    col = r.col(spec.time_col)
    k = next(i for i in range(1, len(col)) if col[i] == col[i - 1])
    assert spec.header_line + 1 + k == line
    _, meta = parsed(name)
    w = [w for w in meta.warnings if "repeats" in w]
    assert w and f"line {line}" in w[0] and "file order" in w[0], meta.warnings
