"""The bundled sample data parse to the values in the raw files (runs
without ../shared)."""
from __future__ import annotations

import numpy as np
import pytest

import cyclerkit
from conftest import SAMPLE_DATA

NISSAN = SAMPLE_DATA / "nissan_leaf" / "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv"
EXPORTS = SAMPLE_DATA / "exports"


def _rows(path, sep=","):
    lines = [ln for ln in path.read_text(encoding="latin-1").splitlines() if ln.strip()]
    return [ln.split(sep) for ln in lines]


def test_nissan_bitrode_against_raw():
    df, meta = cyclerkit.read(NISSAN)
    raw = _rows(NISSAN)
    header, body = raw[0], raw[1:]
    assert meta.format == "bitrode_csv"
    assert len(df) == len(body)
    it, iv, ii, im = (header.index(c) for c in ("Time(s)", "Voltage(V)", "Current(A)", "Mode"))
    for k in (0, len(body) // 2, -1):
        assert df["test_time_second"].iloc[k] == pytest.approx(float(body[k][it]))
        assert df["voltage_volt"].iloc[k] == pytest.approx(float(body[k][iv]))
        assert df["current_ampere"].iloc[k] == pytest.approx(float(body[k][ii]))
    dchg = np.array([r[im] == "DCHG" for r in body])
    assert (df["current_ampere"].to_numpy()[dchg] < 0).all()
    # the 30 s pulse is -30 A (discharge): step 6 in the Bitrode program
    pulse = df[(df["step_id"] == 6)]
    assert pulse["current_ampere"].mean() == pytest.approx(-30.0, abs=0.05)


@pytest.mark.parametrize("name,fmt,rows", [
    ("sample_data_arbin.csv", "arbin_csv", 13),
    ("maccor_example.001", "maccor_txt", 8),
    ("maccor_example.002", "maccor_txt", 8),
    ("maccor_test_file_4267-66-6519.041", "maccor_txt", 74),
    ("sample_data_maccor.csv", "maccor_csv", 15),
    ("sample_data_basytec.txt", "basytec_txt", 74),
    ("sample_data_novonix.csv", "novonix_csv", 207),
    ("Sample_data_biologic_timestamped.txt", "biologic_mpt", 8),
    ("sample.bdf.csv", "bdf_csv", 3),
])
def test_bundled_exports_detected_and_counted(name, fmt, rows):
    df, meta = cyclerkit.read(EXPORTS / name)
    assert meta.format == fmt
    assert len(df) == rows
    assert {"test_time_second", "voltage_volt", "current_ampere"} <= set(df.columns)
    assert np.isfinite(df["voltage_volt"]).all()


def test_maccor_minutes_and_time_only_dates():
    df1, m1 = cyclerkit.read(EXPORTS / "maccor_example.001")
    df2, m2 = cyclerkit.read(EXPORTS / "maccor_example.002")
    # 'Test (Min)' 0.1667 min -> 10 s
    assert df1["test_time_second"].iloc[1] == pytest.approx(0.1667 * 60)
    # .002 has only times of day; the date comes from 'Date of Test: 04/01/2016'
    assert m2.start_time_utc.isoformat().startswith("2016-04-01T16:05:31")
    assert m1.start_time_utc.isoformat().startswith("2016-03-31T16:05:31")


def test_parquet_cache_round_trip(tmp_path):
    df, meta = cyclerkit.read(NISSAN, cache=tmp_path)
    files = list(tmp_path.glob("*.parquet"))
    assert len(files) == 1
    df2, meta2 = cyclerkit.read(NISSAN, cache=tmp_path)
    assert meta2.extra["cache"] == str(files[0])
    assert df2.equals(df)
    assert meta2.format == meta.format and meta2.source_current_sign == meta.source_current_sign
