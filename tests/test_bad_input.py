"""Bad input: every problem gives a :class:`cyclerkit.errors.CyclerkitError`
whose message names the file (and the line / column where known), or a
warning that says what was found and how it was handled.

Every file here is small and written into ``tmp_path``; no shared data needed.
"""
from __future__ import annotations

import numpy as np
import pytest

import cyclerkit
from cyclerkit.errors import CyclerkitError, ParseError, UnknownFormatError

# ---------------------------------------------------------------- small valid files
ARBIN_HEADER = "Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V)"


def arbin_row(i: int, t: float, v="3.7", c="1.5") -> str:
    return f"{i},09/20/2024 08:{i // 60:02d}:{i % 60:02d}.000,{t},{t},1,1,{c},{v}"


def arbin_text(n: int = 10, **overrides) -> list[str]:
    """Header + *n* rows (line k+1 holds data point k); ``overrides`` maps a
    data point to the replacement row text."""
    lines = [ARBIN_HEADER]
    for i in range(1, n + 1):
        lines.append(overrides.get(f"r{i}", arbin_row(i, float(i), v=f"{3.5 + 0.01 * i:.2f}")))
    return lines


MACCOR_PRE = ("Today's Date 04/04/2016  Date of Test:\t03/31/2016\t Filename:\tC:\\Data\\cell.001 "
              "Procedure: P.000\tComment/Barcode: CELL7")
MACCOR_HEADER = "Rec#\tCyc#\tStep\tTest (Sec)\tStep (Sec)\tAmp-hr\tWatt-hr\tAmps\tVolts\tState\tES\tDPt Time"


def maccor_row(i: int, t: float, amps="0.5", volts="3.6", state="D") -> str:
    return (f"{i}\t0\t1\t{t:.4f}\t{t:.4f}\t0.0\t0.0\t{amps}\t{volts}\t{state}\t0\t"
            f"03/31/2016 16:{i // 60:02d}:{i % 60:02d}")


def maccor_lines(n: int = 8) -> list[str]:
    return [MACCOR_PRE, MACCOR_HEADER] + [maccor_row(i, float(i), volts=f"{3.6 - 0.01 * i:.2f}")
                                          for i in range(1, n + 1)]


def write(tmp_path, name: str, lines_or_bytes, *, newline="\n", end="\n"):
    p = tmp_path / name
    if isinstance(lines_or_bytes, bytes):
        p.write_bytes(lines_or_bytes)
    else:
        p.write_bytes((newline.join(lines_or_bytes) + end).encode("utf-8"))
    return p


def read_error(p, **kw) -> CyclerkitError:
    with pytest.raises(CyclerkitError) as ei:
        cyclerkit.read(p, **kw)
    assert p.name in str(ei.value), f"message does not name the file: {ei.value}"
    return ei.value


def test_valid_baselines_read(tmp_path):
    """The small files the other tests damage are themselves read correctly."""
    df, meta = cyclerkit.read(write(tmp_path, "a.csv", arbin_text()))
    assert meta.format == "arbin_csv" and len(df) == 10 and meta.warnings == []
    np.testing.assert_allclose(df["voltage_volt"], 3.5 + 0.01 * np.arange(1, 11))
    df, meta = cyclerkit.read(write(tmp_path, "m.001", maccor_lines(), newline="\r\n", end="\r\n"))
    assert meta.format == "maccor_txt" and len(df) == 8 and meta.warnings == []
    assert (df["current_ampere"] == -0.5).all()  # D rows, unsigned in the file


# ---------------------------------------------------------------- empty / binary / unknown
@pytest.mark.parametrize("content", [b"", b"   \n\n\t\r\n", b"\xef\xbb\xbf"])
def test_empty_file(tmp_path, content):
    err = read_error(write(tmp_path, "empty.csv", content))
    assert "empty" in str(err).lower() or "not a known" in str(err).lower()


def test_binary_garbage(tmp_path):
    rng = np.random.default_rng(7)
    p = write(tmp_path, "garbage.csv", bytes(rng.integers(0, 256, 4096, dtype=np.uint8)))
    err = read_error(p)
    assert isinstance(err, UnknownFormatError)
    assert "binary" in str(err).lower()
    assert "parquet" in str(err) and "xlsx" in str(err)  # which formats were considered


@pytest.mark.parametrize("magic", [b"PK\x03\x04", b"PAR1", b"MATLAB 5.0 MAT-file", b"\x89HDF\r\n\x1a\n"])
def test_corrupt_binary_with_known_magic(tmp_path, magic):
    read_error(write(tmp_path, "corrupt.bin", magic + b"\x00\x01garbage" * 20))


def test_unknown_format_says_what_was_seen_and_what_was_tried(tmp_path):
    p = write(tmp_path, "mystery.csv", ["alpha,beta,gamma", "1,2,3", "4,5,6"])
    err = read_error(p)
    assert isinstance(err, UnknownFormatError)
    msg = str(err)
    assert "alpha,beta,gamma" in msg
    for name in ("arbin_csv", "maccor_txt", "bitrode_csv", "bdf_csv"):
        assert name in msg


def test_unknown_forced_format(tmp_path):
    p = write(tmp_path, "a.csv", arbin_text())
    err = read_error(p, format="no_such_cycler")
    assert "no_such_cycler" in str(err) and "arbin_csv" in str(err)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(CyclerkitError, match="nothere.csv"):
        cyclerkit.read(tmp_path / "nothere.csv")
    with pytest.raises(CyclerkitError, match=tmp_path.name):
        cyclerkit.read(tmp_path)


def test_header_only_file(tmp_path):
    err = read_error(write(tmp_path, "header_only.csv", [ARBIN_HEADER], end=""))
    assert "no data" in str(err).lower()


def test_header_then_blank_lines(tmp_path):
    err = read_error(write(tmp_path, "header_blank.csv", [ARBIN_HEADER, "", "", ""]))
    assert "no data rows" in str(err)


# ---------------------------------------------------------------- cut off mid-row
def test_cut_off_mid_row_arbin(tmp_path):
    lines = arbin_text(10)
    lines.append(arbin_row(11, 11.0)[:22])  # '11,09/20/2024 08:00:11'
    p = write(tmp_path, "cut.csv", lines, end="")
    df, meta = cyclerkit.read(p)
    assert len(df) == 10
    np.testing.assert_allclose(df["test_time_second"], np.arange(1.0, 11.0))
    np.testing.assert_allclose(df["voltage_volt"], 3.5 + 0.01 * np.arange(1, 11))
    assert any("line 12" in w and "cut off" in w for w in meta.warnings), meta.warnings


def test_cut_off_mid_row_maccor(tmp_path):
    lines = maccor_lines(8) + [maccor_row(9, 9.0)[:14]]
    p = write(tmp_path, "cut.001", lines, newline="\r\n", end="")
    df, meta = cyclerkit.read(p)
    assert len(df) == 8
    np.testing.assert_allclose(df["test_time_second"], np.arange(1.0, 9.0))
    assert (df["current_ampere"] == -0.5).all()
    assert any("line 11" in w and "cut off" in w for w in meta.warnings), meta.warnings


def test_cut_off_inside_last_number_is_flagged(tmp_path):
    lines = arbin_text(10)
    lines.append(arbin_row(11, 11.0, v="3.58")[:-3])  # '...,1.5,3.'
    p = write(tmp_path, "cut_number.csv", lines, end="")
    df, meta = cyclerkit.read(p)
    assert len(df) >= 10
    assert any("line 12" in w for w in meta.warnings), meta.warnings


def test_short_row_in_the_middle_is_dropped_with_its_line(tmp_path):
    lines = maccor_lines(8)
    lines.insert(2, "")  # blank line after the header, as in real Maccor exports
    lines.insert(6, "4\t0\t1")  # line 7: only 3 of 12 fields
    p = write(tmp_path, "short.001", lines)
    df, meta = cyclerkit.read(p)
    assert len(df) == 8
    assert any("line 7" in w and "dropped" in w for w in meta.warnings), meta.warnings


# ---------------------------------------------------------------- missing columns
@pytest.mark.parametrize("drop,word", [("Voltage (V)", "voltage"), ("Current (A)", "current")])
def test_missing_required_column_forced_format_names_it(tmp_path, drop, word):
    lines = arbin_text(3)
    k = lines[0].split(",").index(drop)
    lines = [",".join(f for j, f in enumerate(ln.split(",")) if j != k) for ln in lines]
    err = read_error(write(tmp_path, "missing.csv", lines), format="arbin_csv")
    assert word in str(err).lower()


def test_missing_required_column_message_is_plain_words(tmp_path):
    lines = arbin_text(3)
    lines = [",".join(ln.split(",")[:-1]) for ln in lines]  # drop Voltage (V)
    err = read_error(write(tmp_path, "missing.csv", lines), format="arbin_csv")
    msg = str(err)
    assert "(?" not in msg and "\\s" not in msg  # no raw regular expressions
    lacks = msg.lower().split("lacks", 1)
    assert len(lacks) == 2 and "voltage" in lacks[1], msg
    assert "current" not in lacks[1]  # Current (A) is present


def test_missing_required_column_detected_names_it(tmp_path):
    lines = [",".join(ln.split(",")[:-1]) for ln in arbin_text(3)]
    err = read_error(write(tmp_path, "missing.csv", lines))
    assert "voltage" in str(err).lower()


# ---------------------------------------------------------------- non-numeric cells
def test_non_numeric_cell_names_line_and_column(tmp_path):
    lines = arbin_text(10, r5=arbin_row(5, 5.0, v="abc"))
    p = write(tmp_path, "nonnum.csv", lines)
    err = read_error(p)
    assert isinstance(err, ParseError)
    assert "line 6" in str(err) and "Voltage (V)" in str(err) and "'abc'" in str(err)
    assert err.line == 6 and err.column == "Voltage (V)"


def test_non_numeric_cell_maccor(tmp_path):
    lines = maccor_lines(8)
    lines[5] = maccor_row(4, 4.0, amps="1.0.0")  # line 6
    err = read_error(write(tmp_path, "nonnum.001", lines))
    assert "line 6" in str(err) and "Amps" in str(err)


# ---------------------------------------------------------------- time order
def test_time_going_backwards_kept_in_order_with_warning(tmp_path):
    times = [0.0, 1.0, 2.0, 1.5, 3.0, 4.0]
    lines = [ARBIN_HEADER] + [arbin_row(i, t) for i, t in enumerate(times, 1)]
    df, meta = cyclerkit.read(write(tmp_path, "back.csv", lines))
    np.testing.assert_array_equal(df["test_time_second"], times)  # file order, not sorted
    w = [w for w in meta.warnings if "backwards" in w]
    assert w and "line 5" in w[0] and "file order" in w[0]


def test_time_repeating_kept_with_warning(tmp_path):
    times = [0.0, 1.0, 2.0, 2.0, 2.0, 3.0]
    lines = [MACCOR_PRE, MACCOR_HEADER] + [maccor_row(i, t) for i, t in enumerate(times, 1)]
    df, meta = cyclerkit.read(write(tmp_path, "repeat.001", lines))
    np.testing.assert_array_equal(df["test_time_second"], times)
    assert len(df) == 6  # duplicates are not dropped silently
    w = [w for w in meta.warnings if "repeat" in w]
    assert w and "line 6" in w[0] and "2 rows" in w[0] and "file order" in w[0]


# ---------------------------------------------------------------- repeated header blocks
def test_repeated_header_is_skipped_with_its_line(tmp_path):
    lines = arbin_text(10)
    lines.insert(6, ARBIN_HEADER)  # line 7
    df, meta = cyclerkit.read(write(tmp_path, "dup.csv", lines))
    assert len(df) == 10
    np.testing.assert_allclose(df["test_time_second"], np.arange(1.0, 11.0))
    assert any("line 7" in w and "header" in w for w in meta.warnings), meta.warnings


def test_repeated_maccor_preamble_and_header_block(tmp_path):
    lines = maccor_lines(4) + [MACCOR_PRE, MACCOR_HEADER] + [maccor_row(i, float(i)) for i in range(5, 9)]
    df, meta = cyclerkit.read(write(tmp_path, "dup.001", lines, newline="\r\n", end="\r\n"))
    assert len(df) == 8
    np.testing.assert_allclose(df["test_time_second"], np.arange(1.0, 9.0))
    assert any("header" in w for w in meta.warnings)


def test_repeated_header_line_number_after_a_dropped_row(tmp_path):
    lines = arbin_text(8)
    lines.insert(4, "4,x,4")  # line 5, dropped
    lines.insert(9, ARBIN_HEADER)  # line 10
    df, meta = cyclerkit.read(write(tmp_path, "dup2.csv", lines))
    assert any("line 5" in w for w in meta.warnings)
    assert any("line 10" in w and "header" in w for w in meta.warnings), meta.warnings


# ---------------------------------------------------------------- absurd values
@pytest.mark.parametrize("bad,what", [("NaN", "NaN"), ("1e30", "beyond"), ("-1e30", "beyond"), ("inf", "NaN")])
def test_absurd_voltage_is_flagged_with_column_and_line(tmp_path, bad, what):
    lines = arbin_text(10, r4=arbin_row(4, 4.0, v=bad))  # line 5
    df, meta = cyclerkit.read(write(tmp_path, "absurd.csv", lines))
    assert len(df) == 10
    assert np.isnan(df["voltage_volt"].iloc[3])
    assert np.isfinite(df["voltage_volt"].drop(index=3)).all()
    w = [w for w in meta.warnings if "Voltage (V)" in w]
    assert w and "line 5" in w[0] and what in w[0], meta.warnings


def test_absurd_current_is_flagged(tmp_path):
    lines = maccor_lines(8)
    lines[6] = maccor_row(5, 5.0, amps="1e30")  # line 7
    df, meta = cyclerkit.read(write(tmp_path, "absurd.001", lines))
    assert np.isnan(df["current_ampere"].iloc[4])
    w = [w for w in meta.warnings if "Amps" in w]
    assert w and "line 7" in w[0], meta.warnings


def test_missing_test_time_is_flagged(tmp_path):
    lines = [ARBIN_HEADER] + [arbin_row(i, t) for i, t in enumerate([0.0, 1.0, "", 3.0, 4.0], 1)]
    df, meta = cyclerkit.read(write(tmp_path, "time_nan.csv", lines))
    assert len(df) == 5
    assert any("Test Time (s)" in w and "line 4" in w for w in meta.warnings), meta.warnings


def test_unknown_state_keeps_sign_and_warns(tmp_path):
    lines = [MACCOR_PRE, MACCOR_HEADER] + [maccor_row(i, float(i), state="Q") for i in range(1, 5)]
    df, meta = cyclerkit.read(write(tmp_path, "state.001", lines))
    assert (df["current_ampere"] == 0.5).all()
    assert any("'Q'" in w and "kept" in w for w in meta.warnings), meta.warnings


# ---------------------------------------------------------------- every error names the file
def test_bad_time_zone_names_the_file(tmp_path):
    p = write(tmp_path, "zone.csv", arbin_text())
    err = read_error(p, tz="Mars/Olympus")
    assert "Mars/Olympus" in str(err)


def test_unparseable_first_timestamp_names_column(tmp_path):
    lines = arbin_text(5, r1="1,not-a-date,1.0,1.0,1,1,1.5,3.6")
    err = read_error(write(tmp_path, "stamp.csv", lines))
    assert "Date Time" in str(err) and "not-a-date" in str(err)


@pytest.mark.parametrize("kind", ["maccor", "arbin"])
def test_wall_clock_that_does_not_advance(tmp_path, kind):
    if kind == "maccor":
        lines = [MACCOR_PRE, MACCOR_HEADER] + [maccor_row(i, float(i)).rsplit("\t", 1)[0] + "\t03/31/2016 16:00:00"
                                               for i in range(1, 6)]
    else:
        lines = [ARBIN_HEADER] + [f"{i},09/20/2024 08:32:34.000,{i:.1f},{i:.1f},1,1,0.5,3.7" for i in range(1, 6)]
    df, meta = cyclerkit.read(write(tmp_path, f"frozen_clock.{kind}", lines))
    np.testing.assert_array_equal(df["test_time_second"], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert not any("milliseconds" in w for w in meta.warnings)


# ---------------------------------------------------------------- nothing is written half
def _convert(args: list[str]) -> int:
    from cyclerkit.cli import main
    return main(["convert", *args])


def _leftovers(folder) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


@pytest.mark.parametrize("ext", [".parquet", ".bdf.csv"])
def test_convert_bad_input_leaves_existing_output_untouched(tmp_path, capsys, ext):
    bad = write(tmp_path, "bad.csv", arbin_text(10, r5=arbin_row(5, 5.0, v="abc")))
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / f"result{ext}"
    out.write_bytes(b"previous result")
    rc = _convert([str(bad), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc != 0
    assert err.startswith("cyclerkit: error: ") and "bad.csv" in err and "line 6" in err
    assert out.read_bytes() == b"previous result"
    assert _leftovers(out_dir) == []


@pytest.mark.parametrize("ext", [".parquet", ".bdf.csv"])
def test_convert_good_input_round_trips(tmp_path, capsys, ext):
    src = write(tmp_path, "good.txt", maccor_lines(8))
    out = tmp_path / "out" / f"good{ext}"
    assert _convert([str(src), "-o", str(out)]) == 0
    df, _ = cyclerkit.read(out)
    ref, _ = cyclerkit.read(src)
    np.testing.assert_allclose(df["current_ampere"], ref["current_ampere"])
    np.testing.assert_allclose(df["test_time_second"], ref["test_time_second"])
    assert _leftovers(out.parent) == []


def test_convert_interrupted_write_leaves_no_half_file(tmp_path, capsys, monkeypatch):
    """The writer fails after writing part of the file: the target never appears."""
    import pyarrow.parquet as pq

    def half_write(table, where, *a, **k):
        with open(where, "wb") as fh:
            fh.write(b"PAR1 half a file")
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(pq, "write_table", half_write)
    src = write(tmp_path, "good.txt", maccor_lines(8))
    out = tmp_path / "out" / "good.parquet"
    rc = _convert([str(src), "-o", str(out)])
    err = capsys.readouterr().err
    assert rc != 0 and "disk full" in err and "Traceback" not in err
    assert not out.exists()
    assert _leftovers(out.parent) == []


def test_convert_folder_reports_each_bad_file_and_converts_the_rest(tmp_path, capsys):
    inp = tmp_path / "in"
    inp.mkdir()
    write(inp, "a_good.txt", maccor_lines(8))
    write(inp, "b_empty.csv", b"")
    write(inp, "c_garbage.bin", bytes(range(256)))
    out = tmp_path / "out"
    rc = _convert([str(inp), "-o", str(out)])
    cap = capsys.readouterr()
    assert rc != 0
    err_lines = [ln for ln in cap.err.splitlines() if ln.strip()]
    # the empty export is an error; binary junk is not taken for an export and is skipped quietly
    assert len(err_lines) == 1 and all(ln.startswith("cyclerkit: error: ") for ln in err_lines)
    assert "b_empty.csv" in cap.err and "c_garbage.bin" not in cap.err
    assert sorted(p.name for p in out.iterdir()) == ["a_good.bdf.parquet"]


def test_every_dropped_row_is_accounted_for(tmp_path):
    lines = arbin_text(20)
    lines.insert(5, "5,x,5")  # line 6
    lines.insert(15, "5,x,5")  # line 16
    df, meta = cyclerkit.read(write(tmp_path, "two_short.csv", lines))
    assert len(df) == 20
    joined = " | ".join(meta.warnings)
    assert "line 6" in joined
    assert "line 16" in joined or "2 rows" in joined, meta.warnings


def test_line_numbers_in_a_large_file(tmp_path):
    """~3.5 MB (several pyarrow blocks, rows read in parallel): messages still name the right lines."""
    n = 60000
    def row(i, v="3.7"):
        return f"{i},09/20/2024 {i // 3600:02d}:{i % 3600 // 60:02d}:{i % 60:02d}.000,{i}.0,{i}.0,1,1,1.5,{v}"

    lines = [ARBIN_HEADER] + [row(i) for i in range(1, n + 1)]
    lines[55000] = row(55000, v="1e30")  # line 55001
    lines.insert(50000, "7,x,7")  # line 50001
    lines.insert(40000, ARBIN_HEADER)  # line 40001
    df, meta = cyclerkit.read(write(tmp_path, "large.csv", lines))
    assert len(df) == n
    np.testing.assert_array_equal(df["test_time_second"], np.arange(1.0, n + 1))
    joined = " | ".join(meta.warnings)
    assert "line 40001: repeated header" in joined
    assert "line 50002: row has 3 fields" in joined  # 50001 + the header inserted above it
    assert "Voltage (V)" in joined  # its line: see test_value_warning_lines_after_skipped_lines
    assert np.isnan(df["voltage_volt"].iloc[54999])


@pytest.mark.parametrize("skipped", ["", "3,x,3", ARBIN_HEADER], ids=["blank", "short_row", "repeated_header"])
def test_value_warning_lines_after_skipped_lines(tmp_path, skipped):
    lines = arbin_text(10, r7=arbin_row(7, 7.0, v="1e30"))  # line 8
    lines.insert(3, skipped)  # line 4: the 1e30 moves to line 9
    df, meta = cyclerkit.read(write(tmp_path, "skipped.csv", lines))
    assert len(df) == 10
    w = [w for w in meta.warnings if "Voltage (V)" in w]
    assert w and "line 9" in w[0], meta.warnings


def test_bad_last_timestamp_is_named(tmp_path):
    lines = arbin_text(2) + ["3,09/20/2024 08:61:03.000,3.0,3.0,1,1,1.5,3.6"]
    p = write(tmp_path, "bad_stamp.csv", lines)
    try:
        df, meta = cyclerkit.read(p)
        text = " | ".join(meta.warnings)
    except CyclerkitError as exc:
        text = str(exc)
    assert "08:61:03" in text and "line 4" in text, text


@pytest.mark.parametrize("forced", [None, "bitrode_csv"])
def test_missing_state_column_is_named(tmp_path, forced):
    lines = ["Exclude,Time(s),Cycle,Loop,Step,StepTime(s),Current(A),Voltage(V),Power(W),Capacity(Ah),Energy(Wh),Data",
             "No,1,1,1,1,1,2,4,8,0,0,", "No,2,1,1,1,2,-2,4,-8,0,0,"]
    err = read_error(write(tmp_path, "no_mode.csv", lines), format=forced)
    msg = str(err)
    assert "Mode" in msg
    assert "lacks  " not in msg and "lacks (" not in msg, msg
