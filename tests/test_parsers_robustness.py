"""Issue 9 (parser part): never a traceback, never a silently wrong value.

Each case damages a real export from ``../shared`` the way files get
damaged (a flipped byte, a lost tab, a stray newline, a legacy code page, a
UTF-16 re-save, a module instead of a cell) and checks the outcome against
the undamaged file: the same values where the damage did not reach, the
damaged row dropped with its true line number, or a clean error naming the
file.  Plus the sanity warnings of issue 13.
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import shared_file

import cyclerkit
from cyclerkit.errors import CyclerkitError, ParseError
from cyclerkit.parsers import read

MACCOR = ("real_exports", "maccor", "PreDiag_000229_000229_truncated.034")
NEWARE = ("real_exports", "neware", "nw_regular_export_ife_example.csv")
ARBIN_XLSX = ("real_exports", "arbin", "bs542_004_gr_li_50ua_50mv_1v_191020_Channel_11.xlsx")
ARBIN_CSV = ("real_exports", "arbin", "sample_data_arbin.csv")
CORE = ["test_time_second", "voltage_volt", "current_ampere"]


@pytest.fixture(scope="module")
def maccor():
    path = shared_file(*MACCOR)
    df, meta = read(path)
    return path.read_bytes().split(b"\n"), df


def _write(tmp_path, name, lines) -> object:
    p = tmp_path / name
    p.write_bytes(b"\n".join(lines))
    return p


def _same_except(df, ref, dropped_rows):
    keep = np.setdiff1d(np.arange(len(ref)), dropped_rows)
    for c in CORE:
        np.testing.assert_array_equal(df[c].to_numpy(), ref[c].to_numpy()[keep])


# ------------------------------------------------------------------ damaged workbooks
def test_corrupt_xlsx_is_a_parse_error(tmp_path):
    data = bytearray(shared_file(*ARBIN_XLSX).read_bytes())
    hits = 0
    for pos in range(len(data) // 7, len(data) - 100, len(data) // 7):
        bad = bytearray(data)
        bad[pos] ^= 0x5A
        p = tmp_path / f"flipped_{pos}.xlsx"
        p.write_bytes(bytes(bad))
        try:
            df, _ = read(p)
        except CyclerkitError as exc:
            assert p.name in str(exc) and "Calamine" not in type(exc).__name__
            hits += 1
            continue
        assert len(df) > 0
    assert hits >= 3  # most flips inside the deflated sheets break the workbook


# ------------------------------------------------------------------ bytes that are not UTF-8
def test_non_utf8_byte_deep_in_maccor_is_its_windows_code_page(tmp_path, maccor):
    lines, ref = maccor
    fields = lines[2999].split(b"\t")
    fields[9] = b"R\xb0"  # line 3000's State cell, with a cp1252 degree sign
    lines = list(lines)
    lines[2999] = b"\t".join(fields)
    df, meta = read(_write(tmp_path, "legacy.034", lines))
    _same_except(df, ref, [])
    assert any(w.startswith("line 3000: byte 0xB0 is not UTF-8: the file was decoded as cp1252") for w in meta.warnings)


def test_non_utf8_byte_deep_in_neware_is_replaced_and_warned(tmp_path):
    path = shared_file(*NEWARE)
    ref, _ = read(path)
    lines = path.read_bytes().split(b"\n")
    k = next(j for j in range(2999, 3100) if lines[j].startswith(b",,"))  # a record row near line 3000
    fields = lines[k].split(b",")
    fields[9] = fields[9] + b"\xff\xfe"  # the record's 'Date' cell (a text column the reader converts)
    lines[k] = b",".join(fields)
    df, meta = read(_write(tmp_path, "damaged.csv", lines))
    _same_except(df, ref, [])
    assert any(f"line {k + 1}:" in w and "not UTF-8" in w for w in meta.warnings)


# ------------------------------------------------------------------ rows that do not fit
def test_tab_turned_into_another_byte_drops_that_row(tmp_path, maccor):
    lines, ref = list(maccor[0]), maccor[1]
    row = lines[2999]
    k = row.index(b"\t", row.index(b"\t") + 1)  # between Cyc# and Step
    lines[2999] = row[:k] + b"x" + row[k + 1:]
    df, meta = read(_write(tmp_path, "tab.034", lines))
    _same_except(df, ref, [2997])  # data row 2997 is line 3000 (two header lines)
    assert "line 3000: row has 37 fields, expected 38; dropped" in meta.warnings


@pytest.mark.parametrize("damage", ["short", "split"])
def test_first_data_row_short_or_split(tmp_path, maccor, damage):
    lines, ref = list(maccor[0]), maccor[1]
    fields = lines[2].split(b"\t")
    if damage == "short":
        lines[2] = b"\t".join(fields[:5] + fields[6:])
        dropped = ["line 3: row has 37 fields, expected 38; dropped"]
    else:
        lines[2:3] = [b"\t".join(fields[:8]), b"\t".join(fields[8:])]
        dropped = ["line 3: row has 8 fields, expected 38; dropped", "line 4: row has 30 fields, expected 38; dropped"]
    df, meta = read(_write(tmp_path, f"{damage}.034", lines))
    _same_except(df, ref, [0])
    assert meta.warnings[: len(dropped)] == dropped


def test_cut_off_last_row_gets_its_own_line_number(tmp_path):
    """The cut-off last row is a prefix of an earlier row: the warning names
    the last line, not the earlier one (issue 9: 'searches the short row's
    text from the file start')."""
    rows = ["Data Point,Test Time (s),Step Index,Current (A),Voltage (V)"]
    rows += [f"{k},{k}.0,1,1.5,3.{k:03d}" for k in range(1, 40)]
    rows[-1] = "39,3"  # also the beginning of row 3's text '3,3.0,...'? no: a prefix of '39,3'-like rows only
    rows.insert(5, "39,3.0,1,1.5,3.039")  # an earlier row that starts with the cut-off text
    p = tmp_path / "cut.csv"
    p.write_text("\n".join(rows))
    df, meta = read(p)
    assert len(df) == 39
    assert any(w.startswith(f"line {len(rows)}: last row is cut off") for w in meta.warnings), meta.warnings


# ------------------------------------------------------------------ encodings
@pytest.mark.parametrize("encoding,bom", [("utf-16-le", True), ("utf-16-le", False), ("utf-16-be", True),
                                          ("utf-16-be", False)])
@pytest.mark.parametrize("parts", [ARBIN_CSV, MACCOR])
def test_utf16_exports_read_like_the_original(tmp_path, encoding, bom, parts):
    src = shared_file(*parts)
    ref, ref_meta = read(src)
    text = src.read_bytes().decode("utf-8-sig")
    data = text.encode(encoding)
    if bom:
        data = (b"\xff\xfe" if encoding.endswith("le") else b"\xfe\xff") + data
    p = tmp_path / ("u16" + src.suffix)
    p.write_bytes(data)
    df, meta = read(p)
    assert meta.format == ref_meta.format
    for c in CORE:
        np.testing.assert_array_equal(df[c].to_numpy(), ref[c].to_numpy())
    assert meta.extra["encoding"] == encoding


# ------------------------------------------------------------------ units
def test_module_voltages_labelled_volts_are_believed(tmp_path):
    t = np.arange(300.0)
    i = np.where((t // 60) % 2 == 1, -20.0, 0.0)
    v = 96 * (3.0 + 0.004 * (300 - t) / 300) + 0.05 * i  # a 96-series module, 288-404 V range
    p = tmp_path / "module.csv"
    p.write_text("Data Point,Test Time (s),Step Index,Current (A),Voltage (V)\n"
                 + "".join(f"{k + 1},{t[k]},{1 + int(i[k] != 0)},{i[k]},{v[k]:.4f}\n" for k in range(len(t))))
    df, meta = read(p)
    np.testing.assert_allclose(df["voltage_volt"], np.round(v, 4))
    assert any("voltages outside 0-10 V" in w and "module or pack" in w for w in meta.warnings)
    assert not any("millivolts" in w for w in meta.warnings)


def test_millivolt_guess_only_for_unlabelled_and_warned(tmp_path):
    p = tmp_path / "db.csv"  # Arbin database dump: no units in the header
    p.write_text("Data_Point,Test_Time,Step_Index,Current,Voltage\n"
                 + "".join(f"{k},{k}.0,1,0.0,{3600 + k}\n" for k in range(1, 20)))
    df, meta = read(p)
    np.testing.assert_allclose(df["voltage_volt"], (3600 + np.arange(1, 20)) / 1000)
    assert any("states no unit" in w and "millivolts" in w for w in meta.warnings)


# ------------------------------------------------------------------ sanity warnings (issue 13)
def test_empty_step_and_cycle_columns_are_warned_not_zeros(tmp_path):
    p = tmp_path / "a.csv"
    p.write_text("Data Point,Test Time (s),Cycle Index,Step Index,Current (A),Voltage (V)\n"
                 + "".join(f"{k},{k}.0,,,1.0,3.{k:02d}\n" for k in range(1, 12)))
    df, meta = read(p)
    assert "step_id" not in df and "cycle_count" not in df
    assert any("'Step Index' is empty in every row" in w for w in meta.warnings)
    assert any("'Cycle Index' is empty in every row" in w for w in meta.warnings)


def test_bdf_step_index_kept_as_step_id(tmp_path):
    p = tmp_path / "ref.bdf.csv"
    p.write_text("test_time_second,voltage_volt,current_ampere,step_index,cycle_count,step_record_index\n"
                 "0,3.7,0,1,1,1\n1,3.8,1,2,1,1\n2,3.9,1,2,1,2\n")
    df, meta = read(p)
    assert list(df["step_id"]) == [1, 2, 2]
    assert list(df["step_record_index"]) == [1, 1, 2]
    assert any("'step_index' (an older BDF name) read as step_id" in c for c in meta.conversions)


def test_implausible_records_are_warned_with_line_and_count(tmp_path):
    t = [0, 1, 2, 200_000, 200_001, 4e8, 4e8 + 1]
    i = [0, 1, 1, 20_000, 1, 0, 0]
    p = tmp_path / "odd.csv"
    p.write_text("Data Point,Test Time (s),Step Index,Current (A),Voltage (V)\n"
                 + "".join(f"{k + 1},{t[k]},1,{i[k]},3.7\n" for k in range(len(t))))
    _, meta = read(p)
    text = "\n".join(meta.warnings)
    assert "2 sampling gap(s) longer than a day (first at line 5" in text
    assert "1 currents beyond 10 kA (first at line 5" in text
    assert "the test spans 12.7 years" in text


def test_duplicate_timestamps_are_warned(tmp_path):
    p = tmp_path / "dup.csv"
    p.write_text("Data Point,Test Time (s),Step Index,Current (A),Voltage (V)\n1,0,1,0,3.7\n2,1,1,0,3.7\n"
                 "3,1,1,0,3.7\n4,2,1,0,3.7\n")
    _, meta = read(p)
    assert "test time repeats on 1 rows (first at line 4); rows kept in file order" in meta.warnings


# ------------------------------------------------------------------ metadata on the frame, sign decision
def test_attrs_carry_the_metadata_as_json():
    df, meta = read(shared_file(*MACCOR))
    attrs = df.attrs["cyclerkit"]
    assert json.loads(json.dumps(attrs)) == attrs
    assert attrs["format"] == "maccor_txt" and attrs["source_path"] == meta.source_path
    sub = df[df["current_ampere"] > 0].copy()
    assert sub.attrs["cyclerkit"]["format"] == "maccor_txt"
    sign = attrs["extra"]["current_sign"]
    assert sign["state_column"] == "State" and sign["voltage_response"]["decision"] == "charge"


def test_sign_override_and_bad_value():
    path = shared_file(*MACCOR)
    ref, _ = read(path)
    df, meta = read(path, sign="discharge-positive")
    np.testing.assert_array_equal(df["current_ampere"].to_numpy(), -read(path, sign="charge-positive")[0][
        "current_ampere"].to_numpy())
    assert any("contradicts the voltage response" in w for w in meta.warnings)
    with pytest.raises(CyclerkitError, match="sign must be one of"):
        read(path, sign="positive")


# ------------------------------------------------------------------ only CyclerkitError escapes
BAD_INPUTS = {
    "nul_in_header.csv": b"Test Time (s),Current (A),Voltage (V)\n\x00\x00\x00\n",
    "zip_not_xlsx.xlsx": b"PK\x03\x04" + bytes(100),
    "mat_header_only.mat": b"MATLAB 5.0 MAT-file, Platform: GLNXA64" + bytes(100),
    "parquet_magic.parquet": b"PAR1" + bytes(64) + b"PAR1",
    "half_utf16.csv": "Test Time (s),Current (A),Voltage (V)\n1,2,3\n".encode("utf-16-le")[:-3],
    "latin_numbers.csv": "Test Time (s),Current (A),Voltage (V)\n1,\xe9,3\n2,\xe9,3\n3,\xe9,3\n".encode("latin-1"),
    "bom_only.csv": b"\xef\xbb\xbf",
    "nda_garbage.nda": b"NEWARE" + bytes(30),
    "mpr_garbage.mpr": b"BIO-LOGIC MODULAR FILE" + bytes(30),
}


@pytest.mark.parametrize("name", sorted(BAD_INPUTS))
def test_bad_input_only_raises_cyclerkit_errors(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(BAD_INPUTS[name])
    try:
        df, _ = cyclerkit.read(p)
    except CyclerkitError as exc:
        assert name in str(exc)
        return
    assert len(df) > 0


def test_unreadable_file_is_a_parse_error(tmp_path):
    import os
    p = tmp_path / "secret.csv"
    p.write_text("Test Time (s),Current (A),Voltage (V)\n1,2,3\n")
    os.chmod(p, 0)
    try:
        if os.access(p, os.R_OK):
            pytest.skip("running as a user that reads everything")
        with pytest.raises(ParseError, match="secret.csv"):
            cyclerkit.read(p)
    finally:
        os.chmod(p, 0o644)


# ------------------------------------------------------------------ fast paths give today's values
def test_fast_duration_path_equals_the_regex_path():
    import pyarrow as pa

    from cyclerkit.parsers._record import hms_seconds, parse_duration
    rng = np.random.default_rng(3)
    h, m, s = rng.integers(0, 400, 500), rng.integers(0, 60, 500), rng.integers(0, 60, 500)
    frac = rng.integers(0, 1000, 500)
    cells = [f"{a:02d}:{b:02d}:{c:02d}" + (f".{d:03d}" if k % 3 == 0 else "") for k, (a, b, c, d) in
             enumerate(zip(h, m, s, frac))]
    fast = hms_seconds(pa.array(cells))
    slow = parse_duration(pa.array(cells + ["0d 00:00:01.5"]))[:-1]  # a day-style cell forces the regex path
    np.testing.assert_array_equal(fast, slow)



@pytest.mark.parametrize("hour_digits", [1, 2, 3, 5, 6, 12])
@pytest.mark.parametrize("view", [False, True])
def test_fast_durations_of_one_length_equal_the_regex_path(hour_digits, view):
    """Cells of one length (one block, every row read at once; 32-bit sums up
    to 5 hour digits, 64-bit beyond) as plain and as string-view arrays, with
    damaged cells among them: each number is the regex path's, and only the
    damaged cells are NaN."""
    import pyarrow as pa

    from cyclerkit.parsers._record import hms_seconds, parse_duration
    rng = np.random.default_rng(hour_digits)
    n = 3000
    h = rng.integers(0, 10 ** hour_digits, n)
    cells = [f"{a:0{hour_digits}d}:{b:02d}:{c:02d}" for a, b, c in
             zip(h, rng.integers(0, 60, n), rng.integers(0, 60, n))]
    cells[0] = "9" * hour_digits + ":59:59"  # the largest of the shape
    bad = {7: "x", 100: ":", 2999: "/"}
    for k, ch in bad.items():
        pos = k % len(cells[k])
        cells[k] = cells[k][:pos] + ch + cells[k][pos + 1:]
    arr = pa.array(cells, type=pa.string_view() if view else pa.string())
    fast = hms_seconds(arr)
    slow = parse_duration(pa.array(cells + ["0d 00:00:01.5"]))[:-1]
    nan = np.isnan(fast)
    assert sorted(np.flatnonzero(nan)) == sorted(bad)
    np.testing.assert_array_equal(fast[~nan], slow[~nan])
    assert fast[0] == int("9" * hour_digits) * 3600 + 59 * 60 + 59

def test_parquet_round_trip_of_a_text_export(tmp_path):
    from cyclerkit.parsers import read_table
    from cyclerkit.parsers.parquet import read_parquet, write_parquet
    src = shared_file(*MACCOR)
    df, meta = read(src)
    table, _ = read_table(src)
    write_parquet(table, meta, tmp_path / "t.parquet")
    back, back_meta = read_parquet(tmp_path / "t.parquet")
    assert list(back.columns) == list(df.columns) and (back.dtypes == df.dtypes).all()
    for c in df.columns:
        np.testing.assert_array_equal(back[c].to_numpy(), df[c].to_numpy())
    assert back_meta.format == meta.format and back_meta.warnings == meta.warnings
