"""Property tests: whatever bytes :func:`cyclerkit.read` is given, it either
returns a valid canonical frame or raises a :class:`CyclerkitError` whose
message names the file -- never another exception.  The CLI turns such input
into a one-line ``cyclerkit: error: ...`` and a non-zero exit status.

Inputs: random bytes, random text, random CSV-ish lines built from real
header / value vocabulary, and mutations (truncation, byte flips, inserted
garbage lines, duplicated / deleted lines) of small valid Arbin and Maccor
files written here.  No shared data needed.
"""
from __future__ import annotations

import contextlib
import functools
import io
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import cyclerkit
from cyclerkit.errors import CyclerkitError
from cyclerkit.parsers import formats
from cyclerkit.schema import REQUIRED

FAST = settings(max_examples=150, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
KNOWN = settings(max_examples=80, deadline=None, derandomize=True,
                 suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
SLOW = settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                                         HealthCheck.data_too_large])


# ------------------------------------------------------------------ valid base files
def arbin_base(n: int = 20) -> bytes:
    lines = ["Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V)"]
    for i in range(1, n + 1):
        step = 1 if i <= 5 else 2 if i <= 12 else 3
        cur = 0.0 if step == 1 else 1.5 if step == 2 else -2.0
        lines.append(f"{i},\t09/20/2024 08:{i // 60:02d}:{i % 60:02d}.250,{i * 1.0:.4f},{i * 1.0:.4f},1,{step},"
                     f"{cur},{3.6 + 0.005 * i:.4f}")
    return ("\ufeff" + "\r\n".join(lines) + "\r\n").encode("utf-8")


def maccor_base(n: int = 20) -> bytes:
    lines = ["Today's Date 04/04/2016  Date of Test:\t03/31/2016\t Filename:\tC:\\Data\\c.001 Procedure: P.000\t"
             "Comment/Barcode: C7",
             "Rec#\tCyc#\tStep\tTest (Sec)\tStep (Sec)\tAmp-hr\tWatt-hr\tAmps\tVolts\tState\tES\tDPt Time"]
    for i in range(1, n + 1):
        state = "R" if i <= 5 else "C" if i <= 12 else "D"
        amps = 0.0 if state == "R" else 0.75  # unsigned, as MIMS writes it
        lines.append(f"{i}\t0\t{'RCD'.index(state) + 1}\t{i:.4f}\t{i:.4f}\t0.0\t0.0\t{amps}\t{3.7 + 0.004 * i:.4f}\t"
                     f"{state}\t0\t03/31/2016 16:{i // 60:02d}:{i % 60:02d}")
    return ("\r\n".join(lines) + "\r\n").encode("latin-1")


BASES = {"arbin": arbin_base(), "maccor": maccor_base()}


# ------------------------------------------------------------------ the property
def check_read(path: Path):
    """Read *path*; assert the outcome is a clean error or a valid frame.

    Returns ``(frame, metadata)``, or None for an error."""
    try:
        df, meta = cyclerkit.read(path)
    except CyclerkitError as exc:
        assert path.name in str(exc), f"error does not name the file: {exc}"
        return None
    assert len(df) > 0
    for c in REQUIRED:
        assert c in df.columns, c
        assert str(df[c].dtype) == "float64", (c, df[c].dtype)
    assert meta.format in formats()
    assert meta.source_path == str(path)
    assert all(isinstance(w, str) for w in meta.warnings)
    assert not df.columns.duplicated().any()
    return df, meta


@pytest.fixture(scope="module")
def fuzz_path(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fuzz") / "input.dat"


def _write(path: Path, data: bytes) -> Path:
    path.write_bytes(data)
    return path


# ------------------------------------------------------------------ strategies
HEADER_TOKENS = [
    "Data Point", "Date Time", "Test Time (s)", "Step Time (s)", "Cycle Index", "Step Index", "Current (A)",
    "Voltage (V)", "Current (mA)", "Voltage (mV)", "Test_Time(s)", "Current(A)", "Voltage(V)", "Test_Time",
    "DateTime", "Current", "Voltage", "Rec#", "Cyc#", "Step", "Test (Sec)", "Test (Min)", "TestTime", "Amps",
    "mAmps", "Volts", "State", "Md", "ES", "DPt Time", "Amp-hr", "Exclude", "Time(s)", "Mode", "Data",
    "Test Time / s", "Voltage / V", "Current / A", "Step Type", "test_time_second", "voltage_volt",
    "current_ampere", "unix_time_second", "Temperature (C)", "Aux_Temperature_1 (C)", "", "Unnamed: 3",
]
VALUES = [
    "0", "1", "-1", "3.7", "1e30", "-1e30", "NaN", "nan", "inf", "", " ", "abc", "C", "D", "R", "O", "FRA",
    "CHRG", "DCHG", "REST", "No", "Yes", "S", "Q", "09/20/2024 08:32:34.558", "12/16/2019 14:03:25",
    "5/11/2021 3:40:24 PM", "16:05:31", "  0d 00:00:05.05", "1d 02:18:47.4", "130:57:00", "3,5", "1.0.0",
    '"x"', "-", "1e309", "1700000000", "99999999999999999999", "0x1F", "\u00b0C", "\u00e9",
]
PREAMBLES = [
    "", "Today's Date 04/04/2016  Date of Test:\t03/31/2016\t Filename:\tx Procedure: P\tComment/Barcode: C",
    "Today's Date ,28-Nov-23\nDate of Test:,23-Nov-23 3:56:08 PM", "Name:\tX\nChannel:\t3\nStarted\t5/11/2021 3:40:24 PM\n",
    "EC-Lab ASCII FILE\nNb header lines : 3\n", "~Resultfile from Basytec",
]


@st.composite
def csvish(draw) -> bytes:
    """Header of real tokens + rows of plausible and implausible cells."""
    delim = draw(st.sampled_from([",", "\t", ";"]))
    header = draw(st.lists(st.sampled_from(HEADER_TOKENS), min_size=1, max_size=10))
    rows = draw(st.lists(st.lists(st.sampled_from(VALUES), min_size=0, max_size=len(header) + 2), max_size=12))
    pre = draw(st.sampled_from(PREAMBLES))
    eol = draw(st.sampled_from(["\n", "\r\n"]))
    lines = ([pre] if pre else []) + [delim.join(header)] + [delim.join(r) for r in rows]
    text = eol.join(lines) + draw(st.sampled_from(["", eol]))
    return text.encode(draw(st.sampled_from(["utf-8", "latin-1"])), errors="replace")


@st.composite
def mutated(draw) -> bytes:
    """A valid Arbin or Maccor file after 1-4 random edits."""
    data = bytearray(BASES[draw(st.sampled_from(sorted(BASES)))])
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["truncate", "flip", "insert", "duplicate", "delete"]))
        if not data:
            break
        if op == "truncate":
            del data[draw(st.integers(0, len(data) - 1)):]
        elif op == "flip":
            for _ in range(draw(st.integers(1, 8))):
                data[draw(st.integers(0, len(data) - 1))] = draw(st.integers(0, 255))
        else:
            lines = bytes(data).split(b"\n")
            k = draw(st.integers(0, len(lines) - 1))
            if op == "insert":
                garbage = draw(st.one_of(st.binary(max_size=60),
                                         st.text(alphabet=",\t;.-+eE0123456789 abcdCDR\"'", max_size=60).map(
                                             lambda s: s.encode())))
                lines.insert(k, garbage.replace(b"\n", b" "))
            elif op == "duplicate":
                lines.insert(draw(st.integers(0, len(lines))), lines[k])
            else:
                del lines[k]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


ANY_INPUT = st.one_of(st.binary(max_size=3000), st.text(max_size=2000).map(lambda s: s.encode("utf-8")),
                      csvish(), mutated())


# ------------------------------------------------------------------ tests
def test_bases_are_valid(tmp_path):
    """The files the mutations start from are read correctly (sign from State for Maccor)."""
    df, meta = check_read(_write(tmp_path / "a.csv", BASES["arbin"]))
    assert len(df) == 20 and df["current_ampere"].min() == -2.0 and meta.warnings == []
    df, meta = check_read(_write(tmp_path / "m.txt", BASES["maccor"]))
    assert len(df) == 20 and meta.warnings == []
    np.testing.assert_array_equal(df["current_ampere"], [0.0] * 5 + [0.75] * 7 + [-0.75] * 8)


@FAST
@given(data=st.binary(max_size=4000))
@example(data=b"\x00" * 100)
@example(data=b"PK\x03\x04" + b"\x00" * 50)
@example(data=b"PAR1" + b"\x00" * 50)
@example(data=b"MATLAB 5.0 MAT-file" + b" " * 200)
def test_random_bytes(fuzz_path, data):
    check_read(_write(fuzz_path, data))


@FAST
@given(text=st.text(max_size=3000))
def test_random_text(fuzz_path, text):
    check_read(_write(fuzz_path, text.encode("utf-8")))


@FAST
@given(data=csvish())
def test_random_csvish_lines(fuzz_path, data):
    check_read(_write(fuzz_path, data))


@FAST
@given(data=mutated())
def test_mutated_valid_files(fuzz_path, data):
    check_read(_write(fuzz_path, data))


@FAST
@given(base=st.sampled_from(sorted(BASES)), cut=st.integers(0, 2000))
def test_truncation_keeps_a_prefix_of_the_rows(fuzz_path, base, cut):
    """A file cut anywhere yields (at most) the rows before the cut, unchanged.

    The last kept row is exempt from the value check (a cut inside its last
    number leaves a valid, shorter number) but must then carry a warning."""
    full = BASES[base]
    data = full[:min(cut, len(full))]
    ref = _reference(base, fuzz_path.with_name(f"full_{base}.dat"))
    got = check_read(_write(fuzz_path, data))
    if got is None:
        return
    df, meta = got
    complete_rows = data.count(b"\n") - (2 if base == "maccor" else 1)
    assert len(df) <= complete_rows + 1
    n = len(df) - 1
    cols = ["test_time_second", "voltage_volt", "current_ampere"]
    np.testing.assert_array_equal(df[cols].to_numpy()[:n], ref[cols].to_numpy()[:n])
    last = df[cols].to_numpy()[n]
    if n >= 2 and not np.array_equal(last, ref[cols].to_numpy()[n], equal_nan=True):
        # the last row was cut inside a number and its value changed: that must be flagged
        # (with fewer rows before it the reader has nothing to compare the field length with)
        assert any("cut off" in w and f"line {n + (3 if base == 'maccor' else 2)}" in w
                   for w in meta.warnings), meta.warnings


@functools.lru_cache(maxsize=None)
def _reference(base: str, path: Path):
    return cyclerkit.read(_write(path, BASES[base]))[0]


def _cut_points(full: bytes, exhaustive: bool) -> list[int]:
    if exhaustive:
        return list(range(len(full) + 1))
    starts = [0] + [k + 1 for k, b in enumerate(full) if b == 0x0A]
    cuts = set()
    for a, b in zip(starts, starts[1:] + [len(full)]):
        cuts.update({a, a + 1, (a + b) // 2, max(b - 2, a), max(b - 1, a)})
    return sorted(c for c in cuts if 0 <= c <= len(full))


def _every_truncation(tmp_path, exhaustive: bool) -> None:
    p = tmp_path / "cut.dat"
    for full in BASES.values():
        for cut in _cut_points(full, exhaustive):
            check_read(_write(p, full[:cut]))


def test_every_truncation_is_clean(tmp_path):
    """Cuts at, just after, inside and just before the end of every line of both base files."""
    _every_truncation(tmp_path, exhaustive=False)


@pytest.mark.slow
def test_every_truncation_is_clean_exhaustive(tmp_path):
    """Every byte-prefix of both base files (~20 s)."""
    _every_truncation(tmp_path, exhaustive=True)


@pytest.mark.slow
@SLOW
@given(data=ANY_INPUT)
def test_any_input_slow(fuzz_path, data):
    check_read(_write(fuzz_path, data))


# ------------------------------------------------------------------ CLI
def _has_info_command() -> bool:
    import importlib.util
    return importlib.util.find_spec("cyclerkit.commands.info") is not None


needs_info = pytest.mark.skipif(not _has_info_command(), reason="cyclerkit info not built yet")


def run_info(path: Path) -> tuple[int, str, str]:
    from cyclerkit.cli import main
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        rc = main(["info", str(path)])
    return rc, out.getvalue(), err.getvalue()


def assert_clean_cli_error(rc: int, stderr: str, path: Path) -> None:
    assert rc != 0
    lines = stderr.strip().splitlines()
    assert len(lines) == 1, stderr
    assert lines[0].startswith("cyclerkit: error: ")
    assert path.name in lines[0]
    assert "Traceback" not in stderr


BAD_FILES = {
    "empty.csv": b"",
    "garbage.bin": bytes(range(256)) * 8,
    "unknown.csv": b"alpha,beta,gamma\n1,2,3\n",
    "nonnum.csv": b"Test Time / s,Voltage / V,Current / A\n0,3.7,0.1\n1,abc,0.1\n2,3.6,0.1\n",
    "zip.xlsx": b"PK\x03\x04" + b"\x00" * 64,
    "header_only.csv": b"Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V)\n",
}


@needs_info
@pytest.mark.parametrize("name,data", list(BAD_FILES.items()), ids=list(BAD_FILES))
def test_cli_info_bad_input_is_one_line_error(tmp_path, capsys, name, data):
    from cyclerkit.cli import main
    p = _write(tmp_path / name, data)
    rc = main(["info", str(p)])
    captured = capsys.readouterr()
    assert_clean_cli_error(rc, captured.err, p)


@needs_info
def test_cli_info_good_input_exits_zero(tmp_path, capsys):
    from cyclerkit.cli import main
    p = _write(tmp_path / "good.txt", BASES["maccor"])
    rc = main(["info", str(p)])
    captured = capsys.readouterr()
    assert rc == 0
    assert "maccor_txt" in captured.out
    assert captured.err.strip() == "" or "Traceback" not in captured.err


@needs_info
@settings(max_examples=60, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.one_of(st.binary(max_size=2000), csvish(), mutated()))
def test_cli_info_never_prints_a_traceback(fuzz_path, data):
    p = _write(fuzz_path, data)
    rc, out, err = run_info(p)
    if rc != 0:
        assert_clean_cli_error(rc, err, p)
    else:
        assert "Traceback" not in err


# ------------------------------------------------------------------ known values back
@st.composite
def maccor_known(draw):
    """A Maccor MIMS text export of random C/D/R rows whose canonical current is known,
    written with unsigned, signed or inverted current, in A or mA."""
    n = draw(st.integers(2, 40))
    states = draw(st.lists(st.sampled_from("CDR"), min_size=n, max_size=n))
    mags = draw(st.lists(st.floats(0.001, 50.0, allow_nan=False).map(lambda x: round(x, 6)), min_size=n, max_size=n))
    style = draw(st.sampled_from(["unsigned", "signed", "inverted", "mixed"]))
    milli = draw(st.booleans())
    # rest rows carry a little measured current of either sign (offset noise)
    noise = draw(st.lists(st.sampled_from([0.0, 1e-4, -1e-4, 2e-3]), min_size=n, max_size=n))
    true = np.array([m if s == "C" else -m if s == "D" else z for s, m, z in zip(states, mags, noise)])
    rest = np.array([s == "R" for s in states])
    if style == "unsigned":  # magnitudes everywhere, as MIMS writes them
        written = np.abs(true)
    elif style == "signed":
        written = true
    elif style == "inverted":
        written = -true
    else:  # some loaded rows signed, some not: the State column must decide
        flip = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
        written = np.where(rest | ~flip, true, np.abs(true))
    # loaded rows: known from State.  Rest rows: as exported, or negated when the export is
    # visibly positive on discharge (a negative charge row); otherwise (discharge-only inverted
    # export, mixed export) the sign of a rest row's offset cannot be known: only |I| is checked.
    if style == "inverted" and (written[~rest] < 0).any():
        want_rest = -written
    elif style in ("inverted", "mixed"):
        want_rest = None
    else:
        want_rest = written
    want = (true, rest, want_rest)
    f = 1000.0 if milli else 1.0
    lines = ["Today's Date 04/04/2016  Date of Test:\t03/31/2016\t Filename:\tx.001 Procedure: P.000\t"
             "Comment/Barcode: C",
             "Rec#\tCyc#\tStep\tTest (Sec)\tStep (Sec)\tAmp-hr\tWatt-hr\t" + ("mAmps" if milli else "Amps")
             + "\tVolts\tState\tES\tDPt Time"]
    for i, (s, x) in enumerate(zip(states, written)):
        lines.append(f"{i + 1}\t0\t{'CDR'.index(s) + 1}\t{i * 2.0:.4f}\t0.0000\t0.0\t0.0\t{float(x * f)!r}\t3.7000\t{s}\t0\t"
                     f"03/31/2016 16:{(2 * i) // 60:02d}:{(2 * i) % 60:02d}")
    return ("\r\n".join(lines) + "\r\n").encode(), want, style


@KNOWN
@given(case=maccor_known())
def test_maccor_current_sign_recovered(fuzz_path, case):
    _check_maccor_known(fuzz_path, case)


@pytest.mark.slow
@SLOW
@given(case=maccor_known())
def test_maccor_current_sign_recovered_slow(fuzz_path, case):
    _check_maccor_known(fuzz_path, case)


def _check_maccor_known(fuzz_path, case):
    data, (true, rest, want_rest), style = case
    df, meta = check_read(_write(fuzz_path, data))
    assert meta.format == "maccor_txt"
    got = df["current_ampere"].to_numpy()
    np.testing.assert_allclose(got[~rest], true[~rest], rtol=1e-12, atol=0)
    np.testing.assert_allclose(np.abs(got[rest]), np.abs(true[rest]), rtol=1e-12, atol=0)
    if want_rest is not None:
        np.testing.assert_allclose(got[rest], want_rest[rest], rtol=1e-12, atol=0)


@st.composite
def arbin_known(draw):
    """An Arbin CSV in either header dialect with random units for time, current and voltage."""
    n = draw(st.integers(2, 30))
    t = np.cumsum(draw(st.lists(st.integers(1, 600), min_size=n, max_size=n))).astype(float)
    cur = np.array(draw(st.lists(st.floats(-20, 20, allow_nan=False).map(lambda x: round(x, 4)), min_size=n,
                                 max_size=n)))
    volt = np.array(draw(st.lists(st.floats(2.5, 4.4, allow_nan=False).map(lambda x: round(x, 4)), min_size=n,
                                  max_size=n)))
    tu, tf = draw(st.sampled_from([("s", 1.0), ("min", 60.0), ("h", 3600.0)]))
    cu, cf = draw(st.sampled_from([("A", 1.0), ("mA", 1e-3), ("uA", 1e-6)]))
    vu, vf = draw(st.sampled_from([("V", 1.0), ("mV", 1e-3)]))
    spaced = draw(st.booleans())
    sep = " " if spaced else "_"
    un = (lambda u: f" ({u})") if spaced else (lambda u: f"({u})")
    header = [f"Data{sep}Point", f"Date{sep}Time", f"Test{sep}Time{un(tu)}", f"Cycle{sep}Index", f"Step{sep}Index",
              f"Current{un(cu)}", f"Voltage{un(vu)}"]
    t0 = 1.7e9
    import datetime as _dt
    lines = [",".join(header)]
    for i in range(n):
        stamp = _dt.datetime.fromtimestamp(t0 + t[i], tz=_dt.timezone.utc).strftime("%m/%d/%Y %H:%M:%S.000")
        lines.append(f"{i + 1},{stamp},{float(t[i] / tf)!r},1,1,{float(cur[i] / cf)!r},{float(volt[i] / vf)!r}")
    return ("\n".join(lines) + "\n").encode(), t, cur, volt, t0


@KNOWN
@given(case=arbin_known())
def test_arbin_units_recovered(fuzz_path, case):
    _check_arbin_known(fuzz_path, case)


@pytest.mark.slow
@SLOW
@given(case=arbin_known())
def test_arbin_units_recovered_slow(fuzz_path, case):
    _check_arbin_known(fuzz_path, case)


def _check_arbin_known(fuzz_path, case):
    data, t, cur, volt, t0 = case
    df, meta = check_read(_write(fuzz_path, data))
    assert meta.format == "arbin_csv"
    np.testing.assert_allclose(df["test_time_second"], t, rtol=1e-12)
    np.testing.assert_allclose(df["current_ampere"], cur, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(df["voltage_volt"], volt, rtol=1e-12)
    assert abs(meta.start_time_utc.timestamp() - t0) < 1e-3


def _can_read_res() -> bool:
    import importlib.util
    import shutil
    return importlib.util.find_spec("galvani") is not None and shutil.which("mdb-export") is not None


@needs_info
@pytest.mark.skipif(not _can_read_res(), reason="galvani / mdbtools not installed")
def test_cli_info_corrupt_res_is_one_line_error(tmp_path, capfd):
    from cyclerkit.cli import main
    p = _write(tmp_path / "corrupt.res", b"\x00\x01\x00\x00Standard Jet DB" + b"\x00" * 200)
    rc = main(["info", str(p)])
    err = capfd.readouterr().err
    assert_clean_cli_error(rc, err, p)
    assert not err.rstrip().endswith("failed:")


# ------------------------------------------------------------------ seeded mutations of real exports
#: Real exports from ../shared (a slice of the first lines of the large ones,
#: so the quick part stays quick): (path parts, lines kept).
REAL_BASES = {
    "arbin": (("real_exports", "arbin", "sample_data_arbin.csv"), None),
    "maccor": (("real_exports", "maccor", "PreDiag_000229_000229_truncated.034"), 250),
    "maccor_kit": (("real_exports", "maccor", "maccor_002.txt"), 150),
    "bitrode": (("real_pulse_data", "nissan_leaf_ornl_hppc", "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"), 300),
    "neware": (("real_exports", "neware", "nw_regular_export_ife_example.csv"), 300),
    "basytec": (("real_exports", "basytec", "sample_data_basytec.txt"), None),
    "biologic": (("real_exports", "biologic", "gcpl.issue_149.mpt"), None),
    "novonix": (("real_exports", "novonix", "sample_data_novonix.csv"), None),
}
CORE = ["test_time_second", "voltage_volt", "current_ampere"]


@functools.lru_cache(maxsize=None)
def _real_base(name: str) -> bytes:
    from conftest import shared_file
    parts, keep = REAL_BASES[name]
    data = shared_file(*parts).read_bytes()
    if keep is not None:
        data = b"\n".join(data.split(b"\n")[:keep]) + b"\n"
    return data


def _rows(df) -> Counter:
    return Counter(map(tuple, np.round(df[CORE].to_numpy(dtype="float64"), 9).tolist()))


def _header_end(data: bytes, df_rows: int) -> int:
    """Byte offset where the data rows start (the last ``df_rows`` non-empty lines)."""
    starts = [0] + [k + 1 for k, b in enumerate(data) if b == 0x0A]
    nonempty = [s for s, e in zip(starts, starts[1:] + [len(data)]) if data[s:e].strip()]
    return nonempty[-df_rows] if df_rows <= len(nonempty) else 0


def mutate_real(data: bytes, rng: np.random.Generator, body_start: int) -> tuple[bytes, int, bool]:
    """One seeded mutation: ``(bytes, data lines it may have touched, values
    must be exact)``; a mutation of the header / preamble may change anything."""
    op = rng.choice(["flip", "truncate", "encode", "drop_field", "split_row", "duplicate", "delete_line"])
    lines = data.split(b"\n")
    first_data_line = data[:body_start].count(b"\n")
    k = int(rng.integers(first_data_line, max(first_data_line + 1, len(lines) - 1)))
    if op == "encode":
        enc = rng.choice(["utf-16-le", "utf-16-be", "utf-16", "cp1252"])
        try:
            return data.decode("utf-8-sig").encode(str(enc)), 0, True
        except UnicodeError:
            return data, 0, True
    if op == "flip":
        pos = int(rng.integers(0, len(data)))
        out = bytearray(data)
        out[pos] ^= int(rng.integers(1, 256))
        return bytes(out), 2, pos >= body_start
    if op == "truncate":
        cut = int(rng.integers(body_start, len(data)))
        return data[:cut], 10 ** 9, True  # any number of rows after the cut may go
    if op == "drop_field":
        sep = b"\t" if lines[k].count(b"\t") > lines[k].count(b",") else b","
        f = lines[k].split(sep)
        if len(f) > 2:
            del f[int(rng.integers(0, len(f)))]
        lines[k] = sep.join(f)
        return b"\n".join(lines), 1, True
    if op == "split_row":
        cut = int(rng.integers(0, max(1, len(lines[k]))))
        lines[k:k + 1] = [lines[k][:cut], lines[k][cut:]]
        return b"\n".join(lines), 1, True
    if op == "duplicate":
        lines.insert(k, lines[k])
        return b"\n".join(lines), 1, True
    del lines[k]
    return b"\n".join(lines), 1, True


def check_real_mutation(path: Path, name: str, seed: int) -> None:
    base = _real_base(name)
    ref, _ = cyclerkit.read(_write(path.with_name(f"base_{name}{path.suffix}"), base))
    rng = np.random.default_rng(seed)
    data, touched, exact = mutate_real(base, rng, _header_end(base, len(ref)))
    got = check_read(_write(path, data))
    if got is None or not exact:
        return
    df, _ = got
    want, have = _rows(ref), _rows(df)
    new = sum((have - want).values())   # rows whose values the mutation changed
    lost = sum((want - have).values())  # rows the reader dropped
    assert new <= min(touched, 2), f"{name} seed {seed}: {new} rows with changed values"
    assert lost <= touched + (1 if touched < 10 ** 9 else 0), f"{name} seed {seed}: {lost} rows lost"


@pytest.mark.parametrize("name", sorted(REAL_BASES))
def test_real_exports_seeded_mutations(tmp_path, name):
    """Quick part: 12 seeded mutations of each real export (truncation, byte
    flips, re-encoding, a field lost, a row split, a row duplicated or deleted)."""
    ext = Path(REAL_BASES[name][0][-1]).suffix
    for seed in range(12):
        check_real_mutation(tmp_path / f"mutated{ext}", name, seed)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(REAL_BASES))
def test_real_exports_seeded_mutations_slow(tmp_path, name):
    ext = Path(REAL_BASES[name][0][-1]).suffix
    for seed in range(12, 400):
        check_real_mutation(tmp_path / f"mutated{ext}", name, seed)
