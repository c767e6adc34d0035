"""The long tail of real export layouts (issue 13), each against a file.

Real files from ``../shared`` where one exists (Bitrode without its header
line: the ORNL Nissan Leaf HPPC file with the header removed; plain
Time/Current/Voltage sheets: the PyBOP Samsung 21700 excerpts; many-record
MATLAB: the LG M50 pulse file).  Otherwise the file is written here in the
vendor's exact layout, and each writer says where the layout facts come from
(other readers' docs and test files, read - not copied).  Every value read
is compared with the values written / the raw text.
"""
from __future__ import annotations

import csv
import datetime as dt
import io

import numpy as np
import pytest
from conftest import shared_file

import cyclerkit
from cyclerkit.errors import ParseError
from cyclerkit.parsers import detect, iter_records, list_records, read

UTC = dt.timezone.utc


def cell_trace(n: int = 60, seed: int = 0):
    """Rest, charge, rest, discharge, rest (1 s steps) of a cell with R0 =
    20 mOhm and a voltage that drifts with the charge: ``(t, I, V, state)``
    with I positive on charge."""
    rng = np.random.default_rng(seed)
    seg = n // 5
    i = np.r_[np.zeros(seg), np.full(seg, 2.0), np.zeros(seg), np.full(seg, -2.0), np.zeros(n - 4 * seg)]
    q = np.cumsum(i) / 3600.0
    v = 3.6 + 0.5 * q + 0.02 * i + rng.normal(0, 1e-5, n)
    state = np.where(i > 0, "C", np.where(i < 0, "D", "R"))
    return np.arange(n, dtype=float), i, v, state


# =================================================================== Bitrode without header line
NISSAN = ("real_pulse_data", "nissan_leaf_ornl_hppc", "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv")


@pytest.fixture(scope="module")
def nissan_reference():
    return read(shared_file(*NISSAN))


@pytest.mark.parametrize("fmt", [None, "bitrode_csv"])
def test_bitrode_without_header_line(tmp_path, nissan_reference, fmt):
    """ORNL saved some Bitrode tests without the column row: the content
    (field count, monotone time, integer step, 0-10 V, REST/CHRG/DCHG) says
    Bitrode; read by detection and with --format bitrode_csv alike."""
    src = shared_file(*NISSAN)
    lines = src.read_bytes().split(b"\n")
    dst = tmp_path / "no_header.csv"
    dst.write_bytes(b"\n".join(lines[1:]))
    ref, _ = nissan_reference
    df, meta = read(dst, format=fmt)
    assert meta.format == "bitrode_csv"
    assert len(df) == len(ref) == 13248
    for c in ("test_time_second", "voltage_volt", "current_ampere", "step_id"):
        np.testing.assert_array_equal(df[c].to_numpy(), ref[c].to_numpy())
    assert any("no header line: columns inferred" in w and "Bitrode" in w for w in meta.warnings)
    assert meta.extra["inferred_columns"]["roles"]["voltage_volt"] == 10  # 'Voltage(V)' is the 10th field
    assert meta.extra["header_line"] is None


def test_bitrode_headerless_forced_on_other_content_says_why(tmp_path):
    p = tmp_path / "x.csv"
    p.write_text("\n".join(f"{k},{k * 1.5},{3.7 + k / 100:.3f}" for k in range(20)) + "\n")
    with pytest.raises(ParseError, match="bitrode_csv has 15 columns, the file 3"):
        read(p, format="bitrode_csv")


def test_bitrode_first_row_missing_a_field(tmp_path, nissan_reference):
    """Issue 9: the first data row one field short used to make every other row
    'wrong' ('no data rows after the header'); now that row is the one dropped."""
    lines = shared_file(*NISSAN).read_bytes().split(b"\n")
    fields = lines[1].split(b",")
    lines[1] = b",".join(fields[:3] + fields[4:])
    dst = tmp_path / "first_short.csv"
    dst.write_bytes(b"\n".join(lines))
    df, meta = read(dst)
    ref, _ = nissan_reference
    assert len(df) == 13247
    np.testing.assert_array_equal(df["voltage_volt"].to_numpy(), ref["voltage_volt"].to_numpy()[1:])
    assert meta.warnings[0] == "line 2: row has 15 fields, expected 16; dropped"


# =================================================================== BioLogic EC-Lab 11.50 <Ewe/V>
def _eclab(header_names: list[str], rows: list[list[str]]) -> str:
    pre = ["EC-Lab ASCII FILE", "Nb header lines : 6", "", "Galvanostatic Cycling with Potential Limitation",
           "Acquisition started on : 03/14/2024 09:30:00.000"]
    return "\n".join(pre + ["\t".join(header_names)] + ["\t".join(r) for r in rows]) + "\n"


def test_biologic_eclab_1150_bracketed_headers(tmp_path):
    """EC-Lab 11.50 writes averaged quantities as '<Ewe/V>' and '<I/mA>' -
    brackets around name *and* unit (galvani issues #87 / #108 on the 11.50
    format change; yadg's and galvani's column lists for the names)."""
    t, i, v, _ = cell_trace()
    rows = [[f"{t[k]:.4f}", f"{v[k]:.6f}", f"{1000 * i[k]:.4f}", "1" if i[k] != 0 else "3"] for k in range(len(t))]
    p = tmp_path / "gcpl_1150.mpt"
    p.write_text(_eclab(["time/s", "<Ewe/V>", "<I/mA>", "mode"], rows), encoding="latin-1")
    df, meta = read(p)
    assert meta.format == "biologic_mpt"
    np.testing.assert_allclose(df["voltage_volt"], np.round(v, 6))
    np.testing.assert_allclose(df["current_ampere"], np.round(1000 * i, 4) / 1000)
    assert meta.column_map["voltage_volt"] == "<Ewe/V>"
    assert meta.start_time_utc == dt.datetime(2024, 3, 14, 9, 30, tzinfo=UTC)


def test_biologic_without_voltage_names_every_spelling(tmp_path):
    p = tmp_path / "novolt.mpt"
    p.write_text(_eclab(["time/s", "<I/mA>", "mode", "Ns"], [["0", "1.0", "1", "0"], ["1", "1.0", "1", "0"]]))
    with pytest.raises(ParseError) as err:
        read(p, format="biologic_mpt")
    msg = str(err.value)
    assert "voltage" in msg and "<Ewe/V>" in msg and "Ecell/V" in msg


# =================================================================== Novonix HPC 3.x
def test_novonix_hpc3_step_number_is_the_step_type(tmp_path):
    """HPC software 3.x: no 'Step Type'; 'Step Number' holds the type code
    (0 open circuit, 1 CC charge, 2 CC discharge) and some headers start with
    a space (BatLabLancaster/preparenovonix docs and example_data.csv: column
    order, 'Version: 3.0.2.1', 12-hour US dates)."""
    t, i, v, _ = cell_trace()
    code = np.where(i > 0, 1, np.where(i < 0, 2, 0))
    start = dt.datetime(2019, 1, 3, 9, 33, 48)
    lines = ["[Summary]", "Novonix HPC data file", "Novonix", "Channel: 7", "Cell: HPC3 test cell",
             "Capacity (Ah): 0.2", "Started: 1/3/2019 9:33:48 AM", "Version: 3.0.2.1", "[End Summary]",
             "[Protocol]", "Novonix HPC Protocol File", "[Open circuit storage]", "[End storage]", "[End Protocol]",
             "[Data]",
             "Date and Time, Cycle Number, Step Number, Run Time (h), Step Time (h), Current (A), Potential (V), "
             "Capacity (Ah), Temperature (°C), Circuit Temperature (°C)"]
    for k in range(len(t)):
        stamp = (start + dt.timedelta(seconds=t[k])).strftime("%-m/%-d/%Y %-I:%M:%S %p")
        lines.append(f"{stamp},1,{code[k]},{t[k] / 3600:.7f},{t[k] / 3600:.7f},{i[k]:.10f},{v[k]:.8f},"
                     f"{abs(np.cumsum(i)[k]) / 3600:.10f},20.0,23.5")
    p = tmp_path / "hpc3.csv"
    p.write_text("\n".join(lines) + "\n", encoding="utf-8")
    df, meta = read(p)
    assert meta.format == "novonix_hpc3_csv"
    np.testing.assert_allclose(df["test_time_second"], np.round(t / 3600, 7) * 3600, atol=1e-6)
    np.testing.assert_allclose(df["current_ampere"], np.round(i, 10))
    assert list(df["step_type"].astype(str)[[0, 15, 40]]) == ["REST", "CC_CHG", "CC_DCH"]
    assert meta.software_version.endswith("3.0.2.1")
    assert meta.start_time_utc == dt.datetime(2019, 1, 3, 9, 33, 48, tzinfo=UTC)


# =================================================================== Neware .nda signature
def test_neware_nda_signature_detected_from_bytes(tmp_path):
    """Newer BTSDA writes .nda files that start 'NEWARE2024...' (fastnda reads
    .nda by its 'NEWARE' magic): detected from the bytes under any name."""
    p = tmp_path / "run_export.bin"
    p.write_bytes(b"NEWARE2024" + bytes(2000))
    assert detect(p) == "neware_ndax"
    with pytest.raises(cyclerkit.CyclerkitError) as err:  # not a real record: a clean error naming the file
        read(p)
    assert p.name in str(err.value)


# =================================================================== PEC
PEC_PREAMBLE = ["Request Year:,2026", "Test:,25205", "Test Description:,", "TestRegime Name:,OCV generic long HP",
                "TestRegime Version:,8", "Number Of Cells:,1", "Parameter names:,C-Rate (mAh),Mass (kg)",
                "Parameter values:,64000,1.161", "Chemistry:,Li-ion LG NMC", "Product ID:,LG LGV JP3",
                "Start Time:,01/08/2026 17:40:39", "End Time:,01/09/2026 13:22:40", "Operator Instructions:,"]


def _pec(units: str = "SI") -> tuple[str, dict]:
    """A PEC SBT export: 'Key:,value' preamble, header and rows each ending in
    a comma; layout from cellpy's testdata Test25205.csv and the PEC2mat test
    exports (header words, units, trailing commas, 'Real Time' format)."""
    t, i, v, _ = cell_trace()
    mv = units == "milli"
    head = ("Test,Cell,Rack,Shelf,Position,Cell ID,Step,Instruction Name,Cycle,"
            + ("Total Time (Seconds)," if mv else "Total Time (Hours in hh:mm:ss.xxx),")
            + "Step Time (Seconds),Real Time,"
            + ("Voltage (mV),Current (mA),Charge Capacity (mAh),Discharge Capacity (mAh),"
               "Charge Capacity (mWh),Discharge Capacity (mWh)," if mv else
               "Voltage (V),Current (A),Charge Capacity (mAh),Discharge Capacity (mAh),"
               "Charge Energy (mWh),Discharge Energy (mWh),")
            + "ReasonCode,Temp (°C),Station Temperature (°C),")
    start = dt.datetime(2026, 1, 8, 17, 45, 8)
    rows = []
    for k in range(len(t)):
        step = 0 if i[k] == 0 else 1 if i[k] > 0 else 2
        total = (f"{t[k]:.3f}" if mv else
                 f"{int(t[k] // 3600):02d}:{int(t[k] % 3600 // 60):02d}:{t[k] % 60:06.3f}")
        volt = f"{1000 * v[k]:.4f}" if mv else f"{v[k]:.7f}"
        amp = f"{1000 * i[k]:.3f}" if mv else f"{i[k]:.4f}"
        rows.append(f"25205,1,ACT4,014,1,345626_9356111_33_6,{step},{['Idle', 'Charge', 'Discharge'][step]},0,"
                    f"{total},{t[k]:.3f},{(start + dt.timedelta(seconds=t[k])).strftime('%m/%d/%Y %H:%M:%S')},"
                    f"{volt},{amp},0,0,0,0,30,19.26,,")
    return "\n".join(PEC_PREAMBLE + [head] + rows) + "\n", {"t": t, "i": i, "v": v}


@pytest.mark.parametrize("units", ["SI", "milli"])
def test_pec_csv(tmp_path, units):
    text, truth = _pec(units)
    p = tmp_path / "Test25205.csv"
    p.write_text(text, encoding="utf-8")
    df, meta = read(p)
    assert meta.format == "pec_csv"
    assert len(df) == 60
    np.testing.assert_allclose(df["test_time_second"], np.round(truth["t"], 3), atol=1e-9)
    np.testing.assert_allclose(df["voltage_volt"], truth["v"], atol=1e-6)
    np.testing.assert_allclose(df["current_ampere"], truth["i"], atol=1e-6)
    assert (df.loc[df["current_ampere"] > 0, "step_id"] == 1).all()
    assert meta.cell_id == "345626_9356111_33_6"
    assert meta.extra["procedure"] == "OCV generic long HP"
    assert meta.start_time_utc == dt.datetime(2026, 1, 8, 17, 45, 8, tzinfo=UTC)  # first Real Time, not Start Time
    assert meta.extra["current_sign"]["voltage_response"]["decision"] == "charge"
    if units == "milli":  # 'Charge Capacity (mWh)' is an energy: the unit is believed
        assert meta.column_map["schedule_charging_energy_wh"] == "Charge Capacity (mWh)"


def test_pec_three_cells_side_by_side_is_warned(tmp_path):
    text, _ = _pec()
    lines = text.splitlines()
    k = len(PEC_PREAMBLE)
    lines[k] = lines[k] + lines[k]
    for j in range(k + 1, len(lines)):
        lines[j] = lines[j] + lines[j].replace("345626_9356111_33_6", "SECOND_CELL")
    p = tmp_path / "three.csv"
    p.write_text("\n".join(lines) + "\n")
    df, meta = read(p)
    assert len(df) == 60 and meta.cell_id == "345626_9356111_33_6"
    assert any("several cells side by side" in w for w in meta.warnings)


# =================================================================== Digatron (McMaster CSV)
def _digatron(t0_s: float = 91148.386) -> tuple[str, dict]:
    """A Digatron CSV as McMaster's lab writes it (Kollmeyer LG 18650HG2 data): a padded preamble, the
    header, a units row, rows ending in a comma, durations past 24 h, a NUL line at the end.  Header,
    units row, the sample row's field formats and the NUL ending are those documented by open-source
    readers of that dataset and their tests."""
    t, i, v, _ = cell_trace()
    pre = ["Cycler Data,,,,,,,,,,,,,,", "Measurement ID,585,,,,,,,,,,,,,", "Battery Name,LG HG2 18650_SN62A4,,,,,,,,,,,,,",
           "Nominal Capacity, 3,,,,,,,,,,,,,", "Test section,C20DisCh,,,,,,,,,,,,,",
           "Start Time,11/26/2018 7:22:10 PM,,,,,,,,,,,,,"] + [",,,,,,,,,,,,,,"] * 22
    head = ["Time Stamp,Step,Status,Prog Time,Step Time,Cycle,Cycle Level,Procedure,Voltage,Current,Temperature,"
            "Capacity,WhAccu,Cnt,", ",,,,,,,,[V],[A],[C],[Ah],[Wh],[Cnt],"]
    start = dt.datetime(2018, 11, 27, 20, 41, 18)

    def hms(x):
        return f"{int(x // 3600):02d}:{int(x % 3600 // 60):02d}:{x % 60:06.3f}"
    rows, step, t_step, cap = [], 0, 0.0, 0.0
    for k in range(len(t)):
        if k == 0 or np.sign(i[k]) != np.sign(i[k - 1]):
            step, t_step, cap = step + 1, t[k], 0.0
        status = "CHA" if i[k] > 0 else "DCH" if i[k] < 0 else "PAU"
        stamp = (start + dt.timedelta(seconds=float(t[k]))).strftime("%m/%d/%Y %I:%M:%S %p")
        rows.append(f"{stamp.lstrip('0')},{step},{status},{hms(t0_s + t[k])},{hms(t[k] - t_step)},0,0,LG_HG2_NN_Char,"
                    f"{v[k]:.5f},{i[k]:.5f},24.51234,{cap:.5f},{3.7 * cap:.5f},13.00000,")
        cap += i[k] / 3600.0
    return "\r\n".join(pre + head + rows) + "\r\n\x00\r\n", {"t": t0_s + t, "i": i, "v": v}


def test_digatron_csv(tmp_path):
    text, truth = _digatron()
    p = tmp_path / "585_C20DisCh.csv"
    p.write_bytes(text.encode("ascii"))
    assert detect(p) == "digatron_csv"
    df, meta = read(p)
    assert len(df) == 60                                             # the units row and the NUL line are no rows
    np.testing.assert_allclose(df["test_time_second"], np.round(truth["t"], 3), atol=1e-9)   # 25:19:08.386 etc.
    np.testing.assert_allclose(df["voltage_volt"], np.round(truth["v"], 5), atol=1e-9)
    np.testing.assert_allclose(df["current_ampere"], truth["i"], atol=1e-9)                 # signed, + = charge
    assert meta.cell_id == "LG HG2 18650_SN62A4" and meta.extra["procedure"] == "C20DisCh"
    # test time 0 is the program's start: first stamp - first Prog Time, the preamble's Start Time to 1 s
    assert meta.start_time_utc == dt.datetime(2018, 11, 26, 19, 22, 9, 614000, tzinfo=UTC)
    assert any("holds the units" in c for c in meta.conversions)
    assert meta.warnings == ["line 91: the file ends with a line of NUL bytes (padding, not data): ignored"]
    assert df["temperature_t1_celsius"].iloc[0] == pytest.approx(24.51234)
    assert meta.extra["current_sign"]["voltage_response"]["decision"] == "charge"
    # a current profile (Status TABLE) names no direction: the signed current is kept, not re-signed
    p2 = tmp_path / "586_UDDS.csv"
    p2.write_bytes(text.replace(",CHA,", ",TABLE,").replace(",DCH,", ",TABLE,").encode("ascii"))
    df2, meta2 = read(p2)
    np.testing.assert_allclose(df2["current_ampere"], truth["i"], atol=1e-9)
    assert meta2.source_current_sign.startswith("signed, positive = charge")
    assert meta2.warnings == meta.warnings


# =================================================================== Landt / LANHE
def _landt_rows(t, i, v):
    cap = np.cumsum(np.abs(i)) / 3.6
    return [(k + 1, t[k], 1000 * i[k], v[k], cap[k]) for k in range(len(t))]


def test_landt_english(tmp_path):
    """LANDdt record table (column names from cellpy's Landt instrument file:
    Record, TestTime/Sec, StepTime/Sec, Current/mA, Voltage/V, Capacity/mAh,
    Cycle-Index, Step-Index, Step-State)."""
    t, i, v, _ = cell_trace()
    lines = ["Record,TestTime/Sec,StepTime/Sec,Current/mA,Voltage/V,Capacity/mAh,Energy/mWh,SysTime,"
             "Cycle-Index,Step-Index,Step-State"]
    start = dt.datetime(2024, 4, 30, 12, 0, 0)
    for rec, tk, ik, vk, ck in _landt_rows(t, i, v):
        state = "R" if ik == 0 else "C_CC" if ik > 0 else "D_CC"
        lines.append(f"{rec},{tk:.1f},{tk:.1f},{ik:.4f},{vk:.5f},{ck:.4f},{ck * vk:.4f},"
                     f"{(start + dt.timedelta(seconds=tk)):%Y-%m-%d %H:%M:%S},1,1,{state}")
    p = tmp_path / "landt.csv"
    p.write_text("\n".join(lines) + "\n")
    df, meta = read(p)
    assert meta.format == "landt_csv"
    np.testing.assert_allclose(df["current_ampere"], np.round(1000 * i, 4) / 1000)
    np.testing.assert_allclose(df["voltage_volt"], np.round(v, 5))
    assert meta.units["current_ampere"] == "mA"
    assert meta.start_time_utc == dt.datetime(2024, 4, 30, 12, 0, tzinfo=UTC)
    assert "consistent with state column 'Step-State'" in meta.source_current_sign


@pytest.mark.parametrize("encoding", ["gb18030", "utf-8-sig", "utf-16"])
def test_landt_chinese_headers(tmp_path, encoding):
    """The Chinese-language LANHE software: 记录序号 / 测试时间 / 电流/mA / 电压/V /
    容量/mAh / 工步状态 (搁置 rest, 恒流充电, 恒流放电); written as GBK (the
    Windows code page of that software), UTF-8 with BOM or UTF-16."""
    t, i, v, _ = cell_trace()
    lines = ["记录序号,测试时间/s,电流/mA,电压/V,容量/mAh,循环序号,工步序号,工步状态"]
    for rec, tk, ik, vk, ck in _landt_rows(t, i, v):
        state = "搁置" if ik == 0 else "恒流充电" if ik > 0 else "恒流放电"
        step = 1 if ik == 0 else 2 if ik > 0 else 3
        lines.append(f"{rec},{tk:.1f},{ik:.4f},{vk:.5f},{ck:.4f},1,{step},{state}")
    p = tmp_path / "lanhe.csv"
    p.write_bytes(("\n".join(lines) + "\n").encode(encoding))
    df, meta = read(p)
    assert meta.format == "landt_csv"
    np.testing.assert_allclose(df["current_ampere"], np.round(1000 * i, 4) / 1000)
    np.testing.assert_allclose(df["voltage_volt"], np.round(v, 5))
    assert meta.column_map["voltage_volt"] == "电压/V"
    assert set(df["step_id"]) == {1, 2, 3}


def test_landt_snake_case_csv(tmp_path):
    """The snake_case CSV converted from LANHE data (BDF's landt_csv test
    expectations for the SINTEF file: 6 preamble lines padded with commas,
    test_time_s ... date_time_iso_string (MM/DD/YYYY), trailing comma)."""
    t, i, v, _ = cell_trace()
    cols = ["test_time_s", "voltage_V", "current_A", "cycle_index", "step_index", "step_time_s",
            "date_time_iso_string", "charge_capacity_Ah", "discharge_capacity_Ah", "temperature_1_C", "step_name"]
    pad = "," * (len(cols) - 1)
    lines = [f"cell model:{pad}", f"cell id:{pad}", f"channel:{pad}", f"start:{pad}", f"operator:{pad}",
             f"comment:{pad}", ",".join(cols)]
    start = dt.datetime(2024, 4, 30, 8, 0, 0)
    for k in range(len(t)):
        name = "rest" if i[k] == 0 else "charge" if i[k] > 0 else "discharge"
        lines.append(f"{t[k]:.1f},{v[k]:.5f},{i[k]:.4f},1,1,{t[k]:.1f},"
                     f"{(start + dt.timedelta(seconds=t[k])):%m/%d/%Y %H:%M:%S},0,0,25.0,{name},")
    p = tmp_path / "SINTEF__cell__Landt.csv"
    p.write_text("\n".join(lines) + "\n")
    df, meta = read(p)
    assert meta.format == "landt_csv"
    np.testing.assert_allclose(df["voltage_volt"], np.round(v, 5))
    np.testing.assert_allclose(df["current_ampere"], np.round(i, 4))
    assert meta.start_time_utc == dt.datetime(2024, 4, 30, 8, 0, tzinfo=UTC)


# =================================================================== plain Time / Current / Voltage
SAMSUNG = ("real_pulse_data", "samsung_inr21700_30t_pybop")


@pytest.mark.parametrize("name,rows", [("multipulse_hppc.xlsx", 1194), ("sample_hppc_pulse.xlsx", 403)])
def test_plain_sheet_sign_inferred_from_voltage(name, rows):
    """PyBOP's excerpt is positive on discharge (PyBaMM's convention): the
    voltage response says so, the current is negated, and the warning states it."""
    import python_calamine
    path = shared_file(*SAMSUNG, name)
    df, meta = read(path)
    assert meta.format == "plain_xlsx" and len(df) == rows
    wb = python_calamine.CalamineWorkbook.from_path(str(path))
    sheet = meta.extra["sheet"]
    raw = wb.get_sheet_by_name(sheet).to_python()
    hdr = [str(h).strip() for h in raw[0]]
    cur = np.array([float(r[hdr.index("Current")]) for r in raw[1:]])
    np.testing.assert_allclose(df["current_ampere"], -cur)
    assert "positive = discharge" in meta.source_current_sign
    assert any("inferred from the voltage response" in w for w in meta.warnings)
    assert meta.extra["current_sign"]["uncertain"] is False
    # the user's statement wins
    df2, meta2 = read(path, sign="charge-positive")
    np.testing.assert_allclose(df2["current_ampere"], cur)
    assert "set by the user" in meta2.source_current_sign
    assert any("contradicts the voltage response" in w for w in meta2.warnings)


def test_plain_csv_from_the_sheet(tmp_path):
    import python_calamine
    path = shared_file(*SAMSUNG, "multipulse_hppc.xlsx")
    raw = python_calamine.CalamineWorkbook.from_path(str(path)).get_sheet_by_name("Sheet1").to_python()
    out = io.StringIO()
    csv.writer(out).writerows(raw)
    p = tmp_path / "plain.csv"
    p.write_text(out.getvalue())
    df, meta = read(p)
    assert meta.format == "plain_csv"
    np.testing.assert_allclose(df["current_ampere"], [-float(r[1]) for r in raw[1:]])


# =================================================================== MATLAB with many records
LGM50 = ("real_pulse_data", "lgm50_wmg_pulse", "LGM50_5Ah_Pulse.mat")


def test_matlab_list_records_and_globs():
    import scipy.io as sio
    path = shared_file(*LGM50)
    records = list_records(path)
    assert len(records) == 216
    first = records[0]
    tree = sio.loadmat(path, simplify_cells=True)
    node = tree
    for part in first["name"].split("/"):
        node = node[part]
    assert first["rows"] == len(node["ProgTime"])
    assert first["duration_s"] == pytest.approx(np.ptp(node["ProgTime"]))
    df, meta = read(path, record="*/T25/SoC*/Cell1")
    assert meta.extra["records"] == [f"LGM50_5Ah_Pulse/T25/SoC{k}/Cell1/data" for k in range(1, 10)]
    assert len(df) == sum(r["rows"] for r in records if "/T25/" in r["name"] and r["name"].endswith("/Cell1/data"))
    df2, _ = read(f"{path}#T25/SoC3/Cell2")
    assert len(df2) == next(r["rows"] for r in records if r["name"] == "LGM50_5Ah_Pulse/T25/SoC3/Cell2/data")
    names = [n for n, _, _ in iter_records(path, "*/T0/SoC1/*")]
    assert names == [r["name"] for r in records if "/T0/SoC1/" in r["name"]]


def test_cli_info_lists_records_and_convert_writes_one_per_record(tmp_path, capsys):
    from cyclerkit.cli import main
    path = shared_file("real_pulse_data", "lgm50_wmg_pulse", "LGM50_5Ah_RateTest.mat")
    assert main(["info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "records:     16" in out and "LGM50_5Ah_RateTest/T25/cRate_1C" in out
    assert main(["convert", str(path), "-o", str(tmp_path / "out"), "--record", "T25/*"]) == 0
    written = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert written == [f"LGM50_5Ah_RateTest__T25_cRate_{c}.bdf.parquet" for c in ("0p1C", "0p5C", "1C", "2C")]
    df, meta = read(tmp_path / "out" / "LGM50_5Ah_RateTest__T25_cRate_1C.bdf.parquet")
    ref, _ = read(path, record="T25/cRate_1C")
    np.testing.assert_array_equal(df["voltage_volt"], ref["voltage_volt"])
