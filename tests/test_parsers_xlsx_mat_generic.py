"""Arbin XLSX, Arbin DB dump, MATLAB structs, the generic column map and
Parquet round trips, checked against the raw sources."""
from __future__ import annotations

import datetime as dt
import glob

import numpy as np
import pandas as pd
import pytest

import cyclerkit
from cyclerkit.errors import ConfigError, ParseError
from conftest import SHARED, shared_file

ARBIN_XLSX = ("real_exports", "arbin", "bs542_004_gr_li_50ua_50mv_1v_191020_Channel_11.xlsx")


def test_arbin_xlsx_against_raw_cells():
    import python_calamine as pc
    path = shared_file(*ARBIN_XLSX)
    df, meta = cyclerkit.read(path)
    rows = pc.CalamineWorkbook.from_path(str(path)).get_sheet_by_name("Channel_11_1").to_python()
    header, body = rows[0], [r for r in rows[1:] if r and r[0] != ""]
    assert meta.format == "arbin_xlsx" and meta.channel == "11"
    assert meta.software_version == "PV7.0 Build: 180508USB"
    assert len(df) == len(body) == 4526
    it, iv, ii, istep = (header.index(c) for c in ("Test_Time(s)", "Voltage(V)", "Current(A)", "Step_Index"))
    for k in (0, 1000, -1):
        assert df["test_time_second"].iloc[k] == pytest.approx(body[k][it])
        assert df["voltage_volt"].iloc[k] == pytest.approx(body[k][iv])
        assert df["current_ampere"].iloc[k] == pytest.approx(body[k][ii])
        assert df["step_id"].iloc[k] == int(body[k][istep])
    # Date_Time is an Excel date: the first row is 2020-10-19 11:31:46.582 (read in UTC by default)
    t0 = dt.datetime(2020, 10, 19, 11, 31, 46, 582000, tzinfo=dt.timezone.utc).timestamp()
    assert df["unix_time_second"].iloc[0] == pytest.approx(t0, abs=1e-3)
    # a graphite/Li half cell: lithiation (voltage falling) is a discharge, i.e. negative current
    falling = df[df["voltage_volt"].diff() < -1e-4]
    assert (falling["current_ampere"] <= 0).mean() > 0.95


def test_arbin_xlsx_channels_not_merged(tmp_path):
    openpyxl = pytest.importorskip("openpyxl")
    wb = openpyxl.Workbook()
    wb.remove(wb.active)
    for ch, amps in ((3, 0.5), (7, -0.25)):
        ws = wb.create_sheet(f"Channel_{ch}_1")
        ws.append(["Data_Point", "Test_Time(s)", "Step_Index", "Current(A)", "Voltage(V)"])
        for k in range(5):
            ws.append([k + 1, float(k), 1, amps, 3.7])
    p = tmp_path / "two_channels.xlsx"
    wb.save(p)
    with pytest.raises(ParseError, match="2 channels"):
        cyclerkit.read(p)
    df, meta = cyclerkit.read(p, sheet="7")
    assert meta.channel == "7" and (df["current_ampere"] == -0.25).all()


def test_arbin_db_dump_units_assumed(tmp_path):
    p = tmp_path / "dump.csv"
    epoch0 = 1.5e9
    lines = ["Data_Point,Test_Time,Step_Time,DateTime,Step_Index,Cycle_Index,Current,Voltage,Charge_Capacity"]
    for k in range(6):
        cur = 0.0 if k < 3 else -1.2
        lines.append(f"{k + 1},{k * 10.0},{k * 10.0},{epoch0 + k * 10},{1 if k < 3 else 2},1,{cur},{3.6 - 0.01 * k},0")
    p.write_text("\n".join(lines) + "\n")
    df, meta = cyclerkit.read(p)
    assert meta.format == "arbin_db_csv"
    assert df["unix_time_second"].iloc[-1] == pytest.approx(epoch0 + 50)
    assert df["current_ampere"].iloc[-1] == -1.2
    assert any("assumed" in c for c in meta.conversions)
    assert list(df["step_count"]) == [1, 1, 1, 2, 2, 2]


def _panasonic(temp: str) -> str:
    if SHARED is None:
        pytest.skip("../shared/data not available")
    hits = glob.glob(str(SHARED / "data" / "real_pulse_data" / "panasonic_18650pf_kollmeyer_hppc" / "**" /
                         f"*{temp}*HPPC*.mat"), recursive=True)
    if not hits:
        pytest.skip("Panasonic files not available")
    return hits[0]


@pytest.mark.parametrize("temp", ["25degC", "n20degC"])
def test_panasonic_mat_against_loadmat(temp):
    import scipy.io as sio
    path = _panasonic(temp)
    raw = sio.loadmat(path, simplify_cells=True)["meas"]
    df, meta = cyclerkit.read(path)
    assert meta.format == "matlab" and len(df) == len(raw["Time"])
    np.testing.assert_allclose(df["test_time_second"], raw["Time"])
    np.testing.assert_allclose(df["voltage_volt"], raw["Voltage"])
    np.testing.assert_allclose(df["current_ampere"], raw["Current"])  # Digatron: discharge negative already
    np.testing.assert_allclose(df["surface_temperature_celsius"], raw["Battery_Temp_degC"])
    assert (df["current_ampere"] < -1).any()
    first = pd.to_datetime(raw["TimeStamp"][0], format="%m/%d/%Y %I:%M:%S %p")
    assert meta.start_time_utc.replace(tzinfo=None) == pytest.approx(first.to_pydatetime(), abs=dt.timedelta(seconds=1))


def test_lgm50_mat_records():
    path = shared_file("real_pulse_data", "lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat")
    with pytest.raises(ParseError, match="--record"):
        cyclerkit.read(path)
    df, meta = cyclerkit.read(path, record="T25/Cell1")
    assert len(meta.extra["records"]) == 9  # SoC1..SoC9 joined
    assert df["test_time_second"].is_monotonic_increasing
    assert df["current_ampere"].min() == pytest.approx(-7.5, abs=0.05)  # 1.5C discharge pulses
    one, _ = cyclerkit.read(path, record="T25/SoC5/Cell1")
    assert len(one) < len(df)


def test_generic_map_units_and_sign(tmp_path):
    p = tmp_path / "lab.txt"
    p.write_text("t_h;U;I_mA;T\n0;3.70;0;25\n0.5;3.65;-500;26\n1.0;3.60;-500;27\n")
    df, meta = cyclerkit.read(p, column_map="time=t_h:h,voltage=U,current=I_mA:mA,temperature=T")
    np.testing.assert_allclose(df["test_time_second"], [0, 1800, 3600])
    np.testing.assert_allclose(df["current_ampere"], [0, -0.5, -0.5])
    df2, _ = cyclerkit.read(p, column_map={"time": "t_h:h", "voltage": "U", "current": "-I_mA:mA"})
    np.testing.assert_allclose(df2["current_ampere"], [0, 0.5, 0.5])  # source positive on discharge
    with pytest.raises(ConfigError, match="voltage"):
        cyclerkit.read(p, column_map="time=t_h,current=I_mA")


def test_generic_toml_map_on_xlsx(tmp_path):
    path = shared_file("real_pulse_data", "samsung_inr21700_30t_pybop", "multipulse_hppc.xlsx")
    m = tmp_path / "map.toml"
    m.write_text('[columns]\ntime = "Time"\ncurrent = "-Current"\nvoltage = "Voltage"\n'
                 '[options]\nsheet = "Sheet1"\n')
    df, meta = cyclerkit.read(path, column_map=str(m))
    assert meta.format == "generic_xlsx" and len(df) == 1194
    # PyBOP's sheet is discharge-positive: 3 A and 6 A discharge pulses become negative
    assert df["current_ampere"].min() == pytest.approx(-6.0, abs=0.1)


def test_parquet_keeps_metadata(tmp_path):
    from cyclerkit.parsers.writers import write_parquet
    path = shared_file("real_exports", "maccor", "maccor_002.txt")
    df, meta = cyclerkit.read(path)
    out = tmp_path / "m.parquet"
    write_parquet(df, meta, out)
    df2, meta2 = cyclerkit.read(out)
    pd.testing.assert_frame_equal(df, df2)
    assert meta2.warnings == meta.warnings and meta2.start_time_utc == meta.start_time_utc
    assert meta2.format == "maccor_txt"
