"""Arbin CSV and Bitrode CSV readers against the real exports.

The raw files are read independently with plain Python (split lines and
fields) and compared row by row with :func:`cyclerkit.read`: detected format,
row count, first / last rows, a step's mean current with its sign (current
> 0 charges; Bitrode's ``Mode`` decides), units, UTC start time.
"""
from __future__ import annotations

import datetime as dt
import functools
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import cyclerkit
from conftest import shared_file

ARBIN = ("real_exports", "arbin", "sample_data_arbin.csv")
NISSAN = ("real_pulse_data", "nissan_leaf_ornl_hppc")
BITRODE_FILES = ("NissanLeaf-cell-Cycling-10C-24C-40C.csv", "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv",
                 "NissanLeaf-cell-Low-Current-HPPC-40C-1.csv")


def raw_csv(path: Path) -> tuple[list[str], list[list[str]]]:
    """Header and data rows of a comma-separated file (BOM and CR stripped)."""
    text = path.read_bytes().decode("utf-8-sig")
    lines = [ln.rstrip("\r") for ln in text.split("\n") if ln.strip()]
    header = [h.strip() for h in lines[0].split(",")]
    return header, [ln.split(",") for ln in lines[1:]]


def column(header: list[str], rows: list[list[str]], name: str) -> list[str]:
    k = header.index(name)
    return [r[k].strip() for r in rows]


def floats(header, rows, name) -> np.ndarray:
    return np.array([float(x) if x else np.nan for x in column(header, rows, name)])


@functools.lru_cache(maxsize=None)
def read_cached(*parts: str):
    return cyclerkit.read(shared_file(*parts))


# ============================================================================ Arbin
def test_arbin_format_rows_first_last():
    path = shared_file(*ARBIN)
    header, rows = raw_csv(path)
    df, meta = read_cached(*ARBIN)
    assert meta.format == "arbin_csv"
    assert len(df) == len(rows) == 13
    first = [float(rows[0][header.index(c)]) for c in ("Test Time (s)", "Voltage (V)", "Current (A)")]
    last = [float(rows[-1][header.index(c)]) for c in ("Test Time (s)", "Voltage (V)", "Current (A)")]
    assert first == [30.0005, 3.534595, 0.0] and last == [301.214, 3.599601, 2.650138]  # the file, by hand
    cols = ["test_time_second", "voltage_volt", "current_ampere"]
    np.testing.assert_array_equal(df[cols].iloc[0].to_numpy(float), first)
    np.testing.assert_array_equal(df[cols].iloc[-1].to_numpy(float), last)


def test_arbin_every_column_matches_raw():
    path = shared_file(*ARBIN)
    h, rows = raw_csv(path)
    df, meta = read_cached(*ARBIN)
    pairs = {
        "test_time_second": "Test Time (s)", "step_time_second": "Step Time (s)", "voltage_volt": "Voltage (V)",
        "current_ampere": "Current (A)", "power_watt": "Power (W)",
        "schedule_charging_capacity_ah": "Charge Capacity (Ah)",
        "schedule_discharging_capacity_ah": "Discharge Capacity (Ah)",
        "schedule_charging_energy_wh": "Charge Energy (Wh)", "temperature_t1_celsius": "Aux_Temperature_1 (C)",
    }
    for target, src in pairs.items():
        np.testing.assert_array_equal(df[target].to_numpy(), floats(h, rows, src), err_msg=target)
        assert meta.column_map[target] == src
    np.testing.assert_array_equal(df["step_id"], floats(h, rows, "Step Index").astype(int))
    np.testing.assert_array_equal(df["cycle_count"], floats(h, rows, "Cycle Index").astype(int))
    np.testing.assert_array_equal(df["record_index"], floats(h, rows, "Data Point").astype(int))
    # the ACR column is empty in every row: all NaN, not zeros
    assert df["ac_internal_resistance_ohm"].isna().all()


def test_arbin_step_mean_current_is_positive_on_charge():
    path = shared_file(*ARBIN)
    h, rows = raw_csv(path)
    df, _ = read_cached(*ARBIN)
    step = column(h, rows, "Step Index")
    cur = floats(h, rows, "Current (A)")
    want = cur[[s == "3" for s in step]].mean()
    assert want == pytest.approx((2.647604 + 2.650138) / 2)
    got = df.loc[df["step_id"] == 3, "current_ampere"]
    assert len(got) == 2 and got.mean() == pytest.approx(want, rel=1e-12) and got.mean() > 0
    assert df["step_count"].tolist() == [1] * 10 + [2, 3, 3]


def test_arbin_start_time_and_unix_time():
    """``Date Time`` has a stray tab before each value; start = first stamp - first test time, in UTC."""
    path = shared_file(*ARBIN)
    h, rows = raw_csv(path)
    df, meta = read_cached(*ARBIN)
    stamps = [dt.datetime.strptime(s.strip(), "%m/%d/%Y %H:%M:%S.%f").replace(tzinfo=dt.timezone.utc)
              for s in column(h, rows, "Date Time")]
    t0 = stamps[0] - dt.timedelta(seconds=30.0005)
    assert meta.start_time_utc is not None
    assert abs((meta.start_time_utc - t0).total_seconds()) < 1e-3
    np.testing.assert_allclose(df["unix_time_second"], [s.timestamp() for s in stamps], atol=0.01)
    df_b, meta_b = cyclerkit.read(path, tz="Europe/Berlin")  # CEST, UTC+2 in September
    assert abs((meta_b.start_time_utc - (t0 - dt.timedelta(hours=2))).total_seconds()) < 1e-3
    assert meta_b.timezone == "Europe/Berlin"


def _rewrite(src: Path, dst: Path, header_map: dict[str, str], scale: dict[str, float]) -> Path:
    h, rows = raw_csv(src)
    idx = {h.index(k): v for k, v in scale.items()}
    out = [",".join(header_map.get(x, x) for x in h)]
    for r in rows:
        r = list(r)
        for k, f in idx.items():
            if r[k].strip():
                r[k] = repr(float(r[k]) * f)
        out.append(",".join(r))
    dst.write_text("\n".join(out) + "\n", encoding="utf-8")
    return dst


def test_arbin_milliamp_and_milliamp_hour_headers(tmp_path):
    src = shared_file(*ARBIN)
    p = _rewrite(src, tmp_path / "ma.csv",
                 {"Current (A)": "Current (mA)", "Charge Capacity (Ah)": "Charge Capacity (mAh)"},
                 {"Current (A)": 1000.0, "Charge Capacity (Ah)": 1000.0})
    df, meta = cyclerkit.read(p)
    ref, _ = read_cached(*ARBIN)
    np.testing.assert_allclose(df["current_ampere"], ref["current_ampere"], rtol=1e-12)
    np.testing.assert_allclose(df["schedule_charging_capacity_ah"], ref["schedule_charging_capacity_ah"], rtol=1e-12)
    assert meta.units["current_ampere"] == "mA"
    assert any("mA" in c for c in meta.conversions)


def test_arbin_underscore_dialect_and_minutes(tmp_path):
    """MITS Pro 7 headers ``Test_Time(min)`` / ``Current(A)``; minutes converted to seconds."""
    src = shared_file(*ARBIN)
    hm = {"Data Point": "Data_Point", "Date Time": "Date_Time", "Test Time (s)": "Test_Time(min)",
          "Step Time (s)": "Step_Time(s)", "Cycle Index": "Cycle_Index", "Step Index": "Step_Index",
          "Current (A)": "Current(A)", "Voltage (V)": "Voltage(V)"}
    p = _rewrite(src, tmp_path / "mits7.csv", hm, {"Test Time (s)": 1 / 60})
    df, meta = cyclerkit.read(p)
    ref, _ = read_cached(*ARBIN)
    assert meta.format == "arbin_csv"
    np.testing.assert_allclose(df["test_time_second"], ref["test_time_second"], rtol=1e-12)
    np.testing.assert_array_equal(df["current_ampere"], ref["current_ampere"])


def test_arbin_detection_by_content(tmp_path):
    p = tmp_path / "export_from_lab"
    shutil.copyfile(shared_file(*ARBIN), p)
    assert cyclerkit.parsers.detect(p) == "arbin_csv"
    df, _ = cyclerkit.read(p)
    pd.testing.assert_frame_equal(df, read_cached(*ARBIN)[0])


# ============================================================================ Bitrode
@pytest.mark.parametrize("name", BITRODE_FILES)
def test_bitrode_every_row_matches_raw(name):
    path = shared_file(*NISSAN, name)
    h, rows = raw_csv(path)
    df, meta = read_cached(*NISSAN, name)
    assert meta.format == "bitrode_csv"
    assert len(df) == len(rows)
    mode = np.array(column(h, rows, "Mode"))
    cur = floats(h, rows, "Current(A)")
    np.testing.assert_array_equal(df["test_time_second"], floats(h, rows, "Time(s)"))
    np.testing.assert_array_equal(df["voltage_volt"], floats(h, rows, "Voltage(V)"))
    np.testing.assert_array_equal(df["step_time_second"], floats(h, rows, "StepTime(s)"))
    np.testing.assert_array_equal(df["step_net_capacity_ah"], floats(h, rows, "Capacity(Ah)"))
    np.testing.assert_array_equal(df["step_id"], floats(h, rows, "Step").astype(int))
    got = df["current_ampere"].to_numpy()
    np.testing.assert_array_equal(np.abs(got), np.abs(cur))
    assert np.all(got[(mode == "CHRG") & (cur != 0)] > 0)
    assert np.all(got[(mode == "DCHG") & (cur != 0)] < 0)
    np.testing.assert_array_equal(got[mode == "REST"], cur[mode == "REST"])
    # first / last rows, by hand from the files
    first, last = {
        "NissanLeaf-cell-Cycling-10C-24C-40C.csv": ((1.0, 4.183, 2.17), (1238588.7, 3.83, -2.17)),
        "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv": ((1.0, 3.327, 10.0), (58968.2, 3.0, -10.0)),
        "NissanLeaf-cell-Low-Current-HPPC-40C-1.csv": ((1.0, 3.255, 0.01), (63001.9, 3.0, -10.0)),
    }[name]
    cols = ["test_time_second", "voltage_volt", "current_ampere"]
    np.testing.assert_array_equal(df[cols].iloc[0].to_numpy(float), first)
    np.testing.assert_array_equal(df[cols].iloc[-1].to_numpy(float), last)
    # no wall clock in these files: no invented start time
    assert meta.start_time_utc is None and "unix_time_second" not in df.columns


@pytest.mark.parametrize("name", BITRODE_FILES)
def test_bitrode_step_mean_currents(name):
    """Mean current of every (contiguous) step execution equals the raw one, sign from Mode."""
    path = shared_file(*NISSAN, name)
    h, rows = raw_csv(path)
    df, _ = read_cached(*NISSAN, name)
    step = column(h, rows, "Step")
    mode = column(h, rows, "Mode")
    cur = floats(h, rows, "Current(A)")
    blocks = []
    start = 0
    for k in range(1, len(step) + 1):
        if k == len(step) or step[k] != step[start]:
            blocks.append((start, k))
            start = k
    assert df["step_count"].max() == len(blocks)
    means = df.groupby("step_count", sort=True)["current_ampere"].mean().to_numpy()
    n_dch = 0
    for j, (a, b) in enumerate(blocks):
        assert means[j] == pytest.approx(cur[a:b].mean(), abs=1e-12)
        if set(mode[a:b]) == {"DCHG"}:
            assert means[j] < 0
            n_dch += 1
        if set(mode[a:b]) == {"CHRG"}:
            assert means[j] > 0
    assert n_dch >= 1


def test_bitrode_unsigned_current_gets_sign_from_mode(tmp_path):
    """A Bitrode file written with current magnitudes: DCHG rows still come out negative."""
    src = shared_file(*NISSAN, "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv")
    text = src.read_text(encoding="utf-8").split("\n")
    h = text[0].split(",")
    k = h.index("Current(A)")
    out = [text[0]]
    for ln in text[1:]:
        f = ln.split(",")
        if len(f) > k:
            f[k] = f[k].lstrip("-")
        out.append(",".join(f))
    p = tmp_path / "unsigned.csv"
    p.write_text("\n".join(out), encoding="utf-8")
    df, meta = cyclerkit.read(p)
    ref, _ = read_cached(*NISSAN, "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv")
    np.testing.assert_array_equal(df["current_ampere"], ref["current_ampere"])
    assert "Mode" in meta.source_current_sign


@pytest.mark.parametrize("name", BITRODE_FILES[:2])
def test_bitrode_detection_by_content(name, tmp_path):
    p = tmp_path / "data.txt"
    shutil.copyfile(shared_file(*NISSAN, name), p)
    assert cyclerkit.parsers.detect(p) == "bitrode_csv"
    df, _ = cyclerkit.read(p)
    pd.testing.assert_frame_equal(df, read_cached(*NISSAN, name)[0])


def test_arbin_minimal_column_export_is_detected(tmp_path):
    p = tmp_path / "minimal.csv"
    p.write_text("Data Point,Date Time,Test Time (s),Step Index,Current (A),Voltage (V)\n"
                 "1,09/20/2024 08:32:34.558,1.0,1,0.5,3.7\n2,09/20/2024 08:32:35.558,2.0,1,-0.5,3.71\n")
    df, meta = cyclerkit.read(p)
    assert meta.format == "arbin_csv"
    np.testing.assert_array_equal(df["current_ampere"], [0.5, -0.5])


def _arbin_with_stamps(path: Path, stamps: list[str], times: list[float]) -> Path:
    lines = ["Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V)"]
    lines += [f"{i},{s},{t},{t},1,1,0.5,3.7" for i, (s, t) in enumerate(zip(stamps, times), 1)]
    path.write_text("\n".join(lines) + "\n")
    return path


def test_naive_wall_clock_across_dst_fall_back(tmp_path):
    """Berlin 2024-10-27: 02:30 happens twice; the test time says which is which."""
    p = _arbin_with_stamps(tmp_path / "dst.csv", ["10/27/2024 01:30:00.000", "10/27/2024 02:30:00.000",
                                                  "10/27/2024 02:30:00.000", "10/27/2024 03:30:00.000"],
                           [0.0, 3600.0, 7200.0, 10800.0])
    df, meta = cyclerkit.read(p, tz="Europe/Berlin")
    t0 = dt.datetime(2024, 10, 26, 23, 30, tzinfo=dt.timezone.utc)  # 01:30 CEST
    assert meta.start_time_utc == t0
    np.testing.assert_allclose(df["unix_time_second"], t0.timestamp() + np.array([0, 3600, 7200, 10800.0]))


def test_naive_wall_clock_starting_in_ambiguous_hour(tmp_path):
    p = _arbin_with_stamps(tmp_path / "amb.csv", ["10/27/2024 02:30:00.000", "10/27/2024 02:30:10.000",
                                                  "10/27/2024 02:30:20.000"], [0.0, 10.0, 20.0])
    df, meta = cyclerkit.read(p, tz="Europe/Berlin")
    # either reading (02:30 CEST = 00:30 UTC, or 02:30 CET = 01:30 UTC) is defensible; no time at all is not
    assert meta.start_time_utc in (dt.datetime(2024, 10, 27, 0, 30, tzinfo=dt.timezone.utc),
                                   dt.datetime(2024, 10, 27, 1, 30, tzinfo=dt.timezone.utc))
    assert np.isfinite(df["unix_time_second"]).all()
    assert not any("nan" in w for w in meta.warnings)


@pytest.mark.parametrize("unit,values,celsius", [("C", [25.5, 30.0], [25.5, 30.0]), ("\u00b0C", [25.5, 30.0], [25.5, 30.0]),
                                                 ("F", [77.0, 212.0], [25.0, 100.0]),
                                                 ("K", [298.15, 373.15], [25.0, 100.0])])
def test_arbin_temperature_units(tmp_path, unit, values, celsius):
    p = tmp_path / "temp.csv"
    p.write_bytes(("Data Point,Date Time,Test Time (s),Step Time (s),Cycle Index,Step Index,Current (A),Voltage (V),"
                   f"Aux_Temperature_1 ({unit})\n"
                   f"1,09/20/2024 08:32:34.558,1,1,1,1,0.5,3.7,{values[0]}\n"
                   f"2,09/20/2024 08:32:35.558,2,2,1,1,0.5,3.7,{values[1]}\n").encode("cp1252"))
    df, meta = cyclerkit.read(p)
    np.testing.assert_allclose(df["temperature_t1_celsius"], celsius, atol=1e-9)


def test_arbin_hours_microamps_millivolts(tmp_path):
    p = tmp_path / "units.csv"
    p.write_text("Data Point,Date Time,Test Time (h),Step Time (s),Cycle Index,Step Index,Current (uA),Voltage (mV)\n"
                 "1,09/20/2024 08:32:34.558,0.5,1,1,1,-500,3700\n2,09/20/2024 09:32:34.558,1.5,2,1,1,250,3650\n")
    df, meta = cyclerkit.read(p)
    np.testing.assert_allclose(df["test_time_second"], [1800.0, 5400.0])
    np.testing.assert_allclose(df["current_ampere"], [-5e-4, 2.5e-4])
    np.testing.assert_allclose(df["voltage_volt"], [3.7, 3.65])
    assert meta.start_time_utc == dt.datetime(2024, 9, 20, 8, 2, 34, 558000, tzinfo=dt.timezone.utc)
