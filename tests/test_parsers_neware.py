"""Neware exports: the real hierarchical 'regular' export against its raw
text, and synthetic flat CSV / XLSX record sheets with known values."""
from __future__ import annotations

import datetime as dt
import shutil

import numpy as np
import pandas as pd
import pytest
from conftest import shared_file

from cyclerkit.parsers import detect, read
from cyclerkit.parsers._record import SourceColumn, build_record
from cyclerkit.parsers.neware import NEWARE_RECORD, canonical_step_type, read_neware_csv
from cyclerkit.schema import RecordMetadata

UTC = dt.timezone.utc


def hms(s: str) -> float:
    h, m, sec = s.split(":")
    return int(h) * 3600 + int(m) * 60 + float(sec)


def raw_regular(path):
    """Record rows of the 3-level export with the step / cycle they belong to."""
    lines = path.read_text(encoding="latin-1").splitlines()
    rec_hdr = lines[2].split(",")[2:]
    n_cycle = len(lines[0].split(","))
    rows, cycle, step = [], None, None
    for ln in lines[3:]:
        f = ln.split(",")
        if ln.startswith(",,"):
            rows.append(dict(zip(rec_hdr, f[2:]), cycle=cycle, step_index=step[0], step_number=step[1],
                             step_type=step[2]))
        elif ln.startswith(","):
            step = (int(f[1]), int(f[2]), f[3])
        elif ln.strip():
            cycle = int(f[0])
            if len(f) > n_cycle:
                step = (int(f[n_cycle]), int(f[n_cycle + 1]), f[n_cycle + 2])
    return rows


def test_regular_export_matches_raw():
    path = shared_file("real_exports", "neware", "nw_regular_export_ife_example.csv")
    df, meta = read(path)
    raw = raw_regular(path)
    assert meta.format == "neware_regular_csv"
    assert len(df) == len(raw) == 9295
    for k in (0, -1):
        assert df["test_time_second"].iloc[k] == pytest.approx(hms(raw[k]["Total Time"]))
        assert df["step_time_second"].iloc[k] == pytest.approx(hms(raw[k]["Time"]))
        assert df["voltage_volt"].iloc[k] == pytest.approx(float(raw[k]["Voltage(V)"]))
        assert df["current_ampere"].iloc[k] == pytest.approx(float(raw[k]["Current(A)"]))
    # 'Total Time' runs past 24 h (27:55:43) as a plain HH:MM:SS string
    assert df["test_time_second"].iloc[-1] == 27 * 3600 + 55 * 60 + 43
    np.testing.assert_array_equal(df["step_id"], [r["step_index"] for r in raw])
    np.testing.assert_array_equal(df["cycle_count"], [r["cycle"] for r in raw])
    # step_count reproduces Neware's running 'Step Number'
    np.testing.assert_array_equal(df["step_count"], [r["step_number"] for r in raw])
    np.testing.assert_array_equal(df["record_index"], [int(r["DataPoint"]) for r in raw])
    types = {"Rest": "REST", "CC Chg": "CC_CHG", "CC DChg": "CC_DCH"}
    assert list(df["step_type"].astype(str)) == [types[r["step_type"]] for r in raw]
    # a discharge step's mean current: negative, equal to the raw mean
    cur = np.array([float(r["Current(A)"]) for r in raw])
    sel = np.array([r["step_number"] == 4 for r in raw])
    assert raw[int(np.flatnonzero(sel)[0])]["step_type"] == "CC DChg"
    assert df.loc[sel, "current_ampere"].mean() == pytest.approx(cur[sel].mean())
    assert cur[sel].mean() < -0.4
    assert meta.start_time_utc == dt.datetime(2026, 3, 6, 12, 37, 25, tzinfo=UTC)
    # the wall clock runs 5 s slow of 'Total Time' over 28 h (Neware clock drift): within the
    # engine's tolerance, Unix time is the first 'Date' plus the test time
    assert df["unix_time_second"].iloc[-1] == pytest.approx(
        dt.datetime(2026, 3, 7, 16, 33, 3, tzinfo=UTC).timestamp(), abs=12.0)
    np.testing.assert_allclose(df["unix_time_second"] - df["test_time_second"], meta.start_time_utc.timestamp())
    assert meta.units["current_ampere"] == "A"
    assert "consistent with state column" in meta.source_current_sign


def test_regular_export_detected_from_content(tmp_path):
    src = shared_file("real_exports", "neware", "nw_regular_export_ife_example.csv")
    dst = tmp_path / "data.txt"
    shutil.copy(src, dst)
    assert detect(dst) == "neware_regular_csv"
    df, meta = read_neware_csv(dst)
    assert len(df) == 9295


# --- flat record export (synthetic, known values) -------------------------------------------------

START = dt.datetime(2024, 3, 1, 8, 0, 0)

#: (cycle, step index, step number, step type, step seconds, current mA, voltage V)
STEPS = [
    (1, 1, 1, "Rest", 20, 0.0, 3.60),
    (1, 2, 2, "CC DChg", 30, -1000.0, 3.50),
    (1, 3, 3, "CCCV Chg", 30, 500.0, 3.70),
    (2, 2, 4, "CC_DChg", 471400, -200.0, 3.40),  # a long step: test time passes 130 h
    (2, 4, 5, "CV DChg", 20, -50.0, 3.00),
]


def flat_rows(signed: bool = True):
    rows, total, dp = [], 0, 0
    for cyc, sidx, snum, stype, dur, i_ma, v in STEPS:
        for k, t_step in enumerate((0, dur // 2, dur)):
            dp += 1
            cap_mah = abs(i_ma) * t_step / 3600
            cur = i_ma if signed else abs(i_ma)
            date = START + dt.timedelta(seconds=total + t_step)
            rows.append([dp, cyc, sidx, snum, stype, f"{t_step // 3600:02d}:{t_step // 60 % 60:02d}:{t_step % 60:02d}",
                         "{:02d}:{:02d}:{:02d}".format((total + t_step) // 3600, (total + t_step) // 60 % 60,
                                                       (total + t_step) % 60),
                         f"{cur:.3f}", f"{v - 0.001 * k:.4f}", f"{cap_mah:.4f}", f"{cap_mah * v / 1000:.6f}",
                         date.strftime("%Y-%m-%d %H:%M:%S"), f"{cur * v / 1000:.4f}", "25.5"])
        total += dur
    return rows


HEADER = ["DataPoint", "Cycle Index", "Step Index", "Step Number", "Step Type", "Time", "Total Time", "Current(mA)",
          "Voltage(V)", "Capacity(mAh)", "Energy(Wh)", "Date", "Power(W)", "T1(℃)"]


def write_flat(path, signed=True):
    lines = [",".join(HEADER)] + [",".join(str(x) for x in r) for r in flat_rows(signed)]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.mark.parametrize("signed", [True, False])
def test_flat_csv_known_values(tmp_path, signed):
    path = write_flat(tmp_path / "export.txt", signed)
    df, meta = read(path)
    assert meta.format == "neware_csv"
    assert len(df) == 15
    exp_i = np.repeat([s[5] / 1000 for s in STEPS], 3)
    np.testing.assert_allclose(df["current_ampere"], exp_i)  # mA -> A, discharge negative either way
    np.testing.assert_allclose(df["voltage_volt"].iloc[[0, 14]], [3.60, 2.998])
    assert meta.units["current_ampere"] == "mA"
    # Total Time 'HHH:MM:SS' with hours > 24
    assert df["test_time_second"].iloc[-1] == sum(s[4] for s in STEPS)
    assert df["test_time_second"].iloc[-1] / 3600 > 130
    assert df["step_time_second"].iloc[4] == 15
    np.testing.assert_array_equal(df["step_id"], np.repeat([s[1] for s in STEPS], 3))
    np.testing.assert_array_equal(df["step_count"], np.repeat([s[2] for s in STEPS], 3))
    np.testing.assert_array_equal(df["cycle_count"], np.repeat([s[0] for s in STEPS], 3))
    assert list(df["step_type"].astype(str)[::3]) == ["REST", "CC_DCH", "CCCV_CHG", "CC_DCH", "CV_DCH"]
    # mAh -> Ah, per-step unsigned capacity: 1 A for 30 s = 8.333 mAh
    assert df["step_cumulative_capacity_ah"].iloc[5] == pytest.approx(1.0 * 30 / 3600, rel=1e-3)
    assert df["temperature_t1_celsius"].iloc[0] == 25.5
    assert meta.start_time_utc == START.replace(tzinfo=UTC)
    if signed:
        assert "consistent with state column" in meta.source_current_sign
    else:
        assert "state decides" in meta.source_current_sign


def test_flat_csv_time_zone_and_detection(tmp_path):
    path = write_flat(tmp_path / "data.txt")
    assert detect(path) == "neware_csv"
    df_utc, _ = read(path)
    df_ny, meta = read(path, tz="America/New_York")  # EST in March before DST: UTC-5
    assert df_ny["unix_time_second"].iloc[0] - df_utc["unix_time_second"].iloc[0] == pytest.approx(5 * 3600)
    assert meta.timezone == "America/New_York"


def test_canonical_step_types():
    got = canonical_step_type(np.array(["Rest", "CC Chg", "CC DChg", "CCCV Chg", "CCCV DChg", "CV Chg", "CV DChg",
                                        "CC_DChg", "CC_Chg", "CP DChg", "Pulse", None], dtype=object))
    assert list(got) == ["REST", "CC_CHG", "CC_DCH", "CCCV_CHG", "CCCV_DCH", "CV_CHG", "CV_DCH", "CC_DCH", "CC_CHG",
                         "DCH", "OTHER", "OTHER"]


# --- XLSX record sheet -------------------------------------------------------------------------------

def write_xlsx(path):
    openpyxl = pytest.importorskip("openpyxl")
    wb = openpyxl.Workbook()
    wb.active.title = "test"
    wb.active.append(["Neware test info"])
    ws = wb.create_sheet("record")
    ws.append(HEADER)
    for r in flat_rows(signed=False):
        ws.append([r[0], r[1], r[2], r[3], r[4], r[5], r[6], float(r[7]), float(r[8]), float(r[9]), float(r[10]),
                   r[11], float(r[12]), float(r[13])])
    wb.save(path)
    return path


def apply_record_layout(path):
    """What an Excel reader does with NEWARE_RECORD: match the sheet's header
    row, hand the columns to the layout's fixup and to build_record."""
    import openpyxl
    ws = openpyxl.load_workbook(path, read_only=True)["record"]
    values = list(ws.values)
    header = [str(h) for h in values[0]]
    body = values[1:]
    mapping = NEWARE_RECORD.match_header(header)
    cols = {}
    for target, (idx, unit, spec) in mapping.items():
        raw = [r[idx] for r in body]
        arr = (np.array(raw, dtype="float64") if spec.kind in ("float", "int")
               else np.array([None if x is None else str(x) for x in raw], dtype=object))
        cols[target] = SourceColumn(arr, header[idx], unit, spec)
    meta = RecordMetadata(source_path=str(path), format=NEWARE_RECORD.name)
    NEWARE_RECORD.fixup(cols, meta)
    return build_record(cols, NEWARE_RECORD, meta, first_line=2), meta


def test_record_layout_serves_xlsx_record_sheet(tmp_path):
    path = write_xlsx(tmp_path / "book.xlsx")
    df, meta = apply_record_layout(path)
    exp_i = np.repeat([s[5] / 1000 for s in STEPS], 3)
    np.testing.assert_allclose(df["current_ampere"], exp_i)  # unsigned in the sheet, Step Type decides
    assert df["test_time_second"].iloc[-1] == sum(s[4] for s in STEPS)
    assert list(df["step_type"].astype(str)[::3]) == ["REST", "CC_DCH", "CCCV_CHG", "CC_DCH", "CV_DCH"]
    assert meta.start_time_utc == START.replace(tzinfo=UTC)


def test_xlsx_through_read(tmp_path):
    pytest.importorskip("cyclerkit.parsers.excel", reason="Excel reader not available yet")
    path = write_xlsx(tmp_path / "book.xlsx")
    df, meta = read(path)
    np.testing.assert_allclose(df["current_ampere"], np.repeat([s[5] / 1000 for s in STEPS], 3))
    assert "neware" in meta.format
    assert isinstance(df, pd.DataFrame)


def test_xlsx_through_read_canonical_step_types(tmp_path):
    pytest.importorskip("cyclerkit.parsers.excel", reason="Excel reader not available yet")
    df, _ = read(write_xlsx(tmp_path / "book.xlsx"))
    assert list(df["step_type"].astype(str)[::3]) == ["REST", "CC_DCH", "CCCV_CHG", "CC_DCH", "CV_DCH"]


def test_regular_export_with_a_broken_record_row_joins_on_datapoint(tmp_path):
    src = shared_file("real_exports", "neware", "nw_regular_export_ife_example.csv")
    lines = src.read_text(encoding="latin-1").splitlines()[:500]
    bad = next(k for k, ln in enumerate(lines) if ln.startswith(",,20,"))
    lines[bad] = ",,20,00:00:02"  # too few fields: the reader drops this row
    dst = tmp_path / "data.csv"
    dst.write_text("\n".join(lines) + "\n", encoding="latin-1")
    df, meta = read(dst)
    raw = {int(r["DataPoint"]): r for r in raw_regular(dst) if r["DataPoint"] != "20"}
    assert 20 not in set(df["record_index"])
    assert len(df) == len(raw)
    assert any("line" in w and "dropped" in w for w in meta.warnings)
    for _, row in df.iloc[[0, 15, 16, 17, -1]].iterrows():
        r = raw[int(row["record_index"])]
        assert row["step_id"] == r["step_index"] and row["cycle_count"] == r["cycle"]


def test_regular_export_names_lines_that_are_neither_records_nor_cycle_or_step_rows(tmp_path):
    src = shared_file("real_exports", "neware", "nw_regular_export_ife_example.csv")
    _, meta0 = read(src)
    assert not any("neither record rows" in w for w in meta0.warnings)   # the real file has none
    lines = src.read_text(encoding="latin-1").splitlines()[:500]
    clean = tmp_path / "clean.csv"
    clean.write_text("\n".join(lines) + "\n", encoding="latin-1")
    lines[100:100] = ["\x01garbage,,", "3.7;abc"]                       # file lines 101 and 102
    dst = tmp_path / "data.csv"
    dst.write_text("\n".join(lines) + "\n", encoding="latin-1")
    df, meta = read(dst)
    raw = raw_regular(clean)
    assert len(df) == len(raw)
    np.testing.assert_array_equal(df["voltage_volt"], [float(r["Voltage(V)"]) for r in raw])
    hit = [w for w in meta.warnings if "neither record rows" in w]
    assert hit and "2 line(s)" in hit[0] and "line 101, 102" in hit[0], meta.warnings


def test_step_number_kept_as_step_count_in_a_one_step_loop(tmp_path):
    rows = [",".join(HEADER)]
    for k, (sidx, snum) in enumerate([(1, 1), (2, 2), (2, 2), (2, 3), (2, 3)]):
        rows.append(f"{k + 1},1,{sidx},{snum},CC DChg,00:00:0{k},00:00:0{k},-100,3.5,0,0,"
                    f"2024-03-01 08:00:0{k},0,25")
    p = tmp_path / "loop.csv"
    p.write_text("\n".join(rows) + "\n", encoding="utf-8")
    df, _ = read(p)
    np.testing.assert_array_equal(df["step_count"], [1, 2, 2, 3, 3])
