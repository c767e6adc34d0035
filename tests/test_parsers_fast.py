"""The speed work of issue 13 changes how a record is computed, never what it holds.

* the polars fast path (forced on small files: ``FAST_MIN_BYTES = 0``) gives the
  record pyarrow's reader gives, bit for bit, for the Arbin and Neware layouts
  (Maccor's last column is text, the DPt Time stamps: pyarrow reads it, by
  design), and declines a body with a short row, which the safe path then
  reports with its line;
* the column work shared out to threads gives the record made in place;
* the voltage response counted in a worker thread (and completed after the rest
  of the record) gives the same metadata, warnings in the same order, as the
  count made in place;
* the NaN-aware median that avoids importing ``numpy.ma`` is ``np.median``.
"""
from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from cyclerkit.parsers import _body, _fast, _sign, _threads, read, read_table, writers
from cyclerkit.parsers._sanity import median

WRITERS = {"arbin": (writers.write_arbin_csv, "csv"), "maccor": (writers.write_maccor_txt, "txt"),
           "neware": (writers.write_neware_csv, "csv")}


def _frame(n: int = 3000, seed: int = 3) -> pd.DataFrame:
    """Pulse/rest record: steps of 100 rows alternating rest, discharge, rest, charge."""
    rng = np.random.default_rng(seed)
    t = np.arange(n, dtype="float64")
    step = (np.arange(n) // 100) % 4
    current = np.select([step == 1, step == 3], [-2.5, 1.5], 0.0)
    voltage = 3.7 + 0.05 * np.sin(t / 500.0) + current * 0.02 + rng.normal(0, 2e-4, n)
    return pd.DataFrame({"test_time_second": t, "voltage_volt": voltage, "current_ampere": current,
                         "step_id": step + 1, "cycle_count": np.arange(n) // 400 + 1})


def _read_both(path, monkeypatch):
    """``(fast frame, fast table, safe frame, safe table, fast path used)``."""
    used = []
    real = _fast.read_fast

    def spy(*a, **k):
        t = real(*a, **k)
        used.append(t is not None)
        return t
    monkeypatch.setattr(_fast, "FAST_MIN_BYTES", 0)
    monkeypatch.setattr(_body, "read_fast", spy)
    fast = read(path) + read_table(path)
    monkeypatch.setattr(_body, "read_fast", lambda *a, **k: None)
    safe = read(path) + read_table(path)
    return fast, safe, any(used)


def _same_frames(a: pd.DataFrame, b: pd.DataFrame) -> None:
    assert list(a.columns) == list(b.columns)
    for c in a.columns:
        assert str(a[c].dtype) == str(b[c].dtype), c
        if str(a[c].dtype) == "category":
            assert list(a[c].cat.categories) == list(b[c].cat.categories)
            np.testing.assert_array_equal(a[c].cat.codes, b[c].cat.codes)
        elif a[c].dtype.kind == "f":
            np.testing.assert_array_equal(a[c].to_numpy().view(np.uint64), b[c].to_numpy().view(np.uint64))
        else:
            np.testing.assert_array_equal(a[c].to_numpy(), b[c].to_numpy())


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_fast_path_gives_the_safe_paths_record(kind, tmp_path, monkeypatch):
    write, ext = WRITERS[kind]
    src = tmp_path / f"run.{ext}"
    write(_frame(), src)
    (df_f, meta_f, tab_f, tmeta_f), (df_s, meta_s, tab_s, tmeta_s), used = _read_both(src, monkeypatch)
    assert used == (kind != "maccor"), "the fast path declined a clean export (or took Maccor's)"
    _same_frames(df_f, df_s)
    assert meta_f.to_dict() == meta_s.to_dict() and tmeta_f.to_dict() == tmeta_s.to_dict()
    assert tab_f.schema == tab_s.schema
    _same_frames(tab_f.to_pandas(), tab_s.to_pandas())
    # and the values are the written ones (Neware writes 4 decimals)
    np.testing.assert_allclose(df_f["voltage_volt"], _frame()["voltage_volt"], rtol=0, atol=5.1e-5)


@pytest.mark.parametrize("kind", sorted(WRITERS))
def test_fast_path_declines_a_short_row_and_the_safe_path_names_its_line(kind, tmp_path, monkeypatch):
    write, ext = WRITERS[kind]
    src = tmp_path / f"run.{ext}"
    write(_frame(), src)
    lines = src.read_bytes().split(b"\n")
    sep = b"\t" if kind == "maccor" else b","
    k = len(lines) // 2
    lines[k] = sep.join(lines[k].split(sep)[:-1])  # the last field lost
    src.write_bytes(b"\n".join(lines))
    (df_f, meta_f, _, _), (df_s, meta_s, _, _), used = _read_both(src, monkeypatch)
    assert not used
    assert len(df_f) == len(_frame()) - 1
    assert any(f"line {k + 1}:" in w and "fields" in w for w in meta_f.warnings), meta_f.warnings
    assert meta_f.to_dict() == meta_s.to_dict()


def test_threaded_voltage_response_gives_the_same_metadata(tmp_path, monkeypatch):
    """A Maccor export whose signed current contradicts the voltage (the warning
    the deferred check inserts) and whose voltage leaves the cell window (a
    warning made after it): same warnings, same order, same evidence."""
    df = _frame()
    df["voltage_volt"] = 3.7 - df["current_ampere"] * 0.02  # voltage falls on "charge"
    df.loc[2000, "voltage_volt"] = 11.0
    src = tmp_path / "run.txt"
    writers.write_maccor_txt(df, src, signed=True)
    monkeypatch.setattr(_threads, "THREAD_MIN_ROWS", 0)
    threaded = [read(src)[1], read_table(src)[1]]
    monkeypatch.setattr(_threads, "THREAD_MIN_ROWS", 10**12)
    inline = [read(src)[1], read_table(src)[1]]
    for a, b in zip(threaded, inline):
        assert a.to_dict() == b.to_dict()
        assert list(a.extra["current_sign"]) == list(b.extra["current_sign"])
    warnings = threaded[0].warnings
    assert any("contradicts the voltage response" in w for w in warnings), warnings
    assert any("outside 0-10 V" in w for w in warnings), warnings


@pytest.mark.parametrize("kind", sorted(WRITERS))
@pytest.mark.parametrize("fast", [True, False])
def test_column_work_in_threads_gives_the_same_record(kind, fast, tmp_path, monkeypatch):
    """Columns taken out of the reader, Neware's two durations, the sign count:
    on threads (forced on a small file) or in place, the same frame and metadata."""
    write, ext = WRITERS[kind]
    src = tmp_path / f"run.{ext}"
    write(_frame(), src)
    monkeypatch.setattr(_fast, "FAST_MIN_BYTES", 0 if fast else 10**15)
    monkeypatch.setattr(_threads, "THREAD_MIN_ROWS", 0)
    df_t, meta_t = read(src)
    monkeypatch.setattr(_threads, "THREAD_MIN_ROWS", 10**12)
    df_i, meta_i = read(src)
    _same_frames(df_t, df_i)
    assert meta_t.to_dict() == meta_i.to_dict()


def test_run_all_keeps_order_and_raises_the_first_error():
    assert _threads.run_all([lambda k=k: k * k for k in range(5)]) == [0, 1, 4, 9, 16]

    def boom(msg):
        raise ValueError(msg)
    with pytest.raises(ValueError, match="second"):
        _threads.run_all([lambda: 1, lambda: boom("second"), lambda: boom("third")])


def test_flipped_evidence_is_the_count_of_the_negated_current():
    rng = np.random.default_rng(5)
    i = np.repeat(rng.choice([-2.0, 0.0, 1.5, 3.0], 400), 25) + rng.normal(0, 1e-3, 10000)
    v = 3.6 + 0.03 * i + rng.normal(0, 3e-4, 10000)
    v[::997] = np.nan
    ev, ev_neg = _sign.voltage_response(v, i), _sign.voltage_response(v, -i)
    assert ev.flipped() == ev_neg and ev.agree + ev.against > 10


@pytest.mark.parametrize("n", [1, 2, 3, 10, 11, 1000, 1001])
def test_median_is_numpys(n):
    rng = np.random.default_rng(n)
    for scale in (1e-6, 1.0, 1e6):
        x = np.round(rng.normal(size=n) * scale, 3)  # ties included
        assert np.float64(median(x)).tobytes() == np.float64(np.median(x)).tobytes()
    x = rng.normal(size=n)
    x[n // 2] = np.nan
    assert np.isnan(median(x)) and np.isnan(np.median(x))
