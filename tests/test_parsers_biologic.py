"""BioLogic EC-Lab / BT-Lab ASCII exports: every real file against its raw text."""
from __future__ import annotations

import datetime as dt
import shutil

import numpy as np
import pytest
from conftest import shared_file

from cyclerkit.errors import ParseError
from cyclerkit.parsers import detect, read
from cyclerkit.parsers.biologic import accumulate_resetting, read_biologic_mpt

UTC = dt.timezone.utc


def raw_table(path):
    """Header and rows of a BioLogic ASCII file, parsed with plain Python."""
    lines = path.read_bytes().decode("latin-1").splitlines()
    start = 0
    for ln in lines[:5]:
        if ln.startswith("Nb header lines"):
            start = int(ln.split(":")[1]) - 1
    header = lines[start].rstrip("\t").split("\t")
    rows = [ln.split("\t") for ln in lines[start + 1:] if ln.strip()]
    return header, rows


def col(header, rows, name, conv=float):
    k = header.index(name)
    return np.array([conv(r[k].replace(",", ".")) for r in rows])


# file, format, voltage header, current header, start (UTC, None = none in file), software, channel
FILES = [
    ("Sample_data_biologic_01_MB_CA1.txt", "biologic_mpt", "Ecell/V", "I/mA",
     dt.datetime(2024, 5, 13, 11, 19, 51, 602000, tzinfo=UTC), "BT-Lab v1.75", "A1"),
    ("Sample_data_biologic_no_header.mpt", "biologic_mpt_noheader", "Ecell/V", "I/mA", None, None, None),
    ("gcpl.issue_149.mpt", "biologic_mpt", "Ewe/V", "<I>/mA",
     dt.datetime(2024, 1, 10, 11, 2, 29, 886000, tzinfo=UTC), "EC-Lab v11.50", "1"),
    ("mb.issue_95.mpt", "biologic_mpt", "Ewe/V", "I/mA",
     dt.datetime(2022, 12, 8, 14, 36, 53, 355000, tzinfo=UTC), "EC-Lab v11.43", "1"),
    ("mb.old.mpt", "biologic_mpt", "Ewe/V", "I/mA",
     dt.datetime(2021, 8, 23, 11, 44, 40, 646000, tzinfo=UTC), "EC-Lab v11.36", "5"),
]


@pytest.mark.parametrize("name,fmt,vhdr,ihdr,start,software,channel", FILES)
def test_real_file_matches_raw(name, fmt, vhdr, ihdr, start, software, channel):
    path = shared_file("real_exports", "biologic", name)
    df, meta = read(path)
    header, rows = raw_table(path)
    t = col(header, rows, "time/s")
    v = col(header, rows, vhdr)
    i_a = col(header, rows, ihdr) / 1000.0
    assert meta.format == fmt
    assert len(df) == len(rows)
    for k in (0, -1):
        assert df["test_time_second"].iloc[k] == pytest.approx(t[k], rel=1e-12)
        assert df["voltage_volt"].iloc[k] == pytest.approx(v[k], rel=1e-7)
        assert df["current_ampere"].iloc[k] == pytest.approx(i_a[k], rel=1e-7, abs=1e-15)
    assert meta.units["current_ampere"] == "mA"
    assert meta.units["voltage_volt"] == "V"
    # step ids from Ns; the mean current of each Ns block keeps the raw sign
    ns = col(header, rows, "Ns", int)
    np.testing.assert_array_equal(df["step_id"].to_numpy(), ns)
    for s in np.unique(ns):
        assert df.loc[df["step_id"] == s, "current_ampere"].mean() == pytest.approx(i_a[ns == s].mean(),
                                                                                   rel=1e-9, abs=1e-15)
    assert meta.start_time_utc == start
    assert meta.software_version == software
    assert meta.channel == channel
    if start is not None:
        assert df["unix_time_second"].iloc[0] == pytest.approx(start.timestamp() + t[0], abs=1e-3)
    # never-resetting charge / discharge totals agree with the net charge (Q-Qo)
    # ((Q-Qo) also counts charge passed between the last recorded point of a step and the next
    # step: 0.1 % of the step charge in gcpl.issue_149.mpt, < 1e-12 relative in the others)
    net = df["net_capacity_ah"].to_numpy()
    bal = df["charging_capacity_ah"].to_numpy() - df["discharging_capacity_ah"].to_numpy()
    scale = max(np.abs(net).max(), 1e-12)
    assert np.abs(bal - (net - net[0])).max() <= 2e-3 * scale
    assert np.all(np.diff(df["charging_capacity_ah"].to_numpy()) >= -1e-12 * scale)


def test_discharge_is_negative_and_capacity_in_ah():
    path = shared_file("real_exports", "biologic", "Sample_data_biologic_01_MB_CA1.txt")
    df, meta = read_biologic_mpt(path)
    dch = df[df["step_id"] == 1]
    # 900 mA constant-current discharge of a 4.5 Ah cell (preamble 'Battery capacity')
    assert dch["current_ampere"].mean() == pytest.approx(-0.8999, abs=2e-4)
    assert meta.extra["capacity_Ah"] == pytest.approx(4.5)
    header, rows = raw_table(path)
    qd = col(header, rows, "Q discharge/mA.h")
    assert df["discharging_capacity_ah"].iloc[-1] == pytest.approx(qd[-1] / 1000.0, rel=1e-9)
    assert df["voltage_volt"].iloc[-1] < df["voltage_volt"].iloc[100]


def test_german_decimal_comma():
    path = shared_file("real_exports", "biologic", "gcpl.issue_149.mpt")
    df, meta = read(path)
    assert df["voltage_volt"].iloc[0] == pytest.approx(3.4228721)
    assert df["test_time_second"].iloc[0] == pytest.approx(30.15299923827115)
    chg = df[df["step_type"] == "CC_CHG"]["current_ampere"]
    dch = df[df["step_type"] == "CC_DCH"]["current_ampere"]
    assert chg.mean() == pytest.approx(2.9968e-5, rel=1e-3) and dch.mean() < 0
    assert meta.extra["encoding"] in ("cp1252", "latin-1")


def test_german_twin_reads_like_the_english_export(tmp_path):
    # what EC-Lab writes on a German Windows: decimal commas everywhere (preamble too) and
    # one preamble line more (cf. yadg's mb.issue_95.de.mpt, 94 vs 93 header lines)
    import re
    src = shared_file("real_exports", "biologic", "mb.issue_95.mpt")
    text = src.read_bytes().decode("latin-1")
    text = re.sub(r"(\d)\.(\d)", r"\1,\2", text)
    text = text.replace("Nb header lines : 93", "Nb header lines : 94")
    text = text.replace("Modulo Bat\r\n", "Modulo Bat\r\nSprache : Deutsch\r\n").replace(
        "Modulo Bat\n", "Modulo Bat\nSprache : Deutsch\n")
    de = tmp_path / "mb.de.mpt"
    de.write_bytes(text.encode("latin-1"))
    df_en, meta_en = read(src)
    df_de, meta_de = read(de)
    assert meta_de.extra["header_line"] == 94 and not meta_de.warnings
    assert list(df_de.columns) == list(df_en.columns)
    for c in ("test_time_second", "voltage_volt", "current_ampere", "net_capacity_ah", "charging_capacity_ah"):
        np.testing.assert_allclose(df_de[c], df_en[c], rtol=1e-12)
    assert meta_de.start_time_utc == meta_en.start_time_utc
    assert meta_de.extra["capacity_Ah"] == pytest.approx(1.3)


def test_oxred_agrees_with_current_sign():
    # the reason ox/red is a check, not the sign source (see module docstring)
    for name in ("mb.old.mpt", "mb.issue_95.mpt", "gcpl.issue_149.mpt"):
        _, meta = read(shared_file("real_exports", "biologic", name))
        assert meta.extra["oxred_agreement"] >= 0.99
        assert not any("ox/red" in w for w in meta.warnings)


def test_eis_rows():
    path = shared_file("real_exports", "biologic", "mb.old.mpt")
    df, _ = read(path)
    header, rows = raw_table(path)
    f = col(header, rows, "freq/Hz")
    mim = col(header, rows, "-Im(Z)/Ohm")
    re_z = col(header, rows, "Re(Z)/Ohm")
    eis = f > 0
    assert eis.sum() == 560
    assert (df["step_type"] == "EIS").sum() == eis.sum()
    np.testing.assert_allclose(df["frequency_hertz"].to_numpy()[eis], f[eis])
    np.testing.assert_allclose(df["real_impedance_ohm"].to_numpy()[eis], re_z[eis])
    # BDF stores Im(Z): the export's -Im(Z) negated (capacitive arc -> Im(Z) < 0)
    np.testing.assert_allclose(df["imaginary_impedance_ohm"].to_numpy()[eis], -mim[eis])
    assert np.isnan(df["frequency_hertz"].to_numpy()[~eis]).all()


def test_timestamps_in_time_column_and_time_zone():
    path = shared_file("real_exports", "biologic", "Sample_data_biologic_timestamped.txt")
    df, meta = read(path)
    header, rows = raw_table(path)
    stamps = [dt.datetime.strptime(r[header.index("time/s")], "%m/%d/%Y %H:%M:%S.%f") for r in rows]
    assert meta.format == "biologic_mpt"
    assert len(df) == len(rows)
    assert df["test_time_second"].iloc[0] == 0.0
    assert df["test_time_second"].iloc[-1] == pytest.approx((stamps[-1] - stamps[0]).total_seconds(), abs=1e-6)
    assert df["unix_time_second"].iloc[0] == pytest.approx(stamps[0].replace(tzinfo=UTC).timestamp(), abs=1e-3)
    df_b, meta_b = read(path, tz="Europe/Berlin")  # CET in November: UTC+1
    assert df_b["unix_time_second"].iloc[0] == pytest.approx(df["unix_time_second"].iloc[0] - 3600, abs=1e-3)
    assert meta_b.timezone == "Europe/Berlin"
    assert df["current_ampere"].iloc[1] == pytest.approx(0.44993811)


def test_timestamps_with_decimal_comma(tmp_path):
    import re
    src = shared_file("real_exports", "biologic", "Sample_data_biologic_timestamped.txt")
    text = re.sub(r"(\d)\.(\d)", r"\1,\2", src.read_text(encoding="utf-8"))
    de = tmp_path / "de.txt"
    de.write_text(text, encoding="utf-8")
    df_en, _ = read(src)
    df_de, meta = read(de)
    np.testing.assert_allclose(df_de["unix_time_second"], df_en["unix_time_second"])
    np.testing.assert_allclose(df_de["current_ampere"], df_en["current_ampere"])
    assert meta.start_time_utc == dt.datetime(2024, 11, 20, 11, 38, 41, 707000, tzinfo=UTC)


@pytest.mark.parametrize("name,fmt", [(f[0], f[1]) for f in FILES] + [
    ("Sample_data_biologic_timestamped.txt", "biologic_mpt")])
def test_detected_from_content(name, fmt, tmp_path):
    src = shared_file("real_exports", "biologic", name)
    dst = tmp_path / "data.txt"
    shutil.copy(src, dst)
    assert detect(dst) == fmt
    df, meta = read(dst)
    assert meta.format == fmt and len(df) > 0


def test_wrong_nb_header_lines_warns(tmp_path):
    src = shared_file("real_exports", "biologic", "mb.issue_95.mpt")
    lines = src.read_bytes().split(b"\n")
    lines.insert(3, b"an extra comment line")
    dst = tmp_path / "x.mpt"
    dst.write_bytes(b"\n".join(lines))
    df, meta = read(dst)
    assert len(df) == 33
    assert any("Nb header lines : 93" in w for w in meta.warnings)


def test_missing_current_column_is_a_clear_error(tmp_path):
    p = tmp_path / "x.mpt"
    p.write_text("EC-Lab ASCII FILE\nNb header lines : 3\n\nmode\ttime/s\tEwe/V\tQ charge/mA.h\t\n"
                 "1\t0.0\t3.1\t0\n1\t1.0\t3.2\t0\n")
    with pytest.raises(ParseError):
        read(p)


def test_accumulate_resetting_hand_case():
    # two half cycles of 3 and 2 units with a reset between them, float noise kept
    q = np.array([0.0, 1.0, 2.0, 3.0, 0.5, 2.0, 2.0 - 1e-12])
    out = accumulate_resetting(q)
    np.testing.assert_allclose(out, [0, 1, 2, 3, 3.5, 5.0, 5.0 - 1e-12])


def _three_electrode(tmp_path, with_ecell):
    cols = ["mode", "ox/red", "Ns", "time/s", "Ewe/V", "Ece/V"] + (["Ecell/V"] if with_ecell else []) + ["I/mA"]
    rows = [[1, 1, 1, t, 3.9 + 0.01 * t, -0.1 - 0.001 * t] + ([4.0 + 0.011 * t] if with_ecell else []) + [100.0]
            for t in range(5)]
    text = "\t".join(cols) + "\t\n" + "\n".join("\t".join(f"{x:.6E}" if isinstance(x, float) else str(x) for x in r)
                                                  for r in rows) + "\n"
    p = tmp_path / "three.mpt"
    p.write_text("EC-Lab ASCII FILE\nNb header lines : 4\n\n" + text)
    return p


def test_three_electrode_cell_voltage(tmp_path):
    # Ecell wins over Ewe where both are there; otherwise Ewe - Ece is the cell voltage
    df, _ = read(_three_electrode(tmp_path, with_ecell=True))
    np.testing.assert_allclose(df["voltage_volt"], 4.0 + 0.011 * np.arange(5))
    df, meta = read(_three_electrode(tmp_path, with_ecell=False))
    np.testing.assert_allclose(df["voltage_volt"], (3.9 + 0.01 * np.arange(5)) - (-0.1 - 0.001 * np.arange(5)))
    assert any("Ece" in c for c in meta.conversions)
    np.testing.assert_allclose(df["current_ampere"], 0.1)


def test_semicolon_auto_export_without_preamble(tmp_path):
    src = shared_file("real_exports", "biologic", "mb.issue_95.mpt")
    lines = src.read_bytes().decode("latin-1").split("\n")
    p = tmp_path / "auto.csv"
    p.write_text("\n".join(lines[92:]).replace("\t", ";"), encoding="utf-8")
    df, meta = read(p)
    df_en, _ = read(src)
    assert meta.format == "biologic_mpt_noheader"
    np.testing.assert_array_equal(df["voltage_volt"], df_en["voltage_volt"])
    np.testing.assert_array_equal(df["current_ampere"], df_en["current_ampere"])
