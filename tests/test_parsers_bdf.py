"""BDF CSV reader: the real ``sample.bdf.csv``, the machine-name and
preferred-label headers, other separators, and round trips through
:func:`cyclerkit.parsers.writers.write_bdf_csv` of real cycler files."""
from __future__ import annotations

import shutil

import numpy as np
import pytest

import cyclerkit
from conftest import shared_file

SAMPLE = ("real_exports", "bdf", "sample.bdf.csv")


def test_sample_bdf_against_raw():
    path = shared_file(*SAMPLE)
    lines = [ln for ln in path.read_text(encoding="utf-8").split("\n") if ln.strip()]
    header = lines[0].split(",")
    assert header == ["Test Time / s", "Voltage / V", "Current / A"]
    rows = [[float(x) for x in ln.split(",")] for ln in lines[1:]]
    df, meta = cyclerkit.read(path)
    assert meta.format == "bdf_csv"
    assert len(df) == len(rows) == 3
    np.testing.assert_array_equal(df[["test_time_second", "voltage_volt", "current_ampere"]].to_numpy(), rows)
    assert df["current_ampere"].iloc[0] == 0.1  # BDF is already + = charge: kept
    assert meta.column_map == {"test_time_second": "Test Time / s", "voltage_volt": "Voltage / V",
                               "current_ampere": "Current / A"}
    assert meta.start_time_utc is None
    # the file has no final newline: only the "may be cut off" notice for its last line (line 4) is expected
    assert all("line 4" in w and "line terminator" in w for w in meta.warnings), meta.warnings


def test_sample_bdf_detected_by_content(tmp_path):
    p = tmp_path / "renamed.txt"
    shutil.copyfile(shared_file(*SAMPLE), p)
    assert cyclerkit.parsers.detect(p) == "bdf_csv"


MACHINE = ("test_time_second,voltage_volt,current_ampere,step_type,step_id,cycle_count,unix_time_second,"
           "ambient_temperature_celsius\n"
           "0,3.7,-0.5,DCH,1,1,1700000000,25.0\n"
           "1,3.6,-0.5,DCH,1,1,1700000001,25.1\n"
           "2,3.65,0,REST,2,1,1700000002,25.2\n"
           "3,3.8,0.25,CHG,3,1,1700000003,25.3\n")


def test_machine_names_with_optional_columns(tmp_path):
    p = tmp_path / "m.bdf.csv"
    p.write_text(MACHINE)
    df, meta = cyclerkit.read(p)
    assert meta.format == "bdf_csv"
    np.testing.assert_array_equal(df["current_ampere"], [-0.5, -0.5, 0.0, 0.25])
    np.testing.assert_array_equal(df["unix_time_second"], 1700000000.0 + np.arange(4))
    np.testing.assert_array_equal(df["ambient_temperature_celsius"], [25.0, 25.1, 25.2, 25.3])
    assert list(df["step_type"].astype(str)) == ["DCH", "DCH", "REST", "CHG"]
    assert str(df["step_id"].dtype) == "int64" and str(df["step_type"].dtype) == "category"
    assert df["step_count"].tolist() == [1, 1, 2, 3]
    mean_dch = df.loc[df["step_id"] == 1, "current_ampere"].mean()
    assert mean_dch == -0.5


@pytest.mark.parametrize("sep,dec", [("\t", "."), (";", ","), (";", ".")])
def test_preferred_labels_other_separators(tmp_path, sep, dec):
    v = [3.7, 3.61, 3.52, 3.43, 3.34, 3.25, 3.16]
    lines = [sep.join(["Test Time / s", "Voltage / V", "Current / A"])]
    for k, x in enumerate(v):
        lines.append(sep.join(f"{y}".replace(".", dec) for y in (k * 0.5, x, -1.25)))
    p = tmp_path / "p.bdf.csv"
    p.write_text("\n".join(lines) + "\n")
    df, meta = cyclerkit.read(p)
    assert meta.format == "bdf_csv"
    np.testing.assert_allclose(df["voltage_volt"], v)
    np.testing.assert_allclose(df["test_time_second"], 0.5 * np.arange(len(v)))
    np.testing.assert_allclose(df["current_ampere"], -1.25)


NISSAN_25C = ("real_pulse_data", "nissan_leaf_ornl_hppc", "NissanLeaf-cell-Low-Current-HPPC-25C-2.csv")


@pytest.mark.parametrize("parts,labels", [
    (("real_exports", "maccor", "maccor_three.txt"), "machine"),
    (("real_exports", "maccor", "maccor_three.txt"), "preferred"),
    (NISSAN_25C, "machine"),
    (NISSAN_25C, "preferred"),
    (("real_exports", "arbin", "sample_data_arbin.csv"), "machine"),
    (("real_exports", "arbin", "sample_data_arbin.csv"), "preferred"),
])
def test_bdf_round_trip_of_real_files(parts, labels, tmp_path):
    from cyclerkit.parsers.writers import write_bdf_csv
    src, _ = cyclerkit.read(shared_file(*parts))
    out = write_bdf_csv(src, tmp_path / "x.bdf.csv", labels=labels)
    df, meta = cyclerkit.read(out)
    assert meta.format == "bdf_csv"
    assert len(df) == len(src)
    for c in src.columns:
        if c == "step_type":
            assert list(df[c].astype(str)) == list(src[c].astype(str))
        else:
            np.testing.assert_allclose(df[c].to_numpy(float), src[c].to_numpy(float), rtol=1e-12,
                                       equal_nan=True, err_msg=c)
    assert set(src.columns) <= set(df.columns)


def test_bdf_missing_current_names_it(tmp_path):
    p = tmp_path / "no_current.bdf.csv"
    p.write_text("Test Time / s,Voltage / V,Step ID\n0,3.7,1\n1,3.6,1\n")
    with pytest.raises(cyclerkit.CyclerkitError) as ei:
        cyclerkit.read(p, format="bdf_csv")
    assert p.name in str(ei.value)
    assert "current" in str(ei.value).lower()


def test_preferred_labels_with_step_type_detected_as_bdf(tmp_path):
    """Minimal reproduction: exact BDF preferred labels must win over a vendor layout."""
    p = tmp_path / "r.bdf.csv"
    p.write_text("Test Time / s,Voltage / V,Current / A,Step ID,Step Type,Step Time / s,Power / W\n"
                 "0,3.7,-1,1,DCH,0,-3.7\n1,3.6,-1,1,DCH,1,-3.6\n2,3.6,0,2,REST,0,0\n")
    df, meta = cyclerkit.read(p)
    assert meta.format == "bdf_csv"
    assert meta.warnings == []
    np.testing.assert_array_equal(df["current_ampere"], [-1.0, -1.0, 0.0])
