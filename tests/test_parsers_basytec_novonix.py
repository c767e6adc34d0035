"""BaSyTec and Novonix exports: every real file against its raw text."""
from __future__ import annotations

import datetime as dt
import shutil

import numpy as np
import pytest
from conftest import shared_file

from cyclerkit.errors import UnknownFormatError
from cyclerkit.parsers import detect, read
from cyclerkit.parsers.basytec import read_basytec_txt
from cyclerkit.parsers.novonix import read_novonix_csv

UTC = dt.timezone.utc


# --- BaSyTec ---------------------------------------------------------------------------------------

def raw_basytec(path):
    lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("~Time["))
    header = lines[k][1:].split("\t")
    rows = [dict(zip(header, ln.split("\t"))) for ln in lines[k + 1:] if ln.strip()]
    return header, rows


def test_basytec_matches_raw():
    path = shared_file("real_exports", "basytec", "sample_data_basytec.txt")
    df, meta = read(path)
    _, rows = raw_basytec(path)
    assert meta.format == "basytec_txt"
    assert len(df) == len(rows) == 74
    for k in (0, -1):
        assert df["test_time_second"].iloc[k] == pytest.approx(float(rows[k]["Time[s]"]))
        assert df["voltage_volt"].iloc[k] == pytest.approx(float(rows[k]["U[V]"]))
        assert df["current_ampere"].iloc[k] == pytest.approx(float(rows[k]["I[A]"]))
        assert df["net_capacity_ah"].iloc[k] == pytest.approx(float(rows[k]["Ah[Ah]"]))
    np.testing.assert_array_equal(df["step_id"], [int(r["Line"]) for r in rows])
    np.testing.assert_array_equal(df["cycle_count"], [int(r["Cyc-Count"]) for r in rows])
    charge = np.array([r["Command"] == "Charge" for r in rows])
    i_raw = np.array([float(r["I[A]"]) for r in rows])
    assert df.loc[charge, "current_ampere"].mean() == pytest.approx(i_raw[charge].mean())
    assert i_raw[charge].mean() > 0.4  # a charge: positive in BDF
    assert set(df.loc[charge, "step_type"].astype(str)) == {"CHG"}
    assert set(df.loc[~charge, "step_type"].astype(str)) == {"REST"}
    assert df["temperature_t1_celsius"].iloc[0] == pytest.approx(25.47953)
    assert meta.units["current_ampere"] == "A" and meta.units["voltage_volt"] == "V"
    # '~Start of Test: 19.06.2023 17:56:53' is day first
    assert meta.start_time_utc == dt.datetime(2023, 6, 19, 17, 56, 53, tzinfo=UTC)
    np.testing.assert_allclose(df["unix_time_second"] - df["test_time_second"], meta.start_time_utc.timestamp())
    assert meta.cell_id == "cell"
    assert meta.channel == "1814 CH14 XCTS_40"
    assert meta.extra["procedure"] == "plan.pln"


def test_basytec_time_zone_and_detection(tmp_path):
    src = shared_file("real_exports", "basytec", "sample_data_basytec.txt")
    dst = tmp_path / "data.txt"
    shutil.copy(src, dst)
    assert detect(dst) == "basytec_txt"
    _, meta = read_basytec_txt(dst, tz="Europe/Berlin")  # CEST in June: UTC+2
    assert meta.start_time_utc == dt.datetime(2023, 6, 19, 15, 56, 53, tzinfo=UTC)


def test_basytec_discharge_sign_from_command(tmp_path):
    # a discharge exported as a magnitude: 'Command' decides the sign
    src = shared_file("real_exports", "basytec", "sample_data_basytec.txt")
    text = src.read_text(encoding="utf-8", errors="replace").replace("\tCharge\t", "\tDischarge\t")
    dst = tmp_path / "data.txt"
    dst.write_text(text, encoding="utf-8")
    df, meta = read(dst)
    dch = df["step_type"].astype(str) == "DCH"
    assert dch.sum() == 12
    assert (df.loc[dch, "current_ampere"] < 0).all()
    assert "Command" in meta.source_current_sign


# --- Novonix ---------------------------------------------------------------------------------------

def raw_novonix(path):
    lines = path.read_text(encoding="utf-8").splitlines()
    k = lines.index("[Data]") + 1
    body = [ln[1:-1] if ln.startswith('"') and ln.endswith('"') else ln for ln in lines[k:] if ln.strip()]
    header = body[0].split(",")
    return header, [dict(zip(header, ln.split(","))) for ln in body[1:]]


NOVONIX = [
    ("sample_data_novonix.csv", "%Y-%m-%d %H:%M:%S", dt.datetime(2025, 7, 19, 15, 26, 20, tzinfo=UTC),
     "Novonix UHPC 2.13.0", 5.0),
    ("test_Nova_Form-CH01-01_short.csv", "%Y-%m-%d %I:%M:%S %p", dt.datetime(2022, 4, 11, 10, 58, 7, tzinfo=UTC),
     "Novonix HPC 2.2.1.6", 0.24),
]


@pytest.mark.parametrize("name,fmt,start,software,capacity", NOVONIX)
def test_novonix_matches_raw(name, fmt, start, software, capacity):
    path = shared_file("real_exports", "novonix", name)
    df, meta = read(path)
    _, rows = raw_novonix(path)
    assert meta.format == "novonix_csv"
    assert len(df) == len(rows)
    for k in (0, -1):
        # hours -> seconds
        assert df["test_time_second"].iloc[k] == pytest.approx(float(rows[k]["Run Time (h)"]) * 3600)
        assert df["voltage_volt"].iloc[k] == pytest.approx(float(rows[k]["Potential (V)"]))
        assert df["current_ampere"].iloc[k] == pytest.approx(float(rows[k]["Current (A)"]))
    assert meta.units["test_time_second"] == "h"
    stamps = [dt.datetime.strptime(r["Date and Time"], fmt) for r in (rows[0], rows[-1])]
    assert meta.start_time_utc == start == stamps[0].replace(tzinfo=UTC)
    assert df["unix_time_second"].iloc[-1] == pytest.approx(stamps[1].replace(tzinfo=UTC).timestamp(), abs=2.0)
    assert meta.software_version == software
    assert meta.extra["capacity_Ah"] == capacity
    assert meta.channel == "01"
    np.testing.assert_array_equal(df["step_id"], [int(r["Step Number"]) for r in rows])
    codes = np.array([int(r["Step Type"]) for r in rows])
    canon = {0: "REST", 1: "CC_CHG", 7: "CCCV_CHG", 8: "CV_CHG"}
    assert list(df["step_type"].astype(str)) == [canon[c] for c in codes]
    i_raw = np.array([float(r["Current (A)"]) for r in rows])
    chg = np.isin(codes, (1, 7, 8))
    assert df.loc[chg, "current_ampere"].mean() == pytest.approx(i_raw[chg].mean()) and i_raw[chg].mean() > 0
    # unsigned 'Capacity (Ah)' of the charge -> charging_capacity_ah; agrees with coulomb counting
    q_raw = float(rows[-1]["Capacity (Ah)"])
    assert df["charging_capacity_ah"].iloc[-1] == pytest.approx(q_raw, rel=1e-6)
    assert df["discharging_capacity_ah"].iloc[-1] == 0.0
    t = df["test_time_second"].to_numpy()
    i = df["current_ampere"].to_numpy()
    q_cc = float(np.sum(np.diff(t) * i[1:])) / 3600
    assert q_cc == pytest.approx(q_raw, rel=2e-3)


def test_novonix_hpc_step_means():
    path = shared_file("real_exports", "novonix", "test_Nova_Form-CH01-01_short.csv")
    df, _ = read_novonix_csv(path)
    # 20 C/xx CC charge of a 0.24 Ah cell: 12 mA
    cc = df[df["step_id"] == 3]
    assert cc["current_ampere"].mean() == pytest.approx(0.011996, abs=2e-6)
    rest = df[df["step_type"].astype(str) == "REST"]
    assert len(rest) == 118 and (rest["current_ampere"] == 0).all()


@pytest.mark.parametrize("name", [n[0] for n in NOVONIX])
def test_novonix_detected_from_content(name, tmp_path):
    src = shared_file("real_exports", "novonix", name)
    dst = tmp_path / "data.txt"
    shutil.copy(src, dst)
    assert detect(dst) == "novonix_csv"


def test_novonix_discharge_sign_from_step_type(tmp_path):
    # a CC discharge (code 2) written as a magnitude gets a negative current
    src = shared_file("real_exports", "novonix", "sample_data_novonix.csv")
    lines = src.read_text(encoding="utf-8").splitlines()
    k = lines.index("[Data]") + 2
    lines[k:] = [ln.replace(",1,7,", ",1,2,", 1) for ln in lines[k:]]
    dst = tmp_path / "data.csv"
    dst.write_text("\n".join(lines) + "\n", encoding="utf-8")
    df, _ = read(dst)
    loaded = df["current_ampere"].abs() > 0.1
    assert (df.loc[loaded, "current_ampere"] < 0).all()
    assert set(df["step_type"].astype(str)) == {"CC_DCH"}
    assert df["discharging_capacity_ah"].iloc[-1] == pytest.approx(1.70652976, rel=1e-6)


def test_novonix_metadata_sidecar_is_not_a_time_series(tmp_path):
    src = shared_file("real_exports", "novonix", "test_Nova_Form-CH01-01_short_metadata.csv")
    with pytest.raises(UnknownFormatError, match="not a known cycler export"):
        read(src)
    dst = tmp_path / "data.csv"
    shutil.copy(src, dst)
    with pytest.raises(UnknownFormatError):
        detect(dst)
